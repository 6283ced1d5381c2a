//! Endpoint-level tests over real iceoryx2 services (two threads, one process).

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use halc::contract::{
    ContractOpenError, ControllerEndpoint, DriveClock, DriveDescription, DriveEndpoint, JointState,
    TorqueCommand,
};

/// A lockstep test drive's description with `dof` joints.
fn described(dof: usize) -> DriveDescription {
    let names = ["a", "b", "c", "d", "e", "f", "g", "h"];
    DriveDescription::builder("test-drive", DriveClock::Lockstep)
        .period_ns(1_000_000)
        .watchdog_ms(100)
        .joints(&names[..dof], &vec![1.0; dof])
        .build()
        .unwrap()
}

fn robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

#[test]
fn controller_without_a_drive_fails_with_service_not_found() {
    let err = ControllerEndpoint::open(&robot("nodrive")).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::ServiceNotFound { .. }),
        "{err}"
    );
}

#[test]
fn a_state_and_a_command_cross_between_the_endpoints() {
    let r = robot("cross");
    let drive = DriveEndpoint::create(&r, &described(2)).unwrap();
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    let mut s = JointState::from_slices(&[1.0, 2.0], &[0.0; 2], &[0.0; 2]).unwrap();
    s.seq = 7;
    drive.publish_state(&s).unwrap();
    let got = ctrl
        .wait_for_state(Duration::from_secs(1))
        .unwrap()
        .unwrap();
    assert_eq!(got, s);
    let c = TorqueCommand::enabled(&[0.5, -0.5]).unwrap();
    ctrl.publish_command(&c).unwrap();
    let got = drive
        .wait_for_command(Duration::from_secs(1))
        .unwrap()
        .unwrap();
    assert_eq!(got, c);
}

#[test]
fn a_service_created_with_other_settings_is_refused_with_incompatible_settings() {
    use halc::contract::{open_blackboard, service_names};
    use iceoryx2::prelude::*;
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    // A peer that allows fewer readers (iceoryx2's own minimum check) and one that allows more
    // (the contract's equality check).
    for max_readers in [1, 16] {
        let r = robot("settings");
        let names = service_names(&r).unwrap();
        let _foreign = node
            .service_builder(&names.joint_state)
            .blackboard_creator::<u64>()
            .max_readers(max_readers)
            .add::<JointState>(0, JointState::zeroed(1).unwrap())
            .create()
            .unwrap();
        let err = open_blackboard::<JointState>(&node, &names.joint_state).unwrap_err();
        assert!(
            matches!(err, ContractOpenError::IncompatibleSettings { .. }),
            "max_readers {max_readers}: {err}"
        );
        let err = DriveEndpoint::create(&r, &described(1)).unwrap_err();
        assert!(
            matches!(err, ContractOpenError::IncompatibleSettings { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("halc/"), "{err}");
    }
}

#[test]
fn a_command_written_before_the_drive_opened_is_not_delivered_and_a_repeated_one_is() {
    let r = robot("history");
    let drive = DriveEndpoint::create(&r, &described(1)).unwrap();
    let ctrl = ControllerEndpoint::open(&r).unwrap();
    let mut c = TorqueCommand::enabled(&[0.5]).unwrap();
    c.seq = 1;
    ctrl.publish_command(&c).unwrap();
    assert_eq!(drive.receive_command().unwrap(), Some(c));
    assert_eq!(drive.receive_command().unwrap(), None, "taken only once");
    // The same command written again is a new command.
    ctrl.publish_command(&c).unwrap();
    assert_eq!(drive.receive_command().unwrap(), Some(c));
    // Of two commands written between reads only the newest is seen.
    let mut c2 = c;
    c2.seq = 2;
    let mut c3 = c;
    c3.seq = 3;
    ctrl.publish_command(&c2).unwrap();
    ctrl.publish_command(&c3).unwrap();
    assert_eq!(drive.receive_command().unwrap(), Some(c3));
    assert_eq!(drive.receive_command().unwrap(), None);
    // A drive opened after the last write does not see it (history 0).
    drop(drive);
    let drive = DriveEndpoint::create(&r, &described(1)).unwrap();
    assert_eq!(drive.receive_command().unwrap(), None);
    assert_eq!(drive.controller_count(), 1);
}

#[test]
fn cleanup_of_dead_nodes_reports_this_process_as_alive() {
    let r = robot("cleanup");
    let _drive = DriveEndpoint::create(&r, &described(1)).unwrap();
    let report = halc::contract::cleanup_dead_nodes().unwrap();
    assert!(report.alive >= 1, "{report:?}");
}

#[test]
fn a_controller_reads_the_description_the_drive_wrote_at_create() {
    let r = robot("description");
    let drive = DriveEndpoint::create(&r, &described(3)).unwrap();
    let ctrl = ControllerEndpoint::open(&r).unwrap();
    assert_eq!(ctrl.description().unwrap(), described(3));
    assert_eq!(drive.description(), &described(3));
    // A restarted drive with another description replaces it for the next controller.
    drop(drive);
    let _drive = DriveEndpoint::create(&r, &described(2)).unwrap();
    drop(ctrl);
    let ctrl = ControllerEndpoint::open(&r).unwrap();
    assert_eq!(ctrl.description().unwrap().dof(), 2);
}

#[test]
fn an_invalid_description_is_refused_before_any_service_is_created() {
    let r = robot("bad-description");
    let mut d = described(2);
    d.dof = 0;
    let err = DriveEndpoint::create(&r, &d).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!("invalid drive description for robot '{r}': dof: 0 is out of range 1..=8")
    );
    let err = ControllerEndpoint::open(&r).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::ServiceNotFound { .. }),
        "{err}"
    );
}

#[test]
fn a_drive_whose_services_have_no_description_is_named_after_the_wait() {
    use halc::contract::{open_or_create_blackboard, open_or_create_event, service_names};
    use iceoryx2::prelude::*;
    // The services of a drive that publishes no description (written against the contract
    // without it), held by this process.
    let r = robot("no-description");
    let names = service_names(&r).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let _state =
        open_or_create_blackboard(&node, &names.joint_state, JointState::zeroed(1).unwrap())
            .unwrap();
    let _command = open_or_create_blackboard(
        &node,
        &names.torque_command,
        TorqueCommand::torque_off(1).unwrap(),
    )
    .unwrap();
    let _ready = open_or_create_event(&node, &names.joint_state_ready).unwrap();
    let _cmd_ready = open_or_create_event(&node, &names.torque_command_ready).unwrap();
    let err = ControllerEndpoint::wait_for_drive(&r, Duration::from_millis(100)).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::NoDescription { waited_ms, .. } if waited_ms >= 100),
        "{err}"
    );
    assert!(
        err.to_string().contains(&format!(
            "no drive description (halc/{r}/drive_description)"
        )),
        "{err}"
    );
}
