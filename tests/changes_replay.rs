//! Online changes in a real two-process lockstep run (the controller daemon in this process,
//! a real plant-sim, changes handed in by another thread as `halc ctl` does): the log records
//! each change at the cycle it was applied, `halc replay` reproduces the run bit for bit, and
//! `halc report`'s per-period summary equals `halc sim --changes` fed the schedule the log
//! says was applied.

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crate::support::*;
use halc::change::{AppliedChange, ChangeBuilder, ChangeRequest, ChangeSource};
use halc::config::{Config, Scheduler};
use halc::experiment::Experiment;
use halc::node::{change_channel, run_controller_with_changes, ControllerOptions};
use halc::record::{ControllerCycleRecord, LogReader};
use halc::trajectory::SwitchTime;

static LAST_CYCLE: AtomicU64 = AtomicU64::new(0);

fn note_cycle(record: &ControllerCycleRecord) {
    LAST_CYCLE.store(record.cycle, Ordering::Relaxed);
}

/// The schedule file of `changes`, each at its recorded trajectory time and switch times.
fn schedule_of(changes: &[AppliedChange]) -> String {
    let mut text = String::new();
    for c in changes {
        text.push_str(&format!("[[change]]\nat_s = {:?}\n", c.applied.t_s));
        if let Some(t) = c.entries.iter().find_map(|e| e.switch_at_s) {
            text.push_str(&format!("switch_at_s = {t:?}\n"));
        }
        text.push_str("[change.set]\n");
        for e in &c.entries {
            text.push_str(&format!("\"{}\" = {}\n", e.key, e.new));
        }
    }
    text
}

/// `halc sim --json --config config --changes <the schedule of changes>` (written in `dir`).
pub(crate) fn sim_of_schedule(
    dir: &std::path::Path,
    config: &std::path::Path,
    changes: &[AppliedChange],
) -> serde_json::Value {
    let schedule = dir.join("changes.toml");
    std::fs::write(&schedule, schedule_of(changes)).unwrap();
    let mut cmd = halc();
    cmd.args(["sim", "--json", "--config"])
        .arg(config)
        .arg("--changes")
        .arg(&schedule);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    json_stdout(&out)
}

