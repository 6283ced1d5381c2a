//! One controller cycle as a pure function of its inputs: joint state in, torque command and
//! cycle record out.
//!
//! The live daemon and `halc replay` both drive a [`ControlCycle`], so a replay of a log runs
//! exactly the arithmetic the daemon ran. It knows no clock, no IPC and no files; the caller
//! passes the cycle index, the state (or the fact that none arrived) and stamps the timing.
//!
//! Phases: when the arm starts away from `q_d(0)` and the config allows it, the cycle first
//! moves it there along a quintic (zero velocity and acceleration at both ends) under PD
//! (`approach`); only then do tracking, learning and adaptation start, with trajectory time 0 at
//! the first tracking cycle. For the controllers that adapt (`adaptive`, `hybrid`) the approach
//! adds the model term `Y(q, qd, qd_r, qdd_r) theta_hat0` of the same law (the initial estimate,
//! not adapted during the move), so a configured `theta_hat0` compensates gravity during the
//! move; with the paper's `theta_hat0 = 0` the move is pure PD and sags under gravity by about
//! `G / (K alpha)` (~0.13 rad on joint 1 of the paper arm), which the law then removes. The
//! paper's experiment starts at `q_d(0)` and has no approach.
//!
//! Re-activation: a cycle is never re-enabled inside a run. Every fault stops the run; the next
//! run (a restarted `halc run`) builds a fresh cycle that plans its start from the measured
//! state again (track at once, approach, or refuse), so it re-synchronises the same way.

// Numeric kernels over several same-length vectors read best indexed by joint.
#![allow(clippy::needless_range_loop)]

use nalgebra::DVector;
use thiserror::Error;

use super::monitor::{MonitorTrip, SafetyMonitors};
use crate::change::{AppliedAt, ChangeAck, PreparedChange};
use crate::config::StartupPolicy;
use crate::contract::{CommandMode, JointState, StatusWord, TorqueCommand};
use crate::control::{ControlFault, ControlOutput};
use crate::experiment::{ArmLaw, Experiment};
use crate::fault::FaultKind;
use crate::model::RegressorModel as _;
use crate::record::{cycle_flags, ControllerCycleRecord};
use crate::summary::{CycleSample, SummaryBuilder};
use crate::trajectory::{Desired, Trajectory};

/// Why the controller must stop: each of these ends the run with torque off.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CycleStop {
    /// The control law refused the cycle (tracking-error limit, non-finite values).
    #[error("control fault at cycle {k}: {fault}")]
    Control {
        /// The cycle.
        k: u64,
        /// What the law reported.
        fault: ControlFault,
    },
    /// The drive reported a fault bit.
    #[error(
        "the drive reported fault {names} (status {status:#06x}) in state {seq} at cycle {k}",
        names = (status.faults() | status.rejections()).names()
    )]
    DriveFault {
        /// The cycle.
        k: u64,
        /// The state's sequence number.
        seq: u64,
        /// The state's status word.
        status: StatusWord,
    },
    /// A joint state with a wrong dof or a non-finite value.
    #[error("invalid joint state {seq} at cycle {k}: {reason}")]
    InvalidState {
        /// The cycle.
        k: u64,
        /// The state's sequence number.
        seq: u64,
        /// What is wrong.
        reason: String,
    },
    /// A joint position outside its `[q_min, q_max]` or a velocity beyond its `|qd|` limit.
    #[error(
        "joint {joint} {what} = {value:.4} is beyond the safety limit {limit}{bound} at cycle {k} \
         (state {seq})"
    )]
    StateOutOfRange {
        /// The cycle.
        k: u64,
        /// The state's sequence number.
        seq: u64,
        /// Joint index.
        joint: usize,
        /// `q` [rad] or `qd` [rad/s].
        what: &'static str,
        /// The measured value.
        value: f64,
        /// The limit it is beyond (`q`: the bound itself, negative for a lower bound below 0).
        limit: f64,
        /// Which bound.
        bound: LimitBound,
    },
    /// A safety monitor tripped on the cycle's command.
    #[error("safety monitor at cycle {k}: {trip}")]
    Monitor {
        /// The cycle.
        k: u64,
        /// Which monitor, with its values.
        trip: MonitorTrip,
    },
    /// The arm is away from the trajectory's start and the config says to refuse.
    #[error(
        "the arm is not at the trajectory's start: joint {joint} is at {q:.4} rad, q_d(0) = \
         {q_d:.4} rad (tolerance {tolerance} rad; set safety.startup = \"move-to-start\" to \
         move there first)"
    )]
    NotAtStart {
        /// Joint index.
        joint: usize,
        /// Measured position [rad].
        q: f64,
        /// Desired start [rad].
        q_d: f64,
        /// `safety.start_tolerance_rad`.
        tolerance: f64,
    },
}

