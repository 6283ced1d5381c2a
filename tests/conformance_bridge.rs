//! The second drive implementation (`drive::bridge::BridgeDrive`) on the drive runner, against
//! the fake device (`device_support`) in a process of its own behind a Unix socket:
//!
//! - the bridge process (`examples/serial_drive_bridge.rs`, built by `cargo test` or
//!   `cargo build --examples`) passes `halc conformance`, applies its RT settings and records its
//!   MCAP log; the unchanged controller (`halc run`) runs against it;
//! - in process: conformance through the runner, a device killed under the bridge latches
//!   `DRIVE_FAULT` with the link code, and the bridge's own exchanges (enable, overspeed,
//!   silent or closed device, wrong dof).
//!
//! The fake device process is this test binary re-executed on the ignored test
//! `child_fake_device_helper`: nothing else to build or link.

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use crate::device_support::{self, connect, DeviceModel, DeviceProcess, FakeDevice};
use crate::support::{self, *};
use halc::config::{Config, PlantClock, Scheduler};
use halc::contract::{
    ControllerEndpoint, DriveClock, DriveDescription, DriveEndpoint, StatusWord, TorqueCommand,
};
use halc::drive::bridge::wire::WireError;
use halc::drive::bridge::{fault_code, BridgeDrive, BridgeError};
use halc::drive::conformance::{self, check, CheckOutcome, ConformanceOptions};
use halc::drive::{run_drive, CycleTime, Drive, DriveFault, DriveServer, RunnerOptions};
use halc::record::LogReader;

const DOF: usize = 2;
const PERIOD_NS: u64 = 1_000_000;
const WATCHDOG_MS: u64 = 100;
const LIMIT_NM: f64 = 5.0;

/// Child-process helper: the fake device, serving bridges on `HALC_DEVICE_SOCKET`.
#[test]
#[ignore = "helper run as a child process by the tests below"]
fn child_fake_device_helper() {
    device_support::serve_from_env();
}

fn device() -> DeviceProcess {
    DeviceProcess::start(
        &support::test_name(module_path!(), "child_fake_device_helper"),
        DOF,
    )
}

/// The bridge example's binary, next to `halc` under `examples/`.
fn bridge_example_path() -> PathBuf {
    let path = support::halc_path()
        .with_file_name("examples")
        .join("serial_drive_bridge");
    assert!(
        path.is_file(),
        "{} is missing: run `cargo build --workspace --bins --examples` first (scripts/test does)",
        path.display()
    );
    path
}

/// A config for the bridge and the controller: robot `robot`, `[plant.rt]` at SCHED_OTHER with a
/// distinctive timer slack (so that the log shows the runner applied it), recording into `dir`.
fn bridge_config(dir: &std::path::Path, robot: &str, edit: impl FnOnce(&mut Config)) -> PathBuf {
    write_config(dir, "bridge", robot, |c| {
        c.plant.rt.scheduler = Scheduler::Other;
        c.plant.rt.lock_memory = false;
        c.plant.rt.timer_slack_ns = Some(7_000);
        c.plant.torque_limit_nm = vec![LIMIT_NM; DOF];
        c.record.dir = dir.to_path_buf();
        edit(c);
    })
}

