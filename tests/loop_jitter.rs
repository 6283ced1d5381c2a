//! Loop-jitter integration tests: `halc launch` (controller + plant-sim, two processes over
//! iceoryx2) in real time at 1 kHz with both plant clocks, at 500 Hz and 2 kHz, and with
//! recording on and off. Each run is checked from its `--json` summary and from both MCAP logs:
//!
//! - every slot is either run or counted as skipped: in the controller log the cycle numbers
//!   increase by exactly `1 + skipped_before`, cycles run + skipped equal the slot span
//!   `(last slot_start - first slot_start) / period + 1` (+-1), and every slot start lies exactly
//!   on the `t0 + k * period` grid;
//! - every cycle is in the log exactly once (no duplicates, no incomplete cycles, as many as the
//!   writer wrote and the summary counted);
//! - the summary's `"timing"` is recomputed from the log's per-cycle timings with the loop's own
//!   statistics code ([`LoopStats::from_timings`]): counts and percentiles must be identical;
//! - stale cycles: the summary's count equals the log's `STALE` flags, and a stale cycle is one
//!   whose state is the previous cycle's (no fresh state), a fresh one a newer state;
//! - plant side: every command the controller published was applied by the plant, overwritten by
//!   a newer one before the plant's next period, or published after the plant's last period; no
//!   plant period misses a command that had been published before it started; the plant's
//!   `missed_periods` equals its log's periods without a fresh command; every state the
//!   controller used is in the plant log with the same stamp;
//! - median lateness under 250 us and no stall (skipped slots + lateness) above 500 ms.
//!
//! Tails (p99, p99.9, max) are printed, never asserted: on this 2-core VM the hypervisor takes a
//! CPU for 1-30 ms now and then, and other builds run alongside. For the same reason the runs use
//! a larger miss tolerance than the product default (`loop.max_consecutive_misses`, the plant
//! watchdog and the state timeout at 400 ms), so that a long host stall is counted and checked
//! against the 500 ms bound instead of ending the run. The runs are serialised (one at a time,
//! through [`timing_lock`]) so that they do not compete with each other, nor with the other
//! timing-sensitive tests, for the two cores.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::support::*;
use halc::config::{Config, PlantClock};
use halc::record::{cycle_flags, ControllerCycleRecord, LogReader, PlantCycleRecord, Role};
use halc::rt::{CycleTiming, LoopStats, TimingSummary};

/// Miss tolerance of the test runs [ms] (see the module docs).
const TOLERANCE_MS: u64 = 400;

/// The stall bound [ns].
const MAX_STALL_NS: u64 = 500_000_000;

/// The median lateness bound [us].
const MAX_MEDIAN_LATENESS_US: f64 = 250.0;

/// A finished `halc launch` run.
struct Run {
    label: String,
    _dir: tempfile::TempDir,
    json: serde_json::Value,
    timing: TimingSummary,
    period_ns: u64,
    /// Publish budget inside the period [ns].
    deadline_ns: u64,
    /// Tracking cycles the config asks for (`duration * rate`).
    cycles_asked: u64,
    wall: Duration,
    controller_log: Option<PathBuf>,
    plant_log: Option<PathBuf>,
}

