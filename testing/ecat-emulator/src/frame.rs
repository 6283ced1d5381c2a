//! EtherCAT frame layout (ETG.1000.4 section 5): the Ethernet header, the EtherCAT header and
//! the chain of datagrams, validated as a whole before anything is processed so a malformed
//! frame changes nothing.

/// EtherType of EtherCAT.
pub const ETHERTYPE_ETHERCAT: u16 = 0x88a4;
/// Ethernet header length (no VLAN tag).
pub const ETH_HEADER_LEN: usize = 14;
/// EtherCAT header length.
pub const ECAT_HEADER_LEN: usize = 2;
/// Datagram header length.
pub const DATAGRAM_HEADER_LEN: usize = 10;
/// Working counter length.
pub const WKC_LEN: usize = 2;

/// Why a frame was not processed. Counted and dropped, never answered.
#[derive(Debug, thiserror::Error, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// Shorter than the Ethernet and EtherCAT headers.
    #[error("frame of {0} bytes is shorter than its headers")]
    TooShort(usize),
    /// Not EtherType 0x88A4.
    #[error("EtherType {0:#06x} is not EtherCAT")]
    NotEtherCat(u16),
    /// EtherCAT header type other than 1 (DLPDU).
    #[error("EtherCAT frame type {0} is not a DLPDU (1)")]
    UnsupportedType(u8),
    /// The EtherCAT length field is beyond the frame.
    #[error("EtherCAT length {length} exceeds the {available} bytes after the header")]
    LengthBeyondFrame {
        /// The length field.
        length: usize,
        /// Bytes available.
        available: usize,
    },
    /// A datagram runs past the EtherCAT payload.
    #[error("datagram {index} runs past the EtherCAT payload")]
    DatagramTruncated {
        /// Position of the datagram in the frame.
        index: usize,
    },
    /// No datagram at all.
    #[error("EtherCAT frame carries no datagram")]
    Empty,
}

/// The command of a datagram (ETG.1000.4 Table 10).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// No operation.
    Nop,
    /// Auto-increment physical read.
    Aprd,
    /// Auto-increment physical write.
    Apwr,
    /// Auto-increment physical read write.
    Aprw,
    /// Configured address physical read.
    Fprd,
    /// Configured address physical write.
    Fpwr,
    /// Configured address physical read write.
    Fprw,
    /// Broadcast read.
    Brd,
    /// Broadcast write.
    Bwr,
    /// Broadcast read write.
    Brw,
    /// Logical read.
    Lrd,
    /// Logical write.
    Lwr,
    /// Logical read write.
    Lrw,
    /// Auto-increment physical read, multiple write.
    Armw,
    /// Configured address physical read, multiple write.
    Frmw,
    /// A code the emulator does not know; the datagram passes unchanged.
    Unknown(u8),
}

impl From<u8> for Command {
    fn from(code: u8) -> Self {
        match code {
            0 => Command::Nop,
            1 => Command::Aprd,
            2 => Command::Apwr,
            3 => Command::Aprw,
            4 => Command::Fprd,
            5 => Command::Fpwr,
            6 => Command::Fprw,
            7 => Command::Brd,
            8 => Command::Bwr,
            9 => Command::Brw,
            10 => Command::Lrd,
            11 => Command::Lwr,
            12 => Command::Lrw,
            13 => Command::Armw,
            14 => Command::Frmw,
            other => Command::Unknown(other),
        }
    }
}

/// Where the datagrams of a validated frame are: `(offset of the header, data length)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Datagram header offsets into the frame and their data lengths.
    pub datagrams: Vec<(usize, usize)>,
}

