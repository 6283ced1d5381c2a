//! A second, independent drive implementation proving the seam: [`BridgeDrive`] implements
//! [`Drive`] by talking to a device over the byte framing of [`wire`] (any `Read + Write`
//! stream: a Unix socket here, a serial line on hardware), and [`FakeDevice`] is the device: a
//! separate process (or thread) integrating a simple per-joint model.
//!
//! The [`DriveServer`](super::DriveServer) in front of the bridge does everything the contract
//! requires (handshake, watchdog, validation, clamping, latching); the bridge only moves torques
//! and encoder readings across the link and turns link or device trouble into
//! [`DriveFault`]s (codes in [`fault_code`]). Each exchange is one request and one reply with
//! fixed buffers; the caller bounds it by the stream's read timeout.
//!
//! Run as two processes with `examples/fake_serial_device.rs` and
//! `examples/serial_drive_bridge.rs`; see `docs/drive-interface.md`.

pub mod wire;

use std::io::{Read, Write};

use crate::contract::MAX_DOF;

use super::{Drive, DriveFault};
use wire::{kind, nack, DeviceState, Frame, WireError, PROTOCOL_VERSION};

/// Fault codes reported by the bridge ([`DriveFault::code`]). Codes below 0x1000 come from the
/// device.
pub mod fault_code {
    /// Device: a joint exceeded its speed limit.
    pub const DEVICE_OVERSPEED: u32 = 0x0001;
    /// Link: no complete reply within the read timeout.
    pub const LINK_TIMEOUT: u32 = 0x1001;
    /// Link: a reply failed its CRC.
    pub const LINK_CRC: u32 = 0x1002;
    /// Link: a malformed or unexpected reply, or a `NACK`.
    pub const LINK_PROTOCOL: u32 = 0x1003;
    /// Link: the device closed the stream or another I/O error.
    pub const LINK_CLOSED: u32 = 0x1004;

    /// The code for a link error.
    pub fn of(e: super::WireError) -> u32 {
        match e {
            super::WireError::Timeout => LINK_TIMEOUT,
            super::WireError::Crc => LINK_CRC,
            super::WireError::Length(_) | super::WireError::Unexpected { .. } => LINK_PROTOCOL,
            super::WireError::Closed | super::WireError::Io(_) => LINK_CLOSED,
        }
    }
}

/// Why a bridge could not connect to its device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BridgeError {
    /// The link failed during the `HELLO` / `READ_STATE` exchange.
    #[error("device link failed: {0}")]
    Link(WireError),
    /// The device speaks another protocol version.
    #[error("device protocol version {got}, expected {expected}", expected = PROTOCOL_VERSION)]
    Version {
        /// The device's version.
        got: u8,
    },
    /// The device has another number of joints than the bridge was built for.
    #[error("device has {got} joints, expected {expected}")]
    Dof {
        /// The device's dof.
        got: usize,
        /// The bridge's dof.
        expected: usize,
    },
}

/// A [`Drive`] that forwards torques to a device over [`wire`] frames and reads its state back.
#[derive(Debug)]
pub struct BridgeDrive<S: Read + Write> {
    link: S,
    state: DeviceState,
    link_fault: Option<u32>,
    exchanges: u64,
}

impl<S: Read + Write> BridgeDrive<S> {
    /// Connects over `link` (set its read timeout first): `HELLO` checks the protocol version
    /// and that the device has `dof` joints, `READ_STATE` reads the initial state.
    pub fn connect(mut link: S, dof: usize) -> Result<Self, BridgeError> {
        let reply = request(&mut link, &Frame::new(kind::HELLO)).map_err(BridgeError::Link)?;
        let mut r = reply.reader();
        let (version, device_dof) = match (reply.kind, r.u8(), r.u8()) {
            (kind::HELLO_ACK, Some(v), Some(d)) if r.is_empty() => (v, d as usize),
            _ => {
                return Err(BridgeError::Link(WireError::Unexpected {
                    kind: reply.kind,
                    len: reply.payload().len() as u8,
                }))
            }
        };
        if version != PROTOCOL_VERSION {
            return Err(BridgeError::Version { got: version });
        }
        if device_dof != dof {
            return Err(BridgeError::Dof {
                got: device_dof,
                expected: dof,
            });
        }
        let reply = request(&mut link, &Frame::new(kind::READ_STATE)).map_err(BridgeError::Link)?;
        let state = DeviceState::from_frame(&reply).map_err(BridgeError::Link)?;
        Ok(Self {
            link,
            state,
            link_fault: None,
            exchanges: 2,
        })
    }

    /// The last state read from the device.
    pub fn device_state(&self) -> &DeviceState {
        &self.state
    }

    /// Request/reply exchanges done so far.
    pub fn exchanges(&self) -> u64 {
        self.exchanges
    }

