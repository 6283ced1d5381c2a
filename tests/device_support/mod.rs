//! The fake serial device the bridge tests talk to: answers the `halc::drive::bridge::wire`
//! frames of one bridge at a time and integrates a damped inertia per joint. Test
//! infrastructure, not product API: it lives with the tests (and `examples/fake_serial_device.rs`
//! includes this file to run it by hand).
//!
//! The tests run it in a process of its own by re-executing their own test binary on the
//! ignored helper test `child_fake_device_helper` (see [`DeviceProcess`]): no extra binary to
//! build or link, the helper starts in milliseconds.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use halc::contract::MAX_DOF;
use halc::drive::bridge::fault_code;
use halc::drive::bridge::wire::{kind, nack, DeviceState, Frame, WireError, PROTOCOL_VERSION};

/// Environment variable naming the socket the helper process listens on.
pub const SOCKET_ENV: &str = "HALC_DEVICE_SOCKET";

/// Environment variable with the helper's joint count (default 2).
pub const DOF_ENV: &str = "HALC_DEVICE_DOF";

/// Parameters of the fake device's per-joint model `I qdd = tau - b qd`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceModel {
    /// Joint inertia [kg m^2].
    pub inertia_kgm2: f64,
    /// Viscous damping [Nm s/rad].
    pub damping_nms_rad: f64,
    /// Speed beyond which the device faults ([`fault_code::DEVICE_OVERSPEED`]) [rad/s].
    pub max_speed_rad_s: f64,
}

impl Default for DeviceModel {
    fn default() -> Self {
        Self {
            inertia_kgm2: 0.05,
            damping_nms_rad: 0.1,
            max_speed_rad_s: 50.0,
        }
    }
}

/// The fake device: answers [`wire`] requests and integrates [`DeviceModel`] per joint. Torque
/// is applied only while enabled and not faulted.
#[derive(Debug, Clone)]
pub struct FakeDevice {
    model: DeviceModel,
    state: DeviceState,
    frames: u64,
}

