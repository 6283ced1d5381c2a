//! The two message types exchanged between a drive and the controller, their status and mode
//! bits, and the helpers that build and validate them.
//!
//! Both types are `#[repr(C)]`, fixed size (up to [`MAX_DOF`] joints, the used count in `dof`)
//! and carry a stable iceoryx2 type name with the contract version (`halc::JointState::v1`), so
//! a peer built against another layout fails when it opens the service instead of misreading
//! memory. The layouts are documented field by field in `docs/contract.md`; a unit test pins the
//! offsets.

use iceoryx2::prelude::ZeroCopySend;

/// Maximum number of joints a message can carry.
pub const MAX_DOF: usize = 8;

/// Version of the message layouts and their semantics. It is part of the iceoryx2 type names
/// (`::v1`) and is carried in every [`TorqueCommand`]; bump both together.
pub const CONTRACT_VERSION: u32 = 1;

/// Status and fault bits of [`JointState::status`].
///
/// Bits in [`status::FAULT_MASK`] latch: they stay set in every published state until the
/// controller sends [`mode::FAULT_RESET`] (and then [`mode::ENABLED`] to resume).
pub mod status {
    /// The command watchdog tripped: no fresh command within `watchdog_ms`. Latched.
    pub const WATCHDOG_TRIPPED: u32 = 1 << 0;
    /// A command was rejected (see the `REJECTED_*` detail bits). Latched.
    pub const COMMAND_REJECTED: u32 = 1 << 1;
    /// The last applied command had at least one torque beyond the drive's limit; it was clamped.
    pub const TORQUE_CLAMPED: u32 = 1 << 2;
    /// The drive applied zero torque in the last period (disabled, faulted or torque-off mode).
    pub const TORQUE_OFF: u32 = 1 << 3;
    /// The drive is not enabled: before the first `ENABLED` command, after `TORQUE_OFF`, after a
    /// fault reset, or while faulted.
    pub const DISABLED: u32 = 1 << 4;
    /// The drive itself reports a fault (hardware, encoder, over-temperature, ...). Latched.
    pub const DRIVE_FAULT: u32 = 1 << 5;
    /// Free-running only: no fresh command arrived for the last period; the previous torque was
    /// held (zero-order hold).
    pub const STALE_COMMAND: u32 = 1 << 6;
    /// Start-up handshake: the drive has not received any command yet and republishes this state.
    pub const AWAITING_FIRST_COMMAND: u32 = 1 << 7;
    /// The drive is shutting down; this is its last state.
    pub const STOPPING: u32 = 1 << 8;
    /// Rejection detail: a torque was NaN or infinite.
    pub const REJECTED_NON_FINITE: u32 = 1 << 9;
    /// Rejection detail: the command's `dof` differs from the drive's.
    pub const REJECTED_DOF: u32 = 1 << 10;
    /// Rejection detail: the command's `contract_version` differs from [`super::CONTRACT_VERSION`].
    pub const REJECTED_VERSION: u32 = 1 << 11;
    /// Rejection detail: unknown `mode` value.
    pub const REJECTED_MODE: u32 = 1 << 12;
    /// All latched fault bits: the controller must stop when any of them is set.
    pub const FAULT_MASK: u32 = WATCHDOG_TRIPPED | COMMAND_REJECTED | DRIVE_FAULT;
    /// All rejection detail bits.
    pub const REJECTED_MASK: u32 =
        REJECTED_NON_FINITE | REJECTED_DOF | REJECTED_VERSION | REJECTED_MODE;

    /// The names of the set status bits, e.g. `"WATCHDOG_TRIPPED|TORQUE_OFF"` (`"none"` for 0).
    /// Allocates: for messages only, never in the loop.
    pub fn names(bits: u32) -> String {
        const NAMES: [(u32, &str); 13] = [
            (WATCHDOG_TRIPPED, "WATCHDOG_TRIPPED"),
            (COMMAND_REJECTED, "COMMAND_REJECTED"),
            (TORQUE_CLAMPED, "TORQUE_CLAMPED"),
            (TORQUE_OFF, "TORQUE_OFF"),
            (DISABLED, "DISABLED"),
            (DRIVE_FAULT, "DRIVE_FAULT"),
            (STALE_COMMAND, "STALE_COMMAND"),
            (AWAITING_FIRST_COMMAND, "AWAITING_FIRST_COMMAND"),
            (STOPPING, "STOPPING"),
            (REJECTED_NON_FINITE, "REJECTED_NON_FINITE"),
            (REJECTED_DOF, "REJECTED_DOF"),
            (REJECTED_VERSION, "REJECTED_VERSION"),
            (REJECTED_MODE, "REJECTED_MODE"),
        ];
        let mut names: Vec<String> = NAMES
            .iter()
            .filter(|(bit, _)| bits & bit != 0)
            .map(|(_, name)| (*name).to_owned())
            .collect();
        let unknown = NAMES.iter().fold(bits, |rest, (bit, _)| rest & !bit);
        if unknown != 0 {
            names.push(format!("unknown {unknown:#x}"));
        }
        if names.is_empty() {
            "none".to_owned()
        } else {
            names.join("|")
        }
    }
}

