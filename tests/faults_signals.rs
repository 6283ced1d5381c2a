//! SIGINT / SIGTERM to `halc launch`, `halc run` and plant-sim (issue 7, row 3): both processes
//! stop in order (torque off first, then the logs are finalised), exit 0; a second signal forces
//! a quick exit (130) that still leaves the log readable.

use std::time::Duration;

use crate::faults_support::*;
use halc::contract::StatusWord;
use halc::record::{cycle_flags, EventCode, LogReader};

/// The controller's last command was torque-off, the plant applied it, and the plant's last
/// record is its own orderly STOPPING state.
fn assert_stopped_in_order(controller: &LogReader, plant: &LogReader) {
    let off = find_event(controller, EventCode::Other, "torque-off sent");
    let records = plant.plant_cycles().unwrap();
    let last = records.last().expect("plant records");
    let stopping = StatusWord::STOPPING | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    assert!(last.status.contains(stopping), "status {:#x}", last.status);
    assert!(
        !last.status.intersects(StatusWord::FAULT_MASK),
        "no fault on the way out"
    );
    let applied = records
        .iter()
        .rev()
        .find(|r| r.fresh_command)
        .expect("a record with a command");
    assert!(
        off.text().contains(&format!(
            "torque-off sent: command {} ",
            applied.command_seq
        )),
        "the plant's last applied command {} is the torque-off: {:?}",
        applied.command_seq,
        off.text()
    );
    let safe = StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    assert!(
        applied.status.contains(safe),
        "status {:#x}",
        applied.status
    );
    assert_eq!(&applied.tau_applied[..2], &[0.0, 0.0]);
    let summary = plant_summary(plant);
    assert_eq!(summary["watchdog_trips"], 0, "the controller stopped first");
    assert_eq!(summary["stop_reason"], "signal");
    find_event(plant, EventCode::StopRequested, "stop requested (signal)");
}

fn signal_to_launch_stops_both_in_order(sig: i32, tag: &str) {
    let dir = tempfile::tempdir().unwrap();
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, tag, &[]);
    wait_for_cycles(&controller_log(dir.path(), tag), 500, &mut launch);
    launch.signal(sig);
    let status = launch.wait(SOON);
    assert_eq!(status.code(), Some(0), "{}", launch.output());
    assert!(
        launch.stdout().contains("stop: stopped by signal at cycle"),
        "{}",
        launch.output()
    );
    let controller = complete_log(&controller_log(dir.path(), tag));
    let plant = complete_log(&plant_log(dir.path(), tag));
    find_event(
        &controller,
        EventCode::StopRequested,
        "stopped by signal at cycle",
    );
    assert_stopped_in_order(&controller, &plant);
}

#[test]
fn sigint_to_halc_launch_stops_both_processes_in_order_with_complete_logs() {
    signal_to_launch_stops_both_in_order(libc::SIGINT, "int-l");
}

#[test]
fn sigterm_to_halc_launch_stops_both_processes_in_order_with_complete_logs() {
    signal_to_launch_stops_both_in_order(libc::SIGTERM, "term-l");
}

#[test]
fn sigterm_to_halc_run_then_sigint_to_plant_sim_stops_both_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "term-r";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = spawn_run(dir.path(), &cfg, tag, &[]);
    wait_for_cycles(&controller_log(dir.path(), tag), 500, &mut run);
    run.signal(libc::SIGTERM);
    assert_eq!(run.wait(SOON).code(), Some(0), "{}", run.output());
    // The plant, now disabled by the torque-off, stays up (and safe) until it is told to stop.
    std::thread::sleep(Duration::from_millis(500));
    assert!(plant.running(), "{}", plant.output());
    plant.signal(libc::SIGINT);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    let controller = complete_log(&controller_log(dir.path(), tag));
    let plant_log = complete_log(&plant_log(dir.path(), tag));
    assert_stopped_in_order(&controller, &plant_log);
}

#[test]
fn sigterm_to_plant_sim_under_halc_run_ends_the_run_in_order_with_exit_0() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "term-p";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = spawn_run(dir.path(), &cfg, tag, &["--fast"]);
    wait_for_cycles(&controller_log(dir.path(), tag), 1_000, &mut run);
    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    assert_eq!(run.wait(SOON).code(), Some(0), "{}", run.output());
    assert!(
        run.stdout()
            .contains("stop: the drive stopped in order (STOPPING in state"),
        "{}",
        run.output()
    );
    let controller = complete_log(&controller_log(dir.path(), tag));
    let plant_log = complete_log(&plant_log(dir.path(), tag));
    let ev = find_event(
        &controller,
        EventCode::StopRequested,
        "the drive stopped in order",
    );
    // The controller stopped at its last recorded cycle: the one that took the STOPPING state
    // (recorded with its state and timing, flag FAULT, nothing computed or sent).
    let records = controller.controller_cycles().unwrap();
    let last = records.last().unwrap();
    assert_eq!(ev.cycle, last.cycle);
    assert_ne!(last.flags & cycle_flags::FAULT, 0);
    assert!(last.state_status.intersects(StatusWord::STOPPING));
    let summary = plant_summary(&plant_log);
    assert_eq!(summary["stop_reason"], "signal");
    assert_eq!(summary["watchdog_trips"], 0);
}