/// The bound a [`CycleStop::StateOutOfRange`] state violated; displayed as the tail of the
/// limit in the message (` (upper bound)`, ` (lower bound)`, nothing for `|qd|`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitBound {
    /// `q < safety.q_min_rad` (or `-q_limit_rad`).
    Lower,
    /// `q > safety.q_max_rad` (or `q_limit_rad`).
    Upper,
    /// `|qd| > safety.qd_limit_rad_s`.
    Magnitude,
}

impl std::fmt::Display for LimitBound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LimitBound::Lower => " (lower bound)",
            LimitBound::Upper => " (upper bound)",
            LimitBound::Magnitude => "",
        })
    }
}

impl CycleStop {
    /// The fault's kind (`fault.kind` in summaries).
    pub fn kind(&self) -> FaultKind {
        match self {
            CycleStop::Control { fault, .. } => fault.kind(),
            CycleStop::DriveFault { .. } => FaultKind::DriveFault,
            CycleStop::InvalidState { .. } => FaultKind::InvalidState,
            CycleStop::StateOutOfRange { .. } => FaultKind::StateOutOfRange,
            CycleStop::NotAtStart { .. } => FaultKind::NotAtStart,
            CycleStop::Monitor { trip, .. } => trip.kind(),
        }
    }
}

/// The result of one cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleOutput {
    /// The command to publish (stamp it just before publishing).
    pub command: TorqueCommand,
    /// The cycle record, complete but for the loop-timing fields.
    pub record: ControllerCycleRecord,
    /// Whether the cycle is part of the tracking run (fed to the summary), as opposed to the
    /// approach to the start.
    pub tracking: bool,
    /// The trajectory cycle index of a tracking cycle (trajectory time is this times `dt`).
    pub k_tracking: u64,
}

impl CycleOutput {
    /// The summary sample of a tracking cycle (`t` is trajectory time).
    pub fn summary_sample(&self, dt_s: f64, k_tracking: u64) -> CycleSample<'_> {
        let r = &self.record;
        let dof = usize::from(r.dof);
        CycleSample {
            k: k_tracking,
            t_s: k_tracking as f64 * dt_s,
            error: &r.error[..dof],
            u_a: &r.u_a[..dof],
            u_l: &r.u_l[..dof],
            u_pd: &r.u_pd[..dof],
        }
    }
}

/// A move from the measured start to `q_d(0)` along a quintic (zero velocity and acceleration at
/// both ends). Its end points live in [`ApproachWork`], sized at construction.
#[derive(Debug, Clone, Copy)]
struct Approach {
    /// The cycle the move started in.
    start_k: u64,
    cycles: u64,
}

/// The approach's end points and per-cycle quantities, one entry per joint.
#[derive(Debug, Clone)]
struct ApproachWork {
    from: DVector<f64>,
    to: DVector<f64>,
    q_ref: DVector<f64>,
    qd_ref: DVector<f64>,
    qdd_ref: DVector<f64>,
    error: DVector<f64>,
    error_dot: DVector<f64>,
    s: DVector<f64>,
    u_pd: DVector<f64>,
    qd_r: DVector<f64>,
    qdd_r: DVector<f64>,
    u_a: DVector<f64>,
}

