//! Section 7: what the arm's size costs. For the paper's two-link arm and each URDF arm config
//! (by default the shipped `config/ur5.toml` and `config/panda.toml`): the compute times of
//! [`super::compute`] (cycle, law, plant step), the URDF dynamics kernels on the desired
//! trajectory's states (inverse dynamics by Newton-Euler, the standard and the base regressor,
//! the mass matrix), `halc sim` of the speed run's length, and for the largest arm
//! `halc launch --fast` of the same length.

use std::path::{Path, PathBuf};

use halc::config::{Config, PlantClock};
use halc::contract::monotonic_now_ns;
use halc::experiment::Experiment;
use halc::model::chain::BODY_PARAMETERS;
use halc::model::{ControllerModel, RegressorModel};
use halc::trajectory::Desired;
use nalgebra::DMatrix;
use serde::Serialize;

use super::compute::{measure_compute, ComputeTimes, WARM_UP_CYCLES};
use super::dist::Distribution;
use super::runs::{self, LaunchSpec, Speed};
use super::BenchError;

/// The URDF arm configs measured when none are given (relative to the working directory).
pub const DEFAULT_ARM_CONFIGS: [&str; 2] = ["config/ur5.toml", "config/panda.toml"];

/// The URDF kernels' times on one arm [us].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Kernels {
    /// `Chain::inverse_dynamics_into` (recursive Newton-Euler).
    pub inverse_dynamics: Distribution,
    /// `Chain::regressor_into`: all 10 n standard columns.
    pub regressor_standard: Distribution,
    /// The controller's base regressor (the columns the law adapts through).
    pub regressor_base: Distribution,
    /// `Chain::mass_matrix_into` (composite rigid bodies).
    pub mass_matrix: Distribution,
}

/// One arm's row.
#[derive(Debug, Clone, Serialize)]
pub struct ArmRow {
    /// The config file, or `paper default`.
    pub config: String,
    /// Joints.
    pub dof: usize,
    /// Parameters the law estimates.
    pub parameters: usize,
    /// Cycle, law and plant step on the closed loop.
    pub compute: ComputeTimes,
    /// The URDF kernels (none for the analytic two-link arm).
    pub kernels: Option<Kernels>,
    /// `halc sim` of the speed run's length, in-process.
    pub sim: Speed,
}

/// `halc launch --fast` of the largest arm.
#[derive(Debug, Clone, Serialize)]
pub struct ArmFastRun {
    /// The config file.
    pub config: String,
    /// Joints.
    pub dof: usize,
    /// Whole command.
    pub speed: Speed,
    /// Records dropped: controller, plant.
    pub drops: (u64, Option<u64>),
}

/// Section 7.
#[derive(Debug, Clone, Serialize)]
pub struct ArmSection {
    /// One row per arm, the paper's first.
    pub rows: Vec<ArmRow>,
    /// The largest arm over two processes.
    pub fast: Option<ArmFastRun>,
    /// Default configs not found (not run from a checkout).
    pub skipped: Vec<String>,
}

/// Named arm configs to measure.
pub type ArmConfigs = Vec<(String, Config)>;