/// A child process killed on drop (a failed assertion must not leave it running).
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts the bridge example on `config` against `device`, logging to `<dir>/bridge-bridge.mcap`.
fn spawn_bridge(config: &std::path::Path, device: &DeviceProcess, dir: &std::path::Path) -> Killed {
    device.wait_until_listening();
    let child = Command::new(bridge_example_path())
        .arg("--config")
        .arg(config)
        .arg("--device")
        .arg(&device.socket)
        .arg("--out-dir")
        .arg(dir)
        .args(["--log-name", "bridge"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    Killed(child)
}

/// SIGINT to the bridge; its exit status and stderr.
fn stop_bridge(mut bridge: Killed) -> (Option<std::process::ExitStatus>, String) {
    signal(&bridge.0, libc::SIGINT);
    let status = wait_status(&mut bridge.0, Duration::from_secs(30));
    let mut stderr = String::new();
    if let Some(mut err) = bridge.0.stderr.take() {
        use std::io::Read as _;
        let _ = err.read_to_string(&mut stderr);
    }
    (status, stderr)
}

#[test]
fn the_bridge_process_passes_halc_conformance_applies_its_rt_settings_and_records_its_log() {
    let device = device();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("bridge-conf");
    let config = bridge_config(dir.path(), &robot, |_| {});
    let bridge = spawn_bridge(&config, &device, dir.path());

    let mut cmd = halc();
    cmd.args([
        "conformance",
        "--cycles",
        "300",
        "--timeout",
        "60",
        "--robot",
        &robot,
    ]);
    let out = output_within(cmd, Duration::from_secs(120));
    let (status, stderr) = stop_bridge(bridge);
    println!("{}", String::from_utf8_lossy(&out.stdout));
    assert_exit(&out, 0);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("PASS: 10 passed, 0 failed"), "{table}");
    assert!(
        table.contains("drive 'serial-bridge'") && table.contains("joints joint1, joint2"),
        "the description is reported: {table}"
    );
    assert!(
        status.is_some_and(|s| s.success()),
        "bridge: {status:?}\n{stderr}"
    );

    // The runner's log of the bridge: complete, one record per period, RT as configured.
    let log = LogReader::open(dir.path().join("bridge-bridge.mcap")).unwrap();
    assert!(log.report().complete, "{:?}", log.report().warnings);
    let summary: serde_json::Value =
        serde_json::from_str(log.summary_json().expect("final summary")).unwrap();
    assert_eq!(summary["drive"], "serial-bridge");
    assert_eq!(summary["clock"], "lockstep");
    assert_eq!(summary["stop_reason"], "signal");
    assert_eq!(summary["last_drive_fault_code"], 0);
    assert_eq!(
        summary["watchdog_trips"], 1,
        "the conformance run trips it once"
    );
    let periods = summary["periods"].as_u64().unwrap();
    assert!(periods >= 300, "{periods} periods");
    let cycles = log.plant_cycles().unwrap();
    assert!(cycles.len() as u64 >= periods, "{} records", cycles.len());
    assert!(cycles
        .last()
        .unwrap()
        .status
        .intersects(StatusWord::STOPPING));
    let rt: serde_json::Value =
        serde_json::from_str(&log.run_info().unwrap().rt_obtained_json).unwrap();
    assert_eq!(rt["policy"], "other", "{rt}");
    assert_eq!(
        rt["timer_slack_ns"], 7_000,
        "the runner applied [plant.rt]: {rt}"
    );
    let entries = &log.run_info().unwrap().entries;
    assert!(
        entries.values().any(|v| v == "serial-bridge"),
        "drive name in the metadata: {entries:?}"
    );
}

/// The unchanged controller (`halc run`, the real binary) against the bridge process: the seam
/// is the contract, nothing else.
#[test]
fn the_unchanged_controller_runs_against_the_serial_bridge() {
    let device = device();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("bridge-halc");
    let config = bridge_config(dir.path(), &robot, |c| {
        c.run.duration_s = 3.0;
        c.plant.watchdog_ms = 500;
        c.plant.torque_limit_nm = vec![50.0; DOF];
    });
    let bridge = spawn_bridge(&config, &device, dir.path());
    let mut cmd = halc();
    cmd.args([
        "run",
        "--fast",
        "--no-record",
        "--json",
        "--drive-timeout",
        "60",
        "--config",
    ])
    .arg(&config);
    let out = output_within(cmd, Duration::from_secs(120));
    let (status, stderr) = stop_bridge(bridge);
    assert_exit(&out, 0);
    let report = json_stdout(&out);
    assert_eq!(report["cycles"], 3000);
    assert_eq!(report["stop"]["kind"], "completed");
    assert!(
        status.is_some_and(|s| s.success()),
        "bridge: {status:?}\n{stderr}"
    );
    // Every command crossed the link to the device process (the final torque-off may still be
    // in flight when the bridge is stopped).
    let log = LogReader::open(dir.path().join("bridge-bridge.mcap")).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(log.summary_json().expect("final summary")).unwrap();
    assert!(summary["commands"].as_u64().unwrap() >= 3000, "{summary}");
    assert_eq!(summary["last_drive_fault_code"], 0);
}

/// The bridge's description for the in-process tests.
fn described(clock: DriveClock, watchdog_ms: u64, limit_nm: f64) -> DriveDescription {
    DriveDescription::builder("serial-bridge", clock)
        .period_ns(PERIOD_NS)
        .watchdog_ms(watchdog_ms)
        .joints(&["joint1", "joint2"], &[limit_nm; DOF])
        .build()
        .unwrap()
}

fn bridge_to(device: &DeviceProcess) -> BridgeDrive<UnixStream> {
    let link = connect(&device.socket);
    link.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    BridgeDrive::connect(link, DOF).unwrap()
}

#[test]
fn conformance_passes_against_the_serial_bridge_on_the_runner_in_process() {
    let device = device();
    let robot = unique_robot("conf-bridge");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let (flag, r, socket) = (stop.clone(), robot.clone(), device.socket.clone());
    let server = std::thread::spawn(move || {
        let link = connect(&socket);
        link.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let bridge = BridgeDrive::connect(link, DOF).unwrap();
        ready_tx.send(()).unwrap();
        let opts = RunnerOptions::new(&r, "bridge");
        let description = described(DriveClock::Lockstep, WATCHDOG_MS, LIMIT_NM);
        run_drive(bridge, &description, &opts, &flag).unwrap()
    });
    ready_rx.recv_timeout(Duration::from_secs(60)).unwrap();

    let opts = ConformanceOptions {
        latency_cycles: 500,
        ..ConformanceOptions::default()
    };
    let report = conformance::run(&robot, &opts).unwrap();
    println!("{report}");
    stop.store(true, Ordering::Relaxed);
    let run = server.join().unwrap();

    assert!(report.all_passed(), "{report}");
    for name in check::ALL {
        assert_eq!(
            report.check(name).unwrap().outcome,
            CheckOutcome::Pass,
            "{name}"
        );
    }
    assert_eq!(
        run.summary.last_drive_fault_code, 0,
        "no link or device fault"
    );
    assert_eq!(run.summary.drive, "serial-bridge");
}

#[test]
fn a_device_killed_under_the_bridge_latches_drive_fault_with_the_link_code() {
    let mut device = device();
    let robot = unique_robot("bridge-kill");
    let bridge = bridge_to(&device);
    let description = described(DriveClock::FreeRunning, WATCHDOG_MS, LIMIT_NM);
    let endpoint = DriveEndpoint::create(&robot, &description).unwrap();
    let mut server = DriveServer::new(bridge, endpoint).unwrap();
    let mut ctrl = ControllerEndpoint::open(&robot).unwrap();

    // Free-running on a fake clock, both endpoints on this thread.
    server.tick(0).unwrap();
    let mut cmd = TorqueCommand::enabled(&[0.1, 0.1]).unwrap();
    cmd.seq = 1;
    ctrl.publish_command(&cmd).unwrap();
    server.tick(PERIOD_NS).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert!(!s.status.intersects(StatusWord::FAULT_MASK));
    assert_eq!(s.tau_applied(), &[0.1, 0.1]);

    device.child.kill().unwrap();
    device.child.wait().unwrap();
    cmd.seq = 2;
    ctrl.publish_command(&cmd).unwrap();
    server.tick(2 * PERIOD_NS).unwrap();
    // The failed exchange is reported by that period's write: its state carries the fault.
    let s = ctrl.receive_state().unwrap().unwrap();
    assert!(
        s.status.intersects(StatusWord::DRIVE_FAULT),
        "{:#x}",
        s.status
    );
    assert!(s.status.intersects(StatusWord::TORQUE_OFF));
    assert_eq!(s.tau_applied(), &[0.0, 0.0]);
    assert_eq!(
        server.stats().last_drive_fault_code,
        fault_code::LINK_CLOSED
    );
}

/// A bridge to a fake device served by a thread of this process over a socket pair.
fn pair(dof: usize) -> (BridgeDrive<UnixStream>, std::thread::JoinHandle<FakeDevice>) {
    let (a, mut b) = UnixStream::pair().unwrap();
    a.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let device = std::thread::spawn(move || {
        let mut d = FakeDevice::new(dof, DeviceModel::default());
        d.serve(&mut b).unwrap();
        d
    });
    (BridgeDrive::connect(a, dof).unwrap(), device)
}

fn at(now_ns: u64) -> CycleTime {
    CycleTime {
        now_ns,
        period_ns: PERIOD_NS,
    }
}

#[test]
fn the_bridge_moves_the_device_only_while_enabled() {
    let (mut bridge, device) = pair(2);
    assert_eq!(bridge.dof(), 2);
    bridge.write(&at(0), &[1.0, -1.0]).unwrap();
    assert_eq!(
        bridge.device_state().qd[..2],
        [0.0, 0.0],
        "disabled: no motion"
    );
    bridge.enable().unwrap();
    bridge.write(&at(1), &[1.0, -1.0]).unwrap();
    let (mut q, mut qd) = ([0.0; 2], [0.0; 2]);
    bridge.read(&at(1), &mut q, &mut qd).unwrap();
    assert!(qd[0] > 0.0 && qd[1] < 0.0, "{qd:?}");
    bridge.disable().unwrap();
    drop(bridge);
    let device = device.join().unwrap();
    assert_eq!(device.frames(), 6);
    assert!(!device.state().enabled);
}

#[test]
fn overspeed_faults_the_device_through_write_and_a_reset_clears_it() {
    let (mut bridge, device) = pair(1);
    bridge.enable().unwrap();
    let mut fault = None;
    for k in 0..200 {
        if let Err(f) = bridge.write(&at(k), &[100.0]) {
            fault = Some(f);
            break;
        }
    }
    assert_eq!(
        fault,
        Some(DriveFault {
            code: fault_code::DEVICE_OVERSPEED
        })
    );
    assert!(
        bridge.enable().is_err(),
        "a faulted device refuses to enable"
    );
    bridge.fault_reset().unwrap();
    bridge.enable().unwrap();
    drop(bridge);
    device.join().unwrap();
}

#[test]
fn a_silent_or_closed_device_becomes_a_link_fault() {
    let (a, b) = UnixStream::pair().unwrap();
    a.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let err = BridgeDrive::connect(a, 1).unwrap_err();
    assert_eq!(err, BridgeError::Link(WireError::Timeout));
    drop(b);

    // A device that answers the connect, then closes the link.
    let (a, mut b) = UnixStream::pair().unwrap();
    a.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let device = std::thread::spawn(move || {
        let mut d = FakeDevice::new(1, DeviceModel::default());
        for _ in 0..2 {
            let request = halc::drive::bridge::wire::Frame::read_from(&mut b).unwrap();
            d.answer(&request).write_to(&mut b).unwrap();
        }
    });
    let mut bridge = BridgeDrive::connect(a, 1).unwrap();
    device.join().unwrap();
    let fault = bridge.write(&at(0), &[0.0]).unwrap_err();
    assert_eq!(fault.code, fault_code::LINK_CLOSED);
    let (mut q, mut qd) = ([0.0], [0.0]);
    assert_eq!(
        bridge.read(&at(0), &mut q, &mut qd),
        Err(fault),
        "the readings are stale"
    );
}

#[test]
fn a_device_with_another_dof_is_refused_at_connect() {
    let (a, mut b) = UnixStream::pair().unwrap();
    a.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let device = std::thread::spawn(move || {
        FakeDevice::new(3, DeviceModel::default())
            .serve(&mut b)
            .unwrap()
    });
    let err = BridgeDrive::connect(a, 2).unwrap_err();
    assert_eq!(
        err,
        BridgeError::Dof {
            got: 3,
            expected: 2
        }
    );
    device.join().unwrap();
}

#[test]
fn a_bridge_configured_free_running_announces_it_in_its_description() {
    let device = device();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("bridge-free");
    let config = bridge_config(dir.path(), &robot, |c| c.plant.clock = PlantClock::Realtime);
    let bridge = spawn_bridge(&config, &device, dir.path());
    let mut ctrl = ControllerEndpoint::wait_for_drive(&robot, Duration::from_secs(60)).unwrap();
    ctrl.wait_for_state(Duration::from_secs(10))
        .unwrap()
        .expect("a state");
    let d = ctrl.description().unwrap();
    assert_eq!(d.clock(), Some(DriveClock::FreeRunning));
    assert_eq!(d.drive_name(), "serial-bridge");
    drop(ctrl);
    let (status, stderr) = stop_bridge(bridge);
    assert!(status.is_some_and(|s| s.success()), "{status:?}\n{stderr}");
}
