//! What a fieldbus drive records of every cycle besides the joint state: the bus's working
//! counter and each joint's raw drive words, as the drive sent them. A fieldbus
//! [`Drive`](crate::drive::Drive) returns it from [`Drive::fieldbus`](crate::drive::Drive::fieldbus);
//! the drive runner copies it into the period's [`PlantCycleRecord`](super::PlantCycleRecord),
//! which the log writes on `/plant/fieldbus`.

use super::records::MAX_DOF;

/// One cycle of a fieldbus drive (EtherCAT CiA 402: statusword 0x6041, error code 0x603F, ...).
/// Entries `dof..` are zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldbusCycle {
    /// Working counter of the cycle's process-data exchange (0 if no answer came).
    pub working_counter: u32,
    /// The working counter every SubDevice answering would give.
    pub expected_working_counter: u32,
    /// Round trip of the exchange [ns] (0 if no answer came).
    pub round_trip_ns: u64,
    /// Controlword sent per joint (0x6040).
    pub controlword: [u16; MAX_DOF],
    /// Target torque sent per joint, drive units (0x6071: per mille of the rated torque).
    pub target_torque: [i32; MAX_DOF],
    /// Statusword received per joint (0x6041).
    pub statusword: [u16; MAX_DOF],
    /// Error code received per joint (0x603F).
    pub error_code: [u16; MAX_DOF],
    /// Position actual per joint, encoder counts (0x6064).
    pub position_counts: [i32; MAX_DOF],
    /// Velocity actual per joint, counts/s (0x606C).
    pub velocity_counts_s: [i32; MAX_DOF],
    /// Torque actual per joint, per mille of the rated torque (0x6077).
    pub torque_actual: [i32; MAX_DOF],
    /// AL status of each joint's SubDevice (0x0130; 8 = OP).
    pub al_status: [u16; MAX_DOF],
}

impl FieldbusCycle {
    /// All zero.
    pub const ZERO: Self = Self {
        working_counter: 0,
        expected_working_counter: 0,
        round_trip_ns: 0,
        controlword: [0; MAX_DOF],
        target_torque: [0; MAX_DOF],
        statusword: [0; MAX_DOF],
        error_code: [0; MAX_DOF],
        position_counts: [0; MAX_DOF],
        velocity_counts_s: [0; MAX_DOF],
        torque_actual: [0; MAX_DOF],
        al_status: [0; MAX_DOF],
    };
}

impl Default for FieldbusCycle {
    fn default() -> Self {
        Self::ZERO
    }
}
