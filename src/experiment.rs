//! Builds the runnable pieces of an experiment from a validated [`Config`].
//!
//! This is the one place that maps config sections onto the library's objects: the control law,
//! the trajectory, the true (plant) arm, the loop, RT and recorder settings. The in-process sim,
//! the controller daemon, plant-sim, replay and compare all build through it, so they cannot
//! disagree about what a config means.

use std::num::NonZeroU32;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::DVector;
use thiserror::Error;

use crate::config::{
    AdaptationGain, ArmModelKind, Config, PlantClock, RecordConfig, RtConfig, Scheduler,
};
use crate::contract::{DescriptionError, DriveClock, DriveDescription};
use crate::control::{normalized_adaptation_gains, HybridLaw, LawConfig, LawConfigError};
use crate::drive::{DriveLog, RunnerOptions};
use crate::live::LiveOptions;
use crate::model::chain::{UrdfPlant, UrdfRegressor};
use crate::model::{ArmState, ControllerModel, PlantModel, TwoLinkArm, TwoLinkParams};
use crate::record::{LogAccess, RecorderOptions, Role, Rotation};
use crate::rt::{LoopSettings, LoopSettingsError, RtSettings, SchedPolicy};
use crate::trajectory::{Trajectory, TrajectoryError};

/// The control law over the configured arm model.
pub type ArmLaw = HybridLaw<ControllerModel>;

