//! The fixed-size, `Copy`, heap-free records the real-time threads hand to the recorder: one
//! [`ControllerCycleRecord`] per controller cycle, one [`PlantCycleRecord`] per plant step and an
//! [`EventRecord`] for rare events (faults, watchdog trips). Arrays have room for
//! [`MAX_DOF`] joints and [`MAX_PARAMS`] parameters; the `dof` / `n_params` fields say how many
//! entries are used. Entries beyond them are not recorded.

use crate::rt::CycleTiming;

/// Joint capacity of every record (the same as `contract::MAX_DOF`).
pub const MAX_DOF: usize = 8;
/// Parameter capacity of `theta_hat` in [`ControllerCycleRecord`].
pub const MAX_PARAMS: usize = 16;
/// Capacity of the text of an [`EventRecord`] [bytes of UTF-8].
pub const EVENT_TEXT_CAPACITY: usize = 96;

/// Bits of [`ControllerCycleRecord::flags`].
pub mod cycle_flags {
    /// The loop woke after the cycle's deadline (`loop.deadline_us` after its slot start), so
    /// the command could not be on time whatever the compute time.
    pub const LATE: u32 = 1 << 0;
    /// The command was published after the cycle's deadline.
    pub const DEADLINE_MISS: u32 = 1 << 1;
    /// No fresh joint state arrived for this cycle: nothing was computed or sent (the drive
    /// holds the last torque); the record repeats the last state received.
    pub const STALE: u32 = 1 << 2;
    /// At least one joint torque was clamped to its limit.
    pub const SATURATED: u32 = 1 << 3;
    /// One or more slots were skipped before this cycle (see `skipped_before`).
    pub const SKIPPED: u32 = 1 << 4;
    /// The controller is in a fault / safe-stop state; the command is torque-off.
    pub const FAULT: u32 = 1 << 5;
    /// The controller is moving to the trajectory start (learning and adaptation not running).
    pub const APPROACH: u32 = 1 << 6;
    /// This is the last cycle of the run (the final command was sent).
    pub const LAST: u32 = 1 << 7;
}

/// Values of [`PlantCycleRecord::clock_mode`].
pub mod clock_mode {
    /// The plant steps once per received command.
    pub const LOCKSTEP: u8 = 0;
    /// The plant steps on its own periodic clock.
    pub const REALTIME: u8 = 1;
}

/// Values of [`EventRecord::severity`].
pub mod severity {
    /// Informational (start, stop, reset).
    pub const INFO: u8 = 0;
    /// Something unusual that did not stop the run.
    pub const WARNING: u8 = 1;
    /// A fault: the process went to a safe state.
    pub const FAULT: u8 = 2;
}

/// Well-known values of [`EventRecord::code`]. Owners of other modules may add codes here.
pub mod event_code {
    /// Anything without a more specific code.
    pub const OTHER: u32 = 0;
    /// The plant's command watchdog tripped (no fresh command for `watchdog_ms`).
    pub const WATCHDOG_TRIP: u32 = 1;
    /// A command was rejected (non-finite, wrong dof, wrong contract version).
    pub const COMMAND_REJECTED: u32 = 2;
    /// A torque was clamped to its configured limit.
    pub const TORQUE_CLAMPED: u32 = 3;
    /// The controller received no state for `state_timeout` cycles.
    pub const STATE_TIMEOUT: u32 = 4;
    /// The peer process was detected dead.
    pub const PEER_DEAD: u32 = 5;
    /// The plant reported a fault bit.
    pub const PLANT_FAULT: u32 = 6;
    /// A state was non-finite or out of the configured range.
    pub const STATE_OUT_OF_RANGE: u32 = 7;
    /// The control law reported a fault.
    pub const CONTROL_FAULT: u32 = 8;
    /// An orderly stop was requested (SIGINT / SIGTERM / end of run).
    pub const STOP_REQUESTED: u32 = 9;
    /// A fault was reset / the drive was re-enabled.
    pub const FAULT_RESET: u32 = 10;
}

