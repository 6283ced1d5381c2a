//! Online changes: parameters of a running controller changed by config key, validated like the
//! config, prepared off the loop thread and applied by the cycle at a cycle boundary.
//!
//! The path of a change: a [`ChangeRequest`] (from `halc ctl set`, a `halc sim --changes`
//! schedule, the live view, or a log's records for `halc replay`) goes to a [`ChangeBuilder`],
//! which refuses it whole ([`ChangeError`], naming the key and the reason) or builds a
//! [`PreparedChange`] with every buffer allocated. The loop applies it at the start of a cycle
//! ([`crate::node::ControlCycle::apply_change`]): swaps only, no allocation, so no cycle sees half
//! a change; afterwards it holds the old values, which are dropped off the loop thread, and its
//! [`ChangeAck`] tells the builder where it landed ([`ChangeBuilder::commit`]).
//!
//! What can change: the law's gains and limits (`controller.alpha`, `k`, `k_l`, `k_a`, `beta`,
//! `torque_limit_nm`, `error_limit_rad`), the state limits and safety monitors (`safety.*` but
//! the start-up keys), and a joint's trajectory (`trajectory.joint[J].segment`, the new
//! segments, the first at 0 s, taking effect at a stated time or the joint's next period
//! boundary, see [`crate::trajectory::SwitchTime`]). The rest is fixed for a run and refused,
//! naming why.

mod prepare;
mod record;
mod request;
mod schedule;

pub use prepare::{
    AppliedAt, AppliedChange, ChangeAck, ChangeBuilder, ChangeEntry, ChangeError,
    ChangeReplayError, PreparedChange, CHANGE_ORIGIN, NO_SWITCH, SWITCH_MARGIN_S,
};
pub use record::ChangeRecordError;
pub use request::{
    current_values, parse_assignment, parse_value, ChangeEdit, ChangeParseError, ChangeRequest,
    ChangeSource, CHANGEABLE_KEYS, RUNTIME_KEYS,
};
pub use schedule::{ChangeSchedule, ScheduleError, ScheduledChange};

#[cfg(test)]
mod tests;
