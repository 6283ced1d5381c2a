//! Bad joint states and drive fault bits injected into a real `halc run` (issue 7, rows 6 and 7):
//! a test drive (a `DriveEndpoint` in this process) serves exact `q_d(t)` states in lockstep and
//! then one crafted state. The controller must stop at that cycle: no `ENABLED` command answers
//! the bad state, torque-off is the last command the drive receives, exit 1, and the message
//! (stderr, JSON, log event) names the joint and value or the fault bits.

use std::time::{Duration, Instant};

use crate::faults_support::*;
use halc::config::{Config, PlantClock};
use halc::contract::{CommandMode, DriveEndpoint, JointState, StatusWord, TorqueCommand};
use halc::experiment::Experiment;
use halc::record::EventCode;

/// The cycle (= state seq) at which the bad state is sent.
const INJECT_AT: u64 = 300;

/// What the test drive saw and what `halc run` said.
struct Outcome {
    commands: Vec<TorqueCommand>,
    run: Proc,
    dir: tempfile::TempDir,
}

/// Serves a lockstep "arm" that is exactly on the trajectory, replaces state `INJECT_AT` with
/// `inject(state)`, and collects the commands until the controller's torque-off.
fn run_against_test_drive(tag: &str, inject: impl Fn(&mut JointState)) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot(tag);
    let config: Config = robust_config(&robot);
    let cfg = write(dir.path(), "cfg", &config);
    let experiment = Experiment::new(&config).unwrap();
    let dt = experiment.dt_s();
    let on_trajectory = |seq: u64| {
        let d = experiment.trajectory.sample(seq as f64 * dt);
        let mut s = JointState::from_slices(d.q.as_slice(), d.qd.as_slice(), &[0.0; 2]).unwrap();
        s.seq = seq;
        s
    };

    let description =
        halc::experiment::drive_description(&config, "test-drive", PlantClock::Lockstep).unwrap();
    let drive = DriveEndpoint::create(&robot, &description).unwrap();
    let mut run = spawn_run(dir.path(), &cfg, tag, &["--fast", "--json"]);
    let mut state = on_trajectory(0);
    state.status =
        StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
    let mut commands = Vec::new();
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < SOON,
            "no torque-off within {SOON:?}\n{}",
            run.output()
        );
        if commands.is_empty() {
            // Handshake: repeat state 0 until the first command.
            drive.publish_state(&state).unwrap();
        }
        let Some(cmd) = drive.wait_for_command(Duration::from_millis(5)).unwrap() else {
            assert!(run.running() || !commands.is_empty(), "{}", run.output());
            continue;
        };
        commands.push(cmd);
        if cmd.mode() == Some(CommandMode::TorqueOff) {
            break;
        }
        let seq = state.seq + 1;
        state = on_trajectory(seq);
        if seq == INJECT_AT {
            inject(&mut state);
        }
        drive.publish_state(&state).unwrap();
    }
    let status = run.wait(SOON);
    assert_eq!(status.code(), Some(1), "{}", run.output());
    Outcome { commands, run, dir }
}

impl Outcome {
    /// Asserts the safe stop at `INJECT_AT` and that every message contains `needle`; returns
    /// the stderr.
    fn assert_safe_stop(&self, event: EventCode, needle: &str, kind: &str) -> String {
        let last = self.commands.last().unwrap();
        assert_eq!(
            last.mode(),
            Some(CommandMode::TorqueOff),
            "torque-off is the last command"
        );
        assert_eq!(last.tau(), &[0.0, 0.0]);
        assert_eq!(
            last.answers_seq, INJECT_AT,
            "torque-off answers the bad state"
        );
        let enabled = self
            .commands
            .iter()
            .filter(|c| c.mode() == Some(CommandMode::Enabled))
            .count() as u64;
        assert_eq!(
            enabled, INJECT_AT,
            "one ENABLED per good state, none for the bad one"
        );
        assert!(self
            .commands
            .iter()
            .all(|c| c.mode() != Some(CommandMode::Enabled) || c.answers_seq < INJECT_AT));

        let err = self.run.stderr();
        assert!(err.contains(needle), "{needle:?} in stderr:\n{err}");
        assert!(err.contains(&format!("cycle {INJECT_AT}")), "{err}");
        let json: serde_json::Value = serde_json::from_str(&self.run.stdout()).unwrap();
        assert_eq!(json["stop"]["kind"], "fault");
        assert_eq!(json["stop"]["fault"], kind);
        assert_eq!(json["stop"]["k"], INJECT_AT);
        assert!(json["stop"]["message"].as_str().unwrap().contains(needle));

        let log = complete_log(&controller_log(self.dir.path(), self.run_stem()));
        let ev = find_event(&log, event, needle);
        assert_eq!(ev.cycle, INJECT_AT);
        let off = find_event(&log, EventCode::Other, "torque-off sent");
        assert!(off.text().contains(&format!("answers state {INJECT_AT}")));
        let records = log.controller_cycles().unwrap();
        // The stop cycle is recorded with the state it refused (flag FAULT, no command), after
        // the last enabled cycle; the log's final command is the torque-off.
        let (stop, enabled) = records.split_last().unwrap();
        assert_eq!(stop.cycle, INJECT_AT);
        assert_ne!(stop.flags & halc::record::cycle_flags::FAULT, 0);
        assert_eq!(stop.state_seq, INJECT_AT);
        assert_eq!(
            enabled.last().unwrap().cycle,
            INJECT_AT - 1,
            "the last enabled cycle"
        );
        let last = log.final_command().expect("the torque-off is recorded");
        assert_eq!(
            last.mode,
            halc::contract::CommandMode::TorqueOff.code() as u8
        );
        assert_eq!(last.answers_seq, INJECT_AT);
        err
    }

