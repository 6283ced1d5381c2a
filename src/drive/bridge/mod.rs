//! A second, independent drive implementation proving the seam: [`BridgeDrive`] implements
//! [`Drive`] by talking to a device over the byte framing of [`wire`] (any `Read + Write`
//! stream: a Unix socket here, a serial line on hardware).
//!
//! The drive runner and the [`DriveServer`](super::DriveServer) in front of the bridge do
//! everything the contract requires (description, handshake, watchdog, validation, clamping,
//! latching, recording); the bridge only moves torques and encoder readings across the link and
//! returns link or device trouble as [`DriveFault`]s (codes in [`fault_code`]). Each exchange is
//! one request and one reply with fixed buffers; the caller bounds it by the stream's read
//! timeout.
//!
//! `examples/serial_drive_bridge.rs` is the bridge process (the device-specific part: the link
//! and this drive, on [`super::run_drive`]); the fake device it talks to in the tests and the
//! demo lives with the tests (`tests/device_support/`). See `docs/drive-interface.md`.

pub mod wire;

use std::io::{Read, Write};

use super::{CycleTime, Drive, DriveFault};
use wire::{kind, DeviceState, Frame, WireError, PROTOCOL_VERSION};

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
    fn dof(&self) -> usize {
        self.state.dof
    }

    /// The encoder readings of the last exchange; a link fault makes them unusable.
    fn read(&mut self, _time: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        let dof = self.state.dof;
        q.copy_from_slice(&self.state.q[..dof]);
        qd.copy_from_slice(&self.state.qd[..dof]);
        match self.link_fault {
            Some(code) => Err(DriveFault { code }),
            None => Ok(()),
        }
    }

    /// One `SET_TORQUE` exchange; the reply is the device's state after the period. A link
    /// fault stays until a successful `fault_reset`; a device fault is reported while the
    /// device reports it.
    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        let mut frame = Frame::new(kind::SET_TORQUE);
        frame.push_u64(time.period_ns).push(&[tau.len() as u8]);
        for t in tau {
            frame.push_f64(*t);
        }
        self.exchanges += 1;
        match request(&mut self.link, &frame).and_then(|r| DeviceState::from_frame(&r)) {
            Ok(state) if state.dof == self.state.dof => self.state = state,
            Ok(_) => self.link_fault = Some(fault_code::LINK_PROTOCOL),
            Err(e) => self.link_fault = Some(fault_code::of(e)),
        }
        match (self.link_fault, self.state.fault_code) {
            (Some(code), _) => Err(DriveFault { code }),
            (None, 0) => Ok(()),
            (None, code) => Err(DriveFault { code }),
        }
    }

    fn enable(&mut self) -> Result<(), DriveFault> {
        match self.command(kind::ENABLE) {
            Ok(0) => Ok(()),
            Ok(code) | Err(code) => Err(DriveFault { code }),
        }
    }

    fn disable(&mut self) -> Result<(), DriveFault> {
        self.command(kind::DISABLE).map(drop).map_err(|code| {
            self.link_fault = Some(code);
            DriveFault { code }
        })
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
}
