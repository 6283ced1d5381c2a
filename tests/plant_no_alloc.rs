//! The plant's serving loop (`halc::plant::run_plant`, in process) allocates nothing of its own
//! in steady state: the harness's counting allocator (`alloc_support`) counts the serving
//! thread's allocations (the thread arms itself through the test hook) while the controller
//! (this test's main thread) has the measuring window open, after a warm-up: it must be zero.
//! Nothing on the path (`SimArm` RK4, `DriveServer`, the iceoryx2 blackboard write and event
//! notification, the recording ring, events, status counters, the periodic loop) allocates.
//!
//! The warm-up matters: iceoryx2 allocates when it connects a new peer's port (path strings,
//! the connection), which happens on the first publish / receive after the controller appears.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use halc::config::{Config, PlantClock};
use halc::contract::{ControllerEndpoint, TorqueCommand};
use halc::plant::{run_plant, PlantOptions, PlantReport, StopReason};

use crate::{alloc_support, support};

/// The measuring window, opened and closed by the controller side.
static MEASURING: AtomicBool = AtomicBool::new(false);

/// The plant marks its serving thread: it counts while serving and the window is open.
fn serving_hook(on: bool) {
    alloc_support::arm(on);
}

/// Only one test may measure at a time (the window is global).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

const WARM_UP: u64 = 200;
const MEASURED: u64 = 3000;

const WAIT: Duration = Duration::from_secs(20);

fn options(tag: &str, clock: PlantClock, dir: &std::path::Path) -> PlantOptions {
    static N: AtomicU32 = AtomicU32::new(0);
    let robot = format!(
        "pna{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    );
    let text = format!(
        "[robot]\nname = \"{robot}\"\n[plant.rt]\nscheduler = \"other\"\nlock_memory = false\n"
    );
    let config = Config::from_toml_str(&text, "test.toml").unwrap();
    let mut opts = PlantOptions::new(config, text);
    opts.clock = Some(clock);
    opts.out_dir = Some(dir.to_path_buf());
    opts.log_stem = Some(tag.to_owned());
    opts.test_serving_hook = Some(serving_hook);
    opts
}

/// Runs the plant in a thread; returns its report and the allocations counted while serving.
fn spawn_plant(
    opts: PlantOptions,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<(PlantReport, u64)> {
    std::thread::spawn(move || {
        alloc_support::count_only_while(Some(&MEASURING));
        let (allocations, _) = alloc_support::counts();
        let report = run_plant(opts, &stop).expect("plant runs");
        (report, alloc_support::counts().0 - allocations)
    })
}

#[test]
fn the_lockstep_serving_loop_neither_allocates_nor_frees() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options("lockstep", PlantClock::Lockstep, dir.path());
    opts.stop_when_controller_leaves = true;
    let robot = opts.config.robot.name.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let plant = spawn_plant(opts, stop.clone());
    {
        let mut ctrl = ControllerEndpoint::wait_for_drive(&robot, WAIT).unwrap();
        let mut s = ctrl.wait_for_state(WAIT).unwrap().expect("state 0");
        for k in 0..WARM_UP + MEASURED {
            if k == WARM_UP {
                MEASURING.store(true, Ordering::Relaxed);
            }
            let mut cmd = TorqueCommand::enabled(&[0.05 * (k as f64 * 1e-2).sin(), 0.0]).unwrap();
            if k == WARM_UP + MEASURED / 2 {
                // Rejected: the event is pushed on the serving thread too.
                cmd.tau[0] = f64::NAN;
            }
            cmd.seq = k + 1;
            cmd.answers_seq = s.seq;
            ctrl.publish_command(&cmd).unwrap();
            s = ctrl.wait_for_state(WAIT).unwrap().expect("answer");
        }
        MEASURING.store(false, Ordering::Relaxed);
    } // The controller leaves: the plant stops by itself.
    let deadline = Instant::now() + WAIT;
    while !plant.is_finished() {
        assert!(
            Instant::now() < deadline,
            "the plant did not notice the controller left"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let (report, allocations) = plant.join().unwrap();
    let s = &report.summary;
    println!(
        "lockstep: {MEASURED} measured periods, {} idle republications in the run, \
         {allocations} allocations while measuring",
        s.idle_republished
    );
    assert_eq!(s.stop_reason, StopReason::ControllerLeft);
    assert_eq!(s.periods, WARM_UP + MEASURED);
    assert_eq!(s.rejected_commands, 1);
    assert_eq!(s.dropped_cycles + s.dropped_events, 0);
    assert_eq!(
        allocations, 0,
        "{allocations} allocations for {MEASURED} published states"
    );
}

#[test]
fn the_realtime_serving_loop_neither_allocates_nor_frees() {
    // It counts the states received in a wall-clock window.
    let _timing = support::timing_lock();
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let opts = options("realtime", PlantClock::Realtime, dir.path());
    let robot = opts.config.robot.name.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let plant = spawn_plant(opts, stop.clone());
    let mut ctrl = ControllerEndpoint::wait_for_drive(&robot, WAIT).unwrap();
    let mut seq = 0;
    let mut received_measuring = 0u64;
    let mut answer = |ctrl: &mut ControllerEndpoint| -> bool {
        let Some(s) = ctrl.wait_for_state(Duration::from_secs(1)).unwrap() else {
            return false;
        };
        let mut cmd = TorqueCommand::enabled(&[0.0, 0.0]).unwrap();
        seq += 1;
        cmd.seq = seq;
        cmd.answers_seq = s.seq;
        ctrl.publish_command(&cmd).unwrap();
        true
    };
    let warm_up = Instant::now();
    while warm_up.elapsed() < Duration::from_millis(200) {
        answer(&mut ctrl);
    }
    MEASURING.store(true, Ordering::Relaxed);
    let window = Instant::now();
    while window.elapsed() < Duration::from_millis(1500) {
        received_measuring += u64::from(answer(&mut ctrl));
    }
    MEASURING.store(false, Ordering::Relaxed);
    let window_ms = window.elapsed().as_millis() as u64;
    stop.store(true, Ordering::Relaxed);
    let (report, allocations) = plant.join().unwrap();
    let s = &report.summary;
    println!(
        "realtime: {} periods in the run, {received_measuring} states received in the {window_ms} \
         ms window, {allocations} allocations while measuring",
        s.periods
    );
    assert_eq!(
        s.states_published,
        s.periods + 2,
        "state 0 + one per period + STOPPING"
    );
    assert!(
        received_measuring > 100,
        "only {received_measuring} states in the window"
    );
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in {window_ms} periods"
    );
}
