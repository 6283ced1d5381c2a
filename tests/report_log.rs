//! `report::report_log` on controller logs written by `write_sim_log` through the real recorder:
//! the summary equals `run_sim`'s exactly (same code on the same doubles), the timing equals
//! `LoopStats` over the same timings, and crashed, summary-less, faulted and plant logs.

use std::sync::OnceLock;

use crate::log_support::*;
use halc::control::ControllerKind;
use halc::record::{
    cycle_flags, EventCode, EventRecord, LogLayout, LogReader, PlantCycleRecord, RecordWriter,
    RecorderOptions, RunMetadata, Severity,
};
use halc::rt::{LoopStats, RtObtained};
use halc_tools::report::{report_log, LogReport, RunReport};

struct Shared {
    path: std::path::PathBuf,
    log: SimLog,
}

/// One 12 s hybrid paper run, written once for the tests of this file.
fn shared() -> &'static Shared {
    static SHARED: OnceLock<Shared> = OnceLock::new();
    SHARED.get_or_init(|| {
        let dir = scratch_dir("report_log_shared");
        let (path, log) = sim_log(&paper(ControllerKind::Hybrid, 12.0), &dir, "run.mcap", true);
        Shared { path, log }
    })
}

fn controller(report: LogReport) -> halc_tools::report::ControllerLogReport {
    match report {
        LogReport::Controller(r) => r,
        LogReport::Plant(_) => panic!("a controller log reads as a plant log"),
    }
}

#[test]
fn report_json_of_a_sim_log_equals_the_run_report_of_the_run_that_wrote_it() {
    let s = shared();
    assert_eq!(s.log.outcome.cycles, 12_000);
    let report = report_log(&s.path).unwrap();
    let json = report.to_json().unwrap();
    let r = controller(report);
    assert!(r.complete);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    // Bit-identical to the sim's summary; only the plant's truth, which a controller log
    // cannot know, is left out.
    let mut sim_summary = s.log.outcome.summary.clone();
    assert!(!sim_summary.theta_true.is_empty());
    sim_summary.theta_true.clear();
    assert_eq!(r.report.summary, sim_summary, "bit-identical summary");
    assert_eq!(r.report, s.log.report);
    assert_eq!(json, serde_json::to_string(&s.log.report).unwrap());
    let back: RunReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back, s.log.report);
}

#[test]
fn the_recomputed_timing_equals_loop_stats_over_the_same_timings() {
    let s = shared();
    let r = controller(report_log(&s.path).unwrap());
    let rt: RtObtained = serde_json::from_str(
        &serde_json::to_string(&r.report.timing.as_ref().unwrap().rt).unwrap(),
    )
    .unwrap();
    let expected = LoopStats::from_timings(1_000_000, &s.log.timings).summary(rt);
    let timing = r.report.timing.unwrap();
    assert_eq!(timing, expected);
    assert_eq!(timing.cycles, 12_000);
    assert!(
        timing.deadline_misses > 0,
        "the synthetic timing misses a few deadlines"
    );
    assert_eq!(
        rt,
        RtObtained::current(),
        "rt comes from the log's metadata"
    );
}

#[test]
fn a_log_without_a_final_summary_recomputes_the_periods_and_warns_about_theta_hat() {
    let dir = scratch_dir("report_no_summary");
    let (path, log) = sim_log(&paper(ControllerKind::Hybrid, 6.0), &dir, "run.mcap", false);
    let r = controller(report_log(&path).unwrap());
    let sim = &log.outcome.summary;
    assert_eq!(r.report.summary.joints, sim.joints);
    assert_eq!(r.report.summary.cycles, sim.cycles);
    assert_eq!(r.report.summary.fault, None);
    let reader = LogReader::open(&path).unwrap();
    let cycles = reader.controller_cycles().unwrap();
    let last = cycles.last().unwrap();
    assert_eq!(r.report.summary.theta_hat, last.theta_hat[..5].to_vec());
    assert!(
        r.warnings.iter().any(|w| w.contains("theta_hat")),
        "{:?}",
        r.warnings
    );
    assert!(r.warnings.iter().any(|w| w.contains("no final summary")));
}

