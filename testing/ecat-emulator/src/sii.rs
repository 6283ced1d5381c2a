//! The SII EEPROM image of an emulated drive (ETG.1000.6 section 5.4, ETG.2010).
//!
//! Word addressed. Words 0x00-0x3F are the fixed header (ESC configuration with its CRC, identity,
//! mailbox configuration, size); categories start at word 0x40: strings, general, FMMU, sync
//! managers, RxPDO/TxPDO and the end marker. The PDO mapping in here is the default one; the
//! MainDevice may change it over CoE (0x1600/0x1A00), which is what ethercrab reads.

use crate::od::{DEFAULT_RXPDO, DEFAULT_TXPDO};

/// Vendor ID the emulated drives report. Not an ETG-assigned ID: these drives exist only here.
pub const VENDOR_ID: u32 = 0x0000_0eca;
/// Product code of the emulated CiA 402 servo drive.
pub const PRODUCT_CODE: u32 = 0x0000_0402;
/// Revision number.
pub const REVISION: u32 = 0x0001_0000;
/// Order string (ethercrab reports it as the SubDevice name).
pub const ORDER_STRING: &str = "HALC-EMU-SERVO";
/// Name string (ethercrab's `description()`).
pub const NAME_STRING: &str = "halc emulated CiA 402 servo drive (CST)";
/// Group string.
pub const GROUP_STRING: &str = "Drives";

/// Mailbox sync manager 0 (MainDevice writes): physical start address.
pub const MBX_OUT_START: u16 = 0x1000;
/// Mailbox sync manager 1 (MainDevice reads): physical start address.
pub const MBX_IN_START: u16 = 0x1080;
/// Length of each mailbox in bytes.
pub const MBX_LEN: u16 = 128;
/// Process data outputs (sync manager 2): physical start address.
pub const PD_OUT_START: u16 = 0x1100;
/// Process data inputs (sync manager 3): physical start address.
pub const PD_IN_START: u16 = 0x1180;

/// Sync manager control bytes from the SII (mode, direction, events, watchdog).
pub const SM_CONTROLS: [u8; 4] = [0x26, 0x22, 0x64, 0x20];

const CAT_STRINGS: u16 = 10;
const CAT_GENERAL: u16 = 30;
const CAT_FMMU: u16 = 40;
const CAT_SYNC_MANAGER: u16 = 41;
const CAT_TXPDO: u16 = 50;
const CAT_RXPDO: u16 = 51;
const CAT_END: u16 = 0xffff;

/// Mailbox protocol bit: CoE.
const MBX_PROTO_COE: u16 = 0x0004;

/// The identity words of one SubDevice (SII words 0x08-0x0F).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SiiIdentity {
    /// Vendor ID.
    pub vendor_id: u32,
    /// Product code.
    pub product_code: u32,
    /// Revision number.
    pub revision: u32,
    /// Serial number (the emulator uses the ring position + 1).
    pub serial: u32,
}

/// A word-addressed EEPROM image.
#[derive(Debug, Clone)]
pub struct SiiImage {
    words: Vec<u16>,
}

