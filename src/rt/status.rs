//! The non-blocking status hand-off: the RT thread stores its running figures in shared atomics,
//! and a normal-priority reporter thread reads them and logs a status line about once a second.
//!
//! The RT thread never logs; publishing is a handful of relaxed atomic stores and one release store
//! (no lock, no allocation, no system call). The reporter reads with an acquire load of the cycle
//! count first, so the figures it prints are at least as new as that count.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::periodic::CycleTiming;
use super::stats::LoopStats;

#[derive(Debug)]
struct Counters {
    cycles: AtomicU64,
    skipped: AtomicU64,
    misses: AtomicU64,
    stale: AtomicU64,
    last_lateness_ns: AtomicU64,
    max_lateness_ns: AtomicU64,
    user_bits: AtomicU64,
}

/// Shared running figures of one loop (cheap to clone: an `Arc`).
#[derive(Debug, Clone)]
pub struct StatusCounters {
    inner: Arc<Counters>,
    user_label: &'static str,
}

/// One consistent-enough reading of [`StatusCounters`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusSnapshot {
    /// Cycles run.
    pub cycles: u64,
    /// Slots skipped.
    pub skipped: u64,
    /// Deadline misses.
    pub misses: u64,
    /// Stale cycles.
    pub stale: u64,
    /// Lateness of the latest cycle [ns].
    pub last_lateness_ns: u64,
    /// Largest lateness so far [ns].
    pub max_lateness_ns: u64,
    /// The user figure (e.g. the current max tracking error [rad]); NaN until first set.
    pub user: f64,
}

impl Default for StatusCounters {
    fn default() -> Self {
        Self::new()
    }
}

impl StatusCounters {
    /// Zeroed counters whose user figure is logged as `value`.
    pub fn new() -> Self {
        Self::with_user_label("value")
    }

    /// Zeroed counters whose user figure is logged under `user_label` in the status line.
    pub fn with_user_label(user_label: &'static str) -> Self {
        Self {
            inner: Arc::new(Counters {
                cycles: AtomicU64::new(0),
                skipped: AtomicU64::new(0),
                misses: AtomicU64::new(0),
                stale: AtomicU64::new(0),
                last_lateness_ns: AtomicU64::new(0),
                max_lateness_ns: AtomicU64::new(0),
                user_bits: AtomicU64::new(f64::NAN.to_bits()),
            }),
            user_label,
        }
    }

    /// The name the user figure is logged under.
    pub fn user_label(&self) -> &'static str {
        self.user_label
    }

    /// Publishes the loop's figures after `last` (RT-safe: atomic stores only).
    pub fn publish(&self, stats: &LoopStats, last: &CycleTiming) {
        let c = &*self.inner;
        c.skipped.store(stats.skipped(), Ordering::Relaxed);
        c.misses.store(stats.deadline_misses(), Ordering::Relaxed);
        c.stale.store(stats.stale(), Ordering::Relaxed);
        c.last_lateness_ns
            .store(last.lateness_ns, Ordering::Relaxed);
        c.max_lateness_ns
            .store(stats.max_lateness_ns(), Ordering::Relaxed);
        c.cycles.store(stats.cycles(), Ordering::Release);
    }

    /// Publishes the user figure, e.g. the current max tracking error (RT-safe).
    pub fn set_user(&self, value: f64) {
        self.inner
            .user_bits
            .store(value.to_bits(), Ordering::Release);
    }

    /// Reads the figures (from any thread).
    pub fn snapshot(&self) -> StatusSnapshot {
        let c = &*self.inner;
        let cycles = c.cycles.load(Ordering::Acquire);
        StatusSnapshot {
            cycles,
            skipped: c.skipped.load(Ordering::Relaxed),
            misses: c.misses.load(Ordering::Relaxed),
            stale: c.stale.load(Ordering::Relaxed),
            last_lateness_ns: c.last_lateness_ns.load(Ordering::Relaxed),
            max_lateness_ns: c.max_lateness_ns.load(Ordering::Relaxed),
            user: f64::from_bits(c.user_bits.load(Ordering::Acquire)),
        }
    }
}

/// The thread that logs the status line; stopped and joined by [`StatusReporter::stop`] or on drop.
#[derive(Debug)]
pub struct StatusReporter {
    stop_tx: Option<Sender<()>>,
    handle: Option<JoinHandle<u64>>,
}