impl FakeDevice {
    /// A device with `dof` joints at rest at `q = 0`.
    pub fn new(dof: usize, model: DeviceModel) -> Self {
        assert!((1..=MAX_DOF).contains(&dof), "dof {dof} out of range");
        Self {
            model,
            state: DeviceState {
                dof,
                enabled: false,
                fault_code: 0,
                q: [0.0; MAX_DOF],
                qd: [0.0; MAX_DOF],
            },
            frames: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> &DeviceState {
        &self.state
    }

    /// Requests answered so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Answers requests on `link` until the peer closes it; returns the requests answered.
    /// A malformed request is answered with `NACK`; other link errors end serving.
    pub fn serve(&mut self, link: &mut (impl Read + Write)) -> Result<u64, WireError> {
        loop {
            let reply = match Frame::read_from(link) {
                Ok(request) => self.answer(&request),
                Err(WireError::Closed) => return Ok(self.frames),
                Err(WireError::Crc) => nack_frame(nack::CRC),
                Err(WireError::Length(_)) => nack_frame(nack::BAD_LENGTH),
                Err(e) => return Err(e),
            };
            self.frames += 1;
            reply.write_to(link)?;
            link.flush()?;
        }
    }

    /// The reply to one request.
    pub fn answer(&mut self, request: &Frame) -> Frame {
        match request.kind {
            kind::HELLO if request.payload().is_empty() => {
                let mut f = Frame::new(kind::HELLO_ACK);
                f.push(&[PROTOCOL_VERSION, self.state.dof as u8]);
                f
            }
            kind::READ_STATE if request.payload().is_empty() => self.state.to_frame(),
            kind::SET_TORQUE => match self.set_torque(request) {
                Some(()) => self.state.to_frame(),
                None => nack_frame(nack::BAD_LENGTH),
            },
            kind::ENABLE if request.payload().is_empty() => {
                if self.state.fault_code == 0 {
                    self.state.enabled = true;
                }
                ack(self.state.fault_code)
            }
            kind::DISABLE if request.payload().is_empty() => {
                self.state.enabled = false;
                ack(0)
            }
            kind::RESET if request.payload().is_empty() => {
                self.state.fault_code = 0;
                self.state.enabled = false;
                ack(0)
            }
            kind::HELLO | kind::READ_STATE | kind::ENABLE | kind::DISABLE | kind::RESET => {
                nack_frame(nack::BAD_LENGTH)
            }
            _ => nack_frame(nack::UNKNOWN_KIND),
        }
    }

    fn set_torque(&mut self, request: &Frame) -> Option<()> {
        let mut r = request.reader();
        let period_ns = r.u64()?;
        let dof = r.u8()? as usize;
        if dof != self.state.dof {
            return None;
        }
        let mut tau = [0.0; MAX_DOF];
        for t in tau.iter_mut().take(dof) {
            *t = r.f64()?;
        }
        if !r.is_empty() {
            return None;
        }
        if !self.state.enabled || self.state.fault_code != 0 {
            tau = [0.0; MAX_DOF];
        }
        const SUBSTEPS: u32 = 4;
        let h = period_ns as f64 * 1e-9 / f64::from(SUBSTEPS);
        let m = self.model;
        for _ in 0..SUBSTEPS {
            let joints = self.state.q.iter_mut().zip(self.state.qd.iter_mut());
            for ((q, qd), tau) in joints.zip(&tau).take(dof) {
                let qdd = (tau - m.damping_nms_rad * *qd) / m.inertia_kgm2;
                *qd += qdd * h;
                *q += *qd * h;
            }
        }
        if self.state.qd[..dof]
            .iter()
            .any(|v| v.abs() > m.max_speed_rad_s)
        {
            self.state.fault_code = fault_code::DEVICE_OVERSPEED;
            self.state.enabled = false;
        }
        Some(())
    }
}

fn ack(code: u32) -> Frame {
    let mut f = Frame::new(kind::ACK);
    f.push_u32(code);
    f
}

fn nack_frame(reason: u8) -> Frame {
    let mut f = Frame::new(kind::NACK);
    f.push(&[reason]);
    f
}

/// The helper process's body: listens on `$HALC_DEVICE_SOCKET` and serves one bridge
/// connection after another (a fresh device per connection, as after a power cycle) until
/// killed.
pub fn serve_from_env() {
    let path = std::env::var(SOCKET_ENV).expect("HALC_DEVICE_SOCKET");
    let dof = std::env::var(DOF_ENV)
        .ok()
        .and_then(|d| d.parse().ok())
        .unwrap_or(2);
    serve_socket(Path::new(&path), dof).unwrap();
}

/// Listens on `socket` (replacing a stale file) and serves bridges one after another.
pub fn serve_socket(socket: &Path, dof: usize) -> std::io::Result<()> {
    let _ = std::fs::remove_file(socket);
    let listener = UnixListener::bind(socket)?;
    for stream in listener.incoming() {
        let mut stream = stream?;
        let mut device = FakeDevice::new(dof, DeviceModel::default());
        match device.serve(&mut stream) {
            Ok(frames) => eprintln!("bridge disconnected after {frames} requests"),
            Err(e) => eprintln!("link error after {} requests: {e}", device.frames()),
        }
    }
    Ok(())
}

/// The fake device in a child process: this test binary re-executed on `helper_test` (the
/// harness name of the ignored test that calls [`serve_from_env`]), killed on drop.
pub struct DeviceProcess {
    /// The child.
    pub child: Child,
    /// The socket it listens on.
    pub socket: PathBuf,
    _dir: tempfile::TempDir,
}

impl DeviceProcess {
    /// Starts the helper with `dof` joints; returns at once (see [`connect`]).
    pub fn start(helper_test: &str, dof: usize) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let socket = dir.path().join("device.sock");
        let child = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", helper_test, "--ignored", "--nocapture"])
            .env(SOCKET_ENV, &socket)
            .env(DOF_ENV, dof.to_string())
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

    /// Waits until the socket accepts a connection (the helper is up).
    pub fn wait_until_listening(&self) {
        drop(connect(&self.socket));
    }
}

impl Drop for DeviceProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Connects to the device at `socket`, retrying for up to 30 s while it starts.
pub fn connect(socket: &Path) -> UnixStream {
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
