//! `halc conformance [--robot NAME] [--config FILE] [--json]`: checks a running drive.

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use halc::config::bounds::MAX_CONFORMANCE_CYCLES;
use halc::drive::conformance::{run as run_conformance, ConformanceOptions};

use super::{ConfigArg, EXIT_FAILURE};

/// Arguments of `halc conformance`.
#[derive(Debug, Clone, Args)]
pub struct ConformanceArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Robot whose drive to check [default: the config's robot.name]
    #[arg(long, value_name = "NAME")]
    pub robot: Option<String>,
    /// Commands sent by the timing check, 1 to 1000000
    #[arg(long, value_name = "N", default_value_t = 1000,
          value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_CONFORMANCE_CYCLES)))]
    pub cycles: u32,
    /// How long to wait for the drive [s], at most 3600
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = super::launch::wait_seconds)]
    pub timeout: f64,
    /// Print the report as one JSON object on stdout
    #[arg(long)]
    pub json: bool,
}

/// Period, watchdog, dof, torque limits and clock come from the drive's description; the
/// config only names the robot (`--robot` replaces it). Exit 0 when every check passes, 1 when
/// any fails.
pub fn run(args: &ConformanceArgs) -> anyhow::Result<ExitCode> {
    let robot = match &args.robot {
        Some(robot) => robot.clone(),
        None => args.config.load()?.config.robot.name.clone(),
    };
    let opts = ConformanceOptions {
        latency_cycles: args.cycles,
        // `wait_seconds` bounded it: the conversion cannot fail.
        connect_timeout: Duration::try_from_secs_f64(args.timeout).unwrap_or(Duration::MAX),
        ..ConformanceOptions::default()
    };
    let report = run_conformance(&robot, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{report}");
    }
    if report.all_passed() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "error: drive `{robot}` failed: {}",
            report.failed().join(", ")
        );
        Ok(ExitCode::from(EXIT_FAILURE))
    }
}
