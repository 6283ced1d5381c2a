//! Helpers shared by the process-level integration tests: unique robot names (so parallel tests
//! never share iceoryx2 services), temp configs, and running the real binaries with a timeout.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use halc::config::Config;

/// The `halc` binary under test.
pub fn halc() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_halc"));
    cmd.env("RUST_LOG", "warn");
    cmd
}

/// The `plant-sim` binary, next to `halc` (built by `cargo build --workspace --bins`).
pub fn plant_sim_path() -> PathBuf {
    let halc = PathBuf::from(env!("CARGO_BIN_EXE_halc"));
    let path = halc.with_file_name("plant-sim");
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

/// The harness's name for test `name` in the module `module_path!()` gives (the crate name, the
/// first component, is not part of it): `"record_sigkill::sigkill_probe"` for
/// `test_name(module_path!(), "sigkill_probe")` in `tests/record_sigkill.rs`.
pub fn test_name(module: &str, name: &str) -> String {
    match module.split_once("::") {
        Some((_crate, path)) => format!("{path}::{name}"),
        None => name.to_owned(),
    }
}
