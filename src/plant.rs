//! The plant-sim process, library side: the simulated arm ([`SimArm`]) built from the config,
//! described by the config, and served by the drive runner ([`run_drive`]), which records every
//! period to MCAP and stops cleanly. The `plant-sim` binary only parses arguments, installs the
//! signal handler and calls [`run_plant`].
//!
//! What plant-sim announces in its [`DriveDescription`] comes from the same config the
//! controller reads: `[loop] rate_hz` (period), `[plant] clock`, `watchdog_ms`,
//! `torque_limit_nm` and the `[[trajectory.joint]]` names ([`crate::experiment::drive_description`]).
//!
//! # Without a controller
//! The drive server repeats state 0 every 5 ms until the first command: a plant-sim started
//! without a controller waits like that until it is stopped. It never trips its watchdog while
//! disabled (nothing to make safe). In lockstep, once commands have flowed, an idle plant
//! republishes its newest state (same `seq`) every 5 ms, so a controller that connects later (a
//! restarted `halc run`) receives a state to answer.
//!
//! While disabled (before the first `ENABLED`, after `TORQUE_OFF`, a fault or the watchdog) the
//! simulated arm is braked: it holds its position with zero velocity.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use thiserror::Error;

use crate::config::{Config, PlantClock};
use crate::contract::{DescriptionError, DriveDescription};
use crate::drive::{run_drive, DriveLog, RunnerError, SimArm};
use crate::experiment::{drive_description, drive_runner_options, live_options, recorder_options};
use crate::record::Role;

pub use crate::drive::runner::default_log_stem;
pub use crate::drive::{RunnerReport as PlantReport, RunnerSummary as PlantSummary, StopReason};

/// Suffix of the plant log's file name: `<dir>/<stem>-plant.mcap`.
pub const PLANT_LOG_SUFFIX: &str = "-plant.mcap";

/// The drive name plant-sim announces.
pub const PLANT_DRIVE_NAME: &str = "sim-arm";

/// What [`run_plant`] runs.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// The validated config (robot name, `[loop]` period, `[plant]`, `[record]`, joint names).
    pub config: Config,
    /// The resolved config as TOML, written to the log's metadata and attachment.
    pub config_toml: String,
    /// Record the MCAP plant log (default: `record.enabled`).
    pub record: bool,
    /// Directory of the log, replacing `record.dir`.
    pub out_dir: Option<PathBuf>,
    /// Clock mode, replacing `plant.clock`.
    pub clock: Option<PlantClock>,
    /// Stop after this much simulated time [s] (rounded to whole periods); `None`: run until
    /// stopped.
    pub duration_s: Option<f64>,
    /// Stem of the log file name (`<stem>-plant.mcap`); default [`default_log_stem`].
    pub log_stem: Option<String>,
    /// Stop (orderly, exit 0) once a controller has sent commands and its command publisher is
    /// gone. Off by default: like a real drive, plant-sim runs until it is told to stop.
    pub stop_when_controller_leaves: bool,
    /// Test hook: called on the serving thread with `true` just before the serving loop and
    /// `false` just after it (before the shutdown), e.g. to count allocations in between.
    #[doc(hidden)]
    pub test_serving_hook: Option<fn(bool)>,
}

impl PlantOptions {
    /// Options for `config` with everything else from the config: record as `record.enabled`
    /// says, into `record.dir`, with `plant.clock`, no duration limit, the default stem.
    pub fn new(config: Config, config_toml: String) -> Self {
        let record = config.record.enabled;
        Self {
            config,
            config_toml,
            record,
            out_dir: None,
            clock: None,
            duration_s: None,
            log_stem: None,
            stop_when_controller_leaves: false,
            test_serving_hook: None,
        }
    }

    /// The clock mode in effect.
    pub fn clock(&self) -> PlantClock {
        self.clock.unwrap_or(self.config.plant.clock)
    }

    /// The log file this run writes (also when recording is off: where it would be).
    pub fn log_path(&self) -> PathBuf {
        let dir = self
            .out_dir
            .clone()
            .unwrap_or_else(|| self.config.record.dir.clone());
        let stem = self
            .log_stem
            .clone()
            .unwrap_or_else(|| default_log_stem(&self.config.robot.name));
        dir.join(format!("{stem}{PLANT_LOG_SUFFIX}"))
    }

