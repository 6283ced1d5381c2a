//! The fixed-size, `Copy`, heap-free records the real-time threads hand to the recorder: one
//! [`ControllerCycleRecord`] per controller cycle, one [`PlantCycleRecord`] per plant step and an
//! [`EventRecord`] for rare events (faults, watchdog trips). Arrays have room for
//! [`MAX_DOF`] joints and [`MAX_PARAMS`] parameters; the `dof` / `n_params` fields say how many
//! entries are used. Entries beyond them are not recorded.

use super::fieldbus::FieldbusCycle;
use crate::contract::StatusWord;

/// Joint capacity of every record (the same as `contract::MAX_DOF`).
pub const MAX_DOF: usize = 8;
/// Parameter capacity of `theta_hat` in [`ControllerCycleRecord`]: the base parameters of any
/// arm of up to [`MAX_DOF`] joints. A serial chain's first body has at most 3 (the inertia about
/// its axis and the two first moments across it), every further body on a revolute joint at most
/// 7 (of its 10, the mass, the first moment along the axis and one inertia combination regroup
/// into the body before; a prismatic joint's body keeps fewer), so 8 joints need at most 52 (the Panda's 7 have 43, the tests' 8-joint arm 50).
pub const MAX_PARAMS: usize = 64;
const _: () = assert!(3 + 7 * (MAX_DOF - 1) <= MAX_PARAMS);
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
    /// The cycle at which the run stopped after its slot began (a fault, the drive's orderly
    /// stop, an IPC failure): it judged the state it carries and sent nothing (the torque-off
    /// is the log's final command); recorded so that its slot and the slots skipped before it
    /// are accounted for.
    pub const FAULT: u32 = 1 << 5;
    /// The controller is moving to the trajectory start (learning and adaptation not running).
    pub const APPROACH: u32 = 1 << 6;
    /// This is the last cycle of the run (the final command was sent).
    pub const LAST: u32 = 1 << 7;
    /// The final command of the run (the torque-off sent after the loop), a record of its own
    /// after the last slot: only its `/controller/torque_command` message is written
    /// (`LogReader::final_command`).
    pub const FINAL_COMMAND: u32 = 1 << 8;
}

/// Values of [`PlantCycleRecord::clock_mode`].
pub mod clock_mode {
    /// The plant steps once per received command.
    pub const LOCKSTEP: u8 = 0;
    /// The plant steps on its own periodic clock.
    pub const REALTIME: u8 = 1;
}

/// How serious an [`EventRecord`] is (its `severity` byte in the log).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Severity {
    /// Informational (start, stop, reset).
    #[default]
    Info = 0,
    /// Something unusual that did not stop the run.
    Warning = 1,
    /// A fault: the process went to a safe state.
    Fault = 2,
}

impl Severity {
    /// Every severity, in code order.
    pub const ALL: [Severity; 3] = [Severity::Info, Severity::Warning, Severity::Fault];

    /// The value stored in the log.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The name used in logs and docs, e.g. `"FAULT"`.
    pub const fn name(self) -> &'static str {
        match self {
            Severity::Info => "INFO",
            Severity::Warning => "WARNING",
            Severity::Fault => "FAULT",
        }
    }

    /// The severity stored as `code` (`None` for a value this version does not know).
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Severity::Info),
            1 => Some(Severity::Warning),
            2 => Some(Severity::Fault),
            _ => None,
        }
    }
}

impl core::fmt::Display for Severity {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// What an [`EventRecord`] reports (its `code` in the log). The values are stable: logs of
/// every version read the same. The table is in every log (`halc.event_codes`) and in
/// `docs/fault-model.md`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum EventCode {
    /// Anything without a more specific code.
    #[default]
    Other = 0,
    /// The plant's command watchdog tripped (no fresh command for `watchdog_ms`).
    WatchdogTrip = 1,
    /// A command was rejected (non-finite, wrong dof, wrong contract version).
    CommandRejected = 2,
    /// A torque was clamped to its configured limit.
    TorqueClamped = 3,
    /// The controller received no state for `state_timeout` cycles.
    StateTimeout = 4,
    /// The peer process was detected dead.
    PeerDead = 5,
    /// The plant reported a fault bit.
    PlantFault = 6,
    /// A state was non-finite or out of the configured range.
    StateOutOfRange = 7,
    /// The control law reported a fault.
    ControlFault = 8,
    /// An orderly stop was requested (SIGINT / SIGTERM / end of run).
    StopRequested = 9,
    /// A fault was reset / the drive was re-enabled.
    FaultReset = 10,
    /// A safety monitor (torque rate, sustained saturation, parameter norm) stopped the run.
    SafetyMonitor = 11,
    /// A parameter change was applied (its keys and values are on `/controller/changes`).
    ParameterChange = 12,
}

