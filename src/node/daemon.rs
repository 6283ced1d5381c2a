//! The controller process: contract + periodic loop + control cycle + recorder, wired together.
//!
//! Set-up (allocating, logging) happens before the loop; the loop itself only receives, steps,
//! publishes, hands a fixed-size record to the recorder ring and updates counters. Every way out
//! of the loop publishes `TORQUE_OFF` before anything else, then logs the stop (an event in the
//! controller log naming the cause and the cycle, and one for the torque-off), then finalises
//! the log.
//!
//! Start-up: a drive that reports latched faults in its first state (typically
//! `WATCHDOG_TRIPPED` left by a previous controller that was killed) gets one explicit
//! `FAULT_RESET` from this new session before anything is enabled; if the faults stay latched
//! the run does not start ([`ControllerError::FaultNotCleared`]). Faults during a run are never
//! reset: they stop it.
//!
//! A drive that stops in order (its last state carries `STOPPING` and no fault bit) ends the run
//! in order too ([`StopCause::DriveStopped`], exit 0).
//!
//! The drive's description: after the drive's first state and before the first command the
//! controller reads the drive's [`DriveDescription`]. An invalid one is
//! [`ControllerError::Description`]; one that contradicts the config (dof, joint names, period)
//! is [`ControllerError::DriveMismatch`], listing every difference; `--fast` against a
//! free-running drive is [`ControllerError::FastNeedsLockstep`]. No command is sent in these
//! cases. The time base is the drive's clock: with a lockstep drive trajectory time counts
//! commands, with a free-running one loop slots, whatever the config's `[plant] clock` says; the
//! log's stored config carries the drive's clock (what report, plot and replay read) and the
//! description's fields as `drive_*` metadata.
//!
//! Two pacing modes:
//! - real time: the loop sleeps to absolute 1 kHz deadlines ([`MonotonicClock`]); a state that has
//!   not arrived by the slot is a stale cycle (counted, nothing recomputed, no command sent);
//! - fast (`halc launch --fast`): no sleeping ([`NoSleepClock`]); each cycle waits (event wake-up,
//!   bounded) for the drive's answer to the previous command, so a lockstep plant sets the pace.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use serde::Serialize;
use thiserror::Error;

use super::change_desk::ChangeDesk;
use super::change_inbox::{change_channel, ChangeInbox};
use super::control_loop::{LoopParts, LoopRun};
use super::ctl_server::{spawn_ctl_server, CtlContext};
use super::cycle::ControlCycle;
use super::drive_check::{check_drive, DriveMismatch};
use super::live_parameters::LiveParameters;
use super::stop::StopCause;
use crate::contract::{
    cleanup_dead_nodes, ContractOpenError, ContractReceiveError, ContractSendError,
    ContractWaitError, ControllerEndpoint, DescriptionError, DriveClock, DriveDescription,
    JointState, StatusWord, TorqueCommand,
};
use crate::control::LawConfigError;
use crate::experiment::{plant_clock, recorder_options, rt_settings, Experiment};
use crate::live::{LiveError, LiveHandle, LiveOptions, LiveServer, LiveStats, ParameterStore};
use crate::record::{
    tap_channels, ControllerCycleRecord, EventCode, EventRecord, LogLayout, RecordStats,
    RecordWriteError, RecordWriter, Recorder, RunMetadata, Severity,
};
use crate::rt::{
    apply_rt_settings, prefault_stack, spawn_status_reporter, LoopSettings, LoopSettingsError,
    MonotonicClock, NoSleepClock, PeriodicLoop, RtObtained, RtSetupError, StatusCounters,
    TimingSummary, DEFAULT_PREFAULT_STACK_BYTES,
};
use crate::summary::{RunSummary, SummaryBuilder};

/// How a controller run is set up.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    /// The experiment (validated config and the objects built from it).
    pub experiment: Experiment,
    /// The resolved config as TOML, stored in the log.
    pub config_toml: String,
    /// Where to write the controller's MCAP log (`None`: no recording).
    pub log_path: Option<PathBuf>,
    /// The live view (`None`: off). Fed by the record writer thread, with or without a log.
    pub live: Option<LiveOptions>,
    /// Fast mode: no sleeping, the lockstep drive sets the pace.
    pub fast: bool,
    /// How long to wait for the drive's services and its first state.
    pub drive_timeout: Duration,
    /// Whether to log a status line about once per `status_interval_s`.
    pub status_line: bool,
    /// Called on the loop thread after every cycle with its record (monitoring and tests, e.g.
    /// counting allocations between two cycles). Must not block or allocate.
    pub cycle_hook: Option<fn(&ControllerCycleRecord)>,
}

