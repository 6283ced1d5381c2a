//! The control law: the paper's adaptive-dominant hybrid controller and its comparison variants.
//!
//! Pure functions of their inputs: no clock, no IPC, no files, no allocation in a step.

mod kind;

pub use kind::{ControllerKind, LearningFilter};