impl EventCode {
    /// Every code, in code order.
    pub const ALL: [EventCode; 13] = [
        EventCode::Other,
        EventCode::WatchdogTrip,
        EventCode::CommandRejected,
        EventCode::TorqueClamped,
        EventCode::StateTimeout,
        EventCode::PeerDead,
        EventCode::PlantFault,
        EventCode::StateOutOfRange,
        EventCode::ControlFault,
        EventCode::StopRequested,
        EventCode::FaultReset,
        EventCode::SafetyMonitor,
        EventCode::ParameterChange,
    ];

    /// The value stored in the log.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// The name used in logs and docs, e.g. `"WATCHDOG_TRIP"`.
    pub const fn name(self) -> &'static str {
        match self {
            EventCode::Other => "OTHER",
            EventCode::WatchdogTrip => "WATCHDOG_TRIP",
            EventCode::CommandRejected => "COMMAND_REJECTED",
            EventCode::TorqueClamped => "TORQUE_CLAMPED",
            EventCode::StateTimeout => "STATE_TIMEOUT",
            EventCode::PeerDead => "PEER_DEAD",
            EventCode::PlantFault => "PLANT_FAULT",
            EventCode::StateOutOfRange => "STATE_OUT_OF_RANGE",
            EventCode::ControlFault => "CONTROL_FAULT",
            EventCode::StopRequested => "STOP_REQUESTED",
            EventCode::FaultReset => "FAULT_RESET",
            EventCode::SafetyMonitor => "SAFETY_MONITOR",
            EventCode::ParameterChange => "PARAMETER_CHANGE",
        }
    }

    /// The code stored as `code` (`None` for a value this version does not know).
    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.code() == code)
    }
}

impl core::fmt::Display for EventCode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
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
    pub state_status: StatusWord,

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
            state_status: StatusWord::EMPTY,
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
    pub status: StatusWord,
    /// When the step started (realtime mode: the wake time) [ns].
    pub wake_ns: u64,
    /// Lateness of the step against its slot (0 in lockstep) [ns].
    pub lateness_ns: i64,
    /// The drive is on a fieldbus: [`Self::fieldbus`] holds its words (`/plant/fieldbus`).
    pub has_fieldbus: bool,
    /// A fieldbus drive's raw words of the period (zero without a fieldbus).
    pub fieldbus: FieldbusCycle,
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
            status: StatusWord::EMPTY,
            wake_ns: 0,
            lateness_ns: 0,
            has_fieldbus: false,
            fieldbus: FieldbusCycle::ZERO,
        }
    }
}

/// Longest text of a [`ChangeRecord`] field [bytes]; the reader refuses longer ones.
pub const CHANGE_TEXT_CAPACITY: usize = 64 * 1024;

/// One key of an applied parameter change (`/controller/changes`), as the log holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct ChangeRecord {
    /// When the loop applied it [ns].
    pub stamp_ns: u64,
    /// The loop cycle it was applied before.
    pub cycle: u64,
    /// The change's id in its run (the keys of one change share it).
    pub change_id: u64,
    /// That cycle's trajectory time [s].
    pub t_s: f64,
    /// For a trajectory key: the switch's trajectory time [s]; NaN for other keys.
    pub switch_at_s: f64,
    /// Where it came from (`ctl`, `changes-file`, `foxglove`).
    pub source: String,
    /// The config key.
    pub key: String,
    /// The value before, as TOML text.
    pub old_value: String,
    /// The value set, as TOML text.
    pub new_value: String,
}

impl ChangeRecord {
    /// An empty record (the decoder's starting point).
    pub fn blank() -> Self {
        Self {
            stamp_ns: 0,
            cycle: 0,
            change_id: 0,
            t_s: 0.0,
            switch_at_s: f64::NAN,
            source: String::new(),
            key: String::new(),
            old_value: String::new(),
            new_value: String::new(),
        }
    }
}

