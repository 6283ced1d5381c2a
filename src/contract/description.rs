//! The drive's description of itself: what a drive publishes once at start-up, before its first
//! state, on `halc/<robot>/drive_description`, and what the controller (and `halc conformance`)
//! read before their first command.
//!
//! [`DriveDescription`] is `#[repr(C)]` with a versioned iceoryx2 type name
//! (`halc::DriveDescription::v1`) like the two cycle messages; strings are fixed-size,
//! NUL-padded UTF-8 so the message has no pointers. [`DriveDescription::builder`] is how a drive
//! makes one (it refuses what [`DriveDescription::validate`] refuses), and `validate` is what a
//! reader calls on what it read: every error names the offending field. The layout is
//! documented field by field in `docs/contract.md`; a unit test pins the offsets.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;
use serde::Serialize;

use super::messages::{CONTRACT_VERSION, MAX_DOF};

/// Bytes of one joint name or of the drive name in a [`DriveDescription`], NUL padding
/// included.
pub const NAME_CAPACITY: usize = 32;

/// Longest joint or drive name [bytes of UTF-8]: one byte of [`NAME_CAPACITY`] stays a NUL.
pub const MAX_NAME_LEN: usize = NAME_CAPACITY - 1;

/// How a drive's time advances, announced in [`DriveDescription::clock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveClock {
    /// Exactly one period per command; the drive never advances on its own (plant-sim's
    /// default, deterministic). The controller's trajectory time counts commands.
    Lockstep,
    /// The drive ticks on its own clock once per period and applies the newest command
    /// (hardware). The controller's trajectory time counts its loop slots (wall time).
    FreeRunning,
}

impl DriveClock {
    /// The value of [`DriveDescription::clock`] for this clock.
    pub const fn code(self) -> u32 {
        match self {
            DriveClock::Lockstep => clock_code::LOCKSTEP,
            DriveClock::FreeRunning => clock_code::FREE_RUNNING,
        }
    }

    /// The clock of a [`DriveDescription::clock`] value; `None` for an unknown one.
    pub const fn from_code(code: u32) -> Option<Self> {
        match code {
            clock_code::LOCKSTEP => Some(DriveClock::Lockstep),
            clock_code::FREE_RUNNING => Some(DriveClock::FreeRunning),
            _ => None,
        }
    }

    /// `"lockstep"` or `"free-running"`.
    pub const fn as_str(self) -> &'static str {
        match self {
            DriveClock::Lockstep => "lockstep",
            DriveClock::FreeRunning => "free-running",
        }
    }
}

impl fmt::Display for DriveClock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Values of [`DriveDescription::clock`]. 0 is not a clock, so a zeroed description is invalid.
pub mod clock_code {
    /// [`super::DriveClock::Lockstep`].
    pub const LOCKSTEP: u32 = 1;
    /// [`super::DriveClock::FreeRunning`].
    pub const FREE_RUNNING: u32 = 2;
}

/// What is wrong with a name in a [`DriveDescription`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NameProblem {
    /// No bytes before the NUL padding.
    Empty,
    /// More than [`MAX_NAME_LEN`] bytes (building a description).
    TooLong {
        /// The length in bytes.
        len: usize,
    },
    /// No NUL within [`NAME_CAPACITY`] bytes (reading a description): the name is longer
    /// than [`MAX_NAME_LEN`] bytes.
    Unterminated,
    /// The bytes before the NUL padding are not UTF-8.
    NotUtf8,
    /// A NUL inside the name or a non-zero byte in the padding after it.
    BadPadding,
    /// Equal to an earlier joint's name.
    Duplicate {
        /// The earlier joint.
        of: usize,
    },
}

