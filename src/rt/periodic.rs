//! The absolute-deadline periodic loop: slot k starts at `t0 + k * period`, the loop sleeps to slot
//! starts, skips (and counts) slots whose whole period has already passed, and measures every cycle.
//!
//! The API is explicit and iterator-like rather than a closure, so that the caller can do its IPC,
//! control step and recording between [`PeriodicLoop::next_tick`] and [`PeriodicLoop::complete`]:
//!
//! ```
//! use halc::rt::{FakeClock, LoopSettings, PeriodicLoop};
//! let clock = FakeClock::new(0);
//! let mut lp = PeriodicLoop::new(clock.clone(), LoopSettings::for_rate_hz(1000.0)?)?;
//! lp.start_at(1_000_000);
//! for _ in 0..3 {
//!     let tick = lp.next_tick();
//!     clock.advance_ns(200_000); // read the state, compute, publish the torque
//!     let timing = lp.complete(&tick, lp.now_ns())?;
//!     assert!(timing.deadline_met);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Skip semantics
//! When [`PeriodicLoop::next_tick`] finds (before or after sleeping) that the time is already past
//! the start of the slot it was due to run, it runs the *newest slot that has started*: slot
//! `k = floor((now - t0) / period)`. Every older slot not yet run has had its whole period pass, and
//! is skipped: counted in [`Tick::skipped_before`] (and in the statistics), never run in a burst. A
//! slot whose start passed by less than one period is therefore run late, and its lateness
//! (`wake - slot_start`, always `< period`) is measured. A skipped slot counts as a deadline miss for
//! the consecutive-miss fault.
//!
//! # Fast mode
//! With a clock that does not pace ([`Clock::is_paced`] is `false`, e.g. [`super::NoSleepClock`]),
//! there is no wall-clock grid to be late against: the loop runs every slot in order (nothing is
//! skipped; the plant's lockstep paces it), each slot is taken to start when it is asked for
//! (`slot_start_ns == wake_ns`, lateness 0 by construction), and compute time and the deadline flag
//! (`compute <= deadline budget`) are measured on real time as usual.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::clock::Clock;
use super::miss_policy::MissFault;
use super::setup::RtObtained;
use super::stats::{LoopStats, TimingSummary, HISTOGRAM_HIGH_NS};

/// The default consecutive-miss limit: 50 slots (50 ms at 1 kHz).
///
/// On a virtual machine the hypervisor can take the CPU for 1-30 ms, which shows as up to 30 skipped
/// slots followed by a late one; 50 tolerates that and still stops a loop that has really stalled.
pub const DEFAULT_MAX_CONSECUTIVE_MISSES: u32 = 50;

/// The shortest period the loop accepts [ns] (1 us, i.e. 1 MHz).
pub const MIN_PERIOD_NS: u64 = 1_000;

/// The longest period the loop accepts [ns] (10 s, the top of the timing histograms).
pub const MAX_PERIOD_NS: u64 = HISTOGRAM_HIGH_NS;

/// The timing settings of a [`PeriodicLoop`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LoopSettings {
    /// Slot length [ns] (1 ms at 1 kHz).
    pub period_ns: u64,
    /// Budget inside the slot [ns], from the slot start, by which the output must be published
    /// (`0 < deadline_ns <= period_ns`).
    pub deadline_ns: u64,
    /// Consecutive deadline misses (skipped slots included) that make a [`MissFault`] (>= 1).
    pub max_consecutive_misses: u32,
    /// Spin for this long [ns] before each slot start instead of sleeping (0 = off, `< period_ns`).
    pub spin_tail_ns: u64,
}

