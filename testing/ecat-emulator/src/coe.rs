//! The mailbox server of one SubDevice: CoE SDO upload/download (expedited, normal and
//! segmented) over the object dictionary of its drive (ETG.1000.6 section 5.6).
//!
//! A request is the whole SM0 buffer the MainDevice wrote; the answer is one mailbox message for
//! SM1. Malformed requests are answered with a mailbox error message (ETG.1000.6 Table 29) and
//! counted by the caller. SDO information, emergency requests from the MainDevice and the other
//! mailbox protocols (EoE, FoE, SoE, AoE, VoE) are not implemented.

use crate::drive::Drive;
use crate::od::{abort, WriteSource};

const MBX_HEADER_LEN: usize = 6;
const MBX_TYPE_ERR: u8 = 0x00;
const MBX_TYPE_COE: u8 = 0x03;
const COE_SERVICE_SDO_REQUEST: u16 = 0x02;
const COE_SERVICE_SDO_RESPONSE: u16 = 0x03;
const COE_SERVICE_SDO_INFO: u16 = 0x08;

/// Mailbox error detail codes (ETG.1000.6 Table 30).
pub mod mbx_error {
    /// Syntax of the 6 octet mailbox header is wrong.
    pub const SYNTAX: u16 = 0x0001;
    /// The mailbox protocol is not supported.
    pub const UNSUPPORTED_PROTOCOL: u16 = 0x0002;
    /// The service in the mailbox protocol is not supported.
    pub const SERVICE_NOT_SUPPORTED: u16 = 0x0004;
    /// The length of the received mailbox data is too short.
    pub const SIZE_TOO_SHORT: u16 = 0x0006;
    /// The length field is inconsistent with the mailbox size.
    pub const INVALID_SIZE: u16 = 0x0008;
}

/// A request the server could not take, answered with a mailbox error message.
#[derive(Debug, thiserror::Error, Clone, Copy, PartialEq, Eq)]
pub enum MailboxRequestError {
    /// Fewer bytes than a mailbox header, or a length field beyond the buffer.
    #[error("mailbox request length {length} does not fit the {buffer} byte mailbox")]
    InvalidSize {
        /// The length field.
        length: usize,
        /// The mailbox buffer size.
        buffer: usize,
    },
    /// The CoE payload is shorter than the service needs.
    #[error("CoE request of {0} bytes is too short")]
    TooShort(usize),
    /// A mailbox type other than CoE.
    #[error("mailbox protocol {0} is not supported")]
    UnsupportedProtocol(u8),
    /// A CoE service other than SDO request.
    #[error("CoE service {0} is not supported")]
    UnsupportedService(u16),
}

impl MailboxRequestError {
    fn code(self) -> u16 {
        match self {
            MailboxRequestError::InvalidSize { .. } => mbx_error::INVALID_SIZE,
            MailboxRequestError::TooShort(_) => mbx_error::SIZE_TOO_SHORT,
            MailboxRequestError::UnsupportedProtocol(_) => mbx_error::UNSUPPORTED_PROTOCOL,
            MailboxRequestError::UnsupportedService(_) => mbx_error::SERVICE_NOT_SUPPORTED,
        }
    }
}

#[derive(Debug)]
struct SegmentedUpload {
    data: Vec<u8>,
    offset: usize,
    toggle: bool,
}

#[derive(Debug)]
struct SegmentedDownload {
    index: u16,
    sub: u8,
    size: usize,
    data: Vec<u8>,
    toggle: bool,
}

/// The CoE server state of one SubDevice.
#[derive(Debug, Default)]
pub struct CoeServer {
    upload: Option<SegmentedUpload>,
    download: Option<SegmentedDownload>,
    counter: u8,
}

/// The answer to one mailbox request.
#[derive(Debug, PartialEq, Eq)]
pub enum MailboxReply {
    /// A message for SM1.
    Message(Vec<u8>),
    /// A malformed request, answered with this mailbox error message.
    Error(MailboxRequestError, Vec<u8>),
    /// Nothing to answer (an abort from the MainDevice).
    None,
}

