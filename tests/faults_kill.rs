//! SIGKILL of either process mid-run (issue 7, rows 1 and 2): the survivor detects it, goes
//! safe (torque off), finalises its log and says why. Detection is checked in cycles and stamps
//! read from the logs, never against the wall clock of the test.

use std::time::Duration;

use crate::faults_support::*;
use halc::config::PlantClock;
use halc::contract::StatusWord;
use halc::record::{cycle_flags, ControllerCycleRecord, EventCode, PlantCycleRecord};

/// The record after which the controller saw no fresh state again, and the stale run after it.
fn last_fresh(records: &[ControllerCycleRecord]) -> (&ControllerCycleRecord, usize) {
    let i = records
        .iter()
        .rposition(|r| r.flags & cycle_flags::STALE == 0)
        .expect("some fresh cycle");
    (&records[i], records.len() - 1 - i)
}

#[test]
fn a_sigkilled_plant_is_detected_within_state_timeout_cycles_and_the_controller_stops_safely() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("kplant");
    let mut config = robust_config(&robot);
    config.control_loop.state_timeout_cycles = 100;
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, "kp", &[]);
    let mut run = spawn_run(dir.path(), &cfg, "kp", &["--json"]);
    wait_for_cycles(&controller_log(dir.path(), "kp"), 1_000, &mut run);

    plant.signal(libc::SIGKILL);
    plant.wait(SOON);
    let status = run.wait(SOON);
    assert_eq!(status.code(), Some(1), "{}", run.output());

    let log = complete_log(&controller_log(dir.path(), "kp"));
    let records = log.controller_cycles().unwrap();
    let (fresh, stale_after) = last_fresh(&records);
    let stop_k = records.last().unwrap().cycle;
    // Stopped at the first cycle that was state_timeout slots (skipped slots count) after the
    // last fresh state, and every cycle in between was stale.
    assert!(stale_after >= 1);
    assert!(
        stop_k - fresh.cycle >= 100,
        "stopped {} cycles after the last state",
        stop_k - fresh.cycle
    );
    let before_stop = &records[records.len() - 2];
    assert!(
        before_stop.cycle - fresh.cycle < 100,
        "the cycle before the stop ({}) had already reached the timeout",
        before_stop.cycle
    );
    let detect_ms = (records.last().unwrap().wake_ns - fresh.wake_ns) as f64 / 1e6;
    println!(
        "plant SIGKILL detected {} cycles ({detect_ms:.1} ms) after the last fresh state",
        stop_k - fresh.cycle
    );

    // The message names the cause and the cycle, on stderr, in the JSON and in the log.
    let err = run.stderr();
    let cycles = stop_k - fresh.cycle;
    let expected = format!(
        "no fresh joint state for {cycles} cycles ({cycles} ms) at cycle {stop_k}; the drive is \
         gone"
    );
    assert!(err.contains(&expected), "{expected:?} in\n{err}");
    let json: serde_json::Value = serde_json::from_str(&run.stdout()).expect("--json output");
    assert_eq!(json["stop"]["kind"], "state_timeout");
    assert_eq!(json["stop"]["k"], stop_k);
    assert_eq!(json["stop"]["drive_alive"], false);
    assert_eq!(json["stop"]["cycles"], cycles);
    assert_eq!(json["fault"]["kind"], "state_timeout");
    let ev = find_event(
        &log,
        EventCode::PeerDead,
        &format!("state timeout at cycle {stop_k}"),
    );
    assert_eq!(ev.cycle, stop_k);
    let off = find_event(&log, EventCode::Other, "torque-off sent");
    assert_eq!(off.cycle, stop_k);
}

