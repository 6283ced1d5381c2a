//! Steady-state allocation check of the contract: after warm-up, thousands of round trips
//! between a controller thread and a lockstep drive-server thread, with a counting global
//! allocator on both threads.
//!
//! Asserted: zero allocations and zero frees for the whole controller cycle (wait for the
//! state event, read the state, stale check, write the command, notify) and for the whole
//! drive-server cycle (wait for the command event, read, validate, apply, write the state,
//! notify). This holds because the contract moves the newest sample through iceoryx2
//! blackboards (`EntryHandleMut::update_with_copy`, `EntryHandle::get`); the iceoryx2 0.10
//! publish-subscribe publisher allocated one `Rc` per loan (`ChunkMutSharedState::new`).
//!
//! The allocator counts only on threads that switched counting on (a const-initialised
//! thread-local, so reading it never allocates itself).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use halc::contract::{
    ControllerEndpoint, DriveClock, DriveDescription, DriveEndpoint, TorqueCommand,
};
use halc::drive::{CycleTime, Drive, DriveFault, DriveServer};

struct Counting;

/// Allocation and free counters of one side.
struct Counters {
    allocs: AtomicU64,
    frees: AtomicU64,
}

static CONTROLLER: Counters = Counters {
    allocs: AtomicU64::new(0),
    frees: AtomicU64::new(0),
};
static DRIVE: Counters = Counters {
    allocs: AtomicU64::new(0),
    frees: AtomicU64::new(0),
};
static FREE_RUNNING: Counters = Counters {
    allocs: AtomicU64::new(0),
    frees: AtomicU64::new(0),
};

#[derive(Clone, Copy, PartialEq)]
enum Side {
    None,
    Controller,
    Drive,
    FreeRunning,
}

thread_local! {
    static COUNTING: Cell<Side> = const { Cell::new(Side::None) };
}

fn counters() -> Option<&'static Counters> {
    match COUNTING.try_with(|c| c.get()).unwrap_or(Side::None) {
        Side::Controller => Some(&CONTROLLER),
        Side::Drive => Some(&DRIVE),
        Side::FreeRunning => Some(&FREE_RUNNING),
        Side::None => None,
    }
}