/// Values of [`TorqueCommand::mode`].
pub mod mode {
    /// Apply zero torque and disable the drive. Zero so that a zeroed command is safe.
    pub const TORQUE_OFF: u32 = 0;
    /// Enable the drive (if not faulted) and apply `tau` for one period.
    pub const ENABLED: u32 = 1;
    /// Clear latched faults; the drive stays disabled (zero torque) until the next `ENABLED`.
    pub const FAULT_RESET: u32 = 2;

    /// True when `mode` is one of the defined values.
    pub const fn is_known(mode: u32) -> bool {
        matches!(mode, TORQUE_OFF | ENABLED | FAULT_RESET)
    }
}

/// Why a message could not be built or failed validation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MessageError {
    /// The joint count is zero or above [`MAX_DOF`].
    #[error("dof {dof} is out of range 1..={max}", max = MAX_DOF)]
    DofOutOfRange {
        /// The offending joint count.
        dof: usize,
    },
    /// Slices given to a builder have different lengths.
    #[error("slice lengths differ: {field} has {len} entries, expected {expected}")]
    LengthMismatch {
        /// Name of the slice argument.
        field: &'static str,
        /// Its length.
        len: usize,
        /// The expected length (the dof).
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("{field}[{joint}] is not finite")]
    NonFinite {
        /// Name of the field (`q`, `qd`, `tau`, ...).
        field: &'static str,
        /// Joint index.
        joint: usize,
    },
    /// The message's dof differs from the receiver's.
    #[error("message has dof {got}, expected {expected}")]
    WrongDof {
        /// dof in the message.
        got: u32,
        /// dof of the receiver.
        expected: usize,
    },
    /// The command was built against another contract version.
    #[error("command has contract version {got}, expected {expected}", expected = CONTRACT_VERSION)]
    WrongVersion {
        /// The version in the command.
        got: u32,
    },
    /// The command mode is not one of [`mode`].
    #[error("unknown command mode {mode}")]
    UnknownMode {
        /// The mode value in the command.
        mode: u32,
    },
}

impl MessageError {
    /// The `status::REJECTED_*` detail bit a drive reports for this error.
    pub const fn rejection_bit(&self) -> u32 {
        match self {
            MessageError::NonFinite { .. } => status::REJECTED_NON_FINITE,
            MessageError::WrongVersion { .. } => status::REJECTED_VERSION,
            MessageError::UnknownMode { .. } => status::REJECTED_MODE,
            MessageError::DofOutOfRange { .. }
            | MessageError::LengthMismatch { .. }
            | MessageError::WrongDof { .. } => status::REJECTED_DOF,
        }
    }
}

fn check_dof(dof: usize) -> Result<(), MessageError> {
    if dof == 0 || dof > MAX_DOF {
        return Err(MessageError::DofOutOfRange { dof });
    }
    Ok(())
}

fn check_len(field: &'static str, values: &[f64], expected: usize) -> Result<(), MessageError> {
    if values.len() != expected {
        return Err(MessageError::LengthMismatch {
            field,
            len: values.len(),
            expected,
        });
    }
    Ok(())
}

fn check_finite(field: &'static str, values: &[f64]) -> Result<(), MessageError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(joint) => Err(MessageError::NonFinite { field, joint }),
        None => Ok(()),
    }
}

fn copy_in(dst: &mut [f64; MAX_DOF], src: &[f64]) {
    dst[..src.len()].copy_from_slice(src);
}