/// Checks the frame and returns where its datagrams are.
pub fn parse(frame: &[u8]) -> Result<Layout, FrameError> {
    if frame.len() < ETH_HEADER_LEN + ECAT_HEADER_LEN {
        return Err(FrameError::TooShort(frame.len()));
    }
    let ethertype = u16::from_be_bytes([frame[12], frame[13]]);
    if ethertype != ETHERTYPE_ETHERCAT {
        return Err(FrameError::NotEtherCat(ethertype));
    }
    let header = u16::from_le_bytes([frame[14], frame[15]]);
    let kind = (header >> 12) as u8;
    if kind != 1 {
        return Err(FrameError::UnsupportedType(kind));
    }
    let length = usize::from(header & 0x07ff);
    let start = ETH_HEADER_LEN + ECAT_HEADER_LEN;
    let available = frame.len() - start;
    if length > available {
        return Err(FrameError::LengthBeyondFrame { length, available });
    }
    let end = start + length;
    let mut datagrams = Vec::new();
    let mut at = start;
    loop {
        let index = datagrams.len();
        let header_end = at + DATAGRAM_HEADER_LEN;
        if header_end > end {
            return Err(if index == 0 {
                FrameError::Empty
            } else {
                FrameError::DatagramTruncated { index }
            });
        }
        let flags = u16::from_le_bytes([frame[at + 6], frame[at + 7]]);
        let data_len = usize::from(flags & 0x07ff);
        if header_end + data_len + WKC_LEN > end {
            return Err(FrameError::DatagramTruncated { index });
        }
        datagrams.push((at, data_len));
        at = header_end + data_len + WKC_LEN;
        if flags & 0x8000 == 0 {
            break;
        }
    }
    Ok(Layout { datagrams })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Builds a frame from `(command, address, data)` datagrams.
    pub fn build(datagrams: &[(u8, u32, Vec<u8>)]) -> Vec<u8> {
        let mut f = vec![0xff; 6];
        f.extend_from_slice(&[0x10; 6]);
        f.extend_from_slice(&ETHERTYPE_ETHERCAT.to_be_bytes());
        let mut payload = Vec::new();
        for (i, (cmd, addr, data)) in datagrams.iter().enumerate() {
            payload.push(*cmd);
            payload.push(i as u8);
            payload.extend_from_slice(&addr.to_le_bytes());
            let more = if i + 1 < datagrams.len() { 0x8000 } else { 0 };
            payload.extend_from_slice(&(data.len() as u16 | more).to_le_bytes());
            payload.extend_from_slice(&[0, 0]);
            payload.extend_from_slice(data);
            payload.extend_from_slice(&[0, 0]);
        }
        f.extend_from_slice(&(payload.len() as u16 | 0x1000).to_le_bytes());
        f.extend_from_slice(&payload);
        f
    }

    #[test]
    fn a_chain_of_datagrams_is_found() {
        let f = build(&[(7, 0, vec![0; 2]), (4, 0x1000_0010, vec![0; 4])]);
        let layout = parse(&f).unwrap();
        assert_eq!(layout.datagrams, vec![(16, 2), (30, 4)]);
    }

    #[test]
    fn malformed_frames_are_named() {
        assert_eq!(parse(&[0; 10]), Err(FrameError::TooShort(10)));
        let mut f = build(&[(7, 0, vec![0; 2])]);
        f[12] = 0x08;
        f[13] = 0x00;
        assert_eq!(parse(&f), Err(FrameError::NotEtherCat(0x0800)));
        let mut f = build(&[(7, 0, vec![0; 2])]);
        f[15] = 0x50;
        assert!(matches!(parse(&f), Err(FrameError::UnsupportedType(5))));
        let mut f = build(&[(7, 0, vec![0; 2])]);
        f[22] = 0xff; // datagram length 255 in a 14-byte payload
        assert_eq!(parse(&f), Err(FrameError::DatagramTruncated { index: 0 }));
        let mut f = build(&[(7, 0, vec![0; 2])]);
        f.truncate(f.len() - 3);
        assert!(matches!(
            parse(&f),
            Err(FrameError::LengthBeyondFrame { .. })
        ));
        let mut f = build(&[(7, 0, vec![0; 2])]);
        f[23] |= 0x80; // "more follows" with nothing after
        assert_eq!(parse(&f), Err(FrameError::DatagramTruncated { index: 1 }));
    }
}
