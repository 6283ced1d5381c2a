//! Section 8: the drive behind the contract. plant-sim (free-running) against the EtherCAT
//! bridge (`halc-ethercat`) on emulated drives (`ecat-emulator` on a veth pair in a network
//! namespace), the same controller and config, in alternating rounds. Needs root (namespace,
//! veth, raw sockets); skipped with the reason otherwise.
//!
//! Figures per run, from its two logs:
//! - the drive's cycle time: its tick from wake-up to the state published (the drive runner's
//!   compute time, `halc.final`);
//! - state to torque: from a state's stamp to the drive tick that applies the command
//!   answering it (the controller log's state stamp and command, the drive log's period that
//!   took that command);
//! - the bridge's process-data round trip and its lost exchanges (`/plant/fieldbus`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use halc::config::{Config, PlantClock};
use halc::record::{cycle_flags, LogReader};
use halc_ecat_rig::{Emulator, Netns};
use serde::Serialize;

use super::dist::Distribution;
use super::runs::{bench_config, io, RunError};

/// The bus config of the emulated ring, the one the tests and `scripts/ethercat-paper` use.
const BUS_CONFIG: &str = include_str!("../../../config/ethercat-emulated.toml");

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct DriveFigures {
    /// The drive's tick, wake-up to state published [us]: p50, p99, max.
    pub cycle_us: [f64; 3],
    /// State stamp to the drive tick applying its answer.
    pub state_to_torque: Distribution,
    /// The bridge's process-data round trip (`None`: plant-sim).
    pub exchange: Option<Distribution>,
    /// Periods the drive served.
    pub periods: u64,
    /// Periods without an answer from the ring (bridge only).
    pub lost_exchanges: u64,
}

/// One round: plant-sim, then the bridge.
#[derive(Debug, Clone, Serialize)]
pub struct DriveRound {
    /// plant-sim.
    pub plant_sim: DriveFigures,
    /// The EtherCAT bridge on emulated drives.
    pub bridge: DriveFigures,
}

/// Section 8.
#[derive(Debug, Clone, Serialize)]
pub struct DriveSection {
    /// Trajectory time of each run [s].
    pub duration_s: f64,
    /// The rounds, or why the section was skipped.
    pub rounds: Result<Vec<DriveRound>, String>,
}

/// Which drive a run uses.
#[derive(Clone, Copy)]
enum Kind {
    PlantSim,
    Bridge,
}

/// Runs section 8: `rounds` rounds of `duration_s` each, next to `halc`.
pub fn measure_drives(
    halc: &Path,
    dir: &Path,
    robot: &str,
    duration_s: f64,
    rounds: usize,
) -> Result<DriveSection, RunError> {
    let bin = |name: &str| halc.with_file_name(name);
    // SAFETY: geteuid has no preconditions.
    let skip = if unsafe { libc::geteuid() } != 0 {
        Some("needs root (network namespace, veth pair, raw sockets)".to_owned())
    } else if let Some(missing) = ["plant-sim", "halc-ethercat", "ecat-emulator"]
        .into_iter()
        .find(|b| !bin(b).is_file())
    {
        Some(format!(
            "{missing} is not built next to halc (cargo build --workspace --bins)"
        ))
    } else if Command::new("ip").arg("-V").output().is_err() {
        Some("the ip tool (iproute2) is not installed".to_owned())
    } else {
        None
    };
    if let Some(why) = skip {
        return Ok(DriveSection {
            duration_s,
            rounds: Err(why),
        });
    }
    let mut out = Vec::with_capacity(rounds);
    for round in 0..rounds {
        let plant_sim = run(
            halc,
            dir,
            &format!("{robot}-ps{round}"),
            duration_s,
            Kind::PlantSim,
        )?;
        let bridge = run(
            halc,
            dir,
            &format!("{robot}-ec{round}"),
            duration_s,
            Kind::Bridge,
        )?;
        out.push(DriveRound { plant_sim, bridge });
    }
    Ok(DriveSection {
        duration_s,
        rounds: Ok(out),
    })
}

/// A drive process, stopped (SIGINT, then killed) on drop.
struct DriveProcess(Child);