/// The drive's state after one period, published on `halc/<robot>/joint_state`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("halc::JointState::v1")]
pub struct JointState {
    /// Sequence number: 0 for the first state (repeated during the handshake), +1 per period.
    pub seq: u64,
    /// Time the state was sampled, `CLOCK_MONOTONIC` [ns].
    pub stamp_ns: u64,
    /// Number of joints used in the arrays.
    pub dof: u32,
    /// [`status`] bits.
    pub status: u32,
    /// Joint positions [rad]; entries `dof..` are zero.
    pub q: [f64; MAX_DOF],
    /// Joint velocities [rad/s]; entries `dof..` are zero.
    pub qd: [f64; MAX_DOF],
    /// Torques applied during the last period, after clamping or torque-off [Nm].
    pub tau_applied: [f64; MAX_DOF],
    /// `seq` of the last command the drive accepted or rejected (0 before the first command).
    pub last_command_seq: u64,
}

impl JointState {
    /// A zeroed state for `dof` joints.
    pub fn zeroed(dof: usize) -> Result<Self, MessageError> {
        check_dof(dof)?;
        Ok(Self {
            seq: 0,
            stamp_ns: 0,
            dof: dof as u32,
            status: 0,
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            tau_applied: [0.0; MAX_DOF],
            last_command_seq: 0,
        })
    }

    /// A state from slices of equal length `dof` (positions [rad], velocities [rad/s], applied
    /// torques [Nm]); header fields are zero.
    pub fn from_slices(q: &[f64], qd: &[f64], tau_applied: &[f64]) -> Result<Self, MessageError> {
        let mut state = Self::zeroed(q.len())?;
        check_len("qd", qd, q.len())?;
        check_len("tau_applied", tau_applied, q.len())?;
        copy_in(&mut state.q, q);
        copy_in(&mut state.qd, qd);
        copy_in(&mut state.tau_applied, tau_applied);
        Ok(state)
    }

    /// The used joint count, clamped to [`MAX_DOF`] so slicing never panics on a corrupt message.
    pub fn dof(&self) -> usize {
        (self.dof as usize).min(MAX_DOF)
    }

    /// Joint positions of the used joints [rad].
    pub fn q(&self) -> &[f64] {
        &self.q[..self.dof()]
    }

    /// Joint velocities of the used joints [rad/s].
    pub fn qd(&self) -> &[f64] {
        &self.qd[..self.dof()]
    }

    /// Applied torques of the used joints [Nm].
    pub fn tau_applied(&self) -> &[f64] {
        &self.tau_applied[..self.dof()]
    }

    /// True when any latched fault bit ([`status::FAULT_MASK`]) is set.
    pub fn has_fault(&self) -> bool {
        self.status & status::FAULT_MASK != 0
    }

    /// Checks the dof against the receiver's and that `q`, `qd` and `tau_applied` are finite.
    pub fn validate(&self, expected_dof: usize) -> Result<(), MessageError> {
        if self.dof as usize != expected_dof {
            return Err(MessageError::WrongDof {
                got: self.dof,
                expected: expected_dof,
            });
        }
        check_dof(expected_dof)?;
        check_finite("q", self.q())?;
        check_finite("qd", self.qd())?;
        check_finite("tau_applied", self.tau_applied())
    }
}

/// The controller's command for one period, published on `halc/<robot>/torque_command`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("halc::TorqueCommand::v1")]
pub struct TorqueCommand {
    /// Sequence number of the command, +1 per command.
    pub seq: u64,
    /// `seq` of the [`JointState`] this command answers.
    pub answers_seq: u64,
    /// Time the command was computed, `CLOCK_MONOTONIC` [ns].
    pub stamp_ns: u64,
    /// Number of joints used in `tau`.
    pub dof: u32,
    /// One of the [`mode`] values.
    pub mode: u32,
    /// Joint torques [Nm]; entries `dof..` are ignored and should be zero.
    pub tau: [f64; MAX_DOF],
    /// Must equal [`CONTRACT_VERSION`]; the drive rejects the command otherwise.
    pub contract_version: u32,
    /// Explicit padding to a multiple of 8 bytes; always zero.
    pub reserved: u32,
}

