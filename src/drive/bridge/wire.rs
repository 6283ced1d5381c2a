//! The byte framing between [`super::BridgeDrive`] and a device: length-prefixed, CRC-checked
//! frames over any byte stream (a Unix socket, a pipe, a serial line).
//!
//! ```text
//! offset  size  field
//! 0       1     SYNC0 = 0xA5
//! 1       1     SYNC1 = 0x5A
//! 2       1     kind (see `kind`)
//! 3       1     len: payload bytes, 0..=MAX_PAYLOAD
//! 4       len   payload (little-endian numbers, f64 as IEEE 754)
//! 4+len   2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over kind, len and payload, LE
//! ```
//!
//! Requests (bridge -> device) and replies (device -> bridge), one reply per request:
//!
//! | request | payload | reply |
//! |---|---|---|
//! | `HELLO` 0x01 | none | `HELLO_ACK` 0x81: protocol version u8, dof u8 |
//! | `READ_STATE` 0x02 | none | `STATE` 0x82 |
//! | `SET_TORQUE` 0x03 | period_ns u64, dof u8, dof x tau f64 [Nm] | `STATE` 0x82 after integrating one period |
//! | `ENABLE` 0x04, `DISABLE` 0x05, `RESET` 0x06 | none | `ACK` 0x86: fault code u32 (0 = ok) |
//! | any malformed frame | | `NACK` 0xFF: reason u8 (1 CRC, 2 unknown kind, 3 bad length) |
//!
//! `STATE` payload: dof u8, flags u8 (bit 0 enabled), fault code u32, then per joint q f64
//! [rad] and qd f64 [rad/s]. Encoding and decoding use fixed buffers and never allocate.

use std::io::{Read, Write};

use crate::contract::MAX_DOF;

/// First sync byte.
pub const SYNC0: u8 = 0xA5;
/// Second sync byte.
pub const SYNC1: u8 = 0x5A;
/// Protocol version announced in `HELLO_ACK`.
pub const PROTOCOL_VERSION: u8 = 1;
/// Largest payload: a `STATE` for [`MAX_DOF`] joints.
pub const MAX_PAYLOAD: usize = 6 + 16 * MAX_DOF;
/// Largest frame on the wire.
pub const MAX_FRAME: usize = 4 + MAX_PAYLOAD + 2;

/// Frame kinds.
pub mod kind {
    /// Bridge asks for the protocol version and dof.
    pub const HELLO: u8 = 0x01;
    /// Bridge asks for the current state.
    pub const READ_STATE: u8 = 0x02;
    /// Bridge sets the torque for one period.
    pub const SET_TORQUE: u8 = 0x03;
    /// Bridge enables the power stage.
    pub const ENABLE: u8 = 0x04;
    /// Bridge disables the power stage.
    pub const DISABLE: u8 = 0x05;
    /// Bridge clears the device's fault.
    pub const RESET: u8 = 0x06;
    /// Device answers `HELLO`.
    pub const HELLO_ACK: u8 = 0x81;
    /// Device reports its state.
    pub const STATE: u8 = 0x82;
    /// Device acknowledges `ENABLE`, `DISABLE` or `RESET`.
    pub const ACK: u8 = 0x86;
    /// Device refuses a malformed frame.
    pub const NACK: u8 = 0xFF;
}

/// `NACK` reasons.
pub mod nack {
    /// The CRC did not match.
    pub const CRC: u8 = 1;
    /// Unknown frame kind.
    pub const UNKNOWN_KIND: u8 = 2;
    /// The payload length does not fit the kind.
    pub const BAD_LENGTH: u8 = 3;
}

/// Why a frame could not be read or written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// The stream timed out (no complete frame within the read timeout).
    #[error("link timeout")]
    Timeout,
    /// The peer closed the stream.
    #[error("link closed")]
    Closed,
    /// Another I/O error, by OS error code (0 if none).
    #[error("link I/O error (os error {0})")]
    Io(i32),
    /// The CRC did not match.
    #[error("frame CRC mismatch")]
    Crc,
    /// The length byte exceeds [`MAX_PAYLOAD`].
    #[error("frame length {0} exceeds the maximum payload")]
    Length(u8),
    /// A reply of an unexpected kind or layout.
    #[error("unexpected frame kind {kind:#04x} with {len} payload bytes")]
    Unexpected {
        /// Its kind.
        kind: u8,
        /// Its payload length.
        len: u8,
    },
}