impl ApproachWork {
    fn new(dof: usize) -> Self {
        let z = || DVector::zeros(dof);
        Self {
            from: z(),
            to: z(),
            q_ref: z(),
            qd_ref: z(),
            qdd_ref: z(),
            error: z(),
            error_dot: z(),
            s: z(),
            u_pd: z(),
            qd_r: z(),
            qdd_r: z(),
            u_a: z(),
        }
    }

    /// The reference position [rad], velocity [rad/s] and acceleration [rad/s^2] at approach
    /// cycle `i` (0 at the start), into `q_ref`, `qd_ref`, `qdd_ref`.
    fn reference(&mut self, approach: &Approach, i: u64, dt_s: f64) {
        let duration = approach.cycles as f64 * dt_s;
        let x = (i as f64 / approach.cycles as f64).clamp(0.0, 1.0);
        let shape = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        let rate = 30.0 * x * x * (1.0 - x) * (1.0 - x) / duration;
        let accel = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (duration * duration);
        for j in 0..self.from.len() {
            let delta = self.to[j] - self.from[j];
            self.q_ref[j] = self.from[j] + delta * shape;
            self.qd_ref[j] = delta * rate;
            self.qdd_ref[j] = delta * accel;
        }
    }
}

/// The controller's per-cycle computation.
#[derive(Debug, Clone)]
pub struct ControlCycle {
    law: ArmLaw,
    trajectory: Trajectory,
    dt_s: f64,
    dof: usize,
    q_min: Vec<f64>,
    q_max: Vec<f64>,
    qd_limit: Vec<f64>,
    startup: StartupPolicy,
    start_tolerance_rad: f64,
    move_cycles: u64,
    approach: Option<Approach>,
    approach_work: ApproachWork,
    /// The desired motion of the current cycle.
    desired: Desired,
    /// Cycles run before tracking started (the approach length), once known.
    tracking_start: Option<u64>,
    next_command_seq: u64,
    /// Time base: with a lockstep drive the plant advances one period per command, so
    /// trajectory time counts the cycles that sent one (a stall pauses plant and trajectory
    /// alike); with a free-running drive it counts loop slots (wall time).
    lockstep: bool,
    /// Cycles that computed a command so far.
    control_k: u64,
    /// Torque rate, saturation and estimate bounds on every command.
    monitors: SafetyMonitors,
}

impl ControlCycle {
    /// A fresh cycle (zero learning memory, initial estimate) for `experiment`.
    pub fn new(experiment: &Experiment) -> Result<Self, crate::control::LawConfigError> {
        let safety = &experiment.config.safety;
        let dt_s = experiment.dt_s();
        let dof = experiment.dof();
        Ok(Self {
            law: experiment.law()?,
            trajectory: experiment.trajectory.clone(),
            dt_s,
            dof,
            q_min: safety.q_min_rad.clone(),
            q_max: safety.q_max_rad.clone(),
            qd_limit: safety.qd_limit_rad_s.clone(),
            startup: safety.startup,
            start_tolerance_rad: safety.start_tolerance_rad,
            move_cycles: ((safety.move_time_s / dt_s).round() as u64).max(1),
            approach: None,
            approach_work: ApproachWork::new(dof),
            desired: Desired::zeros(dof),
            tracking_start: None,
            next_command_seq: 1,
            lockstep: experiment.config.plant.clock == crate::config::PlantClock::Lockstep,
            control_k: 0,
            monitors: SafetyMonitors::new(safety, dof, dt_s),
        })
    }

