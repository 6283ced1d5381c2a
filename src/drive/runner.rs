//! The drive runner: serves any [`Drive`] as a drive process, the one serving loop that
//! plant-sim and the drive bridges share.
//!
//! [`run_drive`] owns everything around the [`DriveServer`] that does not depend on the
//! hardware: the contract endpoint (publishing the drive's [`DriveDescription`] before the first
//! state), serving lockstep or free-running as the description's clock says, RT set-up of the
//! serving thread, the MCAP log of every published period, events, the status line, the stop
//! conditions and the orderly stop. It returns a [`RunnerReport`]. [`install_stop_signals`]
//! gives a drive binary the stop flag and the signal handling plant-sim has.
//!
//! # Sequence
//! 1. Open the drive endpoint of `robot` with the description (dead iceoryx2 nodes are cleaned
//!    first; a live second drive for the same robot is [`RunnerError::Endpoint`] naming the
//!    robot and its pid, before any log file is created).
//! 2. Start the status reporter (a normal thread, before the RT set-up so it does not inherit
//!    `SCHED_FIFO`), apply the RT settings (refusals are warnings unless required), start the
//!    MCAP recorder (its writer thread resets itself to normal priority).
//! 3. Serve, on the calling thread, until the stop flag is set, `max_periods` periods are done,
//!    or (with [`RunnerOptions::stop_when_controller_leaves`]) the controller's command writer
//!    is gone:
//!    - [`DriveClock::Lockstep`]: [`DriveServer::lockstep_step`] with a
//!      [`REPUBLISH_INTERVAL_MS`] bounded wait, so the stop flag and the watchdog are checked at
//!      least that often and the newest state is republished while no command comes. Each
//!      command advances exactly one period and the new state is published at once.
//!    - [`DriveClock::FreeRunning`]: a [`PeriodicLoop`] on [`MonotonicClock`] at the drive's
//!      period; each tick [`DriveServer::tick`] applies the newest command or holds the previous
//!      one (zero-order hold, counted as a missed period), advances one period and publishes.
//! 4. [`DriveServer::shutdown`]: torque off, one last state with `STOPPING`; finish the log with
//!    the [`RunnerSummary`] JSON in its `halc.final` record.
//!
//! # The log
//! One [`PlantCycleRecord`] per published state with a new `seq` other than state 0: one per
//! period advanced, plus (lockstep only) the state published when the watchdog trips, which
//! advances nothing, plus the final `STOPPING | TORQUE_OFF | DISABLED` state of an orderly stop.
//! Events: start, watchdog trips, command rejections (with the reason), the first clamped
//! torque, fault resets, drive faults (with the code), stop.
//!
//! Nothing in the serving loop allocates, locks or logs: records go through the wait-free ring,
//! the status line through [`StatusCounters`] (`tests/plant_no_alloc.rs` measures it).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use thiserror::Error;

use super::REPUBLISH_INTERVAL_MS;
use super::{Drive, DriveServer, DriveServerError, DriveServerStats, LockstepOutcome};
use crate::contract::{
    cleanup_dead_nodes, monotonic_now_ns, ContractOpenError, DriveClock, DriveDescription,
    DriveEndpoint, StatusWord,
};
use crate::live::{LiveError, LiveHandle, LiveOptions, LiveServer, LiveStats};
use crate::record::{
    clock_mode, tap_channels, EventCode, EventRecord, FieldbusCycle, LogFileError, LogLayout,
    PlantCycleRecord, RecordStats, RecordWriteError, RecordWriter, Recorder, RecorderOptions,
    RunMetadata, Severity, WriterHandle, EVENT_TEXT_CAPACITY,
};
use crate::rt::{
    apply_rt_settings, prefault_stack, spawn_status_reporter, CycleTiming, LoopSettings,
    LoopSettingsError, LoopStats, MonotonicClock, PeriodicLoop, RtObtained, RtSettings,
    RtSetupError, StatusCounters, TimingSummary, DEFAULT_PREFAULT_STACK_BYTES,
};

/// Longest wait for a command in lockstep before the stop flag, the watchdog and the idle
/// republication are checked.
pub const LOCKSTEP_POLL: Duration = Duration::from_millis(REPUBLISH_INTERVAL_MS);

/// The MCAP log of a drive process.
#[derive(Debug, Clone)]
pub struct DriveLog {
    /// The file to write (its directory is created if needed).
    pub path: PathBuf,
    /// Chunking, sync interval, ring capacity, rotation.
    pub recorder: RecorderOptions,
    /// The resolved configuration as text, stored in the log's metadata and attachment.
    pub config_toml: String,
    /// Further `halc.run` metadata entries (the runner adds robot, drive, clock, period,
    /// watchdog and pid).
    pub extra: BTreeMap<String, String>,
    /// The URDF files the configuration read ([`crate::config::Config::urdf_files`]), attached
    /// to the log with their exact text.
    pub urdfs: Vec<crate::config::UrdfFile>,
}