impl fmt::Display for NameProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NameProblem::Empty => f.write_str("is empty"),
            NameProblem::Unterminated => write!(
                f,
                "is too long: {NAME_CAPACITY} bytes without a NUL, at most {MAX_NAME_LEN} fit"
            ),
            NameProblem::TooLong { len } => {
                write!(f, "is too long: {len} bytes, at most {MAX_NAME_LEN} fit")
            }
            NameProblem::NotUtf8 => f.write_str("is not valid UTF-8"),
            NameProblem::BadPadding => {
                f.write_str("contains a NUL, or a non-zero byte after its NUL padding starts")
            }
            NameProblem::Duplicate { of } => write!(f, "repeats joint_names[{of}]"),
        }
    }
}

/// Why a [`DriveDescription`] was refused (building it, or validating one read from a drive).
/// The message starts with the field.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DescriptionError {
    /// The drive speaks another contract version.
    #[error(
        "contract_version: the drive speaks contract version {got}, this halc speaks {expected}",
        expected = CONTRACT_VERSION
    )]
    WrongVersion {
        /// The drive's version.
        got: u32,
    },
    /// `clock` is not one of [`clock_code`].
    #[error("clock: unknown clock code {code} (1 = lockstep, 2 = free-running)")]
    UnknownClock {
        /// The value found.
        code: u32,
    },
    /// `period_ns` is zero.
    #[error("period_ns: must be positive")]
    ZeroPeriod,
    /// `watchdog_ms` is zero.
    #[error("watchdog_ms: must be positive")]
    ZeroWatchdog,
    /// `dof` is zero or above [`MAX_DOF`].
    #[error("dof: {dof} is out of range 1..={max}", max = MAX_DOF)]
    DofOutOfRange {
        /// The joint count found (or joints added to a builder).
        dof: usize,
    },
    /// A joint name is unusable.
    #[error("joint_names[{joint}]: {problem}")]
    JointName {
        /// The joint.
        joint: usize,
        /// What is wrong.
        problem: NameProblem,
    },
    /// The drive name is unusable.
    #[error("drive_name: {problem}")]
    DriveName {
        /// What is wrong.
        problem: NameProblem,
    },
    /// A torque limit is not finite and positive.
    #[error("tau_limit_nm[{joint}]: must be finite and positive [Nm], got {value}")]
    TauLimit {
        /// The joint.
        joint: usize,
        /// The value found.
        value: f64,
    },
    /// An entry at or beyond `dof` (or `reserved`) is not zero.
    #[error("{field}[{index}]: entries beyond dof must be zero")]
    UnusedNotZero {
        /// `tau_limit_nm` or `joint_names`.
        field: &'static str,
        /// The entry.
        index: usize,
    },
    /// `reserved` is not zero.
    #[error("reserved: must be zero, got {value}")]
    Reserved {
        /// The value found.
        value: u32,
    },
    /// [`DriveDescriptionBuilder::joints`] got a different number of names and limits.
    #[error("tau_limit_nm: {limits} limits for {names} joint names")]
    LimitCount {
        /// Joint names given.
        names: usize,
        /// Torque limits given.
        limits: usize,
    },
}

/// The drive's description of itself, published once at start-up on
/// `halc/<robot>/drive_description` (a one-entry blackboard) before the first state.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("halc::DriveDescription::v1")]
pub struct DriveDescription {
    /// The drive's contract version; must equal [`CONTRACT_VERSION`].
    pub contract_version: u32,
    /// How the drive's time advances: a [`clock_code`] value.
    pub clock: u32,
    /// Control period [ns]: one period per command (lockstep) or per tick (free-running).
    pub period_ns: u64,
    /// No fresh command for this long while enabled trips the drive's watchdog [ms].
    pub watchdog_ms: u64,
    /// Number of joints, 1..=[`MAX_DOF`].
    pub dof: u32,
    /// Zero.
    pub reserved: u32,
    /// Torque limit per joint [Nm]: commands beyond `±limit` are clamped and flagged; finite
    /// and positive; entries `dof..` are zero.
    pub tau_limit_nm: [f64; MAX_DOF],
    /// Joint names in joint order: 1..=[`MAX_NAME_LEN`] bytes of UTF-8 each, NUL-padded to
    /// [`NAME_CAPACITY`]; entries `dof..` are all zero.
    pub joint_names: [[u8; NAME_CAPACITY]; MAX_DOF],
    /// The drive's name for messages (e.g. `sim-arm`), NUL-padded like a joint name.
    pub drive_name: [u8; NAME_CAPACITY],
}

