//! The fake device of the serial drive bridge: listens on a Unix socket and answers the
//! `halc::drive::bridge::wire` frames of one bridge at a time, integrating a damped inertia per
//! joint.
//!
//! ```text
//! cargo run --example fake_serial_device -- --socket /tmp/halc-device.sock --dof 2
//! ```

use std::os::unix::net::UnixListener;
use std::path::PathBuf;

use clap::Parser;
use halc::drive::bridge::{DeviceModel, FakeDevice};

/// Fake device for `serial_drive_bridge`.
#[derive(Debug, Parser)]
struct Args {
    /// Unix socket path to listen on (replaced if it exists).
    #[arg(long)]
    socket: PathBuf,
    /// Number of joints.
    #[arg(long, default_value_t = 2)]
    dof: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.dof == 0 || args.dof > halc::contract::MAX_DOF {
        anyhow::bail!("--dof must be in 1..={}", halc::contract::MAX_DOF);
    }
    let _ = std::fs::remove_file(&args.socket);
    let listener = UnixListener::bind(&args.socket)?;
    eprintln!(
        "fake device ({} joints) listening on {}",
        args.dof,
        args.socket.display()
    );
    for stream in listener.incoming() {
        let mut stream = stream?;
        // A fresh device state per connection, as after a power cycle.
        let mut device = FakeDevice::new(args.dof, DeviceModel::default());
        match device.serve(&mut stream) {
            Ok(frames) => eprintln!("bridge disconnected after {frames} requests"),
            Err(e) => eprintln!("link error after {} requests: {e}", device.frames()),
        }
    }
    Ok(())
}
