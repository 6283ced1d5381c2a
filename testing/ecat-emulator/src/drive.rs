//! The application behind one emulated SubDevice: a CiA 402 servo drive in cyclic synchronous
//! torque mode, its joint, and the process-data image it exchanges through sync managers 2/3.
//!
//! The joint itself lives in the ring's [`crate::joint::ArmModel`]: the drive hands out its joint
//! torque ([`Drive::joint_torque_nm`]) and is told its joint's state ([`Drive::set_joint_state`]).

use crate::cia402::{PowerState, PowerStateMachine};
use crate::od::PdoAssignment;
/// Synchronisation type of 0x1C32:01/0x1C33:01: free run.
pub const SYNC_MODE_FREE_RUN: u16 = 0;
/// Synchronisation type of 0x1C32:01/0x1C33:01: DC synchronous with SYNC0.
pub const SYNC_MODE_DC_SYNC0: u16 = 2;
/// Shortest cycle the emulated drive claims (0x1C32:05) [ns].
pub const MIN_CYCLE_NS: u32 = 250_000;
/// Statusword bit 11: internal limit active.
pub const SW_INTERNAL_LIMIT: u16 = 1 << 11;
/// Statusword bit 12 in the cyclic synchronous modes: the drive follows the command value.
pub const SW_FOLLOWS_COMMAND: u16 = 1 << 12;
/// Mode of operation: cyclic synchronous torque.
pub const MODE_CST: i8 = 10;
/// Error code of the fault taken when process data stop arriving (CiA 301 0x8130, life guard or
/// heartbeat error: a communication failure).
pub const ERROR_CODE_WATCHDOG: u16 = 0x8130;
/// Error code of the default triggerable fault: over-current (CiA 402 0x2310, continuous
/// over-current).
pub const ERROR_CODE_OVER_CURRENT: u16 = 0x2310;

/// Scaling and limits of one drive.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveConfig {
    /// Motor encoder counts per motor revolution (0x608F:01).
    pub counts_per_rev: u32,
    /// Motor revolutions per joint revolution (0x6091:01 / 0x6091:02 as a ratio).
    pub gear_ratio: f64,
    /// Rated motor torque [mNm] (0x6076); torques are per mille of it.
    pub rated_torque_mnm: u32,
    /// Maximum torque [per mille of rated] (0x6072) at power-up.
    pub max_torque_permille: u16,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            counts_per_rev: 1 << 17,
            gear_ratio: 1.0,
            rated_torque_mnm: 10_000,
            max_torque_permille: 3000,
        }
    }
}

/// Rejected [`DriveConfig`]s.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DriveConfigError {
    /// Counts per revolution must be at least 1.
    #[error("counts per revolution must be >= 1")]
    CountsPerRev,
    /// The gear ratio must be finite and positive.
    #[error("gear ratio must be finite and > 0, got {0}")]
    GearRatio(f64),
    /// The rated torque must be at least 1 mNm.
    #[error("rated torque must be >= 1 mNm")]
    RatedTorque,
}

impl DriveConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), DriveConfigError> {
        if self.counts_per_rev == 0 {
            return Err(DriveConfigError::CountsPerRev);
        }
        if !(self.gear_ratio.is_finite() && self.gear_ratio > 0.0) {
            return Err(DriveConfigError::GearRatio(self.gear_ratio));
        }
        if self.rated_torque_mnm == 0 {
            return Err(DriveConfigError::RatedTorque);
        }
        Ok(())
    }
}

/// One emulated servo drive.
pub struct Drive {
    pub(crate) config: DriveConfig,
    pub(crate) q_rad: f64,
    pub(crate) qd_rad_s: f64,
    pub(crate) power: PowerStateMachine,
    pub(crate) controlword: u16,
    pub(crate) target_torque_permille: i16,
    pub(crate) mode: i8,
    pub(crate) mode_display: i8,
    pub(crate) max_torque_permille: u16,
    pub(crate) torque_actual_permille: i16,
    pub(crate) rx: PdoAssignment,
    pub(crate) tx: PdoAssignment,
    pub(crate) serial: u32,
    /// 0x1C32:01 / 0x1C33:01 synchronisation type (0 free run, 2 DC SYNC0).
    pub(crate) sync_mode: [u16; 2],
    /// 0x1C32:02 / 0x1C33:02 cycle time [ns] as the MainDevice configured it.
    pub(crate) sync_cycle_ns: [u32; 2],
}

impl std::fmt::Debug for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Drive")
            .field("state", &self.power.state())
            .field("statusword", &self.power.statusword())
            .field("torque_actual_permille", &self.torque_actual_permille)
            .finish_non_exhaustive()
    }
}

impl Drive {
    /// A drive that has just powered up, with the default PDO mapping.
    pub fn new(config: DriveConfig, serial: u32) -> Self {
        let max_torque_permille = config.max_torque_permille;
        Self {
            config,
            q_rad: 0.0,
            qd_rad_s: 0.0,
            power: PowerStateMachine::new(),
            controlword: 0,
            target_torque_permille: 0,
            mode: 0,
            mode_display: 0,
            max_torque_permille,
            torque_actual_permille: 0,
            rx: PdoAssignment::default_rx(),
            tx: PdoAssignment::default_tx(),
            serial,
            sync_mode: [0; 2],
            sync_cycle_ns: [0; 2],
        }
    }

