//! Start-up order and contract checks with real processes: controller before plant, plant
//! missing, two plants for one robot, a peer speaking another contract version.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::*;
use halc::contract::{open_or_create_blackboard, service_names, MAX_DOF};
use iceoryx2::prelude::*;

/// A joint state as an older contract version defined it: same service, other type name.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("halc::JointState::v0")]
struct JointStateV0 {
    seq: u64,
    stamp_ns: u64,
    dof: u32,
    status: u32,
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    tau_applied: [f64; MAX_DOF],
    last_command_seq: u64,
}

fn plant(config: &std::path::Path) -> Command {
    let mut cmd = Command::new(plant_sim_path());
    cmd.arg("--config")
        .arg(config)
        .arg("--no-record")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    cmd
}

#[test]
fn a_controller_started_before_the_plant_waits_for_it_then_runs() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("early");
    let config = write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = 1.0);
    let controller = halc()
        .args([
            "run",
            "--fast",
            "--no-record",
            "--json",
            "--drive-timeout",
            "60",
            "--config",
        ])
        .arg(&config)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let mut plant = plant(&config).spawn().unwrap();
    let out = wait_output(controller, Duration::from_secs(120));
    signal(&plant, libc::SIGTERM);
    let plant_status = wait_status(&mut plant, Duration::from_secs(20));
    assert_exit(&out, 0);
    let report = json_stdout(&out);
    assert_eq!(report["cycles"], 1000);
    assert_eq!(report["stop"]["kind"], "completed");
    assert!(
        plant_status.is_some_and(|s| s.success()),
        "plant: {plant_status:?}"
    );
}

#[test]
fn a_missing_plant_is_a_bounded_wait_and_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("missing");
    let config = write_config(dir.path(), "cfg", &robot, |_| {});
    let start = Instant::now();
    let mut cmd = halc();
    cmd.args(["run", "--no-record", "--drive-timeout", "1", "--config"])
        .arg(&config);
    let out = output_within(cmd, Duration::from_secs(60));
    let waited = start.elapsed();
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&robot), "names the robot: {stderr}");
    assert!(
        stderr.contains("not found") || stderr.contains("no drive") || stderr.contains("waited"),
        "says what is missing: {stderr}"
    );
    assert!(waited < Duration::from_secs(30), "bounded wait: {waited:?}");
}

#[test]
fn a_second_plant_for_the_same_robot_fails_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("twin");
    let config = write_config(dir.path(), "cfg", &robot, |_| {});
    let mut first = plant(&config).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let out = wait_output(plant(&config).spawn().unwrap(), Duration::from_secs(60));
    signal(&first, libc::SIGTERM);
    let first_status = wait_status(&mut first, Duration::from_secs(20));
    assert_eq!(out.status.code(), Some(1), "second plant must fail");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&robot), "{stderr}");
    assert!(
        stderr.contains(&first.id().to_string()),
        "names the other pid: {stderr}"
    );
    assert!(first_status.is_some_and(|s| s.success()));
}

#[test]
fn launch_with_a_missing_plant_sim_says_how_to_build_it() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("noexe");
    let config = write_config(dir.path(), "cfg", &robot, |_| {});
    let mut cmd = halc();
    cmd.args(["launch", "--fast", "--no-record", "--config"])
        .arg(&config)
        .env("HALC_PLANT_SIM", dir.path().join("no-such-plant-sim"));
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("plant-sim not found"), "{stderr}");
    assert!(
        stderr.contains("cargo build"),
        "says how to build it: {stderr}"
    );
}

#[test]
fn a_drive_speaking_another_contract_version_is_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("v0");
    let config = write_config(dir.path(), "cfg", &robot, |_| {});
    // An old drive's joint-state service, held open by this test process.
    let names = service_names(&robot).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let v0 = JointStateV0 {
        seq: 0,
        stamp_ns: 0,
        dof: 2,
        status: 0,
        q: [0.0; MAX_DOF],
        qd: [0.0; MAX_DOF],
        tau_applied: [0.0; MAX_DOF],
        last_command_seq: 0,
    };
    let _old = open_or_create_blackboard(&node, &names.joint_state, v0).unwrap();
    let mut cmd = halc();
    cmd.args(["run", "--no-record", "--drive-timeout", "5", "--config"])
        .arg(&config);
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("another contract version"), "{stderr}");
    assert!(
        stderr.contains("halc::JointState::v1"),
        "names the expected type: {stderr}"
    );
}