/// Why a [`LoopSettings`] was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LoopSettingsError {
    /// The rate is not a finite positive number of hertz.
    #[error("loop rate {rate_hz} Hz is not a finite positive number")]
    InvalidRate {
        /// The rejected rate [Hz].
        rate_hz: f64,
    },
    /// The period is shorter than [`MIN_PERIOD_NS`] or longer than [`MAX_PERIOD_NS`].
    #[error("loop period {period_ns} ns is outside {MIN_PERIOD_NS}..={MAX_PERIOD_NS} ns")]
    PeriodOutOfRange {
        /// The rejected period [ns].
        period_ns: u64,
    },
    /// The deadline budget is 0 or longer than the period.
    #[error("loop deadline {deadline_ns} ns must be in 1..={period_ns} ns (the period)")]
    DeadlineOutOfRange {
        /// The rejected deadline budget [ns].
        deadline_ns: u64,
        /// The period it must fit in [ns].
        period_ns: u64,
    },
    /// The consecutive-miss limit is 0 (every cycle would be a fault).
    #[error("max_consecutive_misses must be at least 1")]
    ZeroMaxConsecutiveMisses,
    /// The spin tail is not shorter than the period.
    #[error("spin tail {spin_tail_ns} ns must be shorter than the period {period_ns} ns")]
    SpinTailTooLong {
        /// The rejected spin tail [ns].
        spin_tail_ns: u64,
        /// The period it must be shorter than [ns].
        period_ns: u64,
    },
}

impl LoopSettings {
    /// Settings for `rate_hz` [Hz]: period `round(1e9 / rate_hz)` ns, the whole period as deadline
    /// budget, [`DEFAULT_MAX_CONSECUTIVE_MISSES`], no spin tail.
    pub fn for_rate_hz(rate_hz: f64) -> Result<Self, LoopSettingsError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(LoopSettingsError::InvalidRate { rate_hz });
        }
        let period = (1e9 / rate_hz).round();
        // Out-of-range periods are reported with the nearest representable value.
        let period_ns = if period >= u64::MAX as f64 {
            u64::MAX
        } else {
            period as u64
        };
        let s = Self {
            period_ns,
            deadline_ns: period_ns,
            max_consecutive_misses: DEFAULT_MAX_CONSECUTIVE_MISSES,
            spin_tail_ns: 0,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), LoopSettingsError> {
        let period_ns = self.period_ns;
        if !(MIN_PERIOD_NS..=MAX_PERIOD_NS).contains(&period_ns) {
            return Err(LoopSettingsError::PeriodOutOfRange { period_ns });
        }
        if self.deadline_ns == 0 || self.deadline_ns > period_ns {
            return Err(LoopSettingsError::DeadlineOutOfRange {
                deadline_ns: self.deadline_ns,
                period_ns,
            });
        }
        if self.max_consecutive_misses == 0 {
            return Err(LoopSettingsError::ZeroMaxConsecutiveMisses);
        }
        if self.spin_tail_ns >= period_ns {
            return Err(LoopSettingsError::SpinTailTooLong {
                spin_tail_ns: self.spin_tail_ns,
                period_ns,
            });
        }
        Ok(())
    }

    /// The loop rate [Hz] (`1e9 / period_ns`).
    pub fn rate_hz(&self) -> f64 {
        1e9 / self.period_ns as f64
    }
}

/// The first time strictly after `now_ns` on the grid `origin_ns + m * period_ns` (m any integer)
/// [ns]; used to start on a period boundary or to phase-align a loop to another process's grid.
pub fn align_up_ns(now_ns: u64, origin_ns: u64, period_ns: u64) -> u64 {
    let period_ns = period_ns.max(1);
    if now_ns < origin_ns {
        let back = (origin_ns - now_ns - 1) / period_ns; // whole periods strictly after now
        origin_ns - back * period_ns
    } else {
        origin_ns + ((now_ns - origin_ns) / period_ns + 1) * period_ns
    }
}

/// One slot the loop has woken for; hand it back to [`PeriodicLoop::complete`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Tick {
    /// Slot index from `t0` (trajectory time of the cycle is `k * period`).
    pub k: u64,
    /// Start of the slot, `t0 + k * period` [ns] (in fast mode: the wake time).
    pub slot_start_ns: u64,
    /// When the loop actually woke [ns].
    pub wake_ns: u64,
    /// `wake_ns - slot_start_ns` [ns], always `< period`.
    pub lateness_ns: u64,
    /// Slots skipped just before this one (their whole period had passed).
    pub skipped_before: u64,
    /// Absolute time by which the output must be published, `slot_start + deadline` [ns].
    pub deadline_at_ns: u64,
}

