//! Controller compute time per cycle: a timing loop around the real control cycle on the
//! paper experiment's closed loop (the arm integrated by the RK4 model between steps, untimed),
//! with a warm-up and exact percentiles.
//!
//! Three figures: [`ControlCycle::step`] (what the daemon runs per cycle: state checks, start-up
//! phase, trajectory sample, law, command), [`halc::control::HybridLaw::step`] alone (the law on
//! a precomputed desired sample) and the plant's [`Rk4::step`] over one period (what plant-sim
//! integrates per cycle), all on the same closed loop.

use halc::contract::MAX_DOF;
use halc::contract::{monotonic_now_ns, JointState, MessageError};
use halc::control::{ControlFault, LawConfigError};
use halc::experiment::Experiment;
use halc::model::Rk4;
use halc::node::{ControlCycle, CycleStop};
use halc::trajectory::Desired;
use serde::Serialize;
use thiserror::Error;

use super::dist::Distribution;

/// Cycles run before measuring.
pub const WARM_UP_CYCLES: u64 = 2_000;

/// The compute-time distributions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComputeTimes {
    /// `ControlCycle::step` [us].
    pub cycle_step: Distribution,
    /// `HybridLaw::step` [us].
    pub law_step: Distribution,
    /// The plant's `Rk4::step` over one period, with the configured substeps [us].
    pub plant_step: Distribution,
}

/// Why the micro-benchmark failed.
#[derive(Debug, Error)]
pub enum ComputeError {
    /// The law could not be built.
    #[error("{0}")]
    Law(#[from] LawConfigError),
    /// The control cycle stopped.
    #[error("{0}")]
    Cycle(#[from] CycleStop),
    /// The law faulted.
    #[error("control law: {0}")]
    Control(#[from] ControlFault),
    /// A state message could not be built.
    #[error("{0}")]
    Message(#[from] MessageError),
}

/// Times `cycles` steps (after [`WARM_UP_CYCLES`]) of the cycle and of the law.
pub fn measure_compute(experiment: &Experiment, cycles: u64) -> Result<ComputeTimes, ComputeError> {
    let total = WARM_UP_CYCLES + cycles;
    let model = experiment.plant_model();
    let dof = experiment.dof();
    let mut rk4 = Rk4::new(dof);
    let substeps = experiment.substeps();
    let dt_s = experiment.dt_s();
    let mut times = Vec::with_capacity(cycles as usize);
    let mut plant_times = Vec::with_capacity(cycles as usize);

    // The cycle, closed around the simulated arm.
    let mut cycle = ControlCycle::new(experiment)?;
    let mut arm = experiment.plant_initial_state();
    let mut state =
        JointState::from_slices(arm.q.as_slice(), arm.qd.as_slice(), &[0.0; MAX_DOF][..dof])?;
    for k in 0..total {
        state.seq = k;
        state.q[..dof].copy_from_slice(arm.q.as_slice());
        state.qd[..dof].copy_from_slice(arm.qd.as_slice());
        let t0 = monotonic_now_ns();
        let out = cycle.step(k, &state)?;
        let t1 = monotonic_now_ns();
        std::hint::black_box(&out);
        if k >= WARM_UP_CYCLES {
            times.push(t1 - t0);
        }
        let tau = out.command.tau;
        let t0 = monotonic_now_ns();
        rk4.step(&model, &mut arm, &tau[..dof], dt_s, substeps);
        let t1 = monotonic_now_ns();
        if k >= WARM_UP_CYCLES {
            plant_times.push(t1 - t0);
        }
    }
    let cycle_step = Distribution::from_ns(&mut times);

    // The law alone, on the same kind of closed loop.
    times.clear();
    let mut law = experiment.law()?;
    let mut arm = experiment.plant_initial_state();
    let mut desired = Desired::zeros(dof);
    for k in 0..total {
        experiment
            .trajectory
            .sample_into(k as f64 * dt_s, &mut desired);
        let t0 = monotonic_now_ns();
        let out = law.step(arm.q.as_slice(), arm.qd.as_slice(), &desired)?;
        let t1 = monotonic_now_ns();
        std::hint::black_box(&out);
        if k >= WARM_UP_CYCLES {
            times.push(t1 - t0);
        }
        rk4.step(&model, &mut arm, out.u.as_slice(), dt_s, substeps);
    }
    Ok(ComputeTimes {
        cycle_step,
        law_step: Distribution::from_ns(&mut times),
        plant_step: Distribution::from_ns(&mut plant_times),
    })
}