impl StatusReporter {
    /// Stops the reporter, waits for it, and returns how many status lines it logged.
    pub fn stop(mut self) -> u64 {
        self.shutdown()
    }

    fn shutdown(&mut self) -> u64 {
        drop(self.stop_tx.take()); // disconnecting wakes the reporter at once
        self.handle
            .take()
            .map_or(0, |h| h.join().unwrap_or_default())
    }
}

impl Drop for StatusReporter {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Spawns a normal thread that logs `counters` at info level every `interval` (about once a second
/// in the product), labelled `label` (e.g. `"controller"`), until stopped.
///
/// Each line carries the figures so far (cycles, skipped, misses, stale, last and max lateness [us],
/// the user figure) and the cycle rate over the last interval [Hz].
pub fn spawn_status_reporter(
    counters: StatusCounters,
    interval: Duration,
    label: impl Into<String>,
) -> std::io::Result<StatusReporter> {
    let label = label.into();
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let handle = std::thread::Builder::new()
        .name(format!("{label}-status"))
        .spawn(move || {
            let mut lines = 0u64;
            let mut prev_cycles = counters.snapshot().cycles;
            let mut prev_t = std::time::Instant::now();
            while let Err(RecvTimeoutError::Timeout) = stop_rx.recv_timeout(interval) {
                let s = counters.snapshot();
                let now = std::time::Instant::now();
                let dt = now.duration_since(prev_t).as_secs_f64();
                let rate_hz = (s.cycles.saturating_sub(prev_cycles)) as f64 / dt.max(1e-9);
                (prev_cycles, prev_t) = (s.cycles, now);
                tracing::info!(
                    target: "halc::rt::status",
                    loop_name = %label,
                    cycles = s.cycles,
                    rate_hz = format_args!("{rate_hz:.0}"),
                    skipped = s.skipped,
                    misses = s.misses,
                    stale = s.stale,
                    last_lateness_us = format_args!("{:.1}", s.last_lateness_ns as f64 / 1e3),
                    max_lateness_us = format_args!("{:.1}", s.max_lateness_ns as f64 / 1e3),
                    user_label = counters.user_label(),
                    user = s.user,
                    "loop status"
                );
                lines += 1;
            }
            lines
        })?;
    Ok(StatusReporter {
        stop_tx: Some(stop_tx),
        handle: Some(handle),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::{Clock, FakeClock, LoopSettings, PeriodicLoop};

    #[test]
    fn published_figures_are_read_back_by_a_snapshot() {
        let clock = FakeClock::new(0);
        let mut lp =
            PeriodicLoop::new(clock.clone(), LoopSettings::for_rate_hz(1000.0).unwrap()).unwrap();
        let counters = StatusCounters::with_user_label("max_error_rad");
        assert!(counters.snapshot().user.is_nan());
        for _ in 0..2 {
            let t = lp.next_tick();
            clock.advance_ns(2_500_000); // misses, skips the next slot, runs the one after late
            lp.note_stale();
            let c = lp.complete(&t, clock.now_ns()).unwrap();
            counters.publish(lp.stats(), &c);
        }
        counters.set_user(0.25);
        let s = counters.clone().snapshot();
        assert_eq!((s.cycles, s.skipped, s.misses, s.stale), (2, 1, 2, 2));
        assert_eq!(s.last_lateness_ns, 500_000);
        assert_eq!(s.max_lateness_ns, 500_000);
        assert_eq!(s.user, 0.25);
    }

    #[test]
    fn the_reporter_logs_periodically_and_stops_promptly() {
        let counters = StatusCounters::new();
        let r = spawn_status_reporter(counters, Duration::from_millis(20), "test").unwrap();
        std::thread::sleep(Duration::from_millis(110));
        let t = std::time::Instant::now();
        let lines = r.stop();
        assert!(
            t.elapsed() < Duration::from_millis(500),
            "stop must not wait an interval"
        );
        assert!(lines >= 2, "only {lines} status lines in 110 ms at 20 ms");
    }

    #[test]
    fn dropping_the_reporter_joins_it() {
        let r = spawn_status_reporter(StatusCounters::new(), Duration::from_secs(3600), "drop")
            .unwrap();
        let t = std::time::Instant::now();
        drop(r);
        assert!(t.elapsed() < Duration::from_secs(5));
    }
}