impl CoeServer {
    /// Forgets transfers in progress (the mailbox was reset: INIT).
    pub fn reset(&mut self) {
        self.upload = None;
        self.download = None;
    }

    /// Handles one request from the SM0 buffer `request` (`mailbox_len` bytes, the size of
    /// both mailboxes). `pre_op` allows PDO configuration.
    pub fn handle(
        &mut self,
        request: &[u8],
        mailbox_len: usize,
        drive: &mut Drive,
        pre_op: bool,
    ) -> MailboxReply {
        match self.try_handle(request, mailbox_len, drive, pre_op) {
            Ok(Some(message)) => MailboxReply::Message(message),
            Ok(None) => MailboxReply::None,
            Err(e) => {
                let mut body = Vec::with_capacity(4);
                body.extend_from_slice(&0x0001u16.to_le_bytes());
                body.extend_from_slice(&e.code().to_le_bytes());
                MailboxReply::Error(e, self.message(MBX_TYPE_ERR, &body))
            }
        }
    }

    fn try_handle(
        &mut self,
        request: &[u8],
        mailbox_len: usize,
        drive: &mut Drive,
        pre_op: bool,
    ) -> Result<Option<Vec<u8>>, MailboxRequestError> {
        let length = request
            .get(0..2)
            .map(|b| usize::from(u16::from_le_bytes([b[0], b[1]])))
            .ok_or(MailboxRequestError::InvalidSize {
                length: 0,
                buffer: request.len(),
            })?;
        let body = request
            .get(MBX_HEADER_LEN..MBX_HEADER_LEN + length)
            .filter(|_| MBX_HEADER_LEN + length <= mailbox_len)
            .ok_or(MailboxRequestError::InvalidSize {
                length,
                buffer: mailbox_len,
            })?;
        let kind = request[5] & 0x0f;
        if kind != MBX_TYPE_COE {
            return Err(MailboxRequestError::UnsupportedProtocol(kind));
        }
        if body.len() < 10 {
            return Err(MailboxRequestError::TooShort(body.len()));
        }
        let service = u16::from_le_bytes([body[0], body[1]]) >> 12;
        match service {
            COE_SERVICE_SDO_REQUEST => Ok(self.sdo(&body[2..], mailbox_len, drive, pre_op)),
            COE_SERVICE_SDO_INFO => Err(MailboxRequestError::UnsupportedService(service)),
            other => Err(MailboxRequestError::UnsupportedService(other)),
        }
    }