/// How [`run_drive`] serves.
#[derive(Debug, Clone)]
pub struct RunnerOptions {
    /// Robot name: the services are `halc/<robot>/...`.
    pub robot: String,
    /// Name of the drive process in its log lines and status line, e.g. `"plant-sim"`.
    pub label: String,
    /// RT set-up of the serving thread.
    pub rt: RtSettings,
    /// The MCAP log; `None`: no recording.
    pub log: Option<DriveLog>,
    /// The live view (`None`: off), fed by the record writer thread with or without a log.
    pub live: Option<LiveOptions>,
    /// Interval between status lines [s].
    pub status_interval: Duration,
    /// Stop (orderly) after this many periods; `None`: run until stopped.
    pub max_periods: Option<u64>,
    /// Stop (orderly) once a controller has sent commands and its command writer is gone. Off
    /// by default: like a real drive, a drive process runs until it is told to stop.
    pub stop_when_controller_leaves: bool,
    /// Test hook: called on the serving thread with `true` just before the serving loop and
    /// `false` just after it (before the shutdown), e.g. to count allocations in between.
    #[doc(hidden)]
    pub test_serving_hook: Option<fn(bool)>,
}

impl RunnerOptions {
    /// Options for `robot` with the default RT settings, no log, a status line every second,
    /// no period limit.
    pub fn new(robot: &str, label: &str) -> Self {
        Self {
            robot: robot.to_owned(),
            label: label.to_owned(),
            rt: RtSettings::default(),
            log: None,
            live: None,
            status_interval: Duration::from_secs(1),
            max_periods: None,
            stop_when_controller_leaves: false,
            test_serving_hook: None,
        }
    }
}

/// `<robot>-<UTC date>-<UTC time>`, e.g. `paper-arm-20240131-235959`.
pub fn default_log_stem(robot: &str) -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (y, mo, d) = civil_from_days((secs / 86_400) as i64);
    let t = secs % 86_400;
    format!(
        "{robot}-{y:04}{mo:02}{d:02}-{:02}{:02}{:02}",
        t / 3600,
        t / 60 % 60,
        t % 60
    )
}

/// Gregorian date of a day count since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// Why the runner stopped serving.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The stop flag was set (SIGINT / SIGTERM / SIGUSR1).
    Signal,
    /// `max_periods` periods were served.
    Duration,
    /// The controller's command writer disappeared (with `stop_when_controller_leaves`).
    ControllerLeft,
    /// Serving failed ([`RunnerError::Serve`]); torque was switched off all the same.
    Failed,
    /// The log's writer thread stopped (an I/O error, a panic): the drive stops rather than
    /// serve unrecorded, and the writer's error ends the run ([`RunnerError::Record`]).
    RecordingFailed,
}

/// The run summary: the report's figures and the JSON in the log's `halc.final`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunnerSummary {
    /// Robot name.
    pub robot: String,
    /// The drive's name (from its description).
    pub drive: String,
    /// The drive's clock (from its description).
    pub clock: DriveClock,
    /// Why the runner stopped.
    pub stop_reason: StopReason,
    /// Control period [ns].
    pub period_ns: u64,
    /// Periods advanced.
    pub periods: u64,
    /// Drive time, `periods * period` [s].
    pub simulated_s: f64,
    /// Wall time from the first state to the stop [s].
    pub elapsed_s: f64,
    /// Commands received (accepted or rejected).
    pub commands: u64,
    /// States published (handshake repetitions and idle republications included).
    pub states_published: u64,
    /// Free-running: periods without a fresh command (the previous torque was held).
    pub missed_periods: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Commands rejected (version, dof, mode, non-finite).
    pub rejected_commands: u64,
    /// Commands with at least one torque clamped.
    pub clamped_commands: u64,
    /// Successful fault resets.
    pub fault_resets: u64,
    /// Lockstep: repetitions of state 0 during the handshake.
    pub handshake_repeats: u64,
    /// Lockstep: republications of the newest state while idle.
    pub idle_republished: u64,
    /// Lockstep: commands that did not answer the last published state.
    pub out_of_sequence_commands: u64,
    /// Drive method calls that returned a fault.
    pub drive_faults: u64,
    /// Code of the last drive fault (0: none).
    pub last_drive_fault_code: u32,
    /// Per-period records dropped because the recording ring was full (0 in normal runs).
    pub dropped_cycles: u64,
    /// Event records dropped.
    pub dropped_events: u64,
    /// Timing of the periods: free-running, the loop's wake-up lateness and step time;
    /// lockstep, lateness 0 and the command-to-state turnaround as compute time.
    pub timing: TimingSummary,
    /// The live view's figures, if it was on (in the log: as at the stop; in the report: as
    /// when the server stopped).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveStats>,
}

