//! The process data the bridge maps (CST): what each drive's RxPDO / TxPDO carry, the
//! mapping written over CoE in PRE-OP, and the unit scaling between drive words and joint
//! units.

use crate::bus_config::JointDrive;

/// CST: mode of operation 10 (0x6060).
pub const MODE_CST: i8 = 10;

/// RxPDO 0x1600 (MainDevice -> drive): controlword 0x6040 (u16), target torque 0x6071 (i16),
/// mode of operation 0x6060 (i8). Entries are `index << 16 | sub << 8 | bits`.
pub const RX_PDO: (u16, [u32; 3]) = (0x1600, [0x6040_0010, 0x6071_0010, 0x6060_0008]);
/// TxPDO 0x1A00 (drive -> MainDevice): statusword 0x6041 (u16), position actual 0x6064
/// (i32), velocity actual 0x606C (i32), torque actual 0x6077 (i16), error code 0x603F (u16).
pub const TX_PDO: (u16, [u32; 5]) = (
    0x1a00,
    [
        0x6041_0010,
        0x6064_0020,
        0x606c_0020,
        0x6077_0010,
        0x603f_0010,
    ],
);
/// Bytes of the RxPDO.
pub const RX_BYTES: usize = 5;
/// Bytes of the TxPDO.
pub const TX_BYTES: usize = 14;

/// One drive's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Outputs {
    /// 0x6040.
    pub controlword: u16,
    /// 0x6071 [per mille of the rated torque].
    pub target_torque: i16,
}

impl Outputs {
    /// Into the drive's output image (at least [`RX_BYTES`]).
    pub fn encode(&self, out: &mut [u8]) {
        out[0..2].copy_from_slice(&self.controlword.to_le_bytes());
        out[2..4].copy_from_slice(&self.target_torque.to_le_bytes());
        out[4] = MODE_CST as u8;
    }
}

/// One drive's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Inputs {
    /// 0x6041.
    pub statusword: u16,
    /// 0x6064 [counts].
    pub position_counts: i32,
    /// 0x606C [counts/s].
    pub velocity_counts_s: i32,
    /// 0x6077 [per mille].
    pub torque_actual: i16,
    /// 0x603F.
    pub error_code: u16,
}

impl Inputs {
    /// From the drive's input image (at least [`TX_BYTES`]).
    pub fn decode(b: &[u8]) -> Self {
        Self {
            statusword: u16::from_le_bytes([b[0], b[1]]),
            position_counts: i32::from_le_bytes([b[2], b[3], b[4], b[5]]),
            velocity_counts_s: i32::from_le_bytes([b[6], b[7], b[8], b[9]]),
            torque_actual: i16::from_le_bytes([b[10], b[11]]),
            error_code: u16::from_le_bytes([b[12], b[13]]),
        }
    }
}

/// A joint's conversion between drive words and joint units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaling {
    /// Joint radians per count.
    rad_per_count: f64,
    offset_rad: f64,
    /// Joint newton-metres per per-mille of the command.
    nm_per_permille: f64,
}

impl Scaling {
    /// From the joint's configuration and the drive's rated torque 0x6076 [mNm].
    pub fn new(joint: &JointDrive, rated_torque_mnm: u32) -> Self {
        Self {
            rad_per_count: std::f64::consts::TAU / (joint.counts_per_rev * joint.gear_ratio),
            offset_rad: joint.offset_rad,
            // per mille of the rated motor torque, times the gear at the joint.
            nm_per_permille: f64::from(rated_torque_mnm) * 1e-6 * joint.gear_ratio,
        }
    }

    /// Joint angle [rad].
    pub fn position_rad(&self, counts: i32) -> f64 {
        f64::from(counts) * self.rad_per_count + self.offset_rad
    }

    /// Joint velocity [rad/s].
    pub fn velocity_rad_s(&self, counts_s: i32) -> f64 {
        f64::from(counts_s) * self.rad_per_count
    }

    /// Joint torque [Nm] of a per-mille value.
    pub fn torque_nm(&self, permille: i16) -> f64 {
        f64::from(permille) * self.nm_per_permille
    }

    /// The per-mille command nearest to `tau_nm` (saturating at the i16 range).
    pub fn torque_permille(&self, tau_nm: f64) -> i16 {
        let v = (tau_nm / self.nm_per_permille).round();
        // `as` saturates (and maps NaN to 0; the server never passes one).
        v as i16
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus_config::SubDeviceAddress;

    fn joint(cpr: f64, gear: f64) -> JointDrive {
        JointDrive {
            address: SubDeviceAddress::Position(0),
            counts_per_rev: cpr,
            gear_ratio: gear,
            offset_rad: 0.25,
            rated_torque_mnm: None,
        }
    }

    #[test]
    fn words_round_trip_through_the_images() {
        let mut out = [0u8; RX_BYTES];
        Outputs {
            controlword: 0x0f,
            target_torque: -1234,
        }
        .encode(&mut out);
        assert_eq!(out, [0x0f, 0, 0x2e, 0xfb, 10]);
        let b = [
            0x27, 0x12, 1, 0, 0, 0x80, 0xff, 0xff, 0xff, 0xff, 0x10, 0x00, 0x10, 0x23,
        ];
        let i = Inputs::decode(&b);
        assert_eq!(i.statusword, 0x1227);
        assert_eq!(i.position_counts, i32::from_le_bytes([1, 0, 0, 0x80]));
        assert_eq!(
            (i.velocity_counts_s, i.torque_actual, i.error_code),
            (-1, 16, 0x2310)
        );
        let rx_bits: u32 = RX_PDO.1.iter().map(|e| e & 0xff).sum();
        let tx_bits: u32 = TX_PDO.1.iter().map(|e| e & 0xff).sum();
        assert_eq!(
            (rx_bits / 8, tx_bits / 8),
            (RX_BYTES as u32, TX_BYTES as u32)
        );
    }

    #[test]
    fn scaling_follows_counts_gear_and_rated_torque() {
        let s = Scaling::new(&joint(131072.0, 100.0), 500);
        assert!((s.position_rad(131072 * 100) - (std::f64::consts::TAU + 0.25)).abs() < 1e-12);
        assert!((s.velocity_rad_s(131072) - std::f64::consts::TAU / 100.0).abs() < 1e-12);
        // 1 per mille of 0.5 Nm at the motor is 0.05 Nm at the joint.
        assert!((s.torque_nm(10) - 0.5).abs() < 1e-12);
        assert_eq!(s.torque_permille(0.5), 10);
        assert_eq!(s.torque_permille(0.524), 10);
        assert_eq!(s.torque_permille(-0.526), -11);
        assert_eq!(s.torque_permille(1e9), i16::MAX);
        let reversed = Scaling::new(&joint(4096.0, -2.0), 10_000);
        assert_eq!(reversed.torque_permille(1.0), -50);
        assert!(reversed.position_rad(1024) < 0.25);
    }
}
