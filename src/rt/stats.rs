//! Timing statistics of the periodic loop: counters and fixed-size histograms of lateness and
//! compute time, and the `"timing"` JSON summary built from them.
//!
//! There is one computation for live runs and for logs: [`LoopStats::record_cycle`] takes a
//! [`CycleTiming`], whether it was just measured by [`super::PeriodicLoop::complete`] or read back
//! from a recording, so `halc report` on a log gives the summary the live run printed.
//!
//! The histograms are created once with fixed bounds (1 ns .. 10 s, 3 significant digits, no
//! auto-resize) and values outside are clamped, so recording never allocates.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize, Serializer};

use super::periodic::CycleTiming;
use super::setup::RtObtained;

/// Lowest value the timing histograms distinguish from 0 [ns].
pub const HISTOGRAM_LOW_NS: u64 = 1;
/// Highest value the timing histograms track [ns] (10 s); larger values are clamped to it.
pub const HISTOGRAM_HIGH_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept by the timing histograms.
pub const HISTOGRAM_SIGFIG: u8 = 3;

fn fixed_histogram() -> Histogram<u64> {
    // The arguments are constants inside the documented ranges of `new_with_bounds`.
    Histogram::new_with_bounds(HISTOGRAM_LOW_NS, HISTOGRAM_HIGH_NS, HISTOGRAM_SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// Counters and histograms of a loop's cycles.
#[derive(Debug, Clone)]
pub struct LoopStats {
    period_ns: u64,
    lateness: Histogram<u64>,
    compute: Histogram<u64>,
    cycles: u64,
    skipped: u64,
    deadline_misses: u64,
    stale: u64,
    consecutive_misses: u64,
    max_consecutive_misses: u64,
    max_lateness_ns: u64,
    max_compute_ns: u64,
    max_stall_ns: u64,
}

impl LoopStats {
    /// Empty statistics for a loop of period `period_ns` [ns]; allocates the two histograms (about
    /// 200 KiB each) and touches them so that their pages are resident before the loop runs.
    pub fn new(period_ns: u64) -> Self {
        let mut s = Self {
            period_ns,
            lateness: fixed_histogram(),
            compute: fixed_histogram(),
            cycles: 0,
            skipped: 0,
            deadline_misses: 0,
            stale: 0,
            consecutive_misses: 0,
            max_consecutive_misses: 0,
            max_lateness_ns: 0,
            max_compute_ns: 0,
            max_stall_ns: 0,
        };
        // Writing every count pre-faults the (lazily mapped, zeroed) count arrays.
        s.lateness.reset();
        s.compute.reset();
        s
    }

    /// Statistics of a list of cycle timings (e.g. read from a log), computed exactly as the live
    /// loop computes them.
    pub fn from_timings<'a>(
        period_ns: u64,
        timings: impl IntoIterator<Item = &'a CycleTiming>,
    ) -> Self {
        let mut s = Self::new(period_ns);
        for t in timings {
            s.record_cycle(t);
        }
        s
    }

    /// Records one cycle and returns the length of the run of consecutive misses it ends or
    /// continues: the slots skipped before it, plus the cycle itself if it missed its deadline,
    /// added to the run so far. A cycle that meets its deadline returns the run it ended (0 if none)
    /// and resets it. Never allocates.
    pub fn record_cycle(&mut self, t: &CycleTiming) -> u64 {
        self.cycles += 1;
        self.skipped += t.skipped_before;
        self.stale += u64::from(t.stale);
        self.lateness.saturating_record(t.lateness_ns);
        self.compute.saturating_record(t.compute_ns);
        self.max_lateness_ns = self.max_lateness_ns.max(t.lateness_ns);
        self.max_compute_ns = self.max_compute_ns.max(t.compute_ns);
        let stall = t
            .skipped_before
            .saturating_mul(self.period_ns)
            .saturating_add(t.lateness_ns);
        self.max_stall_ns = self.max_stall_ns.max(stall);

        let mut run = self.consecutive_misses + t.skipped_before;
        if !t.deadline_met {
            self.deadline_misses += 1;
            run += 1;
        }
        self.max_consecutive_misses = self.max_consecutive_misses.max(run);
        self.consecutive_misses = if t.deadline_met { 0 } else { run };
        run
    }

    /// The loop period [ns] these statistics were made for.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Cycles run.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Slots skipped (never run).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Cycles that published after their deadline.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Cycles marked stale.
    pub fn stale(&self) -> u64 {
        self.stale
    }

    /// The current run of consecutive misses (skipped slots included).
    pub fn consecutive_misses(&self) -> u64 {
        self.consecutive_misses
    }

    /// The longest run of consecutive misses seen (skipped slots included).
    pub fn max_consecutive_misses(&self) -> u64 {
        self.max_consecutive_misses
    }

    /// The largest wake-up lateness [ns] (exact, not bucketed).
    pub fn max_lateness_ns(&self) -> u64 {
        self.max_lateness_ns
    }

    /// The largest compute time [ns] (exact, not bucketed).
    pub fn max_compute_ns(&self) -> u64 {
        self.max_compute_ns
    }

    /// The longest stall [ns]: from the start of the first slot the loop was due to run to the
    /// actual wake, i.e. `skipped_before * period + lateness`, over all cycles.
    pub fn max_stall_ns(&self) -> u64 {
        self.max_stall_ns
    }

    /// The lateness histogram [ns].
    pub fn lateness_histogram(&self) -> &Histogram<u64> {
        &self.lateness
    }

    /// The compute-time histogram [ns].
    pub fn compute_histogram(&self) -> &Histogram<u64> {
        &self.compute
    }

    /// Lateness percentiles [us].
    pub fn lateness_us(&self) -> Percentiles {
        Percentiles::of(&self.lateness, self.max_lateness_ns)
    }

    /// Compute-time percentiles [us].
    pub fn compute_us(&self) -> Percentiles {
        Percentiles::of(&self.compute, self.max_compute_ns)
    }

    /// The `"timing"` summary, with the RT settings that were obtained.
    pub fn summary(&self, rt: RtObtained) -> TimingSummary {
        TimingSummary {
            rate_hz: 1e9 / self.period_ns as f64,
            cycles: self.cycles,
            skipped: self.skipped,
            deadline_misses: self.deadline_misses,
            stale: self.stale,
            lateness_us: self.lateness_us(),
            compute_us: self.compute_us(),
            rt,
        }
    }
}

/// p50 / p99 / p99.9 / max of a timing distribution [us].
///
/// Percentiles are hdrhistogram values (3 significant digits, the upper edge of the bucket),
/// capped at the exact maximum; `max` is exact. All 0 when nothing was recorded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Percentiles {
    /// Median [us].
    pub p50: f64,
    /// 99th percentile [us].
    pub p99: f64,
    /// 99.9th percentile [us].
    pub p999: f64,
    /// Maximum [us].
    pub max: f64,
}

