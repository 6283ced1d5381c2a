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

/// The status word of a [`JointState`]: status and fault bits.
///
/// Bits in [`StatusWord::FAULT_MASK`] latch: they stay set in every published state until the
/// controller sends [`CommandMode::FaultReset`] (and then [`CommandMode::Enabled`] to resume).
#[repr(C)] // one u32: the layout of a u32 (`#[derive(ZeroCopySend)]` requires repr(C))
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash, ZeroCopySend)]
#[type_name("halc::StatusWord::v1")]
pub struct StatusWord(u32);

impl StatusWord {
    /// No bit set.
    pub const EMPTY: Self = Self(0);
    /// The command watchdog tripped: no fresh command within `watchdog_ms`. Latched.
    pub const WATCHDOG_TRIPPED: Self = Self(1 << 0);
    /// A command was rejected (see the `REJECTED_*` detail bits). Latched.
    pub const COMMAND_REJECTED: Self = Self(1 << 1);
    /// The last applied command had at least one torque beyond the drive's limit; it was clamped.
    pub const TORQUE_CLAMPED: Self = Self(1 << 2);
    /// The drive applied zero torque in the last period (disabled, faulted or torque-off mode).
    pub const TORQUE_OFF: Self = Self(1 << 3);
    /// The drive is not enabled: before the first `ENABLED` command, after `TORQUE_OFF`, after a
    /// fault reset, or while faulted.
    pub const DISABLED: Self = Self(1 << 4);
    /// The drive itself reports a fault (hardware, encoder, over-temperature, ...). Latched.
    pub const DRIVE_FAULT: Self = Self(1 << 5);
    /// Free-running only: no fresh command arrived for the last period; the previous torque was
    /// held (zero-order hold).
    pub const STALE_COMMAND: Self = Self(1 << 6);
    /// Start-up handshake: the drive has not received any command yet and republishes this state.
    pub const AWAITING_FIRST_COMMAND: Self = Self(1 << 7);
    /// The drive is shutting down; this is its last state.
    pub const STOPPING: Self = Self(1 << 8);
    /// Rejection detail: a torque was NaN or infinite.
    pub const REJECTED_NON_FINITE: Self = Self(1 << 9);
    /// Rejection detail: the command's `dof` differs from the drive's.
    pub const REJECTED_DOF: Self = Self(1 << 10);
    /// Rejection detail: the command's `contract_version` differs from [`CONTRACT_VERSION`].
    pub const REJECTED_VERSION: Self = Self(1 << 11);
    /// Rejection detail: unknown `mode` value.
    pub const REJECTED_MODE: Self = Self(1 << 12);
    /// All latched fault bits: the controller must stop when any of them is set.
    pub const FAULT_MASK: Self =
        Self(Self::WATCHDOG_TRIPPED.0 | Self::COMMAND_REJECTED.0 | Self::DRIVE_FAULT.0);
    /// All rejection detail bits.
    pub const REJECTED_MASK: Self = Self(
        Self::REJECTED_NON_FINITE.0
            | Self::REJECTED_DOF.0
            | Self::REJECTED_VERSION.0
            | Self::REJECTED_MODE.0,
    );
    /// Every named bit with its name, in bit order.
    pub const ALL: [(Self, &'static str); 13] = [
        (Self::WATCHDOG_TRIPPED, "WATCHDOG_TRIPPED"),
        (Self::COMMAND_REJECTED, "COMMAND_REJECTED"),
        (Self::TORQUE_CLAMPED, "TORQUE_CLAMPED"),
        (Self::TORQUE_OFF, "TORQUE_OFF"),
        (Self::DISABLED, "DISABLED"),
        (Self::DRIVE_FAULT, "DRIVE_FAULT"),
        (Self::STALE_COMMAND, "STALE_COMMAND"),
        (Self::AWAITING_FIRST_COMMAND, "AWAITING_FIRST_COMMAND"),
        (Self::STOPPING, "STOPPING"),
        (Self::REJECTED_NON_FINITE, "REJECTED_NON_FINITE"),
        (Self::REJECTED_DOF, "REJECTED_DOF"),
        (Self::REJECTED_VERSION, "REJECTED_VERSION"),
        (Self::REJECTED_MODE, "REJECTED_MODE"),
    ];

    /// The word with these bits (unknown bits are kept).
    pub const fn from_bits(bits: u32) -> Self {
        Self(bits)
    }

    /// The raw bits, as on the wire.
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// Mutable raw bits (the log schema visitor).
    pub(crate) fn bits_mut(&mut self) -> &mut u32 {
        &mut self.0
    }

    /// Both words' bits.
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }

