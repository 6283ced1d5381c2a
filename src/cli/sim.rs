//! `halc sim`: the in-process closed loop (law + simulated arm), no IPC, no sleeping.

use std::process::ExitCode;

use clap::Args;
use halc::config::{Config, Overrides};

use super::{ConfigArg, ControllerArg};

/// Arguments of `halc sim`.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Controller to run, replacing the config's controller.kind
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Simulated duration [s], replacing the config's run.duration_s
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Print one JSON summary object on stdout instead of the per-period table
    #[arg(long)]
    pub json: bool,
}

impl SimArgs {
    /// The config values this command line replaces.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            controller: self.controller.map(Into::into),
            duration_s: self.duration,
        }
    }
}

/// Runs the simulation described by `config` (overrides already applied) and prints its summary.
///
/// Not wired yet: the simulator (`halc::sim::run_sim`) lands on another branch; the lead
/// connects it here. Until then this reports that, as a runtime failure (exit 1).
pub fn run(config: &Config, args: &SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!(
        "halc sim is not wired yet: the simulator is not on this branch (would run {} for {} s, \
         json = {})",
        config.controller.kind,
        config.run.duration_s,
        args.json
    )
}