#[test]
fn a_second_signal_to_halc_launch_exits_at_once_and_both_logs_stay_readable() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "twice-l";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, tag, &[]);
    wait_for_cycles(&controller_log(dir.path(), tag), 500, &mut launch);
    let plant_pid = child_pid(launch.pid()).expect("plant-sim child");
    // Two different signals, so the kernel cannot merge them into one.
    launch.signal(libc::SIGINT);
    launch.signal(libc::SIGTERM);
    let status = launch.wait(SOON);
    assert_eq!(status.code(), Some(130), "{}", launch.output());
    // The controller log is readable up to its last written chunk.
    let controller = LogReader::open(controller_log(dir.path(), tag)).unwrap();
    assert!(controller.controller_cycles().unwrap().len() >= 400);
    // plant-sim got SIGUSR1 from the kernel when its parent died (PR_SET_PDEATHSIG) and stopped
    // in order: torque off, log finalised. No orphan is left holding the robot's services.
    wait_until("plant-sim exits after halc launch", SOON, || {
        !pid_alive(plant_pid)
    });
    let plant = complete_log(&plant_log(dir.path(), tag));
    assert_eq!(plant_summary(&plant)["stop_reason"], "signal");
    let last = plant.plant_cycles().unwrap().last().copied().unwrap();
    let stopping = StatusWord::STOPPING | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    assert!(
        last.status.contains(stopping),
        "the plant ended with torque off"
    );
}

#[test]
fn a_second_signal_to_plant_sim_exits_at_once_and_its_log_stays_readable() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "twice-p";
    let config = robust_config(&unique_robot(tag));
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = spawn_run(dir.path(), &cfg, tag, &["--fast"]);
    wait_for_cycles(&plant_log(dir.path(), tag), 500, &mut plant);
    plant.signal(libc::SIGINT);
    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait(SOON).code(), Some(130), "{}", plant.output());
    assert!(plant.stderr().contains("second signal, exiting at once"));
    let log = LogReader::open(plant_log(dir.path(), tag)).unwrap();
    assert!(!log.plant_cycles().unwrap().is_empty());
    // The controller stops safely on its own: on the STOPPING state if the first signal got
    // that far (exit 0), else on the state timeout (exit 1). Either way its log is complete.
    let code = run.wait(SOON).code();
    match code {
        Some(0) => assert!(run.stdout().contains("the drive stopped in order")),
        Some(1) => assert!(
            run.stderr().contains("no fresh joint state"),
            "{}",
            run.output()
        ),
        other => panic!("halc run exited with {other:?}\n{}", run.output()),
    }
    complete_log(&controller_log(dir.path(), tag));
}

/// `halc launch --fast` waits for the drive in the event listener; a SIGINT / SIGTERM that
/// lands in that wait (EINTR, before the signal thread has set the stop flag) is the requested
/// stop too: exit 0, every time (it used to be `IPC failure ... wait interrupted by a signal`,
/// exit 1, in about half the tries). Every other try stalls plant-sim (SIGSTOP) first, so
/// that the signal surely lands in the controller's wait; plant-sim resumes after it.
#[test]
fn sigint_or_sigterm_to_halc_launch_fast_is_a_clean_stop_every_time() {
    for i in 0..8 {
        let sig = if i % 2 == 0 {
            libc::SIGINT
        } else {
            libc::SIGTERM
        };
        let dir = tempfile::tempdir().unwrap();
        let tag = format!("fsig{i}");
        let mut config = robust_config(&unique_robot(&tag));
        config.run.duration_s = 600.0;
        let cfg = write(dir.path(), "cfg", &config);
        let mut launch = spawn_launch(dir.path(), &cfg, &tag, &["--fast"]);
        wait_for_cycles(&controller_log(dir.path(), &tag), 300, &mut launch);
        let stalled = (i % 4 >= 2).then(|| child_pid(launch.pid()).expect("plant-sim child"));
        if let Some(plant) = stalled {
            // SAFETY: kill(2) on the test's own grandchild.
            unsafe { libc::kill(plant, libc::SIGSTOP) };
            std::thread::sleep(Duration::from_millis(50));
        }
        launch.signal(sig);
        if let Some(plant) = stalled {
            std::thread::sleep(Duration::from_millis(50));
            // SAFETY: as above.
            unsafe { libc::kill(plant, libc::SIGCONT) };
        }
        let status = launch.wait(SOON);
        assert_eq!(status.code(), Some(0), "try {i}: {}", launch.output());
        assert!(
            launch.stdout().contains("stop: stopped by signal at cycle"),
            "try {i}: {}",
            launch.output()
        );
        let controller = complete_log(&controller_log(dir.path(), &tag));
        find_event(&controller, EventCode::StopRequested, "stopped by signal");
    }
}

