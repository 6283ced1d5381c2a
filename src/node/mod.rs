//! The controller process (`halc run`, and the controller side of `halc launch`).
//!
//! - [`cycle`]: one control cycle as a pure function (shared with `halc replay`);
//! - [`daemon`]: the process around it: contract, periodic loop, recorder, safe stop.

pub mod cycle;
pub mod daemon;

pub use cycle::{ControlCycle, CycleOutput, CycleStop};
pub use daemon::{
    controller_log_path, run_controller, ControllerError, ControllerOptions, ControllerReport,
    StopCause,
};