impl SiiImage {
    /// The image of an emulated CiA 402 drive with the given identity and station alias.
    pub fn servo_drive(identity: SiiIdentity, alias: u16) -> Self {
        let mut words = vec![0u16; 0x40];
        // ESC configuration area: PDI control 0x0080 (no PDI: the emulator is its own
        // application), alias, CRC over words 0-6.
        words[0x00] = 0x0080;
        words[0x04] = alias;
        put_u32(&mut words, 0x08, identity.vendor_id);
        put_u32(&mut words, 0x0a, identity.product_code);
        put_u32(&mut words, 0x0c, identity.revision);
        put_u32(&mut words, 0x0e, identity.serial);
        // Standard mailbox: receive (MainDevice writes) then send.
        words[0x18] = MBX_OUT_START;
        words[0x19] = MBX_LEN;
        words[0x1a] = MBX_IN_START;
        words[0x1b] = MBX_LEN;
        words[0x1c] = MBX_PROTO_COE;
        // 8 KiB EEPROM: size in KiBit minus one; SII version 1.
        words[0x3e] = 63;
        words[0x3f] = 1;

        let mut strings = vec![3u8];
        for s in [GROUP_STRING, ORDER_STRING, NAME_STRING] {
            strings.push(s.len() as u8);
            strings.extend_from_slice(s.as_bytes());
        }
        push_category(&mut words, CAT_STRINGS, &strings);

        let mut general = [0u8; 32];
        general[0] = 1; // group string
        general[2] = 2; // order string
        general[3] = 3; // name string
        general[5] = 0x01 | 0x04 | 0x08; // CoE: SDO, PDO assign, PDO config
        general[9] = 1; // one CiA 402 axis
        general[11] = 0x01; // SAFE-OP enabled
        general[16] = 0x11; // ports 0 and 1: EBUS-like
        push_category(&mut words, CAT_GENERAL, &general);

        // FMMU 0 outputs, FMMU 1 inputs, FMMU 2 mailbox status, FMMU 3 unused.
        push_category(&mut words, CAT_FMMU, &[0x01, 0x02, 0x03, 0x00]);

        let mut sms = Vec::new();
        let layout = [
            (MBX_OUT_START, MBX_LEN, 1u8),
            (MBX_IN_START, MBX_LEN, 2),
            (PD_OUT_START, 0, 3),
            (PD_IN_START, 0, 4),
        ];
        for (i, (start, len, kind)) in layout.into_iter().enumerate() {
            sms.extend_from_slice(&start.to_le_bytes());
            sms.extend_from_slice(&len.to_le_bytes());
            sms.extend_from_slice(&[SM_CONTROLS[i], 0, 0x01, kind]);
        }
        push_category(&mut words, CAT_SYNC_MANAGER, &sms);

        push_category(
            &mut words,
            CAT_RXPDO,
            &pdo_category(0x1600, 2, DEFAULT_RXPDO),
        );
        push_category(
            &mut words,
            CAT_TXPDO,
            &pdo_category(0x1a00, 3, DEFAULT_TXPDO),
        );
        words.push(CAT_END);
        words.push(0);

        let mut image = Self { words };
        image.update_checksum();
        image
    }

    /// Number of words in the image.
    pub fn len_words(&self) -> usize {
        self.words.len()
    }

    /// Reads `N` bytes starting at `word`; past the end the EEPROM reads as erased (0xFF).
    pub fn read<const N: usize>(&self, word: u32) -> [u8; N] {
        let mut out = [0xffu8; N];
        for (i, pair) in out.chunks_mut(2).enumerate() {
            let w = usize::try_from(word)
                .ok()
                .and_then(|w| w.checked_add(i))
                .and_then(|w| self.words.get(w))
                .copied()
                .unwrap_or(0xffff);
            let bytes = w.to_le_bytes();
            pair.copy_from_slice(&bytes[..pair.len()]);
        }
        out
    }

    /// Writes one word. Returns false when the address is outside the image.
    pub fn write_word(&mut self, word: u32, value: u16) -> bool {
        match usize::try_from(word)
            .ok()
            .and_then(|w| self.words.get_mut(w))
        {
            Some(slot) => {
                *slot = value;
                true
            }
            None => false,
        }
    }

    /// The configured station alias (word 4), loaded into register 0x0012 at power-up.
    pub fn alias(&self) -> u16 {
        self.words[0x04]
    }

    /// Whether the CRC of words 0-6 in word 7 is valid.
    pub fn checksum_ok(&self) -> bool {
        self.words[0x07] & 0x00ff == u16::from(crc8(&self.header_bytes()))
    }

