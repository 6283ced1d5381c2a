//! Proves the loop's cycle path stays off the allocator: 10^4 fake-clock cycles (with late wakes,
//! skipped slots, deadline misses, stale marks, a miss fault and status publishing) and a short run
//! on the real clock, under a counting global allocator, after warm-up: 0 allocations and 0 frees.

use halc::rt::{
    Clock, FakeClock, LoopSettings, MonotonicClock, NoSleepClock, PeriodicLoop, StatusCounters,
};

use crate::alloc_support;

/// Allocations and frees this thread makes while running `f`.
fn count_allocations(f: impl FnOnce()) -> (u64, u64) {
    let (allocs, frees, ()) = alloc_support::count(f);
    (allocs, frees)
}

/// One cycle of a loop on any clock, with `compute` spending time between tick and publish.
fn cycle<C: Clock>(
    lp: &mut PeriodicLoop<C>,
    status: &StatusCounters,
    stale: bool,
    compute: impl FnOnce(&C),
) -> bool {
    let tick = lp.next_tick();
    compute(lp.clock());
    if stale {
        lp.note_stale();
    }
    let (timing, faulted) = match lp.complete(&tick, lp.now_ns()) {
        Ok(t) => (t, false),
        Err(fault) => (fault.timing, true),
    };
    status.publish(lp.stats(), &timing);
    status.set_user(timing.compute_ns as f64 * 1e-9);
    faulted
}

#[test]
fn ten_thousand_fake_clock_cycles_after_warm_up_neither_allocate_nor_free() {
    let period = 1_000_000;
    let settings = LoopSettings {
        period_ns: period,
        deadline_ns: 800_000,
        max_consecutive_misses: 3,
        spin_tail_ns: 0,
    };
    let clock = FakeClock::new(0);
    clock.set_wake_delay_fn(Box::new(|i, _| (i * 37_813) % 250_000));
    let mut lp = PeriodicLoop::new(clock.clone(), settings).unwrap();
    let status = StatusCounters::with_user_label("compute_s");
    lp.start();
    let run = |lp: &mut PeriodicLoop<FakeClock>, k: u64| {
        let spend = match k % 101 {
            0 => 3 * period + period / 3, // overrun: skipped slots next
            1..=4 => 900_000,             // a run of misses: hits the fault limit
            _ => (k * 7_919) % 500_000,
        };
        cycle(lp, &status, k % 17 == 0, |c: &FakeClock| {
            c.advance_ns(spend)
        })
    };
    for k in 0..1_000 {
        run(&mut lp, k);
    }
    let mut faults = 0;
    let (allocs, frees) = count_allocations(|| {
        for k in 1_000..11_000 {
            faults += u64::from(run(&mut lp, k));
        }
    });
    let st = lp.stats();
    println!(
        "cycles {} skipped {} misses {} stale {} faults {faults}",
        st.cycles(),
        st.skipped(),
        st.deadline_misses(),
        st.stale()
    );
    assert!(st.skipped() > 0 && st.deadline_misses() > 0 && st.stale() > 0 && faults > 0);
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations, frees in the cycle path"
    );
}

#[test]
fn the_real_clock_and_fast_mode_cycles_neither_allocate_nor_free() {
    // 2000 cycles at 20 kHz on CLOCK_MONOTONIC (0.1 s), then 10^4 fast-mode cycles.
    let mut lp = PeriodicLoop::new(
        MonotonicClock::new(),
        LoopSettings {
            period_ns: 50_000,
            deadline_ns: 50_000,
            max_consecutive_misses: u32::MAX,
            spin_tail_ns: 10_000,
        },
    )
    .unwrap();
    let mut fast =
        PeriodicLoop::new(NoSleepClock, LoopSettings::for_rate_hz(1000.0).unwrap()).unwrap();
    let status = StatusCounters::new();
    for _ in 0..100 {
        cycle(&mut lp, &status, false, |_| {});
        cycle(&mut fast, &status, false, |_| {});
    }
    let (allocs, frees) = count_allocations(|| {
        for _ in 0..2_000 {
            cycle(&mut lp, &status, false, |_| {});
        }
        for _ in 0..10_000 {
            cycle(&mut fast, &status, true, |_| {});
        }
    });
    assert_eq!(lp.stats().cycles() + lp.stats().skipped(), lp.next_k());
    assert_eq!(fast.stats().cycles(), 10_100);
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations, frees in the cycle path"
    );
}

#[test]
fn the_counting_allocator_does_see_allocations() {
    let (allocs, frees) = count_allocations(|| {
        let v = std::hint::black_box(vec![1u8; 64]);
        drop(v);
    });
    assert_eq!((allocs, frees), (1, 1));
}
