//! `halc-ethercat`: EtherCAT CiA 402 servo drives behind the halc drive contract. Brings the
//! ring up as the bus config says (discovery, CoE PDO mapping, CST, watchdog, DC, OP) and
//! serves it on halc's drive runner, free-running at the config's loop rate.
//!
//! Exit codes: 0 after an orderly stop (SIGINT / SIGTERM, `--duration` reached), 1 on a
//! runtime failure (the ring is not as configured, the interface is missing, no permission),
//! 2 on a usage or config error.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use halc::config::{Config, ConfigError, PlantClock};
use halc::drive::runner::default_log_stem;
use halc::drive::{install_stop_signals, run_drive};
use halc::experiment::{drive_description, drive_log, drive_runner_options, live_options};
use halc::record::{check_log_name, LogFileError, LogNameError, Role};
use halc_ethercat::{bring_up, BusConfig, BusConfigError, EthercatDrive};

/// The log filter without RUST_LOG.
const DEFAULT_LOG_FILTER: &str = "info,ethercrab=warn,ethercrab::pdu_loop=off";

const AFTER_HELP: &str = "\
The halc config gives what the drive announces (robot name, [loop] rate_hz, [plant] \
watchdog_ms, torque_limit_nm and rt, the joint names) and [record]; the bus config the \
interface, the sync mode, the watchdog and one [[ethercat.joint]] per joint (docs/drive-ethercat.md).

Needs CAP_NET_RAW (raw Ethernet frames), e.g. root or `setcap cap_net_raw,cap_sys_nice+ep`.
SIGINT/SIGTERM stop it in order: torque off, a last STOPPING state, the drives left in \
Switch on disabled, the log finalised.

Exit codes: 0 orderly stop, 1 runtime failure, 2 usage or config error.
Logging: RUST_LOG (default `info,ethercrab=warn,ethercrab::pdu_loop=off`).";

/// EtherCAT CiA 402 servo drives (CST) behind the halc drive contract.
#[derive(Debug, Parser)]
#[command(name = "halc-ethercat", version, about, after_help = AFTER_HELP)]
struct Args {
    /// halc config (the controller's)
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Bus config: interface, sync, watchdog, [[ethercat.joint]]
    #[arg(long, value_name = "FILE")]
    bus: PathBuf,
    /// Directory of the log <DIR>/<STEM>-ethercat.mcap [default: the config's record.dir]
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Stem of the log file name [default: <robot>-<UTC date-time>]
    #[arg(long, value_name = "STEM", value_parser = parse_log_name)]
    log_name: Option<String>,
    /// Do not record a log
    #[arg(long)]
    no_record: bool,
    /// Stop after this long [s]
    #[arg(long, value_name = "S", value_parser = duration_seconds)]
    duration: Option<f64>,
    /// Serve the live view on ADDR [default: the config's live.plant_address]
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "")]
    live: Option<String>,
}

fn duration_seconds(text: &str) -> Result<f64, String> {
    halc::config::bounds::parse_seconds(text, halc::config::bounds::MAX_RUN_DURATION_S)
}

fn parse_log_name(name: &str) -> Result<String, LogNameError> {
    check_log_name(name).map(|()| name.to_owned())
}

/// The halc config and the bus config disagree.
#[derive(Debug, thiserror::Error)]
#[error("{bus}: {joints} [[ethercat.joint]] entries, but the config {config} has {dof} joints")]
struct JointCountError {
    bus: String,
    joints: usize,
    config: String,
    dof: usize,
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut config = Config::load(&args.config)?;
    if let Some(address) = &args.live {
        config = config.with_live(Some(address.as_str()).filter(|a| !a.is_empty()), true)?;
    }
    let bus = BusConfig::load(&args.bus)?;
    if bus.joints.len() != config.dof() {
        return Err(JointCountError {
            bus: args.bus.display().to_string(),
            joints: bus.joints.len(),
            config: args.config.display().to_string(),
            dof: config.dof(),
        }
        .into());
    }
    let period = Duration::from_nanos(config.control_loop.period_ns);
    let log = if config.record.enabled && !args.no_record {
        let dir = args.out_dir.unwrap_or_else(|| config.record.dir.clone());
        let stem = args
            .log_name
            .unwrap_or_else(|| default_log_stem(&config.robot.name));
        let path = dir.join(format!("{stem}-ethercat.mcap"));
        if path.symlink_metadata().is_ok() {
            return Err(LogFileError::Exists { path }.into());
        }
        Some(drive_log(&config, path)?)
    } else {
        None
    };
    // A fieldbus drive runs on its own clock.
    let description = drive_description(&config, "ethercat", PlantClock::Realtime)?;
    let mut runner = drive_runner_options(&config, "halc-ethercat");
    runner.log = log;
    runner.live = live_options(&config, Role::Plant);
    if let Some(s) = args.duration {
        runner.max_periods = Some((s / period.as_secs_f64()).round() as u64);
    }

    let ring = bring_up(&bus, period).context(format!("EtherCAT ring on {}", bus.interface))?;
    let drive = EthercatDrive::new(ring, &bus, period).map_err(|f| {
        anyhow::anyhow!(
            "EtherCAT ring on {}: no first exchange (fault {:#x})",
            bus.interface,
            f.code
        )
    })?;
    tracing::info!(
        interface = %bus.interface,
        joints = bus.joints.len(),
        sync = ?bus.sync,
        "EtherCAT ring in OP"
    );
    let stop = install_stop_signals("halc-ethercat")?;
    let report = run_drive(drive, &description, &runner, stop)?;
    if let Some(path) = &report.log_path {
        tracing::info!(log = %path.display(), "bridge log finalised");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    // ethercrab logs a late answer to an abandoned exchange at error level, on the serving
    // thread: the bridge counts those (unmatched frames) instead.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG_FILTER));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    halc::contract::init_iceoryx2_logging();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!(
                "error: {}",
                halc::error_text::error_chain_text(err.as_ref())
            );
            let usage = err.chain().any(|c| {
                c.is::<ConfigError>()
                    || c.is::<BusConfigError>()
                    || c.is::<JointCountError>()
                    || c.is::<LogNameError>()
                    || c.is::<halc::contract::DescriptionError>()
                    || matches!(c.downcast_ref(), Some(LogFileError::Exists { .. }))
            });
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}