    /// Sends a command without payload and expects an `ACK`; returns its fault code.
    fn command(&mut self, command_kind: u8) -> Result<u32, u32> {
        self.exchanges += 1;
        let reply = request(&mut self.link, &Frame::new(command_kind)).map_err(fault_code::of)?;
        let mut r = reply.reader();
        match (reply.kind, r.u32()) {
            (kind::ACK, Some(code)) if r.is_empty() => Ok(code),
            _ => Err(fault_code::LINK_PROTOCOL),
        }
    }
}

/// Writes `frame` and reads one reply; a `NACK` is a protocol error.
fn request(link: &mut (impl Read + Write), frame: &Frame) -> Result<Frame, WireError> {
    frame.write_to(link)?;
    link.flush()?;
    let reply = Frame::read_from(link)?;
    if reply.kind == kind::NACK {
        return Err(WireError::Unexpected {
            kind: reply.kind,
            len: reply.payload().len() as u8,
        });
    }
    Ok(reply)
}

impl<S: Read + Write> Drive for BridgeDrive<S> {
    fn name(&self) -> &str {
        "serial-bridge"
    }

    fn dof(&self) -> usize {
        self.state.dof
    }

    fn read_state(&mut self, q: &mut [f64], qd: &mut [f64]) {
        let dof = self.state.dof;
        q.copy_from_slice(&self.state.q[..dof]);
        qd.copy_from_slice(&self.state.qd[..dof]);
    }

    fn apply_torque(&mut self, tau: &[f64], period_ns: u64) {
        let mut frame = Frame::new(kind::SET_TORQUE);
        frame.push_u64(period_ns).push(&[tau.len() as u8]);
        for t in tau {
            frame.push_f64(*t);
        }
        self.exchanges += 1;
        match request(&mut self.link, &frame).and_then(|r| DeviceState::from_frame(&r)) {
            Ok(state) if state.dof == self.state.dof => self.state = state,
            Ok(_) => self.link_fault = Some(fault_code::LINK_PROTOCOL),
            Err(e) => self.link_fault = Some(fault_code::of(e)),
        }
    }

    fn enable(&mut self) -> Result<(), DriveFault> {
        match self.command(kind::ENABLE) {
            Ok(0) => Ok(()),
            Ok(code) | Err(code) => Err(DriveFault { code }),
        }
    }

    fn disable(&mut self) {
        if let Err(code) = self.command(kind::DISABLE) {
            self.link_fault = Some(code);
        }
    }

    fn fault_reset(&mut self) -> Result<(), DriveFault> {
        match self.command(kind::RESET) {
            Ok(0) => {
                self.link_fault = None;
                self.state.fault_code = 0;
                Ok(())
            }
            Ok(code) | Err(code) => Err(DriveFault { code }),
        }
    }

    fn fault(&self) -> Option<DriveFault> {
        match (self.link_fault, self.state.fault_code) {
            (Some(code), _) => Some(DriveFault { code }),
            (None, 0) => None,
            (None, code) => Some(DriveFault { code }),
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixStream;
    use std::time::Duration;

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

    #[test]
    fn the_bridge_moves_the_device_only_while_enabled() {
        let (mut bridge, device) = pair(2);
        assert_eq!(bridge.dof(), 2);
        bridge.apply_torque(&[1.0, -1.0], 1_000_000);
        assert_eq!(
            bridge.device_state().qd[..2],
            [0.0, 0.0],
            "disabled: no motion"
        );
        bridge.enable().unwrap();
        bridge.apply_torque(&[1.0, -1.0], 1_000_000);
        let (mut q, mut qd) = ([0.0; 2], [0.0; 2]);
        bridge.read_state(&mut q, &mut qd);
        assert!(qd[0] > 0.0 && qd[1] < 0.0, "{qd:?}");
        assert!(bridge.fault().is_none());
        bridge.disable();
        drop(bridge);
        let device = device.join().unwrap();
        assert_eq!(device.frames(), 6);
        assert!(!device.state().enabled);
    }

    #[test]
    fn overspeed_faults_the_device_and_a_reset_clears_it() {
        let (mut bridge, device) = pair(1);
        bridge.enable().unwrap();
        for _ in 0..200 {
            bridge.apply_torque(&[100.0], 1_000_000);
        }
        assert_eq!(
            bridge.fault(),
            Some(DriveFault {
                code: fault_code::DEVICE_OVERSPEED
            })
        );
        assert!(
            bridge.enable().is_err(),
            "a faulted device refuses to enable"
        );
        bridge.fault_reset().unwrap();
        assert!(bridge.fault().is_none());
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

        let (mut bridge, device) = pair(1);
        drop(device); // the device thread keeps serving until the bridge closes...
        let (a, b) = UnixStream::pair().unwrap();
        drop(b); // ...so swap in a dead link
        bridge.link = a;
        bridge.apply_torque(&[0.0], 1_000_000);
        assert_eq!(
            bridge.fault(),
            Some(DriveFault {
                code: fault_code::LINK_CLOSED
            })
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
}
