//! Corrupt, truncated, foreign and empty logs given to `halc replay` (issue 7, row 9): a clear
//! error with exit 2 when nothing usable is left, or a warning naming what could be read; never
//! a panic. (The reader itself is fuzzed in `tests/record_corrupt.rs`; report and plot belong to
//! their own tests.)

use std::path::Path;
use std::process::Output;

use crate::faults_support::*;

fn replay(log: &Path) -> Output {
    let out = halc_cmd(&["replay"])
        .arg(log)
        .output()
        .expect("run halc replay");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked") && out.status.code() != Some(101),
        "{}: replay panicked:\n{err}",
        log.display()
    );
    out
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A real controller log of 1 s from `halc launch --fast` (its bytes).
fn real_log(dir: &Path) -> Vec<u8> {
    let config = robust_config(&unique_robot("logs"));
    let cfg = write(dir, "cfg", &config);
    let mut launch = spawn_launch(dir, &cfg, "src", &["--fast", "--duration", "1"]);
    assert_eq!(launch.wait(SOON).code(), Some(0), "{}", launch.output());
    let path = controller_log(dir, "src");
    let ok = replay(&path);
    assert_eq!(ok.status.code(), Some(0), "{}", stderr(&ok));
    std::fs::read(path).unwrap()
}

#[test]
fn empty_foreign_and_wrong_role_logs_are_a_clear_error_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = real_log(dir.path());
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("empty", Vec::new(), "is empty (0 bytes): not an MCAP log"),
        (
            "text",
            b"hello, not a log\n".to_vec(),
            "is not an MCAP file",
        ),
        ("magic-only", bytes[..8].to_vec(), "error: "),
        ("header-cut", bytes[..40].to_vec(), "error: "),
    ];
    for (name, content, needle) in cases {
        let path = dir.path().join(format!("{name}.mcap"));
        std::fs::write(&path, content).unwrap();
        let out = replay(&path);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.starts_with("error: "), "{name}: {err}");
        assert!(err.contains(needle), "{name}: {needle:?} in {err}");
        assert_eq!(err.lines().count(), 1, "{name}: one line: {err}");
    }
    // A plant log is a halc log of the other role.
    let out = replay(&plant_log(dir.path(), "src"));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("plant"), "{}", stderr(&out));
    let out = replay(&dir.path().join("missing.mcap"));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("missing.mcap"));
}

#[test]
fn truncated_logs_replay_what_could_be_read_with_a_warning_or_fail_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = real_log(dir.path());
    for fraction in [0.1, 0.25, 0.5, 0.75, 0.9, 0.99] {
        let cut = (bytes.len() as f64 * fraction) as usize;
        let path = dir.path().join(format!("cut-{cut}.mcap"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let out = replay(&path);
        let err = stderr(&out);
        match out.status.code() {
            // What was read replays identically, and the damage is named.
            Some(0) => assert!(err.contains("warning: "), "cut at {cut}: {err}"),
            Some(2) => assert!(err.starts_with("error: "), "cut at {cut}: {err}"),
            other => panic!("cut at {cut}: exit {other:?}: {err}"),
        }
    }
}

#[test]
fn corrupted_bytes_never_panic_and_end_in_a_warning_or_a_named_error() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = real_log(dir.path());
    // Deterministic pseudo-random positions (xorshift), 40 single-byte flips and 10 smears.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for i in 0..50 {
        let mut damaged = bytes.clone();
        let at = (next() % damaged.len() as u64) as usize;
        if i < 40 {
            damaged[at] ^= 1 << (next() % 8);
        } else {
            let end = (at + 64).min(damaged.len());
            damaged[at..end].fill(0xa5);
        }
        let path = dir.path().join(format!("flip-{i}.mcap"));
        std::fs::write(&path, &damaged).unwrap();
        let out = replay(&path);
        let err = stderr(&out);
        match out.status.code() {
            // Untouched data (e.g. a flip in padding or an unused field) or a skipped chunk.
            Some(0) => {}
            // A skipped chunk leaves a gap: the cycles after it no longer replay identically,
            // and replay names the first differing cycle.
            Some(1) => assert!(err.contains("differs"), "flip {i} at {at}: {err}"),
            Some(2) => assert!(err.starts_with("error: "), "flip {i} at {at}: {err}"),
            other => panic!("flip {i} at {at}: exit {other:?}: {err}"),
        }
    }
}