    /// Whether the MainDevice selected DC synchronous operation (0x1C32:01 = 2).
    pub fn dc_sync_mode(&self) -> bool {
        self.sync_mode[0] == SYNC_MODE_DC_SYNC0
    }

    /// The statusword (0x6041).
    /// CST adds bit 11 (internal limit active: the target exceeds 0x6072) and bit 12 (the
    /// drive follows the target torque) in Operation enabled.
    pub fn statusword(&self) -> u16 {
        let mut sw = self.power.statusword();
        if self.following() {
            sw |= SW_FOLLOWS_COMMAND;
            if i32::from(self.target_torque_permille).abs() > i32::from(self.max_torque_permille) {
                sw |= SW_INTERNAL_LIMIT;
            }
        }
        sw
    }

    /// Operation enabled in CST: the target torque is applied.
    fn following(&self) -> bool {
        self.power.torque_enabled() && self.mode_display == MODE_CST
    }

    /// The power state.
    pub fn power_state(&self) -> PowerState {
        self.power.state()
    }

    /// The error code (0x603F).
    pub fn error_code(&self) -> u16 {
        self.power.error_code()
    }

    /// The torque being applied [per mille of rated] (0x6077).
    pub fn torque_actual_permille(&self) -> i16 {
        self.torque_actual_permille
    }

    /// Position actual (0x6064): motor encoder counts, quantised (floor), wrapping like an i32
    /// multi-turn counter.
    pub fn position_counts(&self) -> i32 {
        let motor_rev = self.q_rad * self.config.gear_ratio / std::f64::consts::TAU;
        (motor_rev * f64::from(self.config.counts_per_rev)).floor() as i64 as i32
    }

    /// Velocity actual (0x606C): motor encoder counts per second, rounded.
    pub fn velocity_counts_s(&self) -> i32 {
        let motor_rev_s = self.qd_rad_s * self.config.gear_ratio / std::f64::consts::TAU;
        (motor_rev_s * f64::from(self.config.counts_per_rev)).round() as i32
    }

    /// Triggers a drive fault with the given error code (taken at the next exchange).
    pub fn trigger_fault(&mut self, error_code: u16) {
        self.power.raise_fault(error_code);
    }

    /// The fieldbus stopped delivering process data (watchdog): torque off and Fault if the
    /// power stage was on.
    pub fn watchdog_expired(&mut self) {
        if matches!(
            self.power.state(),
            PowerState::OperationEnabled | PowerState::QuickStopActive | PowerState::SwitchedOn
        ) {
            self.power.fault_now(ERROR_CODE_WATCHDOG);
        }
        self.update_torque();
    }

    /// The fieldbus left OP: the outputs are no longer valid, the power stage goes off.
    pub fn outputs_invalid(&mut self) {
        self.power.disable();
        self.update_torque();
    }

    /// The torque the drive applies to its joint [Nm]: per mille of the rated motor torque,
    /// times the gear ratio.
    pub fn joint_torque_nm(&self) -> f64 {
        f64::from(self.torque_actual_permille) / 1000.0 * f64::from(self.config.rated_torque_mnm)
            / 1000.0
            * self.config.gear_ratio
    }

    /// The state of the drive's joint after the arm moved.
    pub fn set_joint_state(&mut self, q_rad: f64, qd_rad_s: f64) {
        self.q_rad = q_rad;
        self.qd_rad_s = qd_rad_s;
    }

    /// Size of the output image (RxPDO) the current mapping needs [bytes].
    pub fn output_len(&self) -> usize {
        self.rx.len_bytes()
    }

    /// Size of the input image (TxPDO) the current mapping needs [bytes].
    pub fn input_len(&self) -> usize {
        self.tx.len_bytes()
    }

    /// Fills the input image (TxPDO) with the current values.
    pub fn read_inputs(&self, out: &mut [u8]) {
        let mut at = 0;
        for entry in self.tx.entries() {
            let n = usize::from(entry.bits / 8);
            let Some(slot) = out.get_mut(at..at + n) else {
                return;
            };
            match self.read_object(entry.index, entry.sub) {
                Ok(v) => v.write_le(slot),
                Err(_) => slot.fill(0),
            }
            at += n;
        }
    }

    /// Takes the output image (RxPDO). With `operational` (AL state OP) the controlword is
    /// evaluated by the power state machine; outside OP outputs are ignored (safe state).
    pub fn write_outputs(&mut self, data: &[u8], operational: bool) {
        if !operational {
            return;
        }
        let mut at = 0;
        let entries: Vec<_> = self.rx.entries().collect();
        for entry in entries {
            let n = usize::from(entry.bits / 8);
            let Some(slot) = data.get(at..at + n) else {
                break;
            };
            // Mappable objects were checked when the mapping was written; a value out of range
            // (an unsupported mode) is ignored, as a drive ignores an invalid PDO value.
            let _ = self.write_object_value(entry.index, entry.sub, slot);
            at += n;
        }
        self.power.step(self.controlword);
        self.update_torque();
    }

