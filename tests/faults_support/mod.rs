//! Helpers of the fault tests (`tests/faults_*.rs`): real `halc` / `plant-sim` processes with
//! their output in files (no pipe can fill up and stall a process), configs made robust for a
//! loaded 2-core machine, and waiting on logs instead of on the wall clock.
#![allow(dead_code)]

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use halc::config::{Config, Scheduler};
use halc::record::{EventCode, EventRecord, LogReader};

/// Generous bound for anything a process should do "soon" on a loaded machine.
pub const SOON: Duration = Duration::from_secs(60);

/// The paper config for `robot`, robust against a loaded machine: normal scheduling (the tests
/// share 2 cores with other work), no memory locking, no deadline-miss stop, state timeout and
/// watchdog far above any stall. Tests about a timeout set that one back.
pub fn robust_config(robot: &str) -> Config {
    make_robust(Config::paper_default(), robot)
}

/// `c` with [`robust_config`]'s settings and the robot name `robot` (for other arms' configs).
pub fn make_robust(mut c: Config, robot: &str) -> Config {
    c.robot.name = robot.to_owned();
    c.control_loop.deadline_us = 999;
    c.control_loop.max_consecutive_misses = halc::config::bounds::MAX_LOOP_CYCLES;
    c.control_loop.state_timeout_cycles = 5_000;
    c.control_loop.status_interval_s = 1000.0;
    for rt in [&mut c.rt, &mut c.plant.rt] {
        rt.scheduler = Scheduler::Other;
        rt.lock_memory = false;
    }
    c.plant.watchdog_ms = 5_000;
    c
}

/// Writes `config` to `dir/name.toml`.
pub fn write(dir: &Path, name: &str, config: &Config) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config.to_toml_string().expect("config serialises")).unwrap();
    path
}

