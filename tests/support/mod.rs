//! Helpers shared by the process-level integration tests: unique robot names (so parallel tests
//! never share iceoryx2 services), temp configs, and running the real binaries with a timeout.
//!
//! All integration tests run in one harness process (`tests/tests.rs`), two test threads by
//! default, so two more helpers keep them from disturbing each other: [`timing_lock`] for the
//! tests whose assertions depend on their own scheduling latency, and [`in_own_process`] for the
//! tests that change process-wide state.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use halc::config::Config;

/// The `halc` binary under test.
pub fn halc() -> Command {
    let mut cmd = Command::new(halc_path());
    cmd.env("RUST_LOG", "warn");
    cmd
}

/// The `halc` binary (built by `cargo build --workspace --bins`).
pub fn halc_path() -> PathBuf {
    workspace_bin("halc")
}

/// The `plant-sim` binary, next to `halc` (built by `cargo build --workspace --bins`).
pub fn plant_sim_path() -> PathBuf {
    workspace_bin("plant-sim")
}

/// `target/<profile>/<name>`: the workspace's binaries sit one level above the test executable
/// (`target/<profile>/deps/<test>-<hash>`), whichever package they belong to.
fn workspace_bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable's path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test executable is in target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: run `cargo build --workspace --bins` first (scripts/test does)",
        path.display()
    );
    path
}

/// A robot name no other test (or test process) uses.
pub fn unique_robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// The paper config with `robot` as the robot name and `edit` applied, written to `dir/name.toml`.
pub fn write_config(
    dir: &Path,
    name: &str,
    robot: &str,
    edit: impl FnOnce(&mut Config),
) -> PathBuf {
    let mut config = Config::paper_default();
    config.robot.name = robot.to_owned();
    edit(&mut config);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, config.to_toml_string().expect("config serialises")).unwrap();
    path
}

/// Runs `cmd` to completion, killing it after `timeout` (then panicking with what it printed).
pub fn output_within(mut cmd: Command, timeout: Duration) -> Output {
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let child = cmd.spawn().expect("spawn");
    wait_output(child, timeout)
}

/// Waits for `child` (spawned with piped stdout/stderr) for at most `timeout`.
pub fn wait_output(mut child: Child, timeout: Duration) -> Output {
    let start = Instant::now();
    loop {
        if let Some(_status) = child.try_wait().unwrap() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "process did not finish within {timeout:?}\nstdout:\n{}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits for a child's exit status for at most `timeout`.
pub fn wait_status(child: &mut Child, timeout: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Sends `signal` to `child`.
pub fn signal(child: &Child, signal: i32) {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, signal) };
}

/// stdout parsed as one JSON object.
pub fn json_stdout(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not one JSON object ({e})\nstdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Panics with both streams unless the process exited with `code`.
pub fn assert_exit(out: &Output, code: i32) {
    assert_eq!(
        out.status.code(),
        Some(code),
        "exit status {:?}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Held by every timing-sensitive test for its whole run, so that no two of them overlap: the
/// tests whose assertions depend on the scheduling latency of their own threads or processes at a
/// real-time rate (lateness, stall and latency bounds, a push-time bound, states or periods served
/// in wall time, a short watchdog, a real-time run that must not fault). Each of them had a test
/// binary (a process) of its own before the harness was merged, so they never ran alongside each
/// other; the other tests of the harness may still run next to them, as tests of one binary did.
pub fn timing_lock() -> MutexGuard<'static, ()> {
    static TIMING: Mutex<()> = Mutex::new(());
    // A failed timing test must not fail the others.
    TIMING.lock().unwrap_or_else(|e| e.into_inner())
}

/// The harness's name for test `name` in the module `module_path!()` gives (the crate name, the
/// first component, is not part of it): `"record_sigkill::sigkill_probe"` for
/// `test_name(module_path!(), "sigkill_probe")` in `tests/record_sigkill.rs`.
pub fn test_name(module: &str, name: &str) -> String {
    match module.split_once("::") {
        Some((_crate, path)) => format!("{path}::{name}"),
        None => name.to_owned(),
    }
}

/// Set in the child process that [`in_own_process`] starts, to the one test it runs.
const OWN_PROCESS_TEST: &str = "HALC_TEST_OWN_PROCESS";

/// For a test that changes process-wide state (`mlockall` locks the whole harness process's
/// memory, and `RtObtained::current()`, compared by other tests, reports it): runs the test in a
/// child process of its own, this harness binary run on exactly that test, as it ran when every
/// test file was a binary of its own.
///
/// Call it first in the test, with `module_path!()` and the test's function name, and return at
/// once if it returns `false`: the child ran the test, passed (else this panics with its output)
/// and really ran it (one test passed, so a misspelt name cannot pass silently). In the child it
/// returns `true`: run the test.
pub fn in_own_process(module: &str, name: &str) -> bool {
    let test = test_name(module, name);
    if std::env::var(OWN_PROCESS_TEST).as_deref() == Ok(test.as_str()) {
        return true;
    }
    let out = Command::new(std::env::current_exe().expect("the harness binary"))
        .args([test.as_str(), "--exact", "--nocapture", "--test-threads=1"])
        .env(OWN_PROCESS_TEST, &test)
        .stdin(Stdio::null())
        .output()
        .expect("start the harness binary for one test");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    print!("{stdout}");
    eprint!("{stderr}");
    assert!(
        out.status.success(),
        "{test} failed in its own process ({})",
        out.status
    );
    assert!(
        stdout.contains("test result: ok. 1 passed;"),
        "{test} did not run in its own process: is the name right?"
    );
    false
}

/// `r` without what only a live loop knows: the loop timing, the state's and the command's
/// stamps and the timing flags. What is left is what `halc sim` records for the same cycle.
pub fn without_loop_timing(
    r: &halc::record::ControllerCycleRecord,
) -> halc::record::ControllerCycleRecord {
    use halc::record::cycle_flags;
    let mut r = *r;
    r.state_stamp_ns = 0;
    r.command_stamp_ns = 0;
    r.slot_start_ns = 0;
    r.wake_ns = 0;
    r.publish_ns = 0;
    r.lateness_ns = 0;
    r.compute_ns = 0;
    r.skipped_before = 0;
    r.flags &= !(cycle_flags::LATE
        | cycle_flags::DEADLINE_MISS
        | cycle_flags::STALE
        | cycle_flags::SKIPPED
        | cycle_flags::LAST);
    r
}

/// Asserts that the controller log's records are, cycle by cycle and but for the loop timing,
/// the records `halc sim` produced (`sim`); `what` names the comparison.
pub fn assert_records_equal(
    what: &str,
    log: &[halc::record::ControllerCycleRecord],
    sim: &[halc::record::ControllerCycleRecord],
) {
    assert_eq!(log.len(), sim.len(), "{what}: record counts differ");
    for (r, s) in log.iter().zip(sim) {
        let (r, s) = (without_loop_timing(r), without_loop_timing(s));
        // Bit for bit: the Debug form prints every f64 with round-trip precision.
        assert_eq!(
            format!("{r:?}"),
            format!("{s:?}"),
            "{what}: cycle {}",
            s.cycle
        );
    }
}
