//! `halc report`: the run summary and timing figures rebuilt from a log, with the same code that
//! produced them live.
//!
//! From a controller log, [`report_log`] rebuilds
//! - the per-period summary with [`SummaryBuilder::for_trajectory`] (the code of `halc sim` and of
//!   the daemon), over the trajectory of the config stored in the log (via [`Config::from_toml_str`]
//!   and [`Experiment::new`]), fed one sample per recorded cycle that [`counts_in_summary`];
//! - the `"timing"` object with [`LoopStats::record_cycle`] over the [`CycleTiming`] of every
//!   recorded cycle ([`ControllerCycleRecord::timing`]) and [`LoopStats::summary`] with the RT settings stored in the
//!   log's metadata.
//!
//! The result is a [`RunReport`], the object `halc launch --json` prints. Two values cannot be
//! recomputed from the cycles: the final parameter estimate (each record carries the estimate
//! *used* in its cycle, `theta_hat(k)`, not the one after the last update) and the fault. Both are
//! taken from the `halc.final` summary when the log has one; otherwise the estimate of the last
//! recorded cycle is used and the fault comes from the first fault event, each with a warning.
//! A fault event's text is read as `<kind>: <message>` when it starts with a snake_case kind (the
//! form the tests' sim logs use, `tests/log_support/`), else the kind is the event code's name.
//!
//! A plant log gives [`PlantFigures`] (steps, commands, missed commands, watchdog trips).

use std::fmt;
use std::path::{Path, PathBuf};

use halc::change::{AppliedChange, ChangeBuilder};
use halc::contract::StatusWord;
use halc::record::{
    clock_mode, cycle_flags, ControllerCycleRecord, EventCode, EventRecord, LogConfigError,
    LogReader, PlantCycleRecord, ReadReport, RecordReadError, Role, Severity,
};
use halc::rt::{LoopStats, Percentiles, RtObtained, TimingSummary};
use halc::summary::{CycleSample, FaultSummary, RunSummary, SummaryBuilder};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The run summary with its timing figures: what `halc launch --json` and `halc report --json`
/// print. `halc sim --json` prints the same object without `"timing"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// The per-period summary (its keys are flattened into this object).
    #[serde(flatten)]
    pub summary: RunSummary,
    /// The loop timing figures; absent for an in-process sim.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<TimingSummary>,
    /// The parameter changes applied during the run, one entry per key (absent: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<ChangeMark>,
}

/// One key of an applied change, as the report marks it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeMark {
    /// The change's id.
    pub id: u64,
    /// Where it came from.
    pub source: String,
    /// The loop cycle it was applied before.
    pub cycle: u64,
    /// Trajectory time it was applied at [s].
    pub t_s: f64,
    /// The key.
    pub key: String,
    /// The value before.
    pub old_value: String,
    /// The value set.
    pub new_value: String,
    /// A trajectory key's switch time [s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub switch_at_s: Option<f64>,
}

impl ChangeMark {
    /// The marks of `changes`, one per key.
    pub fn of(changes: &[AppliedChange]) -> Vec<ChangeMark> {
        changes
            .iter()
            .flat_map(|c| {
                c.entries.iter().map(|e| ChangeMark {
                    id: c.id,
                    source: c.source.as_str().to_owned(),
                    cycle: c.applied.cycle,
                    t_s: c.applied.t_s,
                    key: e.key.clone(),
                    old_value: e.old.clone(),
                    new_value: e.new.clone(),
                    switch_at_s: e.switch_at_s,
                })
            })
            .collect()
    }
}