/// The measured timing of one completed cycle: what the recorder stores and what the statistics
/// are computed from (live and from logs alike, through [`LoopStats::record_cycle`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CycleTiming {
    /// Slot index from `t0`.
    pub k: u64,
    /// Start of the slot [ns].
    pub slot_start_ns: u64,
    /// When the loop woke [ns].
    pub wake_ns: u64,
    /// When the output was published [ns].
    pub publish_ns: u64,
    /// Wake-up lateness, `wake - slot_start` [ns].
    pub lateness_ns: u64,
    /// Compute time, `publish - wake` [ns].
    pub compute_ns: u64,
    /// `publish <= slot_start + deadline`.
    pub deadline_met: bool,
    /// Slots skipped just before this one.
    pub skipped_before: u64,
    /// The caller marked this cycle's input as stale ([`PeriodicLoop::note_stale`]).
    pub stale: bool,
}

/// The periodic loop over a clock `C`: sleeps to absolute slot starts, applies the skip rule,
/// measures each cycle and enforces the consecutive-miss limit. See the module docs.
///
/// Nothing in [`PeriodicLoop::next_tick`], [`PeriodicLoop::note_stale`] or
/// [`PeriodicLoop::complete`] allocates, locks (with the real clock), logs or does I/O.
#[derive(Debug)]
pub struct PeriodicLoop<C: Clock> {
    clock: C,
    settings: LoopSettings,
    t0_ns: Option<u64>,
    next_k: u64,
    stale_pending: bool,
    stats: LoopStats,
}

impl<C: Clock> PeriodicLoop<C> {
    /// A loop on `clock` with validated `settings` (the spin tail is handed to the clock). The
    /// statistics histograms are allocated here, once.
    pub fn new(mut clock: C, settings: LoopSettings) -> Result<Self, LoopSettingsError> {
        settings.validate()?;
        clock.set_spin_tail_ns(settings.spin_tail_ns);
        Ok(Self {
            clock,
            settings,
            t0_ns: None,
            next_k: 0,
            stale_pending: false,
            stats: LoopStats::new(settings.period_ns),
        })
    }

    /// Starts the grid at the next period boundary strictly after now (in fast mode: now) and
    /// returns `t0` [ns]. Slot 0 starts at `t0`.
    pub fn start(&mut self) -> u64 {
        let now = self.clock.now_ns();
        let t0 = if self.clock.is_paced() {
            align_up_ns(now, 0, self.settings.period_ns)
        } else {
            now
        };
        self.start_at(t0);
        t0
    }

    /// Starts the grid at `t0_ns` [ns] (slot 0 starts there), e.g. phase-aligned to a plant with
    /// [`align_up_ns`]. A `t0_ns` in the past makes the first tick skip the slots that have passed.
    /// Restarting resets the slot index but keeps the statistics.
    pub fn start_at(&mut self, t0_ns: u64) {
        self.t0_ns = Some(t0_ns);
        self.next_k = 0;
    }

    /// Waits for the next slot to run and returns it (starts the loop with [`PeriodicLoop::start`]
    /// if it was not started). Each tick must be passed to [`PeriodicLoop::complete`] once, before
    /// the next call.
    pub fn next_tick(&mut self) -> Tick {
        let t0 = match self.t0_ns {
            Some(t0) => t0,
            None => self.start(),
        };
        let period = self.settings.period_ns;
        let (k, slot_start_ns, wake_ns) = if self.clock.is_paced() {
            let due_ns = t0 + self.next_k * period;
            let mut now = self.clock.now_ns();
            if now < due_ns {
                self.clock.sleep_until_ns(due_ns);
                now = self.clock.now_ns();
            }
            // The newest slot that has started; older ones not yet run have wholly passed.
            let newest = now.saturating_sub(t0) / period;
            let k = self.next_k.max(newest);
            (k, t0 + k * period, now)
        } else {
            let now = self.clock.now_ns();
            (self.next_k, now, now)
        };
        let skipped_before = k - self.next_k;
        self.next_k = k + 1;
        Tick {
            k,
            slot_start_ns,
            wake_ns,
            lateness_ns: wake_ns.saturating_sub(slot_start_ns),
            skipped_before,
            deadline_at_ns: slot_start_ns + self.settings.deadline_ns,
        }
    }

