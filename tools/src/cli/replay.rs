//! `halc replay LOG.mcap [--config FILE] [--out NEW.mcap] [--json]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Args;
use halc::config::Config;
use halc_tools::replay::{replay_log, replay_plant_log, ReplayError, ReplayOptions};

use super::{EXIT_FAILURE, EXIT_USAGE};

/// Arguments of `halc replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The controller log to replay
    #[arg(value_name = "LOG.mcap")]
    pub log: PathBuf,
    /// Replay the recorded states through this config instead of the stored one (a what-if;
    /// the plant is not re-simulated)
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write the recomputed cycles to this MCAP file
    #[arg(long, value_name = "NEW.mcap")]
    pub out: Option<PathBuf>,
    /// Print the result as one JSON object on stdout
    #[arg(long)]
    pub json: bool,
    /// LOG is a plant log: re-simulate it from its recorded torques and check the states
    #[arg(long, conflicts_with_all = ["config", "out"])]
    pub plant: bool,
}

/// Exit 0: every cycle identical; 1: a difference (named); 2: unreadable or foreign file, or a
/// log with no cycle to compare.
pub fn run(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    if args.plant {
        return run_plant(args);
    }
    let config = match &args.config {
        Some(path) => Some(Config::load(path)?),
        None => None,
    };
    let start = Instant::now();
    let report = match replay_log(
        &args.log,
        &ReplayOptions {
            config,
            out: args.out.clone(),
        },
    ) {
        Ok(report) => report,
        Err(
            e @ (ReplayError::Read(_)
            | ReplayError::NotAControllerLog { .. }
            | ReplayError::NoCycles { .. }
            | ReplayError::LogConfig(_)),
        ) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
        Err(e) => return Err(e.into()),
    };
    let wall = start.elapsed();
    for w in &report.warnings {
        eprintln!("warning: {}: {w}", args.log.display());
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    if report.what_if {
        eprintln!(
            "what-if replay: {} recorded states through {}; the plant is not re-simulated, so \
             states are the recorded ones{}",
            report.cycles,
            args.config
                .as_ref()
                .map_or("the stored config".into(), |p| p.display().to_string()),
            report
                .out
                .as_ref()
                .map_or(String::new(), |p| format!("; written to {}", p.display()))
        );
        if let Some(fault) = &report.fault {
            eprintln!("{fault}");
        }
        return Ok(ExitCode::SUCCESS);
    }
    if report.is_identical() {
        if !args.json {
            let changes = match report.changes {
                0 => String::new(),
                n => format!(", {n} recorded change(s) applied again"),
            };
            println!(
                "{} cycles identical ({:.2} s){changes}",
                report.cycles,
                wall.as_secs_f64()
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(m) = &report.first_mismatch {
        eprintln!(
            "cycle {} differs: {} recorded {:e} (bits {:#018x}), replayed {:e} (bits {:#018x}); {} \
             of the {} following cycles differ too",
            m.cycle,
            m.field,
            m.recorded,
            m.recorded_bits,
            m.replayed,
            m.replayed_bits,
            m.following_differing,
            report.cycles.saturating_sub(m.cycle + 1)
        );
    }
    if let Some(fault) = &report.fault {
        eprintln!("{fault}");
    }
    Ok(ExitCode::from(EXIT_FAILURE))
}

fn run_plant(args: &ReplayArgs) -> anyhow::Result<ExitCode> {
    let report = match replay_plant_log(&args.log) {
        Ok(report) => report,
        Err(
            e @ (ReplayError::Read(_)
            | ReplayError::NotAPlantLog { .. }
            | ReplayError::NoCycles { .. }
            | ReplayError::LogConfig(_)),
        ) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(EXIT_USAGE));
        }
        Err(e) => return Err(e.into()),
    };
    for w in &report.warnings {
        eprintln!("warning: {}: {w}", args.log.display());
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    if report.is_identical() {
        if !args.json {
            println!("{} plant states re-simulated identically", report.records);
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some((seq, field, recorded, replayed)) = &report.first_mismatch {
        eprintln!(
            "plant state {seq} differs: {field} recorded {recorded:e}, re-simulated {replayed:e}; \
             {} of {} states identical",
            report.identical, report.records
        );
    }
    Ok(ExitCode::from(EXIT_FAILURE))
}