/// Why a log could not be reported on.
#[derive(Debug, Error)]
pub enum ReportError {
    /// The log could not be read at all (missing, empty, not MCAP, foreign, destroyed).
    #[error(transparent)]
    Read(#[from] RecordReadError),
    /// The log's config, or the experiment for its arrays, cannot be had.
    #[error("{0}")]
    LogConfig(#[from] LogConfigError),
    /// The log holds no complete cycle.
    #[error("{path}: the log holds no complete cycle, nothing to report")]
    NoCycles {
        /// The log.
        path: PathBuf,
    },
    /// The log's recorded changes cannot be applied to its config.
    #[error("{path}: {message}")]
    Changes {
        /// The log.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// The report of one log.
#[derive(Debug, Clone, PartialEq)]
pub enum LogReport {
    /// A controller log: the run summary and timing.
    Controller(ControllerLogReport),
    /// A plant log: the plant's figures.
    Plant(PlantLogReport),
}

impl LogReport {
    /// What was missing or odd in the log, one line each (empty for a complete, clean log).
    pub fn warnings(&self) -> &[String] {
        match self {
            LogReport::Controller(r) => &r.warnings,
            LogReport::Plant(r) => &r.warnings,
        }
    }

    /// The JSON of `halc report --json`: the [`RunReport`] or the [`PlantFigures`].
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        match self {
            LogReport::Controller(r) => serde_json::to_string(&r.report),
            LogReport::Plant(r) => serde_json::to_string(&r.figures),
        }
    }
}

impl fmt::Display for LogReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogReport::Controller(r) => write!(f, "{}", r.report),
            LogReport::Plant(r) => write!(f, "{}", r.figures),
        }
    }
}

/// The report of a controller log.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerLogReport {
    /// The summary and timing, as `halc launch --json` printed them.
    pub report: RunReport,
    /// The log was finalised.
    pub complete: bool,
    /// What was missing or odd (from the reader and from this report).
    pub warnings: Vec<String>,
}

/// The report of a plant log.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantLogReport {
    /// The figures.
    pub figures: PlantFigures,
    /// The log was finalised.
    pub complete: bool,
    /// What was missing or odd.
    pub warnings: Vec<String>,
}

/// What a plant log shows (`halc report` on a plant log).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantFigures {
    /// Always `"plant"`.
    pub role: String,
    /// `"lockstep"` or `"realtime"` (of the first step).
    pub clock_mode: String,
    /// Steps (periods) recorded.
    pub steps: u64,
    /// Sequence numbers of the first and last recorded steps.
    pub seq_range: [u64; 2],
    /// Steps missing inside that range.
    pub missing_steps: u64,
    /// Span of the recorded stamps [s].
    pub duration_s: f64,
    /// Steps that received a fresh command.
    pub commands: u64,
    /// Steps after the first command that received no fresh command.
    pub missed_commands: u64,
    /// Times the command watchdog tripped (rising edges of the watchdog status bit).
    pub watchdog_trips: u64,
    /// Steps with a latched fault bit (watchdog, rejected command, drive fault).
    pub fault_steps: u64,
    /// Steps whose command was clamped to the torque limit.
    pub clamped_steps: u64,
    /// Events of severity warning.
    pub warning_events: u64,
    /// Events of severity fault.
    pub fault_events: u64,
    /// Step lateness against the plant's clock [us] (0 in lockstep).
    pub lateness_us: Percentiles,
}

/// Reads the log at `path` and reports on it (see the module docs).
pub fn report_log(path: impl AsRef<Path>) -> Result<LogReport, ReportError> {
    let log = LogReader::open(path)?;
    report_reader(&log)
}

/// Reports on a log already read.
pub fn report_reader(log: &LogReader) -> Result<LogReport, ReportError> {
    match log.role() {
        Role::Controller => controller_report(log).map(LogReport::Controller),
        Role::Plant => plant_report(log).map(LogReport::Plant),
    }
}

/// The reader's warnings as lines, with a line for suppressed ones and for a crashed file.
pub fn read_warnings(report: &ReadReport) -> Vec<String> {
    let mut out = report.warnings.clone();
    if report.warnings_suppressed > 0 {
        out.push(format!(
            "{} further warnings suppressed",
            report.warnings_suppressed
        ));
    }
    if report.incomplete_cycles > 0 {
        out.push(format!(
            "{} cycles were only partly recorded and are left out",
            report.incomplete_cycles
        ));
    }
    if !report.gaps.is_empty() {
        let missing: u64 = report.gaps.iter().map(|(a, b)| b - a + 1).sum();
        out.push(format!(
            "{missing} cycles missing in {} gaps (first: {}..={})",
            report.gaps.len(),
            report.gaps[0].0,
            report.gaps[0].1
        ));
    }
    out
}