impl From<std::io::Error> for WireError {
    fn from(e: std::io::Error) -> Self {
        match e.kind() {
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => WireError::Timeout,
            std::io::ErrorKind::UnexpectedEof
            | std::io::ErrorKind::BrokenPipe
            | std::io::ErrorKind::ConnectionReset => WireError::Closed,
            _ => WireError::Io(e.raw_os_error().unwrap_or(0)),
        }
    }
}

/// CRC-16/CCITT-FALSE of `data` (check value of `"123456789"`: 0x29B1).
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for byte in data {
        crc ^= u16::from(*byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// One decoded frame: kind and payload in a fixed buffer.
#[derive(Clone, Copy)]
pub struct Frame {
    /// Frame kind.
    pub kind: u8,
    len: u8,
    payload: [u8; MAX_PAYLOAD],
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Frame")
            .field("kind", &self.kind)
            .field("payload", &self.payload())
            .finish()
    }
}

impl Frame {
    /// An empty frame of `kind`.
    pub fn new(kind: u8) -> Self {
        Self {
            kind,
            len: 0,
            payload: [0; MAX_PAYLOAD],
        }
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.payload[..self.len as usize]
    }

    /// Appends bytes to the payload (panics beyond [`MAX_PAYLOAD`]: a programming error).
    pub fn push(&mut self, bytes: &[u8]) -> &mut Self {
        let start = self.len as usize;
        self.payload[start..start + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len() as u8;
        self
    }

    /// Appends a little-endian `u32`.
    pub fn push_u32(&mut self, v: u32) -> &mut Self {
        self.push(&v.to_le_bytes())
    }

    /// Appends a little-endian `u64`.
    pub fn push_u64(&mut self, v: u64) -> &mut Self {
        self.push(&v.to_le_bytes())
    }

    /// Appends a little-endian `f64`.
    pub fn push_f64(&mut self, v: f64) -> &mut Self {
        self.push(&v.to_le_bytes())
    }

    /// Encodes the frame into `out`; returns the number of bytes used.
    pub fn encode(&self, out: &mut [u8; MAX_FRAME]) -> usize {
        let len = self.len as usize;
        out[0] = SYNC0;
        out[1] = SYNC1;
        out[2] = self.kind;
        out[3] = self.len;
        out[4..4 + len].copy_from_slice(self.payload());
        let crc = crc16(&out[2..4 + len]);
        out[4 + len..6 + len].copy_from_slice(&crc.to_le_bytes());
        6 + len
    }

    /// Writes the frame to `w` in one `write_all`.
    pub fn write_to(&self, w: &mut impl Write) -> Result<(), WireError> {
        let mut buf = [0u8; MAX_FRAME];
        let n = self.encode(&mut buf);
        w.write_all(&buf[..n])?;
        Ok(())
    }

    /// Reads the next frame from `r`, skipping bytes until the sync pair.
    pub fn read_from(r: &mut impl Read) -> Result<Self, WireError> {
        let mut byte = [0u8; 1];
        let mut previous = 0u8;
        loop {
            read_exact(r, &mut byte)?;
            if previous == SYNC0 && byte[0] == SYNC1 {
                break;
            }
            previous = byte[0];
        }
        let mut header = [0u8; 2];
        read_exact(r, &mut header)?;
        let (kind, len) = (header[0], header[1]);
        if len as usize > MAX_PAYLOAD {
            return Err(WireError::Length(len));
        }
        let mut frame = Frame::new(kind);
        frame.len = len;
        read_exact(r, &mut frame.payload[..len as usize])?;
        let mut crc = [0u8; 2];
        read_exact(r, &mut crc)?;
        let mut covered = [0u8; 2 + MAX_PAYLOAD];
        covered[..2].copy_from_slice(&header);
        covered[2..2 + len as usize].copy_from_slice(frame.payload());
        if crc16(&covered[..2 + len as usize]) != u16::from_le_bytes(crc) {
            return Err(WireError::Crc);
        }
        Ok(frame)
    }

    /// Payload cursor for decoding.
    pub fn reader(&self) -> PayloadReader<'_> {
        PayloadReader {
            bytes: self.payload(),
            at: 0,
        }
    }
}

fn read_exact(r: &mut impl Read, buf: &mut [u8]) -> Result<(), WireError> {
    r.read_exact(buf).map_err(WireError::from)
}

/// Reads little-endian fields from a payload; every read checks the remaining length.
#[derive(Debug)]
pub struct PayloadReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl PayloadReader<'_> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let chunk = self.bytes.get(self.at..self.at + N)?;
        self.at += N;
        chunk.try_into().ok()
    }

    /// The next `u8`.
    pub fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }

    /// The next `u32`.
    pub fn u32(&mut self) -> Option<u32> {
        self.take::<4>().map(u32::from_le_bytes)
    }

    /// The next `u64`.
    pub fn u64(&mut self) -> Option<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }

    /// The next `f64`.
    pub fn f64(&mut self) -> Option<f64> {
        self.take::<8>().map(f64::from_le_bytes)
    }

    /// True when every byte was read.
    pub fn is_empty(&self) -> bool {
        self.at == self.bytes.len()
    }
}