/// Runs `halc launch --json` for `duration_s` of trajectory time at `rate_hz` with the plant on
/// `clock`, recording or not.
fn launch(label: &str, rate_hz: f64, clock: PlantClock, duration_s: f64, record: bool) -> Run {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_path_buf();
    let robot = unique_robot("jitter");
    let period_ns = (1e9 / rate_hz).round() as u64;
    let deadline_ns = period_ns / 2_000 * 1_000;
    let slots = |ms: u64| (ms * 1_000_000).div_ceil(period_ns);
    let config_path = write_config(&dir, "cfg", &robot, |c: &mut Config| {
        c.run.duration_s = duration_s;
        c.control_loop.rate_hz = rate_hz;
        c.control_loop.period_ns = period_ns;
        // Half the period as publish budget, as the default config has at 1 kHz.
        c.control_loop.deadline_us = deadline_ns / 1_000;
        c.control_loop.max_consecutive_misses = slots(TOLERANCE_MS) as u32;
        c.control_loop.state_timeout_cycles = slots(TOLERANCE_MS) as u32;
        c.plant.watchdog_ms = TOLERANCE_MS;
        c.plant.clock = clock;
        if rate_hz < 1000.0 {
            // The paper's gains (K = 3, K_l = 2.9) are unstable when discretised at 2 ms on this
            // light arm (`halc sim` diverges too); these keep K - K_l / (2 beta) > 0.
            c.controller.k = vec![1.0, 1.0];
            c.controller.k_l = vec![0.9, 0.9];
        }
    });
    let mut cmd = halc();
    cmd.args(["launch", "--json", "--log-name", "run", "--config"])
        .arg(&config_path)
        .arg("--out-dir")
        .arg(&dir);
    if !record {
        cmd.arg("--no-record");
    }
    let start = Instant::now();
    let out = output_within(cmd, Duration::from_secs(60 + 4 * duration_s as u64));
    let wall = start.elapsed();
    assert_exit(&out, 0);
    let json = json_stdout(&out);
    let timing: TimingSummary = serde_json::from_value(json["timing"].clone())
        .unwrap_or_else(|e| panic!("[{label}] timing does not parse ({e}): {}", json["timing"]));
    assert_eq!(
        json["stop"]["kind"], "completed",
        "[{label}] {}",
        json["stop"]
    );
    assert_eq!(
        json["record_drops"], 0,
        "[{label}] the recorder dropped records"
    );
    assert_eq!(json["plant_exit_code"], 0, "[{label}]");
    let file = |key: &str| json["files"][key].as_str().map(PathBuf::from);
    let (controller_log, plant_log) = (file("controller_log"), file("plant_log"));
    assert_eq!(
        controller_log.is_some(),
        record,
        "[{label}] {}",
        json["files"]
    );
    assert_eq!(plant_log.is_some(), record, "[{label}] {}", json["files"]);
    Run {
        label: label.to_owned(),
        _dir: tmp,
        json,
        timing,
        period_ns,
        deadline_ns,
        cycles_asked: (duration_s * rate_hz).round() as u64,
        wall,
        controller_log,
        plant_log,
    }
}

/// The identities that hold from the summary alone (recording on or off).
///
/// The run ends at the first fresh cycle at or after slot `N - 1` (`N` = cycles asked; the paper
/// experiment starts at `q_d(0)`, so there is no approach phase). Every slot from `N - 1` up to
/// that last one is stale or skipped, so `N <= run + skipped <= N + stale + skipped`; with no
/// stale and no skipped slot the run is exactly `N` cycles.
fn check_summary(run: &Run) {
    let t = &run.timing;
    let label = &run.label;
    assert_eq!(t.rate_hz, 1e9 / run.period_ns as f64, "[{label}]");
    let slots = t.cycles + t.skipped;
    assert!(
        slots >= run.cycles_asked,
        "[{label}] {slots} slots < {}",
        run.cycles_asked
    );
    assert!(
        slots <= run.cycles_asked + t.stale + t.skipped,
        "[{label}] {} run + {} skipped is more than {} asked + {} stale + {} skipped",
        t.cycles,
        t.skipped,
        run.cycles_asked,
        t.stale,
        t.skipped
    );
    if t.stale == 0 && t.skipped == 0 {
        assert_eq!(t.cycles, run.cycles_asked, "[{label}]");
    }
    assert!(
        t.deadline_misses <= t.cycles && t.stale <= t.cycles,
        "[{label}] {t:?}"
    );
    // The slots took at least their time on the wall clock.
    let slots_ns = (slots - 1) * run.period_ns;
    assert!(
        run.wall.as_nanos() as u64 >= slots_ns,
        "[{label}] {slots} slots of {} ns in {:?}",
        run.period_ns,
        run.wall
    );
    let p = &t.lateness_us;
    assert!(
        p.p50 <= p.p99 && p.p99 <= p.p999 && p.p999 <= p.max,
        "[{label}] {p:?}"
    );
    assert!(
        p.max < run.period_ns as f64 / 1e3,
        "[{label}] a cycle later than a whole period must have been skipped: {p:?}"
    );
    assert!(
        p.p50 < MAX_MEDIAN_LATENESS_US,
        "[{label}] median lateness {} us",
        p.p50
    );
}