/// Everything the controller saw, computed and sent in one cycle `k`.
///
/// Times are `CLOCK_MONOTONIC` nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerCycleRecord {
    /// Cycle index `k` (trajectory time is `k * dt`).
    pub cycle: u64,
    /// Number of joints used in the arrays (1..=[`MAX_DOF`]).
    pub dof: u8,
    /// Number of parameters used in `theta_hat` (0..=[`MAX_PARAMS`]).
    pub n_params: u8,

    // The joint state as received.
    /// Sequence number of the joint state used.
    pub state_seq: u64,
    /// The plant's stamp of that joint state [ns].
    pub state_stamp_ns: u64,
    /// Joint positions [rad].
    pub q: [f64; MAX_DOF],
    /// Joint velocities [rad/s].
    pub qd: [f64; MAX_DOF],
    /// Status bits of the joint state as received.
    pub state_status: u32,

    // The torque command as sent.
    /// Sequence number of the command.
    pub command_seq: u64,
    /// Sequence number of the joint state this command answers.
    pub answers_seq: u64,
    /// Stamp of the command [ns].
    pub command_stamp_ns: u64,
    /// Commanded torque `U = U_a + U_l + U_pd` after limits [Nm].
    pub tau: [f64; MAX_DOF],
    /// Command mode code (contract-defined, e.g. torque / torque-off).
    pub mode: u8,
    /// Adaptive part `U_a` [Nm].
    pub u_a: [f64; MAX_DOF],
    /// Learning part `U_l` [Nm].
    pub u_l: [f64; MAX_DOF],
    /// PD part `U_pd` [Nm].
    pub u_pd: [f64; MAX_DOF],
    /// Bit `i` set: joint `i` torque was clamped.
    pub saturated_mask: u32,

    // Controller state.
    /// Desired positions `q_d(k dt)` [rad].
    pub q_d: [f64; MAX_DOF],
    /// Desired velocities [rad/s].
    pub qd_d: [f64; MAX_DOF],
    /// Desired accelerations [rad/s^2].
    pub qdd_d: [f64; MAX_DOF],
    /// Tracking error `q - q_d` [rad] (the law's `ControlOutput::error`).
    pub error: [f64; MAX_DOF],
    /// Sliding variable `s` [rad/s].
    pub s: [f64; MAX_DOF],
    /// Parameter estimate `theta_hat` (model units).
    pub theta_hat: [f64; MAX_PARAMS],

    // Loop timing.
    /// Start of the cycle's slot (absolute deadline grid) [ns].
    pub slot_start_ns: u64,
    /// When the loop actually woke [ns].
    pub wake_ns: u64,
    /// When the command was published [ns].
    pub publish_ns: u64,
    /// `wake_ns - slot_start_ns` [ns] (signed so fake clocks can record early wake-ups).
    pub lateness_ns: i64,
    /// Time spent computing the step [ns].
    pub compute_ns: u64,
    /// [`cycle_flags`] bits.
    pub flags: u32,
    /// Slots skipped immediately before this cycle.
    pub skipped_before: u32,
}

impl ControllerCycleRecord {
    /// An all-zero record for `dof` joints and `n_params` parameters (values beyond the
    /// capacities are clamped to them).
    pub const fn zeroed(dof: usize, n_params: usize) -> Self {
        let dof = if dof > MAX_DOF { MAX_DOF } else { dof };
        let n_params = if n_params > MAX_PARAMS {
            MAX_PARAMS
        } else {
            n_params
        };
        let z = [0.0; MAX_DOF];
        Self {
            cycle: 0,
            dof: dof as u8,
            n_params: n_params as u8,
            state_seq: 0,
            state_stamp_ns: 0,
            q: z,
            qd: z,
            state_status: 0,
            command_seq: 0,
            answers_seq: 0,
            command_stamp_ns: 0,
            tau: z,
            mode: 0,
            u_a: z,
            u_l: z,
            u_pd: z,
            saturated_mask: 0,
            q_d: z,
            qd_d: z,
            qdd_d: z,
            error: z,
            s: z,
            theta_hat: [0.0; MAX_PARAMS],
            slot_start_ns: 0,
            wake_ns: 0,
            publish_ns: 0,
            lateness_ns: 0,
            compute_ns: 0,
            flags: 0,
            skipped_before: 0,
        }
    }

    /// Stamps the loop timing of the cycle `t` (its time fields and the `DEADLINE_MISS`,
    /// `LATE` (lateness beyond `deadline_ns`), `STALE` and `SKIPPED` flags); `published` says
    /// whether the cycle sent a command.
    pub fn set_timing(&mut self, t: &CycleTiming, published: bool, deadline_ns: u64) {
        self.slot_start_ns = t.slot_start_ns;
        self.wake_ns = t.wake_ns;
        self.publish_ns = t.publish_ns;
        self.lateness_ns = t.lateness_ns as i64;
        self.compute_ns = t.compute_ns;
        self.skipped_before = t.skipped_before.min(u64::from(u32::MAX)) as u32;
        if !t.deadline_met {
            self.flags |= cycle_flags::DEADLINE_MISS;
        }
        if t.lateness_ns > deadline_ns {
            self.flags |= cycle_flags::LATE;
        }
        if t.stale {
            self.flags |= cycle_flags::STALE;
        }
        if t.skipped_before > 0 {
            self.flags |= cycle_flags::SKIPPED;
        }
        if !published {
            self.publish_ns = t.publish_ns;
        }
    }
}