/// A device state as carried by a `STATE` frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceState {
    /// Joints.
    pub dof: usize,
    /// The power stage is enabled.
    pub enabled: bool,
    /// Device fault code (0: none).
    pub fault_code: u32,
    /// Positions [rad].
    pub q: [f64; MAX_DOF],
    /// Velocities [rad/s].
    pub qd: [f64; MAX_DOF],
}

impl DeviceState {
    /// Encodes as a `STATE` frame.
    pub fn to_frame(&self) -> Frame {
        let mut f = Frame::new(kind::STATE);
        f.push(&[self.dof as u8, u8::from(self.enabled)])
            .push_u32(self.fault_code);
        for j in 0..self.dof {
            f.push_f64(self.q[j]).push_f64(self.qd[j]);
        }
        f
    }

    /// Decodes a `STATE` frame.
    pub fn from_frame(frame: &Frame) -> Result<Self, WireError> {
        let bad = WireError::Unexpected {
            kind: frame.kind,
            len: frame.len,
        };
        if frame.kind != kind::STATE {
            return Err(bad);
        }
        let mut r = frame.reader();
        let dof = r.u8().ok_or(bad)? as usize;
        if dof == 0 || dof > MAX_DOF {
            return Err(bad);
        }
        let enabled = r.u8().ok_or(bad)? & 1 != 0;
        let fault_code = r.u32().ok_or(bad)?;
        let mut state = DeviceState {
            dof,
            enabled,
            fault_code,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
        };
        for j in 0..dof {
            state.q[j] = r.f64().ok_or(bad)?;
            state.qd[j] = r.f64().ok_or(bad)?;
        }
        if !r.is_empty() {
            return Err(bad);
        }
        Ok(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc16_matches_the_ccitt_false_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn a_state_frame_round_trips_through_the_wire_bytes() {
        let mut s = DeviceState {
            dof: 3,
            enabled: true,
            fault_code: 7,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
        };
        s.q[..3].copy_from_slice(&[1.0, -2.5, 3.25]);
        s.qd[..3].copy_from_slice(&[0.5, 0.0, -1e-9]);
        let mut buf = [0u8; MAX_FRAME];
        let n = s.to_frame().encode(&mut buf);
        assert_eq!(n, 6 + 6 + 3 * 16);
        // Leading garbage is skipped up to the sync pair.
        let mut bytes = vec![0x00, 0xA5, 0x13];
        bytes.extend_from_slice(&buf[..n]);
        let frame = Frame::read_from(&mut bytes.as_slice()).unwrap();
        assert_eq!(DeviceState::from_frame(&frame).unwrap(), s);
    }

    #[test]
    fn a_flipped_bit_is_caught_by_the_crc() {
        let mut f = Frame::new(kind::SET_TORQUE);
        f.push_u64(1_000_000).push(&[1]).push_f64(0.5);
        let mut buf = [0u8; MAX_FRAME];
        let n = f.encode(&mut buf);
        for i in 2..n {
            let mut corrupt = buf;
            corrupt[i] ^= 0x10;
            let got = Frame::read_from(&mut &corrupt[..n]);
            assert!(
                matches!(
                    got,
                    Err(WireError::Crc) | Err(WireError::Length(_)) | Err(WireError::Closed)
                ),
                "byte {i}: {got:?}"
            );
        }
    }

    #[test]
    fn truncated_or_malformed_payloads_are_refused() {
        let mut f = Frame::new(kind::STATE);
        f.push(&[2, 1]).push_u32(0).push_f64(1.0);
        assert!(DeviceState::from_frame(&f).is_err());
        let f = Frame::new(kind::ACK);
        assert!(DeviceState::from_frame(&f).is_err());
        let mut short = [0u8; MAX_FRAME];
        let n = Frame::new(kind::HELLO).encode(&mut short);
        assert_eq!(
            Frame::read_from(&mut &short[..n - 1]).unwrap_err(),
            WireError::Closed
        );
    }
}