/// The cycles that enter the per-period summary: those the control law produced, i.e. all but
/// the torque-off cycles after a fault ([`cycle_flags::FAULT`]), the move to the start
/// ([`cycle_flags::APPROACH`]) and the stale cycles that computed nothing
/// ([`cycle_flags::STALE`]).
pub fn counts_in_summary(record: &ControllerCycleRecord) -> bool {
    record.flags & (cycle_flags::FAULT | cycle_flags::APPROACH | cycle_flags::STALE) == 0
}

/// A record's values as a summary sample (borrowing its first `dof` entries).
/// `k_tracking` is its trajectory cycle index (see [`halc::node::ControlCycle`]'s time base).
pub fn cycle_sample(record: &ControllerCycleRecord, k_tracking: u64, dt_s: f64) -> CycleSample<'_> {
    let n = usize::from(record.dof);
    CycleSample {
        k: k_tracking,
        t_s: k_tracking as f64 * dt_s,
        error: &record.error[..n],
        u_a: &record.u_a[..n],
        u_l: &record.u_l[..n],
        u_pd: &record.u_pd[..n],
    }
}

fn controller_report(log: &LogReader) -> Result<ControllerLogReport, ReportError> {
    let path = log.path().to_path_buf();
    let experiment = log.experiment(None)?;
    let params = experiment.parameter_count();
    if log.cycle_count() == 0 {
        return Err(ReportError::NoCycles { path });
    }
    let mut warnings = read_warnings(log.report());
    let config = &experiment.config;
    let dt_s = experiment.dt_s();

    // The period windows of the trajectory the run ended with: a recorded switch replaced the
    // windows after it, as the live summary did (those before it are the same).
    let changes_error = |message: String| ReportError::Changes {
        path: path.clone(),
        message,
    };
    let changes =
        AppliedChange::from_records(log.changes()).map_err(|e| changes_error(e.to_string()))?;
    let mut change_builder = ChangeBuilder::new(&experiment);
    for change in &changes {
        change_builder
            .apply_recorded(change)
            .map_err(|e| changes_error(format!("recorded change {}: {e}", change.id)))?;
    }
    let mut builder = SummaryBuilder::for_trajectory(
        change_builder.trajectory(),
        &experiment.joint_names(),
        config.controller.kind,
        config.run.duration_s,
    );
    let mut stats = LoopStats::new(config.control_loop.period_ns);
    let mut refused = 0u64;
    let mut last_theta: Option<[f64; halc::record::MAX_PARAMS]> = None;
    // The same time base as the live control cycle: with a lockstep drive trajectory time
    // counts the cycles that computed a command, otherwise loop slots.
    let lockstep = config.plant.clock == halc::config::PlantClock::Lockstep;
    let mut control_k = 0u64;
    let mut first_tracking: Option<u64> = None;
    // Streamed through the builder one record at a time, as the live run fed it.
    for record in log.controller_cycles_iter()? {
        let record = &record?;
        stats.record_cycle(&record.timing());
        let k_time = if lockstep { control_k } else { record.cycle };
        if record.flags & cycle_flags::STALE == 0 {
            control_k += 1;
        }
        if !counts_in_summary(record) {
            continue;
        }
        let k_tracking = k_time - *first_tracking.get_or_insert(k_time);
        match builder.push(&cycle_sample(record, k_tracking, dt_s)) {
            Ok(()) => last_theta = Some(record.theta_hat),
            Err(e) => {
                if refused == 0 {
                    warnings.push(format!("cycle left out of the summary: {e}"));
                }
                refused += 1;
            }
        }
    }
    if refused > 1 {
        warnings.push(format!(
            "{refused} cycles in all lie outside the stored run and are left out of the summary"
        ));
    }

    let final_summary = final_summary(log, &mut warnings);
    let fault = match &final_summary {
        Some(s) => s.fault.clone(),
        None => fault_from_events(log.events(), dt_s),
    };
    if let Some(f) = fault {
        builder.set_fault_summary(f);
    }
    let theta_hat: Vec<f64> = match final_summary.as_ref().and_then(|s| s.theta_hat.clone()) {
        Some(theta) if theta.len() == params => theta,
        _ => {
            warnings.push(
                "no final summary: theta_hat is the estimate used in the last recorded cycle, \
                 one update before the final one"
                    .to_string(),
            );
            last_theta.map(|t| t[..params].to_vec()).unwrap_or_default()
        }
    };
    // A controller log is the controller's view: it never knows the arm's true parameters.
    let summary = builder.finish(&theta_hat, &[]);

    let rt = match final_summary
        .as_ref()
        .and_then(|f| f.timing.as_ref())
        .and_then(|t| t.rt)
    {
        Some(rt) => rt,
        None => rt_obtained(log, &mut warnings),
    };
    let report = RunReport {
        summary,
        timing: Some(stats.summary(rt)),
        changes: ChangeMark::of(&changes),
    };
    Ok(ControllerLogReport {
        report,
        complete: log.report().complete,
        warnings,
    })
}

