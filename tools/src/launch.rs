//! `halc launch`: starts plant-sim as a child process, runs the controller, stops both in order.
//!
//! Order of a run: write the resolved config next to the logs (both processes read that one
//! file), spawn plant-sim in its own process group (so a terminal Ctrl-C reaches only us and
//! the controller can command torque-off before the plant stops), wait for its services, run the
//! controller, then SIGTERM plant-sim and wait for it to finalise its log.
//!
//! plant-sim is started with `PR_SET_PDEATHSIG =` [`PARENT_DEATH_SIGNAL`] (SIGUSR1): if
//! `halc launch` dies without stopping it (SIGKILL, or the forced exit of a second Ctrl-C), the
//! kernel signals plant-sim and it stops in order (torque off, log finalised), so no orphan
//! keeps the robot's services and the next launch starts without manual clean-up. Linux sends
//! the death signal each time the child is re-parented (once per exiting thread of a dying
//! multi-threaded parent), so it is a signal plant-sim treats as an idempotent stop request,
//! not SIGTERM (whose second delivery forces an immediate exit).

use std::os::unix::process::{CommandExt as _, ExitStatusExt as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use halc::config::PlantClock;
use halc::contract::{ContractOpenError, ControllerEndpoint};
use halc::node::{
    controller_log_path, run_controller, ControllerError, ControllerOptions, ControllerReport,
};
use halc::plant::PLANT_LOG_SUFFIX;
use halc::record::{check_log_name, LogAccess, LogFileError, LogNameError};
use serde::Serialize;
use thiserror::Error;

/// Environment variable naming the plant-sim executable (default: next to `halc`).
pub const PLANT_SIM_ENV: &str = "HALC_PLANT_SIM";

/// The signal plant-sim receives when `halc launch` dies (`PR_SET_PDEATHSIG`): an orderly stop.
pub const PARENT_DEATH_SIGNAL: i32 = libc::SIGUSR1;

/// How long plant-sim gets to finalise its log after SIGTERM before it is killed.
pub const PLANT_STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// What `halc launch` needs.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The controller's options (its `log_path` is set by [`launch`]).
    pub controller: ControllerOptions,
    /// Directory of the resolved config and both logs.
    pub out_dir: PathBuf,
    /// File stem of this run (`<stem>.toml`, `<stem>-controller.mcap`, `<stem>-plant.mcap`).
    pub stem: String,
    /// Whether both processes record.
    pub record: bool,
    /// The plant-sim executable.
    pub plant_exe: PathBuf,
    /// The plant's clock for this run (`--fast` forces lockstep).
    pub plant_clock: PlantClock,
}

/// The outcome of a launched run.
#[derive(Debug, Clone, Serialize)]
pub struct LaunchReport {
    /// The controller's report (summary, timing, stop cause).
    #[serde(flatten)]
    pub controller: ControllerReport,
    /// Files this run wrote.
    pub files: LaunchFiles,
    /// plant-sim's exit code (`None` if it was killed by a signal).
    pub plant_exit_code: Option<i32>,
    /// The signal that killed plant-sim, if it was killed (e.g. 9 for an external SIGKILL).
    pub plant_exit_signal: Option<i32>,
}

/// Files a launched run wrote.
#[derive(Debug, Clone, Serialize)]
pub struct LaunchFiles {
    /// The resolved config both processes read.
    pub config: PathBuf,
    /// The controller's log.
    pub controller_log: Option<PathBuf>,
    /// The plant's log.
    pub plant_log: Option<PathBuf>,
}