impl Percentiles {
    fn of(h: &Histogram<u64>, exact_max_ns: u64) -> Self {
        if h.is_empty() {
            return Self {
                p50: 0.0,
                p99: 0.0,
                p999: 0.0,
                max: 0.0,
            };
        }
        let us = |q: f64| h.value_at_quantile(q).min(exact_max_ns) as f64 / 1e3;
        Self {
            p50: us(0.5),
            p99: us(0.99),
            p999: us(0.999),
            max: exact_max_ns as f64 / 1e3,
        }
    }
}

/// The `"timing"` object of the run summary (`halc launch --json`, `halc report`).
///
/// Shape: `{"rate_hz": 1000, "cycles": N, "skipped": N, "deadline_misses": N, "stale": N,
/// "lateness_us": {"p50", "p99", "p999", "max"}, "compute_us": {...}, "rt": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingSummary {
    /// Loop rate [Hz]; written as an integer when it is one (`1000`, not `1000.0`).
    #[serde(serialize_with = "serialize_rate_hz")]
    pub rate_hz: f64,
    /// Cycles run.
    pub cycles: u64,
    /// Slots skipped (never run).
    pub skipped: u64,
    /// Cycles that published after their deadline.
    pub deadline_misses: u64,
    /// Cycles that ran on a stale input.
    pub stale: u64,
    /// Wake-up lateness [us].
    pub lateness_us: Percentiles,
    /// Compute time, wake to publish [us].
    pub compute_us: Percentiles,
    /// The RT settings that were actually obtained.
    pub rt: RtObtained,
}

