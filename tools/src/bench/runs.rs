//! Whole-product runs for the benchmark: `halc sim` in-process, and `halc launch` (plant-sim +
//! controller, two processes) as a child process, in fast mode and in real time, with resident
//! memory sampling for the soak.
//!
//! `halc launch` runs as a child (`<halc> launch --json ...`), not in this process: its
//! controller sets `SCHED_FIFO` and locks memory on the thread that runs it, which would then
//! colour every later measurement here.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use halc::config::{Config, PlantClock};
use halc::experiment::{Experiment, ExperimentError};
use halc::record::{LogReader, RecordReadError};
use halc::rt::TimingSummary;
use halc::sim::{run_sim, SimError};
use serde::Serialize;
use thiserror::Error;

use super::dist::Distribution;
use super::live_client::{spawn_client, ClientFigures, LiveClientError};

/// Why a benchmark run failed.
#[derive(Debug, Error)]
pub enum RunError {
    /// The experiment could not be built from the config.
    #[error("{0}")]
    Experiment(#[from] ExperimentError),
    /// The in-process sim could not start.
    #[error("{0}")]
    Sim(#[from] SimError),
    /// The in-process sim faulted.
    #[error("the in-process sim faulted: {0}")]
    SimFault(String),
    /// The config could not be serialised.
    #[error("cannot serialise the benchmark config: {0}")]
    Toml(#[from] toml::ser::Error),
    /// A file could not be written or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// `halc launch` could not be started.
    #[error("cannot start {exe}: {source}")]
    Spawn {
        /// The executable.
        exe: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// `halc launch` failed or did not complete its run.
    #[error("`{command}` failed ({status}): {detail}")]
    Launch {
        /// The command line.
        command: String,
        /// Its exit status.
        status: String,
        /// The stop cause or the end of its stderr.
        detail: String,
    },
    /// Its output was not the expected JSON.
    #[error("`{command}` printed no valid summary: {source}")]
    Json {
        /// The command line.
        command: String,
        /// The parse error.
        source: serde_json::Error,
    },
    /// A log of the run could not be read.
    #[error("{0}")]
    Log(#[from] RecordReadError),
    /// A live-view client of the run failed.
    #[error("`{command}`: {source}")]
    LiveClient {
        /// The command line.
        command: String,
        /// What failed.
        source: LiveClientError,
    },
    /// No two consecutive loopback ports were free for the live view.
    #[error("no two consecutive free loopback ports for the live view")]
    NoFreePorts,
}

/// The benchmark's experiment: the paper default with a robot name of its own (so it never meets
/// another run's services), `duration_s` of trajectory time and the plant on `clock`.
pub fn bench_config(robot: &str, duration_s: f64, clock: PlantClock) -> Config {
    let mut config = Config::paper_default();
    config.robot.name = robot.to_owned();
    config.run.duration_s = duration_s;
    config.plant.clock = clock;
    config
}

/// Simulated seconds per wall second of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Speed {
    /// Simulated (trajectory) time [s].
    pub simulated_s: f64,
    /// Wall time [s].
    pub wall_s: f64,
}

impl Speed {
    /// `simulated_s / wall_s`.
    pub fn factor(&self) -> f64 {
        self.simulated_s / self.wall_s.max(1e-9)
    }
}

/// Runs the experiment of `config` in-process (`halc sim`) and times it.
pub fn sim_speed(config: &Config) -> Result<Speed, RunError> {
    let experiment = Experiment::new(config)?;
    let started = Instant::now();
    let outcome = run_sim(&experiment, &mut |_| {})?;
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(f) = outcome.fault {
        return Err(RunError::SimFault(format!("{} at {} s", f.kind(), f.t_s)));
    }
    Ok(Speed {
        simulated_s: outcome.cycles as f64 * experiment.dt_s(),
        wall_s,
    })
}

/// A `halc launch` child run to do.
#[derive(Debug, Clone)]
pub struct LaunchSpec {
    /// The `halc` executable.
    pub halc: PathBuf,
    /// Directory of the config and the logs.
    pub dir: PathBuf,
    /// File stem of the run.
    pub stem: String,
    /// The config.
    pub config: Config,
    /// `--fast`.
    pub fast: bool,
    /// Record (`false`: `--no-record`).
    pub record: bool,
    /// Sample the resident memory of both processes this often (`None`: do not sample).
    pub rss_interval: Option<Duration>,
    /// Serve the live view and watch it with this many clients, each subscribed to every
    /// channel (0: no live view).
    pub live_clients: usize,
}

/// One resident-memory sample of both processes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RssSample {
    /// Time since the launch [s].
    pub t_s: f64,
    /// `VmRSS` of the controller (`halc launch`) [KiB].
    pub controller_kib: u64,
    /// `VmRSS` of plant-sim [KiB] (0 before it is found).
    pub plant_kib: u64,
}

/// What a `halc launch` child run produced.
#[derive(Debug, Clone)]
pub struct LaunchRun {
    /// The command line.
    pub command: String,
    /// Wall time of the whole command (process start to exit) [s].
    pub wall_s: f64,
    /// Its JSON summary.
    pub json: serde_json::Value,
    /// The `"timing"` object.
    pub timing: TimingSummary,
    /// Records the controller's recorder dropped.
    pub controller_drops: u64,
    /// The controller log, if recorded.
    pub controller_log: Option<PathBuf>,
    /// The plant log, if recorded.
    pub plant_log: Option<PathBuf>,
    /// Resident-memory samples, if asked for.
    pub rss: Vec<RssSample>,
    /// What each live-view client received (empty: no live view).
    pub live_clients: Vec<ClientFigures>,
}

impl LaunchRun {
    /// Records the plant's recorder dropped, from its log (`None`: not recorded).
    pub fn plant_drops(&self) -> Result<Option<u64>, RunError> {
        match &self.plant_log {
            Some(path) => Ok(Some(
                LogReader::open(path)?.drops().map_or(0, |d| d.total()),
            )),
            None => Ok(None),
        }
    }
}

fn vm_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// The first child process of `pid` (scanning `/proc/*/stat` for its parent pid).
fn child_of(pid: u32) -> Option<u32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Some(candidate) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{candidate}/stat")) else {
            continue;
        };
        // The command name is in parentheses and may contain spaces: fields follow the last ')'.
        let after = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
        let ppid = after
            .split_whitespace()
            .nth(1)
            .and_then(|v| v.parse::<u32>().ok());
        if ppid == Some(pid) {
            return Some(candidate);
        }
    }
    None
}

