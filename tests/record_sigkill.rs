//! A recording process SIGKILLed mid-run: the log it leaves behind is read linearly, all
//! cycles are present without gaps up to at most the last ~100 ms (the open chunk) plus the
//! ring content, and the reader says the file was not finalised.
//!
//! The writer process is this test binary itself, re-run with `--ignored --exact` on the
//! helper `record_sigkill::sigkill_probe_records_at_1khz_until_killed` and the log path in
//! `HALC_RECORD_PROBE_PATH` (without it the helper returns at once).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::record_support::*;
use crate::support;
use halc::record::{CycleRecord, LogReader, PlantCycleRecord, RecordWriter, RecorderOptions};

const PROBE: &str = "sigkill_probe_records_at_1khz_until_killed";
const PERIOD_NS: u64 = 1_000_000;

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn run_probe<R: CycleRecord>(path: &str, mut make: impl FnMut(u64, u64, u64) -> R) {
    let (mut rec, _handle) =
        RecordWriter::spawn::<R>(path, RecorderOptions::default(), meta(2, 5)).unwrap();
    let start = Instant::now();
    let start_ns = monotonic_ns();
    // Bounded so a stray run cannot go on forever; the parent kills it long before.
    for k in 0..60_000u64 {
        let slot = start + Duration::from_nanos(k * PERIOD_NS);
        if let Some(wait) = slot.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        rec.push(make(k, start_ns + k * PERIOD_NS, monotonic_ns()));
    }
}

#[test]
#[ignore = "helper process of the SIGKILL tests (needs HALC_RECORD_PROBE_PATH)"]
fn sigkill_probe_records_at_1khz_until_killed() {
    let Ok(path) = std::env::var("HALC_RECORD_PROBE_PATH") else {
        println!("helper of the SIGKILL tests: nothing to do without HALC_RECORD_PROBE_PATH");
        return;
    };
    let plant = std::env::var("HALC_RECORD_PROBE_ROLE").as_deref() == Ok("plant");
    let mut rng = rng(1);
    if plant {
        run_probe(&path, |k, _slot, now| {
            let mut r = plant_record(&mut rng, k, 2, 0);
            r.stamp_ns = now;
            r.wake_ns = now;
            r
        });
    } else {
        run_probe(&path, |k, slot, now| {
            let mut r = controller_record(&mut rng, k, 2, 5, 0);
            r.slot_start_ns = slot;
            r.wake_ns = now;
            r.publish_ns = now;
            r
        });
    }
}

/// Runs the probe for `run`, SIGKILLs it, and returns (kill time [ns], log path, tempdir).
fn kill_probe_after(role: &str, run: Duration) -> (u64, std::path::PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{role}.mcap"));
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            &support::test_name(module_path!(), PROBE),
            "--nocapture",
            "--test-threads=1",
        ])
        .env("HALC_RECORD_PROBE_PATH", &path)
        .env("HALC_RECORD_PROBE_ROLE", role)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(run);
    let kill_ns = monotonic_ns();
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "the probe must have been killed, not finished"
    );
    (kill_ns, path, dir)
}

fn check_recovered(role: &str, stamps_ns: &[(u64, u64)], kill_ns: u64, log: &LogReader) {
    let report = log.report();
    assert!(
        !report.complete,
        "a killed writer cannot have finalised the file"
    );
    assert!(!report.warnings.is_empty());
    assert!(report.gaps.is_empty(), "gaps {:?}", report.gaps);
    assert!(log.drops().is_none(), "no final metadata in a crashed file");
    assert!(
        log.config_toml().is_some(),
        "the run metadata survives a crash"
    );
    let (first_cycle, first_ns) = stamps_ns[0];
    let (last_cycle, last_ns) = *stamps_ns.last().unwrap();
    assert_eq!(first_cycle, 0);
    for (i, (c, _)) in stamps_ns.iter().enumerate() {
        assert_eq!(*c, i as u64, "cycles contiguous from 0");
    }
    let before_kill = (kill_ns - first_ns) / PERIOD_NS + 1;
    let recovered = last_cycle + 1;
    let lost_ms = (kill_ns.saturating_sub(last_ns)) as f64 / 1e6;
    println!(
        "{role}: {recovered} of ~{before_kill} cycles recovered after SIGKILL; the last {lost_ms:.1} ms lost; warnings: {:?}",
        report.warnings
    );
    assert!(
        recovered as f64 >= 0.9 * before_kill as f64,
        "recovered {recovered} of {before_kill}"
    );
    // Designed for ~100 ms (+ the 5 ms poll); loose for a loaded machine.
    assert!(lost_ms < 600.0, "lost the last {lost_ms} ms");
}

#[test]
fn a_sigkilled_controller_recorder_loses_at_most_the_last_chunk() {
    let _timing = support::timing_lock();
    let (kill_ns, path, _dir) = kill_probe_after("controller", Duration::from_secs(3));
    let log = LogReader::open(&path).unwrap();
    let cycles = log.controller_cycles().unwrap();
    let stamps: Vec<_> = cycles.iter().map(|c| (c.cycle, c.wake_ns)).collect();
    check_recovered("controller", &stamps, kill_ns, &log);
}

#[test]
fn a_sigkilled_plant_recorder_loses_at_most_the_last_chunk() {
    let _timing = support::timing_lock();
    let (kill_ns, path, _dir) = kill_probe_after("plant", Duration::from_secs(3));
    let log = LogReader::open(&path).unwrap();
    let cycles: &[PlantCycleRecord] = &log.plant_cycles().unwrap();
    let stamps: Vec<_> = cycles.iter().map(|c| (c.seq, c.stamp_ns)).collect();
    check_recovered("plant", &stamps, kill_ns, &log);
}