#[test]
fn a_crashed_log_gives_the_report_of_what_was_recorded_with_a_warning() {
    let s = shared();
    let dir = scratch_dir("report_crashed");
    let cut = dir.join("crashed.mcap");
    truncated_copy(&s.path, &cut, 0.6);
    let r = controller(report_log(&cut).unwrap());
    assert!(!r.complete);
    assert!(
        r.warnings.iter().any(|w| w.contains("not finalised")),
        "{:?}",
        r.warnings
    );
    let cycles = r.report.summary.cycles;
    assert!(
        cycles > 1000 && cycles < 12_000,
        "{cycles} cycles recovered"
    );
    // Windows that were recorded completely are identical to the full run's.
    let full = &s.log.outcome.summary.joints[0].periods;
    let got = &r.report.summary.joints[0].periods;
    assert_eq!(got[0], full[0]);
    assert_eq!(r.report.timing.unwrap().cycles, cycles);
}

fn tight_pd() -> halc::experiment::Experiment {
    paper_edited(|text| {
        let text = text.replace("kind = \"hybrid\"", "kind = \"pd\"");
        let text = text.replace("duration_s = 120.0", "duration_s = 6.0");
        text.replace(
            "error_limit_rad = [1.5, 1.5]",
            "error_limit_rad = [0.05, 1.5]",
        )
    })
}

#[test]
fn a_faulted_run_reports_the_fault_from_the_final_summary_or_from_its_event() {
    let experiment = tight_pd();
    assert_eq!(experiment.config.controller.error_limit_rad, [0.05, 1.5]);
    let dir = scratch_dir("report_fault");
    let (path, log) = sim_log(&experiment, &dir, "with-summary.mcap", true);
    let fault = log
        .outcome
        .summary
        .fault
        .clone()
        .expect("the pd run faults");
    assert_eq!(fault.kind, "tracking_error");
    let r = controller(report_log(&path).unwrap());
    assert_eq!(r.report, log.report);

    let (path, _) = sim_log(&experiment, &dir, "events-only.mcap", false);
    let reader = LogReader::open(&path).unwrap();
    assert_eq!(reader.events().len(), 1);
    assert_eq!(reader.events()[0].code(), Some(EventCode::ControlFault));
    let r = controller(report_log(&path).unwrap());
    let from_event = r.report.summary.fault.expect("the fault event is read");
    assert_eq!((&from_event.kind, from_event.t_s), (&fault.kind, fault.t_s));
    // The event keeps the first EVENT_TEXT_CAPACITY bytes of `<kind>: <message>`.
    assert!(
        fault.message.starts_with(&from_event.message),
        "{} / {}",
        from_event.message,
        fault.message
    );
    assert!(from_event.message.starts_with("control fault at cycle "));
    assert_eq!(r.report.summary.joints, log.outcome.summary.joints);
}