/// The loop timing of a controller log record, as the loop measured it (a real clock never
/// wakes early, so the recorded lateness is never negative).
fn timing_of(r: &ControllerCycleRecord) -> CycleTiming {
    assert!(r.lateness_ns >= 0, "cycle {} woke early", r.cycle);
    r.timing()
}

/// What the controller log says, for the plant-side checks.
struct ControllerFacts {
    records: Vec<ControllerCycleRecord>,
    stats: LoopStats,
}

/// Checks the controller log against itself and the summary; returns its records.
fn check_controller_log(run: &Run) -> ControllerFacts {
    let label = &run.label;
    let path = run.controller_log.as_ref().unwrap();
    let log = LogReader::open(path).unwrap();
    assert_eq!(log.role(), Role::Controller);
    let report = log.report();
    assert!(report.complete, "[{label}] {:?}", report.warnings);
    assert_eq!(report.incomplete_cycles, 0, "[{label}]");
    assert_eq!(log.drops().unwrap().total(), 0, "[{label}]");
    let records = log.controller_cycles().unwrap().to_vec();
    // Skipped slots are not gaps: every cycle number is either recorded or counted as skipped
    // in the record after it, and the reader reports no loss at all.
    let mut expected = records
        .first()
        .map_or(0, |r| r.cycle - u64::from(r.skipped_before));
    for r in &records {
        assert_eq!(
            r.cycle,
            expected + u64::from(r.skipped_before),
            "[{label}] cycle numbers vs skipped slots"
        );
        expected = r.cycle + 1;
    }
    assert!(report.gaps.is_empty(), "[{label}] gaps {:?}", report.gaps);
    let other_warnings: Vec<&String> = report.warnings.iter().collect();
    assert!(other_warnings.is_empty(), "[{label}] {other_warnings:?}");
    let t = &run.timing;
    assert_eq!(
        records.len() as u64,
        t.cycles,
        "[{label}] log cycles vs summary"
    );
    assert_eq!(
        log.final_info().unwrap().cycles_written,
        t.cycles,
        "[{label}] cycles written"
    );

    // Every slot run or skipped; the grid is exact.
    let first = records.first().unwrap();
    let last = records.last().unwrap();
    let t0 = first.slot_start_ns - first.cycle * run.period_ns;
    let mut next_k = 0; // slot 0 is the first slot of the grid
    for r in &records {
        assert_eq!(
            r.cycle,
            next_k + u64::from(r.skipped_before),
            "[{label}] cycle numbers jump without counted skips at {r:?}"
        );
        assert_eq!(
            r.slot_start_ns,
            t0 + r.cycle * run.period_ns,
            "[{label}] cycle {} is off the grid",
            r.cycle
        );
        assert!(
            r.wake_ns >= r.slot_start_ns && r.publish_ns >= r.wake_ns,
            "[{label}] {r:?}"
        );
        assert_eq!(r.skipped_before > 0, r.flags & cycle_flags::SKIPPED != 0);
        next_k = r.cycle + 1;
    }
    assert_eq!(
        first.cycle,
        u64::from(first.skipped_before),
        "[{label}] slot 0"
    );
    let span_slots = (last.slot_start_ns - first.slot_start_ns) / run.period_ns + 1;
    let skipped_in_span = t.skipped - u64::from(first.skipped_before);
    assert!(
        (t.cycles + skipped_in_span).abs_diff(span_slots) <= 1,
        "[{label}] {} run + {skipped_in_span} skipped vs {span_slots} slots in the log's span",
        t.cycles
    );
    assert_eq!(last.cycle + 1, t.cycles + t.skipped, "[{label}]");

    // The summary, recomputed from the log with the loop's own code.
    let timings: Vec<CycleTiming> = records.iter().map(timing_of).collect();
    let stats = LoopStats::from_timings(run.period_ns, &timings);
    let recomputed = stats.summary(t.rt);
    assert_eq!(&recomputed, t, "[{label}] summary vs the log's timings");
    let flagged = |bit| records.iter().filter(|r| r.flags & bit != 0).count() as u64;
    assert_eq!(
        flagged(cycle_flags::DEADLINE_MISS),
        t.deadline_misses,
        "[{label}]"
    );
    assert_eq!(flagged(cycle_flags::STALE), t.stale, "[{label}]");
    for r in &records {
        let compute = r.publish_ns - r.wake_ns;
        assert_eq!(
            r.compute_ns, compute,
            "[{label}] compute of cycle {}",
            r.cycle
        );
        assert_eq!(
            r.lateness_ns as u64,
            r.wake_ns - r.slot_start_ns,
            "[{label}]"
        );
        assert_eq!(
            r.flags & cycle_flags::DEADLINE_MISS != 0,
            r.publish_ns > r.slot_start_ns + run.deadline_ns,
            "[{label}] deadline flag of cycle {}",
            r.cycle
        );
    }

    // Stale means no fresh state: the previous cycle's state again; fresh means a newer one.
    for w in records.windows(2) {
        let (prev, r) = (&w[0], &w[1]);
        if r.flags & cycle_flags::STALE != 0 {
            assert_eq!(
                r.state_seq, prev.state_seq,
                "[{label}] stale cycle {}",
                r.cycle
            );
        } else {
            assert!(
                r.state_seq > prev.state_seq,
                "[{label}] fresh cycle {}",
                r.cycle
            );
        }
    }
    // One command per fresh cycle, numbered 1, 2, 3, ...
    let mut seq = 0;
    for r in records.iter().filter(|r| r.flags & cycle_flags::STALE == 0) {
        seq += 1;
        assert_eq!(r.command_seq, seq, "[{label}] command of cycle {}", r.cycle);
        assert_eq!(r.answers_seq, r.state_seq, "[{label}]");
    }
    ControllerFacts { records, stats }
}

