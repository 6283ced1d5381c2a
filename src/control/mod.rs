//! The control law: the paper's adaptive-dominant hybrid controller and its comparison variants.
//!
//! Pure functions of their inputs: no clock, no IPC, no files, no allocation in a step.
//! [`HybridLaw`] is generic over the regressor model ([`crate::model::RegressorModel`]); [`ControllerKind`]
//! selects which of its parts (`U_a`, `U_l`, `U_pd`) are active.

mod gains;
mod kind;
mod law;
mod memory;

pub use gains::{normalized_adaptation_gains, WEAK_COLUMN_FLOOR};
pub use kind::{ControllerKind, LearningFilter};
pub use law::{ControlFault, ControlOutput, HybridLaw, LawConfig, LawConfigError};
