//! [`FaultKind`]: how a controller run stopped on a fault, the one name used in the summary's
//! `fault.kind`, the `--json` `stop.fault` and the docs (`docs/fault-model.md`).

use serde::{Deserialize, Serialize};

/// The kind of fault that stopped a run (`halc sim`, `halc run`, `halc launch`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// `|q - q_d|` of a joint exceeded `error_limit_rad` (the control law).
    TrackingError,
    /// An input or computed quantity of the law was NaN or infinite.
    NonFinite,
    /// A trajectory period was not positive and finite (the law).
    InvalidPeriod,
    /// A period needed more learning memory than was preallocated (the law).
    MemoryCapacity,
    /// The drive reported a latched fault bit.
    DriveFault,
    /// A joint state with a wrong dof or a non-finite value.
    InvalidState,
    /// A joint position or velocity beyond the safety limits.
    StateOutOfRange,
    /// The arm was away from the trajectory's start and the config said to refuse.
    NotAtStart,
    /// Too many consecutive deadline misses.
    DeadlineMisses,
    /// No fresh joint state for `state_timeout_cycles`.
    StateTimeout,
    /// Publishing or waiting failed in the IPC layer.
    Ipc,
    /// The commanded torque changed faster than `safety.torque_rate_limit_nm_s`.
    TorqueRate,
    /// A joint's command stayed clamped at its torque limit beyond `safety.saturation_limit_s`.
    SustainedSaturation,
    /// `|theta_hat|` passed `safety.theta_norm_limit`.
    ParameterNorm,
    /// The log's writer thread stopped (an I/O error, a panic): the run would go on unrecorded.
    Recording,
}

impl FaultKind {
    /// Every kind.
    pub const ALL: [FaultKind; 15] = [
        FaultKind::TrackingError,
        FaultKind::NonFinite,
        FaultKind::InvalidPeriod,
        FaultKind::MemoryCapacity,
        FaultKind::DriveFault,
        FaultKind::InvalidState,
        FaultKind::StateOutOfRange,
        FaultKind::NotAtStart,
        FaultKind::DeadlineMisses,
        FaultKind::StateTimeout,
        FaultKind::Ipc,
        FaultKind::TorqueRate,
        FaultKind::SustainedSaturation,
        FaultKind::ParameterNorm,
        FaultKind::Recording,
    ];

    /// The machine-readable name, e.g. `"tracking_error"` (as serialised).
    pub const fn as_str(self) -> &'static str {
        match self {
            FaultKind::TrackingError => "tracking_error",
            FaultKind::NonFinite => "non_finite",
            FaultKind::InvalidPeriod => "invalid_period",
            FaultKind::MemoryCapacity => "memory_capacity",
            FaultKind::DriveFault => "drive_fault",
            FaultKind::InvalidState => "invalid_state",
            FaultKind::StateOutOfRange => "state_out_of_range",
            FaultKind::NotAtStart => "not_at_start",
            FaultKind::DeadlineMisses => "deadline_misses",
            FaultKind::StateTimeout => "state_timeout",
            FaultKind::Ipc => "ipc",
            FaultKind::TorqueRate => "torque_rate",
            FaultKind::SustainedSaturation => "sustained_saturation",
            FaultKind::ParameterNorm => "parameter_norm",
            FaultKind::Recording => "recording",
        }
    }
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_kinds_serialise_as_their_names() {
        for kind in FaultKind::ALL {
            let json = serde_json::to_string(&kind).unwrap();
            assert_eq!(json, format!("\"{}\"", kind.as_str()));
            assert_eq!(serde_json::from_str::<FaultKind>(&json).unwrap(), kind);
        }
    }
}
