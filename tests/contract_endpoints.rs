//! Endpoint-level tests over real iceoryx2 services (two threads, one process).

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use halc::contract::{
    ContractOpenError, ControllerEndpoint, DriveEndpoint, JointState, TorqueCommand,
};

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
    let drive = DriveEndpoint::create(&r).unwrap();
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
        let err = DriveEndpoint::create(&r).unwrap_err();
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
    let drive = DriveEndpoint::create(&r).unwrap();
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
    let drive = DriveEndpoint::create(&r).unwrap();
    assert_eq!(drive.receive_command().unwrap(), None);
    assert_eq!(drive.controller_count(), 1);
}

#[test]
fn cleanup_of_dead_nodes_reports_this_process_as_alive() {
    let r = robot("cleanup");
    let _drive = DriveEndpoint::create(&r).unwrap();
    let report = halc::contract::cleanup_dead_nodes().unwrap();
    assert!(report.alive >= 1, "{report:?}");
}