#[test]
fn a_plant_log_reports_steps_commands_misses_and_watchdog_trips() {
    let dir = scratch_dir("report_plant");
    let path = dir.join("plant.mcap");
    let config = halc::config::Config::paper_default();
    let meta = RunMetadata::new(
        config.to_toml_string().unwrap(),
        LogLayout {
            dof: 2,
            n_params: 0,
        },
    );
    let (mut rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(&path, RecorderOptions::default(), meta).unwrap();
    for seq in 0..2_000u64 {
        let mut s = PlantCycleRecord::zeroed(2);
        s.seq = seq;
        s.stamp_ns = 1_000_000_000 + seq * 1_000_000;
        s.wake_ns = s.stamp_ns;
        // Commands from step 10; none in 1000..1030: the watchdog trips at 1020 until a reset at 1500.
        s.fresh_command = seq >= 10 && !(1000..1030).contains(&seq);
        if (1020..1500).contains(&seq) {
            s.status = halc::contract::StatusWord::WATCHDOG_TRIPPED;
        }
        s.command_seq = seq;
        assert!(rec.push_waiting(s));
        if seq == 1020 {
            assert!(rec.push_event(EventRecord::new(
                s.stamp_ns,
                seq,
                EventCode::WatchdogTrip,
                Severity::Fault,
                "watchdog_trip: no command for 20 ms"
            )));
        }
    }
    handle.finish(None).unwrap();
    let report = report_log(&path).unwrap();
    let json: serde_json::Value = serde_json::from_str(&report.to_json().unwrap()).unwrap();
    let LogReport::Plant(p) = report else {
        panic!("a plant log reads as a controller log")
    };
    let f = &p.figures;
    assert_eq!(
        (f.steps, f.seq_range, f.missing_steps),
        (2_000, [0, 1_999], 0)
    );
    assert_eq!((f.commands, f.missed_commands), (1_960, 30));
    assert_eq!(
        (f.watchdog_trips, f.fault_steps, f.fault_events),
        (1, 480, 1)
    );
    assert_eq!(f.clock_mode, "lockstep");
    assert!((f.duration_s - 1.999).abs() < 1e-9);
    assert_eq!(json["watchdog_trips"], 1);
    assert_eq!(json["role"], "plant");
    let text = format!("{}", LogReport::Plant(p));
    assert!(text.contains("watchdog trips: 1"), "{text}");
}

#[test]
fn the_text_report_lists_every_period_and_the_timing() {
    let s = shared();
    let text = report_log(&s.path).unwrap().to_string();
    assert!(
        text.starts_with("controller hybrid: 12000 cycles"),
        "{text}"
    );
    assert!(text.contains("8.000-12.000"), "{text}");
    assert!(text.contains("9.000-12.000"), "{text}");
    assert!(text.contains("timing: 1000 Hz, 12000 cycles"), "{text}");
    assert!(text.contains("lateness [us]"), "{text}");
}

#[test]
fn cycles_flagged_fault_or_approach_stay_out_of_the_summary_but_count_in_the_timing() {
    let mut r = halc::record::ControllerCycleRecord::zeroed(2, 5);
    assert!(halc_tools::report::counts_in_summary(&r));
    r.flags = cycle_flags::FAULT;
    assert!(!halc_tools::report::counts_in_summary(&r));
    r.flags = cycle_flags::APPROACH | cycle_flags::STALE | cycle_flags::DEADLINE_MISS;
    assert!(!halc_tools::report::counts_in_summary(&r));
    let t = r.timing();
    assert!(t.stale && !t.deadline_met);
}

#[test]
fn reports_on_randomly_damaged_logs_never_panic() {
    use rand::{Rng, SeedableRng};
    let dir = scratch_dir("report_fuzz");
    let (path, _) = sim_log(&paper(ControllerKind::Hybrid, 1.0), &dir, "run.mcap", true);
    let good = std::fs::read(&path).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut ok, mut refused) = (0, 0);
    for i in 0..150 {
        let mut bytes = good.clone();
        match i % 3 {
            0 => bytes.truncate(rng.gen_range(0..good.len())),
            1 => {
                for _ in 0..rng.gen_range(1..8) {
                    let at = rng.gen_range(0..bytes.len());
                    bytes[at] ^= 1 << rng.gen_range(0..8);
                }
            }
            _ => {
                let at = rng.gen_range(0..bytes.len());
                let len = rng.gen_range(1..256).min(bytes.len() - at);
                rng.fill(&mut bytes[at..at + len]);
            }
        }
        let file = dir.join("damaged.mcap");
        std::fs::write(&file, &bytes).unwrap();
        match report_log(&file) {
            Ok(r) => {
                ok += 1;
                assert!(r.to_json().is_ok());
            }
            Err(e) => {
                refused += 1;
                assert!(e.to_string().contains("damaged.mcap"), "{e}");
            }
        }
    }
    assert_eq!(ok + refused, 150);
    assert!(ok > 0 && refused > 0, "{ok} read, {refused} refused");
}