fn wait_sampling(
    child: &mut Child,
    started: Instant,
    interval: Option<Duration>,
    rss: &mut Vec<RssSample>,
) -> std::io::Result<std::process::ExitStatus> {
    let pid = child.id();
    let mut plant_pid = None;
    let mut next = started;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if let Some(every) = interval {
            if Instant::now() >= next {
                if plant_pid.is_none() {
                    plant_pid = child_of(pid);
                }
                if let Some(controller_kib) = vm_rss_kib(pid) {
                    rss.push(RssSample {
                        t_s: started.elapsed().as_secs_f64(),
                        controller_kib,
                        plant_kib: plant_pid.and_then(vm_rss_kib).unwrap_or(0),
                    });
                }
                next += every;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The [`RunError::Io`] of an I/O error on `path`.
pub(super) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError {
    let path = path.to_path_buf();
    move |source| RunError::Io { path, source }
}

/// Runs `halc launch --json` as a child process and returns its summary.
pub fn launch_run(spec: &LaunchSpec) -> Result<LaunchRun, RunError> {
    std::fs::create_dir_all(&spec.dir).map_err(io(&spec.dir))?;
    let config_path = spec.dir.join(format!("{}-bench.toml", spec.stem));
    let mut config = spec.config.clone();
    let live_port = if spec.live_clients > 0 {
        let port = free_port_pair().ok_or(RunError::NoFreePorts)?;
        config.live.enabled = true;
        config.live.address = std::net::SocketAddr::from(([127, 0, 0, 1], port));
        Some(port)
    } else {
        None
    };
    std::fs::write(&config_path, config.to_toml_string()?).map_err(io(&config_path))?;
    let mut cmd = Command::new(&spec.halc);
    cmd.arg("launch")
        .arg("--json")
        .arg("--config")
        .arg(&config_path)
        .arg("--out-dir")
        .arg(&spec.dir)
        .arg("--log-name")
        .arg(&spec.stem);
    if spec.fast {
        cmd.arg("--fast");
    }
    if !spec.record {
        cmd.arg("--no-record");
    }
    let command = format!(
        "halc {}",
        cmd.get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    );
    // The child's log lines go to a file (a full pipe would block it).
    let stderr_path = spec.dir.join(format!("{}-stderr.log", spec.stem));
    let stderr = std::fs::File::create(&stderr_path).map_err(io(&stderr_path))?;
    let stdout_path = spec.dir.join(format!("{}-stdout.json", spec.stem));
    let stdout = std::fs::File::create(&stdout_path).map_err(io(&stdout_path))?;
    cmd.env(
        "RUST_LOG",
        std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into()),
    )
    .stdin(Stdio::null())
    .stdout(stdout)
    .stderr(stderr);
    let started = Instant::now();
    let mut child = cmd.spawn().map_err(|source| RunError::Spawn {
        exe: spec.halc.clone(),
        source,
    })?;
    let clients: Vec<_> = live_port
        .map(|port| (0..spec.live_clients).map(|_| spawn_client(port)).collect())
        .unwrap_or_default();
    let mut rss = Vec::new();
    let status =
        wait_sampling(&mut child, started, spec.rss_interval, &mut rss).map_err(io(&spec.halc))?;
    let wall_s = started.elapsed().as_secs_f64();
    // Joined before judging the run: they end when its server closes their connection.
    let client_results: Vec<_> = clients
        .into_iter()
        .map(|c| c.join().expect("a live client thread does not panic"))
        .collect();
    let out = std::fs::read_to_string(&stdout_path).map_err(io(&stdout_path))?;
    let tail = || {
        let err = std::fs::read_to_string(&stderr_path).unwrap_or_default();
        let lines: Vec<&str> = err.lines().rev().take(5).collect();
        lines.into_iter().rev().collect::<Vec<_>>().join(" | ")
    };
    if !status.success() {
        return Err(RunError::Launch {
            command,
            status: status.to_string(),
            detail: tail(),
        });
    }
    let json: serde_json::Value =
        serde_json::from_str(out.trim()).map_err(|source| RunError::Json {
            command: command.clone(),
            source,
        })?;
    if json["stop"]["kind"] != "completed" {
        return Err(RunError::Launch {
            command,
            status: status.to_string(),
            detail: format!("stop: {}", json["stop"]),
        });
    }
    let live_clients = client_results
        .into_iter()
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| RunError::LiveClient {
            command: command.clone(),
            source,
        })?;
    let timing: TimingSummary =
        serde_json::from_value(json["timing"].clone()).map_err(|source| RunError::Json {
            command: command.clone(),
            source,
        })?;
    let file = |key: &str| json["files"][key].as_str().map(PathBuf::from);
    Ok(LaunchRun {
        command,
        wall_s,
        controller_drops: json["record_drops"].as_u64().unwrap_or(u64::MAX),
        controller_log: file("controller_log"),
        plant_log: file("plant_log"),
        timing,
        json,
        rss,
        live_clients,
    })
}

/// A loopback port whose next port is free too (the controller's live view and the plant's).
fn free_port_pair() -> Option<u16> {
    use std::net::TcpListener;
    (0..200).find_map(|_| {
        let first = TcpListener::bind("127.0.0.1:0").ok()?;
        let port = first.local_addr().ok()?.port();
        (port < u16::MAX && TcpListener::bind(("127.0.0.1", port + 1)).is_ok()).then_some(port)
    })
}

/// Loop timings of a lockstep (`--fast`) run across the two processes, from its logs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CrossProcessCycle {
    /// Plant state stamp k -> plant state stamp k+1: command k+1 computed by the controller,
    /// sent, received, integrated and the state published again [us].
    pub lockstep_cycle: Distribution,
    /// Plant state stamp -> the controller has published the command answering it [us].
    pub state_to_command: Distribution,
    /// From the controller's first wake-up to its last publish [s] (the loop without process
    /// start-up and log finalisation).
    pub loop_span_s: f64,
}