/// The parts of the `halc.final` summary JSON that the report takes over.
#[derive(Deserialize)]
struct FinalSummaryParts {
    fault: Option<FaultSummary>,
    theta_hat: Option<Vec<f64>>,
    timing: Option<FinalTiming>,
}

/// The RT settings the live loop obtained, as its final summary states them (the run
/// metadata is written before the RT set-up, so it cannot know them).
#[derive(Deserialize)]
struct FinalTiming {
    rt: Option<RtObtained>,
}

fn final_summary(log: &LogReader, warnings: &mut Vec<String>) -> Option<FinalSummaryParts> {
    match log.summary_json() {
        Some(text) => match serde_json::from_str::<FinalSummaryParts>(text) {
            Ok(parts) => Some(parts),
            Err(e) => {
                warnings.push(format!("the final summary is unreadable ({e}); ignored"));
                None
            }
        },
        None => {
            warnings.push(if log.report().complete {
                "the log has no final summary (the run did not end normally)".to_string()
            } else {
                "the log was not finalised: no final summary, drop counts or index".to_string()
            });
            None
        }
    }
}

fn rt_obtained(log: &LogReader, warnings: &mut Vec<String>) -> RtObtained {
    let text = log.run_info().map(|r| r.rt_obtained_json.as_str());
    match text.map(serde_json::from_str::<RtObtained>) {
        Some(Ok(rt)) => rt,
        _ => {
            warnings.push(
                "the log does not say which RT settings were obtained; reported as defaults"
                    .to_string(),
            );
            RtObtained::default()
        }
    }
}

/// The first fault event as a fault summary (see the module docs for how its text is read).
pub fn fault_from_events(events: &[EventRecord], dt_s: f64) -> Option<FaultSummary> {
    let ev = events
        .iter()
        .find(|e| e.severity() == Some(Severity::Fault))?;
    let text = ev.text();
    let (kind, message) = match text.split_once(": ") {
        Some((kind, rest))
            if !kind.is_empty()
                && kind
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b == b'_' || b.is_ascii_digit()) =>
        {
            (kind.to_string(), rest.to_string())
        }
        _ => (
            ev.code()
                .unwrap_or(EventCode::Other)
                .name()
                .to_ascii_lowercase(),
            text.to_string(),
        ),
    };
    Some(FaultSummary {
        kind,
        t_s: ev.cycle as f64 * dt_s,
        message,
    })
}

