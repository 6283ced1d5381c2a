//! The CoE object dictionary of the emulated drive: communication objects (0x1000-0x1C13, PDO
//! mapping and assignment) and the CiA 402 objects the CST mode needs.
//!
//! SDO access and the PDO images use the same `read_object`/`write_object`; which objects can
//! be mapped, and in which direction, is [`mappable`].

use crate::drive::{Drive, MIN_CYCLE_NS, MODE_CST, SYNC_MODE_DC_SYNC0, SYNC_MODE_FREE_RUN};
use crate::sii;

/// Default RxPDO 0x1600: controlword 0x6040 (u16), target torque 0x6071 (i16), mode 0x6060 (i8).
/// Entries as CiA 301 mapping values: index << 16 | sub-index << 8 | bit length.
pub const DEFAULT_RXPDO: &[u32] = &[0x6040_0010, 0x6071_0010, 0x6060_0008];
/// Default TxPDO 0x1A00: statusword 0x6041 (u16), position actual 0x6064 (i32), velocity actual
/// 0x606C (i32), torque actual 0x6077 (i16), error code 0x603F (u16).
pub const DEFAULT_TXPDO: &[u32] = &[
    0x6041_0010,
    0x6064_0020,
    0x606c_0020,
    0x6077_0010,
    0x603f_0010,
];

/// Mapping entries per PDO.
pub const MAX_ENTRIES: usize = 8;
/// PDOs per direction (0x1600-0x1601, 0x1A00-0x1A01).
pub const MAX_PDOS: usize = 2;

/// SDO abort codes (ETG.1000.6 Table 41) the drive answers with.
pub mod abort {
    /// Toggle bit not changed.
    pub const TOGGLE: u32 = 0x0503_0000;
    /// Client/server command specifier not valid or unknown.
    pub const COMMAND: u32 = 0x0504_0001;
    /// Unsupported access to an object (complete access).
    pub const UNSUPPORTED_ACCESS: u32 = 0x0601_0000;
    /// Attempt to write a read only object.
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// Sub-index cannot be written, sub-index 0 must be 0 for write access.
    pub const SI0_NOT_ZERO: u32 = 0x0601_0003;
    /// The object does not exist in the object directory.
    pub const NO_OBJECT: u32 = 0x0602_0000;
    /// The object can not be mapped into the PDO.
    pub const NOT_MAPPABLE: u32 = 0x0604_0041;
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: u32 = 0x0604_0042;
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH: u32 = 0x0607_0010;
    /// Sub-index does not exist.
    pub const NO_SUBINDEX: u32 = 0x0609_0011;
    /// Value range of parameter exceeded (only for write access).
    pub const VALUE_RANGE: u32 = 0x0609_0030;
    /// Value of parameter written too high.
    pub const VALUE_TOO_HIGH: u32 = 0x0609_0031;
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: u32 = 0x0800_0022;
}

/// A value of the object dictionary.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// UNSIGNED8.
    U8(u8),
    /// INTEGER8.
    I8(i8),
    /// UNSIGNED16.
    U16(u16),
    /// INTEGER16.
    I16(i16),
    /// UNSIGNED32.
    U32(u32),
    /// INTEGER32.
    I32(i32),
    /// VISIBLE_STRING.
    Str(String),
}

impl Value {
    /// The little-endian bytes of the value.
    pub fn to_le(&self) -> Vec<u8> {
        match self {
            Value::U8(v) => v.to_le_bytes().to_vec(),
            Value::I8(v) => v.to_le_bytes().to_vec(),
            Value::U16(v) => v.to_le_bytes().to_vec(),
            Value::I16(v) => v.to_le_bytes().to_vec(),
            Value::U32(v) => v.to_le_bytes().to_vec(),
            Value::I32(v) => v.to_le_bytes().to_vec(),
            Value::Str(s) => s.as_bytes().to_vec(),
        }
    }

    /// Writes the value into `slot` (as many bytes as fit).
    pub fn write_le(&self, slot: &mut [u8]) {
        let bytes = self.to_le();
        let n = slot.len().min(bytes.len());
        slot[..n].copy_from_slice(&bytes[..n]);
        slot[n..].fill(0);
    }
}

/// Direction of a process data object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PdoDirection {
    /// RxPDO: written by the MainDevice (outputs).
    Rx,
    /// TxPDO: read by the MainDevice (inputs).
    Tx,
}