impl fmt::Debug for DriveDescription {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DriveDescription")
            .field("contract_version", &self.contract_version)
            .field("clock", &self.clock)
            .field("period_ns", &self.period_ns)
            .field("watchdog_ms", &self.watchdog_ms)
            .field("dof", &self.dof)
            .field("tau_limit_nm", &self.tau_limit_nm())
            .field("joint_names", &self.joint_names().collect::<Vec<_>>())
            .field("drive_name", &self.drive_name())
            .finish()
    }
}

impl fmt::Display for DriveDescription {
    /// `drive 'sim-arm': lockstep, period 1000000 ns, watchdog 100 ms, 2 joints (joint1, joint2)`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let clock = self.clock().map_or("unknown clock", DriveClock::as_str);
        write!(
            f,
            "drive '{}': {clock}, period {} ns, watchdog {} ms, {} joints (",
            self.drive_name(),
            self.period_ns,
            self.watchdog_ms,
            self.dof
        )?;
        for (j, name) in self.joint_names().enumerate() {
            if j > 0 {
                f.write_str(", ")?;
            }
            f.write_str(name)?;
        }
        f.write_str(")")
    }
}

/// Copies `name` into a NUL-padded field.
fn encode_name(name: &str) -> Result<[u8; NAME_CAPACITY], NameProblem> {
    if name.is_empty() {
        return Err(NameProblem::Empty);
    }
    if name.len() > MAX_NAME_LEN {
        return Err(NameProblem::TooLong { len: name.len() });
    }
    if name.as_bytes().contains(&0) {
        return Err(NameProblem::BadPadding);
    }
    let mut field = [0u8; NAME_CAPACITY];
    field[..name.len()].copy_from_slice(name.as_bytes());
    Ok(field)
}

/// The name in a NUL-padded field, checked.
fn decode_name(field: &[u8; NAME_CAPACITY]) -> Result<&str, NameProblem> {
    let len = field
        .iter()
        .position(|b| *b == 0)
        .ok_or(NameProblem::Unterminated)?;
    if len == 0 {
        return Err(NameProblem::Empty);
    }
    if field[len..].iter().any(|b| *b != 0) {
        return Err(NameProblem::BadPadding);
    }
    core::str::from_utf8(&field[..len]).map_err(|_| NameProblem::NotUtf8)
}

/// The name in a NUL-padded field, or `""` if it is not one.
fn name_or_empty(field: &[u8; NAME_CAPACITY]) -> &str {
    decode_name(field).unwrap_or("")
}

impl DriveDescription {
    /// Starts a description of the drive `drive_name` with the given clock; add the period,
    /// the watchdog and one [`DriveDescriptionBuilder::joint`] per joint, then
    /// [`DriveDescriptionBuilder::build`].
    pub fn builder(drive_name: &str, clock: DriveClock) -> DriveDescriptionBuilder {
        let mut description = Self {
            contract_version: CONTRACT_VERSION,
            clock: clock.code(),
            period_ns: 0,
            watchdog_ms: 0,
            dof: 0,
            reserved: 0,
            tau_limit_nm: [0.0; MAX_DOF],
            joint_names: [[0; NAME_CAPACITY]; MAX_DOF],
            drive_name: [0; NAME_CAPACITY],
        };
        let mut error = None;
        match encode_name(drive_name) {
            Ok(field) => description.drive_name = field,
            Err(problem) => error = Some(DescriptionError::DriveName { problem }),
        }
        DriveDescriptionBuilder {
            description,
            joints: 0,
            error,
        }
    }