    /// True when every bit of `other` is set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// True when any bit of `other` is set.
    pub const fn intersects(self, other: Self) -> bool {
        self.0 & other.0 != 0
    }

    /// True when no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The latched fault bits that are set.
    pub const fn faults(self) -> Self {
        Self(self.0 & Self::FAULT_MASK.0)
    }

    /// The rejection detail bits that are set.
    pub const fn rejections(self) -> Self {
        Self(self.0 & Self::REJECTED_MASK.0)
    }

    /// The names of the set bits, e.g. `"WATCHDOG_TRIPPED|TORQUE_OFF"` (`"none"` for no bit).
    /// Allocates: for messages only, never in the loop.
    pub fn names(self) -> String {
        self.to_string()
    }
}

impl core::fmt::Display for StatusWord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let mut first = true;
        let mut sep = |f: &mut core::fmt::Formatter<'_>| {
            let s = if first { "" } else { "|" };
            first = false;
            f.write_str(s)
        };
        for (bit, name) in Self::ALL {
            if self.intersects(bit) {
                sep(f)?;
                f.write_str(name)?;
            }
        }
        let unknown = Self::ALL
            .iter()
            .fold(self.0, |rest, (bit, _)| rest & !bit.0);
        if unknown != 0 {
            sep(f)?;
            write!(f, "unknown {unknown:#x}")?;
        }
        if self.0 == 0 {
            f.write_str("none")?;
        }
        Ok(())
    }
}

impl core::fmt::Debug for StatusWord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "StatusWord({:#06x}: {self})", self.0)
    }
}

impl core::fmt::LowerHex for StatusWord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::LowerHex::fmt(&self.0, f)
    }
}

impl core::ops::BitOr for StatusWord {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.union(rhs)
    }
}

impl core::ops::BitOrAssign for StatusWord {
    fn bitor_assign(&mut self, rhs: Self) {
        self.0 |= rhs.0;
    }
}

impl core::ops::BitAnd for StatusWord {
    type Output = Self;
    fn bitand(self, rhs: Self) -> Self {
        Self(self.0 & rhs.0)
    }
}

impl core::ops::Not for StatusWord {
    type Output = Self;
    fn not(self) -> Self {
        Self(!self.0)
    }
}

/// The mode of a [`TorqueCommand`] (its `mode` field on the wire).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum CommandMode {
    /// Apply zero torque and disable the drive. Zero so that a zeroed command is safe.
    TorqueOff = 0,
    /// Enable the drive (if not faulted) and apply `tau` for one period.
    Enabled = 1,
    /// Clear latched faults; the drive stays disabled (zero torque) until the next `Enabled`.
    FaultReset = 2,
}

impl CommandMode {
    /// Every mode, in code order.
    pub const ALL: [CommandMode; 3] = [
        CommandMode::TorqueOff,
        CommandMode::Enabled,
        CommandMode::FaultReset,
    ];

    /// The value on the wire.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The mode of wire value `code` (`None` for an unknown value).
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(CommandMode::TorqueOff),
            1 => Some(CommandMode::Enabled),
            2 => Some(CommandMode::FaultReset),
            _ => None,
        }
    }

    /// The name used in docs, e.g. `"ENABLED"`.
    pub const fn name(self) -> &'static str {
        match self {
            CommandMode::TorqueOff => "TORQUE_OFF",
            CommandMode::Enabled => "ENABLED",
            CommandMode::FaultReset => "FAULT_RESET",
        }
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
    /// The command mode is not a [`CommandMode`].
    #[error("unknown command mode {mode}")]
    UnknownMode {
        /// The mode value in the command.
        mode: u32,
    },
}