fn plant_report(log: &LogReader) -> Result<PlantLogReport, ReportError> {
    let path = log.path().to_path_buf();
    if log.cycle_count() == 0 {
        return Err(ReportError::NoCycles { path });
    }
    let mut warnings = read_warnings(log.report());
    if !log.report().complete {
        warnings.push("the log was not finalised (the plant did not stop normally)".to_string());
    }
    let period_ns = match log.stored_config() {
        Ok(c) => c.control_loop.period_ns,
        Err(e) => {
            warnings.push(format!("{e}; lateness histogram assumes a 1 ms period"));
            1_000_000
        }
    };
    let mut commands = 0;
    let mut missed = 0;
    let mut trips = 0;
    let mut fault_steps = 0;
    let mut clamped = 0;
    let mut seen_command = false;
    let mut tripped = false;
    let mut stats = LoopStats::new(period_ns);
    let mut steps = 0u64;
    let mut first_last: Option<(PlantCycleRecord, PlantCycleRecord)> = None;
    for s in log.plant_cycles_iter()? {
        let s = s?;
        steps += 1;
        match &mut first_last {
            None => first_last = Some((s, s)),
            Some((_, last)) => *last = s,
        }
        let s = &s;
        if s.fresh_command {
            commands += 1;
            seen_command = true;
        } else if seen_command {
            missed += 1;
        }
        let trip = s.status.intersects(StatusWord::WATCHDOG_TRIPPED);
        if trip && !tripped {
            trips += 1;
        }
        tripped = trip;
        fault_steps += u64::from(s.status.intersects(StatusWord::FAULT_MASK));
        clamped += u64::from(s.status.intersects(StatusWord::TORQUE_CLAMPED));
        stats.record_cycle(&s.timing());
    }
    let Some((first, last)) = first_last else {
        return Err(ReportError::NoCycles { path });
    };
    let span = (last.seq - first.seq + 1).max(steps);
    let count = |sev: Severity| {
        log.events()
            .iter()
            .filter(|e| e.severity() == Some(sev))
            .count() as u64
    };
    let figures = PlantFigures {
        role: Role::Plant.as_str().to_string(),
        clock_mode: match first.clock_mode {
            clock_mode::LOCKSTEP => "lockstep",
            clock_mode::REALTIME => "realtime",
            _ => "unknown",
        }
        .to_string(),
        steps,
        seq_range: [first.seq, last.seq],
        missing_steps: span - steps,
        duration_s: last.stamp_ns.saturating_sub(first.stamp_ns) as f64 / 1e9,
        commands,
        missed_commands: missed,
        watchdog_trips: trips,
        fault_steps,
        clamped_steps: clamped,
        warning_events: count(Severity::Warning),
        fault_events: count(Severity::Fault),
        lateness_us: stats.lateness_us(),
    };
    Ok(PlantLogReport {
        figures,
        complete: log.report().complete,
        warnings,
    })
}

// ----- text output -----

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.summary;
        writeln!(
            f,
            "controller {}: {} cycles of {} ms (run of {} s)",
            s.controller,
            s.cycles,
            s.period_s * 1e3,
            s.duration_s
        )?;
        match &s.fault {
            Some(fault) => writeln!(
                f,
                "fault: {} at t = {} s: {}",
                fault.kind, fault.t_s, fault.message
            )?,
            None => writeln!(f, "fault: none")?,
        }
        for joint in &s.joints {
            writeln!(f, "\n{}", joint.name)?;
            writeln!(
                f,
                "  {:>15}  {:>12}  {:>12}  {:>12}  {:>12}  {:>12}",
                "period [s]",
                "max|e| [rad]",
                "rms e [rad]",
                "rms U_a [Nm]",
                "rms U_l [Nm]",
                "rms U_pd [Nm]"
            )?;
            for p in &joint.periods {
                writeln!(
                    f,
                    "  {:>15}  {:>12.4e}  {:>12.4e}  {:>12.4}  {:>12.4}  {:>12.4}",
                    format!("{:.3}-{:.3}", p.start_s, p.end_s),
                    p.max_abs_error,
                    p.rms_error,
                    p.rms_u_adaptive,
                    p.rms_u_learning,
                    p.rms_u_pd
                )?;
                // The table splits after the period a change falls in.
                for c in self
                    .changes
                    .iter()
                    .filter(|c| p.start_s <= c.t_s && c.t_s < p.end_s)
                {
                    writeln!(f, "  {}", change_line(c))?;
                }
            }
        }
        writeln!(f, "\ntheta_hat  {}", vector(&s.theta_hat))?;
        writeln!(f, "theta_true {}", vector(&s.theta_true))?;
        if let Some(t) = &self.timing {
            writeln!(
                f,
                "\ntiming: {} Hz, {} cycles, {} skipped, {} deadline misses, {} stale",
                t.rate_hz, t.cycles, t.skipped, t.deadline_misses, t.stale
            )?;
            writeln!(f, "  lateness [us]  {}", percentiles(&t.lateness_us))?;
            writeln!(f, "  compute  [us]  {}", percentiles(&t.compute_us))?;
            let rt = &t.rt;
            writeln!(
                f,
                "  rt: {:?} priority {}, memory {}, cpu {}, timer slack {} ns",
                rt.policy,
                rt.priority,
                if rt.locked { "locked" } else { "not locked" },
                rt.cpu.map_or("any".to_string(), |c| c.to_string()),
                rt.timer_slack_ns
            )?;
        }
        Ok(())
    }
}

