//! The serial drive bridge: a drive process for a device behind a CRC-checked byte framing on a
//! Unix socket (a serial line on hardware). This file is the device-specific part only: it
//! opens the link and hands `halc::drive::bridge::BridgeDrive` to the drive runner
//! (`halc::drive::run_drive`), which publishes the drive's description, serves lockstep or
//! free-running, applies the RT settings, records the MCAP log, prints the status line and
//! stops in order on SIGINT / SIGTERM, exactly as for plant-sim.
//!
//! What the bridge announces (robot, period, watchdog, torque limits, joint names, clock, RT,
//! log) comes from a halc config, the same file the controller reads:
//!
//! ```text
//! cargo run --example fake_serial_device -- --socket /tmp/halc-device.sock --dof 2
//! cargo run --example serial_drive_bridge -- --config config/paper.toml \
//!     --device /tmp/halc-device.sock --out-dir runs     # add --free-running to tick on its own clock
//! halc conformance --robot paper-arm                     # or: halc run --config config/paper.toml
//! ```

use std::io::IsTerminal as _;
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use halc::config::{Config, PlantClock};
use halc::drive::bridge::BridgeDrive;
use halc::drive::runner::default_log_stem;
use halc::drive::{install_stop_signals, run_drive};
use halc::experiment::{drive_description, drive_log, drive_runner_options};

/// Serial drive bridge: a device on a Unix socket behind the halc drive contract.
#[derive(Debug, Parser)]
struct Args {
    /// halc config: [robot] name, [loop] rate_hz, [plant] clock, watchdog_ms, torque_limit_nm
    /// and rt, [record], the joint names [default: the built-in paper config]
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Unix socket of the device (see `fake_serial_device`)
    #[arg(long, value_name = "SOCKET")]
    device: PathBuf,
    /// Read and write timeout of one device exchange [ms]; a miss latches DRIVE_FAULT
    #[arg(long, value_name = "MS", default_value_t = 50)]
    link_timeout_ms: u64,
    /// Tick on this process's own clock (free-running) instead of the config's plant.clock
    #[arg(long)]
    free_running: bool,
    /// Directory of the log <DIR>/<STEM>-bridge.mcap [default: the config's record.dir]
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// Stem of the log file name [default: <robot>-<UTC date-time>]
    #[arg(long, value_name = "STEM")]
    log_name: Option<String>,
    /// Do not record a log
    #[arg(long)]
    no_record: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    halc::contract::init_iceoryx2_logging();
    let args = Args::parse();
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::paper_default(),
    };

    // The device-specific part: the link, its timeouts, the device handshake.
    let link = UnixStream::connect(&args.device)
        .with_context(|| format!("cannot connect to the device at {}", args.device.display()))?;
    let timeout = Some(Duration::from_millis(args.link_timeout_ms));
    link.set_read_timeout(timeout)?;
    link.set_write_timeout(timeout)?;
    let bridge = BridgeDrive::connect(link, config.dof()).context("device handshake failed")?;

    // Everything else is the drive runner's, configured like plant-sim.
    let clock = if args.free_running {
        PlantClock::Realtime
    } else {
        config.plant.clock
    };
    let description = drive_description(&config, "serial-bridge", clock)?;
    let mut runner = drive_runner_options(&config, "serial-bridge");
    if config.record.enabled && !args.no_record {
        let dir = args.out_dir.unwrap_or_else(|| config.record.dir.clone());
        let stem = args
            .log_name
            .unwrap_or_else(|| default_log_stem(&config.robot.name));
        runner.log = Some(drive_log(&config, dir.join(format!("{stem}-bridge.mcap")))?);
    }
    let stop = install_stop_signals("serial-bridge")?;
    let report = run_drive(bridge, &description, &runner, stop)?;
    if let Some(path) = &report.log_path {
        tracing::info!(log = %path.display(), "bridge log finalised");
    }
    Ok(())
}