    /// Marks the cycle in progress (or, between cycles, the next one to complete) as having run on
    /// a stale input; it is counted in the statistics and flagged in its [`CycleTiming`].
    pub fn note_stale(&mut self) {
        self.stale_pending = true;
    }

    /// Completes `tick` with the output published at `publish_ns` [ns]: measures the cycle, records
    /// it in the statistics and applies the miss policy. A late cycle is counted and tolerated;
    /// when the run of consecutive misses (skipped slots included) reaches
    /// `max_consecutive_misses`, the result is a [`MissFault`] (the cycle is recorded all the same,
    /// and is carried in the fault).
    pub fn complete(&mut self, tick: &Tick, publish_ns: u64) -> Result<CycleTiming, MissFault> {
        let timing = CycleTiming {
            k: tick.k,
            slot_start_ns: tick.slot_start_ns,
            wake_ns: tick.wake_ns,
            publish_ns,
            lateness_ns: tick.lateness_ns,
            compute_ns: publish_ns.saturating_sub(tick.wake_ns),
            deadline_met: publish_ns <= tick.deadline_at_ns,
            skipped_before: tick.skipped_before,
            stale: std::mem::take(&mut self.stale_pending),
        };
        let run = self.stats.record_cycle(&timing);
        let limit = self.settings.max_consecutive_misses;
        if run >= u64::from(limit) {
            return Err(MissFault {
                consecutive: run,
                max_consecutive_misses: limit,
                k: timing.k,
                cycles: self.stats.cycles(),
                skipped: self.stats.skipped(),
                deadline_misses: self.stats.deadline_misses(),
                timing,
            });
        }
        Ok(timing)
    }

    /// The clock's current time [ns] (use it as the publish time).
    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    /// The loop's clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The loop's clock, mutably.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }

    /// The validated settings.
    pub fn settings(&self) -> &LoopSettings {
        &self.settings
    }

    /// `t0` [ns] if the loop has started.
    pub fn t0_ns(&self) -> Option<u64> {
        self.t0_ns
    }