    /// Recomputes the applied torque from the state, mode, target and limit.
    pub(crate) fn update_torque(&mut self) {
        let limit = i32::from(self.max_torque_permille.min(i16::MAX as u16));
        self.torque_actual_permille = if self.following() {
            i32::from(self.target_torque_permille).clamp(-limit, limit) as i16
        } else {
            0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive() -> Drive {
        Drive::new(DriveConfig::default(), 1)
    }

    /// Default RxPDO: controlword, target torque, mode.
    fn outputs(cw: u16, torque: i16, mode: i8) -> [u8; 5] {
        let mut b = [0u8; 5];
        b[0..2].copy_from_slice(&cw.to_le_bytes());
        b[2..4].copy_from_slice(&torque.to_le_bytes());
        b[4] = mode as u8;
        b
    }

    fn enable(d: &mut Drive, torque: i16) {
        for cw in [0x00, 0x06, 0x07, 0x0f, 0x0f] {
            d.write_outputs(&outputs(cw, torque, MODE_CST), true);
        }
        assert_eq!(d.power_state(), PowerState::OperationEnabled);
    }

    #[test]
    fn default_images_have_the_issue_16_layout() {
        let d = drive();
        assert_eq!(d.output_len(), 5);
        assert_eq!(d.input_len(), 14);
    }

    #[test]
    fn torque_is_applied_only_in_operation_enabled_and_cst() {
        let mut d = drive();
        d.write_outputs(&outputs(0x06, 500, MODE_CST), true);
        assert_eq!(d.torque_actual_permille(), 0);
        enable(&mut d, 500);
        assert_eq!(d.torque_actual_permille(), 500);
        d.write_outputs(&outputs(0x0f, 500, 0), true);
        assert_eq!(d.torque_actual_permille(), 0, "mode 0 applies no torque");
    }

    #[test]
    fn the_joint_state_is_quantised_to_encoder_counts_and_the_inputs_carry_it() {
        let mut d = drive();
        enable(&mut d, 200);
        // 10 Nm rated, gear 1: 200 per mille is 2 Nm at the joint.
        assert!((d.joint_torque_nm() - 2.0).abs() < 1e-12);
        // One count is 2 pi / 131072 rad: 1.5 counts floor to 1, -0.5 to -1.
        let count = std::f64::consts::TAU / 131072.0;
        d.set_joint_state(1.5 * count, 10.4 * count);
        assert_eq!(d.position_counts(), 1);
        assert_eq!(d.velocity_counts_s(), 10);
        d.set_joint_state(-0.5 * count, 0.0);
        assert_eq!(d.position_counts(), -1);
        d.set_joint_state(3.0, 1.0);
        let mut inputs = [0u8; 14];
        d.read_inputs(&mut inputs);
        assert_eq!(u16::from_le_bytes([inputs[0], inputs[1]]), d.statusword());
        let pos = i32::from_le_bytes(inputs[2..6].try_into().unwrap());
        assert_eq!(pos, d.position_counts());
        assert_eq!(i16::from_le_bytes([inputs[10], inputs[11]]), 200);
    }

    #[test]
    fn the_torque_limit_clamps_the_target_and_shows_in_the_statusword() {
        let mut d = drive();
        enable(&mut d, 2000);
        assert_eq!(
            d.statusword() & (SW_FOLLOWS_COMMAND | SW_INTERNAL_LIMIT),
            SW_FOLLOWS_COMMAND
        );
        d.write_outputs(&outputs(0x0f, i16::MAX, MODE_CST), true);
        assert_eq!(d.torque_actual_permille(), 3000);
        assert_ne!(d.statusword() & SW_INTERNAL_LIMIT, 0);
        d.write_outputs(&outputs(0x07, 0, MODE_CST), true);
        assert_eq!(d.statusword() & (SW_FOLLOWS_COMMAND | SW_INTERNAL_LIMIT), 0);
    }

    #[test]
    fn outside_op_outputs_are_ignored() {
        let mut d = drive();
        enable(&mut d, 100);
        d.outputs_invalid();
        assert_eq!(d.power_state(), PowerState::SwitchOnDisabled);
        d.write_outputs(&outputs(0x06, 100, MODE_CST), false);
        assert_eq!(d.power_state(), PowerState::SwitchOnDisabled);
        assert_eq!(d.torque_actual_permille(), 0);
    }

    #[test]
    fn the_watchdog_faults_an_enabled_drive() {
        let mut d = drive();
        enable(&mut d, 100);
        d.watchdog_expired();
        assert_eq!(d.power_state(), PowerState::Fault);
        assert_eq!(d.error_code(), ERROR_CODE_WATCHDOG);
        assert_eq!(d.torque_actual_permille(), 0);
    }
}
