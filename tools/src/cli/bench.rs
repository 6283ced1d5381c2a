//! `halc bench`: the benchmark of issue 8 (loop lateness vs cyclictest, IPC round trip vs bare
//! iceoryx2, compute time, simulation speed, recording on vs off, optional memory soak), written
//! to a Markdown file (`BENCHMARKS.md` by default).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Args;
use halc_tools::bench::{render_markdown, run_bench, BenchOptions};

/// Arguments of `halc bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Markdown file to write the results to
    #[arg(long, value_name = "FILE", default_value = "BENCHMARKS.md")]
    pub out: PathBuf,
    /// Short runs (under a minute even in a debug build); the figures are indicative only
    #[arg(long)]
    pub quick: bool,
    /// Also run a real-time soak of N minutes sampling the resident memory of both processes
    #[arg(long, value_name = "N")]
    pub soak_minutes: Option<f64>,
    /// Pin the lateness loops (halc's and cyclictest) to this CPU [default: the last one]
    #[arg(long, value_name = "CPU")]
    pub cpu: Option<usize>,
    /// Directory for the benchmark runs' configs and logs [default: a temporary directory]
    #[arg(long, value_name = "DIR")]
    pub work_dir: Option<PathBuf>,
    /// Keep the runs' configs and logs (in --work-dir) instead of deleting them
    #[arg(long)]
    pub keep_runs: bool,
    /// A URDF arm config for the arm-size section (repeatable) [default: config/ur5.toml and
    /// config/panda.toml where they exist]
    #[arg(long = "arm", value_name = "FILE")]
    pub arms: Vec<PathBuf>,
    /// Also write the raw figures as JSON to this file
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Runs the benchmark and writes the Markdown (and optionally JSON) report.
pub fn run(args: &BenchArgs) -> anyhow::Result<ExitCode> {
    if let Some(minutes) = args.soak_minutes {
        if !(minutes.is_finite() && minutes > 0.0) {
            anyhow::bail!("--soak-minutes must be a positive number of minutes, got {minutes}");
        }
    }
    let halc_exe = std::env::current_exe().context("cannot find the halc executable")?;
    halc_tools::launch::find_plant_sim()?;
    let work_dir = args
        .work_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("halc-bench-{}", std::process::id())));
    let opts = BenchOptions {
        quick: args.quick,
        soak_minutes: args.soak_minutes,
        halc_exe,
        work_dir,
        keep_runs: args.keep_runs,
        arm_configs: args.arms.clone(),
        cpu: args.cpu,
    };
    let report = run_bench(&opts)?;
    let text = render_markdown(&report);
    std::fs::write(&args.out, &text)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    eprintln!("benchmark written to {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
