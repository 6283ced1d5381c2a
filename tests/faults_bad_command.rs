//! Bad commands injected into a real plant-sim (issue 7, row 5): a test publisher (a
//! `ControllerEndpoint` in this process) sends crafted `TorqueCommand`s. NaN, infinite, wrong
//! dof and wrong contract version are rejected: torque off at once, the fault bit latched in
//! every published state and in the log, `ENABLED` ignored until `FAULT_RESET`. Torques beyond
//! the limit are clamped and flagged.

use std::time::Duration;

use crate::faults_support::*;
use halc::contract::{ControllerEndpoint, JointState, StatusWord, TorqueCommand};
use halc::record::EventCode;

/// A lockstep test controller: every command gets exactly one new state.
struct TestController {
    endpoint: ControllerEndpoint,
    seq: u64,
    last: JointState,
}

impl TestController {
    fn connect(robot: &str) -> TestController {
        let mut endpoint = ControllerEndpoint::wait_for_drive(robot, SOON).unwrap();
        let last = endpoint
            .wait_for_state(SOON)
            .unwrap()
            .expect("state 0 of the handshake");
        assert!(last.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));
        TestController {
            endpoint,
            seq: 0,
            last,
        }
    }

    /// Sends `command` (numbered, answering the last state) and returns the state it produced.
    fn send(&mut self, mut command: TorqueCommand) -> JointState {
        self.seq += 1;
        command.seq = self.seq;
        command.answers_seq = self.last.seq;
        self.endpoint.publish_command(&command).unwrap();
        let state = self
            .endpoint
            .wait_for_state(SOON)
            .unwrap()
            .expect("the lockstep plant answers every command");
        assert_eq!(state.seq, self.last.seq + 1);
        assert_eq!(state.last_command_seq, self.seq);
        self.last = state;
        state
    }

    fn enabled(&mut self, tau: [f64; 2]) -> JointState {
        self.send(TorqueCommand::enabled(&tau).unwrap())
    }

    fn reset(&mut self) -> JointState {
        self.send(TorqueCommand::fault_reset(2).unwrap())
    }
}

fn good() -> TorqueCommand {
    TorqueCommand::enabled(&[0.5, 0.25]).unwrap()
}

#[test]
fn nan_inf_wrong_dof_and_wrong_version_commands_are_rejected_with_torque_off_and_a_latched_fault() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("badcmd");
    let mut config = robust_config(&robot);
    config.plant.watchdog_ms = 60_000;
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, "bc", &[]);
    let mut ctl = TestController::connect(&robot);

    let s = ctl.enabled([0.5, 0.25]);
    assert!(!s
        .status
        .intersects(StatusWord::FAULT_MASK | StatusWord::DISABLED));
    assert_eq!(s.tau_applied(), &[0.5, 0.25]);

    let mut nan = good();
    nan.tau[0] = f64::NAN;
    let mut inf = good();
    inf.tau[1] = f64::INFINITY;
    let mut neg_inf = good();
    neg_inf.tau[0] = f64::NEG_INFINITY;
    let mut dof = good();
    dof.dof = 3;
    let mut version = good();
    version.contract_version = 2;
    let mut unknown_mode = good();
    unknown_mode.mode = 7;
    let cases = [
        ("NaN", nan, StatusWord::REJECTED_NON_FINITE),
        ("+inf", inf, StatusWord::REJECTED_NON_FINITE),
        ("-inf", neg_inf, StatusWord::REJECTED_NON_FINITE),
        ("dof 3", dof, StatusWord::REJECTED_DOF),
        ("version 2", version, StatusWord::REJECTED_VERSION),
        ("mode 7", unknown_mode, StatusWord::REJECTED_MODE),
    ];
    for (what, bad, detail) in cases {
        let rejected = ctl.send(bad);
        let bits =
            StatusWord::COMMAND_REJECTED | detail | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
        assert!(
            rejected.status.contains(bits),
            "{what}: {:#x}",
            rejected.status
        );
        assert_eq!(
            rejected.tau_applied(),
            &[0.0, 0.0],
            "{what}: torque off at once"
        );
        // Latched: ENABLED is ignored (zero torque) and the bit stays in every state.
        for _ in 0..3 {
            let ignored = ctl.enabled([1.0, 1.0]);
            assert!(
                ignored.status.contains(bits),
                "{what}: {:#x}",
                ignored.status
            );
            assert_eq!(
                ignored.tau_applied(),
                &[0.0, 0.0],
                "{what}: ENABLED ignored"
            );
        }
        let reset = ctl.reset();
        assert!(
            !reset.status.intersects(StatusWord::FAULT_MASK),
            "{what}: reset clears"
        );
        assert!(
            reset.status.intersects(StatusWord::DISABLED),
            "{what}: still disabled"
        );
        let resumed = ctl.enabled([1.0, -1.0]);
        assert!(!resumed
            .status
            .intersects(StatusWord::FAULT_MASK | StatusWord::DISABLED));
        assert_eq!(
            resumed.tau_applied(),
            &[1.0, -1.0],
            "{what}: resumes after reset"
        );
    }

    // Beyond the limit (50 Nm): clamped and flagged, not a fault.
    let clamped = ctl.enabled([100.0, -80.0]);
    assert!(clamped.status.intersects(StatusWord::TORQUE_CLAMPED));
    assert!(!clamped.status.intersects(StatusWord::FAULT_MASK));
    assert_eq!(clamped.tau_applied(), &[50.0, -50.0]);
    let off = ctl.send(TorqueCommand::torque_off(2).unwrap());
    assert_eq!(off.tau_applied(), &[0.0, 0.0]);
    assert!(!off.status.intersects(StatusWord::FAULT_MASK));

    drop(ctl);
    plant.signal(libc::SIGTERM);
    assert_eq!(
        plant.wait(Duration::from_secs(60)).code(),
        Some(0),
        "{}",
        plant.output()
    );

    // The log says the same: events naming each reason, the bits in the records.
    let log = complete_log(&plant_log(dir.path(), "bc"));
    let rejections: Vec<_> = log
        .events()
        .iter()
        .filter(|e| e.code() == Some(EventCode::CommandRejected))
        .map(|e| e.text().to_owned())
        .collect();
    assert_eq!(rejections.len(), 6, "{rejections:#?}");
    for (i, needle) in [
        "non-finite",
        "non-finite",
        "non-finite",
        "wrong dof",
        "wrong contract version",
        "unknown mode",
    ]
    .iter()
    .enumerate()
    {
        assert!(rejections[i].contains(needle), "{i}: {}", rejections[i]);
        assert!(rejections[i].contains("torque off until FAULT_RESET"));
    }
    find_event(&log, EventCode::TorqueClamped, "clamped");
    let records = log.plant_cycles().unwrap();
    let latched = records
        .iter()
        .filter(|r| r.status.intersects(StatusWord::COMMAND_REJECTED))
        .count();
    assert_eq!(
        latched,
        6 * 4,
        "each rejection state plus the 3 ignored ENABLED"
    );
    assert!(records
        .iter()
        .filter(|r| r.status.intersects(StatusWord::COMMAND_REJECTED))
        .all(|r| r.tau_applied[..2] == [0.0, 0.0]));
    let summary = plant_summary(&log);
    assert_eq!(summary["rejected_commands"], 6);
    assert_eq!(summary["fault_resets"], 6);
    assert_eq!(summary["clamped_commands"], 1);
}
