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