impl MessageError {
    /// The `StatusWord::REJECTED_*` detail bit a drive reports for this error.
    pub const fn rejection_bit(&self) -> StatusWord {
        match self {
            MessageError::NonFinite { .. } => StatusWord::REJECTED_NON_FINITE,
            MessageError::WrongVersion { .. } => StatusWord::REJECTED_VERSION,
            MessageError::UnknownMode { .. } => StatusWord::REJECTED_MODE,
            MessageError::DofOutOfRange { .. }
            | MessageError::LengthMismatch { .. }
            | MessageError::WrongDof { .. } => StatusWord::REJECTED_DOF,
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
    /// Status and fault bits.
    pub status: StatusWord,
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
            status: StatusWord::EMPTY,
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

    /// True when any latched fault bit ([`StatusWord::FAULT_MASK`]) is set.
    pub fn has_fault(&self) -> bool {
        self.status.intersects(StatusWord::FAULT_MASK)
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
    /// A [`CommandMode`] code (kept raw: a drive must see and reject unknown values).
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
    pub fn zero(dof: usize, mode: CommandMode) -> Result<Self, MessageError> {
        check_dof(dof)?;
        Ok(Self {
            seq: 0,
            answers_seq: 0,
            stamp_ns: 0,
            dof: dof as u32,
            mode: mode.code(),
            tau: [0.0; MAX_DOF],
            contract_version: CONTRACT_VERSION,
            reserved: 0,
        })
    }

    /// An [`CommandMode::Enabled`] command applying `tau` [Nm]; rejects non-finite torques.
    pub fn enabled(tau: &[f64]) -> Result<Self, MessageError> {
        let mut cmd = Self::zero(tau.len(), CommandMode::Enabled)?;
        check_finite("tau", tau)?;
        copy_in(&mut cmd.tau, tau);
        Ok(cmd)
    }

    /// A [`CommandMode::TorqueOff`] command for `dof` joints.
    pub fn torque_off(dof: usize) -> Result<Self, MessageError> {
        Self::zero(dof, CommandMode::TorqueOff)
    }

    /// A [`CommandMode::FaultReset`] command for `dof` joints.
    pub fn fault_reset(dof: usize) -> Result<Self, MessageError> {
        Self::zero(dof, CommandMode::FaultReset)
    }

    /// The used joint count, clamped to [`MAX_DOF`] so slicing never panics on a corrupt message.
    pub fn dof(&self) -> usize {
        (self.dof as usize).min(MAX_DOF)
    }

    /// The command's mode (`None` for an unknown value).
    pub fn mode(&self) -> Option<CommandMode> {
        CommandMode::from_code(self.mode)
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
        if self.mode().is_none() {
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
        assert_eq!((size_of::<StatusWord>(), align_of::<StatusWord>()), (4, 4));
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
    fn torque_command_builders_reject_nan_and_modes_round_trip() {
        assert_eq!(
            TorqueCommand::enabled(&[f64::NAN]),
            Err(MessageError::NonFinite {
                field: "tau",
                joint: 0
            })
        );
        for mode in CommandMode::ALL {
            assert_eq!(CommandMode::from_code(mode.code()), Some(mode));
        }
        assert_eq!(CommandMode::from_code(3), None);
        let off = TorqueCommand::torque_off(3).unwrap();
        assert_eq!((off.mode, off.mode()), (0, Some(CommandMode::TorqueOff)));
        assert_eq!(off.tau(), &[0.0; 3]);
        assert_eq!(
            TorqueCommand::fault_reset(2).unwrap().mode(),
            Some(CommandMode::FaultReset)
        );
    }

    #[test]
    fn status_words_name_their_bits() {
        let s = StatusWord::WATCHDOG_TRIPPED | StatusWord::TORQUE_OFF;
        assert_eq!(s.names(), "WATCHDOG_TRIPPED|TORQUE_OFF");
        assert_eq!(StatusWord::EMPTY.names(), "none");
        assert_eq!(
            StatusWord::from_bits(1 << 20 | 1).names(),
            "WATCHDOG_TRIPPED|unknown 0x100000"
        );
        assert!(s.contains(StatusWord::TORQUE_OFF) && !s.contains(StatusWord::FAULT_MASK));
        assert_eq!(s.faults(), StatusWord::WATCHDOG_TRIPPED);
        assert!(s.rejections().is_empty());
        assert_eq!(format!("{s:#06x}"), "0x0009");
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
            assert!(
                e.rejection_bit().intersects(StatusWord::REJECTED_MASK),
                "{e}"
            );
        }
    }
}