    /// Loop period [s].
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The current parameter estimate.
    pub fn theta_hat(&self) -> &DVector<f64> {
        self.law.theta_hat()
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// The cycle at which tracking started, once the start-up decision is made.
    pub fn tracking_start(&self) -> Option<u64> {
        self.tracking_start
    }

    /// The trajectory cycle index of loop cycle `k` (0 before tracking starts): the time a fault
    /// at `k` is reported at.
    pub fn tracking_cycle_at(&self, k: u64) -> u64 {
        self.tracking_start.map_or(0, |k0| k.saturating_sub(k0))
    }

    /// Applies an accepted change before cycle `k` (the loop's slot index), atomically and
    /// without allocating: the new gains, limits and trajectory are swapped in (`change` then
    /// holds the old ones, to be dropped off the loop thread), a trajectory switch is anchored at
    /// its time (the learning memory follows the new period when the law reaches it, as at the
    /// paper's 60 s switch), and `summary`'s period windows follow the switched trajectory.
    pub fn apply_change(
        &mut self,
        k: u64,
        change: &mut PreparedChange,
        summary: &mut SummaryBuilder,
    ) -> ChangeAck {
        let k_now = self.next_tracking_cycle(k);
        let tracking = k_now.is_some();
        let k_now = k_now.unwrap_or(0);
        if let Some(law) = change.law.as_mut() {
            self.law.swap_config(law);
        }
        if let Some(limits) = change.limits.as_mut() {
            std::mem::swap(&mut self.q_min, &mut limits.q_min);
            std::mem::swap(&mut self.q_max, &mut limits.q_max);
            std::mem::swap(&mut self.qd_limit, &mut limits.qd_limit);
            self.monitors.swap_limits(&mut limits.monitors);
        }
        if let Some(switch) = change.switch.as_mut() {
            switch.anchor(k_now, tracking);
            switch.swap_with(&mut self.trajectory);
            if let Some(spare) = change.windows.as_mut() {
                summary.switch_windows(spare, k_now, tracking);
            }
            for entry in &mut change.entries {
                if let Some(joint) = entry.joint {
                    entry.switch_at_s = switch
                        .switches()
                        .find(|(j, _)| *j == joint)
                        .and_then(|(_, k)| k)
                        .map(|k| k as f64 * self.dt_s);
                    entry.jump_rad = switch
                        .jumps()
                        .find(|(j, _)| *j == joint)
                        .map(|(_, jump)| jump);
                }
            }
        }
        change.applied = Some(AppliedAt {
            cycle: k,
            t_s: k_now as f64 * self.dt_s,
        });
        change.ack().expect("the change was just applied")
    }

    /// The trajectory cycle that cycle `k` (the loop's slot index) would track, if tracking has
    /// started (`None` before it and during the approach to the start).
    pub fn next_tracking_cycle(&self, k: u64) -> Option<u64> {
        let k_time = if self.lockstep { self.control_k } else { k };
        self.tracking_start
            .filter(|&k0| k_time >= k0)
            .map(|k0| k_time - k0)
    }

    /// The trajectory in use.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The law's current configuration (gains and limits).
    pub fn law_config(&self) -> &crate::control::LawConfig {
        self.law.config()
    }

    /// Decides the start-up from the first state: track at once, approach first, or refuse.
    /// Called by [`Self::step`] on the first cycle (with its `k`); public so a daemon can refuse
    /// before it enables the drive (an approach planned here starts at cycle 0).
    pub fn plan_start(&mut self, state: &JointState) -> Result<(), CycleStop> {
        self.plan_start_at(0, state)
    }

    fn plan_start_at(&mut self, k: u64, state: &JointState) -> Result<(), CycleStop> {
        if self.tracking_start.is_some() || self.approach.is_some() {
            return Ok(());
        }
        self.trajectory.sample_into(0.0, &mut self.desired);
        let start = &self.desired;
        let q = state.q();
        let mut worst: Option<(usize, f64)> = None;
        for (j, (qj, q_dj)) in q.iter().zip(start.q.iter()).enumerate() {
            let off = (qj - q_dj).abs();
            if off > self.start_tolerance_rad && worst.is_none_or(|(_, w)| off > w) {
                worst = Some((j, off));
            }
        }
        match (worst, self.startup) {
            (None, _) => self.tracking_start = Some(k),
            (Some((joint, _)), StartupPolicy::Refuse) => {
                return Err(CycleStop::NotAtStart {
                    joint,
                    q: q[joint],
                    q_d: start.q[joint],
                    tolerance: self.start_tolerance_rad,
                })
            }
            (Some(_), StartupPolicy::MoveToStart) => {
                let work = &mut self.approach_work;
                work.from.as_mut_slice().copy_from_slice(&q[..self.dof]);
                work.to.copy_from(&start.q);
                self.approach = Some(Approach {
                    start_k: k,
                    cycles: self.move_cycles,
                })
            }
        }
        Ok(())
    }

    /// A cycle in which no fresh state arrived: nothing is computed and no command is sent
    /// (the drive holds the last torque); the learning memory advances one slot so it stays in
    /// phase with trajectory time. The record carries the state last received and the
    /// `STALE` flag; its command and controller-state fields stay zero and are not written to
    /// the log (nothing was sent, nothing was computed).
    pub fn stale(&mut self, k: u64, last_state: &JointState) -> ControllerCycleRecord {
        if self.tracking_start.is_some() && !self.lockstep {
            self.law.skip_slots(1);
        }
        let mut record = self.base_record(k, last_state);
        record.flags |= cycle_flags::STALE;
        record
    }

    /// The record of cycle `k` at which the run stopped (a fault, the drive's orderly stop, an
    /// IPC failure) after its slot began: the state it judged (`state`, the last received)
    /// and the `FAULT` flag; it computed and sent nothing (the torque-off follows), so like a
    /// stale cycle it has no command and no controller state in the log.
    pub fn stop_record(&self, k: u64, state: &JointState) -> ControllerCycleRecord {
        let mut record = self.base_record(k, state);
        record.flags |= cycle_flags::FAULT;
        record
    }

    /// The log record of the final `command` (the torque-off sent after the loop), as cycle
    /// `k` (the slot after the last one run): only its command fields and the `FINAL_COMMAND` flag;
    /// the log holds only its `/controller/torque_command` message.
    pub fn final_command_record(&self, k: u64, command: &TorqueCommand) -> ControllerCycleRecord {
        let mut r = ControllerCycleRecord::zeroed(self.dof, self.law.model().parameter_count());
        r.cycle = k;
        r.command_seq = command.seq;
        r.answers_seq = command.answers_seq;
        r.command_stamp_ns = command.stamp_ns;
        r.publish_ns = command.stamp_ns;
        r.mode = command.mode as u8;
        r.tau[..self.dof].copy_from_slice(&command.tau[..self.dof]);
        r.flags = cycle_flags::FINAL_COMMAND;
        r
    }

    /// Slots the loop skipped before cycle `k` (a stall): the learning memory advances with
    /// them so it stays in phase with trajectory time.
    pub fn skipped(&mut self, slots: u64) {
        if slots > 0 && self.tracking_start.is_some() && !self.lockstep {
            self.law.skip_slots(slots);
        }
    }

    /// Runs cycle `k` (the loop's slot index) on a fresh `state`.
    pub fn step(&mut self, k: u64, state: &JointState) -> Result<CycleOutput, CycleStop> {
        self.check_state(k, state)?;
        // `k` names the cycle (records, messages); `k_time` is its place in trajectory time.
        let k_time = if self.lockstep { self.control_k } else { k };
        self.plan_start_at(k_time, state)?;
        let dof = self.dof;
        let (q, qd) = (&state.q[..dof], &state.qd[..dof]);
        let mut record = self.base_record(k, state);

        let mut k_tracking = 0;
        let tracking = if let Some(k0) = self.tracking_start {
            k_tracking = k_time.saturating_sub(k0);
            let t_s = k_tracking as f64 * self.dt_s;
            self.trajectory.sample_into(t_s, &mut self.desired);
            let out = self
                .law
                .step(q, qd, &self.desired)
                .map_err(|fault| CycleStop::Control { k, fault })?;
            fill_tracking(&mut record, &self.desired, out);
            true
        } else {
            let approach = self.approach.expect("plan_start set an approach");
            let i = k_time.saturating_sub(approach.start_k);
            let w = &mut self.approach_work;
            w.reference(&approach, i, self.dt_s);
            let cfg = self.law.config();
            for j in 0..dof {
                w.error[j] = q[j] - w.q_ref[j];
                w.error_dot[j] = qd[j] - w.qd_ref[j];
                w.s[j] = w.error_dot[j] + cfg.alpha[j] * w.error[j];
                w.u_pd[j] = -(cfg.k[j] * w.s[j]);
            }
            // The law's model term with the initial estimate (not adapted during the move).
            if cfg.kind.uses_adaptation() {
                for j in 0..dof {
                    w.qd_r[j] = w.qd_ref[j] - cfg.alpha[j] * w.error[j];
                    w.qdd_r[j] = w.qdd_ref[j] - cfg.alpha[j] * w.error_dot[j];
                }
                self.law.model_torque_into(
                    q,
                    qd,
                    w.qd_r.as_slice(),
                    w.qdd_r.as_slice(),
                    w.u_a.as_mut_slice(),
                );
            } else {
                w.u_a.fill(0.0);
            }
            let cfg = self.law.config();
            for j in 0..dof {
                let u = w.u_a[j] + w.u_pd[j];
                if !u.is_finite() {
                    return Err(CycleStop::Control {
                        k,
                        fault: ControlFault::NonFinite { what: "u" },
                    });
                }
                let lim = cfg.torque_limit_nm[j];
                record.tau[j] = if u.abs() > lim {
                    record.saturated_mask |= 1 << j;
                    u.clamp(-lim, lim)
                } else {
                    u
                };
            }
            record.q_d[..dof].copy_from_slice(w.q_ref.as_slice());
            record.qd_d[..dof].copy_from_slice(w.qd_ref.as_slice());
            record.error[..dof].copy_from_slice(w.error.as_slice());
            record.s[..dof].copy_from_slice(w.s.as_slice());
            record.qdd_d[..dof].copy_from_slice(w.qdd_ref.as_slice());
            record.u_pd[..dof].copy_from_slice(w.u_pd.as_slice());
            record.u_a[..dof].copy_from_slice(w.u_a.as_slice());
            let theta_hat = self.law.theta_hat();
            record.theta_hat[..theta_hat.len()].copy_from_slice(theta_hat.as_slice());
            record.flags |= cycle_flags::APPROACH;
            if i + 1 >= approach.cycles {
                // Trajectory time 0 is the next cycle, which starts at q_d(0) at rest.
                self.tracking_start = Some(k_time + 1);
            }
            false
        };
        if record.saturated_mask != 0 {
            record.flags |= cycle_flags::SATURATED;
        }
        let n_params = usize::from(record.n_params);
        self.monitors
            .check(
                k,
                &record.tau[..dof],
                record.saturated_mask,
                &record.theta_hat[..n_params],
            )
            .map_err(|trip| CycleStop::Monitor { k, trip })?;
        let mut command = TorqueCommand::enabled(&record.tau[..dof]).map_err(|e| {
            // Cannot happen for dof <= MAX_DOF; reported as a state problem for completeness.
            CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: e.to_string(),
            }
        })?;
        command.seq = self.next_command_seq;
        command.answers_seq = state.seq;
        self.next_command_seq += 1;
        record.command_seq = command.seq;
        record.answers_seq = command.answers_seq;
        record.mode = command.mode as u8;
        self.control_k += 1;
        Ok(CycleOutput {
            command,
            record,
            tracking,
            k_tracking,
        })
    }

