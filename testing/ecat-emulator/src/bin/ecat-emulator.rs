//! `ecat-emulator`: a ring of emulated EtherCAT CiA 402 servo drives on a network interface.
//!
//! ```text
//! ecat-emulator --interface IF [--subdevices N] [--counts-per-rev C] [--gear-ratio G]
//!               [--rated-torque-mnm T] [--max-torque-permille M] [--inertia J] [--damping B]
//!               [--config FILE] [--rt-priority P]
//! ```
//! `--rt-priority P` runs the emulator at SCHED_FIFO priority P (1-99), as a real drive's
//! firmware is never descheduled for tens of milliseconds; refused by the system: a warning.
//! `--config FILE` (a halc config) moves halc's simulated arm; `--subdevices` then defaults to
//! its dof and may be smaller, not larger.
//! Logs go to stderr (`RUST_LOG`, default `info`); stdout carries `ready ...` and the answers
//! of the control channel on stdin (see the `control` module). Exit codes: 0 stopped
//! (SIGINT/SIGTERM/`quit`), 1 runtime error, 2 bad arguments.

use halc_ecat_emulator::emulator::{self, ArmChoice, ControlSource, EmulatorConfig};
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
    #[error("{0}")]
    Config(String),
    #[error("--subdevices {subdevices} is more than the config's {dof} joints")]
    TooManySubDevices { subdevices: u16, dof: usize },
}

/// What the command line asks for.
struct Args {
    config: EmulatorConfig,
    rt_priority: Option<i32>,
}

fn parse_args(args: impl Iterator<Item = String>) -> Result<Args, ArgsError> {
    let mut config = EmulatorConfig::default();
    let mut rt_priority = None;
    let mut subdevices = None;
    let mut halc_config = None;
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
            "--subdevices" => subdevices = Some(parse(&flag, value()?)?),
            "--config" => halc_config = Some(value()?),
            "--counts-per-rev" => config.drive.counts_per_rev = parse(&flag, value()?)?,
            "--gear-ratio" => config.drive.gear_ratio = parse(&flag, value()?)?,
            "--rated-torque-mnm" => config.drive.rated_torque_mnm = parse(&flag, value()?)?,
            "--max-torque-permille" => config.drive.max_torque_permille = parse(&flag, value()?)?,
            "--inertia" => config.inertia_kg_m2 = parse(&flag, value()?)?,
            "--damping" => config.damping_nm_s_rad = parse(&flag, value()?)?,
            "--rt-priority" => {
                let v = value()?;
                match v.parse::<i32>() {
                    Ok(p) if (1..=99).contains(&p) => rt_priority = Some(p),
                    _ => return Err(ArgsError::BadValue { flag, value: v }),
                }
            }
            _ => return Err(ArgsError::Unknown(flag)),
        }
    }
    if config.interface.is_empty() {
        return Err(ArgsError::NoInterface);
    }
    if let Some(path) = halc_config {
        let halc = halc::config::Config::load(std::path::Path::new(&path))
            .map_err(|e| ArgsError::Config(halc::error_text::error_chain_text(&e)))?;
        let dof = halc.dof();
        let n = subdevices.unwrap_or(u16::try_from(dof).unwrap_or(u16::MAX));
        if usize::from(n) > dof {
            return Err(ArgsError::TooManySubDevices { subdevices: n, dof });
        }
        config.subdevices = n;
        config.arm = ArmChoice::Halc(Box::new(halc));
    } else if let Some(n) = subdevices {
        config.subdevices = n;
    }
    Ok(Args {
        config,
        rt_priority,
    })
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let Args {
        config,
        rt_priority,
    } = match parse_args(std::env::args().skip(1)) {
        Ok(a) => a,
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
    if let Some(priority) = rt_priority {
        let settings = halc::rt::RtSettings {
            scheduler: halc::rt::SchedPolicy::Fifo,
            priority,
            require_scheduler: false,
            lock_memory: false,
            require_lock_memory: false,
            cpu: None,
            require_cpu: false,
            timer_slack_ns: None,
        };
        match halc::rt::apply_rt_settings(&settings) {
            Ok(obtained) => tracing::info!(?obtained, "real-time settings"),
            Err(e) => tracing::warn!(error = %e, "real-time settings refused"),
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Result<EmulatorConfig, ArgsError> {
        parse_args(a.iter().map(|s| s.to_string())).map(|a| a.config)
    }

    #[test]
    fn the_rt_priority_is_1_to_99() {
        let p = |v: &str| {
            parse_args(
                ["--interface", "x", "--rt-priority", v]
                    .map(String::from)
                    .into_iter(),
            )
        };
        assert_eq!(p("70").unwrap().rt_priority, Some(70));
        assert!(matches!(p("0"), Err(ArgsError::BadValue { .. })));
        assert!(matches!(p("100"), Err(ArgsError::BadValue { .. })));
    }

    const UR5: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/ur5.toml");

    #[test]
    fn a_halc_config_selects_halc_s_arm_with_its_dof_as_default() {
        let c = args(&["--interface", "x", "--config", UR5]).unwrap();
        assert_eq!(c.subdevices, 6);
        assert!(matches!(&c.arm, ArmChoice::Halc(h) if h.dof() == 6));
        let c = args(&["--interface", "x", "--subdevices", "5", "--config", UR5]).unwrap();
        assert_eq!(c.subdevices, 5, "a SubDevice missing");
        assert!(matches!(
            args(&["--interface", "x", "--config", UR5, "--subdevices", "7"]),
            Err(ArgsError::TooManySubDevices {
                subdevices: 7,
                dof: 6
            })
        ));
        let c = args(&["--interface", "x", "--subdevices", "3"]).unwrap();
        assert_eq!((c.subdevices, &c.arm), (3, &ArmChoice::Independent));
    }

    #[test]
    fn a_config_that_does_not_load_is_an_argument_error_with_halc_s_text() {
        let Err(ArgsError::Config(text)) =
            args(&["--interface", "x", "--config", "/nonexistent/halc.toml"])
        else {
            panic!("expected a config error");
        };
        assert!(text.contains("/nonexistent/halc.toml"), "{text}");
    }
}