impl TorqueCommand {
    /// A command with the given mode and zero torque for `dof` joints.
    pub fn zero(dof: usize, mode: u32) -> Result<Self, MessageError> {
        check_dof(dof)?;
        if !mode::is_known(mode) {
            return Err(MessageError::UnknownMode { mode });
        }
        Ok(Self {
            seq: 0,
            answers_seq: 0,
            stamp_ns: 0,
            dof: dof as u32,
            mode,
            tau: [0.0; MAX_DOF],
            contract_version: CONTRACT_VERSION,
            reserved: 0,
        })
    }

    /// An [`mode::ENABLED`] command applying `tau` [Nm]; rejects non-finite torques.
    pub fn enabled(tau: &[f64]) -> Result<Self, MessageError> {
        let mut cmd = Self::zero(tau.len(), mode::ENABLED)?;
        check_finite("tau", tau)?;
        copy_in(&mut cmd.tau, tau);
        Ok(cmd)
    }

    /// A [`mode::TORQUE_OFF`] command for `dof` joints.
    pub fn torque_off(dof: usize) -> Result<Self, MessageError> {
        Self::zero(dof, mode::TORQUE_OFF)
    }

    /// A [`mode::FAULT_RESET`] command for `dof` joints.
    pub fn fault_reset(dof: usize) -> Result<Self, MessageError> {
        Self::zero(dof, mode::FAULT_RESET)
    }

    /// The used joint count, clamped to [`MAX_DOF`] so slicing never panics on a corrupt message.
    pub fn dof(&self) -> usize {
        (self.dof as usize).min(MAX_DOF)
    }

    /// Torques of the used joints [Nm].
    pub fn tau(&self) -> &[f64] {
        &self.tau[..self.dof()]
    }