/// Why a validated config could not be turned into runnable objects.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExperimentError {
    /// The trajectory was refused by the trajectory module.
    #[error("trajectory: {0}")]
    Trajectory(#[from] TrajectoryError),
    /// The law configuration was refused by the control module.
    #[error("controller: {0}")]
    Law(#[from] LawConfigError),
    /// The loop settings were refused by the rt module.
    #[error("loop: {0}")]
    Loop(#[from] LoopSettingsError),
    /// A URDF the config names could not be loaded (it changed since validation?).
    #[error("{key}: {message}")]
    Urdf {
        /// `robot.urdf.file` or `plant.urdf...`.
        key: &'static str,
        /// The loader's error.
        message: String,
    },
}

/// Everything a run needs, built once from a config.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The validated config it was built from.
    pub config: Config,
    /// The desired trajectory, sampled at the loop period.
    pub trajectory: Trajectory,
    /// The law's configuration (kind, gains, limits, memory sizes).
    pub law_config: LawConfig,
    /// The controller's model of the arm, built once.
    controller: ControllerModel,
    /// The simulated arm's truth, built once.
    plant: PlantModel,
}

impl Experiment {
    /// Builds the experiment of `config`.
    pub fn new(config: &Config) -> Result<Self, ExperimentError> {
        let dt_s = config.control_loop.period_s();
        let trajectory = Trajectory::new(&config.trajectory.segments(), dt_s)?;
        let c = &config.controller;
        let law_config = LawConfig {
            kind: c.kind,
            dt_s,
            alpha: DVector::from_column_slice(&c.alpha),
            k: DVector::from_column_slice(&c.k),
            k_l: DVector::from_column_slice(&c.k_l),
            k_a: DVector::zeros(0),
            beta: c.beta,
            filter: c.learning_filter,
            torque_limit_nm: DVector::from_column_slice(&c.torque_limit_nm),
            error_limit_rad: DVector::from_column_slice(&c.error_limit_rad),
            theta_hat0: DVector::from_column_slice(&c.theta_hat0),
            memory_capacity: trajectory.memory_capacity(),
        };
        let controller = controller_model(config)?;
        let plant = plant_model_with(config, &controller)?;
        let mut law_config = law_config;
        law_config.k_a = DVector::from_vec(match &c.k_a {
            AdaptationGain::PerParameter(k_a) => k_a.clone(),
            AdaptationGain::Normalized { rate } => {
                normalized_adaptation_gains(&controller, &trajectory, dt_s, *rate)
            }
        });
        let experiment = Self {
            config: config.clone(),
            trajectory,
            law_config,
            controller,
            plant,
        };
        // Build once so that every error surfaces here, not in the middle of a run.
        experiment.law()?;
        experiment.loop_settings()?;
        Ok(experiment)
    }

    /// Loop period [s].
    pub fn dt_s(&self) -> f64 {
        self.config.control_loop.period_s()
    }

    /// Cycles in the configured run length.
    pub fn cycles(&self) -> u64 {
        (self.config.run.duration_s / self.dt_s()).round() as u64
    }

    /// Number of joints of the configured arm.
    pub fn dof(&self) -> usize {
        self.config.dof()
    }

    /// Number of parameters the controller estimates.
    pub fn parameter_count(&self) -> usize {
        self.config.robot.parameter_count
    }

    /// Joint names, in joint order.
    pub fn joint_names(&self) -> Vec<String> {
        self.config
            .trajectory
            .joint_names()
            .into_iter()
            .map(str::to_owned)
            .collect()
    }

    /// The controller's model of the arm (`[robot] model`): what the regressor may know. For the
    /// two-link arm that is the link-1 length and gravity; the dynamic parameters are what the
    /// law estimates.
    pub fn controller_model(&self) -> ControllerModel {
        self.controller.clone()
    }

    /// A fresh control law (zero learning memory, `theta_hat(0)` from config).
    pub fn law(&self) -> Result<ArmLaw, LawConfigError> {
        HybridLaw::new(self.controller_model(), self.law_config.clone())
    }

    /// The simulated arm with the plant's true parameters.
    pub fn plant_model(&self) -> PlantModel {
        self.plant.clone()
    }

    /// The plant's state at `t = 0`.
    pub fn plant_initial_state(&self) -> ArmState {
        let p = &self.config.plant;
        ArmState::from_slices(&p.q0_rad, &p.qd0_rad_s)
    }

    /// RK4 sub-steps per period.
    pub fn substeps(&self) -> NonZeroU32 {
        NonZeroU32::new(self.config.plant.substeps).unwrap_or(NonZeroU32::MIN)
    }

    /// The controller's periodic-loop settings.
    pub fn loop_settings(&self) -> Result<LoopSettings, LoopSettingsError> {
        let l = &self.config.control_loop;
        let settings = LoopSettings {
            period_ns: l.period_ns,
            deadline_ns: l.deadline_ns(),
            max_consecutive_misses: l.max_consecutive_misses,
            spin_tail_ns: l.spin_tail_us * 1_000,
        };
        settings.validate()?;
        Ok(settings)
    }
}

/// The controller's model of the arm (`[robot] model`): what the regressor may know. For the
/// two-link arm that is the link-1 length and gravity; for a URDF arm its kinematics, from
/// which the base parameters follow (its inertias are only the nominal `theta_hat0`).
fn controller_model(config: &Config) -> Result<ControllerModel, ExperimentError> {
    match (&config.robot.model, &config.robot.urdf) {
        (ArmModelKind::TwoLink, _) => {
            let known = &config.robot.two_link;
            // Only l1 and g enter the regressor; the rest of the placeholder is never read.
            let mut params = TwoLinkParams::paper();
            params.l_m[0] = known.l1_m;
            params.gravity_m_s2 = known.gravity_m_s2;
            Ok(ControllerModel::TwoLink(TwoLinkArm::new(params)))
        }
        (ArmModelKind::Urdf, urdf) => {
            let u = urdf.as_ref().ok_or(ExperimentError::Urdf {
                key: "robot.urdf",
                message: "missing".to_owned(),
            })?;
            let arm = u.load().map_err(|e| ExperimentError::Urdf {
                key: "robot.urdf.file",
                message: e.to_string(),
            })?;
            Ok(ControllerModel::Urdf(UrdfRegressor::new(arm.chain)))
        }
    }
}

/// The simulated arm of `config` (`[plant]`, with its payload), its true parameters in the
/// controller's layout.
pub fn plant_model(config: &Config) -> Result<PlantModel, ExperimentError> {
    plant_model_with(config, &controller_model(config)?)
}

fn plant_model_with(
    config: &Config,
    controller: &ControllerModel,
) -> Result<PlantModel, ExperimentError> {
    match (controller, &config.plant.urdf) {
        (ControllerModel::TwoLink(_), _) => {
            let arm = &config.plant.two_link;
            Ok(PlantModel::TwoLink(TwoLinkArm::new(TwoLinkParams {
                m_kg: arm.m_kg,
                l_m: arm.l_m,
                lc_m: arm.lc_m,
                inertia_kgm2: arm.inertia_kgm2,
                gravity_m_s2: arm.gravity_m_s2,
            })))
        }
        (ControllerModel::Urdf(regressor), Some(p)) => {
            let arm = p.load().map_err(|e| ExperimentError::Urdf {
                key: "plant.urdf",
                message: e.to_string(),
            })?;
            Ok(PlantModel::Urdf(UrdfPlant::new(arm.chain, regressor)))
        }
        (ControllerModel::Urdf(_), None) => Err(ExperimentError::Urdf {
            key: "plant.urdf",
            message: "missing".to_owned(),
        }),
    }
}

/// The rt module's settings for a config `[rt]` (or `[plant.rt]`) table.
pub fn rt_settings(rt: &RtConfig) -> RtSettings {
    RtSettings {
        scheduler: match rt.scheduler {
            Scheduler::Fifo => SchedPolicy::Fifo,
            Scheduler::Other => SchedPolicy::Other,
        },
        priority: i32::from(rt.priority),
        require_scheduler: rt.require_scheduler,
        lock_memory: rt.lock_memory,
        require_lock_memory: rt.require_lock_memory,
        cpu: rt.cpu,
        require_cpu: rt.require_cpu,
        timer_slack_ns: rt.timer_slack_ns,
    }
}

/// The contract's clock of a config clock (`realtime` is the contract's free-running).
pub fn drive_clock(clock: PlantClock) -> DriveClock {
    match clock {
        PlantClock::Lockstep => DriveClock::Lockstep,
        PlantClock::Realtime => DriveClock::FreeRunning,
    }
}

/// The config clock of a contract clock.
pub fn plant_clock(clock: DriveClock) -> PlantClock {
    match clock {
        DriveClock::Lockstep => PlantClock::Lockstep,
        DriveClock::FreeRunning => PlantClock::Realtime,
    }
}

/// The description a drive configured by `config` announces: `clock`, the `[loop]` period,
/// `[plant] watchdog_ms` and `torque_limit_nm`, and the `[[trajectory.joint]]` names (the
/// names the controller of the same config expects).
pub fn drive_description(
    config: &Config,
    drive_name: &str,
    clock: PlantClock,
) -> Result<DriveDescription, DescriptionError> {
    DriveDescription::builder(drive_name, drive_clock(clock))
        .period_ns(config.control_loop.period_ns)
        .watchdog_ms(config.plant.watchdog_ms)
        .joints(
            &config.trajectory.joint_names(),
            &config.plant.torque_limit_nm,
        )
        .build()
}

/// The runner options of a drive process configured by `config`: its robot name, `[plant.rt]`,
/// the `[loop]` status interval; no log (the caller names the file), no period limit. `label`
/// names the process in its log lines and status line (`"plant-sim"`, `"serial-bridge"`).
pub fn drive_runner_options(config: &Config, label: &str) -> RunnerOptions {
    let mut opts = RunnerOptions::new(&config.robot.name, label);
    opts.rt = rt_settings(&config.plant.rt);
    // Validated (at most an hour); the conversion saturates rather than panics all the same.
    opts.status_interval =
        Duration::try_from_secs_f64(config.control_loop.status_interval_s).unwrap_or(Duration::MAX);
    opts
}

/// The log of a drive process configured by `config`, written to `path`: `[record]`'s
/// recorder options and the resolved config stored in it.
pub fn drive_log(config: &Config, path: PathBuf) -> Result<DriveLog, toml::ser::Error> {
    Ok(DriveLog {
        path,
        recorder: recorder_options(&config.record),
        config_toml: config.to_toml_string()?,
        extra: Default::default(),
        urdfs: config.urdf_files().into_iter().cloned().collect(),
    })
}

/// The live view of the process `role` as `[live]` configures it; `None` when it is off.
/// The controller serves on `live.address`, the plant on [`crate::config::LiveConfig::plant_address`].
pub fn live_options(config: &Config, role: Role) -> Option<LiveOptions> {
    let live = &config.live;
    live.enabled.then(|| LiveOptions {
        address: match role {
            Role::Controller => live.address,
            Role::Plant => live.plant_address(),
        },
        queue_len: live.queue_len,
        max_rate_hz: live.max_rate_hz.clone(),
        name: format!("halc {role} ({})", config.robot.name),
    })
}

/// The recorder's options for a config `[record]` table.
pub fn recorder_options(record: &RecordConfig) -> RecorderOptions {
    let rotate = match (record.rotate_s, record.rotate_mb) {
        // Validated (at most a week, 1 TB); the conversions saturate rather than panic.
        (Some(s), _) => Some(Rotation::Every(
            Duration::try_from_secs_f64(s).unwrap_or(Duration::MAX),
        )),
        (None, Some(mb)) => Some(Rotation::AtBytes(mb.saturating_mul(1_000_000))),
        (None, None) => None,
    };
    RecorderOptions {
        chunk_ms: record.chunk_ms,
        sync_interval_s: record.sync_interval_s,
        ring_capacity: record.ring_capacity,
        rotate,
        access: LogAccess::from_group(record.group.as_deref()),
        ..RecorderOptions::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{ControllerKind, LearningFilter};
    use crate::sim::paper_experiment;

    #[test]
    fn the_paper_config_is_the_built_in_paper_experiment() {
        let experiment = Experiment::new(&Config::paper_default()).unwrap();
        let paper = paper_experiment(ControllerKind::Hybrid, LearningFilter::ZeroPhase3).unwrap();
        assert_eq!(experiment.config, paper.config);
        assert_eq!(experiment.law_config, paper.law_config);
        assert_eq!(experiment.cycles(), 120_000);
    }

    #[test]
    fn the_paper_config_describes_the_drive_the_controller_expects() {
        let config = Config::paper_default();
        let d = drive_description(&config, "sim-arm", PlantClock::Realtime).unwrap();
        assert_eq!(d.clock(), Some(DriveClock::FreeRunning));
        assert_eq!(d.period_ns, config.control_loop.period_ns);
        assert_eq!(d.watchdog_ms, config.plant.watchdog_ms);
        assert_eq!(d.tau_limit_nm(), &config.plant.torque_limit_nm[..]);
        assert_eq!(
            d.joint_names().collect::<Vec<_>>(),
            config.trajectory.joint_names()
        );
        assert_eq!(
            plant_clock(drive_clock(PlantClock::Lockstep)),
            PlantClock::Lockstep
        );
    }
}