impl Drop for DriveProcess {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGINT) };
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn run(
    halc: &Path,
    dir: &Path,
    robot: &str,
    duration_s: f64,
    kind: Kind,
) -> Result<DriveFigures, RunError> {
    let bin = |name: &str| halc.with_file_name(name);
    let mut config: Config = bench_config(robot, duration_s, PlantClock::Realtime);
    // The gains that are stable with a fieldbus's one period of delay (config/paper-ethercat.toml).
    config.controller.k = vec![1.0, 1.0];
    config.controller.k_l = vec![0.5, 0.5];
    let cfg = dir.join(format!("{robot}.toml"));
    std::fs::write(&cfg, config.to_toml_string()?).map_err(io(&cfg))?;
    let mut _ring = None;
    let (drive, drive_log) = match kind {
        Kind::PlantSim => {
            let mut cmd = Command::new(bin("plant-sim"));
            cmd.arg("--config")
                .arg(&cfg)
                .args(["--clock", "realtime", "--log-name", robot]);
            cmd.arg("--out-dir").arg(dir);
            (cmd, dir.join(format!("{robot}-plant.mcap")))
        }
        Kind::Bridge => {
            let bus = dir.join(format!("{robot}-bus.toml"));
            std::fs::write(&bus, BUS_CONFIG).map_err(io(&bus))?;
            let ns = Netns::create(robot);
            let emulator = Emulator::start_with(
                &bin("ecat-emulator"),
                &ns,
                &[
                    "--config",
                    cfg.to_str().unwrap_or_default(),
                    "--max-torque-permille",
                    "5000",
                    "--rt-priority",
                    "70",
                ],
            );
            let mut cmd = Command::new("ip");
            cmd.args(["netns", "exec", &ns.name])
                .arg(bin("halc-ethercat"));
            cmd.arg("--config").arg(&cfg).arg("--bus").arg(&bus);
            cmd.arg("--out-dir").arg(dir).args(["--log-name", robot]);
            _ring = Some((emulator, ns));
            (cmd, dir.join(format!("{robot}-ethercat.mcap")))
        }
    };
    let mut drive = drive;
    drive
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let drive = DriveProcess(drive.spawn().map_err(|source| RunError::Spawn {
        exe: PathBuf::from("drive"),
        source,
    })?);
    let controller_log = dir.join(format!("{robot}-controller.mcap"));
    let mut run = Command::new(halc);
    run.arg("run")
        .arg("--config")
        .arg(&cfg)
        .arg("--out-dir")
        .arg(dir);
    run.args(["--log-name", robot]).env("RUST_LOG", "warn");
    let out = run.output().map_err(|source| RunError::Spawn {
        exe: halc.to_owned(),
        source,
    })?;
    if !out.status.success() {
        return Err(RunError::Launch {
            command: format!("halc run --config {}", cfg.display()),
            status: out.status.to_string(),
            detail: String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
                .to_owned(),
        });
    }
    drop(drive);
    drop(_ring);
    figures(&controller_log, &drive_log)
}

fn figures(controller_log: &Path, drive_log: &Path) -> Result<DriveFigures, RunError> {
    let drive = LogReader::open(drive_log)?;
    let periods = drive.plant_cycles()?;
    let summary: serde_json::Value = drive
        .final_info()
        .and_then(|f| f.summary_json.as_deref())
        .and_then(|j| serde_json::from_str(j).ok())
        .unwrap_or_default();
    let compute = &summary["timing"]["compute_us"];
    let cycle_us = ["p50", "p99", "max"].map(|k| compute[k].as_f64().unwrap_or(f64::NAN));
    // The tick that took each command first.
    let mut applied: HashMap<u64, u64> = HashMap::with_capacity(periods.len());
    for p in periods.iter().filter(|p| p.fresh_command) {
        applied.entry(p.command_seq).or_insert(p.wake_ns);
    }
    let mut latency: Vec<u64> = LogReader::open(controller_log)?
        .controller_cycles()?
        .iter()
        .filter(|c| c.flags & (cycle_flags::STALE | cycle_flags::FINAL_COMMAND) == 0)
        .filter_map(|c| {
            applied
                .get(&c.command_seq)
                .and_then(|&w| w.checked_sub(c.state_stamp_ns))
        })
        .collect();
    let bus = periods.iter().any(|p| p.has_fieldbus);
    let mut exchange: Vec<u64> = periods
        .iter()
        .filter(|p| p.has_fieldbus && p.fieldbus.round_trip_ns > 0)
        .map(|p| p.fieldbus.round_trip_ns)
        .collect();
    let lost = periods
        .iter()
        .filter(|p| p.has_fieldbus && p.fieldbus.working_counter == 0)
        .count() as u64;
    Ok(DriveFigures {
        cycle_us,
        state_to_torque: Distribution::from_ns(&mut latency),
        exchange: bus.then(|| Distribution::from_ns(&mut exchange)),
        periods: periods.len() as u64,
        lost_exchanges: lost,
    })
}