/// What the plant integrated, applied and saw in one step.
///
/// Times are `CLOCK_MONOTONIC` nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantCycleRecord {
    /// Sequence number of the published joint state.
    pub seq: u64,
    /// Number of joints used in the arrays (1..=[`MAX_DOF`]).
    pub dof: u8,
    /// Stamp of the published joint state [ns].
    pub stamp_ns: u64,
    /// True joint positions after the step [rad].
    pub q: [f64; MAX_DOF],
    /// True joint velocities after the step [rad/s].
    pub qd: [f64; MAX_DOF],
    /// Torque applied during the step (after watchdog / clamping) [Nm].
    pub tau_applied: [f64; MAX_DOF],
    /// Sequence number of the command applied (0 if none yet).
    pub command_seq: u64,
    /// A fresh command arrived for this step.
    pub fresh_command: bool,
    /// [`clock_mode`] value.
    pub clock_mode: u8,
    /// Status bits published with the state (fault bits etc.).
    pub status: u32,
    /// When the step started (realtime mode: the wake time) [ns].
    pub wake_ns: u64,
    /// Lateness of the step against its slot (0 in lockstep) [ns].
    pub lateness_ns: i64,
}

impl PlantCycleRecord {
    /// An all-zero record for `dof` joints (clamped to [`MAX_DOF`]).
    pub const fn zeroed(dof: usize) -> Self {
        let dof = if dof > MAX_DOF { MAX_DOF } else { dof };
        let z = [0.0; MAX_DOF];
        Self {
            seq: 0,
            dof: dof as u8,
            stamp_ns: 0,
            q: z,
            qd: z,
            tau_applied: z,
            command_seq: 0,
            fresh_command: false,
            clock_mode: clock_mode::LOCKSTEP,
            status: 0,
            wake_ns: 0,
            lateness_ns: 0,
        }
    }
}

/// A rare event (fault, watchdog trip, stop) with a short fixed-capacity text, built without
/// allocating so the real-time side can log it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EventRecord {
    /// When it happened [ns].
    pub stamp_ns: u64,
    /// The cycle / step it happened in.
    pub cycle: u64,
    /// An [`event_code`] value.
    pub code: u32,
    /// A [`severity`] value.
    pub severity: u8,
    len: u8,
    text: [u8; EVENT_TEXT_CAPACITY],
}

impl EventRecord {
    /// Builds an event; `text` is cut to [`EVENT_TEXT_CAPACITY`] bytes at a character boundary.
    /// Does not allocate.
    pub fn new(stamp_ns: u64, cycle: u64, code: u32, severity: u8, text: &str) -> Self {
        let mut end = text.len().min(EVENT_TEXT_CAPACITY);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut buf = [0u8; EVENT_TEXT_CAPACITY];
        buf[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self {
            stamp_ns,
            cycle,
            code,
            severity,
            len: end as u8,
            text: buf,
        }
    }

    /// The event text.
    pub fn text(&self) -> &str {
        // `new` and the decoder only store whole UTF-8 characters.
        std::str::from_utf8(&self.text[..self.len as usize]).unwrap_or("")
    }

    pub(crate) fn text_parts_mut(&mut self) -> (&mut [u8; EVENT_TEXT_CAPACITY], &mut u8) {
        (&mut self.text, &mut self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_text_is_cut_at_a_character_boundary() {
        let long = "é".repeat(60); // 120 bytes
        let ev = EventRecord::new(1, 2, event_code::OTHER, severity::INFO, &long);
        assert_eq!(ev.text().len(), 96);
        assert!(ev.text().chars().all(|c| c == 'é'));
        let short = EventRecord::new(1, 2, event_code::WATCHDOG_TRIP, severity::FAULT, "trip");
        assert_eq!(short.text(), "trip");
    }

    #[test]
    fn zeroed_records_clamp_their_sizes_to_the_capacities() {
        let r = ControllerCycleRecord::zeroed(20, 40);
        assert_eq!((r.dof, r.n_params), (MAX_DOF as u8, MAX_PARAMS as u8));
        assert_eq!(PlantCycleRecord::zeroed(9).dof, MAX_DOF as u8);
    }
}
