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
//! The harness's counting allocator (`alloc_support`) counts only on threads that armed it (a
//! const-initialised thread-local, so reading it never allocates itself); the drive thread
//! reports its own counts when it ends.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use halc::contract::{
    ControllerEndpoint, DriveClock, DriveDescription, DriveEndpoint, TorqueCommand,
};
use halc::drive::{CycleTime, Drive, DriveFault, DriveServer};

use crate::alloc_support;

/// (allocations, frees) this thread counted since `since`.
fn counted_since(since: (u64, u64)) -> (u64, u64) {
    let now = alloc_support::counts();
    (now.0 - since.0, now.1 - since.1)
}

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
        let before = alloc_support::counts();
        while !flag.load(Ordering::Relaxed) {
            let counting = drive_measuring.load(Ordering::Relaxed);
            alloc_support::arm(counting);
            server.lockstep_step(Duration::from_millis(20)).unwrap();
            alloc_support::arm(false);
            if counting {
                counted_steps += 1;
            }
        }
        (server.stats(), counted_steps, counted_since(before))
    });
    ready_rx.recv_timeout(Duration::from_secs(5)).unwrap();

    let mut ctrl = ControllerEndpoint::wait_for_drive(&robot, Duration::from_secs(5)).unwrap();
    let mut cmd = TorqueCommand::enabled(&[0.1, -0.1]).unwrap();
    let mut round_trips = 0u64;
    let mut before = (0, 0);
    for k in 0..WARM_UP + MEASURED {
        if k + 1 == WARM_UP {
            // One command early: the drive reads the flag before it waits for a command, so
            // only a flag set before command WARM_UP - 1 is published is sure to be seen by the
            // step that serves command WARM_UP (set later, that step could go uncounted).
            measuring.store(true, Ordering::Relaxed);
        }
        if k == WARM_UP {
            before = alloc_support::counts();
            alloc_support::arm(true);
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
    alloc_support::arm(false);
    measuring.store(false, Ordering::Relaxed);
    let controller = counted_since(before);
    stop.store(true, Ordering::Relaxed);
    let (stats, counted_steps, drive) = server.join().unwrap();

    println!(
        "{round_trips} measured round trips: controller {} allocations / {} frees; drive {} \
         allocations / {} frees over {counted_steps} lockstep steps",
        controller.0, controller.1, drive.0, drive.1
    );
    assert_eq!(round_trips, MEASURED);
    assert_eq!(last.last_command_seq, WARM_UP + MEASURED);
    assert_eq!(stats.commands, WARM_UP + MEASURED);
    assert_eq!(stats.out_of_sequence_commands, 0);
    // The drive's window opens one command early (see above), so every measured step counts.
    assert!(
        counted_steps >= MEASURED,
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
    let mut before = (0, 0);
    for k in 0..WARM_UP + MEASURED {
        if k == WARM_UP {
            before = alloc_support::counts();
            alloc_support::arm(true);
        }
        server.tick(k * 1_000_000).unwrap();
        if let Some(state) = ctrl.receive_state().unwrap() {
            cmd.seq = k + 1;
            cmd.answers_seq = state.seq;
            ctrl.publish_command(&cmd).unwrap();
            answered += 1;
        }
    }
    alloc_support::arm(false);
    let (allocs, frees) = counted_since(before);
    println!("{MEASURED} free-running periods: {allocs} allocations / {frees} frees");
    assert_eq!(answered, WARM_UP + MEASURED, "every tick's state was read");
    assert_eq!(server.stats().missed_periods, 0);
    assert_eq!((allocs, frees), (0, 0));
}
