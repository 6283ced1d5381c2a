//! FMMU configuration (ETG.1000.4 Table 57): maps a logical address window onto physical ESC
//! memory. Byte-aligned mappings only: the start/end bit fields are ignored, and the ESC
//! reports "no bit operations" in its support flags.

/// One decoded FMMU register set (16 bytes at 0x0600 + 16 n).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Fmmu {
    /// First logical address.
    pub logical_start: u32,
    /// Length of the window [bytes].
    pub length: u16,
    /// First physical address.
    pub physical_start: u16,
    /// Logical reads are served from physical memory.
    pub read: bool,
    /// Logical writes go to physical memory.
    pub write: bool,
    /// The FMMU is active.
    pub enabled: bool,
}

/// The part of a logical datagram one FMMU covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overlap {
    /// Offset into the datagram data.
    pub data_offset: usize,
    /// Physical address of that byte.
    pub physical: u16,
    /// Number of bytes.
    pub len: usize,
}

impl Fmmu {
    /// Decodes the 16 register bytes.
    pub fn decode(raw: &[u8; 16]) -> Self {
        Self {
            logical_start: u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]),
            length: u16::from_le_bytes([raw[4], raw[5]]),
            physical_start: u16::from_le_bytes([raw[8], raw[9]]),
            read: raw[11] & 0x01 != 0,
            write: raw[11] & 0x02 != 0,
            enabled: raw[12] & 0x01 != 0,
        }
    }

    /// The part of the logical window `[address, address + len)` this FMMU maps, if any.
    pub fn overlap(&self, address: u32, len: usize) -> Option<Overlap> {
        if !self.enabled || self.length == 0 || len == 0 {
            return None;
        }
        let win_start = u64::from(self.logical_start);
        let win_end = win_start + u64::from(self.length);
        let dg_start = u64::from(address);
        let dg_end = dg_start + len as u64;
        let start = win_start.max(dg_start);
        let end = win_end.min(dg_end);
        if start >= end {
            return None;
        }
        let physical = u64::from(self.physical_start) + (start - win_start);
        Some(Overlap {
            data_offset: (start - dg_start) as usize,
            physical: u16::try_from(physical).ok()?,
            len: (end - start) as usize,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmmu(logical: u32, len: u16, physical: u16) -> Fmmu {
        Fmmu {
            logical_start: logical,
            length: len,
            physical_start: physical,
            read: true,
            write: false,
            enabled: true,
        }
    }

    #[test]
    fn decodes_the_register_layout_ethercrab_writes() {
        let mut raw = [0u8; 16];
        raw[0..4].copy_from_slice(&0x0000_0010u32.to_le_bytes());
        raw[4..6].copy_from_slice(&14u16.to_le_bytes());
        raw[7] = 7;
        raw[8..10].copy_from_slice(&0x1180u16.to_le_bytes());
        raw[11] = 0x01;
        raw[12] = 0x01;
        assert_eq!(Fmmu::decode(&raw), fmmu(0x10, 14, 0x1180));
    }

    #[test]
    fn overlap_clips_to_both_windows() {
        let f = fmmu(100, 10, 0x1100);
        assert_eq!(f.overlap(0, 50), None);
        assert_eq!(
            f.overlap(95, 10),
            Some(Overlap {
                data_offset: 5,
                physical: 0x1100,
                len: 5
            })
        );
        assert_eq!(
            f.overlap(105, 100),
            Some(Overlap {
                data_offset: 0,
                physical: 0x1105,
                len: 5
            })
        );
        let disabled = Fmmu {
            enabled: false,
            ..f
        };
        assert_eq!(disabled.overlap(100, 10), None);
    }
}