    /// The drive-side check: contract version, dof equal to the drive's, known mode, finite
    /// torques. Order matters for the reported reason: version first (a foreign layout makes
    /// every other field meaningless), then dof, mode and values.
    pub fn validate(&self, expected_dof: usize) -> Result<(), MessageError> {
        if self.contract_version != CONTRACT_VERSION {
            return Err(MessageError::WrongVersion {
                got: self.contract_version,
            });
        }
        if self.dof as usize != expected_dof {
            return Err(MessageError::WrongDof {
                got: self.dof,
                expected: expected_dof,
            });
        }
        check_dof(expected_dof)?;
        if !mode::is_known(self.mode) {
            return Err(MessageError::UnknownMode { mode: self.mode });
        }
        check_finite("tau", self.tau())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn joint_state_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(JointState, seq), 0);
        assert_eq!(offset_of!(JointState, stamp_ns), 8);
        assert_eq!(offset_of!(JointState, dof), 16);
        assert_eq!(offset_of!(JointState, status), 20);
        assert_eq!(offset_of!(JointState, q), 24);
        assert_eq!(offset_of!(JointState, qd), 88);
        assert_eq!(offset_of!(JointState, tau_applied), 152);
        assert_eq!(offset_of!(JointState, last_command_seq), 216);
        assert_eq!(size_of::<JointState>(), 224);
        assert_eq!(align_of::<JointState>(), 8);
    }

    #[test]
    fn torque_command_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(TorqueCommand, seq), 0);
        assert_eq!(offset_of!(TorqueCommand, answers_seq), 8);
        assert_eq!(offset_of!(TorqueCommand, stamp_ns), 16);
        assert_eq!(offset_of!(TorqueCommand, dof), 24);
        assert_eq!(offset_of!(TorqueCommand, mode), 28);
        assert_eq!(offset_of!(TorqueCommand, tau), 32);
        assert_eq!(offset_of!(TorqueCommand, contract_version), 96);
        assert_eq!(offset_of!(TorqueCommand, reserved), 100);
        assert_eq!(size_of::<TorqueCommand>(), 104);
        assert_eq!(align_of::<TorqueCommand>(), 8);
    }

    #[test]
    fn type_names_carry_the_contract_version() {
        let suffix = format!("::v{CONTRACT_VERSION}");
        let state = unsafe { <JointState as ZeroCopySend>::type_name() };
        let command = unsafe { <TorqueCommand as ZeroCopySend>::type_name() };
        assert_eq!(state, format!("halc::JointState{suffix}"));
        assert_eq!(command, format!("halc::TorqueCommand{suffix}"));
    }

    #[test]
    fn joint_state_from_slices_copies_and_zero_fills() {
        let s = JointState::from_slices(&[1.0, 2.0], &[3.0, 4.0], &[5.0, 6.0]).unwrap();
        assert_eq!(s.dof, 2);
        assert_eq!(s.q(), &[1.0, 2.0]);
        assert_eq!(s.qd(), &[3.0, 4.0]);
        assert_eq!(s.tau_applied(), &[5.0, 6.0]);
        assert!(s.q[2..].iter().all(|v| *v == 0.0));
        assert_eq!(s.validate(2), Ok(()));
    }

    #[test]
    fn joint_state_builders_reject_bad_dof_and_lengths() {
        assert_eq!(
            JointState::from_slices(&[], &[], &[]),
            Err(MessageError::DofOutOfRange { dof: 0 })
        );
        let nine = [0.0; 9];
        assert_eq!(
            JointState::from_slices(&nine, &nine, &nine),
            Err(MessageError::DofOutOfRange { dof: 9 })
        );
        assert_eq!(
            JointState::from_slices(&[0.0; 2], &[0.0; 3], &[0.0; 2]),
            Err(MessageError::LengthMismatch {
                field: "qd",
                len: 3,
                expected: 2
            })
        );
    }

    #[test]
    fn joint_state_validation_finds_non_finite_values_and_wrong_dof() {
        let mut s = JointState::from_slices(&[0.0; 2], &[0.0; 2], &[0.0; 2]).unwrap();
        assert_eq!(
            s.validate(3),
            Err(MessageError::WrongDof {
                got: 2,
                expected: 3
            })
        );
        s.qd[1] = f64::INFINITY;
        assert_eq!(
            s.validate(2),
            Err(MessageError::NonFinite {
                field: "qd",
                joint: 1
            })
        );
    }

    #[test]
    fn torque_command_validation_checks_version_dof_mode_and_values_in_that_order() {
        let good = TorqueCommand::enabled(&[1.0, -2.0]).unwrap();
        assert_eq!(good.validate(2), Ok(()));
        assert_eq!(good.contract_version, CONTRACT_VERSION);

        let mut c = good;
        c.contract_version = CONTRACT_VERSION + 1;
        c.tau[0] = f64::NAN;
        assert_eq!(
            c.validate(2),
            Err(MessageError::WrongVersion {
                got: CONTRACT_VERSION + 1
            })
        );

        let mut c = good;
        c.dof = 3;
        assert_eq!(
            c.validate(2),
            Err(MessageError::WrongDof {
                got: 3,
                expected: 2
            })
        );

        let mut c = good;
        c.mode = 77;
        assert_eq!(c.validate(2), Err(MessageError::UnknownMode { mode: 77 }));

        let mut c = good;
        c.tau[1] = f64::NAN;
        assert_eq!(
            c.validate(2),
            Err(MessageError::NonFinite {
                field: "tau",
                joint: 1
            })
        );
    }

    #[test]
    fn torque_command_builders_reject_nan_and_unknown_modes() {
        assert_eq!(
            TorqueCommand::enabled(&[f64::NAN]),
            Err(MessageError::NonFinite {
                field: "tau",
                joint: 0
            })
        );
        assert_eq!(
            TorqueCommand::zero(2, 9),
            Err(MessageError::UnknownMode { mode: 9 })
        );
        let off = TorqueCommand::torque_off(3).unwrap();
        assert_eq!(off.mode, mode::TORQUE_OFF);
        assert_eq!(off.tau(), &[0.0; 3]);
        assert_eq!(
            TorqueCommand::fault_reset(2).unwrap().mode,
            mode::FAULT_RESET
        );
    }

    #[test]
    fn a_corrupt_dof_never_makes_slicing_panic() {
        let mut s = JointState::zeroed(2).unwrap();
        s.dof = 1000;
        assert_eq!(s.q().len(), MAX_DOF);
        let mut c = TorqueCommand::torque_off(2).unwrap();
        c.dof = u32::MAX;
        assert_eq!(c.tau().len(), MAX_DOF);
    }

    #[test]
    fn rejection_bits_are_inside_the_rejection_mask() {
        let errors = [
            MessageError::NonFinite {
                field: "tau",
                joint: 0,
            },
            MessageError::WrongDof {
                got: 1,
                expected: 2,
            },
            MessageError::WrongVersion { got: 0 },
            MessageError::UnknownMode { mode: 5 },
        ];
        for e in errors {
            assert_ne!(e.rejection_bit() & status::REJECTED_MASK, 0, "{e}");
        }
    }
}