/// Whether `index:sub` can be mapped, in which direction and with how many bits.
pub fn mappable(index: u16, sub: u8) -> Option<(PdoDirection, u8)> {
    use PdoDirection::*;
    if sub != 0 {
        return None;
    }
    Some(match index {
        0x6040 => (Rx, 16),
        0x6071 => (Rx, 16),
        0x6060 => (Rx, 8),
        0x6072 => (Rx, 16),
        0x6041 => (Tx, 16),
        0x6064 => (Tx, 32),
        0x606c => (Tx, 32),
        0x6077 => (Tx, 16),
        0x603f => (Tx, 16),
        0x6061 => (Tx, 8),
        _ => return None,
    })
}

/// One mapped object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MappedEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length [bits], a multiple of 8 (the emulator maps whole bytes only).
    pub bits: u8,
}

impl MappedEntry {
    fn from_raw(raw: u32) -> Self {
        Self {
            index: (raw >> 16) as u16,
            sub: (raw >> 8) as u8,
            bits: raw as u8,
        }
    }
}

/// The PDO mapping objects of one direction and their assignment to the sync manager.
#[derive(Debug, Clone, PartialEq)]
pub struct PdoAssignment {
    direction: PdoDirection,
    /// 0x1600 or 0x1A00.
    base: u16,
    /// Mapping entries of each PDO; `counts[i]` of them are valid (sub-index 0).
    slots: [[u32; MAX_ENTRIES]; MAX_PDOS],
    counts: [u8; MAX_PDOS],
    /// Assigned PDO indices (0x1C12/0x1C13); `assigned_count` of them valid.
    assigned: [u16; MAX_PDOS],
    assigned_count: u8,
}

impl PdoAssignment {
    fn with_default(direction: PdoDirection, base: u16, default: &[u32]) -> Self {
        let mut slots = [[0u32; MAX_ENTRIES]; MAX_PDOS];
        slots[0][..default.len()].copy_from_slice(default);
        Self {
            direction,
            base,
            slots,
            counts: [default.len() as u8, 0],
            assigned: [base, 0],
            assigned_count: 1,
        }
    }

    /// RxPDO 0x1600 assigned to sync manager 2, with [`DEFAULT_RXPDO`].
    pub fn default_rx() -> Self {
        Self::with_default(PdoDirection::Rx, 0x1600, DEFAULT_RXPDO)
    }

    /// TxPDO 0x1A00 assigned to sync manager 3, with [`DEFAULT_TXPDO`].
    pub fn default_tx() -> Self {
        Self::with_default(PdoDirection::Tx, 0x1a00, DEFAULT_TXPDO)
    }

    /// The mapped entries of the assigned PDOs, in image order.
    pub fn entries(&self) -> impl Iterator<Item = MappedEntry> + '_ {
        self.assigned[..usize::from(self.assigned_count)]
            .iter()
            .filter_map(|&pdo| self.pdo_slot(pdo))
            .flat_map(|i| self.slots[i][..usize::from(self.counts[i])].iter())
            .map(|&raw| MappedEntry::from_raw(raw))
    }

    /// Length of the image [bytes].
    pub fn len_bytes(&self) -> usize {
        self.entries().map(|e| usize::from(e.bits / 8)).sum()
    }

    fn pdo_slot(&self, pdo: u16) -> Option<usize> {
        let i = usize::from(pdo.checked_sub(self.base)?);
        (i < MAX_PDOS).then_some(i)
    }

    fn read_mapping(&self, pdo: u16, sub: u8) -> Result<Value, u32> {
        let i = self.pdo_slot(pdo).ok_or(abort::NO_OBJECT)?;
        match sub {
            0 => Ok(Value::U8(self.counts[i])),
            s if usize::from(s) <= MAX_ENTRIES => Ok(Value::U32(self.slots[i][usize::from(s) - 1])),
            _ => Err(abort::NO_SUBINDEX),
        }
    }

    fn write_mapping(&mut self, pdo: u16, sub: u8, data: &[u8]) -> Result<(), u32> {
        let i = self.pdo_slot(pdo).ok_or(abort::NO_OBJECT)?;
        if sub == 0 {
            let n = u8_of(data)?;
            if usize::from(n) > MAX_ENTRIES {
                return Err(abort::VALUE_TOO_HIGH);
            }
            let mut bytes = 0usize;
            for &raw in &self.slots[i][..usize::from(n)] {
                let e = MappedEntry::from_raw(raw);
                match mappable(e.index, e.sub) {
                    Some((dir, bits)) if dir == self.direction && bits == e.bits => {
                        bytes += usize::from(bits / 8)
                    }
                    _ => return Err(abort::NOT_MAPPABLE),
                }
            }
            if bytes > 64 {
                return Err(abort::PDO_TOO_LONG);
            }
            self.counts[i] = n;
            return Ok(());
        }
        if usize::from(sub) > MAX_ENTRIES {
            return Err(abort::NO_SUBINDEX);
        }
        if self.counts[i] != 0 {
            return Err(abort::SI0_NOT_ZERO);
        }
        self.slots[i][usize::from(sub) - 1] = u32_of(data)?;
        Ok(())
    }

    fn read_assign(&self, sub: u8) -> Result<Value, u32> {
        match sub {
            0 => Ok(Value::U8(self.assigned_count)),
            s if usize::from(s) <= MAX_PDOS => Ok(Value::U16(self.assigned[usize::from(s) - 1])),
            _ => Err(abort::NO_SUBINDEX),
        }
    }

    fn write_assign(&mut self, sub: u8, data: &[u8]) -> Result<(), u32> {
        if sub == 0 {
            let n = u8_of(data)?;
            if usize::from(n) > MAX_PDOS {
                return Err(abort::VALUE_TOO_HIGH);
            }
            if self.assigned[..usize::from(n)]
                .iter()
                .any(|&p| self.pdo_slot(p).is_none())
            {
                return Err(abort::VALUE_RANGE);
            }
            self.assigned_count = n;
            return Ok(());
        }
        if usize::from(sub) > MAX_PDOS {
            return Err(abort::NO_SUBINDEX);
        }
        if self.assigned_count != 0 {
            return Err(abort::SI0_NOT_ZERO);
        }
        let pdo = u16_of(data)?;
        if self.pdo_slot(pdo).is_none() {
            return Err(abort::VALUE_RANGE);
        }
        self.assigned[usize::from(sub) - 1] = pdo;
        Ok(())
    }
}

