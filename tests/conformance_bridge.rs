//! The second drive implementation (`drive::bridge`) passes conformance: the fake device runs
//! in a child process behind a Unix socket, the bridge (`BridgeDrive` served by the generic
//! `DriveServer`) in a thread, and `conformance::run` talks to it through the contract.

use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use halc::contract::DriveEndpoint;
use halc::drive::bridge::{fault_code, BridgeDrive, DeviceModel, FakeDevice};
use halc::drive::conformance::{self, check, CheckOutcome, ConformanceOptions};
use halc::drive::{DriveServer, DriveServerConfig};

use crate::support;

const DOF: usize = 2;
const PERIOD_NS: u64 = 1_000_000;
const WATCHDOG_MS: u64 = 100;
const LIMIT_NM: f64 = 5.0;

/// Child-process helper: the fake device, serving one connection on `HALC_DEVICE_SOCKET`.
#[test]
#[ignore = "helper run as a child process by the tests below"]
fn child_fake_device_helper() {
    let path = std::env::var("HALC_DEVICE_SOCKET").expect("HALC_DEVICE_SOCKET");
    let listener = UnixListener::bind(&path).unwrap();
    let (mut stream, _) = listener.accept().unwrap();
    let mut device = FakeDevice::new(DOF, DeviceModel::default());
    device.serve(&mut stream).unwrap();
}

struct DeviceProcess {
    child: Child,
    socket: PathBuf,
    _dir: tempfile::TempDir,
}

impl DeviceProcess {
    fn start() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let socket = dir.path().join("device.sock");
        let child = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                &support::test_name(module_path!(), "child_fake_device_helper"),
                "--ignored",
            ])
            .env("HALC_DEVICE_SOCKET", &socket)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Self {
            child,
            socket,
            _dir: dir,
        }
    }
}

impl Drop for DeviceProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn connect(socket: &Path) -> UnixStream {
    let start = Instant::now();
    loop {
        match UnixStream::connect(socket) {
            Ok(s) => return s,
            Err(_) if start.elapsed() < Duration::from_secs(30) => {
                std::thread::sleep(Duration::from_millis(10))
            }
            Err(e) => panic!("fake device did not come up: {e}"),
        }
    }
}

/// The bridge to `device`, served in lockstep as `robot` in a thread until `stop`; returns once
/// its services are up. The thread yields the server's stats and the link exchanges.
fn serve_bridge(
    device: &DeviceProcess,
    robot: &str,
    watchdog_ms: u64,
    limit_nm: f64,
    stop: &Arc<AtomicBool>,
) -> std::thread::JoinHandle<(halc::drive::DriveServerStats, u64)> {
    let (ready_tx, ready_rx) = mpsc::channel();
    let (flag, r, socket) = (stop.clone(), robot.to_owned(), device.socket.clone());
    let server = std::thread::spawn(move || {
        let link = connect(&socket);
        link.set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let bridge = BridgeDrive::connect(link, DOF).unwrap();
        let endpoint = DriveEndpoint::create(&r).unwrap();
        let config = DriveServerConfig::new(PERIOD_NS, watchdog_ms, limit_nm);
        let mut server = DriveServer::new(bridge, endpoint, config).unwrap();
        ready_tx.send(()).unwrap();
        let stats = server.serve_lockstep(&flag).unwrap();
        (stats, server.into_drive().exchanges())
    });
    ready_rx.recv_timeout(Duration::from_secs(60)).unwrap();
    server
}

#[test]
fn conformance_passes_against_the_serial_bridge_to_a_fake_device_process() {
    let device = DeviceProcess::start();
    let robot = format!("t{}-conf-bridge", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_bridge(&device, &robot, WATCHDOG_MS, LIMIT_NM, &stop);

    let mut opts = ConformanceOptions::new(PERIOD_NS, WATCHDOG_MS, DOF).with_tau_limit(LIMIT_NM);
    opts.latency_cycles = 500;
    let report = conformance::run(&robot, &opts).unwrap();
    println!("{report}");
    stop.store(true, Ordering::Relaxed);
    let (stats, exchanges) = server.join().unwrap();

    assert!(report.all_passed(), "{report}");
    for name in check::ALL {
        assert_eq!(
            report.check(name).unwrap().outcome,
            CheckOutcome::Pass,
            "{name}"
        );
    }
    // Every period crossed the link: one SET_TORQUE exchange per advanced period.
    assert!(
        exchanges >= stats.periods,
        "{exchanges} < {}",
        stats.periods
    );
    assert_eq!(stats.last_drive_fault_code, 0, "no link or device fault");
}

#[test]
fn a_device_killed_under_the_bridge_latches_drive_fault_with_the_link_code() {
    let mut device = DeviceProcess::start();
    let robot = format!("t{}-bridge-kill", std::process::id());
    let link = connect(&device.socket);
    link.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let bridge = BridgeDrive::connect(link, DOF).unwrap();
    let endpoint = DriveEndpoint::create(&robot).unwrap();
    let config = DriveServerConfig::new(PERIOD_NS, WATCHDOG_MS, LIMIT_NM);
    let mut server = DriveServer::new(bridge, endpoint, config).unwrap();
    let mut ctrl = halc::contract::ControllerEndpoint::open(&robot).unwrap();

    // Free-running on a fake clock, both endpoints on this thread.
    server.tick(0).unwrap();
    let mut cmd = halc::contract::TorqueCommand::enabled(&[0.1, 0.1]).unwrap();
    cmd.seq = 1;
    ctrl.publish_command(&cmd).unwrap();
    server.tick(PERIOD_NS).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert_eq!(s.status & halc::contract::status::FAULT_MASK, 0);
    assert_eq!(s.tau_applied(), &[0.1, 0.1]);

    device.child.kill().unwrap();
    device.child.wait().unwrap();
    cmd.seq = 2;
    ctrl.publish_command(&cmd).unwrap();
    server.tick(2 * PERIOD_NS).unwrap();
    server.tick(3 * PERIOD_NS).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert_ne!(
        s.status & halc::contract::status::DRIVE_FAULT,
        0,
        "{:#x}",
        s.status
    );
    assert_ne!(s.status & halc::contract::status::TORQUE_OFF, 0);
    assert_eq!(
        server.stats().last_drive_fault_code,
        fault_code::LINK_CLOSED
    );
}

/// The unchanged controller (`halc run`, the real binary) against the bridge: the seam is the
/// contract, nothing else.
#[test]
fn the_unchanged_controller_runs_against_the_serial_bridge() {
    let device = DeviceProcess::start();
    let robot = format!("t{}-bridge-halc", std::process::id());
    let stop = Arc::new(AtomicBool::new(false));
    let server = serve_bridge(&device, &robot, 500, 50.0, &stop);

    let dir = tempfile::tempdir().unwrap();
    let mut config = halc::config::Config::paper_default();
    config.robot.name = robot.clone();
    config.run.duration_s = 3.0;
    let path = dir.path().join("bridge.toml");
    std::fs::write(&path, config.to_toml_string().unwrap()).unwrap();
    let out = Command::new(support::halc_path())
        .args(["run", "--fast", "--no-record", "--json", "--config"])
        .arg(&path)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    stop.store(true, Ordering::Relaxed);
    let (stats, exchanges) = server.join().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["cycles"], 3000);
    assert_eq!(report["stop"]["kind"], "completed");
    // Every command crossed the link to the device process (the final torque-off may still be
    // in flight when the server is stopped).
    assert!(stats.commands >= 3000, "{} commands", stats.commands);
    assert!(exchanges >= 3000, "{exchanges} exchanges");
    assert_eq!(stats.last_drive_fault_code, 0);
}
