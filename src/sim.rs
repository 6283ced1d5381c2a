//! The in-process closed loop behind `halc sim` and the paper tests: law + trajectory + RK4 plant.
//!
//! Cycle `k` at trajectory time `t = k dt`: sample the trajectory, step the law on the plant's state,
//! hand the cycle to an observer, feed the summary, then integrate the plant over one period under the
//! held torque. No IPC, no sleeping, no allocation per cycle. A control fault stops the run and is
//! reported in the outcome (never a panic, never NaN).

use std::num::NonZeroU32;

use nalgebra::SVector;
use thiserror::Error;

use crate::control::{
    ControlFault, ControlOutput, ControllerKind, HybridLaw, LawConfig, LawConfigError,
    LearningFilter,
};
use crate::model::{ArmModel, ArmState, Rk4, TwoLinkArm, TwoLinkParams};
use crate::summary::{CycleSample, RunSummary, SummaryBuilder};
use crate::trajectory::{Desired, Trajectory, TrajectoryError};

/// Everything a closed-loop run needs. `Pl` is the plant (true arm), `M` the law's model.
#[derive(Debug, Clone)]
pub struct SimSetup<Pl, M, const N: usize, const P: usize> {
    /// The simulated arm, with the true parameters.
    pub plant: Pl,
    /// The plant's state at `t = 0`.
    pub initial: ArmState<N>,
    /// RK4 sub-steps per control period.
    pub substeps: NonZeroU32,
    /// The control law (its config holds the controller kind and gains).
    pub law: HybridLaw<M, N, P>,
    /// The desired trajectory.
    pub trajectory: Trajectory<N>,
    /// Control period [s]; must equal the law's and the trajectory's.
    pub dt_s: f64,
    /// Run length [s]; the run has `round(duration_s / dt_s)` cycles.
    pub duration_s: f64,
    /// Joint names for the summary.
    pub joint_names: [String; N],
}

/// Why a [`SimSetup`] cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimSetupError {
    /// The setup's, the law's and the trajectory's control periods differ.
    #[error(
        "control periods differ: setup {setup_s} s, law {law_s} s, trajectory {trajectory_s} s"
    )]
    DtMismatch {
        /// The setup's period [s].
        setup_s: f64,
        /// The law's period [s].
        law_s: f64,
        /// The trajectory's period [s].
        trajectory_s: f64,
    },
    /// The duration is not positive and finite.
    #[error("duration {duration_s} s must be positive and finite")]
    InvalidDuration {
        /// The offending duration [s].
        duration_s: f64,
    },
}

/// Why the paper set-up could not be built (only if its constants were broken).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PaperSetupError {
    /// The paper trajectory failed validation.
    #[error("paper trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    /// The paper law config failed validation.
    #[error("paper law: {0}")]
    Law(#[from] LawConfigError),
}

/// One completed control cycle, as the observer sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCycle<const N: usize, const P: usize> {
    /// Cycle index.
    pub k: u64,
    /// Trajectory time `k dt` [s].
    pub t_s: f64,
    /// The plant state the law measured.
    pub state: ArmState<N>,
    /// The desired motion.
    pub desired: Desired<N>,
    /// What the law produced (its `u` is what the plant receives).
    pub output: ControlOutput<N, P>,
}

impl<const N: usize, const P: usize> SimCycle<N, P> {
    /// This cycle as a summary sample (borrowing the output's vectors).
    pub fn summary_sample(&self) -> CycleSample<'_> {
        CycleSample {
            k: self.k,
            t_s: self.t_s,
            error: self.output.error.as_slice(),
            u_a: self.output.u_a.as_slice(),
            u_l: self.output.u_l.as_slice(),
            u_pd: self.output.u_pd.as_slice(),
        }
    }
}

/// The fault that stopped a run.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFault {
    /// The faulted cycle.
    pub k: u64,
    /// Its trajectory time [s].
    pub t_s: f64,
    /// What the law reported.
    pub fault: ControlFault,
}

impl SimFault {
    /// `tracking_error`, `non_finite`, ... (see [`ControlFault::kind_str`]).
    pub fn kind(&self) -> &'static str {
        self.fault.kind_str()
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct SimOutcome<const N: usize, const P: usize> {
    /// Cycles that produced a torque.
    pub cycles: u64,
    /// Why the run stopped early, if it did.
    pub fault: Option<SimFault>,
    /// The per-period summary (the `halc sim --json` object).
    pub summary: RunSummary,
    /// The final parameter estimate.
    pub theta_hat: SVector<f64, P>,
    /// The plant's true parameters.
    pub theta_true: SVector<f64, P>,
    /// The plant's state at the end of the run.
    pub final_state: ArmState<N>,
}

/// Run the closed loop, calling `observer` once per completed cycle.
pub fn run_sim<Pl, M, const N: usize, const P: usize>(
    setup: SimSetup<Pl, M, N, P>,
    observer: &mut impl FnMut(&SimCycle<N, P>),
) -> Result<SimOutcome<N, P>, SimSetupError>
where
    Pl: ArmModel<N, P>,
    M: ArmModel<N, P>,
{
    let SimSetup {
        plant,
        initial,
        substeps,
        mut law,
        trajectory,
        dt_s,
        duration_s,
        joint_names,
    } = setup;
    let law_s = law.config().dt_s;
    let trajectory_s = trajectory.dt_s();
    if law_s != dt_s || trajectory_s != dt_s {
        return Err(SimSetupError::DtMismatch {
            setup_s: dt_s,
            law_s,
            trajectory_s,
        });
    }
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(SimSetupError::InvalidDuration { duration_s });
    }
    let kind: ControllerKind = law.config().kind;
    let mut summary = SummaryBuilder::for_trajectory(&trajectory, &joint_names, kind, duration_s);
    let total = (duration_s / dt_s).round() as u64;
    let mut state = initial;
    let mut fault = None;
    for k in 0..total {
        let t_s = k as f64 * dt_s;
        let desired = trajectory.sample(t_s);
        let output = match law.step(&state.q, &state.qd, &desired) {
            Ok(out) => out,
            Err(f) => {
                fault = Some(SimFault { k, t_s, fault: f });
                break;
            }
        };
        let cycle = SimCycle {
            k,
            t_s,
            state,
            desired,
            output,
        };
        observer(&cycle);
        // Windows cover [0, total) by construction, so a sample in order is always accepted.
        summary
            .push(&cycle.summary_sample())
            .expect("sim samples lie inside the trajectory's period windows");
        Rk4::step(&plant, &mut state, &output.u, dt_s, substeps);
    }
    if let Some(f) = &fault {
        summary.set_fault(f.kind(), f.t_s, f.fault.to_string());
    }
    let theta_hat = law.theta_hat();
    let theta_true = plant.theta();
    let summary = summary.finish(theta_hat.as_slice(), theta_true.as_slice());
    Ok(SimOutcome {
        cycles: summary.cycles,
        fault,
        summary,
        theta_hat,
        theta_true,
        final_state: state,
    })
}

