//! The real controller cycle (control step, iceoryx2 receive + publish + notify, recorder
//! hand-off, loop timing, status counters) neither allocates nor frees after warm-up, for the
//! paper's two-link arm and for URDF arms of 1 and 8 joints, and with the live view on and a
//! client subscribed to every channel (its feed runs on the record writer's thread, not here).
//!
//! A counting global allocator counts per thread while armed; the daemon's per-cycle hook arms
//! it at cycle `WARM_UP` and disarms it at the last cycle, so exactly the steady-state cycles
//! of a real run against a real plant-sim process are measured. Runs of the paper's arm also
//! apply online changes inside that window (gains, safety limits, a trajectory switch that
//! shrinks joint 1's learning memory), handed in by another thread as `halc ctl` does.

use std::cell::Cell;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use halc::change::{AppliedChange, ChangeAck, ChangeBuilder, ChangeRequest, ChangeSource};
use halc::node::{change_channel, run_controller_with_changes, ChangeSender};
use halc::record::LogReader;
use halc::trajectory::SwitchTime;

use crate::support::*;
use halc::config::Config;
use halc::experiment::Experiment;
use halc::node::ControllerOptions;
use halc::record::ControllerCycleRecord;

use crate::alloc_support;

const WARM_UP: u64 = 200;
const CYCLES: u64 = 3_000;

thread_local! {
    static MEASURED: Cell<u64> = const { Cell::new(0) };
}

/// The last cycle the loop completed, for the thread that sends changes.
static LAST_CYCLE: AtomicU64 = AtomicU64::new(0);

/// Arms the counter after warm-up, disarms it after the last cycle, counts measured cycles.
/// `record.cycle` is the loop slot: a slot skipped under load has no record, so arming waits for
/// the first cycle from `WARM_UP` on, not for that exact slot.
fn hook(record: &ControllerCycleRecord) {
    if record.cycle >= WARM_UP {
        alloc_support::arm(true);
    }
    if alloc_support::armed() {
        MEASURED.with(|m| m.set(m.get() + 1));
    }
    if record.cycle + 1 >= CYCLES {
        alloc_support::arm(false);
    }
    LAST_CYCLE.store(record.cycle, Ordering::Relaxed);
}