    /// `sdo` starts at the SDO command byte.
    fn sdo(
        &mut self,
        sdo: &[u8],
        mailbox_len: usize,
        drive: &mut Drive,
        pre_op: bool,
    ) -> Option<Vec<u8>> {
        let command = sdo[0];
        let index = u16::from_le_bytes([sdo[1], sdo[2]]);
        let sub = sdo[3];
        let complete_access = command & 0x10 != 0;
        let ccs = command >> 5;
        let source = WriteSource::Sdo { pre_op };
        match ccs {
            // Initiate download.
            1 => {
                self.download = None;
                if complete_access {
                    return Some(self.abort(index, sub, abort::UNSUPPORTED_ACCESS));
                }
                let expedited = command & 0x02 != 0;
                let size_indicated = command & 0x01 != 0;
                let result = if expedited {
                    let len = if size_indicated {
                        4 - usize::from((command >> 2) & 0x03)
                    } else {
                        4
                    };
                    drive.write_object(index, sub, &sdo[4..4 + len], source)
                } else {
                    let size = u32::from_le_bytes([sdo[4], sdo[5], sdo[6], sdo[7]]) as usize;
                    let here = &sdo[8..];
                    if size <= here.len() {
                        drive.write_object(index, sub, &here[..size], source)
                    } else {
                        self.download = Some(SegmentedDownload {
                            index,
                            sub,
                            size,
                            data: here.to_vec(),
                            toggle: false,
                        });
                        Ok(())
                    }
                };
                Some(match result {
                    Ok(()) => self.sdo_response(0x60, index, sub, &[0; 4]),
                    Err(code) => self.abort(index, sub, code),
                })
            }
            // Download segment.
            0 => {
                let toggle = command & 0x10 != 0;
                let last = command & 0x01 != 0;
                let Some(mut transfer) = self.download.take() else {
                    return Some(self.abort(0, 0, abort::COMMAND));
                };
                if toggle != transfer.toggle {
                    return Some(self.abort(transfer.index, transfer.sub, abort::TOGGLE));
                }
                // sdo[1..] is the segment data; at least 7 bytes, `n` of them unused.
                let unused = usize::from((command >> 1) & 0x07);
                let data = &sdo[1..sdo.len().saturating_sub(unused).max(1)];
                transfer.data.extend_from_slice(data);
                let reply_byte = 0x20 | (u8::from(toggle) << 4);
                if last {
                    transfer.data.truncate(transfer.size);
                    return Some(
                        match drive.write_object(
                            transfer.index,
                            transfer.sub,
                            &transfer.data,
                            source,
                        ) {
                            Ok(()) => self.segment_response(reply_byte, &[0; 7]),
                            Err(code) => self.abort(transfer.index, transfer.sub, code),
                        },
                    );
                }
                transfer.toggle = !transfer.toggle;
                self.download = Some(transfer);
                Some(self.segment_response(reply_byte, &[0; 7]))
            }
            // Initiate upload.
            2 => {
                self.upload = None;
                if complete_access {
                    return Some(self.abort(index, sub, abort::UNSUPPORTED_ACCESS));
                }
                let value = match drive.read_object(index, sub) {
                    Ok(v) => v.to_le(),
                    Err(code) => return Some(self.abort(index, sub, code)),
                };
                if value.len() <= 4 {
                    let unused = (4 - value.len()) as u8;
                    let mut data = [0u8; 4];
                    data[..value.len()].copy_from_slice(&value);
                    return Some(self.sdo_response(0x43 | (unused << 2), index, sub, &data));
                }
                // Normal upload: complete size then as much data as the mailbox holds.
                let room = mailbox_len - MBX_HEADER_LEN - 10;
                let first = value.len().min(room);
                let mut payload = (value.len() as u32).to_le_bytes().to_vec();
                payload.extend_from_slice(&value[..first]);
                if first < value.len() {
                    self.upload = Some(SegmentedUpload {
                        data: value,
                        offset: first,
                        toggle: false,
                    });
                }
                Some(self.sdo_response(0x41, index, sub, &payload))
            }
            // Upload segment.
            3 => {
                let toggle = command & 0x10 != 0;
                let Some(mut transfer) = self.upload.take() else {
                    return Some(self.abort(0, 0, abort::COMMAND));
                };
                if toggle != transfer.toggle {
                    return Some(self.abort(0, 0, abort::TOGGLE));
                }
                let room = mailbox_len - MBX_HEADER_LEN - 3;
                let rest = &transfer.data[transfer.offset..];
                let n = rest.len().min(room);
                let last = n == rest.len();
                let mut segment = rest[..n].to_vec();
                let unused = if n < 7 { (7 - n) as u8 } else { 0 };
                segment.resize(n.max(7), 0);
                let byte = (u8::from(toggle) << 4) | (unused << 1) | u8::from(last);
                transfer.offset += n;
                transfer.toggle = !transfer.toggle;
                if !last {
                    self.upload = Some(transfer);
                }
                Some(self.segment_response(byte, &segment))
            }
            // Abort from the MainDevice: no answer.
            4 => {
                self.reset();
                None
            }
            _ => Some(self.abort(index, sub, abort::COMMAND)),
        }
    }

    fn abort(&mut self, index: u16, sub: u8, code: u32) -> Vec<u8> {
        self.upload = None;
        self.download = None;
        let mut body = coe_header(COE_SERVICE_SDO_REQUEST);
        body.push(0x80);
        body.extend_from_slice(&index.to_le_bytes());
        body.push(sub);
        body.extend_from_slice(&code.to_le_bytes());
        self.message(MBX_TYPE_COE, &body)
    }

