//! The command line: clap definitions, config discovery and overrides, exit codes.
//!
//! Each subcommand has its own module with a `run` function; this module only parses, picks the
//! config and dispatches.

pub mod bench;
mod check_config;
pub mod compare;
pub mod conformance;
pub mod ctl;
pub mod launch;
pub mod model;
pub mod plot;
pub mod replay;
pub mod report;
pub mod signals;
pub mod sim;

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::{Args, CommandFactory as _, Parser, Subcommand, ValueEnum};
use halc::config::{Config, ConfigError};
use halc::control::ControllerKind;
use halc::record::{LogFileError, LogNameError};

/// Exit code of a run that failed or faulted at run time.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code of a usage or config error (clap uses the same for its usage errors).
pub const EXIT_USAGE: u8 = 2;

/// The config used when `--config` is not given, relative to the current directory.
pub const DEFAULT_CONFIG_PATH: &str = "config/paper.toml";

const AFTER_HELP: &str = "\
Config: --config FILE selects a TOML config. Without it, halc reads config/paper.toml \
relative to the current directory if that file exists, and otherwise uses the built-in \
paper default (the same values). `halc check-config` prints the resolved config.

Exit codes: 0 success, 1 runtime failure or fault, 2 usage or config error.
Logging: RUST_LOG (default `info`) filters the log lines written to stderr.";

/// halc: a real-time hybrid adaptive and learning controller for robot arms.
#[derive(Debug, Parser)]
// `about` is the core's description (not halc-tools'), as when the binary was in the halc package.
#[command(
    name = "halc",
    version,
    about = "Real-time hybrid adaptive and learning controller daemon for robot arms",
    after_help = AFTER_HELP
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the closed loop in one process (law + simulated arm), no IPC, no sleeping.
    #[command(after_help = AFTER_HELP)]
    Sim(sim::SimArgs),
    /// Validate a config and print it resolved (every key explicit) as TOML on stdout.
    #[command(after_help = AFTER_HELP)]
    CheckConfig(ConfigArg),
    /// Run the controller daemon against a drive that is already running (plant-sim or real).
    #[command(after_help = AFTER_HELP)]
    Run(launch::RunArgs),
    /// Start plant-sim as a child process and run the controller against it (the main job).
    #[command(after_help = AFTER_HELP)]
    Launch(launch::RunArgs),
    /// Replay a controller log through the same control cycle and compare bit for bit.
    Replay(replay::ReplayArgs),
    /// Check a running drive (plant-sim or a real drive bridge) against the contract.
    Conformance(conformance::ConformanceArgs),
    /// Change a running controller's gains, limits or trajectory, or print its status.
    Ctl(ctl::CtlArgs),
    /// Print the run summary and timing of a log, recomputed from its cycles.
    #[command(after_help = LOG_AFTER_HELP)]
    Report(report::ReportArgs),
    /// Write the paper's figures and a loop-lateness histogram from a controller log.
    #[command(after_help = LOG_AFTER_HELP)]
    Plot(plot::PlotArgs),
    /// Run pd, adaptive, learning and hybrid on the same plant and compare them in one table.
    #[command(after_help = AFTER_HELP)]
    Compare(compare::CompareArgs),
    /// Measure the loop, IPC, compute and run speed side by side with the machine's limits.
    Bench(bench::BenchArgs),
    /// Inspect a URDF model or evaluate its dynamics, to check it against another library.
    Model(model::ModelArgs),
}

const LOG_AFTER_HELP: &str = "\
Exit codes: 0 success (a crashed or damaged log is read as far as it goes, with warnings on \
stderr), 1 runtime failure (e.g. the output cannot be written), 2 usage error or a log that \
cannot be read (missing, not a regular file, empty, not MCAP, not a halc log, no complete cycle).";

/// The `--config` option shared by the subcommands.
#[derive(Debug, Clone, Args)]
pub struct ConfigArg {
    /// TOML config file [default: config/paper.toml if it exists, else the built-in paper default]
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// A controller name on the command line (the config's `controller.kind` values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// U_pd only.
    Pd,
    /// U_a + U_pd.
    Adaptive,
    /// U_l + U_pd.
    Learning,
    /// U_a + U_l + U_pd (the paper's).
    Hybrid,
}

