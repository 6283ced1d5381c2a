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

use nalgebra::SVector;
use thiserror::Error;

use crate::config::StartupPolicy;
use crate::contract::{mode, status, JointState, TorqueCommand};
use crate::control::{ControlFault, ControlOutput};
use crate::experiment::{ArmLaw, Experiment, DOF, PARAMS};
use crate::model::ArmModel as _;
use crate::record::{cycle_flags, ControllerCycleRecord};
use crate::summary::CycleSample;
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
        names = status::names(*status & (status::FAULT_MASK | status::REJECTED_MASK))
    )]
    DriveFault {
        /// The cycle.
        k: u64,
        /// The state's sequence number.
        seq: u64,
        /// The state's status word.
        status: u32,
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
    /// A joint position or velocity beyond the configured safety limits.
    #[error(
        "joint {joint} {what} = {value:.4} is beyond the safety limit {limit} at cycle {k} \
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
        /// The limit.
        limit: f64,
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

impl CycleStop {
    /// A short machine-readable name (`fault.kind` in summaries).
    pub fn kind(&self) -> &'static str {
        match self {
            CycleStop::Control { fault, .. } => fault.kind_str(),
            CycleStop::DriveFault { .. } => "drive_fault",
            CycleStop::InvalidState { .. } => "invalid_state",
            CycleStop::StateOutOfRange { .. } => "state_out_of_range",
            CycleStop::NotAtStart { .. } => "not_at_start",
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
        CycleSample {
            k: k_tracking,
            t_s: k_tracking as f64 * dt_s,
            error: &r.error[..DOF],
            u_a: &r.u_a[..DOF],
            u_l: &r.u_l[..DOF],
            u_pd: &r.u_pd[..DOF],
        }
    }
}

/// A move from the measured start to `q_d(0)` along a quintic (zero velocity and acceleration at
/// both ends).
#[derive(Debug, Clone, Copy)]
struct Approach {
    from: SVector<f64, DOF>,
    to: SVector<f64, DOF>,
    /// The cycle the move started in.
    start_k: u64,
    cycles: u64,
}

/// Reference position [rad], velocity [rad/s] and acceleration [rad/s^2] of the approach.
type ApproachReference = (SVector<f64, DOF>, SVector<f64, DOF>, SVector<f64, DOF>);

impl Approach {
    /// The reference at approach cycle `i` (0 at the start).
    fn reference(&self, i: u64, dt_s: f64) -> ApproachReference {
        let duration = self.cycles as f64 * dt_s;
        let x = (i as f64 / self.cycles as f64).clamp(0.0, 1.0);
        let shape = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
        let rate = 30.0 * x * x * (1.0 - x) * (1.0 - x) / duration;
        let accel = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (duration * duration);
        let delta = self.to - self.from;
        (self.from + delta * shape, delta * rate, delta * accel)
    }
}

/// The controller's per-cycle computation.
#[derive(Debug, Clone)]
pub struct ControlCycle {
    law: ArmLaw,
    trajectory: Trajectory<DOF>,
    dt_s: f64,
    q_limit: [f64; DOF],
    qd_limit: [f64; DOF],
    startup: StartupPolicy,
    start_tolerance_rad: f64,
    move_cycles: u64,
    approach: Option<Approach>,
    /// Cycles run before tracking started (the approach length), once known.
    tracking_start: Option<u64>,
    next_command_seq: u64,
    last_tau: [f64; DOF],
    /// Time base: with a lockstep drive the plant advances one period per command, so
    /// trajectory time counts the cycles that sent one (a stall pauses plant and trajectory
    /// alike); with a free-running drive it counts loop slots (wall time).
    lockstep: bool,
    /// Cycles that computed a command so far.
    control_k: u64,
}

impl ControlCycle {
    /// A fresh cycle (zero learning memory, initial estimate) for `experiment`.
    pub fn new(experiment: &Experiment) -> Result<Self, crate::control::LawConfigError> {
        let safety = &experiment.config.safety;
        let dt_s = experiment.dt_s();
        Ok(Self {
            law: experiment.law()?,
            trajectory: experiment.trajectory.clone(),
            dt_s,
            q_limit: safety.q_limit_rad,
            qd_limit: safety.qd_limit_rad_s,
            startup: safety.startup,
            start_tolerance_rad: safety.start_tolerance_rad,
            move_cycles: ((safety.move_time_s / dt_s).round() as u64).max(1),
            approach: None,
            tracking_start: None,
            next_command_seq: 1,
            last_tau: [0.0; DOF],
            lockstep: experiment.config.plant.clock == crate::config::PlantClock::Lockstep,
            control_k: 0,
        })
    }

    /// Loop period [s].
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The current parameter estimate.
    pub fn theta_hat(&self) -> SVector<f64, PARAMS> {
        self.law.theta_hat()
    }

    /// The cycle at which tracking started, once the start-up decision is made.
    pub fn tracking_start(&self) -> Option<u64> {
        self.tracking_start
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
        let start = self.trajectory.sample(0.0);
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
                self.approach = Some(Approach {
                    from: SVector::from_fn(|j, _| q[j]),
                    to: start.q,
                    start_k: k,
                    cycles: self.move_cycles,
                })
            }
        }
        Ok(())
    }

    /// A cycle in which no fresh state arrived: nothing is computed and no command is sent
    /// (the drive holds the last torque); the learning memory advances one slot so it stays in
    /// phase with trajectory time.
    pub fn stale(&mut self, k: u64, last_state: &JointState) -> ControllerCycleRecord {
        if self.tracking_start.is_some() && !self.lockstep {
            self.law.skip_slots(1);
        }
        let mut record = self.base_record(k, last_state);
        record.tau[..DOF].copy_from_slice(&self.last_tau);
        record.mode = mode::ENABLED as u8;
        record.flags |= cycle_flags::STALE;
        record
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
        let q = SVector::<f64, DOF>::from_fn(|j, _| state.q[j]);
        let qd = SVector::<f64, DOF>::from_fn(|j, _| state.qd[j]);
        let mut record = self.base_record(k, state);

        let mut k_tracking = 0;
        let (u, tracking) = if let Some(k0) = self.tracking_start {
            k_tracking = k_time.saturating_sub(k0);
            let t_s = k_tracking as f64 * self.dt_s;
            let desired = self.trajectory.sample(t_s);
            let out = self
                .law
                .step(&q, &qd, &desired)
                .map_err(|fault| CycleStop::Control { k, fault })?;
            fill_tracking(&mut record, &desired, &out);
            (out.u, true)
        } else {
            let approach = self.approach.expect("plan_start set an approach");
            let i = k_time.saturating_sub(approach.start_k);
            let (q_ref, qd_ref, qdd_ref) = approach.reference(i, self.dt_s);
            let cfg = self.law.config();
            let error = q - q_ref;
            let error_dot = qd - qd_ref;
            let s = error_dot + cfg.alpha.component_mul(&error);
            let u_pd = -cfg.k.component_mul(&s);
            // The law's model term with the initial estimate (not adapted during the move).
            let u_a = if cfg.kind.uses_adaptation() {
                let qd_r = qd_ref - cfg.alpha.component_mul(&error);
                let qdd_r = qdd_ref - cfg.alpha.component_mul(&error_dot);
                self.law.model().regressor(&q, &qd, &qd_r, &qdd_r) * self.law.theta_hat()
            } else {
                SVector::zeros()
            };
            let mut u = u_a + u_pd;
            if u.iter().any(|v| !v.is_finite()) {
                return Err(CycleStop::Control {
                    k,
                    fault: ControlFault::NonFinite { what: "u" },
                });
            }
            for j in 0..DOF {
                let lim = cfg.torque_limit_nm[j];
                if u[j].abs() > lim {
                    u[j] = u[j].clamp(-lim, lim);
                    record.saturated_mask |= 1 << j;
                }
            }
            record.q_d[..DOF].copy_from_slice(q_ref.as_slice());
            record.qd_d[..DOF].copy_from_slice(qd_ref.as_slice());
            record.error[..DOF].copy_from_slice(error.as_slice());
            record.s[..DOF].copy_from_slice(s.as_slice());
            record.qdd_d[..DOF].copy_from_slice(qdd_ref.as_slice());
            record.u_pd[..DOF].copy_from_slice(u_pd.as_slice());
            record.u_a[..DOF].copy_from_slice(u_a.as_slice());
            record.theta_hat[..PARAMS].copy_from_slice(self.law.theta_hat().as_slice());
            record.flags |= cycle_flags::APPROACH;
            if i + 1 >= approach.cycles {
                // Trajectory time 0 is the next cycle, which starts at q_d(0) at rest.
                self.tracking_start = Some(k_time + 1);
            }
            (u, false)
        };
        if record.saturated_mask != 0 {
            record.flags |= cycle_flags::SATURATED;
        }
        let mut command = TorqueCommand::enabled(u.as_slice()).map_err(|e| {
            // Cannot happen for DOF <= MAX_DOF; reported as a state problem for completeness.
            CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: e.to_string(),
            }
        })?;
        command.seq = self.next_command_seq;
        command.answers_seq = state.seq;
        self.next_command_seq += 1;
        self.last_tau.copy_from_slice(u.as_slice());
        record.command_seq = command.seq;
        record.answers_seq = command.answers_seq;
        record.mode = command.mode as u8;
        record.tau[..DOF].copy_from_slice(u.as_slice());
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
        let mut command = TorqueCommand::zero(DOF, mode::FAULT_RESET)
            .expect("DOF is within the contract's capacity");
        command.seq = self.next_command_seq;
        command.answers_seq = answers_seq;
        self.next_command_seq += 1;
        command
    }

    /// The torque-off command that ends every run (answering the last state seen).
    pub fn torque_off(&mut self, answers_seq: u64) -> TorqueCommand {
        let mut command = TorqueCommand::zero(DOF, mode::TORQUE_OFF)
            .expect("DOF is within the contract's capacity");
        command.seq = self.next_command_seq;
        command.answers_seq = answers_seq;
        self.next_command_seq += 1;
        command
    }

    fn check_state(&self, k: u64, state: &JointState) -> Result<(), CycleStop> {
        if state.status & status::FAULT_MASK != 0 {
            return Err(CycleStop::DriveFault {
                k,
                seq: state.seq,
                status: state.status,
            });
        }
        if state.dof() != DOF {
            return Err(CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: format!("it has dof {}, the arm has {DOF}", state.dof),
            });
        }
        for j in 0..DOF {
            for (what, value, limit) in [
                ("q [rad]", state.q[j], self.q_limit[j]),
                ("qd [rad/s]", state.qd[j], self.qd_limit[j]),
            ] {
                if !value.is_finite() {
                    return Err(CycleStop::InvalidState {
                        k,
                        seq: state.seq,
                        reason: format!("joint {j} {what} is {value}"),
                    });
                }
                if value.abs() > limit {
                    return Err(CycleStop::StateOutOfRange {
                        k,
                        seq: state.seq,
                        joint: j,
                        what,
                        value,
                        limit,
                    });
                }
            }
        }
        // The rest (tau_applied finite) with the contract's own check.
        if let Err(e) = state.validate(DOF) {
            return Err(CycleStop::InvalidState {
                k,
                seq: state.seq,
                reason: e.to_string(),
            });
        }
        Ok(())
    }

    fn base_record(&self, k: u64, state: &JointState) -> ControllerCycleRecord {
        let mut r = ControllerCycleRecord::zeroed(DOF, PARAMS);
        r.cycle = k;
        r.state_seq = state.seq;
        r.state_stamp_ns = state.stamp_ns;
        r.q[..DOF].copy_from_slice(&state.q[..DOF]);
        r.qd[..DOF].copy_from_slice(&state.qd[..DOF]);
        r.state_status = state.status;
        r
    }
}

fn fill_tracking(
    record: &mut ControllerCycleRecord,
    desired: &Desired<DOF>,
    out: &ControlOutput<DOF, PARAMS>,
) {
    record.q_d[..DOF].copy_from_slice(desired.q.as_slice());
    record.qd_d[..DOF].copy_from_slice(desired.qd.as_slice());
    record.qdd_d[..DOF].copy_from_slice(desired.qdd.as_slice());
    record.error[..DOF].copy_from_slice(out.error.as_slice());
    record.s[..DOF].copy_from_slice(out.s.as_slice());
    record.u_a[..DOF].copy_from_slice(out.u_a.as_slice());
    record.u_l[..DOF].copy_from_slice(out.u_l.as_slice());
    record.u_pd[..DOF].copy_from_slice(out.u_pd.as_slice());
    record.theta_hat[..PARAMS].copy_from_slice(out.theta_hat.as_slice());
    record.saturated_mask = out.saturated_mask;
}