    /// Checks everything a reader relies on, in field order; the error names the field.
    pub fn validate(&self) -> Result<(), DescriptionError> {
        if self.contract_version != CONTRACT_VERSION {
            return Err(DescriptionError::WrongVersion {
                got: self.contract_version,
            });
        }
        if DriveClock::from_code(self.clock).is_none() {
            return Err(DescriptionError::UnknownClock { code: self.clock });
        }
        if self.period_ns == 0 {
            return Err(DescriptionError::ZeroPeriod);
        }
        if self.watchdog_ms == 0 {
            return Err(DescriptionError::ZeroWatchdog);
        }
        let dof = self.dof as usize;
        if dof == 0 || dof > MAX_DOF {
            return Err(DescriptionError::DofOutOfRange { dof });
        }
        if self.reserved != 0 {
            return Err(DescriptionError::Reserved {
                value: self.reserved,
            });
        }
        for (joint, value) in self.tau_limit_nm.iter().copied().enumerate() {
            if joint >= dof {
                if value.to_bits() != 0 {
                    return Err(DescriptionError::UnusedNotZero {
                        field: "tau_limit_nm",
                        index: joint,
                    });
                }
            } else if !(value.is_finite() && value > 0.0) {
                return Err(DescriptionError::TauLimit { joint, value });
            }
        }
        for joint in 0..MAX_DOF {
            let field = &self.joint_names[joint];
            if joint >= dof {
                if field.iter().any(|b| *b != 0) {
                    return Err(DescriptionError::UnusedNotZero {
                        field: "joint_names",
                        index: joint,
                    });
                }
                continue;
            }
            let name = decode_name(field)
                .map_err(|problem| DescriptionError::JointName { joint, problem })?;
            if let Some(of) = (0..joint).find(|&i| name_or_empty(&self.joint_names[i]) == name) {
                return Err(DescriptionError::JointName {
                    joint,
                    problem: NameProblem::Duplicate { of },
                });
            }
        }
        decode_name(&self.drive_name).map_err(|problem| DescriptionError::DriveName { problem })?;
        Ok(())
    }

    /// The clock; `None` for an unknown code (see [`Self::validate`]).
    pub fn clock(&self) -> Option<DriveClock> {
        DriveClock::from_code(self.clock)
    }

    /// The joint count, clamped to [`MAX_DOF`] so slicing never panics on a corrupt message.
    pub fn dof(&self) -> usize {
        (self.dof as usize).min(MAX_DOF)
    }

    /// The torque limits of the used joints [Nm].
    pub fn tau_limit_nm(&self) -> &[f64] {
        &self.tau_limit_nm[..self.dof()]
    }

    /// The name of `joint` (`""` if it is out of range or not a valid name).
    pub fn joint_name(&self, joint: usize) -> &str {
        self.joint_names
            .get(joint)
            .filter(|_| joint < self.dof())
            .map_or("", name_or_empty)
    }

    /// The names of the used joints, in joint order.
    pub fn joint_names(&self) -> impl Iterator<Item = &str> + '_ {
        (0..self.dof()).map(|j| self.joint_name(j))
    }

    /// The drive's name (`""` if it is not a valid name).
    pub fn drive_name(&self) -> &str {
        name_or_empty(&self.drive_name)
    }
}

/// Builds a [`DriveDescription`]; errors are kept until [`Self::build`].
#[derive(Debug, Clone)]
pub struct DriveDescriptionBuilder {
    description: DriveDescription,
    joints: usize,
    error: Option<DescriptionError>,
}

impl DriveDescriptionBuilder {
    /// The control period [ns].
    pub fn period_ns(mut self, period_ns: u64) -> Self {
        self.description.period_ns = period_ns;
        self
    }

    /// The command watchdog [ms].
    pub fn watchdog_ms(mut self, watchdog_ms: u64) -> Self {
        self.description.watchdog_ms = watchdog_ms;
        self
    }

