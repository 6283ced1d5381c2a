//! The controller process (`halc run`, and the controller side of `halc launch`).
//!
//! - [`cycle`]: one control cycle as a pure function (shared with `halc replay`);
//! - [`change_inbox`]: the wait-free hand-off of prepared changes into the loop and back;
//! - [`daemon`]: the process around it: set-up, contract, recorder, safe stop;
//! - `control_loop`: the real-time loop the daemon runs, slot by slot;
//! - `change_desk`: the run's one change path (validate, prepare, hand to the loop, commit),
//!   shared by `halc ctl` and the live view's parameter panel;
//! - `ctl_server`: the `halc ctl` server thread (changes through the desk, status);
//! - `live_parameters`: the live view's parameter store (Foxglove's parameter panel);
//! - `stop`: how a run ended ([`StopCause`]) and the event that records it;
//! - [`drive_check`]: the drive's description against the config, before the first command.

mod change_desk;
pub mod change_inbox;
mod control_loop;
mod ctl_server;
pub mod cycle;
pub mod daemon;
pub mod drive_check;
mod live_parameters;
pub mod monitor;
mod stop;

pub use change_inbox::{
    change_channel, ChangeHandOffError, ChangeInbox, ChangeSender, ReturnedChange,
};
pub use cycle::{ControlCycle, CycleOutput, CycleStop, LimitBound};
pub use daemon::{
    controller_log_path, run_controller, run_controller_with_changes, ControllerError,
    ControllerOptions, ControllerReport,
};
pub use drive_check::{check_drive, Difference, DriveMismatch};
pub use monitor::{MonitorTrip, SafetyMonitors};
pub use stop::{IpcFault, StopCause};