/// What [`run_drive`] returns after an orderly stop.
#[derive(Debug, Clone)]
pub struct RunnerReport {
    /// The summary (also written to the log).
    pub summary: RunnerSummary,
    /// The log written, if recording was on.
    pub log_path: Option<PathBuf>,
    /// What the recorder wrote, if recording was on.
    pub record: Option<RecordStats>,
    /// The RT settings obtained for the serving thread.
    pub rt: RtObtained,
}

/// Why a drive could not be served or stopped on an error.
#[derive(Debug, Error)]
pub enum RunnerError {
    /// The drive services could not be opened (e.g. another drive for the robot runs).
    #[error("cannot open the drive services of robot '{robot}': {source}")]
    Endpoint {
        /// Robot name.
        robot: String,
        /// The contract's error.
        source: ContractOpenError,
    },
    /// The drive server refused the drive.
    #[error("cannot build the drive server: {0}")]
    Server(#[source] DriveServerError),
    /// Serving failed (publishing, receiving or waiting); torque was switched off and the log
    /// finalised before returning.
    #[error("the drive server failed after {periods} periods: {source}")]
    Serve {
        /// Periods advanced before the failure.
        periods: u64,
        /// The drive server's error.
        source: DriveServerError,
    },
    /// The free-running loop refused its settings.
    #[error("cannot set up the periodic loop: {0}")]
    Loop(#[source] LoopSettingsError),
    /// A required RT setting was refused.
    #[error("drive RT set-up: {0}")]
    Rt(#[source] RtSetupError),
    /// The log directory could not be created.
    #[error(transparent)]
    LogDir(LogFileError),
    /// The recorder could not start or finish the log.
    #[error("drive log: {0}")]
    Record(#[source] RecordWriteError),
    /// The status reporter thread could not be started.
    #[error("cannot start the status reporter: {0}")]
    StatusReporter(#[source] std::io::Error),
    /// The live view could not start (its address is in use, say).
    #[error(transparent)]
    Live(LiveError),
}

/// Serves `drive`, described by `description`, until `stop` is set (or the period limit / the
/// controller's exit, see [`RunnerOptions`]), then stops in order and returns the report. Runs
/// on the calling thread (the endpoint is not `Send`). See the module docs.
pub fn run_drive<D: Drive>(
    drive: D,
    description: &DriveDescription,
    opts: &RunnerOptions,
    stop: &AtomicBool,
) -> Result<RunnerReport, RunnerError> {
    let robot = opts.robot.clone();

    // 1. The endpoint first: a second drive for this robot fails before touching any file.
    match cleanup_dead_nodes() {
        Ok(report) if report.cleaned > 0 => {
            tracing::info!(cleaned = report.cleaned, "removed stale iceoryx2 nodes");
        }
        Ok(_) => {}
        Err(e) => tracing::warn!("cannot clean up dead iceoryx2 nodes: {e}"),
    }
    let endpoint =
        DriveEndpoint::create(&robot, description).map_err(|source| RunnerError::Endpoint {
            robot: robot.clone(),
            source,
        })?;
    let server = DriveServer::new(drive, endpoint).map_err(RunnerError::Server)?;
    // Bind before serving: an address in use fails before any state is published.
    let live = opts
        .live
        .as_ref()
        .map(LiveServer::bind)
        .transpose()
        .map_err(RunnerError::Live)?;
    let clock = server.clock();
    let period_ns = server.period_ns();

    let periodic = match clock {
        DriveClock::Lockstep => None,
        DriveClock::FreeRunning => {
            let settings = LoopSettings {
                period_ns,
                deadline_ns: period_ns,
                // A late drive is counted, never stopped: its time just lags.
                max_consecutive_misses: u32::MAX,
                spin_tail_ns: 0,
            };
            Some(PeriodicLoop::new(MonotonicClock::new(), settings).map_err(RunnerError::Loop)?)
        }
    };

    // 2. Status reporter (normal priority), RT set-up, recorder.
    let counters = StatusCounters::with_user_label("missed_periods");
    let reporter = spawn_status_reporter(counters.clone(), opts.status_interval, &opts.label)
        .map_err(RunnerError::StatusReporter)?;
    let shared = Arc::new(MonitorShared::default());
    let monitor = spawn_monitor(
        shared.clone(),
        opts.label.clone(),
        description.watchdog_ms,
        opts.stop_when_controller_leaves,
    )
    .map_err(RunnerError::StatusReporter)?;
    let rt = apply_rt_settings(&opts.rt).map_err(RunnerError::Rt)?;
    prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
    let (recorder, writer, live) = if opts.log.is_some() || live.is_some() {
        let (recorder, writer, live) =
            spawn_log(opts.log.as_ref(), live, description, &robot, &rt)?;
        (Some(recorder), Some(writer), live)
    } else {
        (None, None, None)
    };
    let log_path = opts.log.as_ref().map(|log| log.path.clone());
    tracing::info!(
        robot = %robot,
        drive = %description,
        log = %log_path.as_ref().map_or("off".into(), |p| p.display().to_string()),
        "{} serving; waiting for a controller (the newest state is repeated until a command comes)",
        opts.label
    );

    // 3. Serve.
    let mut serving = Serving {
        server,
        recorder,
        counters,
        stats: LoopStats::new(period_ns),
        clock_mode: match clock {
            DriveClock::Lockstep => clock_mode::LOCKSTEP,
            DriveClock::FreeRunning => clock_mode::REALTIME,
        },
        prev: DriveServerStats::default(),
        prev_status: StatusWord::EMPTY,
        clamp_reported: false,
        shared,
        max_periods: opts.max_periods,
        stop_when_controller_leaves: opts.stop_when_controller_leaves,
    };
    let started = Instant::now();
    let start_ns = monotonic_now_ns();
    serving.event(start_ns, EventCode::Other, Severity::Info, "drive started");
    if let Some(hook) = opts.test_serving_hook {
        hook(true);
    }
    let served = match periodic {
        None => serving.serve_lockstep(stop),
        Some(lp) => serving.serve_free_running(stop, lp),
    };
    if let Some(hook) = opts.test_serving_hook {
        hook(false);
    }

    // 4. Stop in order, whatever happened: torque off, STOPPING state, finalised log.
    let stop_ns = monotonic_now_ns();
    let faulted = matches!(served, Ok(StopReason::RecordingFailed));
    let shutdown = serving.server.shutdown(stop_ns, faulted);
    if shutdown.is_ok() {
        serving.record_state(false, stop_ns, 0);
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    serving.event(
        stop_ns,
        EventCode::StopRequested,
        Severity::Info,
        match &served {
            Ok(StopReason::Signal) => "stop requested (signal): torque off",
            Ok(StopReason::Duration) => "duration reached: torque off",
            Ok(StopReason::ControllerLeft) => "controller left: torque off",
            Ok(StopReason::RecordingFailed) => "the log's writer stopped: torque off",
            Ok(StopReason::Failed) | Err(_) => "serving failed: torque off",
        },
    );
    reporter.stop();
    monitor.stop();
    let dropped = serving
        .recorder
        .as_ref()
        .map(Recorder::dropped)
        .unwrap_or_default();
    let s = serving.server.stats();
    let mut summary = RunnerSummary {
        robot,
        drive: description.drive_name().to_owned(),
        clock,
        stop_reason: *served.as_ref().unwrap_or(&StopReason::Failed),
        period_ns,
        periods: s.periods,
        simulated_s: s.periods as f64 * (period_ns as f64 / 1e9),
        elapsed_s,
        commands: s.commands,
        states_published: s.states_published,
        missed_periods: s.missed_periods,
        watchdog_trips: s.watchdog_trips,
        rejected_commands: s.rejected_commands,
        clamped_commands: s.clamped_commands,
        fault_resets: s.fault_resets,
        handshake_repeats: s.handshake_repeats,
        idle_republished: s.idle_republished,
        out_of_sequence_commands: s.out_of_sequence_commands,
        drive_faults: s.drive_faults,
        last_drive_fault_code: s.last_drive_fault_code,
        dropped_cycles: dropped.cycles,
        dropped_events: dropped.events,
        timing: serving.stats.summary(rt),
        live: live.as_ref().map(LiveHandle::stats),
    };
    drop(serving.recorder.take());
    let record = match writer {
        Some(writer) => Some(finish_log(writer, &summary)?),
        None => None,
    };
    // After the writer: the last messages have been handed over.
    summary.live = live.map(LiveHandle::finish);
    if let Some(live) = &summary.live {
        tracing::info!(
            address = %live.address,
            clients = live.clients.len(),
            client_drops = live.client_drops(),
            handoff_dropped = live.handoff_dropped,
            "{} live view stopped",
            opts.label
        );
    }
    // Without a log the writer only fed the live view: there is no record to report.
    let record = record.filter(|_| opts.log.is_some());
    if let Err(source) = served.and(shutdown) {
        return Err(RunnerError::Serve {
            periods: s.periods,
            source,
        });
    }
    tracing::info!(
        stop_reason = ?summary.stop_reason,
        periods = summary.periods,
        commands = summary.commands,
        missed_periods = summary.missed_periods,
        watchdog_trips = summary.watchdog_trips,
        rejected_commands = summary.rejected_commands,
        dropped = summary.dropped_cycles + summary.dropped_events,
        "{} stopped",
        opts.label
    );
    Ok(RunnerReport {
        summary,
        log_path,
        record,
        rt,
    })
}

/// The record writer: the log (if `log`) and the live view's tap (if `live`), or a writer that
/// only feeds the tap.
fn spawn_log(
    log: Option<&DriveLog>,
    live: Option<LiveServer>,
    description: &DriveDescription,
    robot: &str,
    rt: &RtObtained,
) -> Result<(Recorder<PlantCycleRecord>, WriterHandle, Option<LiveHandle>), RunnerError> {
    if let Some(log) = log {
        if let Some(dir) = log.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            log.recorder
                .access
                .create_dir(dir)
                .map_err(RunnerError::LogDir)?;
        }
    }
    let layout = LogLayout::new(description.dof(), 0).expect("a valid description fits the record");
    let mut meta = RunMetadata::new(
        log.map(|l| l.config_toml.clone()).unwrap_or_default(),
        layout,
    );
    meta.urdfs = log.map(|l| l.urdfs.clone()).unwrap_or_default();
    meta.rt_obtained_json = serde_json::to_string(rt).unwrap_or_else(|_| "{}".into());
    meta.extra = log.map(|l| l.extra.clone()).unwrap_or_default();
    let clock = description.clock().unwrap_or(DriveClock::Lockstep);
    meta.extra.extend([
        ("robot".to_owned(), robot.to_owned()),
        ("drive".to_owned(), description.drive_name().to_owned()),
        (
            "clock".to_owned(),
            match clock {
                // The record schema's names (`record::clock_mode`).
                DriveClock::Lockstep => "lockstep",
                DriveClock::FreeRunning => "realtime",
            }
            .to_owned(),
        ),
        ("period_ns".to_owned(), description.period_ns.to_string()),
        ("pid".to_owned(), std::process::id().to_string()),
        (
            "watchdog_ms".to_owned(),
            description.watchdog_ms.to_string(),
        ),
    ]);
    let (tap, live) = match live {
        Some(server) => {
            let info = [
                ("robot", robot),
                ("role", "plant"),
                ("drive", description.drive_name()),
            ];
            let (tap, handle) = server
                .start(
                    tap_channels::<PlantCycleRecord>(layout),
                    None,
                    info.into_iter()
                        .map(|(k, v)| (k.to_owned(), v.to_owned()))
                        .collect(),
                )
                .map_err(RunnerError::Live)?;
            (Some(tap), Some(handle))
        }
        None => (None, None),
    };
    let options = log.map(|l| l.recorder.clone()).unwrap_or_default();
    let (recorder, writer) = RecordWriter::spawn_with_tap::<PlantCycleRecord>(
        log.map(|l| l.path.as_path()),
        options,
        meta,
        tap,
    )
    .map_err(RunnerError::Record)?;
    Ok((recorder, writer, live))
}

fn finish_log(writer: WriterHandle, summary: &RunnerSummary) -> Result<RecordStats, RunnerError> {
    let json = serde_json::to_string(summary).ok();
    writer.finish(json).map_err(RunnerError::Record)
}

/// The serving loop's state (all of it allocated before the loop starts).
struct Serving<D: Drive> {
    server: DriveServer<D>,
    recorder: Option<Recorder<PlantCycleRecord>>,
    counters: StatusCounters,
    stats: LoopStats,
    clock_mode: u8,
    prev: DriveServerStats,
    prev_status: StatusWord,
    clamp_reported: bool,
    /// Counters for the monitor thread (atomics only).
    shared: Arc<MonitorShared>,
    max_periods: Option<u64>,
    stop_when_controller_leaves: bool,
}

impl<D: Drive> Serving<D> {
    /// Why to stop now, if at all (checked between periods).
    fn should_stop(&self, stop: &AtomicBool) -> Option<StopReason> {
        if stop.load(Ordering::Relaxed) {
            return Some(StopReason::Signal);
        }
        if self.recorder.as_ref().is_some_and(Recorder::writer_failed) {
            return Some(StopReason::RecordingFailed);
        }
        if self
            .max_periods
            .is_some_and(|max| self.server.stats().periods >= max)
        {
            return Some(StopReason::Duration);
        }
        if self.stop_when_controller_leaves
            && self.server.stats().commands > 0
            && self.server.endpoint().controller_count() == 0
        {
            return Some(StopReason::ControllerLeft);
        }
        None
    }

    fn serve_lockstep(&mut self, stop: &AtomicBool) -> Result<StopReason, DriveServerError> {
        loop {
            if let Some(reason) = self.should_stop(stop) {
                return Ok(reason);
            }
            match self.server.lockstep_step(LOCKSTEP_POLL)? {
                LockstepOutcome::Advanced { .. } => {
                    let state = *self.server.last_state();
                    self.after_period(true, state.stamp_ns, 0, false);
                }
                LockstepOutcome::WatchdogTripped { .. } => {
                    let state = *self.server.last_state();
                    self.after_period(false, state.stamp_ns, 0, false);
                }
                LockstepOutcome::AwaitingFirstCommand | LockstepOutcome::Idle { .. } => {}
            }
        }
    }

    fn serve_free_running(
        &mut self,
        stop: &AtomicBool,
        mut lp: PeriodicLoop<MonotonicClock>,
    ) -> Result<StopReason, DriveServerError> {
        // State 0 at once, so that every tick below advances a period.
        self.server.tick(monotonic_now_ns())?;
        lp.start();
        loop {
            if let Some(reason) = self.should_stop(stop) {
                return Ok(reason);
            }
            let tick = lp.next_tick();
            let missed_before = self.server.stats().missed_periods;
            self.server.tick(tick.wake_ns)?;
            let s = self.server.stats();
            if s.missed_periods > missed_before {
                lp.note_stale();
            }
            let fresh = s.commands > self.prev.commands;
            let timing = match lp.complete(&tick, monotonic_now_ns()) {
                Ok(t) => t,
                Err(fault) => fault.timing,
            };
            self.counters.publish(lp.stats(), &timing);
            self.counters.set_user(s.missed_periods as f64);
            self.after_period(fresh, tick.wake_ns, tick.lateness_ns as i64, true);
            self.stats.record_cycle(&timing);
        }
    }

    /// Records the state just published (one with a new `seq`) and the events since the last
    /// one. Free-running passes `from_loop`, having fed the status counters itself.
    fn after_period(&mut self, fresh: bool, wake_ns: u64, lateness_ns: i64, from_loop: bool) {
        let state = *self.server.last_state();
        let s = self.server.stats();
        let now = monotonic_now_ns();
        if !from_loop {
            let timing = CycleTiming {
                k: state.seq,
                slot_start_ns: wake_ns,
                wake_ns,
                publish_ns: now,
                lateness_ns: 0,
                compute_ns: now.saturating_sub(wake_ns),
                deadline_met: now.saturating_sub(wake_ns) <= self.stats.period_ns(),
                skipped_before: 0,
                stale: false,
            };
            self.stats.record_cycle(&timing);
            self.counters.publish(&self.stats, &timing);
        }
        self.record_state(fresh, wake_ns, lateness_ns);
        let prev = self.prev;
        self.prev = s;
        self.shared.commands.store(s.commands, Ordering::Relaxed);
        self.shared
            .watchdog_trips
            .store(s.watchdog_trips, Ordering::Relaxed);
        let stamp = state.stamp_ns;
        if s.watchdog_trips > prev.watchdog_trips {
            self.event(
                stamp,
                EventCode::WatchdogTrip,
                Severity::Fault,
                "watchdog: no fresh command for watchdog_ms; torque off until FAULT_RESET",
            );
        }
        if s.rejected_commands > prev.rejected_commands {
            self.event(
                stamp,
                EventCode::CommandRejected,
                Severity::Fault,
                rejection_text(state.status),
            );
        }
        if s.clamped_commands > prev.clamped_commands && !self.clamp_reported {
            self.clamp_reported = true;
            self.event(
                stamp,
                EventCode::TorqueClamped,
                Severity::Warning,
                "torque clamped to the drive's tau_limit_nm (first time; all are counted)",
            );
        }
        if s.fault_resets > prev.fault_resets {
            self.event(
                stamp,
                EventCode::FaultReset,
                Severity::Info,
                "fault reset: latched faults cleared, torque off until ENABLED",
            );
        }
        let prev_status = core::mem::replace(&mut self.prev_status, state.status);
        if state.status.intersects(StatusWord::DRIVE_FAULT)
            && !prev_status.intersects(StatusWord::DRIVE_FAULT)
        {
            let text = fault_text(self.server.drive(), s.last_drive_fault_code);
            self.event(stamp, EventCode::PlantFault, Severity::Fault, text.as_str());
        }
    }

    /// Records the last published state.
    fn record_state(&mut self, fresh: bool, wake_ns: u64, lateness_ns: i64) {
        let state = *self.server.last_state();
        let lockstep = self.clock_mode == clock_mode::LOCKSTEP;
        if let Some(recorder) = self.recorder.as_mut() {
            let bus = self.server.drive().fieldbus();
            let record = PlantCycleRecord {
                seq: state.seq,
                dof: state.dof as u8,
                stamp_ns: state.stamp_ns,
                q: state.q,
                qd: state.qd,
                tau_applied: state.tau_applied,
                command_seq: state.last_command_seq,
                fresh_command: fresh,
                clock_mode: self.clock_mode,
                status: state.status,
                wake_ns,
                lateness_ns,
                has_fieldbus: bus.is_some(),
                fieldbus: bus.copied().unwrap_or(FieldbusCycle::ZERO),
            };
            if lockstep {
                // Lockstep is not real time: the log must be complete, so wait for the writer
                // rather than drop (the free-running tick never waits).
                recorder.push_waiting(record);
            } else {
                recorder.push(record);
            }
        }
    }

    fn event(&mut self, stamp_ns: u64, code: EventCode, severity: Severity, text: &str) {
        let cycle = self.server.last_state().seq;
        if let Some(recorder) = self.recorder.as_mut() {
            recorder.push_event(EventRecord::new(stamp_ns, cycle, code, severity, text));
        }
    }
}

/// What the serving loop tells the monitor thread: plain atomics, stored after each period.
#[derive(Debug, Default)]
struct MonitorShared {
    /// Commands received so far.
    commands: AtomicU64,
    /// Watchdog trips so far.
    watchdog_trips: AtomicU64,
    /// Set when serving ends: the monitor exits.
    done: AtomicBool,
}

/// The monitor thread: everything the serving loop must not do itself.
struct Monitor {
    shared: Arc<MonitorShared>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Monitor {
    fn stop(mut self) {
        self.shared.done.store(true, Ordering::Relaxed);
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

/// How often the monitor looks at the serving loop's counters.
const MONITOR_POLL: Duration = Duration::from_millis(20);

/// Spawns the monitor (a normal thread, started before the RT set-up): it logs each watchdog
/// trip once on stderr (`tracing::warn!`) as it happens, and, with `check_controller`
/// (`--exit-with-controller`), once the controller has been silent for the watchdog interval
/// (at least 100 ms) it removes dead iceoryx2 nodes, so that a controller that was killed
/// (SIGKILL: its command writer stays registered) loses its writer and the serving loop sees
/// that the controller left. The node listing allocates and does I/O: it never runs on the
/// serving thread.
fn spawn_monitor(
    shared: Arc<MonitorShared>,
    label: String,
    watchdog_ms: u64,
    check_controller: bool,
) -> std::io::Result<Monitor> {
    let silence = Duration::from_millis(watchdog_ms.max(100));
    let thread_shared = shared.clone();
    let handle = std::thread::Builder::new()
        .name(format!("{label}-monitor"))
        .spawn(move || {
            let shared = thread_shared;
            let mut trips_logged = 0u64;
            let mut commands = 0u64;
            let mut last_command_at = Instant::now();
            let mut last_check_at = Instant::now();
            while !shared.done.load(Ordering::Relaxed) {
                std::thread::sleep(MONITOR_POLL);
                let trips = shared.watchdog_trips.load(Ordering::Relaxed);
                if trips > trips_logged {
                    tracing::warn!(
                        trips,
                        "{label}: watchdog tripped: no fresh command for {watchdog_ms} ms;                          torque off, WATCHDOG_TRIPPED latched until FAULT_RESET"
                    );
                    trips_logged = trips;
                }
                let now = Instant::now();
                let c = shared.commands.load(Ordering::Relaxed);
                if c != commands {
                    (commands, last_command_at) = (c, now);
                    continue;
                }
                if check_controller
                    && commands > 0
                    && now.duration_since(last_command_at) >= silence
                    && now.duration_since(last_check_at) >= silence
                {
                    last_check_at = now;
                    match cleanup_dead_nodes() {
                        Ok(report) if report.cleaned > 0 => tracing::info!(
                            cleaned = report.cleaned,
                            "{label}: the controller is silent; removed dead iceoryx2 nodes"
                        ),
                        Ok(_) => {}
                        Err(e) => tracing::warn!("{label}: cannot clean up dead nodes: {e}"),
                    }
                }
            }
        })?;
    Ok(Monitor {
        shared,
        handle: Some(handle),
    })
}

/// The event text of a rejection, from the state's detail bits.
fn rejection_text(bits: StatusWord) -> &'static str {
    if bits.intersects(StatusWord::REJECTED_VERSION) {
        "command rejected: wrong contract version; torque off until FAULT_RESET"
    } else if bits.intersects(StatusWord::REJECTED_DOF) {
        "command rejected: wrong dof; torque off until FAULT_RESET"
    } else if bits.intersects(StatusWord::REJECTED_MODE) {
        "command rejected: unknown mode; torque off until FAULT_RESET"
    } else if bits.intersects(StatusWord::REJECTED_NON_FINITE) {
        "command rejected: non-finite torque; torque off until FAULT_RESET"
    } else {
        "command rejected; torque off until FAULT_RESET"
    }
}

/// An event text formatted on the stack (the serving loop does not allocate).
struct EventText {
    buf: [u8; EVENT_TEXT_CAPACITY],
    len: usize,
}

impl EventText {
    fn as_str(&self) -> &str {
        // Only whole `&str`s are copied in, cut at a character boundary.
        core::str::from_utf8(&self.buf[..self.len]).unwrap_or("")
    }
}

impl core::fmt::Write for EventText {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let mut end = s.len().min(EVENT_TEXT_CAPACITY - self.len);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        self.buf[self.len..self.len + end].copy_from_slice(&s.as_bytes()[..end]);
        self.len += end;
        Ok(())
    }
}

/// `drive fault 0x1004: torque off until FAULT_RESET`.
fn fault_text(drive: &impl Drive, code: u32) -> EventText {
    use core::fmt::Write as _;
    let mut text = EventText {
        buf: [0; EVENT_TEXT_CAPACITY],
        len: 0,
    };
    let _ = drive.describe_fault(code, &mut text);
    let _ = text.write_str(": torque off until FAULT_RESET");
    text
}

/// The stop flag of a drive process, set by SIGINT, SIGTERM or SIGUSR1 (an orderly stop: the
/// runner turns torque off, publishes a last `STOPPING` state and finalises its log). A second
/// SIGINT / SIGTERM writes `<label>: second signal, exiting at once` to stderr and exits at once
/// with 130; SIGUSR1 never counts as a second signal (`halc launch` makes it plant-sim's
/// parent-death signal, which Linux may deliver more than once). Install once per process,
/// before [`run_drive`]. The handlers only touch atomics and call `write(2)` / `_exit(2)`
/// (async-signal-safe), so no signal thread and no dependency beyond libc.
pub fn install_stop_signals(label: &'static str) -> std::io::Result<&'static AtomicBool> {
    let _ = LABEL.set(label);
    for (signal, handler) in [
        (libc::SIGINT, on_stop_or_exit as extern "C" fn(libc::c_int)),
        (libc::SIGTERM, on_stop_or_exit),
        (libc::SIGUSR1, on_stop),
    ] {
        // SAFETY: a zeroed sigaction with an empty mask and a plain handler is valid; the
        // handlers are async-signal-safe (atomics, write(2), _exit(2)).
        let rc = unsafe {
            let mut action: libc::sigaction = core::mem::zeroed();
            action.sa_sigaction = handler as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(&STOP)
}

/// Exit code of a forced exit on a second signal (128 + SIGINT).
pub const EXIT_FORCED: i32 = 130;

/// The stop flag [`install_stop_signals`] hands out.
static STOP: AtomicBool = AtomicBool::new(false);

/// SIGINT / SIGTERM received so far.
static SIGNALS: AtomicU32 = AtomicU32::new(0);

/// The process name of the second-signal message.
static LABEL: std::sync::OnceLock<&'static str> = std::sync::OnceLock::new();

/// SIGUSR1: an orderly stop, idempotent.
extern "C" fn on_stop(_signal: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// SIGINT / SIGTERM: the first an orderly stop, the second an exit at once.
extern "C" fn on_stop_or_exit(_signal: libc::c_int) {
    if SIGNALS.fetch_add(1, Ordering::SeqCst) == 0 {
        STOP.store(true, Ordering::SeqCst);
        return;
    }
    let write = |bytes: &[u8]| {
        // SAFETY: write(2) on stderr with a valid buffer is async-signal-safe.
        unsafe { libc::write(libc::STDERR_FILENO, bytes.as_ptr().cast(), bytes.len()) };
    };
    write(LABEL.get().copied().unwrap_or("drive").as_bytes());
    write(b": second signal, exiting at once\n");
    // SAFETY: _exit(2) is async-signal-safe; the log stays readable up to its last chunk.
    unsafe { libc::_exit(EXIT_FORCED) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_are_computed_from_day_counts() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_753), (2024, 1, 31));
        assert_eq!(civil_from_days(19_782), (2024, 2, 29));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }

    #[test]
    fn rejection_texts_name_the_reason() {
        assert!(
            rejection_text(StatusWord::COMMAND_REJECTED | StatusWord::REJECTED_DOF).contains("dof")
        );
        assert!(rejection_text(StatusWord::REJECTED_NON_FINITE).contains("non-finite"));
        assert!(rejection_text(StatusWord::REJECTED_VERSION).contains("version"));
        assert!(rejection_text(StatusWord::REJECTED_MODE).contains("mode"));
    }

    #[test]
    fn fault_texts_carry_the_drives_description_and_fit_an_event() {
        let sim = crate::drive::SimArm::from_config(&crate::config::Config::paper_default())
            .expect("paper arm");
        assert_eq!(
            fault_text(&sim, 0x1004).as_str(),
            "drive fault 0x1004: torque off until FAULT_RESET"
        );
        assert!(fault_text(&sim, u32::MAX)
            .as_str()
            .starts_with("drive fault 0xffffffff"));

        /// A drive whose description is longer than an event's text.
        struct Wordy(crate::drive::SimArm);
        impl Drive for Wordy {
            fn dof(&self) -> usize {
                self.0.dof()
            }
            fn read(
                &mut self,
                t: &super::super::CycleTime,
                q: &mut [f64],
                qd: &mut [f64],
            ) -> Result<(), super::super::DriveFault> {
                self.0.read(t, q, qd)
            }
            fn write(
                &mut self,
                t: &super::super::CycleTime,
                tau: &[f64],
            ) -> Result<(), super::super::DriveFault> {
                self.0.write(t, tau)
            }
            fn describe_fault(
                &self,
                code: u32,
                out: &mut dyn core::fmt::Write,
            ) -> core::fmt::Result {
                for _ in 0..100 {
                    write!(out, "joint fault {code:#x}, ")?;
                }
                Ok(())
            }
        }
        let text = fault_text(&Wordy(sim), 7);
        assert!(text.as_str().starts_with("joint fault 0x7, joint fault"));
        assert_eq!(
            text.as_str().len(),
            EVENT_TEXT_CAPACITY,
            "cut to the event's capacity"
        );
    }
}
