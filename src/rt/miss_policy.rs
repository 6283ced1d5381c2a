//! The miss policy's fault: what the loop returns when the run of consecutive deadline misses
//! reaches its limit.
//!
//! The policy itself is small and lives in two places on purpose: [`super::LoopStats::record_cycle`]
//! counts the run of consecutive misses (a skipped slot is a miss; a cycle that publishes in time
//! ends the run), so that a log reader reproduces the same counts, and
//! [`super::PeriodicLoop::complete`] compares the run with `max_consecutive_misses`. A single late
//! cycle is counted and tolerated; reaching the limit is a [`MissFault`], after which the caller
//! commands torque-off, stops, finalises its log and exits non-zero with the fault's message.

use thiserror::Error;

use super::periodic::CycleTiming;

/// `max_consecutive_misses` consecutive deadline misses (skipped slots included) were reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error(
    "{consecutive} consecutive deadline misses (limit {max_consecutive_misses}) at slot {k}: \
     lateness {lateness_us:.1} us, compute {compute_us:.1} us, {skipped_before} slots skipped \
     before it; so far {cycles} cycles run, {skipped} slots skipped, {deadline_misses} deadline \
     misses",
    lateness_us = timing.lateness_ns as f64 / 1e3,
    compute_us = timing.compute_ns as f64 / 1e3,
    skipped_before = timing.skipped_before
)]
pub struct MissFault {
    /// Length of the run of consecutive misses that reached the limit (skipped slots included).
    pub consecutive: u64,
    /// The configured limit.
    pub max_consecutive_misses: u32,
    /// Slot index of the cycle at which the limit was reached.
    pub k: u64,
    /// Cycles run so far, this one included.
    pub cycles: u64,
    /// Slots skipped so far.
    pub skipped: u64,
    /// Cycles that missed their deadline so far.
    pub deadline_misses: u64,
    /// The timing of the cycle at which the limit was reached (already recorded in the statistics).
    pub timing: CycleTiming,
}
