//! Real-time loop machinery: clocks (real, fake, no-sleep), the absolute-deadline periodic loop
//! with its skip rule and miss policy, timing statistics and the `"timing"` JSON summary, RT set-up
//! of the loop thread, and the non-blocking status hand-off.
//!
//! `rt` knows nothing of control, IPC or recording. A controller (or plant-sim's realtime clock)
//! drives it like this, doing its own work between the two calls:
//!
//! ```no_run
//! use halc::rt::*;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let obtained = apply_rt_settings(&RtSettings::default())?;
//! prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
//! let mut lp = PeriodicLoop::new(MonotonicClock::new(), LoopSettings::for_rate_hz(1000.0)?)?;
//! let status = StatusCounters::new();
//! let reporter = spawn_status_reporter(status.clone(), std::time::Duration::from_secs(1), "controller")?;
//! lp.start();
//! for _ in 0..1000 {
//!     let tick = lp.next_tick();
//!     // ... take the newest state (lp.note_stale() if it is old), compute for slot tick.k,
//!     //     publish the torque ...
//!     let timing = lp.complete(&tick, lp.now_ns())?; // Err(MissFault): torque off and stop
//!     status.publish(lp.stats(), &timing);
//! }
//! reporter.stop();
//! println!("{}", serde_json::to_string(&lp.summary(obtained))?);
//! # Ok(()) }
//! ```

mod clock;
mod miss_policy;
mod periodic;
mod setup;
mod stats;
mod status;

pub use clock::{monotonic_now_ns, Clock, FakeClock, MonotonicClock, NoSleepClock, WakeDelayFn};
pub use miss_policy::MissFault;
pub use periodic::{
    align_up_ns, CycleTiming, LoopSettings, LoopSettingsError, PeriodicLoop, Tick,
    DEFAULT_MAX_CONSECUTIVE_MISSES, MAX_PERIOD_NS, MIN_PERIOD_NS,
};
pub use setup::{
    apply_rt_settings, prefault_stack, set_normal_priority, RtObtained, RtSettings, RtSetupError,
    SchedPolicy, DEFAULT_PREFAULT_STACK_BYTES,
};
pub use stats::{
    LoopStats, Percentiles, TimingSummary, HISTOGRAM_HIGH_NS, HISTOGRAM_LOW_NS, HISTOGRAM_SIGFIG,
};
pub use status::{spawn_status_reporter, StatusCounters, StatusReporter, StatusSnapshot};
