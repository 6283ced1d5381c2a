//! The periodic loop on the real `CLOCK_MONOTONIC` clock: 2 s at 1 kHz without RT privileges, then
//! (if the kernel grants it) 2 s under SCHED_FIFO, then 1 s with a spin tail.
//!
//! This machine is a loaded 2-core VM, so only robust bounds are asserted: the accounting is exact
//! (every slot is either run or counted as skipped, and the slot count matches elapsed time +-1),
//! the median lateness is under 1 ms, and no single stall exceeds 500 ms. The tails are printed.

use std::time::{Duration, Instant};

use halc::rt::{
    apply_rt_settings, prefault_stack, Clock, CycleTiming, LoopSettings, MonotonicClock,
    PeriodicLoop, RtObtained, RtSettings, SchedPolicy, DEFAULT_PREFAULT_STACK_BYTES,
};

use crate::support;

const PERIOD_NS: u64 = 1_000_000;

/// Runs the loop for `duration` of wall time with a small busy compute (about 20 us) per cycle,
/// checks the accounting and the robust bounds, and prints the figures.
fn run_and_check(label: &str, spin_tail_ns: u64, duration: Duration, rt: RtObtained) {
    let settings = LoopSettings {
        spin_tail_ns,
        max_consecutive_misses: u32::MAX, // a hypervisor stall must not end the measurement
        ..LoopSettings::for_rate_hz(1000.0).unwrap()
    };
    let mut lp = PeriodicLoop::new(MonotonicClock::new(), settings).unwrap();
    let mut log: Vec<CycleTiming> = Vec::with_capacity(2 * duration.as_millis() as usize + 16);
    let end = Instant::now() + duration;
    let t0 = lp.start();
    let end_ns = loop {
        let tick = lp.next_tick();
        let busy_until = tick.wake_ns + 20_000;
        while lp.now_ns() < busy_until {
            std::hint::spin_loop();
        }
        let timing = match lp.complete(&tick, lp.now_ns()) {
            Ok(t) => t,
            Err(fault) => fault.timing,
        };
        log.push(timing);
        if Instant::now() >= end {
            break lp.now_ns();
        }
    };

    let st = lp.stats();
    let summary = lp.summary(rt);
    // Every slot from 0 to the last one run is either run or counted as skipped.
    let mut expected_k = 0;
    for t in &log {
        assert_eq!(
            t.k,
            expected_k + t.skipped_before,
            "slot sequence broken at {t:?}"
        );
        assert!(
            t.lateness_ns < PERIOD_NS,
            "a slot late by a whole period must be skipped"
        );
        expected_k = t.k + 1;
    }
    assert_eq!(summary.cycles as usize, log.len());
    assert_eq!(summary.cycles + summary.skipped, expected_k);
    let elapsed_slots = (end_ns - t0) / PERIOD_NS;
    assert!(
        (summary.cycles + summary.skipped).abs_diff(elapsed_slots) <= 1,
        "{} run + {} skipped vs {elapsed_slots} elapsed slots",
        summary.cycles,
        summary.skipped
    );
    println!(
        "[{label}] {} cycles, {} skipped, {} deadline misses, max stall {:.1} us, max run of misses {}",
        summary.cycles,
        summary.skipped,
        summary.deadline_misses,
        st.max_stall_ns() as f64 / 1e3,
        st.max_consecutive_misses()
    );
    println!("[{label}] lateness_us {:?}", summary.lateness_us);
    println!("[{label}] compute_us  {:?}", summary.compute_us);
    println!(
        "[{label}] rt {}",
        serde_json::to_string(&summary.rt).unwrap()
    );
    assert!(
        summary.lateness_us.p50 < 1_000.0,
        "median lateness {} us",
        summary.lateness_us.p50
    );
    assert!(
        st.max_stall_ns() < 500_000_000,
        "stall of {} ns",
        st.max_stall_ns()
    );
}

#[test]
fn the_real_loop_accounts_for_every_slot_at_one_kilohertz() {
    let _timing = support::timing_lock();
    // The SCHED_FIFO part locks memory, which is process-wide (mlockall).
    if !support::in_own_process(
        module_path!(),
        "the_real_loop_accounts_for_every_slot_at_one_kilohertz",
    ) {
        return;
    }
    // 1. No RT privileges needed: plain SCHED_OTHER.
    run_and_check("other", 0, Duration::from_secs(2), RtObtained::current());

    // 2. SCHED_FIFO if the kernel grants it (optional settings: a refusal only warns), on its own
    //    thread so the test harness's threads keep their policy.
    std::thread::spawn(|| {
        let rt = apply_rt_settings(&RtSettings {
            scheduler: SchedPolicy::Fifo,
            priority: 80,
            lock_memory: true,
            timer_slack_ns: Some(1),
            ..RtSettings::default()
        })
        .unwrap();
        prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
        if rt.policy == SchedPolicy::Fifo {
            run_and_check("fifo", 0, Duration::from_secs(2), rt);
        } else {
            println!("[fifo] SCHED_FIFO refused here; skipped ({rt:?})");
        }
    })
    .join()
    .unwrap();

    // 3. A 50 us spin tail at normal priority.
    run_and_check(
        "spin-50us",
        50_000,
        Duration::from_secs(1),
        RtObtained::current(),
    );
}

#[test]
fn the_real_clock_reads_increasing_nanoseconds() {
    let c = MonotonicClock::new();
    let a = c.now_ns();
    std::thread::sleep(Duration::from_millis(2));
    let b = c.now_ns();
    assert!(b - a >= 2_000_000 && b - a < 2_000_000_000, "{a} -> {b}");
}
