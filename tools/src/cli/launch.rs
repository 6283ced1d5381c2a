//! `halc run` (the controller daemon alone) and `halc launch` (plant-sim + controller).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::Args;
use halc::config::{Config, Overrides, PlantClock};
use halc::experiment::Experiment;
use halc::node::{
    controller_log_path, run_controller, ControllerError, ControllerOptions, ControllerReport,
};
use halc::record::{check_log_name, LogAccess, LogNameError};
use halc_tools::launch::{
    default_stem, find_plant_sim, launch, refuse_existing, run_files, LaunchError, LaunchOptions,
};

use super::{signals, ConfigArg, ControllerArg, LoadedConfig, EXIT_FAILURE};

/// Options shared by `halc run` and `halc launch`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Controller to run, replacing the config's controller.kind
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Run length [s] of trajectory time, replacing the config's run.duration_s
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Do not sleep between cycles: the lockstep plant sets the pace (faster than real time)
    #[arg(long)]
    pub fast: bool,
    /// Directory of the logs and the resolved config [default: the config's record.dir]
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// File stem of this run's files [default: run-<unix seconds>-<pid>]; no path separators,
    /// `..`, leading dot or control characters; a stem whose files exist is refused
    #[arg(long, value_name = "STEM", value_parser = parse_log_name)]
    pub log_name: Option<String>,
    /// Do not record MCAP logs
    #[arg(long)]
    pub no_record: bool,
    /// Serve the live view (Foxglove WebSocket, no authentication) on ADDR [default: the
    /// config's live.address, 127.0.0.1:8765]; `halc launch`'s plant-sim serves on the next
    /// port (or live.plant_address)
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    pub live: Option<String>,
    /// Print one JSON object (the `halc sim` summary plus "timing") on stdout
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the drive's services and first state [s], at most 3600
    #[arg(long, value_name = "S", default_value_t = 10.0, value_parser = wait_seconds)]
    pub drive_timeout: f64,
}

/// A wait [s] in `(0, MAX_WAIT_S]` (clap reports anything else as a usage error, exit 2).
pub fn wait_seconds(text: &str) -> Result<f64, String> {
    halc::config::bounds::parse_seconds(text, halc::config::bounds::MAX_WAIT_S)
}

impl RunArgs {
    fn prepare(
        &self,
    ) -> anyhow::Result<(LoadedConfig, Config, ControllerOptions, PathBuf, String)> {
        let loaded = self.config.load()?;
        let mut config = loaded.config.clone().with_overrides(&Overrides {
            controller: self.controller.map(Into::into),
            duration_s: self.duration,
        })?;
        if let Some(address) = &self.live {
            config = config.with_live(Some(address.as_str()).filter(|a| !a.is_empty()), false)?;
        }
        if self.fast {
            // Fast mode is not real time: two SCHED_FIFO processes ping-ponging without sleep
            // would take both cores from the recorder threads (and from everything else).
            for rt in [&mut config.rt, &mut config.plant.rt] {
                rt.scheduler = halc::config::Scheduler::Other;
                rt.require_scheduler = false;
            }
        }
        let experiment = Experiment::new(&config).context("cannot build the experiment")?;
        let config_toml = config
            .to_toml_string()
            .context("cannot serialise the resolved config")?;
        let out_dir = self
            .out_dir
            .clone()
            .unwrap_or_else(|| config.record.dir.clone());
        let stem = self.log_name.clone().unwrap_or_else(default_stem);
        let record = config.record.enabled && !self.no_record;
        let options = ControllerOptions {
            experiment,
            config_toml,
            log_path: record.then(|| controller_log_path(&out_dir, &stem)),
            live: halc::experiment::live_options(&config, halc::record::Role::Controller),
            fast: self.fast,
            // `wait_seconds` bounded it: the conversion cannot fail.
            drive_timeout: Duration::try_from_secs_f64(self.drive_timeout).unwrap_or(Duration::MAX),
            status_line: !self.fast,
            cycle_hook: None,
        };
        Ok((loaded, config, options, out_dir, stem))
    }
}

/// `--log-name`: a usable file stem (clap reports a refused one as a usage error, exit 2).
pub fn parse_log_name(name: &str) -> Result<String, LogNameError> {
    check_log_name(name).map(|()| name.to_owned())
}

