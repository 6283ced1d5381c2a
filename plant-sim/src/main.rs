//! `plant-sim`: the simulated arm (the two-link arm or a URDF chain of 1 to 8 joints, as
//! `[robot] model` says) served over the halc iceoryx2 contract by the drive runner, a thin CLI
//! edge over [`halc::plant::run_plant`].
//!
//! Exit codes: 0 after an orderly stop (SIGINT / SIGTERM, `--duration` reached), 1 on a runtime
//! failure (e.g. another plant-sim already serves the robot), 2 on a usage or config error (a
//! config that does not make a valid drive description included).
//! A second SIGINT / SIGTERM exits at once with 130; the log stays readable up to its last
//! written chunk. SIGUSR1 asks for the same orderly stop but is never counted as a second
//! signal: `halc launch` makes it plant-sim's parent-death signal (`PR_SET_PDEATHSIG`), which
//! Linux may deliver more than once (once per exiting thread of the parent).

use anyhow::Context as _;
use clap::{Parser, ValueEnum};
use halc::config::{Config, ConfigError, PlantClock, BUILT_IN_ORIGIN};
use halc::drive::install_stop_signals;
use halc::plant::{run_plant, PlantError, PlantOptions};
use halc::record::{check_log_name, LogFileError, LogNameError};
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code of a runtime failure.
const EXIT_FAILURE: u8 = 1;
/// Exit code of a usage or config error (clap uses the same for its usage errors).
const EXIT_USAGE: u8 = 2;
/// The config used when `--config` is not given, relative to the current directory.
const DEFAULT_CONFIG_PATH: &str = "config/paper.toml";

const AFTER_HELP: &str = "\
Config: --config FILE selects a TOML config. Without it, plant-sim reads config/paper.toml \
relative to the current directory if that file exists, and otherwise uses the built-in paper \
default (the same values). It reads [robot] name, [loop] rate_hz, [plant] and [record].

Without a controller, plant-sim waits (republishing state 0) until it is stopped. \
SIGINT/SIGTERM stop it in order: torque off, a last STOPPING state, the log finalised; a \
second signal exits at once (130). SIGUSR1 stops it in order and never counts as a second \
signal (halc launch uses it as plant-sim's parent-death signal).

Exit codes: 0 orderly stop, 1 runtime failure, 2 usage or config error.
Logging: RUST_LOG (default `info`) filters the log lines written to stderr.";

/// The simulated arm behind the halc drive contract (iceoryx2).
#[derive(Debug, Parser)]
#[command(name = "plant-sim", version, about, after_help = AFTER_HELP)]
struct Args {
    /// TOML config file [default: config/paper.toml if it exists, else the built-in paper default]
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Clock mode, replacing the config's plant.clock
    #[arg(long, value_enum)]
    clock: Option<ClockArg>,
    /// Directory of the plant log, replacing the config's record.dir
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Stem of the log file name: <DIR>/<STEM>-plant.mcap [default: <robot>-<UTC date-time>];
    /// no path separators, `..`, leading dot or control characters; an existing log is refused
    #[arg(long, value_name = "STEM", value_parser = parse_log_name)]
    log_name: Option<String>,
    /// Do not record a log
    #[arg(long)]
    no_record: bool,
    /// Stop after this much simulated time [s], at most 604800 (one week)
    #[arg(long, value_name = "S", value_parser = duration_seconds)]
    duration: Option<f64>,
    /// Stop once a controller has sent commands and then closed its command publisher
    #[arg(long)]
    exit_with_controller: bool,
    /// Serve the live view (Foxglove WebSocket, no authentication) on ADDR [default: the
    /// config's live.plant_address, else live.address with the port + 1: 127.0.0.1:8766]
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    live: Option<String>,
}

/// `--duration`: in `(0, MAX_RUN_DURATION_S]` (clap reports anything else as a usage error).
fn duration_seconds(text: &str) -> Result<f64, String> {
    halc::config::bounds::parse_seconds(text, halc::config::bounds::MAX_RUN_DURATION_S)
}

/// `--clock` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ClockArg {
    /// One period per received command (deterministic, as fast as the controller).
    Lockstep,
    /// Free-running at the control rate on the plant's own timer.
    Realtime,
}

impl From<ClockArg> for PlantClock {
    fn from(arg: ClockArg) -> Self {
        match arg {
            ClockArg::Lockstep => PlantClock::Lockstep,
            ClockArg::Realtime => PlantClock::Realtime,
        }
    }
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    halc::contract::init_iceoryx2_logging();
}

/// `--config`, else `config/paper.toml` if it exists, else the built-in default.
fn load_config(arg: Option<&PathBuf>) -> Result<Config, ConfigError> {
    let path = arg
        .cloned()
        .or_else(|| Some(PathBuf::from(DEFAULT_CONFIG_PATH)).filter(|p| p.is_file()));
    let config = match &path {
        Some(path) => Config::load(path)?,
        None => Config::paper_default(),
    };
    let origin = path.map_or(BUILT_IN_ORIGIN.to_owned(), |p| p.display().to_string());
    tracing::debug!(%origin, "config loaded");
    Ok(config)
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut config = load_config(args.config.as_ref())?;
    if let Some(address) = &args.live {
        config = config.with_live(Some(address.as_str()).filter(|a| !a.is_empty()), true)?;
    }
    let config_toml = config
        .to_toml_string()
        .context("cannot write the resolved config as TOML")?;
    let mut opts = PlantOptions::new(config, config_toml);
    opts.record &= !args.no_record;
    opts.out_dir = args.out_dir;
    opts.clock = args.clock.map(Into::into);
    opts.duration_s = args.duration;
    opts.log_stem = args.log_name;
    opts.stop_when_controller_leaves = args.exit_with_controller;
    if opts.record {
        // Before serving: never overwrite a log (the writer refuses too, but later).
        let log = opts.log_path();
        if log.symlink_metadata().is_ok() {
            return Err(LogFileError::Exists { path: log }.into());
        }
    }
    let stop = install_stop_signals("plant-sim")?;
    let report = run_plant(opts, stop)?;
    if let Some(path) = &report.log_path {
        tracing::info!(log = %path.display(), "plant log finalised");
    }
    Ok(())
}

/// `--log-name`: a usable file stem (clap reports a refused one as a usage error, exit 2).
fn parse_log_name(name: &str) -> Result<String, LogNameError> {
    check_log_name(name).map(|()| name.to_owned())
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_tracing();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // The context chain on one line, each cause once.
            eprintln!(
                "error: {}",
                halc::error_text::error_chain_text(err.as_ref())
            );
            // A config that describes no valid drive (e.g. a joint name over 31 bytes) is a
            // config error too.
            let config_error = |cause: &(dyn std::error::Error + 'static)| {
                cause.is::<ConfigError>()
                    || cause.is::<LogNameError>()
                    || matches!(cause.downcast_ref(), Some(LogFileError::Exists { .. }))
                    || cause
                        .downcast_ref::<PlantError>()
                        .is_some_and(|e| matches!(e, PlantError::Description(_)))
            };
            if err.chain().any(config_error) {
                ExitCode::from(EXIT_USAGE)
            } else {
                ExitCode::from(EXIT_FAILURE)
            }
        }
    }
}