/// What the loop hands the writer for an applied change: the writer makes its records (and
/// frees it, off the loop thread).
pub trait ChangeLog: Send {
    /// The change's records, one per key, stamped `stamp_ns`.
    fn change_records(&self, stamp_ns: u64) -> Vec<ChangeRecord>;
}

/// A rare event (fault, watchdog trip, stop) with a short fixed-capacity text, built without
/// allocating so the real-time side can log it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EventRecord {
    /// When it happened [ns].
    pub stamp_ns: u64,
    /// The cycle / step it happened in.
    pub cycle: u64,
    /// An [`EventCode`] value as stored (kept raw: a newer writer's code still reads).
    pub(crate) code: u32,
    /// A [`Severity`] value as stored.
    pub(crate) severity: u8,
    len: u8,
    text: [u8; EVENT_TEXT_CAPACITY],
}

impl EventRecord {
    /// Builds an event; `text` is cut to [`EVENT_TEXT_CAPACITY`] bytes at a character boundary.
    /// Does not allocate.
    pub fn new(stamp_ns: u64, cycle: u64, code: EventCode, severity: Severity, text: &str) -> Self {
        let mut end = text.len().min(EVENT_TEXT_CAPACITY);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut buf = [0u8; EVENT_TEXT_CAPACITY];
        buf[..end].copy_from_slice(&text.as_bytes()[..end]);
        Self {
            stamp_ns,
            cycle,
            code: code.code(),
            severity: severity.code(),
            len: end as u8,
            text: buf,
        }
    }

    /// The event's code (`None` for a code this version does not know; see [`Self::raw_code`]).
    pub fn code(&self) -> Option<EventCode> {
        EventCode::from_code(self.code)
    }

    /// The code as stored in the log.
    pub fn raw_code(&self) -> u32 {
        self.code
    }

    /// The event's severity (`None` for a value this version does not know).
    pub fn severity(&self) -> Option<Severity> {
        Severity::from_code(self.severity)
    }

    /// The severity as stored in the log.
    pub fn raw_severity(&self) -> u8 {
        self.severity
    }

    /// The code's name, `"unknown"` for a code this version does not know.
    pub fn code_name(&self) -> &'static str {
        self.code().map_or("unknown", EventCode::name)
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
        let ev = EventRecord::new(1, 2, EventCode::Other, Severity::Info, &long);
        assert_eq!(ev.text().len(), 96);
        assert!(ev.text().chars().all(|c| c == 'é'));
        let short = EventRecord::new(1, 2, EventCode::WatchdogTrip, Severity::Fault, "trip");
        assert_eq!(short.text(), "trip");
    }

    #[test]
    fn event_codes_and_severities_round_trip_through_their_values() {
        for (i, c) in EventCode::ALL.into_iter().enumerate() {
            assert_eq!(c.code(), i as u32, "{c}: ALL is in code order without gaps");
            assert_eq!(EventCode::from_code(c.code()), Some(c));
        }
        assert_eq!(EventCode::WatchdogTrip.code(), 1);
        assert_eq!(EventCode::FaultReset.code(), 10);
        assert_eq!(EventCode::SafetyMonitor.code(), 11);
        assert_eq!(EventCode::ParameterChange.code(), 12);
        assert_eq!(EventCode::from_code(13), None);
        for s in Severity::ALL {
            assert_eq!(Severity::from_code(s.code()), Some(s));
        }
        assert_eq!(Severity::Fault.code(), 2);
        let ev = EventRecord::new(0, 0, EventCode::PeerDead, Severity::Fault, "");
        assert_eq!(
            (ev.code(), ev.severity()),
            (Some(EventCode::PeerDead), Some(Severity::Fault))
        );
        assert_eq!(ev.code_name(), "PEER_DEAD");
    }

    #[test]
    fn zeroed_records_clamp_their_sizes_to_the_capacities() {
        let r = ControllerCycleRecord::zeroed(20, MAX_PARAMS + 10);
        assert_eq!((r.dof, r.n_params), (MAX_DOF as u8, MAX_PARAMS as u8));
        assert_eq!(PlantCycleRecord::zeroed(9).dof, MAX_DOF as u8);
    }
}