/// `halc run`: the controller daemon against an already running drive.
pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let (loaded, config, options, out_dir, _stem) = args.prepare()?;
    if let Some(log) = &options.log_path {
        // Before waiting for the drive: the writer (which never overwrites) opens the log only
        // once the drive has announced itself.
        refuse_existing(std::slice::from_ref(log))?;
        LogAccess::from_group(config.record.group.as_deref()).create_dir(&out_dir)?;
    }
    tracing::info!(config = %loaded.origin(), "halc run");
    let stop = signals::stop_flag();
    let report = match run_controller(&options, stop) {
        Err(e @ ControllerError::StoppedBeforeStart { .. }) => return Ok(stopped_before_start(&e)),
        other => other?,
    };
    print_report(&report, args.json, &serde_json::to_value(&report)?)
}

/// A requested stop before the drive answered: nothing was commanded, a clean stop (exit 0).
fn stopped_before_start(e: &ControllerError) -> ExitCode {
    eprintln!("stop: {e}");
    ExitCode::SUCCESS
}

/// `halc launch`: plant-sim as a child process, then the controller.
pub fn launch_cmd(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let (loaded, config, options, out_dir, stem) = args.prepare()?;
    refuse_existing(&run_files(&out_dir, &stem, options.log_path.is_some()))?;
    let plant_exe = find_plant_sim()?;
    let plant_clock = if args.fast {
        PlantClock::Lockstep
    } else {
        config.plant.clock
    };
    tracing::info!(config = %loaded.origin(), plant = %plant_exe.display(), "halc launch");
    let stop = signals::stop_flag();
    let record = options.log_path.is_some();
    let report = launch(
        &LaunchOptions {
            controller: options,
            out_dir,
            stem,
            record,
            plant_exe,
            plant_clock,
        },
        stop,
    );
    let report = match report {
        Err(LaunchError::Controller(e @ ControllerError::StoppedBeforeStart { .. })) => {
            return Ok(stopped_before_start(&e))
        }
        other => other?,
    };
    let code = print_report(
        &report.controller,
        args.json,
        &serde_json::to_value(&report)?,
    )?;
    match (report.plant_exit_code, report.plant_exit_signal) {
        (Some(0), _) => Ok(code),
        (Some(status), _) => {
            eprintln!("error: plant-sim exited with status {status} (its error is above)");
            Ok(ExitCode::from(EXIT_FAILURE))
        }
        (None, Some(signal)) => {
            eprintln!(
                "error: plant-sim was killed by signal {signal}{}",
                if signal == libc::SIGKILL {
                    " (SIGKILL)"
                } else {
                    ""
                }
            );
            Ok(ExitCode::from(EXIT_FAILURE))
        }
        (None, None) => {
            eprintln!("error: plant-sim's exit status is unknown");
            Ok(ExitCode::from(EXIT_FAILURE))
        }
    }
}

fn print_report(
    report: &ControllerReport,
    json: bool,
    value: &serde_json::Value,
) -> anyhow::Result<ExitCode> {
    if json {
        println!("{}", serde_json::to_string(value)?);
    } else {
        print_human(report);
    }
    if report.stop.is_success() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("error: {}", report.stop.describe());
        Ok(ExitCode::from(EXIT_FAILURE))
    }
}

fn print_human(report: &ControllerReport) {
    let s = &report.summary;
    println!(
        "controller {} | {} cycles of {} s | stop: {}",
        s.controller,
        s.cycles,
        s.period_s,
        report.stop.describe()
    );
    for joint in &s.joints {
        if let (Some(first), Some(last)) = (joint.periods.first(), joint.periods.last()) {
            println!(
                "  {}: max |e| first period [{:.0}, {:.0}) s = {:.2} mrad, last period [{:.0}, {:.0}) s = {:.3} mrad",
                joint.name,
                first.start_s,
                first.end_s,
                first.max_abs_error * 1e3,
                last.start_s,
                last.end_s,
                last.max_abs_error * 1e3
            );
        }
    }
    let t = &report.timing;
    println!(
        "timing: {} cycles, {} skipped, {} deadline misses, {} stale | lateness us p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} | compute us p50 {:.1} p99 {:.1} max {:.1}",
        t.cycles,
        t.skipped,
        t.deadline_misses,
        t.stale,
        t.lateness_us.p50,
        t.lateness_us.p99,
        t.lateness_us.p999,
        t.lateness_us.max,
        t.compute_us.p50,
        t.compute_us.p99,
        t.compute_us.max
    );
    println!("rt: {}", serde_json::to_string(&t.rt).unwrap_or_default());
    println!("record drops: {}", report.record_drops);
    if let Some(live) = &report.live {
        println!(
            "live view {}: {} clients, {} messages dropped by client queues, {} by the hand-off",
            live.address,
            live.clients.len(),
            live.client_drops(),
            live.handoff_dropped
        );
    }
    if let Some(path) = &report.log_path {
        println!("controller log: {}", path.display());
    }
}