    fn header_bytes(&self) -> [u8; 14] {
        let mut b = [0u8; 14];
        for (i, w) in self.words[..7].iter().enumerate() {
            b[2 * i..2 * i + 2].copy_from_slice(&w.to_le_bytes());
        }
        b
    }

    fn update_checksum(&mut self) {
        self.words[0x07] = u16::from(crc8(&self.header_bytes()));
    }
}

/// CRC-8 of the ESC configuration area: polynomial x^8 + x^2 + x + 1, initial value 0xFF.
pub fn crc8(data: &[u8]) -> u8 {
    crc8_from(0xff, data)
}

/// CRC-8 with polynomial 0x07 (MSB first, no reflection) from the initial value `init`.
fn crc8_from(init: u8, data: &[u8]) -> u8 {
    let mut crc = init;
    for &byte in data {
        crc ^= byte;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn put_u32(words: &mut [u16], at: usize, value: u32) {
    words[at] = value as u16;
    words[at + 1] = (value >> 16) as u16;
}

fn push_category(words: &mut Vec<u16>, kind: u16, data: &[u8]) {
    let len_words = data.len().div_ceil(2);
    words.push(kind);
    words.push(len_words as u16);
    for i in 0..len_words {
        let lo = data[2 * i];
        let hi = data.get(2 * i + 1).copied().unwrap_or(0);
        words.push(u16::from_le_bytes([lo, hi]));
    }
}

/// A PDO category body: one PDO with its entries (ETG.2010 Table 14/15).
fn pdo_category(pdo_index: u16, sync_manager: u8, entries: &[u32]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(&pdo_index.to_le_bytes());
    out.extend_from_slice(&[entries.len() as u8, sync_manager, 0, 0, 0, 0]);
    for &mapping in entries {
        let index = (mapping >> 16) as u16;
        let sub = (mapping >> 8) as u8;
        let bits = mapping as u8;
        out.extend_from_slice(&index.to_le_bytes());
        out.extend_from_slice(&[sub, 0, 0, bits, 0, 0]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> SiiImage {
        SiiImage::servo_drive(
            SiiIdentity {
                vendor_id: VENDOR_ID,
                product_code: PRODUCT_CODE,
                revision: REVISION,
                serial: 7,
            },
            0x1234,
        )
    }

    #[test]
    fn header_holds_identity_alias_and_a_valid_crc() {
        let sii = image();
        assert_eq!(sii.alias(), 0x1234);
        assert!(sii.checksum_ok());
        let id: [u8; 16] = sii.read(0x08);
        assert_eq!(u32::from_le_bytes(id[0..4].try_into().unwrap()), VENDOR_ID);
        assert_eq!(u32::from_le_bytes(id[12..16].try_into().unwrap()), 7);
    }

    #[test]
    fn categories_chain_to_the_end_marker() {
        let sii = image();
        let mut word = 0x40u32;
        let mut kinds = Vec::new();
        loop {
            let h: [u8; 4] = sii.read(word);
            let kind = u16::from_le_bytes([h[0], h[1]]);
            let len = u16::from_le_bytes([h[2], h[3]]);
            kinds.push(kind);
            if kind == CAT_END {
                break;
            }
            word += 2 + u32::from(len);
            assert!(kinds.len() < 20, "no end marker");
        }
        assert_eq!(kinds, [10, 30, 40, 41, 51, 50, 0xffff]);
    }

    #[test]
    fn reads_past_the_end_are_erased_bytes() {
        let sii = image();
        let past: [u8; 8] = sii.read(sii.len_words() as u32 + 10);
        assert_eq!(past, [0xff; 8]);
    }

    #[test]
    fn crc8_matches_the_standard_check_value() {
        // The polynomial: CRC-8/SMBUS (0x07, initial 0) has the catalogue check value 0xF4 over
        // "123456789"; the ESC area uses the same polynomial from 0xFF.
        assert_eq!(crc8_from(0x00, b"123456789"), 0xf4);
        assert_ne!(crc8(b"123456789"), 0xf4);
    }
}