/// Sends each request once the loop is past its cycle, waiting for the previous one's ack.
fn send_changes(
    mut sender: ChangeSender,
    mut builder: ChangeBuilder,
    plan: Vec<(u64, ChangeRequest)>,
) -> Vec<ChangeAck> {
    let mut acks = Vec::new();
    for (after_cycle, request) in plan {
        while LAST_CYCLE.load(Ordering::Relaxed) < after_cycle {
            if sender.loop_gone() {
                return acks;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        let change = builder.prepare(&request).expect("the change is valid");
        let id = change.id();
        sender.send(change).map_err(|(e, _)| e).unwrap();
        let ack = sender.wait_ack(id, Duration::from_secs(10)).unwrap();
        builder.commit(&ack);
        acks.push(ack);
    }
    acks
}

fn change_plan() -> Vec<(u64, ChangeRequest)> {
    let request = |assignments: &[&str], switch| {
        ChangeRequest::from_assignments(ChangeSource::Ctl, assignments, switch).unwrap()
    };
    vec![
        (
            600,
            request(
                &["controller.k=[3.5, 3.5]", "controller.beta=0.55"],
                SwitchTime::NextPeriodBoundary,
            ),
        ),
        // At 2 s joint 1's q1 has q = 0, qd = -pi, qdd = 0: the new segment -sin(pi tau)
        // continues it smoothly, and its 2 s period shrinks the 4 s learning memory.
        (
            900,
            request(
                &[
                    r#"trajectory.joint[0].segment=[{start_s = 0.0, period_s = 2.0, shape = "fourier", sin = [-1.0]}]"#,
                ],
                SwitchTime::At(2.0),
            ),
        ),
        (
            2_400,
            request(
                &[
                    "safety.qd_limit_rad_s=[25.0, 25.0]",
                    "controller.k_l=[3.0, 3.0]",
                ],
                SwitchTime::NextPeriodBoundary,
            ),
        ),
    ]
}

/// One run of the paper's arm (`arm` `None`) or of a test-only URDF arm of `tests/fixtures/`;
/// with `live`, the live view on and a protocol client subscribed to every channel throughout;
/// `with_changes`: the changes of [`change_plan`] handed in during the measured cycles.
fn run(arm: Option<&str>, fast: bool, live: bool, with_changes: bool) -> (u64, u64, u64) {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot(if fast { "noalloc-fast" } else { "noalloc-rt" });
    let duration_s = CYCLES as f64 * 1e-3;
    let config_path = match arm {
        None => write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = duration_s),
        Some(file) => {
            let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures")
                .join(file);
            let mut c = Config::load(&fixture).unwrap();
            c.robot.name = robot.clone();
            c.run.duration_s = duration_s;
            let path = dir.path().join("cfg.toml");
            std::fs::write(&path, c.to_toml_string().unwrap()).unwrap();
            path
        }
    };
    let mut plant = Command::new(plant_sim_path())
        .arg("--config")
        .arg(&config_path)
        .arg("--no-record")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let config = Config::load(&config_path).unwrap();
    let options = ControllerOptions {
        experiment: Experiment::new(&config).unwrap(),
        config_toml: config.to_toml_string().unwrap(),
        log_path: Some(dir.path().join("noalloc-controller.mcap")),
        live: None,
        fast,
        drive_timeout: Duration::from_secs(20),
        status_line: true,
        cycle_hook: Some(hook),
    };
    let mut options = options;
    let port = crate::live_view::free_port_pair();
    if live {
        options.live = Some(halc::live::LiveOptions {
            address: format!("127.0.0.1:{port}").parse().unwrap(),
            queue_len: 4096,
            max_rate_hz: Default::default(),
            name: "no-alloc test".into(),
        });
    }
    let viewer = live.then(|| {
        std::thread::spawn(move || {
            let mut client = crate::live_view::Client::connect(
                port,
                crate::live_view::WS_V1,
                Duration::from_secs(30),
            );
            client.subscribe_all();
            client.read_for(Duration::from_secs(120)).len()
        })
    });
    let before = alloc_support::counts();
    MEASURED.with(|c| c.set(0));
    LAST_CYCLE.store(0, Ordering::Relaxed);
    let stop = AtomicBool::new(false);
    let (inbox, sender) = if with_changes {
        let (sender, inbox) = change_channel();
        let builder = ChangeBuilder::new(&options.experiment);
        (
            Some(inbox),
            Some(std::thread::spawn(move || {
                send_changes(sender, builder, change_plan())
            })),
        )
    } else {
        (None, None)
    };
    let report = run_controller_with_changes(&options, &stop, inbox);
    if let Some(sender) = sender {
        let acks = sender.join().unwrap();
        assert_eq!(acks.len(), 3, "every change was applied");
        for ack in &acks {
            assert!(
                (WARM_UP..CYCLES - 1).contains(&ack.cycle),
                "change {} applied at cycle {}, outside the measured cycles",
                ack.id,
                ack.cycle
            );
        }
        assert_eq!(acks[1].switch_k[0], 2_000, "the switch at 2 s");
        let log = LogReader::open(dir.path().join("noalloc-controller.mcap")).unwrap();
        let changes = AppliedChange::from_records(log.changes()).unwrap();
        let cycles: Vec<u64> = changes.iter().map(|c| c.applied.cycle).collect();
        let expected: Vec<u64> = acks.iter().map(|a| a.cycle).collect();
        assert_eq!(cycles, expected, "the log has every change at its cycle");
    }
    if let Some(viewer) = viewer {
        let received = viewer.join().unwrap();
        // In real time the viewer is subscribed through nearly all the measured cycles (3 s,
        // 12 000 messages); a fast run may be over in a fraction of a second, before a loaded
        // host has even run the viewer's thread much.
        let least = if fast { 1 } else { 2_000 };
        assert!(
            received >= least,
            "the viewer received only {received} messages"
        );
        let clients = &report.as_ref().unwrap().live.as_ref().unwrap().clients;
        assert_eq!(clients.len(), 1, "{clients:?}");
    }
    signal(&plant, libc::SIGTERM);
    let _ = wait_status(&mut plant, Duration::from_secs(10));
    let report = report.unwrap();
    assert!(report.stop.is_success(), "{:?}", report.stop);
    assert_eq!(report.record_drops, 0);
    let after = alloc_support::counts();
    (
        MEASURED.with(Cell::get),
        after.0 - before.0,
        after.1 - before.1,
    )
}

#[test]
fn the_counting_allocator_sees_allocations_while_armed() {
    let (allocs, frees, ()) = alloc_support::count(|| drop(std::hint::black_box(vec![0u8; 32])));
    assert_eq!((allocs, frees), (1, 1));
}

#[test]
fn steady_state_cycles_against_a_real_plant_neither_allocate_nor_free() {
    let _timing = timing_lock();
    // The controller runs in this process with the paper's RT settings: `lock_memory` is
    // process-wide (mlockall).
    if !in_own_process(
        module_path!(),
        "steady_state_cycles_against_a_real_plant_neither_allocate_nor_free",
    ) {
        return;
    }
    // The paper's arm in both modes; the 1- and 8-joint URDF arms (the smallest and the
    // largest the contract carries) in lockstep.
    for (arm, fast, live, changes) in [
        (None, true, false, false),
        (None, false, false, false),
        (Some("pendulum.toml"), true, false, false),
        (Some("eight_joint_arm.toml"), true, false, false),
        (None, false, true, false),
        (None, true, true, false),
        (None, true, false, true),
        (None, false, false, true),
    ] {
        let (measured, allocs, frees) = run(arm, fast, live, changes);
        println!(
            "{arm:?}, fast = {fast}, live = {live}, changes = {changes}: {measured} measured \
             cycles, {allocs} \
             allocations, {frees} frees"
        );
        // Slots skipped under load are not recorded, so allow for some; thousands remain.
        assert!(
            measured >= (CYCLES - WARM_UP) / 2,
            "only {measured} cycles measured"
        );
        assert_eq!(
            (allocs, frees),
            (0, 0),
            "{arm:?}, fast = {fast}, live = {live}, changes = {changes}: the cycle allocated \
             over {measured} cycles"
        );
    }
}