/// Checks the plant log against the controller's: commands published vs applied, missed
/// periods, the states used. Returns (plant periods, periods without a fresh command).
fn check_plant_log(run: &Run, clock: PlantClock, facts: &ControllerFacts) -> (u64, u64) {
    let label = &run.label;
    let log = LogReader::open(run.plant_log.as_ref().unwrap()).unwrap();
    assert_eq!(log.role(), Role::Plant);
    let report = log.report();
    assert!(report.complete, "[{label}] {:?}", report.warnings);
    assert!(
        report.warnings.is_empty(),
        "[{label}] {:?}",
        report.warnings
    );
    assert_eq!(log.drops().unwrap().total(), 0, "[{label}]");
    let plant: &[PlantCycleRecord] = &log.plant_cycles().unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(log.summary_json().expect("plant summary")).unwrap();
    assert_eq!(summary["dropped_cycles"], 0, "[{label}]");
    assert_eq!(summary["watchdog_trips"], 0, "[{label}]");
    assert_eq!(summary["rejected_commands"], 0, "[{label}]");
    assert_eq!(
        plant.len() as u64,
        summary["periods"].as_u64().unwrap() + 1,
        "[{label}] one plant record per period, plus the final STOPPING state"
    );
    for w in plant.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "[{label}] plant seq gap");
    }
    let (stopping, plant) = plant.split_last().expect("plant records");
    assert!(
        stopping
            .status
            .contains(halc::contract::StatusWord::STOPPING),
        "[{label}] the last plant record is the STOPPING state"
    );

    // The controller's published commands, in order: (seq, stamp before send, publish after).
    let published: Vec<(u64, u64, u64)> = facts
        .records
        .iter()
        .filter(|r| r.flags & cycle_flags::STALE == 0)
        .map(|r| (r.command_seq, r.command_stamp_ns, r.publish_ns))
        .collect();
    let c_published = published.len() as u64;
    // The final torque-off has the next number and may reach the plant before it stops.
    let torque_off_seq = c_published + 1;

    let with_command: Vec<&PlantCycleRecord> =
        plant.iter().filter(|p| p.command_seq != 0).collect();
    let fresh = plant.iter().filter(|p| p.fresh_command).count() as u64;
    let missed = with_command.iter().filter(|p| !p.fresh_command).count() as u64;
    assert_eq!(
        missed,
        summary["missed_periods"].as_u64().unwrap(),
        "[{label}] plant periods without a fresh command"
    );
    assert_eq!(
        fresh,
        summary["commands"].as_u64().unwrap(),
        "[{label}] commands the plant received"
    );

    // Applied commands: strictly increasing, each one published (or the torque-off), and sent
    // before the plant's next period started.
    let mut applied = Vec::new();
    let mut prev_seq = 0;
    for (i, p) in plant.iter().enumerate() {
        if p.fresh_command {
            assert!(
                p.command_seq > prev_seq,
                "[{label}] plant applied {p:?} after {prev_seq}"
            );
            applied.push(p.command_seq);
            if p.command_seq != torque_off_seq {
                let (_, stamp, _) = published
                    .get(p.command_seq as usize - 1)
                    .unwrap_or_else(|| panic!("[{label}] plant applied unknown command {p:?}"));
                if let Some(next) = plant.get(i + 1) {
                    assert!(
                        *stamp < next.wake_ns,
                        "[{label}] command {} applied before it was sent",
                        p.command_seq
                    );
                }
            }
        } else {
            assert_eq!(
                p.command_seq, prev_seq,
                "[{label}] a held command changed: {p:?}"
            );
        }
        prev_seq = p.command_seq;
    }
    // No command lost: a period that started after command c was fully published has c or a
    // newer one.
    let mut newest = 0usize; // published[..newest] were sent before the current period
    for p in plant {
        while newest < published.len() && published[newest].2 < p.wake_ns {
            newest += 1;
        }
        if newest > 0 {
            let due = published[newest - 1].0;
            assert!(
                p.command_seq >= due,
                "[{label}] plant period {} started after command {due} was sent but has {}",
                p.seq,
                p.command_seq
            );
        }
    }
    // Every published command: applied, overwritten by a newer one before the plant's next
    // period, or published after the plant's last period started.
    let last_wake = plant.last().unwrap().wake_ns;
    let (mut n_applied, mut overwritten, mut after_end) = (0u64, 0u64, 0u64);
    for &(seq, stamp, _) in &published {
        if applied.binary_search(&seq).is_ok() {
            n_applied += 1;
        } else if stamp >= last_wake {
            after_end += 1;
        } else {
            // The first period starting after the send holds a newer command (checked above).
            overwritten += 1;
        }
    }
    assert_eq!(
        n_applied + overwritten + after_end,
        c_published,
        "[{label}]"
    );
    let applied_published = applied.iter().filter(|&&s| s != torque_off_seq).count() as u64;
    assert_eq!(n_applied, applied_published, "[{label}]");
    if clock == PlantClock::Lockstep {
        // Lockstep: one period per command, every command answered in order.
        assert_eq!(overwritten, 0, "[{label}] lockstep never overwrites");
        assert_eq!(missed, 0, "[{label}] lockstep never misses");
        assert!(
            c_published - n_applied <= 1,
            "[{label}] {c_published} published, {n_applied} applied"
        );
    }

    // Every state the controller used is the plant's, with the same stamp.
    for r in facts
        .records
        .iter()
        .filter(|r| r.flags & cycle_flags::STALE == 0)
    {
        if r.state_seq == 0 {
            continue; // state 0 is announced before any command and has no plant record
        }
        let p = &plant[plant.partition_point(|p| p.seq < r.state_seq)];
        assert_eq!(
            p.seq, r.state_seq,
            "[{label}] state {} missing",
            r.state_seq
        );
        assert_eq!(
            p.stamp_ns, r.state_stamp_ns,
            "[{label}] stamp of state {}",
            r.state_seq
        );
        assert_eq!(p.q[0].to_bits(), r.q[0].to_bits(), "[{label}]");
    }
    // The controller's phase against the plant's slot grid (informational).
    let phase_us = if clock == PlantClock::Realtime {
        let plant_slot = plant[0].wake_ns - plant[0].lateness_ns as u64;
        let controller_slot = facts.records[0].slot_start_ns;
        let offset = (controller_slot + run.period_ns - plant_slot % run.period_ns) % run.period_ns;
        format!("{:.1} us", offset as f64 / 1e3)
    } else {
        "n/a (lockstep)".to_owned()
    };
    println!(
        "[{label}] controller slots start {phase_us} after the plant's; plant: {} periods, \
         {fresh} with a fresh command, {missed} without; \
         controller published {c_published}: {n_applied} applied, {overwritten} overwritten, \
         {after_end} after the plant's last period; plant timing {}",
        plant.len(),
        summary["timing"]
    );
    (plant.len() as u64, missed)
}