fn count_alloc() {
    if let Some(c) = counters() {
        c.allocs.fetch_add(1, Ordering::Relaxed);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_alloc();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_alloc();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_alloc();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        if let Some(c) = counters() {
            c.frees.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

struct Integrator {
    q: [f64; 2],
    qd: [f64; 2],
}

impl Drive for Integrator {
    fn dof(&self) -> usize {
        2
    }
    fn read(&mut self, _: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q.copy_from_slice(&self.q);
        qd.copy_from_slice(&self.qd);
        Ok(())
    }
    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        let dt = time.period_ns as f64 * 1e-9;
        for ((q, qd), tau) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(tau) {
            *q += *qd * dt;
            *qd += tau * dt;
        }
        Ok(())
    }
}

/// The integrator's description.
fn described(clock: DriveClock) -> DriveDescription {
    DriveDescription::builder("integrator", clock)
        .period_ns(1_000_000)
        .watchdog_ms(5_000)
        .joints(&["a", "b"], &[100.0, 100.0])
        .build()
        .unwrap()
}

const WARM_UP: u64 = 500;
const MEASURED: u64 = 5_000;

#[test]
fn the_whole_controller_cycle_and_the_whole_drive_cycle_never_allocate_or_free() {
    let robot = format!("t{}-noalloc", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let measuring = Arc::new(AtomicBool::new(false));
    let drive_measuring = measuring.clone();
    let flag = stop.clone();
    let r = robot.clone();
    let server = std::thread::spawn(move || {
        let endpoint = DriveEndpoint::create(&r, &described(DriveClock::Lockstep)).unwrap();
        let mut server = DriveServer::new(
            Integrator {
                q: [0.0; 2],
                qd: [0.0; 2],
            },
            endpoint,
        )
        .unwrap();
        ready_tx.send(()).unwrap();
        let mut counted_steps = 0u64;
        while !flag.load(Ordering::Relaxed) {
            let counting = drive_measuring.load(Ordering::Relaxed);
            COUNTING.with(|c| c.set(if counting { Side::Drive } else { Side::None }));
            server.lockstep_step(Duration::from_millis(20)).unwrap();
            COUNTING.with(|c| c.set(Side::None));
            if counting {
                counted_steps += 1;
            }
        }
        (server.stats(), counted_steps)
    });
    ready_rx.recv_timeout(Duration::from_secs(5)).unwrap();

    let mut ctrl = ControllerEndpoint::wait_for_drive(&robot, Duration::from_secs(5)).unwrap();
    let mut cmd = TorqueCommand::enabled(&[0.1, -0.1]).unwrap();
    let mut round_trips = 0u64;
    for k in 0..WARM_UP + MEASURED {
        if k == WARM_UP {
            measuring.store(true, Ordering::Relaxed);
            COUNTING.with(|c| c.set(Side::Controller));
        }
        let state = ctrl
            .wait_for_state(Duration::from_secs(5))
            .unwrap()
            .expect("state");
        cmd.seq = k + 1;
        cmd.answers_seq = state.seq;
        cmd.stamp_ns = halc::contract::monotonic_now_ns();
        cmd.tau[0] = (k as f64 * 1e-3).sin();
        ctrl.publish_command(&cmd).unwrap();
        if k >= WARM_UP {
            round_trips += 1;
        }
    }
    // The answer to the last command, inside the counted region too.
    let last = ctrl
        .wait_for_state(Duration::from_secs(5))
        .unwrap()
        .expect("last answer");
    COUNTING.with(|c| c.set(Side::None));
    measuring.store(false, Ordering::Relaxed);
    let controller = (
        CONTROLLER.allocs.load(Ordering::Relaxed),
        CONTROLLER.frees.load(Ordering::Relaxed),
    );
    stop.store(true, Ordering::Relaxed);
    let (stats, counted_steps) = server.join().unwrap();
    let drive = (
        DRIVE.allocs.load(Ordering::Relaxed),
        DRIVE.frees.load(Ordering::Relaxed),
    );

    println!(
        "{round_trips} measured round trips: controller {} allocations / {} frees; drive {} \
         allocations / {} frees over {counted_steps} lockstep steps",
        controller.0, controller.1, drive.0, drive.1
    );
    assert_eq!(round_trips, MEASURED);
    assert_eq!(last.last_command_seq, WARM_UP + MEASURED);
    assert_eq!(stats.commands, WARM_UP + MEASURED);
    assert_eq!(stats.out_of_sequence_commands, 0);
    // The step taking the first measured command may have begun before the window opened
    // (the controller opens it while the drive already waits), so one step can go uncounted.
    assert!(
        counted_steps + 1 >= MEASURED,
        "the drive was measured for {counted_steps} steps"
    );
    assert_eq!(
        controller,
        (0, 0),
        "controller wait + read + write + notify allocated"
    );
    assert_eq!(drive, (0, 0), "drive server step allocated");
}

#[test]
fn free_running_ticks_with_a_polling_controller_never_allocate_or_free() {
    // Both endpoints on this thread: drive tick, controller receive + publish, per period.
    let robot = format!("t{}-noalloc-free", std::process::id());
    let endpoint = DriveEndpoint::create(&robot, &described(DriveClock::FreeRunning)).unwrap();
    let mut server = DriveServer::new(
        Integrator {
            q: [0.0; 2],
            qd: [0.0; 2],
        },
        endpoint,
    )
    .unwrap();
    let mut ctrl = ControllerEndpoint::open(&robot).unwrap();
    let mut cmd = TorqueCommand::enabled(&[0.2, 0.0]).unwrap();
    let mut answered = 0u64;
    for k in 0..WARM_UP + MEASURED {
        if k == WARM_UP {
            COUNTING.with(|c| c.set(Side::FreeRunning));
        }
        server.tick(k * 1_000_000).unwrap();
        if let Some(state) = ctrl.receive_state().unwrap() {
            cmd.seq = k + 1;
            cmd.answers_seq = state.seq;
            ctrl.publish_command(&cmd).unwrap();
            answered += 1;
        }
    }
    COUNTING.with(|c| c.set(Side::None));
    let allocs = FREE_RUNNING.allocs.load(Ordering::Relaxed);
    let frees = FREE_RUNNING.frees.load(Ordering::Relaxed);
    println!("{MEASURED} free-running periods: {allocs} allocations / {frees} frees");
    assert_eq!(answered, WARM_UP + MEASURED, "every tick's state was read");
    assert_eq!(server.stats().missed_periods, 0);
    assert_eq!((allocs, frees), (0, 0));
}
