//! `halc compare`: the four controllers on the same plant, gains and trajectory, in one table
//! (and, with `--out`, one figure).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use halc::config::{Config, Overrides};
use halc_tools::compare::{compare, compare_figure, CompareError};

use super::{ConfigArg, EXIT_USAGE};

/// Arguments of `halc compare`.
#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Simulated duration [s], replacing the config's run.duration_s
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Print the table as one JSON object on stdout
    #[arg(long)]
    pub json: bool,
    /// Also write the comparison figure (PNG and SVG) into this directory
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

impl CompareArgs {
    /// The config values this command line replaces.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            controller: None,
            duration_s: self.duration,
        }
    }
}

/// Runs the comparison on `config` (overrides applied) and prints the table.
pub fn run(config: &Config, args: &CompareArgs) -> anyhow::Result<ExitCode> {
    let comparison = match compare(config) {
        Ok(c) => c,
        Err(err @ CompareError::Config { .. }) => {
            eprintln!("error: {err}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
        Err(err) => return Err(err).context("the comparison failed"),
    };
    if args.json {
        let text = serde_json::to_string(&comparison).context("cannot serialise the table")?;
        println!("{text}");
    } else {
        print!("{comparison}");
    }
    if let Some(dir) = &args.out {
        let files = compare_figure(&comparison, dir).context("cannot write the figure")?;
        for file in files {
            eprintln!("wrote {}", file.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
