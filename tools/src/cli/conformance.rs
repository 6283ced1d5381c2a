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

/// Period, watchdog, dof and torque limits come from the config (the drive's `[plant]` and
/// `[loop]`); exit 0 when every check passes, 1 when any fails.
pub fn run(args: &ConformanceArgs) -> anyhow::Result<ExitCode> {
    let loaded = args.config.load()?;
    let config = &loaded.config;
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        anyhow::bail!(
            "--timeout must be a positive number of seconds, got {}",
            args.timeout
        );
    }
    let robot = args
        .robot
        .clone()
        .unwrap_or_else(|| config.robot.name.clone());
    let limit = config
        .plant
        .torque_limit_nm
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let mut opts = ConformanceOptions::new(
        config.control_loop.period_ns,
        config.plant.watchdog_ms,
        config.dof(),
    )
    .with_tau_limit(limit);
    opts.latency_cycles = args.cycles;
    opts.connect_timeout = Duration::from_secs_f64(args.timeout);
    let report = run_conformance(&robot, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{report}");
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