/// Why a launch failed.
#[derive(Debug, Error)]
pub enum LaunchError {
    /// plant-sim is not where it should be.
    #[error(
        "plant-sim not found at {path}: build it with `cargo build --workspace --bins` (or \
         `cargo build --release -p plant-sim` for a release `halc`), or point {PLANT_SIM_ENV} at it"
    )]
    PlantSimMissing {
        /// Where it was looked for.
        path: PathBuf,
    },
    /// The log name cannot be used as a file stem.
    #[error(transparent)]
    LogName(#[from] LogNameError),
    /// A file of the run exists already, or the output directory or the config file could not
    /// be created.
    #[error(transparent)]
    File(#[from] LogFileError),
    /// plant-sim could not be started.
    #[error("cannot start {path}: {source}")]
    Spawn {
        /// The executable.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// plant-sim exited before the controller could connect.
    #[error("plant-sim exited with {status} before its services came up (its error is above)")]
    PlantExitedEarly {
        /// Its exit status.
        status: ExitStatus,
    },
    /// plant-sim's services did not appear in time.
    #[error("plant-sim did not open its services within {waited_ms} ms")]
    PlantNotReady {
        /// How long we waited [ms].
        waited_ms: u128,
    },
    /// Opening the contract failed for another reason.
    #[error(transparent)]
    Contract(#[from] ContractOpenError),
    /// The controller failed to start or to finalise its log.
    #[error(transparent)]
    Controller(#[from] ControllerError),
}

/// The plant-sim executable: `$HALC_PLANT_SIM`, else `plant-sim` next to the running executable.
pub fn find_plant_sim() -> Result<PathBuf, LaunchError> {
    let path = match std::env::var_os(PLANT_SIM_ENV) {
        Some(path) => PathBuf::from(path),
        None => {
            let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("halc"));
            let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
            // Test binaries live in target/<profile>/deps; the binaries one level up.
            let beside = dir.join("plant-sim");
            if beside.is_file() || dir.file_name().is_none_or(|n| n != "deps") {
                beside
            } else {
                dir.parent().unwrap_or(&dir).join("plant-sim")
            }
        }
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(LaunchError::PlantSimMissing { path })
    }
}

/// The files a launched run with stem `stem` creates in `dir`: the resolved config, then (when
/// recording) the plant's and the controller's logs.
pub fn run_files(dir: &Path, stem: &str, record: bool) -> Vec<PathBuf> {
    let mut files = vec![dir.join(format!("{stem}.toml"))];
    if record {
        files.push(dir.join(format!("{stem}{PLANT_LOG_SUFFIX}")));
        files.push(controller_log_path(dir, stem));
    }
    files
}

/// Fails with [`LogFileError::Exists`] for the first of `paths` that exists (a dangling symlink
/// included): halc never overwrites the files of an earlier run.
pub fn refuse_existing(paths: &[PathBuf]) -> Result<(), LogFileError> {
    match paths.iter().find(|p| p.symlink_metadata().is_ok()) {
        Some(path) => Err(LogFileError::Exists { path: path.clone() }),
        None => Ok(()),
    }
}

/// A run stem from the wall clock: `run-<unix seconds>-<pid>`.
pub fn default_stem() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("run-{secs}-{}", std::process::id())
}

/// Runs plant-sim + the controller; see the module docs for the order.
pub fn launch(opts: &LaunchOptions, stop: &AtomicBool) -> Result<LaunchReport, LaunchError> {
    check_log_name(&opts.stem)?;
    let files = run_files(&opts.out_dir, &opts.stem, opts.record);
    refuse_existing(&files)?;
    let access = LogAccess::from_group(opts.controller.experiment.config.record.group.as_deref());
    access.create_dir(&opts.out_dir)?;
    let config_path = files[0].clone();
    access.write_new(&config_path, opts.controller.config_toml.as_bytes())?;
    let plant_log = opts.record.then(|| files[1].clone());
    let controller_log = opts.record.then(|| files[2].clone());

    let mut command = Command::new(&opts.plant_exe);
    command
        .arg("--config")
        .arg(&config_path)
        .arg("--clock")
        .arg(match opts.plant_clock {
            PlantClock::Lockstep => "lockstep",
            PlantClock::Realtime => "realtime",
        })
        .arg("--out-dir")
        .arg(&opts.out_dir)
        .arg("--log-name")
        .arg(&opts.stem)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .process_group(0);
    if !opts.record {
        command.arg("--no-record");
    }
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the forked child before exec and calls only async-signal-safe
    // functions (prctl, getppid); it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            // A stop request when we die without stopping it: plant-sim then stops in order.
            if libc::prctl(libc::PR_SET_PDEATHSIG, PARENT_DEATH_SIGNAL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // We died between fork and prctl: do not start an orphan.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    let mut child = command.spawn().map_err(|source| LaunchError::Spawn {
        path: opts.plant_exe.clone(),
        source,
    })?;
    let mut plant = PlantChild {
        child: Some(&mut child),
    };
    plant.wait_ready(
        &opts.controller.experiment.config.robot.name,
        opts.controller.drive_timeout,
    )?;

    let mut controller_opts = opts.controller.clone();
    controller_opts.log_path = controller_log.clone();
    let result = run_controller(&controller_opts, stop);
    let status = plant.stop();
    let controller = result?;
    Ok(LaunchReport {
        controller,
        files: LaunchFiles {
            config: config_path,
            controller_log,
            plant_log,
        },
        plant_exit_code: status.and_then(|s| s.code()),
        plant_exit_signal: status.and_then(|s| s.signal()),
    })
}

/// plant-sim as a supervised child: stopped (SIGTERM, then SIGKILL) on every way out.
struct PlantChild<'a> {
    child: Option<&'a mut Child>,
}

impl PlantChild<'_> {
    /// Waits until the plant's services exist, failing fast if the process exits.
    fn wait_ready(&mut self, robot: &str, timeout: Duration) -> Result<(), LaunchError> {
        let start = Instant::now();
        loop {
            if let Some(child) = self.child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    self.child = None;
                    return Err(LaunchError::PlantExitedEarly { status });
                }
            }
            match ControllerEndpoint::open(robot) {
                Ok(_) => return Ok(()),
                Err(ContractOpenError::ServiceNotFound { .. }) => {}
                Err(e) => return Err(e.into()),
            }
            if start.elapsed() > timeout {
                return Err(LaunchError::PlantNotReady {
                    waited_ms: start.elapsed().as_millis(),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM, wait for it to finalise, SIGKILL after [`PLANT_STOP_TIMEOUT`].
    fn stop(&mut self) -> Option<ExitStatus> {
        let child = self.child.take()?;
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let start = Instant::now();
        while start.elapsed() < PLANT_STOP_TIMEOUT {
            if let Ok(Some(status)) = child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        tracing::error!(
            "plant-sim did not stop within {PLANT_STOP_TIMEOUT:?} of SIGTERM; killing it"
        );
        let _ = child.kill();
        child.wait().ok()
    }
}

impl Drop for PlantChild<'_> {
    fn drop(&mut self) {
        self.stop();
    }
}