    /// Adds the next joint with its name and torque limit [Nm].
    pub fn joint(mut self, name: &str, tau_limit_nm: f64) -> Self {
        let joint = self.joints;
        self.joints += 1;
        if self.error.is_some() {
            return self;
        }
        if joint >= MAX_DOF {
            self.error = Some(DescriptionError::DofOutOfRange { dof: self.joints });
            return self;
        }
        match encode_name(name) {
            Ok(field) => self.description.joint_names[joint] = field,
            Err(problem) => {
                self.error = Some(DescriptionError::JointName { joint, problem });
                return self;
            }
        }
        self.description.tau_limit_nm[joint] = tau_limit_nm;
        self.description.dof = self.joints as u32;
        self
    }

    /// Adds one joint per entry of `names` with the matching entry of `tau_limit_nm` [Nm].
    pub fn joints<S: AsRef<str>>(mut self, names: &[S], tau_limit_nm: &[f64]) -> Self {
        if names.len() != tau_limit_nm.len() && self.error.is_none() {
            self.error = Some(DescriptionError::LimitCount {
                names: names.len(),
                limits: tau_limit_nm.len(),
            });
            return self;
        }
        for (name, limit) in names.iter().zip(tau_limit_nm) {
            self = self.joint(name.as_ref(), *limit);
        }
        self
    }

