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
    use halc::contract::{open_pubsub, service_names};
    use iceoryx2::prelude::*;
    let r = robot("settings");
    let names = service_names(&r).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    // A peer that asks for a deeper buffer and more publishers than the contract allows.
    let _foreign = node
        .service_builder(&names.joint_state)
        .publish_subscribe::<JointState>()
        .subscriber_max_buffer_size(5)
        .max_publishers(3)
        .create()
        .unwrap();
    let err = open_pubsub::<JointState>(&node, &names.joint_state).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::IncompatibleSettings { .. }),
        "{err}"
    );
    let err = DriveEndpoint::create(&r).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::IncompatibleSettings { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("halc/"), "{err}");
}

#[test]
fn cleanup_of_dead_nodes_reports_this_process_as_alive() {
    let r = robot("cleanup");
    let _drive = DriveEndpoint::create(&r).unwrap();
    let report = halc::contract::cleanup_dead_nodes().unwrap();
    assert!(report.alive >= 1, "{report:?}");
}
