//! A fake device for `serial_drive_bridge`, to try the bridge by hand: listens on a Unix socket
//! and answers the `halc::drive::bridge::wire` frames of one bridge at a time, integrating a
//! damped inertia per joint. The device itself is test infrastructure and lives with the tests
//! (`tests/device_support/`); this file only starts it.
//!
//! ```text
//! cargo run --example fake_serial_device -- --socket /tmp/halc-device.sock --dof 2
//! ```

use std::path::PathBuf;

use clap::Parser;

#[path = "../tests/device_support/mod.rs"]
mod device_support;

/// Fake device for `serial_drive_bridge`.
#[derive(Debug, Parser)]
struct Args {
    /// Unix socket path to listen on (replaced if it exists)
    #[arg(long)]
    socket: PathBuf,
    /// Number of joints
    #[arg(long, default_value_t = 2)]
    dof: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.dof == 0 || args.dof > halc::contract::MAX_DOF {
        anyhow::bail!("--dof must be in 1..={}", halc::contract::MAX_DOF);
    }
    eprintln!(
        "fake device ({} joints) listening on {}",
        args.dof,
        args.socket.display()
    );
    device_support::serve_socket(&args.socket, args.dof)?;
    Ok(())
}