    fn sdo_response(&mut self, command: u8, index: u16, sub: u8, data: &[u8]) -> Vec<u8> {
        let mut body = coe_header(COE_SERVICE_SDO_RESPONSE);
        body.push(command);
        body.extend_from_slice(&index.to_le_bytes());
        body.push(sub);
        body.extend_from_slice(data);
        self.message(MBX_TYPE_COE, &body)
    }

    fn segment_response(&mut self, command: u8, data: &[u8]) -> Vec<u8> {
        let mut body = coe_header(COE_SERVICE_SDO_RESPONSE);
        body.push(command);
        body.extend_from_slice(data);
        self.message(MBX_TYPE_COE, &body)
    }

    fn message(&mut self, kind: u8, body: &[u8]) -> Vec<u8> {
        // The counter cycles 1..=7; 0 is reserved.
        self.counter = if self.counter >= 7 {
            1
        } else {
            self.counter + 1
        };
        let mut out = Vec::with_capacity(MBX_HEADER_LEN + body.len());
        out.extend_from_slice(&(body.len() as u16).to_le_bytes());
        out.extend_from_slice(&[0, 0, 0, kind | (self.counter << 4)]);
        out.extend_from_slice(body);
        out
    }
}

fn coe_header(service: u16) -> Vec<u8> {
    (service << 12).to_le_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::DriveConfig;

    const MBX: usize = 128;

    fn drive() -> Drive {
        Drive::new(DriveConfig::default(), 1)
    }

    fn request(sdo: &[u8]) -> Vec<u8> {
        let mut body = coe_header(COE_SERVICE_SDO_REQUEST);
        body.extend_from_slice(sdo);
        let mut out = (body.len() as u16).to_le_bytes().to_vec();
        out.extend_from_slice(&[0, 0, 0, MBX_TYPE_COE | 0x10]);
        out.extend_from_slice(&body);
        out.resize(MBX, 0);
        out
    }

    fn message(reply: MailboxReply) -> Vec<u8> {
        match reply {
            MailboxReply::Message(m) => m,
            other => panic!("expected a message, got {other:?}"),
        }
    }

    #[test]
    fn expedited_upload_of_rated_torque() {
        let mut s = CoeServer::default();
        let mut d = drive();
        let m = message(s.handle(
            &request(&[0x40, 0x76, 0x60, 0, 0, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(u16::from_le_bytes([m[0], m[1]]), 10);
        assert_eq!(m[5] & 0x0f, MBX_TYPE_COE);
        assert_eq!(
            u16::from_le_bytes([m[6], m[7]]) >> 12,
            COE_SERVICE_SDO_RESPONSE
        );
        assert_eq!(m[8], 0x43, "expedited, size indicated, 4 bytes");
        assert_eq!(u32::from_le_bytes(m[12..16].try_into().unwrap()), 10_000);
    }

    #[test]
    fn expedited_download_then_upload_of_the_mode() {
        let mut s = CoeServer::default();
        let mut d = drive();
        let m = message(s.handle(
            &request(&[0x2f, 0x60, 0x60, 0, 10, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x60);
        let m = message(s.handle(
            &request(&[0x40, 0x61, 0x60, 0, 0, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x4f, "one byte");
        assert_eq!(m[12], 10);
    }

    #[test]
    fn normal_download_writes_the_whole_value() {
        let mut s = CoeServer::default();
        let mut d = drive();
        // Normal (not expedited) download of 0x6071 = -250: size 2, then the data.
        let mut sdo = vec![0x21, 0x71, 0x60, 0, 2, 0, 0, 0];
        sdo.extend_from_slice(&(-250i16).to_le_bytes());
        let m = message(s.handle(&request(&sdo), MBX, &mut d, true));
        assert_eq!(m[8], 0x60);
        assert_eq!(d.read_object(0x6071, 0), Ok(crate::od::Value::I16(-250)));
    }

    #[test]
    fn segmented_download_and_a_toggle_error() {
        let mut s = CoeServer::default();
        let mut d = drive();
        // Sub-index 0 to 0, then announce 4 bytes for 0x1600:01 with none in the initiate
        // request: the data follows in a segment.
        s.handle(
            &request(&[0x2f, 0x00, 0x16, 0, 0, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        );
        let m = message(s.handle(
            &request(&[0x21, 0x00, 0x16, 1, 4, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x60);
        // Segment with the wrong toggle.
        let m = message(s.handle(
            &request(&[0x10 | 0x01 | (3 << 1), 0x10, 0, 0x40, 0x60, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x80);
        assert_eq!(
            u32::from_le_bytes(m[12..16].try_into().unwrap()),
            abort::TOGGLE
        );
        // Again, right toggle: last segment, 3 of 7 bytes unused.
        s.handle(
            &request(&[0x21, 0x00, 0x16, 1, 4, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        );
        let m = message(s.handle(
            &request(&[0x01 | (3 << 1), 0x10, 0, 0x40, 0x60, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x20);
        assert_eq!(
            d.read_object(0x1600, 1),
            Ok(crate::od::Value::U32(0x6040_0010))
        );
    }

    #[test]
    fn a_long_string_uploads_normally_and_in_segments_when_it_does_not_fit() {
        let mut s = CoeServer::default();
        let mut d = drive();
        let m = message(s.handle(
            &request(&[0x40, 0x08, 0x10, 0, 0, 0, 0, 0]),
            MBX,
            &mut d,
            true,
        ));
        assert_eq!(m[8], 0x41, "normal upload with size");
        let size = u32::from_le_bytes(m[12..16].try_into().unwrap()) as usize;
        assert_eq!(&m[16..16 + size], crate::sii::ORDER_STRING.as_bytes());
        // A 24-byte mailbox holds 8 data bytes in the initiate response: the rest in segments.
        let mut got = Vec::new();
        let m = message(s.handle(
            &request(&[0x40, 0x08, 0x10, 0, 0, 0, 0, 0])[..24],
            24,
            &mut d,
            true,
        ));
        got.extend_from_slice(&m[16..]);
        let mut toggle = 0u8;
        loop {
            let m = message(s.handle(
                &request(&[0x60 | toggle, 0, 0, 0, 0, 0, 0, 0])[..24],
                24,
                &mut d,
                true,
            ));
            let unused = usize::from((m[8] >> 1) & 0x07);
            let len = usize::from(u16::from_le_bytes([m[0], m[1]])) - 3 - unused;
            got.extend_from_slice(&m[9..9 + len]);
            if m[8] & 0x01 != 0 {
                break;
            }
            toggle ^= 0x10;
        }
        assert_eq!(got, crate::sii::ORDER_STRING.as_bytes());
    }

    #[test]
    fn malformed_and_unsupported_requests_get_mailbox_errors() {
        let mut s = CoeServer::default();
        let mut d = drive();
        let mut bad_len = request(&[0x40, 0x76, 0x60, 0, 0, 0, 0, 0]);
        bad_len[0] = 200;
        assert!(matches!(
            s.handle(&bad_len, MBX, &mut d, true),
            MailboxReply::Error(MailboxRequestError::InvalidSize { .. }, _)
        ));
        let mut foe = request(&[0; 8]);
        foe[5] = 0x04;
        match s.handle(&foe, MBX, &mut d, true) {
            MailboxReply::Error(MailboxRequestError::UnsupportedProtocol(4), m) => {
                assert_eq!(m[5] & 0x0f, MBX_TYPE_ERR);
                assert_eq!(
                    u16::from_le_bytes([m[8], m[9]]),
                    mbx_error::UNSUPPORTED_PROTOCOL
                );
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            s.handle(&request(&[0x80, 0, 0, 0, 0, 0, 0, 0]), MBX, &mut d, true),
            MailboxReply::None
        );
    }
}
