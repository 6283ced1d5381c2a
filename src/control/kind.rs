//! Which controller runs, and how the learning memory is filtered.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The controller variant: the paper's hybrid law and the three comparison laws built from its parts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// `U = U_pd` only.
    Pd,
    /// `U = U_a + U_pd` (Slotine-Li style adaptive control).
    Adaptive,
    /// `U = U_l + U_pd` (repetitive learning with forgetting factor).
    Learning,
    /// `U = U_a + U_l + U_pd`, the paper's adaptive-dominant hybrid.
    Hybrid,
}

impl ControllerKind {
    /// All variants, in the order reports list them.
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Pd,
        ControllerKind::Adaptive,
        ControllerKind::Learning,
        ControllerKind::Hybrid,
    ];

    /// The name used in config files, on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Pd => "pd",
            ControllerKind::Adaptive => "adaptive",
            ControllerKind::Learning => "learning",
            ControllerKind::Hybrid => "hybrid",
        }
    }

    /// Whether the model-based adaptive term `U_a` (and the adaptation law) is active.
    pub fn uses_adaptation(self) -> bool {
        matches!(self, ControllerKind::Adaptive | ControllerKind::Hybrid)
    }

    /// Whether the repetitive learning term `U_l` (and its memory) is active.
    pub fn uses_learning(self) -> bool {
        matches!(self, ControllerKind::Learning | ControllerKind::Hybrid)
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ControllerKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| {
                format!("unknown controller `{s}` (expected pd, adaptive, learning or hybrid)")
            })
    }
}

/// The filter `Q` applied to the learning memory before it is used as `U_l`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearningFilter {
    /// `Q` is the identity: exactly the paper's law (12). Unstable at 1 kHz on the paper's arm.
    None,
    /// Zero-phase low-pass `[1/4, 1/2, 1/4]` over the previous period's memory (the default).
    #[serde(rename = "zero-phase-3")]
    ZeroPhase3,
}

impl LearningFilter {
    /// The name used in config files and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            LearningFilter::None => "none",
            LearningFilter::ZeroPhase3 => "zero-phase-3",
        }
    }
}

impl fmt::Display for LearningFilter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}
