//! The upper bounds of every duration and count of the configuration (and of the command-line
//! values that replace or extend them), in one place.
//!
//! Each bound is far beyond any real run yet keeps what the value sizes sane: memory allocated
//! up front (the recording ring, the learning memory, the summary's period windows), time spent
//! in one cycle (RK4 sub-steps, Fourier terms) or before it (a move to the start), and the
//! safety timers (a watchdog of `u64::MAX` ms is no watchdog). A value beyond its bound is a
//! [`super::ConfigError::OutOfRange`] naming the key, and every bounded duration converts to a
//! `std::time::Duration` without panicking. `config/paper.toml` lists them next to the keys.

/// `run.duration_s`, `record.rotate_s`, a segment's `start_s`, `--duration` [s]: one week.
pub const MAX_RUN_DURATION_S: f64 = 604_800.0;
/// `loop.rate_hz` [Hz]: at least 1 Hz (a period of at most one second).
pub const MIN_RATE_HZ: f64 = 1.0;
/// `loop.rate_hz` [Hz]: at most 100 kHz (a period of at least 10 us).
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// `loop.max_consecutive_misses` and `loop.state_timeout_cycles` [cycles].
pub const MAX_LOOP_CYCLES: u32 = 1_000_000;
/// `loop.status_interval_s` and `record.sync_interval_s` [s]: one hour.
pub const MAX_INTERVAL_S: f64 = 3_600.0;
/// `rt.timer_slack_ns`, `plant.rt.timer_slack_ns` [ns]: 1 ms.
pub const MAX_TIMER_SLACK_NS: u64 = 1_000_000;
/// `safety.move_time_s` and `safety.saturation_limit_s` [s]: one minute.
pub const MAX_SAFETY_TIME_S: f64 = 60.0;
/// Segments of one joint's trajectory.
pub const MAX_SEGMENTS: usize = 1_000;
/// Terms of a Fourier segment's `cos` and of its `sin` (each).
pub const MAX_FOURIER_TERMS: usize = 100;
/// A segment's `period_s` in control periods (the learning memory holds one period per joint):
/// 1000 s at 1 kHz.
pub const MAX_PERIOD_CYCLES: u64 = 1_000_000;
/// Trajectory periods of one joint within `run.duration_s` (the run summary preallocates one
/// window of 80 bytes per period): a week of 0.6 s periods; of the paper's 3 s, 201 600.
pub const MAX_SUMMARY_PERIODS: u64 = 1_000_000;
/// `plant.substeps`.
pub const MAX_SUBSTEPS: u32 = 1_000;
/// `plant.watchdog_ms` [ms]: one minute.
pub const MAX_WATCHDOG_MS: u64 = 60_000;
/// `record.chunk_ms` [ms]: one minute.
pub const MAX_CHUNK_MS: u64 = 60_000;
/// `record.ring_capacity` [records]: about 4 minutes at 1 kHz, some 60 MB.
pub const MAX_RING_CAPACITY: usize = 262_144;
/// `live.queue_len` [messages per client]: about 13 s of the controller's five channels at
/// 1 kHz, some 15 MB per client.
pub const MAX_LIVE_QUEUE_LEN: usize = 65_536;
/// `record.rotate_mb` [MB]: 1 TB.
pub const MAX_ROTATE_MB: u64 = 1_000_000;
/// `halc run` / `launch --drive-timeout`, `halc conformance --timeout` [s]: one hour.
pub const MAX_WAIT_S: f64 = 3_600.0;
/// `halc conformance --cycles`.
pub const MAX_CONFORMANCE_CYCLES: u32 = 1_000_000;

/// Parses a command-line duration [s] in `(0, max_s]`, for clap's `value_parser`: the error
/// names the range, and clap turns it into a usage error (exit 2).
pub fn parse_seconds(text: &str, max_s: f64) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("must be a number of seconds, got {text:?}"))?;
    if value.is_finite() && value > 0.0 && value <= max_s {
        Ok(value)
    } else {
        Err(format!("must be in (0, {max_s}] s, got {text}"))
    }
}