/// A 0.5 s SIGSTOP of the controller, longer than the plant's watchdog: on SIGCONT the first
/// cycle skips the slots of the stall and stops on the drive's WATCHDOG_TRIPPED. Every slot up
/// to and including that stop cycle is run or counted as skipped, in the JSON summary and in
/// the log alike (the stop cycle's own skipped slots used to vanish: ~500 slots missing).
#[test]
fn a_sigstopped_controller_accounts_for_every_slot_of_the_stall() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "stop-c";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    config.plant.watchdog_ms = 100;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, tag, &["--json"]);
    wait_for_cycles(&controller_log(dir.path(), tag), 1_000, &mut launch);
    launch.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(500));
    launch.signal(libc::SIGCONT);
    assert_eq!(launch.wait(SOON).code(), Some(1), "{}", launch.output());
    assert!(
        launch.stderr().contains("WATCHDOG_TRIPPED"),
        "{}",
        launch.output()
    );
    let json: serde_json::Value = serde_json::from_str(launch.stdout().trim())
        .unwrap_or_else(|e| panic!("{e}\n{}", launch.output()));
    let stop_k = json["stop"]["k"].as_u64().expect("stop.k");
    let cycles = json["timing"]["cycles"].as_u64().unwrap();
    let skipped = json["timing"]["skipped"].as_u64().unwrap();
    assert_eq!(
        cycles + skipped,
        stop_k + 1,
        "slots 0..={stop_k}: {cycles} run + {skipped} skipped\n{}",
        launch.output()
    );
    let log = complete_log(&controller_log(dir.path(), tag));
    let records = log.controller_cycles().unwrap();
    let logged_skips: u64 = records.iter().map(|r| u64::from(r.skipped_before)).sum();
    assert_eq!(records.len() as u64, cycles, "one record per cycle run");
    assert_eq!(logged_skips, skipped, "the log counts the same skips");
    assert!(log.report().gaps.is_empty(), "{:?}", log.report().gaps);
    // The stop cycle is the last record: the state it judged, and the stall before it
    // (>= 300 slots of the 500 ms, generous against scheduling noise).
    let last = records.last().unwrap();
    assert_eq!(last.cycle, stop_k);
    assert_ne!(last.flags & cycle_flags::FAULT, 0);
    assert!(last.state_status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert!(
        last.skipped_before >= 300,
        "skipped {}",
        last.skipped_before
    );
}

/// SIGSTOP of plant-sim (lockstep), then SIGCONT: the plant applies the command that waited
/// for it instead of tripping its watchdog. Twice: the run's next command (the run goes on),
/// and the controller's TORQUE_OFF sent while the plant was stopped (the controller was
/// stopped by SIGINT meanwhile, exit 0).
#[test]
fn a_plant_resuming_after_sigstop_applies_the_waiting_command_instead_of_tripping() {
    let dir = tempfile::tempdir().unwrap();
    let tag = "stop-p";
    let mut config = robust_config(&unique_robot(tag));
    config.run.duration_s = 600.0;
    config.plant.watchdog_ms = 250;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = spawn_run(dir.path(), &cfg, tag, &["--fast"]);
    let log = controller_log(dir.path(), tag);
    wait_for_cycles(&log, 1_000, &mut run);
    plant.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(600));
    plant.signal(libc::SIGCONT);
    let before = log_cycles(&log);
    wait_for_cycles(&log, before + 1_000, &mut run);
    assert!(run.running(), "{}", run.output());
    plant.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(100));
    run.signal(libc::SIGINT);
    let status = run.wait(SOON);
    std::thread::sleep(Duration::from_millis(400));
    plant.signal(libc::SIGCONT);
    assert_eq!(status.code(), Some(0), "{}", run.output());
    // Give the plant time to take the torque-off, then past its watchdog.
    std::thread::sleep(Duration::from_millis(500));
    plant.signal(libc::SIGINT);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    let controller = complete_log(&log);
    let plant_log = complete_log(&plant_log(dir.path(), tag));
    assert_stopped_in_order(&controller, &plant_log);
}

/// A signal while `halc run` still waits for its drive (none is running) is a clean stop: exit 0
/// at once, not after the drive timeout and not as an error.
#[test]
fn sigint_or_sigterm_while_halc_run_waits_for_its_drive_is_a_clean_stop() {
    for (sig, tag) in [(libc::SIGINT, "wait-int"), (libc::SIGTERM, "wait-term")] {
        let dir = tempfile::tempdir().unwrap();
        let config = robust_config(&unique_robot(tag));
        let cfg = write(dir.path(), "cfg", &config);
        let mut run = spawn_run(dir.path(), &cfg, tag, &[]);
        std::thread::sleep(Duration::from_millis(500));
        assert!(run.running(), "{}", run.output());
        let sent = std::time::Instant::now();
        run.signal(sig);
        assert_eq!(run.wait(SOON).code(), Some(0), "{}", run.output());
        assert!(
            sent.elapsed() < Duration::from_secs(10),
            "{:?}",
            sent.elapsed()
        );
        assert!(
            run.output()
                .contains("stopped by signal while waiting for the drive"),
            "{}",
            run.output()
        );
    }
}
