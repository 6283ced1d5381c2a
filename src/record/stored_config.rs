//! The one way from a log back to what ran: its stored config, and the experiment that config
//! (or a what-if config) builds for the log's arrays.

use std::path::PathBuf;

use thiserror::Error;

use super::reader::LogReader;
use super::schema::Role;
use crate::config::{Config, ConfigError};
use crate::experiment::{Experiment, ExperimentError};

/// Why a log's config or experiment cannot be had.
#[derive(Debug, Error)]
pub enum LogConfigError {
    /// The `halc.run` metadata with the config is missing.
    #[error("{path}: the log has no stored config (halc.run metadata is missing)")]
    Missing {
        /// The log.
        path: PathBuf,
    },
    /// The stored config is not a valid config of this halc version.
    #[error("{path}: the stored config is invalid: {source}")]
    Config {
        /// The log.
        path: PathBuf,
        /// Why the config was refused.
        #[source]
        source: Box<ConfigError>,
    },
    /// The config could not be turned into an experiment.
    #[error("{path}: the config cannot be run: {source}")]
    Experiment {
        /// The log.
        path: PathBuf,
        /// Why the experiment could not be built.
        #[source]
        source: Box<ExperimentError>,
    },
    /// The log's arrays do not fit the config's arm.
    #[error(
        "{path}: the log has dof={dof}, n_params={n_params}; the config's arm has \
         dof={expected_dof}, n_params={expected_params}"
    )]
    Layout {
        /// The log.
        path: PathBuf,
        /// Joints in the log.
        dof: usize,
        /// Parameters in the log.
        n_params: usize,
        /// Joints of the config's arm.
        expected_dof: usize,
        /// Parameters of the config's arm (plant logs carry none).
        expected_params: usize,
    },
}

impl LogReader {
    /// The validated config the run stored in its `halc.run` metadata.
    pub fn stored_config(&self) -> Result<Config, LogConfigError> {
        let path = self.path().to_path_buf();
        let text = self
            .config_toml()
            .ok_or_else(|| LogConfigError::Missing { path: path.clone() })?;
        let origin = format!("{} (stored config)", path.display());
        Config::from_toml_str(text, &origin).map_err(|source| LogConfigError::Config {
            path,
            source: Box::new(source),
        })
    }

    /// The experiment of `config` (the stored one when `None`), refused when the log's arrays
    /// are not its arm's (a controller log's `theta_hat` has the model's parameter count, a
    /// plant log none).
    pub fn experiment(&self, config: Option<&Config>) -> Result<Experiment, LogConfigError> {
        let stored;
        let config = match config {
            Some(c) => c,
            None => {
                stored = self.stored_config()?;
                &stored
            }
        };
        let path = self.path().to_path_buf();
        let experiment = Experiment::new(config).map_err(|source| LogConfigError::Experiment {
            path: path.clone(),
            source: Box::new(source),
        })?;
        let layout = self.layout();
        let expected_params = match self.role() {
            Role::Controller => experiment.parameter_count(),
            Role::Plant => 0,
        };
        if layout.dof != experiment.dof() || layout.n_params != expected_params {
            return Err(LogConfigError::Layout {
                path,
                dof: layout.dof,
                n_params: layout.n_params,
                expected_dof: experiment.dof(),
                expected_params,
            });
        }
        Ok(experiment)
    }
}