impl From<ControllerArg> for ControllerKind {
    fn from(arg: ControllerArg) -> Self {
        match arg {
            ControllerArg::Pd => ControllerKind::Pd,
            ControllerArg::Adaptive => ControllerKind::Adaptive,
            ControllerArg::Learning => ControllerKind::Learning,
            ControllerArg::Hybrid => ControllerKind::Hybrid,
        }
    }
}

/// A loaded config and where it came from.
#[derive(Debug, Clone)]
pub struct LoadedConfig {
    /// The validated config.
    pub config: Config,
    /// The file read, or `None` for the built-in default.
    pub path: Option<PathBuf>,
}

impl LoadedConfig {
    /// The origin for messages: the path, or that the built-in default is used.
    pub fn origin(&self) -> String {
        match &self.path {
            Some(path) => path.display().to_string(),
            None => halc::config::BUILT_IN_ORIGIN.to_owned(),
        }
    }
}

impl ConfigArg {
    /// Loads `--config`, else `config/paper.toml` in the current directory, else the built-in
    /// paper default.
    pub fn load(&self) -> Result<LoadedConfig, ConfigError> {
        let path = match &self.config {
            Some(path) => Some(path.clone()),
            None => Some(PathBuf::from(DEFAULT_CONFIG_PATH)).filter(|path| path.is_file()),
        };
        let config = match &path {
            Some(path) => Config::load(path)?,
            None => Config::paper_default(),
        };
        let loaded = LoadedConfig { config, path };
        tracing::debug!(origin = %loaded.origin(), "config loaded");
        Ok(loaded)
    }
}

/// Installs the stderr log subscriber, filtered by `RUST_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    halc::contract::init_iceoryx2_logging();
}

/// Parses the command line, or prints the error with the usage and returns exit code 2 (help and
/// version requests print and exit 0 inside clap).
fn parse() -> Result<Cli, ExitCode> {
    let err = match Cli::try_parse() {
        Ok(cli) => return Ok(cli),
        Err(err) if !err.use_stderr() => err.exit(),
        Err(err) => err,
    };
    let message = err.render().to_string();
    eprint!("{message}");
    // clap shows the usage for unknown and missing arguments but not for a bad value; the
    // usage of the subcommand being used is the useful one.
    if !message.contains("Usage:") {
        let mut command = Cli::command();
        command.build();
        let subcommand = std::env::args().skip(1).find_map(|arg| {
            command
                .find_subcommand(&arg)
                .map(|sub| sub.get_name().to_owned())
        });
        let usage = match subcommand.and_then(|name| command.find_subcommand_mut(name)) {
            Some(sub) => sub.render_usage(),
            None => command.render_usage(),
        };
        eprintln!("\n{usage}");
    }
    Err(ExitCode::from(EXIT_USAGE))
}

/// Parses the command line (usage errors exit 2) and runs the subcommand.
pub fn run() -> anyhow::Result<ExitCode> {
    let cli = match parse() {
        Ok(cli) => cli,
        Err(code) => return Ok(code),
    };
    match cli.command {
        Command::Sim(args) => {
            let loaded = args.config.load()?;
            let config = loaded.config.with_overrides(&args.overrides())?;
            sim::run(&config, &args)
        }
        Command::CheckConfig(arg) => {
            let loaded = arg.load()?;
            check_config::run(&loaded).context("cannot print the resolved config")
        }
        Command::Run(args) => launch::run(&args),
        Command::Launch(args) => launch::launch_cmd(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Conformance(args) => conformance::run(&args),
        Command::Ctl(args) => ctl::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Compare(args) => {
            let loaded = args.config.load()?;
            let config = loaded.config.with_overrides(&args.overrides())?;
            compare::run(&config, &args)
        }
        Command::Bench(args) => bench::run(&args),
        Command::Model(args) => model::run(&args),
    }
}

/// The exit code for an error that ended the run: 2 for config errors, a refused log name and
/// a log name whose files exist (found before the run starts), 1 for everything else.
pub fn exit_code_for(err: &anyhow::Error) -> ExitCode {
    let usage = |cause: &(dyn std::error::Error + 'static)| {
        cause.is::<ConfigError>()
            || cause.is::<halc::change::ScheduleError>()
            || matches!(
                cause.downcast_ref(),
                Some(halc::sim::SimError::Change { .. })
            )
            || cause.is::<LogNameError>()
            || matches!(cause.downcast_ref(), Some(LogFileError::Exists { .. }))
    };
    if err.chain().any(usage) {
        ExitCode::from(EXIT_USAGE)
    } else {
        ExitCode::from(EXIT_FAILURE)
    }
}
