//! `halc conformance [--robot NAME] [--config FILE] [--json]`: checks a running drive.

use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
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
    /// Commands sent by the timing check
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub cycles: u32,
    /// How long to wait for the drive [s]
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub timeout: f64,
    /// Print the report as one JSON object on stdout
    #[arg(long)]
    pub json: bool,
}

/// Period, watchdog, dof, torque limits and clock come from the drive's description; the
/// config only names the robot (`--robot` replaces it). Exit 0 when every check passes, 1 when
/// any fails.
pub fn run(args: &ConformanceArgs) -> anyhow::Result<ExitCode> {
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        anyhow::bail!(
            "--timeout must be a positive number of seconds, got {}",
            args.timeout
        );
    }
    let robot = match &args.robot {
        Some(robot) => robot.clone(),
        None => args.config.load()?.config.robot.name.clone(),
    };
    let opts = ConformanceOptions {
        latency_cycles: args.cycles,
        connect_timeout: Duration::from_secs_f64(args.timeout),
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