    /// The index of the next slot the loop is due to run.
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    /// The statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// The `"timing"` summary so far, with the RT settings that were obtained.
    pub fn summary(&self, rt: RtObtained) -> TimingSummary {
        self.stats.summary(rt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::{FakeClock, NoSleepClock};

    const P: u64 = 1_000_000;

    fn settings(period_ns: u64, deadline_ns: u64, max_misses: u32) -> LoopSettings {
        LoopSettings {
            period_ns,
            deadline_ns,
            max_consecutive_misses: max_misses,
            spin_tail_ns: 0,
        }
    }

    fn fake_loop(s: LoopSettings, t0: u64) -> (FakeClock, PeriodicLoop<FakeClock>) {
        let clock = FakeClock::new(0);
        let mut lp = PeriodicLoop::new(clock.clone(), s).unwrap();
        lp.start_at(t0);
        (clock, lp)
    }

    #[test]
    fn a_million_slots_keep_the_exact_grid_with_no_drift() {
        // A period that is not a round number, and compute times that vary within the slot.
        let period = 333_333;
        let t0 = 7_000_000_123;
        let (clock, mut lp) = fake_loop(settings(period, period, 10), t0);
        for k in 0..1_000_000u64 {
            let tick = lp.next_tick();
            assert_eq!(tick.k, k);
            assert_eq!(tick.slot_start_ns, t0 + k * period);
            assert_eq!(tick.wake_ns, tick.slot_start_ns);
            assert_eq!(tick.lateness_ns, 0);
            assert_eq!(tick.skipped_before, 0);
            clock.advance_ns((k * 7919) % (period - 1));
            lp.complete(&tick, clock.now_ns()).unwrap();
        }
        let st = lp.stats();
        assert_eq!(
            (st.cycles(), st.skipped(), st.deadline_misses()),
            (1_000_000, 0, 0)
        );
    }

    #[test]
    fn an_overrun_of_two_and_a_half_periods_skips_exactly_two_slots_and_never_bursts() {
        let (clock, mut lp) = fake_loop(settings(P, P, 10), 10 * P);
        let t0 = 10 * P;
        let tick0 = lp.next_tick();
        assert_eq!(tick0.wake_ns, t0);
        clock.advance_ns(P + 5 * P / 2); // ends 2.5 periods after its own slot's end: t0 + 3.5 P
        let late0 = lp.complete(&tick0, clock.now_ns()).unwrap();
        assert!(!late0.deadline_met);

        let tick3 = lp.next_tick();
        assert_eq!(tick3.k, 3);
        assert_eq!(tick3.skipped_before, 2);
        assert_eq!(tick3.slot_start_ns, t0 + 3 * P);
        assert_eq!(tick3.lateness_ns, P / 2);
        assert_eq!(
            clock.wakes(),
            1,
            "a late slot is run at once, without sleeping"
        );
        clock.advance_ns(P / 10);
        let t3 = lp.complete(&tick3, clock.now_ns()).unwrap();
        assert!(t3.deadline_met);
        assert_eq!(t3.skipped_before, 2);

        // Back on the grid: slot 4 at its own start, not in a burst.
        let tick4 = lp.next_tick();
        assert_eq!((tick4.k, tick4.skipped_before), (4, 0));
        assert_eq!(tick4.wake_ns, t0 + 4 * P);
        lp.complete(&tick4, clock.now_ns()).unwrap();

        let st = lp.stats();
        assert_eq!((st.cycles(), st.skipped(), st.deadline_misses()), (3, 2, 1));
        assert_eq!(st.max_consecutive_misses(), 3);
        assert_eq!(st.max_stall_ns(), 2 * P + P / 2);
    }

    #[test]
    fn a_wake_later_than_a_whole_period_skips_the_passed_slots_and_runs_the_newest() {
        let (clock, mut lp) = fake_loop(settings(P, P, 10), P);
        clock.push_wake_delays(&[0, 5 * P / 2]);
        let t = lp.next_tick();
        lp.complete(&t, clock.now_ns()).unwrap();
        let t = lp.next_tick(); // due at 2P, woken at 4.5P
        assert_eq!((t.k, t.skipped_before, t.lateness_ns), (3, 2, P / 2));
        assert_eq!(t.wake_ns, P + 3 * P + P / 2);
        lp.complete(&t, clock.now_ns()).unwrap();
        let t = lp.next_tick();
        assert_eq!((t.k, t.skipped_before, t.wake_ns), (4, 0, 5 * P));
    }

    #[test]
    fn lateness_and_the_deadline_flag_follow_wake_and_publish_times() {
        let deadline = 600_000;
        let (clock, mut lp) = fake_loop(settings(P, deadline, 10), P);
        clock.push_wake_delays(&[0, 150_000, 150_000]);

        let t = lp.next_tick();
        clock.advance_ns(deadline); // publish exactly at the deadline: met
        let c = lp.complete(&t, clock.now_ns()).unwrap();
        assert_eq!(
            (c.lateness_ns, c.compute_ns, c.deadline_met),
            (0, deadline, true)
        );

        let t = lp.next_tick();
        assert_eq!(t.lateness_ns, 150_000);
        clock.advance_ns(deadline - 150_000 + 1); // one ns past the deadline
        let c = lp.complete(&t, clock.now_ns()).unwrap();
        assert_eq!(c.compute_ns, deadline - 150_000 + 1);
        assert!(!c.deadline_met);

        let t = lp.next_tick();
        clock.advance_ns(100_000);
        lp.note_stale();
        let c = lp.complete(&t, clock.now_ns()).unwrap();
        assert!(c.deadline_met && c.stale);
        assert_eq!((c.lateness_ns, c.compute_ns), (150_000, 100_000));

        let st = lp.stats();
        assert_eq!((st.cycles(), st.deadline_misses(), st.stale()), (3, 1, 1));
        assert_eq!(st.max_lateness_ns(), 150_000);
    }

    #[test]
    fn the_miss_fault_fires_at_exactly_the_limit_and_a_good_cycle_resets_the_run() {
        let max = 5u32;
        let (clock, mut lp) = fake_loop(settings(P, P / 2, max), P);
        let cycle = |lp: &mut PeriodicLoop<FakeClock>, miss: bool| {
            let t = lp.next_tick();
            clock.advance_ns(if miss { 3 * P / 4 } else { P / 4 });
            lp.complete(&t, clock.now_ns())
        };
        for _ in 0..2 {
            for _ in 0..max - 1 {
                assert!(cycle(&mut lp, true).is_ok());
            }
            assert!(cycle(&mut lp, false).is_ok(), "a good cycle resets the run");
        }
        for _ in 0..max - 1 {
            assert!(cycle(&mut lp, true).is_ok());
        }
        let fault = cycle(&mut lp, true).unwrap_err();
        assert_eq!(fault.consecutive, u64::from(max));
        assert_eq!(fault.max_consecutive_misses, max);
        assert_eq!(fault.k, 14);
        assert_eq!(
            (fault.cycles, fault.deadline_misses, fault.skipped),
            (15, 13, 0)
        );
        assert!(!fault.timing.deadline_met);
        let msg = fault.to_string();
        assert!(
            msg.contains("5 consecutive") && msg.contains("slot 14"),
            "{msg}"
        );
    }

    #[test]
    fn skipped_slots_count_towards_the_miss_fault() {
        let (clock, mut lp) = fake_loop(settings(P, P, 4), P);
        let t = lp.next_tick();
        clock.advance_ns(4 * P + P / 3); // cycle 0 misses its deadline: a run of 1
        assert!(lp.complete(&t, clock.now_ns()).is_ok());
        let t = lp.next_tick();
        assert_eq!((t.k, t.skipped_before), (4, 3));
        clock.advance_ns(1);
        // Slot 4 itself is on time, but 1 miss + 3 skipped slots reach the limit of 4.
        let fault = lp.complete(&t, clock.now_ns()).unwrap_err();
        assert_eq!(fault.consecutive, 4);
        assert!(fault.timing.deadline_met);
        // The run is over: the next good cycle is fine.
        let t = lp.next_tick();
        assert!(lp.complete(&t, clock.now_ns()).is_ok());
    }

    #[test]
    fn the_summary_recomputed_from_the_cycle_timings_equals_the_live_one() {
        let (clock, mut lp) = fake_loop(settings(P, 700_000, 1_000), P);
        clock.set_wake_delay_fn(Box::new(|i, _| (i * 7_777) % 300_000));
        let mut log = Vec::new();
        for k in 0..5_000u64 {
            let t = lp.next_tick();
            clock.advance_ns(match k % 97 {
                0 => 2 * P + 123, // overrun: skips
                1..=3 => 650_000, // misses
                _ => (k * 1_301) % 400_000,
            });
            if k % 13 == 0 {
                lp.note_stale();
            }
            log.push(lp.complete(&t, clock.now_ns()).unwrap());
        }
        let rt = RtObtained::default();
        let live = lp.summary(rt);
        let replayed = LoopStats::from_timings(P, &log);
        assert_eq!(replayed.summary(rt), live);
        assert_eq!(
            replayed.max_consecutive_misses(),
            lp.stats().max_consecutive_misses()
        );
        assert!(live.skipped > 0 && live.deadline_misses > 0 && live.stale > 0);
        assert_eq!(live.cycles + live.skipped, lp.next_k());
    }

    #[test]
    fn start_rounds_up_to_the_next_period_boundary() {
        let clock = FakeClock::new(5 * P + 1);
        let mut lp = PeriodicLoop::new(clock.clone(), settings(P, P, 3)).unwrap();
        assert_eq!(lp.start(), 6 * P);
        let exact = FakeClock::new(5 * P);
        let mut lp2 = PeriodicLoop::new(exact, settings(P, P, 3)).unwrap();
        assert_eq!(lp2.start(), 6 * P);
        let t = lp.next_tick();
        assert_eq!((t.k, t.wake_ns), (0, 6 * P));
    }

    #[test]
    fn a_start_in_the_past_skips_the_passed_slots_once() {
        let (clock, mut lp) = fake_loop(settings(P, P, 100), 0);
        clock.set_ns(10 * P + 3);
        let t = lp.next_tick();
        assert_eq!((t.k, t.skipped_before, t.lateness_ns), (10, 10, 3));
    }

    #[test]
    fn align_up_finds_the_first_grid_point_strictly_after_now() {
        assert_eq!(align_up_ns(5, 0, 10), 10);
        assert_eq!(align_up_ns(10, 0, 10), 20);
        assert_eq!(align_up_ns(12, 3, 10), 13);
        assert_eq!(align_up_ns(13, 3, 10), 23);
        assert_eq!(align_up_ns(3, 25, 10), 5);
        assert_eq!(align_up_ns(5, 25, 10), 15);
    }

    #[test]
    fn fast_mode_runs_every_slot_in_order_with_zero_lateness() {
        let mut lp = PeriodicLoop::new(NoSleepClock, settings(P, P, 3)).unwrap();
        lp.start();
        for k in 0..100 {
            let t = lp.next_tick();
            assert_eq!((t.k, t.skipped_before, t.lateness_ns), (k, 0, 0));
            assert_eq!(t.slot_start_ns, t.wake_ns);
            lp.complete(&t, lp.now_ns()).unwrap();
        }
        let st = lp.stats();
        assert_eq!((st.cycles(), st.skipped()), (100, 0));
    }

    #[test]
    fn bad_settings_are_rejected_with_their_figures() {
        let ok = LoopSettings::for_rate_hz(1000.0).unwrap();
        assert_eq!((ok.period_ns, ok.deadline_ns, ok.spin_tail_ns), (P, P, 0));
        assert_eq!(ok.rate_hz(), 1000.0);
        assert_eq!(
            LoopSettings::for_rate_hz(3000.0).unwrap().period_ns,
            333_333
        );
        assert!(matches!(
            LoopSettings::for_rate_hz(0.0),
            Err(LoopSettingsError::InvalidRate { .. })
        ));
        assert!(matches!(
            LoopSettings::for_rate_hz(f64::NAN),
            Err(LoopSettingsError::InvalidRate { .. })
        ));
        assert_eq!(
            LoopSettings::for_rate_hz(0.01),
            Err(LoopSettingsError::PeriodOutOfRange {
                period_ns: 100_000_000_000
            })
        );
        let bad = |f: fn(&mut LoopSettings)| {
            let mut s = ok;
            f(&mut s);
            PeriodicLoop::new(NoSleepClock, s).unwrap_err()
        };
        assert_eq!(
            bad(|s| s.deadline_ns = 0),
            LoopSettingsError::DeadlineOutOfRange {
                deadline_ns: 0,
                period_ns: P
            }
        );
        assert!(matches!(
            bad(|s| s.deadline_ns = P + 1),
            LoopSettingsError::DeadlineOutOfRange { .. }
        ));
        assert_eq!(
            bad(|s| s.max_consecutive_misses = 0),
            LoopSettingsError::ZeroMaxConsecutiveMisses
        );
        assert!(matches!(
            bad(|s| s.spin_tail_ns = P),
            LoopSettingsError::SpinTailTooLong { .. }
        ));
        assert!(matches!(
            bad(|s| s.period_ns = 10),
            LoopSettingsError::PeriodOutOfRange { period_ns: 10 }
        ));
    }
}