/// `-- change 1 (ctl) at t = 20.000 s (cycle 20000): controller.k = [3.5, 3.5] (was [3.0, 3.0])`
fn change_line(c: &ChangeMark) -> String {
    let switch = c
        .switch_at_s
        .map_or_else(String::new, |t| format!(", switching at {t:.3} s"));
    format!(
        "-- change {} ({}) at t = {:.3} s (cycle {}): {} = {} (was {}){switch}",
        c.id, c.source, c.t_s, c.cycle, c.key, c.new_value, c.old_value
    )
}

fn vector(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", parts.join(", "))
}

fn percentiles(p: &Percentiles) -> String {
    format!(
        "p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
        p.p50, p.p99, p.p999, p.max
    )
}

impl fmt::Display for PlantFigures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "plant log ({}): {} steps (seq {}..={}, {} missing) over {:.3} s",
            self.clock_mode,
            self.steps,
            self.seq_range[0],
            self.seq_range[1],
            self.missing_steps,
            self.duration_s
        )?;
        writeln!(
            f,
            "commands: {} received, {} missed after the first",
            self.commands, self.missed_commands
        )?;
        writeln!(
            f,
            "watchdog trips: {}, steps with a fault bit: {}, clamped steps: {}",
            self.watchdog_trips, self.fault_steps, self.clamped_steps
        )?;
        writeln!(
            f,
            "events: {} warnings, {} faults",
            self.warning_events, self.fault_events
        )?;
        writeln!(f, "lateness [us]  {}", percentiles(&self.lateness_us))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_report_without_timing_serialises_as_the_bare_summary_and_round_trips() {
        let summary = halc::summary::SummaryBuilder::new(
            halc::control::ControllerKind::Pd,
            1e-3,
            1.0,
            vec![],
        )
        .finish(&[1.0], &[2.0]);
        let bare = RunReport {
            summary: summary.clone(),
            timing: None,
            changes: Vec::new(),
        };
        assert_eq!(
            serde_json::to_value(&bare).unwrap(),
            serde_json::to_value(&summary).unwrap()
        );
        let timed = RunReport {
            summary,
            timing: Some(LoopStats::new(1_000_000).summary(RtObtained::default())),
            changes: Vec::new(),
        };
        let text = serde_json::to_string(&timed).unwrap();
        assert!(text.contains("\"timing\":{\"rate_hz\":1000"), "{text}");
        assert_eq!(serde_json::from_str::<RunReport>(&text).unwrap(), timed);
    }

    #[test]
    fn a_fault_event_text_with_a_kind_prefix_gives_that_kind() {
        let ev =
            |text: &str| EventRecord::new(5, 1500, EventCode::StateTimeout, Severity::Fault, text);
        let info = EventRecord::new(1, 2, EventCode::StopRequested, Severity::Info, "x: y");
        let f = fault_from_events(&[info, ev("tracking_error: joint 0 too far")], 1e-3).unwrap();
        assert_eq!(f.kind, "tracking_error");
        assert_eq!(f.message, "joint 0 too far");
        assert_eq!(f.t_s, 1.5);
        let f = fault_from_events(&[ev("No state for 50 cycles: stop")], 1e-3).unwrap();
        assert_eq!(f.kind, "state_timeout");
        assert_eq!(f.message, "No state for 50 cycles: stop");
        assert_eq!(fault_from_events(&[info], 1e-3), None);
    }
}