/// What a controller run produced: the `halc sim` summary plus the loop's timing figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerReport {
    /// The per-period summary (same computation as `halc sim`).
    #[serde(flatten)]
    pub summary: RunSummary,
    /// The loop's timing figures.
    pub timing: TimingSummary,
    /// Why the run ended.
    pub stop: StopCause,
    /// Records the recorder ring had to drop (0 in a healthy run).
    pub record_drops: u64,
    /// The controller log, if one was written.
    pub log_path: Option<PathBuf>,
    /// The live view's figures (clients, their drops), if it was on. The copy in the log's
    /// `halc.final` summary is taken when the loop has ended; this one when the server stopped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveStats>,
}

/// Why a controller run could not start or finish.
#[derive(Debug, Error)]
pub enum ControllerError {
    /// SIGINT / SIGTERM arrived while waiting for the drive or its first state: a clean stop
    /// before anything was commanded (the binaries exit 0).
    #[error(
        "stopped by signal while waiting for the drive of robot `{robot}`, before any command"
    )]
    StoppedBeforeStart {
        /// Robot name.
        robot: String,
    },
    /// The law could not be built from the config.
    #[error("controller: {0}")]
    Law(#[from] LawConfigError),
    /// The loop settings were refused.
    #[error("loop: {0}")]
    Loop(#[from] LoopSettingsError),
    /// The drive's services could not be opened (or were never created).
    #[error(transparent)]
    Contract(#[from] ContractOpenError),
    /// The drive never announced its first state.
    #[error(
        "the drive of robot `{robot}` opened its services but sent no joint state within {waited_ms} ms"
    )]
    NoFirstState {
        /// Robot name.
        robot: String,
        /// How long we waited [ms].
        waited_ms: u128,
    },
    /// The drive's first state has latched faults that a `FAULT_RESET` did not clear.
    #[error(
        "the drive of robot `{robot}` keeps its latched faults {names} (status {status:#06x}) \
         after a FAULT_RESET: clear the fault at the drive (restart plant-sim) and run again"
    )]
    FaultNotCleared {
        /// Robot name.
        robot: String,
        /// The status word after the reset.
        status: StatusWord,
        /// The names of the fault bits.
        names: String,
    },
    /// The drive's description could not be read.
    #[error("cannot read the description of the drive of robot `{robot}`: {source}")]
    ReadDescription {
        /// Robot name.
        robot: String,
        /// The contract's error.
        source: ContractReceiveError,
    },
    /// The drive's description is invalid (names the field).
    #[error("the drive of robot `{robot}` published an invalid description: {source}")]
    Description {
        /// Robot name.
        robot: String,
        /// What is wrong.
        source: DescriptionError,
    },
    /// The drive's description contradicts the config (dof, joint names, period).
    #[error(transparent)]
    DriveMismatch(#[from] DriveMismatch),
    /// `--fast` against a free-running drive: fast mode waits for a lockstep drive's answer.
    #[error(
        "--fast needs a lockstep drive, but the drive '{drive}' of robot `{robot}` is \
         free-running (it ticks on its own clock every {period_ns} ns): run without --fast"
    )]
    FastNeedsLockstep {
        /// Robot name.
        robot: String,
        /// The drive's name.
        drive: String,
        /// The drive's period [ns].
        period_ns: u64,
    },
    /// Waiting for the first state failed.
    #[error("waiting for the drive's first state: {0}")]
    Wait(#[from] ContractWaitError),
    /// Publishing the final torque-off failed.
    #[error("publishing torque-off: {0}")]
    Send(#[from] ContractSendError),
    /// A required RT setting was refused.
    #[error(transparent)]
    Rt(#[from] RtSetupError),
    /// The log could not be created or finalised.
    #[error("controller log: {0}")]
    Record(#[from] RecordWriteError),
    /// The live view could not start (its address is in use, say).
    #[error(transparent)]
    Live(#[from] LiveError),
}

/// Runs the controller until the configured duration is done, `stop` is set, or a fault.
///
/// Returns the report for every run that reached the loop (its `stop` says how it ended);
/// `Err` only for set-up failures and for a log that could not be finalised.
pub fn run_controller(
    opts: &ControllerOptions,
    stop: &AtomicBool,
) -> Result<ControllerReport, ControllerError> {
    run_controller_with_changes(opts, stop, None)
}

/// [`run_controller`] applying the changes handed to `changes` at cycle starts (the other end,
/// a [`super::ChangeSender`], prepares them against the same experiment).
pub fn run_controller_with_changes(
    opts: &ControllerOptions,
    stop: &AtomicBool,
    mut changes: Option<ChangeInbox>,
) -> Result<ControllerReport, ControllerError> {
    let robot = opts.experiment.config.robot.name.as_str();
    let settings = opts.experiment.loop_settings()?;
    // Bind first: an address in use fails before anything waits or is commanded.
    let live = opts.live.as_ref().map(LiveServer::bind).transpose()?;

    // Set-up that allocates, spawns and logs: all before the loop.
    match cleanup_dead_nodes() {
        Ok(report) => tracing::debug!(?report, "iceoryx2 dead-node clean-up"),
        Err(e) => tracing::warn!("iceoryx2 dead-node clean-up failed: {e}"),
    }
    tracing::info!(
        robot,
        "waiting up to {:?} for the drive",
        opts.drive_timeout
    );
    let mut endpoint = wait_for_drive(robot, opts.drive_timeout, stop)?;
    let first = wait_for_first_state(&mut endpoint, robot, opts.drive_timeout, stop)?;
    // The drive wrote its description before this state: read it before the first command.
    let description =
        endpoint
            .description()
            .map_err(|source| ControllerError::ReadDescription {
                robot: robot.to_owned(),
                source,
            })?;
    let experiment = &drive_experiment(opts, &description)?;
    let config = &experiment.config;
    let mut cycle = ControlCycle::new(experiment)?;
    tracing::info!(
        robot,
        seq = first.seq,
        status = format_args!("{:#06x}", first.status),
        drive = %description,
        "drive announced its description and first state"
    );
    let counters = StatusCounters::with_user_label("max_abs_error_last_1s_rad");
    // The run's change path (unless the caller hands changes in itself): `halc ctl` and the
    // live view's parameter panel both go through it.
    let (mut changes, desk) = match changes.take() {
        Some(inbox) => (Some(inbox), None),
        None => {
            let (sender, inbox) = change_channel();
            let desk = ChangeDesk::new(experiment, sender, counters.clone());
            (Some(inbox), Some(desk))
        }
    };
    let (mut recorder, writer, live) = if opts.log_path.is_some() || live.is_some() {
        let parameters = desk
            .clone()
            .map(|d| Box::new(LiveParameters::new(d)) as Box<dyn ParameterStore>);
        let (rec, handle, live) = spawn_recorder(opts, experiment, &description, live, parameters)?;
        (Some(rec), Some(handle), live)
    } else {
        (None, None, None)
    };
    let first = if first.status.intersects(StatusWord::FAULT_MASK) {
        reset_latched_faults(
            robot,
            &mut endpoint,
            &mut cycle,
            &mut recorder,
            first,
            opts.drive_timeout,
        )?
    } else {
        first
    };

    // The `halc ctl` server on the run's change path: spawned before the loop thread takes its
    // RT class, so it keeps the normal one. Without it the live view's panel still changes.
    let ctl_server = desk.and_then(|desk| {
        let context = CtlContext {
            experiment: experiment.clone(),
            desk,
            counters: counters.clone(),
            drops: recorder.as_ref().map(Recorder::drop_counter),
            recording: opts.log_path.is_some(),
        };
        spawn_ctl_server(robot, context)
            .map_err(|e| tracing::warn!(robot, "no `halc ctl` service for this run: {e}"))
            .ok()
    });

    let rt = apply_rt_settings(&rt_settings(&config.rt))?;
    prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);

    let reporter = if opts.status_line {
        // Validated (at most an hour); saturating rather than panicking all the same.
        let interval = Duration::try_from_secs_f64(config.control_loop.status_interval_s)
            .unwrap_or(Duration::MAX);
        spawn_status_reporter(counters.clone(), interval, "controller").ok()
    } else {
        None
    };
    let mut summary = SummaryBuilder::for_trajectory(
        &experiment.trajectory,
        &experiment.joint_names(),
        config.controller.kind,
        config.run.duration_s,
    );
    let run = LoopRun {
        cycles: experiment.cycles(),
        state_timeout: u64::from(config.control_loop.state_timeout_cycles),
        dt_s: experiment.dt_s(),
        fast: opts.fast,
        counters: &counters,
        stop,
        hook: opts.cycle_hook,
    };
    let mut parts = LoopParts {
        cycle: &mut cycle,
        endpoint: &mut endpoint,
        recorder: &mut recorder,
        summary: &mut summary,
        changes: changes.as_mut(),
    };
    let (outcome, timing, end_k) = if opts.fast {
        let mut lp = PeriodicLoop::new(NoSleepClock, settings)?;
        let outcome = run.drive(&mut lp, &mut parts, first);
        (outcome, lp.summary(rt), lp.next_k())
    } else {
        let clock = MonotonicClock::with_spin_tail_ns(settings.spin_tail_ns);
        let mut lp = PeriodicLoop::new(clock, settings)?;
        // Phase: wake half a period after the drive's ticks (its states' stamps), so a
        // free-running drive's newest state is fresh at our slot and our command reaches it
        // before its next tick. For a lockstep drive the phase does not matter.
        let now = crate::rt::monotonic_now_ns();
        let origin = first.stamp_ns.wrapping_add(settings.period_ns / 2);
        lp.start_at(crate::rt::align_up_ns(now, origin, settings.period_ns));
        let outcome = run.drive(&mut lp, &mut parts, first);
        (outcome, lp.summary(rt), lp.next_k())
    };
    // The safe command first, before any logging or file work.
    let mut torque_off = cycle.torque_off(outcome.last_seq);
    torque_off.stamp_ns = crate::rt::monotonic_now_ns();
    let sent = endpoint.publish_command(&torque_off);
    if let Some(reporter) = reporter {
        reporter.stop();
    }
    if let Some(server) = ctl_server {
        server.stop();
    }
    let stop_cause = outcome.cause;
    if let Some(rec) = recorder.as_mut() {
        if sent.is_ok() {
            // `/controller/torque_command` holds what was sent, ending with this torque-off
            // (as the slot after the last one run, so it never shares a cycle with a record).
            rec.push_waiting(cycle.final_command_record(end_k, &torque_off));
        }
        let k = stop_cause.cycle().unwrap_or(outcome.next_k);
        record_stop(rec, &stop_cause, k, &torque_off, &sent);
    }
    if let StopCause::Fault { k, .. }
    | StopCause::Misses { k, .. }
    | StopCause::StateTimeout { k, .. }
    | StopCause::Recording { k }
    | StopCause::Ipc { k, .. } = &stop_cause
    {
        tracing::error!(cycle = k, "controller stopping: {}", stop_cause.describe());
    }
    if let (Some(k), Some(kind)) = (outcome.fault_t_cycle, stop_cause.fault_kind()) {
        summary.set_fault(kind, k as f64 * experiment.dt_s(), stop_cause.describe());
    }
    // The controller never knows the arm's true parameters (a real drive has none to tell).
    let run_summary = summary.finish(cycle.theta_hat().as_slice(), &[]);
    let record_drops = recorder.as_ref().map_or(0, |r| r.dropped().total());
    let mut report = ControllerReport {
        summary: run_summary,
        timing,
        stop: stop_cause,
        record_drops,
        log_path: opts.log_path.clone(),
        live: live.as_ref().map(LiveHandle::stats),
    };
    drop(recorder);
    if let Some(writer) = writer {
        let json = serde_json::to_string(&report).ok();
        let stats: RecordStats = writer.finish(json)?;
        report.record_drops = stats.dropped.total();
    }
    // After the writer: the run's last messages (the stop events) have been handed over.
    report.live = live.map(LiveHandle::finish);
    sent?;
    Ok(report)
}

/// The two events that end every controller log: the cause, then the torque-off. After the loop,
/// so the pushes may wait: the stop must reach the log.
fn record_stop(
    rec: &mut Recorder<ControllerCycleRecord>,
    cause: &StopCause,
    k: u64,
    torque_off: &TorqueCommand,
    sent: &Result<(), ContractSendError>,
) {
    let now = crate::rt::monotonic_now_ns();
    let (code, sev) = cause.event();
    rec.push_event_waiting(EventRecord::new(now, k, code, sev, &cause.event_text()));
    let (text, sev) = match sent {
        Ok(()) => (
            format!(
                "torque-off sent: command {} answers state {}",
                torque_off.seq, torque_off.answers_seq
            ),
            Severity::Info,
        ),
        Err(e) => (format!("torque-off NOT sent: {e}"), Severity::Fault),
    };
    rec.push_event_waiting(EventRecord::new(now, k, EventCode::Other, sev, &text));
}

/// One explicit `FAULT_RESET` for faults latched before this run, then the drive's next state.
fn reset_latched_faults(
    robot: &str,
    endpoint: &mut ControllerEndpoint,
    cycle: &mut ControlCycle,
    recorder: &mut Option<Recorder<ControllerCycleRecord>>,
    first: JointState,
    timeout: Duration,
) -> Result<JointState, ControllerError> {
    let names = (first.status.faults() | first.status.rejections()).names();
    tracing::warn!(
        robot,
        seq = first.seq,
        "the drive has latched faults {names} from before this run; sending one FAULT_RESET"
    );
    if let Some(rec) = recorder.as_mut() {
        rec.push_event(EventRecord::new(
            crate::rt::monotonic_now_ns(),
            0,
            EventCode::FaultReset,
            Severity::Warning,
            &format!("start-up: drive had latched {names}; FAULT_RESET sent"),
        ));
    }
    let mut reset = cycle.fault_reset(first.seq);
    reset.stamp_ns = crate::rt::monotonic_now_ns();
    endpoint.publish_command(&reset)?;
    // The state that answers the reset: a free-running drive may publish one or more states
    // from ticks that had not received it yet (their `last_command_seq` is an earlier
    // command's, possibly an earlier run's, whose numbers may be higher).
    let deadline = Instant::now() + timeout;
    let next = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let state =
            endpoint
                .wait_for_state(left)?
                .ok_or_else(|| ControllerError::NoFirstState {
                    robot: robot.to_owned(),
                    waited_ms: timeout.as_millis(),
                })?;
        if state.last_command_seq == reset.seq || left.is_zero() {
            break state;
        }
    };
    if next.status.intersects(StatusWord::FAULT_MASK) {
        let torque_off = cycle.torque_off(next.seq);
        let _ = endpoint.publish_command(&torque_off);
        return Err(ControllerError::FaultNotCleared {
            robot: robot.to_owned(),
            status: next.status,
            names: (next.status.faults() | next.status.rejections()).names(),
        });
    }
    tracing::info!(robot, seq = next.seq, "drive faults cleared");
    Ok(next)
}

/// The experiment this run executes against the drive of `description`: the configured one,
/// with the drive's clock as the time base. Refuses an invalid description, one that
/// contradicts the config, and `--fast` against a free-running drive; nothing has been sent to
/// the drive when it does.
fn drive_experiment(
    opts: &ControllerOptions,
    description: &DriveDescription,
) -> Result<Experiment, ControllerError> {
    let configured = &opts.experiment;
    let robot = &configured.config.robot.name;
    description
        .validate()
        .map_err(|source| ControllerError::Description {
            robot: robot.clone(),
            source,
        })?;
    check_drive(description, &configured.config)?;
    let clock = description.clock().unwrap_or(DriveClock::Lockstep);
    if opts.fast && clock == DriveClock::FreeRunning {
        return Err(ControllerError::FastNeedsLockstep {
            robot: robot.clone(),
            drive: description.drive_name().to_owned(),
            period_ns: description.period_ns,
        });
    }
    let mut experiment = configured.clone();
    let drive_clock = plant_clock(clock);
    if experiment.config.plant.clock != drive_clock {
        tracing::warn!(
            robot = %robot,
            "the drive is {clock}, the config's plant.clock says {:?}: the controller takes \
             its time base from the drive (trajectory time counts {})",
            experiment.config.plant.clock,
            match clock {
                DriveClock::Lockstep => "commands",
                DriveClock::FreeRunning => "loop slots",
            }
        );
        experiment.config.plant.clock = drive_clock;
    }
    Ok(experiment)
}

/// The record writer: the log at `opts.log_path` (if set) and the live view's tap (if `live`),
/// or a writer that only feeds the tap.
fn spawn_recorder(
    opts: &ControllerOptions,
    experiment: &Experiment,
    description: &DriveDescription,
    live: Option<LiveServer>,
    parameters: Option<Box<dyn ParameterStore>>,
) -> Result<
    (
        Recorder<ControllerCycleRecord>,
        crate::record::WriterHandle,
        Option<LiveHandle>,
    ),
    ControllerError,
> {
    let layout = LogLayout::new(experiment.dof(), experiment.parameter_count())
        .expect("validated configs fit the record capacities");
    // The stored config is the one in effect: if the drive's clock is not the config's, it
    // carries the drive's, the time base every reader of the log (report, plot, replay) uses.
    let config_toml = if experiment.config.plant.clock == opts.experiment.config.plant.clock {
        opts.config_toml.clone()
    } else {
        experiment
            .config
            .to_toml_string()
            .unwrap_or_else(|_| opts.config_toml.clone())
    };
    let mut meta = RunMetadata::of_config(&experiment.config, config_toml, layout);
    meta.extra.insert(
        "mode".into(),
        if opts.fast { "fast" } else { "realtime" }.into(),
    );
    let clock = description.clock().unwrap_or(DriveClock::Lockstep);
    meta.extra.extend([
        ("drive".to_owned(), description.to_string()),
        ("drive_name".to_owned(), description.drive_name().to_owned()),
        ("drive_clock".to_owned(), clock.as_str().to_owned()),
        (
            "drive_period_ns".to_owned(),
            description.period_ns.to_string(),
        ),
        (
            "drive_watchdog_ms".to_owned(),
            description.watchdog_ms.to_string(),
        ),
    ]);
    let options = recorder_options(&experiment.config.record);
    let (tap, live) = match live {
        Some(server) => {
            let info = [
                ("robot", experiment.config.robot.name.as_str()),
                ("role", "controller"),
                ("drive", description.drive_name()),
            ];
            let (tap, handle) = server.start(
                tap_channels::<ControllerCycleRecord>(layout),
                parameters,
                info.into_iter()
                    .map(|(k, v)| (k.to_owned(), v.to_owned()))
                    .collect(),
            )?;
            (Some(tap), Some(handle))
        }
        None => (None, None),
    };
    let (recorder, writer) = RecordWriter::spawn_with_tap::<ControllerCycleRecord>(
        opts.log_path.as_deref(),
        options,
        meta,
        tap,
    )?;
    Ok((recorder, writer, live))
}

/// The default log file of a controller run in `dir` with file stem `stem`.
pub fn controller_log_path(dir: &Path, stem: &str) -> PathBuf {
    dir.join(format!("{stem}-controller.mcap"))
}

/// The settings a run will use, for display before it starts.
pub fn describe_settings(settings: &LoopSettings, rt: &RtObtained) -> String {
    format!(
        "{} Hz, deadline {} us, max {} consecutive misses, rt {:?}",
        settings.rate_hz(),
        settings.deadline_ns / 1_000,
        settings.max_consecutive_misses,
        rt
    )
}

/// How often the start-up waits look at the stop flag.
const START_SLICE: Duration = Duration::from_millis(20);

fn stopped(stop: &AtomicBool, robot: &str) -> Result<(), ControllerError> {
    if stop.load(std::sync::atomic::Ordering::Relaxed) {
        Err(ControllerError::StoppedBeforeStart {
            robot: robot.to_owned(),
        })
    } else {
        Ok(())
    }
}

/// [`ControllerEndpoint::wait_for_drive`] in slices, so that a requested stop ends the wait.
fn wait_for_drive(
    robot: &str,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<ControllerEndpoint, ControllerError> {
    let start = std::time::Instant::now();
    loop {
        stopped(stop, robot)?;
        let left = timeout.saturating_sub(start.elapsed());
        match ControllerEndpoint::wait_for_drive(robot, left.min(START_SLICE)) {
            Ok(endpoint) => return Ok(endpoint),
            Err(
                ContractOpenError::DriveNotFound { .. } | ContractOpenError::NoDescription { .. },
            ) if start.elapsed() < timeout => {}
            Err(ContractOpenError::DriveNotFound { robot, .. }) => {
                let waited_ms = start.elapsed().as_millis() as u64;
                return Err(ContractOpenError::DriveNotFound { robot, waited_ms }.into());
            }
            Err(ContractOpenError::NoDescription { robot, .. }) => {
                let waited_ms = start.elapsed().as_millis() as u64;
                return Err(ContractOpenError::NoDescription { robot, waited_ms }.into());
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// The drive's first state, waited for in slices: a signal (an interrupted wait, then the stop
/// flag) ends the wait as a clean stop.
fn wait_for_first_state(
    endpoint: &mut ControllerEndpoint,
    robot: &str,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<JointState, ControllerError> {
    let start = std::time::Instant::now();
    loop {
        stopped(stop, robot)?;
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Err(ControllerError::NoFirstState {
                robot: robot.to_owned(),
                waited_ms: timeout.as_millis(),
            });
        }
        match endpoint.wait_for_state(left.min(START_SLICE)) {
            Ok(Some(state)) => return Ok(state),
            // The flag is set by the signal thread a moment after the wait returns.
            Ok(None) | Err(ContractWaitError::Interrupted) => {}
            Err(e) => return Err(e.into()),
        }
    }
}