/// A running process whose stdout and stderr go to files in the test's directory.
pub struct Proc {
    /// The child.
    pub child: Child,
    /// Name for messages.
    pub name: String,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Proc {
    /// Spawns `cmd` with its output in `dir/<name>.stdout|stderr`.
    pub fn spawn(mut cmd: Command, dir: &Path, name: &str) -> Proc {
        let stdout = dir.join(format!("{name}.stdout"));
        let stderr = dir.join(format!("{name}.stderr"));
        cmd.stdin(Stdio::null())
            .stdout(File::create(&stdout).unwrap())
            .stderr(File::create(&stderr).unwrap());
        let child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Proc {
            child,
            name: name.to_owned(),
            stdout,
            stderr,
        }
    }

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Sends `sig`.
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.pid(), sig) };
    }

    /// True while the process has not exited.
    pub fn running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Waits up to `timeout` for the exit; panics with the output otherwise.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            if start.elapsed() > timeout {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!(
                    "{} did not exit within {timeout:?}\n{}",
                    self.name,
                    self.output()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// What it wrote to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// What it wrote to stdout so far.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    /// Both streams, for failure messages.
    pub fn output(&self) -> String {
        format!(
            "--- {} stdout:\n{}\n--- {} stderr:\n{}",
            self.name,
            self.stdout(),
            self.name,
            self.stderr()
        )
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The `halc` binary under test.
pub fn halc_exe() -> PathBuf {
    crate::support::halc_path()
}

/// The `plant-sim` binary next to it.
pub fn plant_sim_exe() -> PathBuf {
    let path = halc_exe().with_file_name("plant-sim");
    assert!(
        path.is_file(),
        "{} is missing: run `cargo build --workspace --bins` first",
        path.display()
    );
    path
}

/// `halc <args>` with warnings on stderr.
pub fn halc_cmd(args: &[&str]) -> Command {
    let mut cmd = Command::new(halc_exe());
    cmd.args(args).env("RUST_LOG", "warn");
    cmd
}

/// `plant-sim --config <config> --out-dir <dir> --log-name <stem>` plus `extra`.
pub fn spawn_plant(dir: &Path, config: &Path, stem: &str, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(plant_sim_exe());
    cmd.arg("--config")
        .arg(config)
        .arg("--out-dir")
        .arg(dir)
        .arg("--log-name")
        .arg(stem)
        .args(extra)
        .env("RUST_LOG", "info");
    Proc::spawn(cmd, dir, &format!("{stem}-plant-sim"))
}

/// The stdout of `halc <args> <path>` (e.g. `replay`, `report --json` on a log), asserting that
/// it succeeded.
pub fn halc_stdout(args: &[&str], path: &Path) -> String {
    let out = halc_cmd(args).arg(path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "halc {args:?} {}: {}\n{stdout}\n{}",
        path.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// `halc run --config <config> --out-dir <dir> --log-name <stem>` plus `extra`.
pub fn spawn_run(dir: &Path, config: &Path, stem: &str, extra: &[&str]) -> Proc {
    let mut cmd = halc_cmd(&["run", "--drive-timeout", "60"]);
    cmd.arg("--config")
        .arg(config)
        .arg("--out-dir")
        .arg(dir)
        .arg("--log-name")
        .arg(stem)
        .args(extra);
    Proc::spawn(cmd, dir, &format!("{stem}-halc-run"))
}

/// `halc launch --config <config> --out-dir <dir> --log-name <stem>` plus `extra`.
pub fn spawn_launch(dir: &Path, config: &Path, stem: &str, extra: &[&str]) -> Proc {
    let mut cmd = halc_cmd(&["launch", "--drive-timeout", "60"]);
    cmd.arg("--config")
        .arg(config)
        .arg("--out-dir")
        .arg(dir)
        .arg("--log-name")
        .arg(stem)
        .args(extra);
    Proc::spawn(cmd, dir, &format!("{stem}-halc-launch"))
}

/// `<dir>/<stem>-plant.mcap`.
pub fn plant_log(dir: &Path, stem: &str) -> PathBuf {
    dir.join(format!("{stem}-plant.mcap"))
}

/// `<dir>/<stem>-controller.mcap`.
pub fn controller_log(dir: &Path, stem: &str) -> PathBuf {
    dir.join(format!("{stem}-controller.mcap"))
}

/// Polls `cond` every 50 ms for up to `timeout`; panics with `what` if it never holds.
pub fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?}: {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Number of cycle records readable so far in a (possibly unfinished) log.
pub fn log_cycles(path: &Path) -> usize {
    let Ok(log) = LogReader::open(path) else {
        return 0;
    };
    log.plant_cycles()
        .map(|c| c.len())
        .or_else(|_| log.controller_cycles().map(|c| c.len()))
        .unwrap_or(0)
}

/// Waits until the log at `path` holds at least `n` cycle records (the run is under way).
pub fn wait_for_cycles(path: &Path, n: usize, proc: &mut Proc) {
    let start = Instant::now();
    loop {
        if log_cycles(path) >= n {
            return;
        }
        assert!(
            proc.running(),
            "{} exited before {} had {n} cycles\n{}",
            proc.name,
            path.display(),
            proc.output()
        );
        assert!(
            start.elapsed() < SOON,
            "{} has fewer than {n} cycles after {SOON:?}\n{}",
            path.display(),
            proc.output()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Opens a log that must be finalised (summary present, no warnings about damage).
pub fn complete_log(path: &Path) -> LogReader {
    let log = LogReader::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        log.report().complete,
        "{} is not finalised: {:?}",
        path.display(),
        log.report().warnings
    );
    crate::faults_event_codes::assert_event_tables(&log);
    log
}

/// The events of a log as `(code, cycle, text)`, for assertions and failure messages.
pub fn events(log: &LogReader) -> Vec<(&'static str, u64, String)> {
    log.events()
        .iter()
        .map(|e: &EventRecord| (e.code_name(), e.cycle, e.text().to_owned()))
        .collect()
}

/// The one event with `code` whose text contains `needle`; panics listing all events otherwise.
pub fn find_event<'a>(log: &'a LogReader, code: EventCode, needle: &str) -> &'a EventRecord {
    log.events()
        .iter()
        .find(|e| e.code() == Some(code) && e.text().contains(needle))
        .unwrap_or_else(|| {
            panic!(
                "no event with code {code} containing {needle:?} in {}: {:#?}",
                log.path().display(),
                events(log)
            )
        })
}

/// The plant's final summary (the JSON in `halc.final`).
pub fn plant_summary(log: &LogReader) -> serde_json::Value {
    let json = log.summary_json().expect("the plant log has a summary");
    serde_json::from_str(json).expect("summary is JSON")
}

/// The pid of the (first) child process of `pid`, once it has one.
pub fn child_pid(pid: i32) -> Option<i32> {
    let children =
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default();
    children.split_whitespace().next()?.parse().ok()
}

/// True while a process with `pid` exists and is not a zombie.
pub fn pid_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // Field 3 (after the parenthesised name) is the state; Z = zombie, X = dead.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// A unique robot name (parallel tests never share iceoryx2 services).
pub fn unique_robot(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "f-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// `halc sim --json` and `halc launch --fast --json` (log stem `stem`) of the config at `cfg`,
/// both run to their end.
pub struct SimAndLaunch {
    /// The `halc sim` process, ended.
    pub sim: Proc,
    /// The `halc launch --fast` process, ended.
    pub launch: Proc,
    /// Their exit codes (sim, launch).
    pub codes: (Option<i32>, Option<i32>),
    /// Their JSON objects on stdout (sim, launch).
    pub json: (serde_json::Value, serde_json::Value),
}

/// Runs `halc sim` and `halc launch --fast` of `cfg` (see [`SimAndLaunch`]) and asserts that
/// the summary keys both print are equal, bit for bit (`theta_true` is the sim's only).
pub fn sim_and_launch_fast(dir: &Path, cfg: &Path, stem: &str) -> SimAndLaunch {
    let mut sim_cmd = halc_cmd(&["sim", "--json", "--config"]);
    sim_cmd.arg(cfg);
    let mut sim = Proc::spawn(sim_cmd, dir, &format!("{stem}-halc-sim"));
    let mut launch = spawn_launch(dir, cfg, stem, &["--fast", "--json"]);
    let codes = (sim.wait(SOON).code(), launch.wait(SOON).code());
    let parse = |p: &Proc| -> serde_json::Value {
        serde_json::from_str(&p.stdout()).unwrap_or_else(|e| panic!("{e}\n{}", p.output()))
    };
    let json = (parse(&sim), parse(&launch));
    for key in [
        "controller",
        "period_s",
        "duration_s",
        "cycles",
        "fault",
        "joints",
        "theta_hat",
    ] {
        assert_eq!(
            json.0[key], json.1[key],
            "`{key}` differs: sim vs launch --fast"
        );
    }
    SimAndLaunch {
        sim,
        launch,
        codes,
        json,
    }
}