#[test]
fn synthetic_timing_is_plausible_and_misses_some_deadlines() {
    let timings: Vec<_> = (0..20_000)
        .map(|k| synthetic_timing(k, 0, 1_000_000, 500_000))
        .collect();
    assert!(timings.iter().all(|t| t.lateness_ns < 1_000_000
        && t.publish_ns == t.slot_start_ns + t.lateness_ns + t.compute_ns));
    let misses = timings.iter().filter(|t| !t.deadline_met).count();
    assert!((1..100).contains(&misses), "{misses} misses");
    let st = LoopStats::from_timings(1_000_000, &timings);
    assert!(st.lateness_us().p50 > 20.0 && st.lateness_us().p50 < 50.0);
}

/// Runs `halc <args>` to its end (at most `timeout`) and returns its exit code and its own peak
/// resident size [kB] (`ru_maxrss` of `wait4` on that child alone, not the children of the
/// whole test process).
fn exit_and_peak_rss_kb(args: &[&std::ffi::OsStr], timeout: std::time::Duration) -> (i32, i64) {
    use std::process::{Command, Stdio};
    // Reaped by the `wait4` below (which also gives its rusage), not by `Child::wait`.
    #[allow(clippy::zombie_processes)]
    let child = Command::new(crate::support::halc_path())
        .args(args)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn halc");
    let pid = child.id() as libc::pid_t;
    let start = std::time::Instant::now();
    let mut status = 0;
    // SAFETY: rusage is plain data; wait4 fills it and the status for this pid only.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: valid pointers; WNOHANG polls.
        let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        assert!(r >= 0, "wait4: {}", std::io::Error::last_os_error());
        if r == pid {
            break;
        }
        if start.elapsed() > timeout {
            // SAFETY: the child is ours and not reaped yet.
            unsafe { libc::kill(pid, libc::SIGKILL) };
            panic!("halc {args:?} did not finish within {timeout:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(libc::WIFEXITED(status), "halc {args:?} died: {status}");
    (libc::WEXITSTATUS(status), usage.ru_maxrss)
}

#[test]
fn report_and_replay_memory_stays_bounded_whatever_the_log_length() {
    let dir = scratch_dir("report_log_bounded_memory");
    let (short, _) = sim_log(
        &paper(ControllerKind::Hybrid, 30.0),
        &dir,
        "short.mcap",
        true,
    );
    let (long, _) = sim_log(
        &paper(ControllerKind::Hybrid, 120.0),
        &dir,
        "long.mcap",
        true,
    );
    let sizes = [&short, &long].map(|p| std::fs::metadata(p).unwrap().len());
    assert!(
        sizes[1] > 3 * sizes[0],
        "the long log is ~4x the short one: {sizes:?}"
    );
    let timeout = std::time::Duration::from_secs(300);
    for sub in ["report", "replay"] {
        let [(short_exit, short_kb), (long_exit, long_kb)] = [&short, &long]
            .map(|log| exit_and_peak_rss_kb(&[sub.as_ref(), log.as_os_str()], timeout));
        // Replay reads every cycle of these sim logs and names a difference in the last one's
        // loop flags (the sim log marks it LAST, which the replayed cycle cannot know): exit 1.
        let expected = if sub == "replay" { 1 } else { 0 };
        assert_eq!((short_exit, long_exit), (expected, expected), "{sub}");
        // Reading everything into memory grows with the log (4x the cycles: 4x the records);
        // streaming leaves the peak where the short log put it, up to allocator noise.
        assert!(
            (long_kb as f64) < 1.5 * short_kb as f64 + 8.0 * 1024.0,
            "{sub}: peak RSS {short_kb} kB for {} B, {long_kb} kB for {} B",
            sizes[0],
            sizes[1]
        );
    }
}