/// Reads the two logs of a recorded `--fast` run.
pub fn cross_process_cycle(run: &LaunchRun) -> Result<Option<CrossProcessCycle>, RunError> {
    let (Some(c), Some(p)) = (&run.controller_log, &run.plant_log) else {
        return Ok(None);
    };
    // Streamed: only the two latencies per cycle are kept.
    let controller = LogReader::open(c)?;
    let mut span = None;
    let mut state_to_command = Vec::new();
    for r in controller.controller_cycles_iter()? {
        let r = r?;
        let first_wake = span.map_or(r.wake_ns, |(a, _)| a);
        span = Some((first_wake, r.publish_ns));
        if r.state_seq > 0 {
            state_to_command.push(r.publish_ns.saturating_sub(r.state_stamp_ns));
        }
    }
    let loop_span_s = span.map_or(0.0, |(a, z)| z.saturating_sub(a) as f64 / 1e9);
    let plant = LogReader::open(p)?;
    let mut lockstep_cycle = Vec::new();
    let mut previous: Option<halc::record::PlantCycleRecord> = None;
    for r in plant.plant_cycles_iter()? {
        let r = r?;
        if let Some(w0) = previous {
            if r.seq == w0.seq + 1 && w0.command_seq > 0 {
                lockstep_cycle.push(r.stamp_ns.saturating_sub(w0.stamp_ns));
            }
        }
        previous = Some(r);
    }
    Ok(Some(CrossProcessCycle {
        lockstep_cycle: Distribution::from_ns(&mut lockstep_cycle),
        state_to_command: Distribution::from_ns(&mut state_to_command),
        loop_span_s,
    }))
}