fn u8_of(data: &[u8]) -> Result<u8, u32> {
    match data {
        [v] => Ok(*v),
        _ => Err(abort::LENGTH),
    }
}

fn u16_of(data: &[u8]) -> Result<u16, u32> {
    <[u8; 2]>::try_from(data)
        .map(u16::from_le_bytes)
        .map_err(|_| abort::LENGTH)
}

fn u32_of(data: &[u8]) -> Result<u32, u32> {
    <[u8; 4]>::try_from(data)
        .map(u32::from_le_bytes)
        .map_err(|_| abort::LENGTH)
}

/// Where a write comes from: an SDO (configuration allowed in PRE-OP only) or the RxPDO image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteSource {
    /// An SDO download; `pre_op` when the AL state is PRE-OP.
    Sdo {
        /// AL state is PRE-OP (PDO configuration is allowed).
        pre_op: bool,
    },
    /// The output image.
    ProcessData,
}

impl Drive {
    /// Reads an object (SDO upload or TxPDO image). Errors are SDO abort codes.
    pub fn read_object(&self, index: u16, sub: u8) -> Result<Value, u32> {
        let only_sub0 = |v: Value| {
            if sub == 0 {
                Ok(v)
            } else {
                Err(abort::NO_SUBINDEX)
            }
        };
        match index {
            0x1000 => only_sub0(Value::U32(0x0002_0192)),
            0x1008 => only_sub0(Value::Str(sii::ORDER_STRING.to_string())),
            0x100a => only_sub0(Value::Str(env!("CARGO_PKG_VERSION").to_string())),
            0x1018 => match sub {
                0 => Ok(Value::U8(4)),
                1 => Ok(Value::U32(sii::VENDOR_ID)),
                2 => Ok(Value::U32(sii::PRODUCT_CODE)),
                3 => Ok(Value::U32(sii::REVISION)),
                4 => Ok(Value::U32(self.serial)),
                _ => Err(abort::NO_SUBINDEX),
            },
            0x1600..=0x1601 => self.rx.read_mapping(index, sub),
            0x1a00..=0x1a01 => self.tx.read_mapping(index, sub),
            0x1c00 => match sub {
                0 => Ok(Value::U8(4)),
                1..=4 => Ok(Value::U8(sub)),
                _ => Err(abort::NO_SUBINDEX),
            },
            0x1c12 => self.rx.read_assign(sub),
            0x1c13 => self.tx.read_assign(sub),
            0x1c32 | 0x1c33 => {
                let i = usize::from(index - 0x1c32);
                match sub {
                    0 => Ok(Value::U8(9)),
                    1 => Ok(Value::U16(self.sync_mode[i])),
                    2 => Ok(Value::U32(self.sync_cycle_ns[i])),
                    3 => Ok(Value::U32(0)),
                    // Free run and DC SYNC0.
                    4 => Ok(Value::U16(0x0005)),
                    5 => Ok(Value::U32(MIN_CYCLE_NS)),
                    6 | 9 => Ok(Value::U32(0)),
                    _ => Err(abort::NO_SUBINDEX),
                }
            }
            0x603f => only_sub0(Value::U16(self.error_code())),
            0x6040 => only_sub0(Value::U16(self.controlword)),
            0x6041 => only_sub0(Value::U16(self.statusword())),
            0x6060 => only_sub0(Value::I8(self.mode)),
            0x6061 => only_sub0(Value::I8(self.mode_display)),
            0x6064 => only_sub0(Value::I32(self.position_counts())),
            0x606c => only_sub0(Value::I32(self.velocity_counts_s())),
            0x6071 => only_sub0(Value::I16(self.target_torque_permille)),
            0x6072 => only_sub0(Value::U16(self.max_torque_permille)),
            0x6076 => only_sub0(Value::U32(self.config.rated_torque_mnm)),
            0x6077 => only_sub0(Value::I16(self.torque_actual_permille)),
            0x608f => match sub {
                0 => Ok(Value::U8(2)),
                1 => Ok(Value::U32(self.config.counts_per_rev)),
                2 => Ok(Value::U32(1)),
                _ => Err(abort::NO_SUBINDEX),
            },
            0x6091 => match sub {
                0 => Ok(Value::U8(2)),
                1 => Ok(Value::U32((self.config.gear_ratio * 1000.0).round() as u32)),
                2 => Ok(Value::U32(1000)),
                _ => Err(abort::NO_SUBINDEX),
            },
            0x6502 => only_sub0(Value::U32(1 << 9)),
            _ => Err(abort::NO_OBJECT),
        }
    }