/// The configs to measure: `given`, or the defaults that exist (the others listed as skipped).
/// A given config that cannot be loaded is an error.
pub fn arm_configs(given: &[PathBuf]) -> Result<(ArmConfigs, Vec<String>), BenchError> {
    let mut found = Vec::new();
    let mut skipped = Vec::new();
    let load = |path: &Path| {
        Config::load(path).map_err(|e| BenchError::ArmConfig {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    };
    if given.is_empty() {
        for name in DEFAULT_ARM_CONFIGS {
            let path = Path::new(name);
            if path.is_file() {
                found.push((name.to_owned(), load(path)?));
            } else {
                skipped.push(name.to_owned());
            }
        }
    } else {
        for path in given {
            found.push((path.display().to_string(), load(path)?));
        }
    }
    Ok((found, skipped))
}

/// Times the URDF kernels on `samples` states of the desired trajectory (after a warm-up).
fn measure_kernels(experiment: &Experiment, samples: u64) -> Option<Kernels> {
    let ControllerModel::Urdf(model) = experiment.controller_model() else {
        return None;
    };
    let chain = model.chain();
    let n = chain.dof();
    let mut desired = Desired::zeros(n);
    let mut tau = vec![0.0; n];
    let mut y_standard = DMatrix::zeros(n, BODY_PARAMETERS * n);
    let mut y_base = DMatrix::zeros(n, model.parameter_count());
    let mut m = DMatrix::zeros(n, n);
    let mut times: [Vec<u64>; 4] = std::array::from_fn(|_| Vec::with_capacity(samples as usize));
    let dt_s = experiment.dt_s();
    for k in 0..WARM_UP_CYCLES + samples {
        experiment
            .trajectory
            .sample_into(k as f64 * dt_s, &mut desired);
        let (q, qd, qdd) = (
            desired.q.as_slice(),
            desired.qd.as_slice(),
            desired.qdd.as_slice(),
        );
        let t0 = monotonic_now_ns();
        chain.inverse_dynamics_into(q, qd, qdd, &mut tau);
        let t1 = monotonic_now_ns();
        chain.regressor_into(q, qd, qd, qdd, &mut y_standard);
        let t2 = monotonic_now_ns();
        model.regressor_into(q, qd, qd, qdd, &mut y_base);
        let t3 = monotonic_now_ns();
        chain.mass_matrix_into(q, &mut m);
        let t4 = monotonic_now_ns();
        std::hint::black_box((&tau, &y_standard, &y_base, &m));
        if k >= WARM_UP_CYCLES {
            for (i, (a, b)) in [(t0, t1), (t1, t2), (t2, t3), (t3, t4)].iter().enumerate() {
                times[i].push(b - a);
            }
        }
    }
    let [mut id, mut ys, mut yb, mut mm] = times;
    Some(Kernels {
        inverse_dynamics: Distribution::from_ns(&mut id),
        regressor_standard: Distribution::from_ns(&mut ys),
        regressor_base: Distribution::from_ns(&mut yb),
        mass_matrix: Distribution::from_ns(&mut mm),
    })
}

/// Measures section 7: `paper` (the paper experiment of the other sections) and each of
/// `arms`, with `cycles` compute samples and `duration_s` speed runs.
pub fn measure_arms(
    paper: &Config,
    arms: ArmConfigs,
    skipped: Vec<String>,
    cycles: u64,
    duration_s: f64,
    launch: impl Fn(&str, Config) -> LaunchSpec,
) -> Result<ArmSection, BenchError> {
    let mut configs = vec![("paper default".to_owned(), paper.clone())];
    configs.extend(arms);
    let mut rows = Vec::new();
    for (name, config) in &mut configs {
        config.robot.name = paper.robot.name.clone();
        config.run.duration_s = duration_s;
        config.plant.clock = PlantClock::Lockstep;
        tracing::info!(config = %name, "7/7 arm size");
        let experiment = Experiment::new(config)?;
        rows.push(ArmRow {
            config: name.clone(),
            dof: experiment.dof(),
            parameters: experiment.parameter_count(),
            compute: measure_compute(&experiment, cycles)?,
            kernels: measure_kernels(&experiment, cycles),
            sim: runs::sim_speed(config)?,
        });
    }
    let largest = configs.iter().skip(1).max_by_key(|(_, c)| c.dof()).cloned();
    let fast = match largest {
        None => None,
        Some((name, config)) => {
            tracing::info!(config = %name, "7/7 arm size: halc launch --fast");
            let dof = config.dof();
            let period_s = config.control_loop.period_s();
            let run = runs::launch_run(&launch("fast-arm", config))?;
            Some(ArmFastRun {
                config: name,
                dof,
                speed: Speed {
                    simulated_s: run.timing.cycles as f64 * period_s,
                    wall_s: run.wall_s,
                },
                drops: (run.controller_drops, run.plant_drops()?),
            })
        }
    };
    Ok(ArmSection {
        rows,
        fast,
        skipped,
    })
}
