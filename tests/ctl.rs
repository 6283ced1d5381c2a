//! `halc ctl` against a real `halc launch` (plant-sim lockstep, the controller in real time at
//! 1 kHz, so the run is deterministic in trajectory time): accepted changes land in the log at
//! the cycle the reply names, the run replays bit for bit and its summary equals `halc sim
//! --changes` with the schedule the log records; refused changes leave the run untouched;
//! `status` reads a running loop; without a controller `ctl` fails clearly.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::changes_replay::sim_of_schedule;
use crate::support::*;
use halc::change::{AppliedChange, ChangeSource};
use halc::contract::{ctl_call, CtlCommand, CtlOutcome, CtlRequest, CtlSource};
use halc::record::LogReader;

/// `halc launch` of `duration_s` in real time (lockstep plant), JSON on stdout.
fn launch(dir: &Path, config: &Path, name: &str) -> Child {
    Command::new(halc_path())
        .args(["launch", "--json", "--log-name", name, "--config"])
        .arg(config)
        .arg("--out-dir")
        .arg(dir)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn ctl(robot: &str, args: &[&str]) -> std::process::Output {
    let mut cmd = halc();
    cmd.args(["ctl", "--robot", robot]).args(args);
    output_within(cmd, Duration::from_secs(30))
}

/// Polls `ctl status` until the loop answers; returns its text.
fn wait_for_status(robot: &str) -> String {
    let start = Instant::now();
    loop {
        let out = ctl(robot, &["status"]);
        if out.status.success() {
            return String::from_utf8_lossy(&out.stdout).into_owned();
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the controller never answered: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn cycle_of(status: &str) -> u64 {
    let line = status.lines().find(|l| l.starts_with("cycle ")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn gain_and_trajectory_changes_through_ctl_are_logged_replayed_and_equal_the_sim() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("ctl");
    let config = write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = 8.0);
    let child = launch(dir.path(), &config, "ctl");

    let status = wait_for_status(&robot);
    assert!(
        status.contains(&format!("robot {robot}: running")),
        "{status}"
    );
    assert!(status.contains("controller.k = [3.0, 3.0]"), "{status}");
    assert!(
        status.contains("trajectory.joint[1].segment = "),
        "{status}"
    );
    let first = cycle_of(&status);
    let later = cycle_of(&wait_for_status(&robot));
    assert!(later > first, "the loop runs: cycle {first} then {later}");

    let gain = ctl(&robot, &["set", "controller.k=[3.5, 3.5]"]);
    assert_exit(&gain, 0);
    let gain_reply = String::from_utf8_lossy(&gain.stdout).into_owned();
    assert!(
        gain_reply.starts_with("applied change 1 at cycle "),
        "{gain_reply}"
    );
    let switch = ctl(
        &robot,
        &[
            "set",
            r#"trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0, shape = "paper-q3"}]"#,
        ],
    );
    assert_exit(&switch, 0);
    let switch_reply = String::from_utf8_lossy(&switch.stdout).into_owned();
    assert!(
        switch_reply.contains("joint 1 switches at"),
        "{switch_reply}"
    );
    // The live view's parameter panel is a client of the same service in the controller's
    // process; its changes are recorded as `foxglove`.
    let request = CtlRequest::new(
        CtlCommand::Set,
        CtlSource::Foxglove,
        None,
        "controller.beta=0.55",
    )
    .unwrap();
    let reply = ctl_call(&robot, &request, Duration::from_secs(10)).unwrap();
    let (outcome, text) = reply.decode().unwrap();
    assert_eq!(outcome, Some(CtlOutcome::Ok), "{text}");
    assert_eq!(reply.change_id, 3);
    let status = wait_for_status(&robot);
    assert!(status.contains("controller.k = [3.5, 3.5]"), "{status}");
    assert!(status.contains("controller.beta = 0.55"), "{status}");
    assert!(status.contains("changes applied: 3"), "{status}");

    let out = wait_output(child, Duration::from_secs(60));
    assert_exit(&out, 0);
    let launched = json_stdout(&out);

    // The log has both changes at the cycles the replies named.
    let log_path = dir.path().join("ctl-controller.mcap");
    let log = LogReader::open(&log_path).unwrap();
    let changes = AppliedChange::from_records(log.changes()).unwrap();
    assert_eq!(changes.len(), 3);
    assert_eq!(
        (changes[2].source, changes[2].applied.cycle),
        (ChangeSource::Foxglove, reply.cycle)
    );
    for (change, reply) in changes.iter().zip([&gain_reply, &switch_reply]) {
        let named = format!(
            "applied change {} at cycle {} ",
            change.id, change.applied.cycle
        );
        assert!(reply.starts_with(&named), "{reply} vs {named}");
        assert_eq!(change.source, ChangeSource::Ctl);
    }

    // Replay: bit for bit.
    let mut cmd = halc();
    cmd.args(["replay", "--json"]).arg(&log_path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let replay = json_stdout(&out);
    assert_eq!(replay["changes"], 3, "{replay}");
    assert_eq!(replay["cycles"], replay["identical"], "{replay}");

    // The per-period summary equals `halc sim --changes` with the logged schedule.
    let sim = sim_of_schedule(dir.path(), &config, &changes);
    assert_eq!(sim["joints"], launched["joints"]);
    assert_eq!(sim["theta_hat"], launched["theta_hat"]);
}

#[test]
fn refused_changes_name_the_reason_and_leave_the_run_untouched() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("ctl-refused");
    let config = write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = 5.0);
    let child = launch(dir.path(), &config, "refused");
    wait_for_status(&robot);
    for (assignment, reason) in [
        ("controller.k_l=[3.5, 3.5]", "(26)"),
        ("controller.k=\"fast\"", "controller.k: wrong type"),
        ("controller.gain=1.0", "controller.gain: unknown key"),
        (
            "robot.model=\"urdf\"",
            "robot.model: cannot change while the loop runs",
        ),
    ] {
        let out = ctl(&robot, &["set", assignment]);
        assert_exit(&out, 2);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.starts_with("refused: ") && stderr.contains(reason),
            "{assignment}: {stderr}"
        );
    }
    let status = wait_for_status(&robot);
    assert!(status.contains("changes applied: 0"), "{status}");
    let out = wait_output(child, Duration::from_secs(60));
    assert_exit(&out, 0);
    let launched = json_stdout(&out);
    let log = LogReader::open(dir.path().join("refused-controller.mcap")).unwrap();
    assert!(log.changes().is_empty());
    assert!(!log
        .events()
        .iter()
        .any(|e| e.code_name() == "PARAMETER_CHANGE"));
    // The run is the one without the requests: `halc sim` of the same config.
    let mut cmd = halc();
    cmd.args(["sim", "--json", "--config"]).arg(&config);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let sim = json_stdout(&out);
    assert_eq!(sim["joints"], launched["joints"]);
    assert_eq!(sim["theta_hat"], launched["theta_hat"]);
}

#[test]
fn ctl_without_a_running_controller_fails_clearly() {
    let robot = unique_robot("ctl-none");
    for args in [&["status"][..], &["set", "controller.beta=0.6"][..]] {
        let out = ctl(&robot, args);
        assert_exit(&out, 1);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!("no controller is running for robot `{robot}`")),
            "{stderr}"
        );
    }
}