    fn run_stem(&self) -> &str {
        self.run.name.trim_end_matches("-halc-run")
    }
}

#[test]
fn a_nan_position_stops_the_controller_naming_the_joint_and_value() {
    let out = run_against_test_drive("nan-q", |s| s.q[1] = f64::NAN);
    out.assert_safe_stop(
        EventCode::StateOutOfRange,
        "joint 1 q [rad] is NaN",
        "invalid_state",
    );
}

#[test]
fn an_infinite_velocity_stops_the_controller_naming_the_joint_and_value() {
    let out = run_against_test_drive("inf-qd", |s| s.qd[0] = f64::NEG_INFINITY);
    out.assert_safe_stop(
        EventCode::StateOutOfRange,
        "joint 0 qd [rad/s] is -inf",
        "invalid_state",
    );
}

#[test]
fn a_position_beyond_the_safety_limit_stops_the_controller_naming_joint_value_and_limit() {
    let out = run_against_test_drive("far-q", |s| s.q[0] = 3.75);
    out.assert_safe_stop(
        EventCode::StateOutOfRange,
        "joint 0 q [rad] = 3.7500 is beyond the safety limit 3.5",
        "state_out_of_range",
    );
}

#[test]
fn a_velocity_beyond_the_safety_limit_stops_the_controller_naming_joint_value_and_limit() {
    let out = run_against_test_drive("fast-qd", |s| s.qd[1] = -31.5);
    out.assert_safe_stop(
        EventCode::StateOutOfRange,
        "joint 1 qd [rad/s] = -31.5000 is beyond the safety limit 30",
        "state_out_of_range",
    );
}

#[test]
fn a_state_with_a_wrong_dof_stops_the_controller() {
    let out = run_against_test_drive("dof", |s| s.dof = 3);
    out.assert_safe_stop(
        EventCode::StateOutOfRange,
        "it has dof 3, the arm has 2",
        "invalid_state",
    );
}

#[test]
fn a_drive_fault_bit_stops_the_controller_naming_the_bit() {
    let out = run_against_test_drive("drvflt", |s| {
        s.status = StatusWord::DRIVE_FAULT | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    });
    out.assert_safe_stop(
        EventCode::PlantFault,
        "the drive reported fault DRIVE_FAULT (status 0x0038)",
        "drive_fault",
    );
}

#[test]
fn a_watchdog_and_rejection_fault_stops_the_controller_naming_every_fault_bit() {
    let out = run_against_test_drive("wdflt", |s| {
        s.status = StatusWord::WATCHDOG_TRIPPED
            | StatusWord::COMMAND_REJECTED
            | StatusWord::REJECTED_NON_FINITE
            | StatusWord::TORQUE_OFF;
    });
    out.assert_safe_stop(
        EventCode::PlantFault,
        "fault WATCHDOG_TRIPPED|COMMAND_REJECTED|REJECTED_NON_FINITE",
        "drive_fault",
    );
}

#[test]
fn a_state_beyond_the_q_limit_stops_halc_sim_with_the_fault_launch_fast_reports() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = robust_config(&unique_robot("sim-qlim"));
    config.run.duration_s = 3.0;
    // Joint 2 of the paper trajectory reaches about 1.36 rad within its 3 s period.
    config.safety.q_min_rad = vec![-3.5, -0.8];
    config.safety.q_max_rad = vec![3.5, 0.8];
    let cfg = write(dir.path(), "cfg", &config);
    let run = sim_and_launch_fast(dir.path(), &cfg, "ql");
    assert_eq!(
        run.codes,
        (Some(1), Some(1)),
        "{}\n{}",
        run.sim.output(),
        run.launch.output()
    );
    let (fault, stop) = (&run.json.0["fault"], &run.json.1["stop"]);
    assert_eq!(fault["kind"], "state_out_of_range");
    assert_eq!(stop["fault"], "state_out_of_range");
    assert_eq!(fault["message"], stop["message"]);
    let message = fault["message"].as_str().unwrap();
    assert!(
        message.starts_with("joint 1 q [rad] = 0.80") && message.contains("safety limit 0.8"),
        "{message}"
    );
    let k = stop["k"].as_u64().unwrap();
    assert!(
        message.contains(&format!("at cycle {k} (state {k})")),
        "{message}"
    );
    assert_eq!(run.json.0["cycles"].as_u64(), Some(k));
}
