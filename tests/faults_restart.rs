//! Restart after SIGKILL (issue 7, row 4): after plant-sim, `halc run` or `halc launch` was
//! SIGKILLed, the next start with the same robot name runs normally, with no manual clean-up of
//! iceoryx2 resources.

use crate::faults_support::*;
use halc::record::EventCode;

/// A short run against the already running plant completes (exit 0, complete log).
fn assert_next_run_completes(dir: &std::path::Path, cfg: &std::path::Path, stem: &str) -> Proc {
    let mut run = spawn_run(dir, cfg, stem, &["--fast", "--duration", "1"]);
    let status = run.wait(SOON);
    assert_eq!(status.code(), Some(0), "{}", run.output());
    assert!(run.stdout().contains("stop: completed"), "{}", run.output());
    let log = complete_log(&controller_log(dir, stem));
    assert!(log.controller_cycles().unwrap().len() >= 1_000);
    run
}

#[test]
fn after_plant_sim_is_sigkilled_a_new_plant_sim_and_controller_run_normally() {
    let dir = tempfile::tempdir().unwrap();
    let config = robust_config(&unique_robot("rs-plant"));
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, "p1", &[]);
    let mut run = spawn_run(dir.path(), &cfg, "c1", &["--fast"]);
    wait_for_cycles(&controller_log(dir.path(), "c1"), 500, &mut run);
    plant.signal(libc::SIGKILL);
    plant.wait(SOON);
    assert_eq!(run.wait(SOON).code(), Some(1), "{}", run.output());

    // Same robot name, its dead node's publisher, ports and shared memory still around.
    let mut plant2 = spawn_plant(dir.path(), &cfg, "p2", &[]);
    assert_next_run_completes(dir.path(), &cfg, "c2");
    plant2.signal(libc::SIGTERM);
    assert_eq!(plant2.wait(SOON).code(), Some(0), "{}", plant2.output());
    complete_log(&plant_log(dir.path(), "p2"));
}

#[test]
fn after_halc_run_is_sigkilled_the_next_halc_run_resets_the_watchdog_fault_and_runs() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = robust_config(&unique_robot("rs-run"));
    config.plant.watchdog_ms = 200;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, "p", &[]);
    let mut run = spawn_run(dir.path(), &cfg, "c1", &["--fast"]);
    wait_for_cycles(&controller_log(dir.path(), "c1"), 500, &mut run);
    run.signal(libc::SIGKILL);
    run.wait(SOON);
    // The plant's watchdog trips and latches; the dead controller still holds the command
    // publisher slot until iceoryx2 cleans its node up.
    std::thread::sleep(std::time::Duration::from_millis(1_000));

    let run2 = assert_next_run_completes(dir.path(), &cfg, "c2");
    let err = run2.stderr();
    assert!(
        err.contains("the drive has latched faults WATCHDOG_TRIPPED from before this run; sending one FAULT_RESET"),
        "{err}"
    );
    let log = complete_log(&controller_log(dir.path(), "c2"));
    find_event(
        &log,
        EventCode::FaultReset,
        "drive had latched WATCHDOG_TRIPPED",
    );

    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    let plant_log = complete_log(&plant_log(dir.path(), "p"));
    let summary = plant_summary(&plant_log);
    assert_eq!(summary["watchdog_trips"], 1);
    assert_eq!(summary["fault_resets"], 1);
    find_event(&plant_log, EventCode::WatchdogTrip, "watchdog");
    find_event(&plant_log, EventCode::FaultReset, "fault reset");
}

#[test]
fn after_halc_launch_is_sigkilled_its_plant_sim_stops_in_order_and_the_next_launch_runs() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = robust_config(&unique_robot("rs-launch"));
    config.run.duration_s = 600.0;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, "l1", &[]);
    wait_for_cycles(&controller_log(dir.path(), "l1"), 500, &mut launch);
    let plant_pid = child_pid(launch.pid()).expect("plant-sim child");
    launch.signal(libc::SIGKILL);
    launch.wait(SOON);

    // No orphan: the kernel's parent-death signal (SIGUSR1) stops plant-sim in order.
    wait_until("the orphaned plant-sim exits", SOON, || {
        !pid_alive(plant_pid)
    });
    let plant = complete_log(&plant_log(dir.path(), "l1"));
    assert_eq!(plant_summary(&plant)["stop_reason"], "signal");

    let mut launch2 = spawn_launch(dir.path(), &cfg, "l2", &["--fast", "--duration", "1"]);
    let status = launch2.wait(SOON);
    assert_eq!(status.code(), Some(0), "{}", launch2.output());
    complete_log(&controller_log(dir.path(), "l2"));
    complete_log(&plant_log(dir.path(), "l2"));
}
