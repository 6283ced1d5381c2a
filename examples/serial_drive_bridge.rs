//! A drive bridge process: serves `halc::drive::bridge::BridgeDrive` (a device behind a
//! CRC-checked byte framing on a Unix socket) behind the iceoryx2 contract with the generic
//! `DriveServer`, so the unchanged controller (or `halc conformance`) can drive it.
//!
//! ```text
//! cargo run --example fake_serial_device -- --socket /tmp/halc-device.sock
//! cargo run --example serial_drive_bridge -- --robot bench --device /tmp/halc-device.sock
//! halc conformance --robot bench
//! ```
//!
//! `--spawn-device` runs the fake device in a thread of this process instead (one-process
//! demo). Stop with Ctrl-C: the drive turns torque off and publishes a last `STOPPING` state.

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use halc::contract::{monotonic_now_ns, DriveEndpoint};
use halc::drive::bridge::{BridgeDrive, DeviceModel, FakeDevice};
use halc::drive::{DriveServer, DriveServerConfig};

/// Serial drive bridge: a fake device behind the halc drive contract.
#[derive(Debug, Parser)]
struct Args {
    /// Robot name (the services are `halc/<robot>/...`).
    #[arg(long)]
    robot: String,
    /// Unix socket of the device (see `fake_serial_device`).
    #[arg(long, required_unless_present = "spawn_device")]
    device: Option<PathBuf>,
    /// Run the fake device in a thread of this process.
    #[arg(long)]
    spawn_device: bool,
    /// Number of joints.
    #[arg(long, default_value_t = 2)]
    dof: usize,
    /// Control period [us].
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Command watchdog [ms].
    #[arg(long, default_value_t = 100)]
    watchdog_ms: u64,
    /// Torque limit on every joint [Nm].
    #[arg(long, default_value_t = 5.0)]
    tau_limit_nm: f64,
    /// Read timeout of one device exchange [ms]; a miss latches DRIVE_FAULT.
    #[arg(long, default_value_t = 50)]
    link_timeout_ms: u64,
    /// Tick on this process's own clock instead of advancing once per command.
    #[arg(long)]
    free_running: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let link = match (&args.device, args.spawn_device) {
        (_, true) => {
            let (link, mut device_end) = UnixStream::pair()?;
            let dof = args.dof;
            std::thread::spawn(move || {
                let mut device = FakeDevice::new(dof, DeviceModel::default());
                let _ = device.serve(&mut device_end);
            });
            link
        }
        (Some(path), false) => UnixStream::connect(path)
            .with_context(|| format!("cannot connect to the device at {}", path.display()))?,
        (None, false) => unreachable!("clap requires --device without --spawn-device"),
    };
    link.set_read_timeout(Some(Duration::from_millis(args.link_timeout_ms)))?;
    link.set_write_timeout(Some(Duration::from_millis(args.link_timeout_ms)))?;
    let bridge = BridgeDrive::connect(link, args.dof).context("device handshake failed")?;

    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))?;

    let endpoint = DriveEndpoint::create(&args.robot)?;
    let period_ns = args.period_us * 1000;
    let config = DriveServerConfig::new(period_ns, args.watchdog_ms, args.tau_limit_nm);
    let mut server = DriveServer::new(bridge, endpoint, config)?;
    eprintln!(
        "serial bridge for robot '{}' ({} joints, {}, period {} us)",
        args.robot,
        args.dof,
        if args.free_running {
            "free-running"
        } else {
            "lockstep"
        },
        args.period_us
    );
    let stats = if args.free_running {
        let t0 = Instant::now();
        let mut k: u64 = 0;
        while !stop.load(Ordering::Relaxed) {
            server.tick(monotonic_now_ns())?;
            k += 1;
            let next = t0 + Duration::from_nanos(period_ns.saturating_mul(k));
            if let Some(wait) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        server.shutdown(monotonic_now_ns())?;
        server.stats()
    } else {
        server.serve_lockstep(&stop)?
    };
    eprintln!("stopped: {stats:?}");
    Ok(())
}
