//! The in-process closed loop behind `halc sim` and the paper tests: law + trajectory + RK4 plant.
//!
//! Cycle `k` at trajectory time `t = k dt`: sample the trajectory, step the law on the plant's state,
//! hand the cycle to an observer, feed the summary, then integrate the plant over one period under the
//! held torque. No IPC, no sleeping, no allocation per cycle. A control fault stops the run and is
//! reported in the outcome (never a panic, never NaN).

use std::num::NonZeroU32;

use nalgebra::DVector;
use thiserror::Error;

use crate::config::Config;
use crate::control::{ControlFault, ControlOutput, ControllerKind, HybridLaw, LearningFilter};
use crate::experiment::{Experiment, ExperimentError};
use crate::fault::FaultKind;
use crate::model::{ArmDynamics, ArmState, ControllerModel, PlantModel, RegressorModel, Rk4};
use crate::summary::{CycleSample, RunSummary, SummaryBuilder};
use crate::trajectory::{Desired, Trajectory};

/// Everything a closed-loop run needs. `Pl` is the plant (true arm), `M` the law's model.
#[derive(Debug, Clone)]
pub struct SimSetup<Pl, M> {
    /// The simulated arm, with the true parameters.
    pub plant: Pl,
    /// The plant's state at `t = 0`.
    pub initial: ArmState,
    /// RK4 sub-steps per control period.
    pub substeps: NonZeroU32,
    /// The control law (its config holds the controller kind and gains).
    pub law: HybridLaw<M>,
    /// The desired trajectory.
    pub trajectory: Trajectory,
    /// Control period [s]; must equal the law's and the trajectory's.
    pub dt_s: f64,
    /// Run length [s]; the run has `round(duration_s / dt_s)` cycles.
    pub duration_s: f64,
    /// Joint names for the summary.
    pub joint_names: Vec<String>,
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
    /// The setup's joint counts disagree (plant, law, trajectory, initial state, names).
    #[error(
        "joint counts differ: plant {plant}, law {law}, trajectory {trajectory}, initial state \
         {initial}, names {names}"
    )]
    DofMismatch {
        /// The plant's dof.
        plant: usize,
        /// The law's dof.
        law: usize,
        /// The trajectory's dof.
        trajectory: usize,
        /// The initial state's dof.
        initial: usize,
        /// The number of joint names.
        names: usize,
    },
}

/// One completed control cycle, as the observer sees it (borrowed from the loop's buffers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCycle<'a> {
    /// Cycle index.
    pub k: u64,
    /// Trajectory time `k dt` [s].
    pub t_s: f64,
    /// The plant state the law measured.
    pub state: &'a ArmState,
    /// The desired motion.
    pub desired: &'a Desired,
    /// What the law produced (its `u` is what the plant receives).
    pub output: &'a ControlOutput,
}

impl SimCycle<'_> {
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
    /// `tracking_error`, `non_finite`, ... (see [`ControlFault::kind`]).
    pub fn kind(&self) -> FaultKind {
        self.fault.kind()
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    /// Cycles that produced a torque.
    pub cycles: u64,
    /// Why the run stopped early, if it did.
    pub fault: Option<SimFault>,
    /// The per-period summary (the `halc sim --json` object).
    pub summary: RunSummary,
    /// The final parameter estimate.
    pub theta_hat: DVector<f64>,
    /// The plant's true parameters.
    pub theta_true: Vec<f64>,
    /// The plant's state at the end of the run.
    pub final_state: ArmState,
}

/// Run the closed loop, calling `observer` once per completed cycle.
pub fn run_sim<Pl, M>(
    setup: SimSetup<Pl, M>,
    observer: &mut impl FnMut(&SimCycle<'_>),
) -> Result<SimOutcome, SimSetupError>
where
    Pl: ArmDynamics,
    M: RegressorModel,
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
    let dof = plant.dof();
    if [
        law.dof(),
        trajectory.dof(),
        initial.dof(),
        joint_names.len(),
    ]
    .iter()
    .any(|&n| n != dof)
    {
        return Err(SimSetupError::DofMismatch {
            plant: dof,
            law: law.dof(),
            trajectory: trajectory.dof(),
            initial: initial.dof(),
            names: joint_names.len(),
        });
    }
    let kind: ControllerKind = law.config().kind;
    let mut summary = SummaryBuilder::for_trajectory(&trajectory, &joint_names, kind, duration_s);
    let total = (duration_s / dt_s).round() as u64;
    let mut state = initial;
    let mut desired = Desired::zeros(dof);
    let mut rk4 = Rk4::new(dof);
    let mut fault = None;
    for k in 0..total {
        let t_s = k as f64 * dt_s;
        trajectory.sample_into(t_s, &mut desired);
        let output = match law.step(state.q.as_slice(), state.qd.as_slice(), &desired) {
            Ok(out) => out,
            Err(f) => {
                fault = Some(SimFault { k, t_s, fault: f });
                break;
            }
        };
        let cycle = SimCycle {
            k,
            t_s,
            state: &state,
            desired: &desired,
            output,
        };
        observer(&cycle);
        // Windows cover [0, total) by construction, so a sample in order is always accepted.
        summary
            .push(&cycle.summary_sample())
            .expect("sim samples lie inside the trajectory's period windows");
        rk4.step(&plant, &mut state, output.u.as_slice(), dt_s, substeps);
    }
    if let Some(f) = &fault {
        summary.set_fault(f.kind(), f.t_s, f.fault.to_string());
    }
    let theta_hat = law.theta_hat().clone();
    let theta_true = plant.true_parameters();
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

/// The paper's experiment (`config/paper.toml`, [`Config::paper_default`]) with controller
/// `kind` and learning filter `filter`: the same set-up `halc sim` builds from that file.
pub fn paper_setup(
    kind: ControllerKind,
    filter: LearningFilter,
) -> Result<SimSetup<PlantModel, ControllerModel>, ExperimentError> {
    let mut config = Config::paper_default();
    config.controller.kind = kind;
    config.controller.learning_filter = filter;
    Experiment::new(&config)?.sim_setup()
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
        let out = run_sim(setup, &mut |c: &SimCycle<'_>| {
            seen += 1;
            last_k = Some(c.k);
            assert_eq!(c.t_s, c.k as f64 * 1e-3);
        })
        .unwrap();
        assert_eq!((seen, out.cycles, last_k), (5000, 5000, Some(4999)));
        assert!(out.fault.is_none() && out.summary.fault.is_none());
        assert_eq!(out.summary.joints[0].periods.len(), 2);
        assert_eq!(out.summary.joints[1].periods.len(), 2);
        assert_eq!(out.summary.theta_true, out.theta_true);
    }

    #[test]
    fn a_tight_error_limit_stops_the_run_with_a_reported_fault() {
        let mut setup = paper_setup(ControllerKind::Pd, LearningFilter::ZeroPhase3).unwrap();
        setup.duration_s = 10.0;
        let mut cfg = setup.law.config().clone();
        cfg.error_limit_rad = DVector::from_vec(vec![0.01, 1.0]);
        setup.law = HybridLaw::new(setup.law.model().clone(), cfg).unwrap();
        let out = run_sim(setup, &mut |_: &SimCycle<'_>| {}).unwrap();
        let fault = out.fault.expect("the run must fault");
        assert_eq!(fault.kind(), FaultKind::TrackingError);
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
            run_sim(setup, &mut |_: &SimCycle<'_>| {}),
            Err(SimSetupError::DtMismatch { .. })
        ));
    }
}