    /// The description plant-sim announces.
    pub fn description(&self) -> Result<DriveDescription, DescriptionError> {
        drive_description(&self.config, PLANT_DRIVE_NAME, self.clock())
    }
}

/// Why plant-sim could not run or stopped on an error.
#[derive(Debug, Error)]
pub enum PlantError {
    /// `duration_s` is not finite and positive, or shorter than one period.
    #[error("plant duration {duration_s} s must be finite and at least one control period")]
    InvalidDuration {
        /// The rejected duration [s].
        duration_s: f64,
    },
    /// The config does not make a valid drive description (e.g. a joint name too long).
    #[error("the config does not describe a drive: {0}")]
    Description(#[source] DescriptionError),
    /// The simulated arm could not be built (a URDF that no longer loads).
    #[error("the simulated arm: {0}")]
    Arm(#[source] crate::experiment::ExperimentError),
    /// The runner failed (services, RT set-up, log, serving).
    #[error(transparent)]
    Runner(#[from] RunnerError),
}

/// `"lockstep"` / `"realtime"` (the config's names).
pub fn clock_name(clock: PlantClock) -> &'static str {
    match clock {
        PlantClock::Lockstep => "lockstep",
        PlantClock::Realtime => "realtime",
    }
}

/// Runs plant-sim until `stop` is set (or the duration limit / controller exit, see
/// [`PlantOptions`]), then stops in order and returns the report. See the module docs.
pub fn run_plant(opts: PlantOptions, stop: &AtomicBool) -> Result<PlantReport, PlantError> {
    let config = &opts.config;
    let max_periods = match opts.duration_s {
        None => None,
        Some(duration_s) => {
            let periods = duration_s / config.control_loop.period_s();
            if !(periods.is_finite() && periods.round() >= 1.0) {
                return Err(PlantError::InvalidDuration { duration_s });
            }
            Some(periods.round() as u64)
        }
    };
    let description = opts.description().map_err(PlantError::Description)?;
    let mut runner = drive_runner_options(config, "plant-sim");
    runner.max_periods = max_periods;
    runner.stop_when_controller_leaves = opts.stop_when_controller_leaves;
    runner.test_serving_hook = opts.test_serving_hook;
    runner.live = live_options(config, Role::Plant);
    if opts.record {
        runner.log = Some(DriveLog {
            path: opts.log_path(),
            recorder: recorder_options(&config.record),
            config_toml: opts.config_toml.clone(),
            extra: Default::default(),
            urdfs: config.urdf_files().into_iter().cloned().collect(),
        });
    }
    let arm = SimArm::from_config(config).map_err(PlantError::Arm)?;
    Ok(run_drive(arm, &description, &runner, stop)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_log_path_is_dir_stem_plant_mcap_with_the_overrides() {
        let mut opts = PlantOptions::new(Config::paper_default(), String::new());
        assert!(opts.record);
        assert_eq!(opts.clock(), PlantClock::Lockstep);
        opts.out_dir = Some(PathBuf::from("/tmp/x"));
        opts.log_stem = Some("run7".into());
        opts.clock = Some(PlantClock::Realtime);
        assert_eq!(opts.log_path(), PathBuf::from("/tmp/x/run7-plant.mcap"));
        assert_eq!(opts.clock(), PlantClock::Realtime);
        let default = PlantOptions::new(Config::paper_default(), String::new()).log_path();
        let name = default.file_name().unwrap().to_str().unwrap().to_owned();
        assert!(default.starts_with("runs"), "{default:?}");
        assert!(
            name.starts_with("paper-arm-2") && name.ends_with("-plant.mcap"),
            "{name}"
        );
    }

    #[test]
    fn a_duration_shorter_than_a_period_is_refused_before_anything_is_opened() {
        let mut opts = PlantOptions::new(Config::paper_default(), String::new());
        opts.duration_s = Some(1e-5);
        let stop = AtomicBool::new(true);
        let err = run_plant(opts.clone(), &stop).unwrap_err();
        assert!(matches!(err, PlantError::InvalidDuration { .. }), "{err}");
        opts.duration_s = Some(f64::NAN);
        assert!(matches!(
            run_plant(opts, &stop),
            Err(PlantError::InvalidDuration { .. })
        ));
    }
}