/// Lets the files of `cmd`'s process grow to `limit` bytes (`RLIMIT_FSIZE`, with `SIGXFSZ`
/// ignored so that a write beyond it fails with `EFBIG`, as on a full disk, instead of killing
/// the process).
fn limit_file_size(cmd: &mut std::process::Command, limit: u64) {
    use std::os::unix::process::CommandExt as _;
    // SAFETY: only async-signal-safe calls (setrlimit, signal) between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let rlim = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &rlim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
}

/// `halc run --fast` whose files may grow to `limit` bytes ([`limit_file_size`]).
fn spawn_run_with_file_size_limit(dir: &Path, cfg: &Path, stem: &str, limit: u64) -> Proc {
    let mut cmd = halc_cmd(&["run", "--fast", "--drive-timeout", "60", "--config"]);
    cmd.arg(cfg)
        .arg("--out-dir")
        .arg(dir)
        .arg("--log-name")
        .arg(stem);
    limit_file_size(&mut cmd, limit);
    Proc::spawn(cmd, dir, &format!("{stem}-halc-run"))
}

#[test]
fn a_log_writer_that_fails_stops_the_run_at_once_with_torque_off_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("wrfail");
    let config = robust_config(&robot);
    assert_eq!(config.run.duration_s, 120.0);
    let cfg = write(dir.path(), "cfg", &config);
    let mut plant = spawn_plant(dir.path(), &cfg, "wf", &["--no-record"]);
    // The log's header and a few chunks fit in 256 KB; 120 s of cycles (some MB) do not.
    let mut run = spawn_run_with_file_size_limit(dir.path(), &cfg, "wf", 256 * 1024);
    let status = run.wait(SOON);
    let err = run.stderr();
    assert_eq!(status.code(), Some(1), "{}", run.output());
    assert!(
        err.contains("controller stopping: the log's writer stopped at cycle"),
        "the loop stops on the failed writer: {}",
        run.output()
    );
    assert!(
        err.contains("File too large"),
        "the writer's error is reported: {}",
        run.output()
    );
    // Stopped at once, not after the 120 000 cycles of the run.
    let cycle: u64 = err
        .split("the log's writer stopped at cycle ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|k| k.parse().ok())
        .expect("the cycle is named");
    assert!(cycle < 100_000, "stopped at cycle {cycle}");
    // The drive got its torque-off and is still serving, in order.
    assert!(plant.running(), "{}", plant.output());
    assert!(
        !plant.stderr().contains("WATCHDOG"),
        "no watchdog trip: {}",
        plant.output()
    );
    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
}

/// The plant's side of the same failure: plant-sim whose log writer dies stops with torque off
/// and a last state carrying `DRIVE_FAULT` besides `STOPPING`, so the controller stops on a drive
/// fault (exit 1) instead of taking it for an orderly end (exit 0); plant-sim exits 1.
#[test]
fn a_plant_whose_log_writer_fails_stops_with_a_drive_fault_the_controller_reports() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("pwfail");
    let config = robust_config(&robot);
    let cfg = write(dir.path(), "cfg", &config);
    let mut cmd = std::process::Command::new(plant_sim_exe());
    cmd.arg("--config")
        .arg(&cfg)
        .arg("--out-dir")
        .arg(dir.path())
        .arg("--log-name")
        .arg("pw")
        .env("RUST_LOG", "info");
    limit_file_size(&mut cmd, 256 * 1024);
    let mut plant = Proc::spawn(cmd, dir.path(), "pw-plant-sim");
    let mut run = spawn_run(dir.path(), &cfg, "pw", &["--fast", "--no-record"]);
    assert_eq!(run.wait(SOON).code(), Some(1), "{}", run.output());
    assert!(
        run.stderr().contains("DRIVE_FAULT"),
        "the controller names the drive fault: {}",
        run.output()
    );
    assert_eq!(plant.wait(SOON).code(), Some(1), "{}", plant.output());
    assert!(
        plant.stderr().contains("File too large"),
        "{}",
        plant.output()
    );
}