    /// A `FAULT_RESET` command (answering state `answers_seq`): used once at start-up when the
    /// drive reports faults latched before this run.
    pub fn fault_reset(&mut self, answers_seq: u64) -> TorqueCommand {
        let mut command = TorqueCommand::zero(self.dof, CommandMode::FaultReset)
            .expect("the arm's dof is within the contract's capacity");
        command.seq = self.next_command_seq;
        command.answers_seq = answers_seq;
        self.next_command_seq += 1;
        command
    }

    /// The torque-off command that ends every run (answering the last state seen).
    pub fn torque_off(&mut self, answers_seq: u64) -> TorqueCommand {
        let mut command = TorqueCommand::zero(self.dof, CommandMode::TorqueOff)
            .expect("the arm's dof is within the contract's capacity");
        command.seq = self.next_command_seq;
        command.answers_seq = answers_seq;
        self.next_command_seq += 1;
        command
    }

    fn check_state(&self, k: u64, state: &JointState) -> Result<(), CycleStop> {
        if state.status.intersects(StatusWord::FAULT_MASK) {
            return Err(CycleStop::DriveFault {
                k,
                seq: state.seq,
                status: state.status,
            });
        }
        if state.dof() != self.dof {
            return Err(CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: format!("it has dof {}, the arm has {}", state.dof, self.dof),
            });
        }
        for j in 0..self.dof {
            // Each value's finiteness, then its bounds (an infinite bound, a continuous joint's,
            // never trips).
            let q = state.q[j];
            let qd = state.qd[j];
            let checks = [
                (
                    "q [rad]",
                    q,
                    q < self.q_min[j],
                    self.q_min[j],
                    LimitBound::Lower,
                ),
                (
                    "q [rad]",
                    q,
                    q > self.q_max[j],
                    self.q_max[j],
                    LimitBound::Upper,
                ),
                (
                    "qd [rad/s]",
                    qd,
                    qd.abs() > self.qd_limit[j],
                    self.qd_limit[j],
                    LimitBound::Magnitude,
                ),
            ];
            for (what, value, beyond, limit, bound) in checks {
                if !value.is_finite() {
                    return Err(CycleStop::InvalidState {
                        k,
                        seq: state.seq,
                        reason: format!("joint {j} {what} is {value}"),
                    });
                }
                if beyond {
                    return Err(CycleStop::StateOutOfRange {
                        k,
                        seq: state.seq,
                        joint: j,
                        what,
                        value,
                        limit,
                        bound,
                    });
                }
            }
        }
        // The rest (tau_applied finite) with the contract's own check.
        if let Err(e) = state.validate(self.dof) {
            return Err(CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: e.to_string(),
            });
        }
        Ok(())
    }

    fn base_record(&self, k: u64, state: &JointState) -> ControllerCycleRecord {
        let mut r = ControllerCycleRecord::zeroed(self.dof, self.law.model().parameter_count());
        r.cycle = k;
        r.state_seq = state.seq;
        r.state_stamp_ns = state.stamp_ns;
        r.q[..self.dof].copy_from_slice(&state.q[..self.dof]);
        r.qd[..self.dof].copy_from_slice(&state.qd[..self.dof]);
        r.state_status = state.status;
        r
    }
}

fn fill_tracking(record: &mut ControllerCycleRecord, desired: &Desired, out: &ControlOutput) {
    let dof = desired.dof();
    record.q_d[..dof].copy_from_slice(desired.q.as_slice());
    record.qd_d[..dof].copy_from_slice(desired.qd.as_slice());
    record.qdd_d[..dof].copy_from_slice(desired.qdd.as_slice());
    record.error[..dof].copy_from_slice(out.error.as_slice());
    record.s[..dof].copy_from_slice(out.s.as_slice());
    record.u_a[..dof].copy_from_slice(out.u_a.as_slice());
    record.u_l[..dof].copy_from_slice(out.u_l.as_slice());
    record.u_pd[..dof].copy_from_slice(out.u_pd.as_slice());
    record.tau[..dof].copy_from_slice(out.u.as_slice());
    record.theta_hat[..out.theta_hat.len()].copy_from_slice(out.theta_hat.as_slice());
    record.saturated_mask = out.saturated_mask;
}
