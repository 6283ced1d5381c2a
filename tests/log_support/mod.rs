//! Shared helpers of the log-consumer tests (`report_log`, `plot_log`, `cli_logs`): paper
//! experiments and controller logs written through the real recorder by `write_sim_log`, kept
//! under Cargo's per-target temporary directory.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use halc::config::{Config, Overrides};
use halc::control::ControllerKind;
use halc::experiment::Experiment;
use halc::record::{
    cycle_flags, ControllerCycleRecord, EventCode, EventRecord, LogLayout, RecordStats,
    RecordWriteError, RecordWriter, Recorder, RecorderOptions, RunMetadata, Severity,
};
use halc::rt::{CycleTiming, LoopStats, RtObtained};
use halc::sim::{run_sim, SimCycle, SimError, SimOutcome};
use halc::summary::RunSummary;
use halc_tools::report::RunReport;
use thiserror::Error;

/// The paper experiment with `kind` for `duration_s` [s].
pub fn paper(kind: ControllerKind, duration_s: f64) -> Experiment {
    let config = Config::paper_default()
        .with_overrides(&Overrides {
            controller: Some(kind),
            duration_s: Some(duration_s),
        })
        .expect("paper overrides are valid");
    Experiment::new(&config).expect("the paper experiment builds")
}

/// The paper experiment from edited TOML: `edit` rewrites the resolved paper config text.
pub fn paper_edited(edit: impl Fn(String) -> String) -> Experiment {
    let text = edit(Config::paper_default().to_toml_string().unwrap());
    let config = Config::from_toml_str(&text, "edited paper config").expect("edited config");
    Experiment::new(&config).expect("the edited experiment builds")
}

/// A fresh directory `<CARGO_TARGET_TMPDIR>/<name>`, emptied first.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the sim log of `experiment` to `dir/<file>`.
pub fn sim_log(
    experiment: &Experiment,
    dir: &Path,
    file: &str,
    write_final_summary: bool,
) -> (PathBuf, SimLog) {
    let path = dir.join(file);
    let options = SimLogOptions {
        write_final_summary,
        ..SimLogOptions::default()
    };
    let log = write_sim_log_with(experiment, &path, &options).expect("the sim log is written");
    (path, log)
}

/// Copies the first `fraction` of `src`'s bytes to `dst` (a log cut off as by a crash).
pub fn truncated_copy(src: &Path, dst: &Path, fraction: f64) -> u64 {
    let bytes = std::fs::read(src).unwrap();
    let n = (bytes.len() as f64 * fraction) as usize;
    std::fs::write(dst, &bytes[..n]).unwrap();
    n as u64
}

