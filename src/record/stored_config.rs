//! The one way from a log back to what ran: its stored config, and the experiment that config
//! (or a what-if config) builds for the log's arrays.
//!
//! A URDF arm's stored config is resolved from the copies of its URDF files the log carries
//! ([`UrdfSource::Stored`]), not from the files as they are now: replay stays bit-exact after the
//! file was edited, moved or deleted, or on another machine. Logs written before logs carried the
//! copies fall back to the files.

use std::path::PathBuf;

use thiserror::Error;

use super::reader::LogReader;
use super::schema::Role;
use crate::config::{Config, ConfigError, UrdfSource};
use crate::experiment::{Experiment, ExperimentError};
use crate::model::urdf::UrdfError;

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
    /// A URDF copy the log carries cannot be used (not UTF-8, not a URDF, or not the config's arm).
    #[error("{path}: the copy of {} stored in the log cannot be used: {source}", urdf.display())]
    Urdf {
        /// The log.
        path: PathBuf,
        /// The URDF file the copy is of.
        urdf: PathBuf,
        /// Why.
        #[source]
        source: Box<UrdfError>,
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
    /// The validated config the run stored in its `halc.run` metadata, its URDF files read from
    /// the copies in the log (the files on disk only for a log without them).
    pub fn stored_config(&self) -> Result<Config, LogConfigError> {
        let path = self.path().to_path_buf();
        let text = self
            .config_toml()
            .ok_or_else(|| LogConfigError::Missing { path: path.clone() })?;
        let origin = format!("{} (stored config)", path.display());
        let urdfs = self.embedded_urdfs();
        for (urdf, copy) in urdfs {
            match std::fs::read(urdf) {
                Ok(now) if now == *copy => {}
                Ok(_) => tracing::info!(
                    "{}: {} differs from the copy stored in the log; the copy is used",
                    path.display(),
                    urdf.display()
                ),
                Err(_) => tracing::info!(
                    "{}: {} cannot be read; the copy stored in the log is used",
                    path.display(),
                    urdf.display()
                ),
            }
        }
        Config::from_stored_toml(text, &origin, UrdfSource::Stored(urdfs.clone())).map_err(
            |source| match source {
                ConfigError::StoredUrdf { urdf, source, .. } => {
                    LogConfigError::Urdf { path, urdf, source }
                }
                source => LogConfigError::Config {
                    path,
                    source: Box::new(source),
                },
            },
        )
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
