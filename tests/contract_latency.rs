//! Measures the command -> state round trip (controller publishes a command, the lockstep drive
//! server advances and answers, the controller has the new state) with event wake-ups versus
//! sleep-polling at 1 ms on both sides. Prints the distribution; asserts only the accounting
//! (every command answered, in order), never a latency bound: the machine is shared.
//!
//! Run with `cargo test --test tests contract_latency -- --nocapture` to see the figures.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use halc::contract::{
    monotonic_now_ns, ControllerEndpoint, DriveClock, DriveDescription, DriveEndpoint,
    TorqueCommand, WaitStrategy,
};
use halc::drive::runner::LOCKSTEP_POLL;
use halc::drive::{CycleTime, Drive, DriveFault, DriveServer};

use crate::support;

struct Still;

impl Drive for Still {
    fn dof(&self) -> usize {
        2
    }
    fn read(&mut self, _: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q.fill(0.0);
        qd.fill(0.0);
        Ok(())
    }
    fn write(&mut self, _: &CycleTime, _tau: &[f64]) -> Result<(), DriveFault> {
        Ok(())
    }
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn measure(tag: &str, wait: WaitStrategy, round_trips: u64) -> Vec<Duration> {
    let robot = format!("t{}-latency-{tag}", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let (flag, r) = (stop.clone(), robot.clone());
    let server = std::thread::spawn(move || {
        let description = DriveDescription::builder("still", DriveClock::Lockstep)
            .period_ns(1_000_000)
            .watchdog_ms(5_000)
            .joints(&["a", "b"], &[10.0, 10.0])
            .build()
            .unwrap();
        let endpoint = DriveEndpoint::builder(&r)
            .wait_strategy(wait)
            .create(&description)
            .unwrap();
        let mut server = DriveServer::new(Still, endpoint).unwrap();
        ready_tx.send(()).unwrap();
        while !flag.load(Ordering::Relaxed) {
            server.lockstep_step(LOCKSTEP_POLL).unwrap();
        }
        server.shutdown(monotonic_now_ns(), false).unwrap();
        server.stats()
    });
    ready_rx.recv_timeout(Duration::from_secs(5)).unwrap();
    let mut ctrl = ControllerEndpoint::builder(&robot)
        .wait_strategy(wait)
        .open()
        .unwrap();
    let mut state = ctrl
        .wait_for_state(Duration::from_secs(5))
        .unwrap()
        .expect("state 0");
    let mut cmd = TorqueCommand::enabled(&[0.0, 0.0]).unwrap();
    let mut samples = Vec::with_capacity(round_trips as usize);
    for k in 0..round_trips {
        cmd.seq = k + 1;
        cmd.answers_seq = state.seq;
        let t0 = Instant::now();
        ctrl.publish_command(&cmd).unwrap();
        let next = ctrl
            .wait_for_state(Duration::from_secs(5))
            .unwrap()
            .expect("answer");
        samples.push(t0.elapsed());
        assert_eq!(next.seq, state.seq + 1);
        assert_eq!(next.last_command_seq, cmd.seq);
        state = next;
    }
    stop.store(true, Ordering::Relaxed);
    let stats = server.join().unwrap();
    assert_eq!(stats.commands, round_trips);
    samples.sort();
    println!(
        "{tag:>7}: {round_trips} round trips, median {:?}, p90 {:?}, p99 {:?}, max {:?}",
        percentile(&samples, 0.5),
        percentile(&samples, 0.9),
        percentile(&samples, 0.99),
        samples[samples.len() - 1]
    );
    samples
}

#[test]
fn round_trip_latency_with_events_and_with_polling_is_measured_and_every_command_answered() {
    let _timing = support::timing_lock();
    let events = measure("events", WaitStrategy::Events, 2_000);
    let polling = measure(
        "polling",
        WaitStrategy::Poll {
            interval: Duration::from_millis(1),
        },
        300,
    );
    assert_eq!(events.len(), 2_000);
    assert_eq!(polling.len(), 300);
}
