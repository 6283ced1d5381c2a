//! Steady-state allocation check of the contract: after warm-up, thousands of round trips
//! between a controller thread and a drive-server thread.
//!
//! Finding pinned here: receiving, waiting (event listener) and notifying never allocate; a
//! publish allocates exactly one small heap block inside iceoryx2 0.10 and frees it on send:
//! `Publisher::loan_uninit` -> `SampleMutUninit::new` -> `ChunkMutSharedState::new` ->
//! `SingleThreaded::new` -> `Rc::new` (iceoryx2-0.10.0/src/port/details/
//! chunk_mut_shared_state.rs:102, iceoryx2-cal-0.10.0/src/arc_sync_policy/single_threaded.rs:69).
//! Every publisher loan path (`send_copy`, `loan`, `loan_uninit`, `loan_slice*`) goes through it.
//! If an iceoryx2 upgrade removes it, the exact-count assertions below fail: update them to 0.
//!
//! A counting global allocator counts allocations only on threads that switched counting on
//! (a const-initialised thread-local, so reading it never allocates itself).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use halc::contract::{ControllerEndpoint, DriveEndpoint, TorqueCommand};
use halc::drive::{Drive, DriveServer, DriveServerConfig};

struct Counting;

static CONTROLLER_ALLOCS: AtomicU64 = AtomicU64::new(0);
static CONTROLLER_PUBLISH_ALLOCS: AtomicU64 = AtomicU64::new(0);
static DRIVE_ALLOCS: AtomicU64 = AtomicU64::new(0);

#[derive(Clone, Copy, PartialEq)]
enum Side {
    None,
    Controller,
    ControllerPublish,
    Drive,
}

thread_local! {
    static COUNTING: Cell<Side> = const { Cell::new(Side::None) };
}

fn count() {
    let side = COUNTING.try_with(|c| c.get()).unwrap_or(Side::None);
    match side {
        Side::Controller => CONTROLLER_ALLOCS.fetch_add(1, Ordering::Relaxed),
        Side::ControllerPublish => CONTROLLER_PUBLISH_ALLOCS.fetch_add(1, Ordering::Relaxed),
        Side::Drive => DRIVE_ALLOCS.fetch_add(1, Ordering::Relaxed),
        Side::None => 0,
    };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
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
    fn name(&self) -> &str {
        "integrator"
    }
    fn dof(&self) -> usize {
        2
    }
    fn read_state(&mut self, q: &mut [f64], qd: &mut [f64]) {
        q.copy_from_slice(&self.q);
        qd.copy_from_slice(&self.qd);
    }
    fn apply_torque(&mut self, tau: &[f64], period_ns: u64) {
        let dt = period_ns as f64 * 1e-9;
        for ((q, qd), tau) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(tau) {
            *q += *qd * dt;
            *qd += tau * dt;
        }
    }
}

const WARM_UP: u64 = 500;
const MEASURED: u64 = 5_000;

#[test]
fn steady_state_receive_and_wait_never_allocate_and_a_publish_allocates_exactly_once_in_iceoryx2() {
    let robot = format!("t{}-noalloc", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let measuring = Arc::new(AtomicBool::new(false));
    let drive_measuring = measuring.clone();
    let flag = stop.clone();
    let r = robot.clone();
    let server = std::thread::spawn(move || {
        let endpoint = DriveEndpoint::create(&r).unwrap();
        let mut server = DriveServer::new(
            Integrator {
                q: [0.0; 2],
                qd: [0.0; 2],
            },
            endpoint,
            DriveServerConfig::new(1_000_000, 5_000, 100.0),
        )
        .unwrap();
        ready_tx.send(()).unwrap();
        // States published while counting: each publish costs the one iceoryx2 allocation.
        let mut published_while_counting = 0;
        let mut counting = false;
        while !flag.load(Ordering::Relaxed) {
            let before = server.stats().states_published;
            server.lockstep_step(Duration::from_millis(20)).unwrap();
            if counting {
                published_while_counting += server.stats().states_published - before;
            }
            counting = drive_measuring.load(Ordering::Relaxed);
            let side = if counting { Side::Drive } else { Side::None };
            COUNTING.with(|c| c.set(side));
        }
        COUNTING.with(|c| c.set(Side::None));
        (server.stats(), published_while_counting)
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
        COUNTING.with(|c| {
            if c.get() == Side::Controller {
                c.set(Side::ControllerPublish)
            }
        });
        ctrl.publish_command(&cmd).unwrap();
        COUNTING.with(|c| {
            if c.get() == Side::ControllerPublish {
                c.set(Side::Controller)
            }
        });
        if k >= WARM_UP {
            round_trips += 1;
        }
    }
    COUNTING.with(|c| c.set(Side::None));
    let controller_allocs = CONTROLLER_ALLOCS.load(Ordering::Relaxed);
    let publish_allocs = CONTROLLER_PUBLISH_ALLOCS.load(Ordering::Relaxed);
    // Let the drive answer the last command, then stop it.
    std::thread::sleep(Duration::from_millis(50));
    measuring.store(false, Ordering::Relaxed);
    std::thread::sleep(Duration::from_millis(50));
    let drive_allocs = DRIVE_ALLOCS.load(Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    let (stats, drive_published) = server.join().unwrap();

    println!(
        "{round_trips} measured round trips: controller wait/receive/stale-check allocations \
         {controller_allocs}, controller publish+notify allocations {publish_allocs}, drive \
         allocations {drive_allocs} for {drive_published} published states"
    );
    assert_eq!(round_trips, MEASURED);
    assert!(stats.commands >= WARM_UP + MEASURED);
    assert_eq!(
        controller_allocs, 0,
        "controller receive/wait allocated in steady state"
    );
    assert_eq!(
        publish_allocs, MEASURED,
        "iceoryx2 allocates exactly one Rc per published sample"
    );
    assert!(drive_published >= MEASURED - 2, "{drive_published}");
    assert_eq!(
        drive_allocs, drive_published,
        "drive server: only the one iceoryx2 allocation per published state"
    );
}
