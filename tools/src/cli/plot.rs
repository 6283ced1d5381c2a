//! `halc plot`: the paper's figures (and a loop-lateness histogram) from a controller log.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use halc::record::LogReader;
use halc_tools::plot::{default_out_dir, plot_reader, PlotError};
use halc_tools::report::read_warnings;

use super::{EXIT_FAILURE, EXIT_USAGE};

/// Arguments of `halc plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// The controller's MCAP log
    #[arg(value_name = "LOG.mcap")]
    pub log: PathBuf,
    /// Output directory [default: <stem>-plots/ next to the log]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Writes the figures and lists them on stdout: exit 0, 2 for a log that cannot be read or
/// plotted, 1 when the figures cannot be written.
pub fn run(args: &PlotArgs) -> anyhow::Result<ExitCode> {
    let log = match LogReader::open(&args.log) {
        Ok(log) => log,
        Err(err) => {
            eprintln!("error: {err}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
    };
    for warning in read_warnings(log.report()) {
        eprintln!("warning: {}: {warning}", args.log.display());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&args.log));
    match plot_reader(&log, &out) {
        Ok(files) => {
            for file in files {
                println!("{}", file.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(err @ (PlotError::Log(_) | PlotError::PlantLog { .. })) => {
            eprintln!("error: {err}");
            Ok(ExitCode::from(EXIT_USAGE))
        }
        Err(err) => {
            eprintln!("error: {err}");
            Ok(ExitCode::from(EXIT_FAILURE))
        }
    }
}