#[test]
fn a_run_with_changes_is_logged_replays_bit_for_bit_and_equals_the_sim_of_its_schedule() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("changes");
    let config_path = write_config(dir.path(), "cfg", &robot, |c| {
        c.run.duration_s = 10.0;
        // In-process: no process-wide memory locking, no RT class needed.
        c.rt.lock_memory = false;
        c.rt.scheduler = Scheduler::Other;
    });
    let mut plant = Command::new(plant_sim_path())
        .arg("--config")
        .arg(&config_path)
        .arg("--no-record")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let config = Config::load(&config_path).unwrap();
    let experiment = Experiment::new(&config).unwrap();
    let log_path = dir.path().join("changes-controller.mcap");
    let options = ControllerOptions {
        experiment: experiment.clone(),
        config_toml: config.to_toml_string().unwrap(),
        log_path: Some(log_path.clone()),
        live: None,
        fast: true,
        drive_timeout: Duration::from_secs(20),
        status_line: false,
        cycle_hook: Some(note_cycle),
    };
    let (mut sender, inbox) = change_channel();
    let mut builder = ChangeBuilder::new(&experiment);
    let request = |assignments: &[&str]| {
        ChangeRequest::from_assignments(
            ChangeSource::Ctl,
            assignments,
            SwitchTime::NextPeriodBoundary,
        )
        .unwrap()
    };
    let plan = vec![
        (2_500, request(&["controller.k=[3.5, 3.5]"])),
        (
            4_200,
            request(&[
                r#"trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0, shape = "paper-q3"}]"#,
            ]),
        ),
        (
            7_000,
            request(&["controller.beta=0.6", "safety.qd_limit_rad_s=[20.0, 20.0]"]),
        ),
    ];
    let sending = std::thread::spawn(move || {
        let mut acks = Vec::new();
        for (after, request) in plan {
            while LAST_CYCLE.load(Ordering::Relaxed) < after && !sender.loop_gone() {
                std::thread::sleep(Duration::from_micros(100));
            }
            let change = builder.prepare(&request).unwrap();
            let id = change.id();
            sender.send(change).map_err(|(e, _)| e).unwrap();
            let ack = sender.wait_ack(id, Duration::from_secs(10)).unwrap();
            builder.commit(&ack);
            acks.push(ack);
        }
        acks
    });
    let stop = AtomicBool::new(false);
    let report = run_controller_with_changes(&options, &stop, Some(inbox)).unwrap();
    let acks = sending.join().unwrap();
    signal(&plant, libc::SIGTERM);
    let _ = wait_status(&mut plant, Duration::from_secs(10));
    assert!(report.stop.is_success(), "{:?}", report.stop);

    // The log: every change at the cycle the loop applied it, the switch at joint 2's next
    // 3 s boundary after it.
    let log = LogReader::open(&log_path).unwrap();
    let changes = AppliedChange::from_records(log.changes()).unwrap();
    assert_eq!(changes.len(), 3);
    for (change, ack) in changes.iter().zip(&acks) {
        assert_eq!((change.id, change.applied.cycle), (ack.id, ack.cycle));
        assert_eq!(change.source, ChangeSource::Ctl);
    }
    assert_eq!(changes[0].entries[0].old, "[3.0, 3.0]");
    let switch_s = changes[1].entries[0].switch_at_s.unwrap();
    assert!(
        switch_s > changes[1].applied.t_s && switch_s % 3.0 == 0.0,
        "{switch_s}"
    );
    assert_eq!(changes[2].entries.len(), 2);
    let events = log
        .events()
        .iter()
        .filter(|e| e.code_name() == "PARAMETER_CHANGE")
        .count();
    assert_eq!(events, 4, "one event per key");

    // Replay: bit for bit, the changes applied again at their cycles.
    let mut cmd = halc();
    cmd.args(["replay", "--json"]).arg(&log_path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let replay = json_stdout(&out);
    assert_eq!(replay["changes"], 3, "{replay}");
    assert_eq!(replay["cycles"], replay["identical"], "{replay}");
    // A replay's own log holds the same changes.
    let again = dir.path().join("replayed.mcap");
    let mut cmd = halc();
    cmd.arg("replay").arg(&log_path).arg("--out").arg(&again);
    assert_exit(&output_within(cmd, Duration::from_secs(120)), 0);
    let replayed = AppliedChange::from_records(LogReader::open(&again).unwrap().changes()).unwrap();
    assert_eq!(replayed, changes);

    // The per-period summary equals `halc sim --changes` with the logged schedule.
    let sim = sim_of_schedule(dir.path(), &config_path, &changes);
    let mut cmd = halc();
    cmd.args(["report", "--json"]).arg(&log_path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let logged = json_stdout(&out);
    assert_eq!(sim["joints"], logged["joints"]);
    assert_eq!(sim["cycles"], logged["cycles"]);
    assert_eq!(sim["theta_hat"], logged["theta_hat"]);
    assert_eq!(logged["changes"].as_array().unwrap().len(), 4, "{logged}");
    // The switched joint's windows: 3 s periods up to the switch, 4 s after it.
    let periods = sim["joints"][1]["periods"].as_array().unwrap();
    let after: Vec<f64> = periods
        .iter()
        .map(|p| p["start_s"].as_f64().unwrap())
        .filter(|&s| s >= switch_s)
        .collect();
    assert_eq!(after[0], switch_s);
    assert!(after.windows(2).all(|w| w[1] - w[0] == 4.0), "{after:?}");

    // The figures draw a line at each change.
    let mut cmd = halc();
    cmd.arg("plot")
        .arg(&log_path)
        .arg("--out")
        .arg(dir.path().join("plots"));
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let fig3 = std::fs::read_to_string(dir.path().join("plots/fig3_position_error.svg")).unwrap();
    let (r, g, b) = halc_tools::plot::CHANGE_MARKER_RGB;
    assert!(fig3.contains(&format!("#{r:02X}{g:02X}{b:02X}")));

    // And the report's table marks the period each change falls in.
    let mut cmd = halc();
    cmd.arg("report").arg(&log_path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("-- change 1 (ctl) at t = ") && text.contains("controller.k = [3.5, 3.5]"),
        "{text}"
    );
}