#[test]
fn a_plant_sigkilled_under_halc_launch_fast_stops_the_controller_naming_the_signal() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("klaunch");
    let mut config = robust_config(&robot);
    config.control_loop.state_timeout_cycles = 50;
    config.run.duration_s = 3_000.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, "kl", &["--fast"]);
    wait_for_cycles(&controller_log(dir.path(), "kl"), 2_000, &mut launch);
    let plant_pid = child_pid(launch.pid()).expect("halc launch has its plant-sim child");

    // SAFETY: kill(2) of the plant-sim child of our child.
    unsafe { libc::kill(plant_pid, libc::SIGKILL) };
    let status = launch.wait(SOON);
    assert_eq!(status.code(), Some(1), "{}", launch.output());
    let err = launch.stderr();
    assert!(
        err.contains("error: plant-sim was killed by signal 9 (SIGKILL)"),
        "{err}"
    );
    assert!(err.contains("no fresh joint state"), "{err}");
    assert!(err.contains("the drive is gone"), "{err}");

    let log = complete_log(&controller_log(dir.path(), "kl"));
    let records = log.controller_cycles().unwrap();
    let (fresh, stale_after) = last_fresh(&records);
    // Fast mode: one bounded wait (max(state_timeout periods, 500 ms)) without a state ends it.
    assert_eq!(stale_after, 1, "one stale cycle in fast mode");
    let stop_k = records.last().unwrap().cycle;
    assert_eq!(stop_k, fresh.cycle + 1);
    assert!(
        err.contains(&format!("(500 ms) at cycle {stop_k}")),
        "{err}"
    );
    find_event(&log, EventCode::PeerDead, &format!("cycle {stop_k}"));
    find_event(&log, EventCode::Other, "torque-off sent");
    // The killed plant's log is not finalised but readable up to its last chunk.
    let plant = halc::record::LogReader::open(plant_log(dir.path(), "kl")).unwrap();
    assert!(!plant.report().complete);
    assert!(!plant.plant_cycles().unwrap().is_empty());
}

/// The first record with `WATCHDOG_TRIPPED`, the last record with a fresh command before it, and
/// the watchdog latency between their stamps [ms].
fn watchdog_trip(records: &[PlantCycleRecord]) -> (&PlantCycleRecord, &PlantCycleRecord, f64) {
    let trip_i = records
        .iter()
        .position(|r| r.status.intersects(StatusWord::WATCHDOG_TRIPPED))
        .expect("a record with WATCHDOG_TRIPPED");
    let cmd = records[..trip_i]
        .iter()
        .rev()
        .find(|r| r.fresh_command)
        .expect("a command before the trip");
    let trip = &records[trip_i];
    (
        cmd,
        trip,
        trip.stamp_ns.saturating_sub(cmd.stamp_ns) as f64 / 1e6,
    )
}

fn sigkilled_controller_trips_the_watchdog(clock: PlantClock, tag: &str) {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot(tag);
    let mut config = robust_config(&robot);
    config.plant.watchdog_ms = 250;
    config.plant.clock = clock;
    if clock == PlantClock::Realtime {
        // A free-running plant holds a late command's torque (zero-order hold): a controller
        // that skips many slots (normal scheduling on a loaded machine) can destabilise the arm
        // until the safety limits stop it. Run both loops as deployed, SCHED_FIFO.
        for rt in [&mut config.rt, &mut config.plant.rt] {
            rt.scheduler = halc::config::Scheduler::Fifo;
        }
    }
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let run_args: &[&str] = match clock {
        PlantClock::Lockstep => &["--fast"],
        PlantClock::Realtime => &[],
    };
    let mut run = spawn_run(dir.path(), &cfg, tag, run_args);
    wait_for_cycles(&controller_log(dir.path(), tag), 1_000, &mut run);

    run.signal(libc::SIGKILL);
    run.wait(SOON);
    // Let the watchdog trip (and a realtime plant run on), then stop the plant in order.
    std::thread::sleep(Duration::from_millis(1_500));
    assert!(plant.running(), "{}", plant.output());
    plant.signal(libc::SIGTERM);
    let status = plant.wait(SOON);
    assert_eq!(status.code(), Some(0), "{}", plant.output());

    let log = complete_log(&plant_log(dir.path(), tag));
    let records = log.plant_cycles().unwrap();
    let (cmd, trip, latency_ms) = watchdog_trip(&records);
    println!("{tag}: watchdog tripped {latency_ms:.1} ms after the last command (watchdog_ms 250)");
    assert!(
        latency_ms >= 250.0 - 1.0,
        "tripped after {latency_ms} ms, before watchdog_ms"
    );
    // The plant checks at least every 5 ms (lockstep) or every period (realtime); the margin is
    // for a loaded machine only.
    assert!(
        latency_ms < 250.0 + 1_000.0,
        "tripped {latency_ms} ms after the last command"
    );
    let safe = StatusWord::WATCHDOG_TRIPPED | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    assert!(trip.status.contains(safe), "status {:#x}", trip.status);
    assert!(trip.seq > cmd.seq);
    // Every record after the trip is safe: the fault bit stays latched, torque stays off. (The
    // lockstep trip state and the final STOPPING state advance nothing, so their tau_applied is
    // still the torque of the last integrated period; every period integrated after the trip
    // applies zero.)
    let after: Vec<_> = records.iter().filter(|r| r.seq >= trip.seq).collect();
    for r in &after {
        assert!(
            r.status.contains(safe),
            "seq {} status {:#x}",
            r.seq,
            r.status
        );
        let advanced = r.seq > trip.seq || clock == PlantClock::Realtime;
        if advanced && !r.status.intersects(StatusWord::STOPPING) {
            assert_eq!(&r.tau_applied[..2], &[0.0, 0.0], "seq {}", r.seq);
        }
    }
    if clock == PlantClock::Realtime {
        assert!(after.len() > 100, "the realtime plant ran on, safe");
    }
    let last = records.last().unwrap();
    assert!(
        last.status.intersects(StatusWord::STOPPING),
        "the last record is the STOPPING state"
    );
    let ev = find_event(&log, EventCode::WatchdogTrip, "watchdog");
    assert_eq!(ev.cycle, trip.seq);
    let summary = plant_summary(&log);
    assert_eq!(summary["watchdog_trips"], 1);
    assert_eq!(summary["stop_reason"], "signal");
}