/// Prints the run's figures, or with `stats` the stall figures recomputed from its log.
fn print_tails(run: &Run, stats: Option<&LoopStats>) {
    if let Some(st) = stats {
        println!(
            "[{}] max stall {:.1} us, longest run of misses {}",
            run.label,
            st.max_stall_ns() as f64 / 1e3,
            st.max_consecutive_misses()
        );
        return;
    }
    let t = &run.timing;
    println!(
        "[{}] {} cycles, {} skipped, {} deadline misses, {} stale in {:.2} s wall | lateness us \
         p50 {} p99 {} p99.9 {} max {} | compute us p50 {} p99 {} p99.9 {} max {} | rt {:?}",
        run.label,
        t.cycles,
        t.skipped,
        t.deadline_misses,
        t.stale,
        run.wall.as_secs_f64(),
        t.lateness_us.p50,
        t.lateness_us.p99,
        t.lateness_us.p999,
        t.lateness_us.max,
        t.compute_us.p50,
        t.compute_us.p99,
        t.compute_us.p999,
        t.compute_us.max,
        t.rt
    );
}

/// A recorded run, checked from the summary and both logs.
fn recorded_run(label: &str, rate_hz: f64, clock: PlantClock, duration_s: f64) {
    // One run at a time (nor beside another timing-sensitive test): two real-time process pairs
    // would compete for the two cores.
    let _timing = timing_lock();
    let run = launch(label, rate_hz, clock, duration_s, true);
    print_tails(&run, None);
    check_summary(&run);
    let facts = check_controller_log(&run);
    print_tails(&run, Some(&facts.stats));
    assert!(
        facts.stats.max_stall_ns() < MAX_STALL_NS,
        "[{label}] a stall of {} us",
        facts.stats.max_stall_ns() / 1_000
    );
    check_plant_log(&run, clock, &facts);
}

