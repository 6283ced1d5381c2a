//! Loop wake-up lateness: halc's [`PeriodicLoop`] against `cyclictest` (rt-tests), at the same
//! interval, `SCHED_FIFO` priority, CPU and sample count, run one after the other.
//!
//! Both loops do nothing but wake up. The compared figure is cyclictest's: the wake time minus
//! the time the wake-up was *due*. For halc that is `lateness + skipped_before * period`
//! (cyclictest, like halc, skips the intervals a long stall has passed and measures the stall
//! once, on the next wake-up); halc's own `lateness_ns` (against the slot it runs, always below
//! one period) is reported next to it.
//!
//! cyclictest runs with `--default-system` (it does not set `/dev/cpu_dma_latency`), so that both
//! loops see the same system; an extra run with cyclictest's own tuning shows what that setting
//! is worth on the machine.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use halc::rt::{
    apply_rt_settings, prefault_stack, LoopSettings, LoopStats, MonotonicClock, PeriodicLoop,
    RtObtained, RtSettings, RtSetupError, SchedPolicy, DEFAULT_PREFAULT_STACK_BYTES,
};
use serde::Serialize;
use thiserror::Error;

use super::dist::Distribution;

/// How the two loops are run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatenessSetup {
    /// Interval [us].
    pub interval_us: u64,
    /// Wake-ups measured per loop.
    pub samples: u64,
    /// `SCHED_FIFO` priority of both loops.
    pub priority: i32,
    /// The CPU both loops are pinned to.
    pub cpu: usize,
}

/// halc's loop: the compared distribution, its own lateness and its counters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HalcLoopRun {
    /// Wake minus due time (cyclictest's figure) [us].
    pub wake_vs_due: Distribution,
    /// halc's `lateness` (wake minus the start of the slot it runs) [us].
    pub lateness: Distribution,
    /// Slots skipped.
    pub skipped: u64,
    /// Longest stall (skipped slots plus lateness) [us].
    pub max_stall_us: f64,
    /// RT settings obtained.
    pub rt: RtObtained,
    /// Wall time of the run [s].
    pub wall_s: f64,
}

/// One cyclictest run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CyclictestRun {
    /// The command line.
    pub command: String,
    /// Its latencies [us].
    pub latency: Distribution,
    /// Wall time of the run [s].
    pub wall_s: f64,
}

/// Why the lateness measurement failed.
#[derive(Debug, Error)]
pub enum LatenessError {
    /// The loop settings were refused.
    #[error("loop settings: {0}")]
    Loop(#[from] halc::rt::LoopSettingsError),
    /// A required RT setting was refused (none is required here; kept for completeness).
    #[error("RT set-up: {0}")]
    Rt(#[from] RtSetupError),
    /// The measuring thread could not be started.
    #[error("cannot start the loop thread: {0}")]
    Thread(std::io::Error),
    /// The measuring thread panicked.
    #[error("the loop thread panicked")]
    Panicked,
}

/// Runs halc's periodic loop on its own thread (`SCHED_FIFO`, pinned, memory locked) for
/// `setup.samples` cycles, doing nothing between wake-up and completion.
pub fn run_halc_loop(setup: &LatenessSetup) -> Result<HalcLoopRun, LatenessError> {
    let settings = LoopSettings {
        // A host stall must be measured, not end the run.
        max_consecutive_misses: u32::MAX,
        ..LoopSettings::for_rate_hz(1e6 / setup.interval_us as f64)?
    };
    let setup = *setup;
    let handle = std::thread::Builder::new()
        .name("bench-loop".into())
        .spawn(move || -> Result<HalcLoopRun, LatenessError> {
            let rt = apply_rt_settings(&RtSettings {
                scheduler: SchedPolicy::Fifo,
                priority: setup.priority,
                lock_memory: true,
                cpu: Some(setup.cpu),
                timer_slack_ns: Some(1),
                ..RtSettings::default()
            })?;
            prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
            let n = setup.samples as usize;
            let mut due = vec![0u64; n];
            let mut late = vec![0u64; n];
            let mut lp = PeriodicLoop::new(MonotonicClock::new(), settings)?;
            let period = settings.period_ns;
            let started = Instant::now();
            lp.start();
            for i in 0..n {
                let tick = lp.next_tick();
                let t = match lp.complete(&tick, lp.now_ns()) {
                    Ok(t) => t,
                    Err(fault) => fault.timing,
                };
                due[i] = t.lateness_ns + t.skipped_before * period;
                late[i] = t.lateness_ns;
            }
            let wall_s = started.elapsed().as_secs_f64();
            let stats: &LoopStats = lp.stats();
            Ok(HalcLoopRun {
                wake_vs_due: Distribution::from_ns(&mut due),
                lateness: Distribution::from_ns(&mut late),
                skipped: stats.skipped(),
                max_stall_us: stats.max_stall_ns() as f64 / 1e3,
                rt,
                wall_s,
            })
        })
        .map_err(LatenessError::Thread)?;
    handle.join().map_err(|_| LatenessError::Panicked)?
}

/// The `cyclictest` executable on `PATH`, if installed.
pub fn find_cyclictest() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join("cyclictest"))
        .find(|p| p.is_file())
}

/// Parses cyclictest's verbose (`-v`) lines `thread: cycle: latency` into latencies [ns]
/// (the run uses `-N`, so the values are nanoseconds).
pub fn parse_cyclictest_verbose(text: &str) -> Vec<u64> {
    text.lines()
        .filter_map(|line| {
            let mut parts = line.split(':').map(str::trim);
            let (thread, cycle, value) = (parts.next()?, parts.next()?, parts.next()?);
            if parts.next().is_some() {
                return None;
            }
            thread.parse::<u64>().ok()?;
            cycle.parse::<u64>().ok()?;
            value.parse::<u64>().ok()
        })
        .collect()
}

/// Runs cyclictest with the same interval, priority, CPU and sample count; `tuned` leaves its
/// own system tuning on (it then holds `/dev/cpu_dma_latency` at 0 while it runs). `Err` is a
/// note saying why there is no figure.
pub fn run_cyclictest(
    exe: &std::path::Path,
    setup: &LatenessSetup,
    tuned: bool,
) -> Result<CyclictestRun, String> {
    let mut cmd = Command::new(exe);
    cmd.args([
        "-m".to_owned(),
        format!("-p{}", setup.priority),
        format!("-i{}", setup.interval_us),
        "-d0".to_owned(),
        "-t1".to_owned(),
        format!("-a{}", setup.cpu),
        format!("-l{}", setup.samples),
        "-N".to_owned(),
        "-v".to_owned(),
    ]);
    if !tuned {
        cmd.arg("--default-system");
    }
    let command = format!(
        "{} {}",
        exe.display(),
        cmd.get_args()
            .map(|a| a.to_string_lossy().into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    );
    let started = Instant::now();
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run `{command}`: {e}"))?;
    let wall_s = started.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let mut values = parse_cyclictest_verbose(&stdout);
    if !out.status.success() || values.is_empty() {
        return Err(format!(
            "`{command}` exited with {} and {} samples: {}",
            out.status,
            values.len(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(CyclictestRun {
        command,
        latency: Distribution::from_ns(&mut values),
        wall_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_verbose_lines_parse_and_headers_are_ignored() {
        let text = "Max CPUs = 2\nThread 0 Interval: 1000\n       0:       0:   20715\n\
                    0:1:12\n# /dev/cpu_dma_latency set to 0us\n       0:       2:   2484865\n";
        assert_eq!(parse_cyclictest_verbose(text), [20_715, 12, 2_484_865]);
    }
}