#[test]
fn a_sigkilled_controller_trips_the_lockstep_plant_watchdog_within_watchdog_ms() {
    sigkilled_controller_trips_the_watchdog(PlantClock::Lockstep, "kctl-ls");
}

#[test]
fn a_sigkilled_controller_trips_the_realtime_plant_watchdog_within_watchdog_ms() {
    sigkilled_controller_trips_the_watchdog(PlantClock::Realtime, "kctl-rt");
}

/// `plant-sim --exit-with-controller`: a SIGKILLed controller leaves its command writer
/// registered; plant-sim notices the dead node once the commands stop (off the serving
/// thread), stops in order (torque off, log finalised) and exits 0.
#[test]
fn plant_sim_with_exit_with_controller_exits_in_order_after_its_controller_is_sigkilled() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "kexit";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    config.plant.watchdog_ms = 200;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &["--exit-with-controller"]);
    // `--fast`: nothing else in plant-sim then happens to clean the dead node up.
    let mut run = spawn_run(dir.path(), &cfg, tag, &["--fast"]);
    wait_for_cycles(&controller_log(dir.path(), tag), 500, &mut run);
    run.signal(libc::SIGKILL);
    run.wait(SOON);
    let status = plant.wait(SOON);
    assert_eq!(status.code(), Some(0), "{}", plant.output());
    let log = complete_log(&plant_log(dir.path(), tag));
    assert_eq!(plant_summary(&log)["stop_reason"], "controller-left");
    find_event(&log, EventCode::StopRequested, "controller left");
    let last = log.plant_cycles().unwrap().last().copied().unwrap();
    assert!(last
        .status
        .contains(StatusWord::STOPPING | StatusWord::TORQUE_OFF));
}

/// A watchdog trip is logged on plant-sim's stderr when it happens (once per trip, from the
/// monitor thread), not only counted in the summary.
#[test]
fn a_watchdog_trip_is_logged_on_plant_sims_stderr_when_it_happens() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "ktrip";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    config.plant.watchdog_ms = 200;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = spawn_run(dir.path(), &cfg, tag, &[]);
    wait_for_cycles(&controller_log(dir.path(), tag), 500, &mut run);
    run.signal(libc::SIGKILL);
    run.wait(SOON);
    // Still running (no --exit-with-controller): the line comes while it serves.
    wait_until("plant-sim logs the watchdog trip", SOON, || {
        plant.stderr().contains("watchdog tripped")
    });
    assert!(plant.running(), "{}", plant.output());
    std::thread::sleep(Duration::from_millis(300));
    plant.signal(libc::SIGINT);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    assert_eq!(
        plant.stderr().matches("watchdog tripped").count(),
        1,
        "{}",
        plant.output()
    );
    let log = complete_log(&plant_log(dir.path(), tag));
    assert_eq!(plant_summary(&log)["watchdog_trips"], 1);
}