fn serialize_rate_hz<S: Serializer>(rate_hz: &f64, s: S) -> Result<S::Ok, S::Error> {
    if rate_hz.fract() == 0.0 && *rate_hz >= 0.0 && *rate_hz < 9.0e15 {
        s.serialize_u64(*rate_hz as u64)
    } else {
        s.serialize_f64(*rate_hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cycle(lateness_ns: u64, compute_ns: u64, met: bool) -> CycleTiming {
        CycleTiming {
            k: 0,
            slot_start_ns: 0,
            wake_ns: lateness_ns,
            publish_ns: lateness_ns + compute_ns,
            lateness_ns,
            compute_ns,
            deadline_met: met,
            skipped_before: 0,
            stale: false,
        }
    }

    #[test]
    fn percentiles_of_a_uniform_distribution_are_within_the_histogram_precision() {
        // Lateness 1..=1000 us and compute 2..=2000 us, once each.
        let timings: Vec<_> = (1..=1000u64)
            .map(|i| cycle(i * 1_000, i * 2_000, true))
            .collect();
        let st = LoopStats::from_timings(1_000_000, &timings);
        let l = st.lateness_us();
        let close = |got: f64, want: f64| (got - want).abs() <= want * 1e-3 + 1e-9;
        assert!(close(l.p50, 500.0), "{l:?}");
        assert!(close(l.p99, 990.0), "{l:?}");
        assert!(close(l.p999, 999.0), "{l:?}");
        assert_eq!(l.max, 1000.0);
        let c = st.compute_us();
        assert!(close(c.p50, 1000.0) && close(c.p99, 1980.0) && close(c.p999, 1998.0));
        assert_eq!(c.max, 2000.0);
        assert!(l.p50 <= l.p99 && l.p99 <= l.p999 && l.p999 <= l.max);
    }

    #[test]
    fn a_skewed_distribution_puts_the_outliers_in_the_tail_only() {
        let mut st = LoopStats::new(1_000_000);
        for _ in 0..9_990 {
            st.record_cycle(&cycle(10_000, 1_000, true));
        }
        for _ in 0..10 {
            st.record_cycle(&cycle(5_000_000, 1_000, false));
        }
        let l = st.lateness_us();
        assert!(
            (l.p50 - 10.0).abs() < 0.01 && (l.p99 - 10.0).abs() < 0.01,
            "{l:?}"
        );
        assert!((l.p999 - 10.0).abs() < 0.01, "{l:?}");
        assert_eq!(l.max, 5000.0);
        assert_eq!(st.deadline_misses(), 10);
        assert_eq!(st.max_consecutive_misses(), 10);
    }

    #[test]
    fn values_beyond_ten_seconds_are_clamped_and_zero_is_recorded() {
        let mut st = LoopStats::new(1_000_000);
        st.record_cycle(&cycle(0, 20_000_000_000, false));
        st.record_cycle(&cycle(0, 0, true));
        assert_eq!(st.lateness_histogram().len(), 2);
        assert_eq!(
            st.compute_us().max,
            20_000_000.0,
            "the exact maximum is kept"
        );
        assert!(st.compute_us().p99 <= 10_000_000.0 * 1.001);
    }

    #[test]
    fn an_empty_summary_is_all_zero() {
        let s = LoopStats::new(2_000_000).summary(RtObtained::default());
        assert_eq!(s.rate_hz, 500.0);
        assert_eq!(s.cycles, 0);
        assert_eq!(s.lateness_us.max, 0.0);
        assert_eq!(s.compute_us.p50, 0.0);
    }

    #[test]
    fn the_summary_json_has_exactly_the_documented_shape_and_round_trips() {
        let mut st = LoopStats::new(1_000_000);
        st.record_cycle(&cycle(12_345, 67_890, true));
        let mut stale = cycle(1_000, 1_000, true);
        stale.stale = true;
        stale.skipped_before = 2;
        st.record_cycle(&stale);
        let rt = RtObtained {
            policy: super::super::SchedPolicy::Fifo,
            priority: 80,
            locked: true,
            cpu: Some(1),
            timer_slack_ns: 1,
        };
        let s = st.summary(rt);
        let v = serde_json::to_value(&s).unwrap();
        let keys = |v: &serde_json::Value| {
            let mut k: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
            k.sort();
            k
        };
        assert_eq!(
            keys(&v),
            [
                "compute_us",
                "cycles",
                "deadline_misses",
                "lateness_us",
                "rate_hz",
                "rt",
                "skipped",
                "stale"
            ]
        );
        assert_eq!(keys(&v["lateness_us"]), ["max", "p50", "p99", "p999"]);
        assert_eq!(keys(&v["compute_us"]), ["max", "p50", "p99", "p999"]);
        assert_eq!(
            keys(&v["rt"]),
            ["cpu", "locked", "policy", "priority", "timer_slack_ns"]
        );
        let text = serde_json::to_string(&s).unwrap();
        assert!(text.starts_with("{\"rate_hz\":1000,"), "{text}");
        assert!(text.contains("\"policy\":\"fifo\""), "{text}");
        assert_eq!((s.cycles, s.skipped, s.stale), (2, 2, 1));
        assert_eq!(s.lateness_us.max, 12.345);
        let back: TimingSummary = serde_json::from_str(&text).unwrap();
        assert_eq!(back, s);
    }
}