    /// Writes an object (SDO download). Errors are SDO abort codes.
    pub fn write_object(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
        source: WriteSource,
    ) -> Result<(), u32> {
        let config_allowed = matches!(source, WriteSource::Sdo { pre_op: true });
        match index {
            0x1600..=0x1601 | 0x1a00..=0x1a01 | 0x1c12 | 0x1c13 if !config_allowed => {
                // Probe the object first so a wrong sub-index still reads as such.
                self.read_object(index, sub)?;
                Err(abort::DEVICE_STATE)
            }
            0x1600..=0x1601 => self.rx.write_mapping(index, sub, data),
            0x1a00..=0x1a01 => self.tx.write_mapping(index, sub, data),
            0x1c12 => self.rx.write_assign(sub, data),
            0x1c13 => self.tx.write_assign(sub, data),
            0x1c32 | 0x1c33 if !config_allowed => {
                self.read_object(index, sub)?;
                Err(abort::DEVICE_STATE)
            }
            0x1c32 | 0x1c33 => {
                let i = usize::from(index - 0x1c32);
                match sub {
                    1 => {
                        let mode = u16_of(data)?;
                        if mode != SYNC_MODE_FREE_RUN && mode != SYNC_MODE_DC_SYNC0 {
                            return Err(abort::VALUE_RANGE);
                        }
                        self.sync_mode[i] = mode;
                        Ok(())
                    }
                    2 => {
                        let cycle = u32_of(data)?;
                        if cycle != 0 && cycle < MIN_CYCLE_NS {
                            return Err(abort::VALUE_RANGE);
                        }
                        self.sync_cycle_ns[i] = cycle;
                        Ok(())
                    }
                    _ => {
                        self.read_object(index, sub)?;
                        Err(abort::READ_ONLY)
                    }
                }
            }
            0x6040 | 0x6060 | 0x6071 | 0x6072 => self.write_object_value(index, sub, data),
            _ => {
                self.read_object(index, sub)?;
                Err(abort::READ_ONLY)
            }
        }
    }