    /// The description, validated.
    pub fn build(self) -> Result<DriveDescription, DescriptionError> {
        if let Some(error) = self.error {
            return Err(error);
        }
        self.description.validate()?;
        Ok(self.description)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    fn two_joints() -> DriveDescription {
        DriveDescription::builder("sim-arm", DriveClock::Lockstep)
            .period_ns(1_000_000)
            .watchdog_ms(100)
            .joint("joint1", 50.0)
            .joint("joint2", 40.0)
            .build()
            .unwrap()
    }

    #[test]
    fn the_layout_matches_the_documented_offsets() {
        assert_eq!(offset_of!(DriveDescription, contract_version), 0);
        assert_eq!(offset_of!(DriveDescription, clock), 4);
        assert_eq!(offset_of!(DriveDescription, period_ns), 8);
        assert_eq!(offset_of!(DriveDescription, watchdog_ms), 16);
        assert_eq!(offset_of!(DriveDescription, dof), 24);
        assert_eq!(offset_of!(DriveDescription, reserved), 28);
        assert_eq!(offset_of!(DriveDescription, tau_limit_nm), 32);
        assert_eq!(offset_of!(DriveDescription, joint_names), 96);
        assert_eq!(offset_of!(DriveDescription, drive_name), 352);
        assert_eq!(size_of::<DriveDescription>(), 384);
        assert_eq!(align_of::<DriveDescription>(), 8);
    }

    #[test]
    fn the_type_name_carries_the_contract_version() {
        // SAFETY: reading the type name has no preconditions.
        let name = unsafe { <DriveDescription as ZeroCopySend>::type_name() };
        assert_eq!(name, format!("halc::DriveDescription::v{CONTRACT_VERSION}"));
    }

    #[test]
    fn a_built_description_reads_back_field_by_field() {
        let d = two_joints();
        assert_eq!(d.validate(), Ok(()));
        assert_eq!(d.clock(), Some(DriveClock::Lockstep));
        assert_eq!(d.dof(), 2);
        assert_eq!(d.tau_limit_nm(), &[50.0, 40.0]);
        assert_eq!(d.joint_names().collect::<Vec<_>>(), ["joint1", "joint2"]);
        assert_eq!(d.joint_name(5), "");
        assert_eq!(d.drive_name(), "sim-arm");
        assert!(d.tau_limit_nm[2..].iter().all(|l| *l == 0.0));
        assert_eq!(
            d.to_string(),
            "drive 'sim-arm': lockstep, period 1000000 ns, watchdog 100 ms, 2 joints (joint1, joint2)"
        );
    }

    #[test]
    fn the_builder_refuses_what_validate_refuses_naming_the_field() {
        let base = || {
            DriveDescription::builder("d", DriveClock::FreeRunning)
                .period_ns(1_000_000)
                .watchdog_ms(20)
        };
        let err = |b: DriveDescriptionBuilder| b.build().unwrap_err().to_string();
        assert_eq!(err(base()), "dof: 0 is out of range 1..=8");
        let mut nine = base();
        for j in 0..9 {
            nine = nine.joint(&format!("j{j}"), 1.0);
        }
        assert_eq!(err(nine), "dof: 9 is out of range 1..=8");
        assert_eq!(
            err(base().joint(&"x".repeat(32), 1.0)),
            "joint_names[0]: is too long: 32 bytes, at most 31 fit"
        );
        assert_eq!(err(base().joint("", 1.0)), "joint_names[0]: is empty");
        assert_eq!(
            err(base().joint("a", 1.0).joint("a", 1.0)),
            "joint_names[1]: repeats joint_names[0]"
        );
        assert_eq!(
            err(base().joint("a", f64::INFINITY)),
            "tau_limit_nm[0]: must be finite and positive [Nm], got inf"
        );
        assert_eq!(
            err(base().period_ns(0).joint("a", 1.0)),
            "period_ns: must be positive"
        );
        assert_eq!(
            err(base().watchdog_ms(0).joint("a", 1.0)),
            "watchdog_ms: must be positive"
        );
        assert_eq!(
            err(DriveDescription::builder("", DriveClock::Lockstep)),
            "drive_name: is empty"
        );
        assert_eq!(
            err(base().joints(&["a", "b"], &[1.0])),
            "tau_limit_nm: 1 limits for 2 joint names"
        );
        assert_eq!(
            base()
                .joints(&["a", "b"], &[1.0, 2.0])
                .build()
                .unwrap()
                .dof(),
            2
        );
    }

    #[test]
    fn validate_refuses_bad_bytes_from_a_drive_naming_the_field() {
        let check = |edit: &dyn Fn(&mut DriveDescription)| {
            let mut d = two_joints();
            edit(&mut d);
            d.validate().unwrap_err().to_string()
        };
        assert_eq!(
            check(&|d| d.contract_version = 2),
            "contract_version: the drive speaks contract version 2, this halc speaks 1"
        );
        assert_eq!(
            check(&|d| d.clock = 0),
            "clock: unknown clock code 0 (1 = lockstep, 2 = free-running)"
        );
        assert_eq!(check(&|d| d.dof = 0), "dof: 0 is out of range 1..=8");
        assert_eq!(check(&|d| d.dof = 9), "dof: 9 is out of range 1..=8");
        assert_eq!(
            check(&|d| d.joint_names[1][..3].copy_from_slice(&[0xff, 0xfe, b'x'])),
            "joint_names[1]: is not valid UTF-8"
        );
        assert_eq!(
            check(&|d| d.joint_names[0] = [b'x'; NAME_CAPACITY]),
            "joint_names[0]: is too long: 32 bytes without a NUL, at most 31 fit"
        );
        assert_eq!(
            check(&|d| d.joint_names[0][10] = b'x'),
            "joint_names[0]: contains a NUL, or a non-zero byte after its NUL padding starts"
        );
        assert_eq!(
            check(&|d| d.joint_names[2][0] = b'x'),
            "joint_names[2]: entries beyond dof must be zero"
        );
        assert_eq!(
            check(&|d| d.tau_limit_nm[1] = f64::NAN),
            "tau_limit_nm[1]: must be finite and positive [Nm], got NaN"
        );
        assert_eq!(check(&|d| d.reserved = 7), "reserved: must be zero, got 7");
        let zeroed = DriveDescription {
            contract_version: 0,
            ..two_joints()
        };
        assert!(matches!(
            zeroed.validate(),
            Err(DescriptionError::WrongVersion { got: 0 })
        ));
    }

    #[test]
    fn a_corrupt_dof_never_makes_the_accessors_panic() {
        let mut d = two_joints();
        d.dof = u32::MAX;
        assert_eq!(d.tau_limit_nm().len(), MAX_DOF);
        assert_eq!(d.joint_names().count(), MAX_DOF);
        d.joint_names[0] = [0xff; NAME_CAPACITY];
        assert_eq!(d.joint_name(0), "");
    }
}