/// Writes a small plant log (`steps` steps, commands every step) to `path`.
pub fn plant_log(path: &Path, steps: u64) {
    use halc::record::{LogLayout, PlantCycleRecord, RecordWriter, RecorderOptions, RunMetadata};
    let meta = RunMetadata::new(
        Config::paper_default().to_toml_string().unwrap(),
        LogLayout {
            dof: 2,
            n_params: 0,
        },
    );
    let (mut rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(path, RecorderOptions::default(), meta).unwrap();
    for seq in 0..steps {
        let mut s = PlantCycleRecord::zeroed(2);
        s.seq = seq;
        s.stamp_ns = 1_000_000_000 + seq * 1_000_000;
        s.wake_ns = s.stamp_ns;
        s.fresh_command = true;
        assert!(rec.push_waiting(s));
    }
    handle.finish(None).unwrap();
}

// ----- controller logs of in-process sim runs, with synthetic loop timing -----

/// Why a sim log could not be written.
#[derive(Debug, Error)]
pub enum SimLogError {
    /// The sim could not start.
    #[error("cannot run the sim: {0}")]
    Sim(#[from] SimError),
    /// The config could not be serialised for the log.
    #[error("cannot serialise the config: {0}")]
    ConfigToml(#[from] toml::ser::Error),
    /// The recorder failed.
    #[error(transparent)]
    Record(#[from] RecordWriteError),
    /// The run report could not be serialised.
    #[error("cannot serialise the run report: {0}")]
    Json(#[from] serde_json::Error),
    /// The recorder dropped records (the writer thread failed).
    #[error("the recorder dropped {cycles} cycle records and {events} events")]
    Dropped {
        /// Cycle records dropped.
        cycles: u64,
        /// Events dropped.
        events: u64,
    },
}

/// How [`write_sim_log_with`] ends the log.
#[derive(Debug, Clone, PartialEq)]
pub struct SimLogOptions {
    /// Write the run report as the `halc.final` summary (as the daemon does at a normal end).
    pub write_final_summary: bool,
    /// Recorder settings.
    pub recorder: RecorderOptions,
    /// Monotonic time of slot 0 of the synthetic timing [ns].
    pub t0_ns: u64,
}

impl Default for SimLogOptions {
    fn default() -> Self {
        Self {
            write_final_summary: true,
            recorder: RecorderOptions::default(),
            t0_ns: 1_000_000_000,
        }
    }
}

/// What [`write_sim_log`] ran and wrote.
#[derive(Debug, Clone)]
pub struct SimLog {
    /// The sim's outcome (its `summary` is `run_sim`'s).
    pub outcome: SimOutcome,
    /// The report the run would print (`launch --json`): the sim summary plus the timing
    /// summarised live, cycle by cycle, as the loop does.
    pub report: RunReport,
    /// The synthetic timing of every cycle, in order.
    pub timings: Vec<CycleTiming>,
    /// What the recorder wrote.
    pub stats: RecordStats,
}

/// Runs `experiment` in-process and records every cycle to a controller log at `path`, with the
/// run report as the final summary. See [`write_sim_log_with`].
pub fn write_sim_log(experiment: &Experiment, path: &Path) -> Result<SimLog, SimLogError> {
    write_sim_log_with(experiment, path, &SimLogOptions::default())
}

/// Runs `experiment` in-process ([`run_sim`]) and pushes one [`ControllerCycleRecord`] per cycle
/// through the real [`RecordWriter`] (waiting for ring space, so nothing is dropped). Loop timing
/// is synthetic but plausible and deterministic: slots every period from `t0_ns`, lateness
/// 20-50 us with rare spikes, compute 8-20 us, deadline and `LATE` flags from the configured
/// deadline. A fault is logged as a fault event `<kind>: <message>`.
pub fn write_sim_log_with(
    experiment: &Experiment,
    path: &Path,
    options: &SimLogOptions,
) -> Result<SimLog, SimLogError> {
    let config = &experiment.config;
    let layout = LogLayout {
        dof: experiment.dof(),
        n_params: experiment.parameter_count(),
    };
    let mut meta = RunMetadata::new(config.to_toml_string()?, layout);
    let rt = RtObtained::current();
    meta.rt_obtained_json = serde_json::to_string(&rt)?;
    meta.extra
        .insert("source".to_string(), "in-process sim".to_string());
    let (mut recorder, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(path, options.recorder.clone(), meta)?;

    let period_ns = config.control_loop.period_ns;
    let deadline_ns = config.control_loop.deadline_ns();
    let total = experiment.cycles();
    let mut stats = LoopStats::new(period_ns);
    let mut timings = Vec::with_capacity(total as usize);
    let t0_ns = options.t0_ns;
    let mut observer = |c: &SimCycle<'_>| {
        let timing = synthetic_timing(c.k, t0_ns, period_ns, deadline_ns);
        stats.record_cycle(&timing);
        timings.push(timing);
        // The daemon's record of the cycle, stamped with the synthetic timing as the daemon
        // stamps its own.
        let mut record = *c.record();
        record.set_timing(&timing, deadline_ns);
        record.state_stamp_ns = timing.slot_start_ns;
        record.command_stamp_ns = timing.publish_ns;
        if c.k + 1 == total {
            record.flags |= cycle_flags::LAST;
        }
        wait_for_space(&recorder);
        recorder.push(record);
    };
    let outcome = run_sim(experiment, &mut observer)?;
    if let Some(fault) = &outcome.fault {
        let stamp = t0_ns + fault.k * period_ns;
        let text = format!("{}: {}", fault.kind(), fault.stop);
        wait_for_space(&recorder);
        recorder.push_event(EventRecord::new(
            stamp,
            fault.k,
            EventCode::ControlFault,
            Severity::Fault,
            &text,
        ));
    }
    // The log is a controller's log: like the daemon, it reports no true parameters.
    let report = RunReport {
        summary: RunSummary {
            theta_true: Vec::new(),
            ..outcome.summary.clone()
        },
        timing: Some(stats.summary(rt)),
        changes: Vec::new(),
    };
    let dropped = recorder.dropped();
    let final_json = if options.write_final_summary {
        Some(serde_json::to_string(&report)?)
    } else {
        None
    };
    let record_stats = handle.finish(final_json)?;
    if dropped.total() > 0 {
        return Err(SimLogError::Dropped {
            cycles: dropped.cycles,
            events: dropped.events,
        });
    }
    Ok(SimLog {
        outcome,
        report,
        timings,
        stats: record_stats,
    })
}

fn wait_for_space<R: Copy + Send + 'static>(recorder: &Recorder<R>) {
    while recorder.free_slots() == 0 {
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}

/// Deterministic, plausible timing of cycle `k` (a hash of `k`, no state).
pub fn synthetic_timing(k: u64, t0_ns: u64, period_ns: u64, deadline_ns: u64) -> CycleTiming {
    // splitmix64 of k.
    let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    let slot_start_ns = t0_ns + k * period_ns;
    let mut lateness_ns = 20_000 + z % 30_000;
    match (z >> 32) % 2_000 {
        // Rare scheduling hiccups, a few of them past the deadline.
        0 => lateness_ns = deadline_ns.saturating_sub(5_000) + (z >> 20) % 20_000,
        1..=4 => lateness_ns = 150_000 + (z >> 20) % 200_000,
        _ => {}
    }
    let lateness_ns = lateness_ns.min(period_ns.saturating_sub(1));
    let compute_ns = 8_000 + (z >> 8) % 12_000;
    let wake_ns = slot_start_ns + lateness_ns;
    let publish_ns = wake_ns + compute_ns;
    CycleTiming {
        k,
        slot_start_ns,
        wake_ns,
        publish_ns,
        lateness_ns,
        compute_ns,
        deadline_met: publish_ns <= slot_start_ns + deadline_ns,
        skipped_before: 0,
        stale: false,
    }
}