    /// Writes one of the writable CiA 402 objects (also the RxPDO path).
    pub(crate) fn write_object_value(
        &mut self,
        index: u16,
        sub: u8,
        data: &[u8],
    ) -> Result<(), u32> {
        if sub != 0 {
            return Err(abort::NO_SUBINDEX);
        }
        match index {
            0x6040 => self.controlword = u16_of(data)?,
            0x6071 => self.target_torque_permille = u16_of(data)? as i16,
            0x6072 => self.max_torque_permille = u16_of(data)?,
            0x6060 => {
                let mode = u8_of(data)? as i8;
                if mode != 0 && mode != MODE_CST {
                    return Err(abort::VALUE_RANGE);
                }
                self.mode = mode;
                self.mode_display = mode;
            }
            _ => return Err(abort::NO_OBJECT),
        }
        self.update_torque();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::DriveConfig;

    fn drive() -> Drive {
        Drive::new(DriveConfig::default(), 3)
    }

    const PRE_OP: WriteSource = WriteSource::Sdo { pre_op: true };

    #[test]
    fn a_mapping_is_rewritten_the_cia_301_way() {
        let mut d = drive();
        assert_eq!(
            d.write_object(0x1a00, 1, &0x6041_0010u32.to_le_bytes(), PRE_OP),
            Err(abort::SI0_NOT_ZERO)
        );
        d.write_object(0x1c13, 0, &[0], PRE_OP).unwrap();
        d.write_object(0x1a00, 0, &[0], PRE_OP).unwrap();
        d.write_object(0x1a00, 1, &0x6041_0010u32.to_le_bytes(), PRE_OP)
            .unwrap();
        d.write_object(0x1a00, 2, &0x6077_0010u32.to_le_bytes(), PRE_OP)
            .unwrap();
        d.write_object(0x1a00, 0, &[2], PRE_OP).unwrap();
        d.write_object(0x1c13, 1, &0x1a00u16.to_le_bytes(), PRE_OP)
            .unwrap();
        d.write_object(0x1c13, 0, &[1], PRE_OP).unwrap();
        assert_eq!(d.input_len(), 4);
        assert_eq!(d.read_object(0x1a00, 2), Ok(Value::U32(0x6077_0010)));
    }

    #[test]
    fn wrong_direction_or_length_of_a_mapping_is_refused() {
        let mut d = drive();
        d.write_object(0x1600, 0, &[0], PRE_OP).unwrap();
        d.write_object(0x1600, 1, &0x6041_0010u32.to_le_bytes(), PRE_OP)
            .unwrap();
        assert_eq!(
            d.write_object(0x1600, 0, &[1], PRE_OP),
            Err(abort::NOT_MAPPABLE)
        );
        d.write_object(0x1600, 1, &0x6040_0020u32.to_le_bytes(), PRE_OP)
            .unwrap();
        assert_eq!(
            d.write_object(0x1600, 0, &[1], PRE_OP),
            Err(abort::NOT_MAPPABLE)
        );
    }

    #[test]
    fn the_sync_manager_parameters_select_dc_synchronous_operation() {
        let mut d = drive();
        assert!(!d.dc_sync_mode());
        assert_eq!(
            d.write_object(0x1c32, 1, &1u16.to_le_bytes(), PRE_OP),
            Err(abort::VALUE_RANGE)
        );
        d.write_object(0x1c32, 1, &2u16.to_le_bytes(), PRE_OP)
            .unwrap();
        d.write_object(0x1c32, 2, &1_000_000u32.to_le_bytes(), PRE_OP)
            .unwrap();
        assert!(d.dc_sync_mode());
        assert_eq!(d.read_object(0x1c32, 4), Ok(Value::U16(0x0005)));
        assert_eq!(
            d.write_object(0x1c32, 2, &1000u32.to_le_bytes(), PRE_OP),
            Err(abort::VALUE_RANGE)
        );
        assert_eq!(
            d.write_object(0x1c32, 5, &0u32.to_le_bytes(), PRE_OP),
            Err(abort::READ_ONLY)
        );
    }

    #[test]
    fn pdo_configuration_outside_pre_op_is_refused_with_the_device_state_code() {
        let mut d = drive();
        assert_eq!(
            d.write_object(0x1c12, 0, &[0], WriteSource::Sdo { pre_op: false }),
            Err(abort::DEVICE_STATE)
        );
    }

    #[test]
    fn read_only_missing_and_range_errors_carry_their_abort_codes() {
        let mut d = drive();
        assert_eq!(
            d.write_object(0x6076, 0, &[0; 4], PRE_OP),
            Err(abort::READ_ONLY)
        );
        assert_eq!(d.read_object(0x7000, 0), Err(abort::NO_OBJECT));
        assert_eq!(d.read_object(0x6041, 1), Err(abort::NO_SUBINDEX));
        assert_eq!(
            d.write_object(0x6060, 0, &[8], PRE_OP),
            Err(abort::VALUE_RANGE)
        );
        assert_eq!(d.write_object(0x6040, 0, &[1], PRE_OP), Err(abort::LENGTH));
        d.write_object(0x6060, 0, &[10], PRE_OP).unwrap();
        assert_eq!(d.read_object(0x6061, 0), Ok(Value::I8(10)));
        assert_eq!(d.read_object(0x6076, 0), Ok(Value::U32(10_000)));
        assert_eq!(d.read_object(0x1018, 4), Ok(Value::U32(3)));
    }
}
