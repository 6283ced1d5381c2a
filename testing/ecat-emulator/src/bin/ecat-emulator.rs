//! `ecat-emulator`: a ring of emulated EtherCAT CiA 402 servo drives on a network interface.
//!
//! ```text
//! ecat-emulator --interface IF [--subdevices N] [--counts-per-rev C] [--gear-ratio G]
//!               [--rated-torque-mnm T] [--max-torque-permille M] [--inertia J] [--damping B]
//! ```
//! Logs go to stderr (`RUST_LOG`, default `info`); stdout carries `ready ...` and the answers
//! of the control channel on stdin (see the `control` module). Exit codes: 0 stopped
//! (SIGINT/SIGTERM/`quit`), 1 runtime error, 2 bad arguments.

use halc_ecat_emulator::emulator::{self, ControlSource, EmulatorConfig};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// A bad command line.
#[derive(Debug, thiserror::Error)]
enum ArgsError {
    #[error("unknown argument {0:?}")]
    Unknown(String),
    #[error("{0} needs a value")]
    MissingValue(String),
    #[error("bad value {value:?} for {flag}")]
    BadValue { flag: String, value: String },
    #[error("--interface is required")]
    NoInterface,
}

fn parse_args(args: impl Iterator<Item = String>) -> Result<EmulatorConfig, ArgsError> {
    let mut config = EmulatorConfig::default();
    let mut args = args.peekable();
    while let Some(flag) = args.next() {
        let mut value = || {
            args.next()
                .ok_or_else(|| ArgsError::MissingValue(flag.clone()))
        };
        fn parse<T: std::str::FromStr>(flag: &str, v: String) -> Result<T, ArgsError> {
            v.parse().map_err(|_| ArgsError::BadValue {
                flag: flag.to_string(),
                value: v,
            })
        }
        match flag.as_str() {
            "--interface" => config.interface = value()?,
            "--subdevices" => config.subdevices = parse(&flag, value()?)?,
            "--counts-per-rev" => config.drive.counts_per_rev = parse(&flag, value()?)?,
            "--gear-ratio" => config.drive.gear_ratio = parse(&flag, value()?)?,
            "--rated-torque-mnm" => config.drive.rated_torque_mnm = parse(&flag, value()?)?,
            "--max-torque-permille" => config.drive.max_torque_permille = parse(&flag, value()?)?,
            "--inertia" => config.inertia_kg_m2 = parse(&flag, value()?)?,
            "--damping" => config.damping_nm_s_rad = parse(&flag, value()?)?,
            _ => return Err(ArgsError::Unknown(flag)),
        }
    }
    if config.interface.is_empty() {
        return Err(ArgsError::NoInterface);
    }
    Ok(config)
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let config = match parse_args(std::env::args().skip(1)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("ecat-emulator: {e}");
            return ExitCode::from(2);
        }
    };
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let handler: extern "C" fn(libc::c_int) = on_signal;
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe { libc::signal(signal, handler as libc::sighandler_t) };
    }
    match emulator::run(&config, &STOP, ControlSource::Stdin) {
        Ok(counters) => {
            tracing::info!(
                frames = counters.frames,
                malformed = counters.malformed,
                "stopped"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            let mut msg = format!("ecat-emulator: {e}");
            let mut source = std::error::Error::source(&e);
            while let Some(s) = source {
                msg.push_str(&format!(": {s}"));
                source = s.source();
            }
            eprintln!("{msg}");
            ExitCode::from(1)
        }
    }
}
