//! `halc report`: the run summary and timing figures of a controller log (or the figures of a
//! plant log), recomputed by the code that produced them live.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use halc::record::LogReader;
use halc_tools::report::{report_reader, LogReport};

use super::EXIT_USAGE;

/// Arguments of `halc report`.
#[derive(Debug, Clone, Args)]
pub struct ReportArgs {
    /// The MCAP log (controller or plant)
    #[arg(value_name = "LOG.mcap")]
    pub log: PathBuf,
    /// Print one JSON object on stdout (the `halc launch --json` object for a controller log)
    #[arg(long)]
    pub json: bool,
}

/// Reports on the log: exit 0 (warnings on stderr for a crashed or damaged log), 2 for a log that
/// cannot be read or holds nothing to report.
pub fn run(args: &ReportArgs) -> anyhow::Result<ExitCode> {
    let report = match LogReader::open(&args.log)
        .map_err(halc_tools::report::ReportError::from)
        .and_then(|log| report_reader(&log))
    {
        Ok(report) => report,
        Err(err) => {
            eprintln!("error: {err}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
    };
    for warning in report.warnings() {
        eprintln!("warning: {}: {warning}", args.log.display());
    }
    print(&report, args.json)?;
    Ok(ExitCode::SUCCESS)
}

fn print(report: &LogReport, json: bool) -> anyhow::Result<()> {
    if json {
        let text = report.to_json().context("cannot serialise the report")?;
        println!("{text}");
    } else {
        print!("{report}");
    }
    Ok(())
}