/// The paper's law configuration for `kind` and `filter`: alpha = K = diag(3, 3), K_l = diag(2.9, 2.9),
/// K_a = 0.01 I5, beta = 0.5, dt = 1 ms, theta_hat(0) = 0, torque limit 50 Nm, error limit 1.5 rad,
/// learning memory sized from `trajectory`.
pub fn paper_law_config(
    kind: ControllerKind,
    filter: LearningFilter,
    trajectory: &Trajectory<2>,
) -> LawConfig<2, 5> {
    LawConfig {
        kind,
        dt_s: 1e-3,
        alpha: SVector::from([3.0, 3.0]),
        k: SVector::from([3.0, 3.0]),
        k_l: SVector::from([2.9, 2.9]),
        k_a: SVector::from_element(0.01),
        beta: 0.5,
        filter,
        torque_limit_nm: SVector::from([50.0, 50.0]),
        error_limit_rad: SVector::from([1.5, 1.5]),
        theta_hat0: SVector::zeros(),
        memory_capacity: trajectory.memory_capacity(),
    }
}

/// The paper's experiment (120 s, zero initial state, paper trajectory and gains), built in Rust.
///
/// The law's model is the same two-link arm: its regressor uses only the known `l1` and `g`.
pub fn paper_setup(
    kind: ControllerKind,
    filter: LearningFilter,
) -> Result<SimSetup<TwoLinkArm, TwoLinkArm, 2, 5>, PaperSetupError> {
    let arm = TwoLinkArm::new(TwoLinkParams::paper());
    let trajectory = Trajectory::new(&Trajectory::<2>::paper_segments(), 1e-3)?;
    let law = HybridLaw::new(arm, paper_law_config(kind, filter, &trajectory))?;
    Ok(SimSetup {
        plant: arm,
        initial: ArmState::zero(),
        substeps: NonZeroU32::MIN,
        law,
        trajectory,
        dt_s: 1e-3,
        duration_s: 120.0,
        joint_names: ["joint1".to_owned(), "joint2".to_owned()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_run_reports_every_cycle_to_the_observer_and_the_summary() {
        let mut setup = paper_setup(ControllerKind::Hybrid, LearningFilter::ZeroPhase3).unwrap();
        setup.duration_s = 5.0;
        let mut seen = 0u64;
        let mut last_k = None;
        let out = run_sim(setup, &mut |c: &SimCycle<2, 5>| {
            seen += 1;
            last_k = Some(c.k);
            assert_eq!(c.t_s, c.k as f64 * 1e-3);
        })
        .unwrap();
        assert_eq!((seen, out.cycles, last_k), (5000, 5000, Some(4999)));
        assert!(out.fault.is_none() && out.summary.fault.is_none());
        assert_eq!(out.summary.joints[0].periods.len(), 2);
        assert_eq!(out.summary.joints[1].periods.len(), 2);
        assert_eq!(out.summary.theta_true, out.theta_true.as_slice());
    }

    #[test]
    fn a_tight_error_limit_stops_the_run_with_a_reported_fault() {
        let mut setup = paper_setup(ControllerKind::Pd, LearningFilter::ZeroPhase3).unwrap();
        setup.duration_s = 10.0;
        let mut cfg = setup.law.config().clone();
        cfg.error_limit_rad = SVector::from([0.01, 1.0]);
        setup.law = HybridLaw::new(setup.plant, cfg).unwrap();
        let out = run_sim(setup, &mut |_: &SimCycle<2, 5>| {}).unwrap();
        let fault = out.fault.expect("the run must fault");
        assert_eq!(fault.kind(), "tracking_error");
        assert_eq!(out.cycles, fault.k);
        let f = out.summary.fault.unwrap();
        assert_eq!((f.kind.as_str(), f.t_s), ("tracking_error", fault.t_s));
        assert!(f.message.contains("joint index 0"), "{}", f.message);
    }

    #[test]
    fn mismatched_periods_are_refused() {
        let mut setup = paper_setup(ControllerKind::Pd, LearningFilter::ZeroPhase3).unwrap();
        setup.dt_s = 2e-3;
        assert!(matches!(
            run_sim(setup, &mut |_: &SimCycle<2, 5>| {}),
            Err(SimSetupError::DtMismatch { .. })
        ));
    }
}