#[test]
fn at_1khz_with_the_lockstep_plant_every_slot_is_accounted_for_and_the_logs_agree_with_the_summary()
{
    recorded_run("1kHz lockstep", 1000.0, PlantClock::Lockstep, 4.0);
}

#[test]
fn at_1khz_with_the_realtime_plant_every_slot_is_accounted_for_and_the_logs_agree_with_the_summary()
{
    recorded_run("1kHz realtime", 1000.0, PlantClock::Realtime, 5.0);
}

#[test]
fn at_500hz_with_the_realtime_plant_the_accounting_holds_at_the_slower_rate() {
    recorded_run("500Hz realtime", 500.0, PlantClock::Realtime, 3.0);
}

#[test]
fn at_2khz_with_the_lockstep_plant_the_accounting_holds_at_the_faster_rate() {
    recorded_run("2kHz lockstep", 2000.0, PlantClock::Lockstep, 3.0);
}

#[test]
fn with_recording_on_and_off_the_same_accounting_identities_hold() {
    // One run at a time (nor beside another timing-sensitive test): two real-time process pairs
    // would compete for the two cores.
    let _timing = timing_lock();
    let on = launch(
        "1kHz realtime rec on",
        1000.0,
        PlantClock::Realtime,
        3.0,
        true,
    );
    let off = launch(
        "1kHz realtime rec off",
        1000.0,
        PlantClock::Realtime,
        3.0,
        false,
    );
    for run in [&on, &off] {
        print_tails(run, None);
        check_summary(run);
    }
    assert!(on.controller_log.as_ref().unwrap().is_file());
    assert!(off.json["log_path"].is_null(), "{}", off.json["log_path"]);
    assert_eq!(off.json["files"]["plant_log"], serde_json::Value::Null);
    // The recorded run's log confirms the same identities cycle by cycle.
    let facts = check_controller_log(&on);
    assert!(facts.stats.max_stall_ns() < MAX_STALL_NS);
    check_plant_log(&on, PlantClock::Realtime, &facts);
    // Both runs asked for the same slots and ran them all (run or skipped).
    assert_eq!(on.cycles_asked, off.cycles_asked);
    println!(
        "recording on vs off: lateness p50 {} vs {} us, p99 {} vs {} us, compute p50 {} vs {} us",
        on.timing.lateness_us.p50,
        off.timing.lateness_us.p50,
        on.timing.lateness_us.p99,
        off.timing.lateness_us.p99,
        on.timing.compute_us.p50,
        off.timing.compute_us.p50
    );
}
