//! The plant-sim process, library side: serves the simulated arm ([`SimArm`]) behind the
//! iceoryx2 contract with a [`DriveServer`], records every period to MCAP and stops cleanly.
//! The `plant-sim` binary only parses arguments, installs the signal handler and calls
//! [`run_plant`].
//!
//! # Sequence
//! 1. Open the drive endpoint of `robot.name` (dead iceoryx2 nodes are cleaned first; a live
//!    second plant for the same robot is [`PlantError::Endpoint`] naming the robot and its pid,
//!    before any log file is created).
//! 2. Start the status reporter (a normal thread, before the RT set-up so it does not inherit
//!    `SCHED_FIFO`), apply `[plant.rt]` (refusals are warnings unless required), start the MCAP
//!    recorder `<dir>/<stem>-plant.mcap` (its writer thread resets itself to normal priority).
//! 3. Serve, on the calling thread, until the stop flag is set (SIGINT / SIGTERM in the
//!    binary), the `duration_s` limit of simulated time is reached, or (with
//!    [`PlantOptions::stop_when_controller_leaves`]) the controller's command publisher is gone:
//!    - [`PlantClock::Lockstep`]: [`DriveServer::lockstep_step`] with a 5 ms bounded wait (the
//!      handshake interval), so the stop flag and the watchdog are checked at least every 5 ms.
//!      Each command advances exactly one period and the new state is published at once.
//!    - [`PlantClock::Realtime`]: a [`PeriodicLoop`] on [`MonotonicClock`] at the control rate;
//!      each tick [`DriveServer::tick`] applies the newest command or holds the previous one
//!      (zero-order hold, counted as a missed period), integrates one period and publishes.
//! 4. [`DriveServer::shutdown`]: torque off, one last state with `STOPPING`; finish the log with
//!    the [`PlantSummary`] JSON in its `halc.final` record.
//!
//! # Without a controller
//! The drive server's handshake republishes state 0 every 5 ms until the first command: a
//! plant-sim started without a controller waits like that forever, until it is stopped. It
//! never trips its watchdog while disabled (nothing to make safe). In lockstep, once commands
//! have flowed, an idle plant republishes its last state (same `seq`) every 5 ms, so a
//! controller that connects later (a restarted `halc run`) receives a state to answer.
//!
//! # The plant log
//! One [`PlantCycleRecord`] per published state with a new `seq` other than state 0: one per
//! integrated period, plus (lockstep only) the state published when the watchdog trips, which
//! advances nothing, plus the final `STOPPING | TORQUE_OFF | DISABLED` state of an orderly stop
//! (so the log's last record shows the arm left safe). In lockstep the cycles therefore equal the
//! commands answered plus the watchdog trips plus one. Events: start, watchdog trips, command
//! rejections (with the reason), the first clamped torque, fault resets, drive faults, stop.
//!
//! Nothing in the serving loop allocates (apart from the one small block iceoryx2 0.10
//! allocates and frees inside every publish, see `docs/contract.md`), locks or logs: records
//! go through the wait-free ring, the status line through [`StatusCounters`].

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;
use thiserror::Error;

use crate::config::{Config, PlantClock};
use crate::contract::{
    cleanup_dead_nodes, monotonic_now_ns, status, ContractOpenError, DriveEndpoint, MAX_DOF,
};
use crate::drive::{
    DriveServer, DriveServerConfig, DriveServerError, DriveServerStats, LockstepOutcome, SimArm,
    DEFAULT_HANDSHAKE_INTERVAL_MS,
};
use crate::experiment::{recorder_options, rt_settings};
use crate::record::{
    clock_mode, event_code, severity, EventRecord, LogLayout, PlantCycleRecord, RecordStats,
    RecordWriteError, RecordWriter, Recorder, RunMetadata, WriterHandle,
};
use crate::rt::{
    apply_rt_settings, prefault_stack, spawn_status_reporter, CycleTiming, LoopSettings,
    LoopSettingsError, LoopStats, MonotonicClock, PeriodicLoop, RtObtained, RtSetupError,
    StatusCounters, TimingSummary, DEFAULT_PREFAULT_STACK_BYTES,
};

/// Longest wait for a command in lockstep before the stop flag and the watchdog are checked.
pub const LOCKSTEP_POLL: Duration = Duration::from_millis(DEFAULT_HANDSHAKE_INTERVAL_MS);

/// Suffix of the plant log's file name: `<dir>/<stem>-plant.mcap`.
pub const PLANT_LOG_SUFFIX: &str = "-plant.mcap";

/// What [`run_plant`] runs.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// The validated config (robot name, `[loop]` period, `[plant]`, `[record]`).
    pub config: Config,
    /// The resolved config as TOML, written to the log's metadata and attachment.
    pub config_toml: String,
    /// Record the MCAP plant log (default: `record.enabled`).
    pub record: bool,
    /// Directory of the log, replacing `record.dir`.
    pub out_dir: Option<PathBuf>,
    /// Clock mode, replacing `plant.clock`.
    pub clock: Option<PlantClock>,
    /// Stop after this much simulated time [s] (rounded to whole periods); `None`: run until
    /// stopped.
    pub duration_s: Option<f64>,
    /// Stem of the log file name (`<stem>-plant.mcap`); default [`default_log_stem`].
    pub log_stem: Option<String>,
    /// Stop (orderly, exit 0) once a controller has sent commands and its command publisher is
    /// gone. Off by default: like a real drive, plant-sim runs until it is told to stop.
    pub stop_when_controller_leaves: bool,
    /// Test hook: called on the serving thread with `true` just before the serving loop and
    /// `false` just after it (before the shutdown), e.g. to count allocations in between.
    #[doc(hidden)]
    pub test_serving_hook: Option<fn(bool)>,
}

impl PlantOptions {
    /// Options for `config` with everything else from the config: record as `record.enabled`
    /// says, into `record.dir`, with `plant.clock`, no duration limit, the default stem.
    pub fn new(config: Config, config_toml: String) -> Self {
        let record = config.record.enabled;
        Self {
            config,
            config_toml,
            record,
            out_dir: None,
            clock: None,
            duration_s: None,
            log_stem: None,
            stop_when_controller_leaves: false,
            test_serving_hook: None,
        }
    }

    /// The clock mode in effect.
    pub fn clock(&self) -> PlantClock {
        self.clock.unwrap_or(self.config.plant.clock)
    }

    /// The log file this run writes (also when recording is off: where it would be).
    pub fn log_path(&self) -> PathBuf {
        let dir = self
            .out_dir
            .clone()
            .unwrap_or_else(|| self.config.record.dir.clone());
        let stem = self
            .log_stem
            .clone()
            .unwrap_or_else(|| default_log_stem(&self.config.robot.name));
        dir.join(format!("{stem}{PLANT_LOG_SUFFIX}"))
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

/// Why the plant stopped serving.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The stop flag was set (SIGINT / SIGTERM).
    Signal,
    /// The `duration_s` limit of simulated time was reached.
    Duration,
    /// The controller's command publisher disappeared (with `stop_when_controller_leaves`).
    ControllerLeft,
    /// Serving failed ([`PlantError::Serve`]); torque was switched off all the same.
    Failed,
}

/// The plant's run summary: the report's figures and the JSON in the log's `halc.final`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantSummary {
    /// Robot name.
    pub robot: String,
    /// Clock mode.
    pub clock: PlantClock,
    /// Why the plant stopped.
    pub stop_reason: StopReason,
    /// Control period [ns].
    pub period_ns: u64,
    /// Periods integrated.
    pub periods: u64,
    /// Simulated time, `periods * period` [s].
    pub simulated_s: f64,
    /// Wall time from the first state to the stop [s].
    pub elapsed_s: f64,
    /// Commands received (accepted or rejected).
    pub commands: u64,
    /// States published (handshake repetitions and idle republications included).
    pub states_published: u64,
    /// Realtime: periods without a fresh command (the previous torque was held).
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
    /// Lockstep: republications of the last state while idle.
    pub idle_republished: u64,
    /// Lockstep: commands that did not answer the last published state.
    pub out_of_sequence_commands: u64,
    /// Code of the last drive fault (0: none).
    pub last_drive_fault_code: u32,
    /// Per-period records dropped because the recording ring was full (0 in normal runs).
    pub dropped_cycles: u64,
    /// Event records dropped.
    pub dropped_events: u64,
    /// Timing of the plant's periods: realtime, the loop's wake-up lateness and step time;
    /// lockstep, lateness 0 and the command-to-state turnaround as compute time.
    pub timing: TimingSummary,
}

/// What [`run_plant`] returns after an orderly stop.
#[derive(Debug, Clone)]
pub struct PlantReport {
    /// The summary (also written to the log).
    pub summary: PlantSummary,
    /// The log written, if recording was on.
    pub log_path: Option<PathBuf>,
    /// What the recorder wrote, if recording was on.
    pub record: Option<RecordStats>,
    /// The RT settings obtained for the serving thread.
    pub rt: RtObtained,
}

/// Why plant-sim could not run or stopped on an error.
#[derive(Debug, Error)]
pub enum PlantError {
    /// `duration_s` is not finite and positive, or shorter than one period.
    #[error("plant duration {duration_s} s must be finite and at least one control period")]
    InvalidDuration {
        /// The rejected duration [s].
        duration_s: f64,
    },
    /// The drive services could not be opened (e.g. another plant-sim for the robot runs).
    #[error("cannot open the drive services of robot '{robot}': {error}")]
    Endpoint {
        /// Robot name.
        robot: String,
        /// The contract's error.
        error: ContractOpenError,
    },
    /// The drive server refused its configuration.
    #[error("cannot build the drive server: {0}")]
    Server(DriveServerError),
    /// Serving failed (publishing, receiving or waiting); torque was switched off and the log
    /// finalised before returning.
    #[error("the drive server failed after {periods} periods: {error}")]
    Serve {
        /// Periods integrated before the failure.
        periods: u64,
        /// The drive server's error.
        error: DriveServerError,
    },
    /// The realtime loop refused its settings.
    #[error("cannot set up the realtime loop: {0}")]
    Loop(LoopSettingsError),
    /// A required `[plant.rt]` setting was refused.
    #[error("plant RT set-up: {0}")]
    Rt(RtSetupError),
    /// The log directory could not be created.
    #[error("cannot create the log directory {path}: {error}")]
    LogDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// The recorder could not start or finish the log.
    #[error("plant log: {0}")]
    Record(RecordWriteError),
    /// The status reporter thread could not be started.
    #[error("cannot start the status reporter: {0}")]
    StatusReporter(std::io::Error),
}

/// Runs plant-sim until `stop` is set (or the duration limit / controller exit, see
/// [`PlantOptions`]), then stops in order and returns the report. See the module docs.
pub fn run_plant(opts: PlantOptions, stop: &AtomicBool) -> Result<PlantReport, PlantError> {
    let config = &opts.config;
    let robot = config.robot.name.clone();
    let clock = opts.clock();
    let period_ns = config.control_loop.period_ns;
    let max_periods = match opts.duration_s {
        None => None,
        Some(duration_s) => {
            let periods = duration_s / config.control_loop.period_s();
            if !(periods.is_finite() && periods.round() >= 1.0) {
                return Err(PlantError::InvalidDuration { duration_s });
            }
            Some(periods.round() as u64)
        }
    };

    // 1. The endpoint first: a second plant for this robot fails before touching any file.
    match cleanup_dead_nodes() {
        Ok(report) if report.cleaned > 0 => {
            tracing::info!(cleaned = report.cleaned, "removed stale iceoryx2 nodes");
        }
        Ok(_) => {}
        Err(e) => tracing::warn!("cannot clean up dead iceoryx2 nodes: {e}"),
    }
    let endpoint = DriveEndpoint::create(&robot).map_err(|error| PlantError::Endpoint {
        robot: robot.clone(),
        error,
    })?;
    let dof = config.dof();
    let mut tau_limit_nm = [f64::INFINITY; MAX_DOF];
    tau_limit_nm[..dof].copy_from_slice(&config.plant.torque_limit_nm);
    let server_config = DriveServerConfig {
        period_ns,
        watchdog_ms: config.plant.watchdog_ms,
        tau_limit_nm,
        handshake_interval_ms: DEFAULT_HANDSHAKE_INTERVAL_MS,
    };
    let arm = SimArm::from_config(config.robot.model, &config.plant);
    let server = DriveServer::new(arm, endpoint, server_config).map_err(PlantError::Server)?;

    let realtime_loop = match clock {
        PlantClock::Lockstep => None,
        PlantClock::Realtime => {
            let settings = LoopSettings {
                period_ns,
                deadline_ns: period_ns,
                // A late simulator is counted, never stopped: simulated time just lags.
                max_consecutive_misses: u32::MAX,
                spin_tail_ns: 0,
            };
            Some(PeriodicLoop::new(MonotonicClock::new(), settings).map_err(PlantError::Loop)?)
        }
    };

    // 2. Status reporter (normal priority), RT set-up, recorder.
    let counters = StatusCounters::with_user_label("missed_periods");
    let interval = Duration::from_secs_f64(config.control_loop.status_interval_s);
    let reporter = spawn_status_reporter(counters.clone(), interval, "plant")
        .map_err(PlantError::StatusReporter)?;
    let rt = apply_rt_settings(&rt_settings(&config.plant.rt)).map_err(PlantError::Rt)?;
    prefault_stack(DEFAULT_PREFAULT_STACK_BYTES);
    let (recorder, writer, log_path) = if opts.record {
        let path = opts.log_path();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|error| PlantError::LogDir {
                path: dir.to_path_buf(),
                error,
            })?;
        }
        let layout = LogLayout::new(dof, 0).expect("validated configs fit the record capacities");
        let mut meta = RunMetadata::new(opts.config_toml.clone(), layout);
        meta.rt_obtained_json = serde_json::to_string(&rt).unwrap_or_else(|_| "{}".into());
        meta.extra = BTreeMap::from([
            ("robot".to_owned(), robot.clone()),
            ("clock".to_owned(), clock_name(clock).to_owned()),
            ("pid".to_owned(), std::process::id().to_string()),
            (
                "watchdog_ms".to_owned(),
                config.plant.watchdog_ms.to_string(),
            ),
        ]);
        let (recorder, writer) =
            RecordWriter::spawn::<PlantCycleRecord>(&path, recorder_options(&config.record), meta)
                .map_err(PlantError::Record)?;
        (Some(recorder), Some(writer), Some(path))
    } else {
        (None, None, None)
    };
    tracing::info!(
        robot = %robot,
        clock = clock_name(clock),
        period_ns,
        watchdog_ms = config.plant.watchdog_ms,
        log = %log_path.as_ref().map_or("off".into(), |p| p.display().to_string()),
        "plant-sim serving; waiting for a controller (state 0 is repeated until the first command)"
    );

    // 3. Serve.
    let mut plant = Serving {
        server,
        recorder,
        counters,
        stats: LoopStats::new(period_ns),
        clock_mode: match clock {
            PlantClock::Lockstep => clock_mode::LOCKSTEP,
            PlantClock::Realtime => clock_mode::REALTIME,
        },
        prev: DriveServerStats::default(),
        prev_status: 0,
        idle_republished: 0,
        clamp_reported: false,
        max_periods,
        stop_when_controller_leaves: opts.stop_when_controller_leaves,
    };
    let started = Instant::now();
    let start_ns = monotonic_now_ns();
    plant.event(start_ns, event_code::OTHER, severity::INFO, "plant started");
    if let Some(hook) = opts.test_serving_hook {
        hook(true);
    }
    let served = match realtime_loop {
        None => plant.serve_lockstep(stop),
        Some(lp) => plant.serve_realtime(stop, lp),
    };
    if let Some(hook) = opts.test_serving_hook {
        hook(false);
    }

    // 4. Stop in order, whatever happened: torque off, STOPPING state, finalised log.
    let stop_ns = monotonic_now_ns();
    let shutdown = plant.server.shutdown(stop_ns);
    if shutdown.is_ok() {
        plant.record_state(false, stop_ns, 0);
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    plant.event(
        stop_ns,
        event_code::STOP_REQUESTED,
        severity::INFO,
        match &served {
            Ok(StopReason::Signal) => "stop requested (signal): torque off",
            Ok(StopReason::Duration) => "duration reached: torque off",
            Ok(StopReason::ControllerLeft) => "controller left: torque off",
            Ok(StopReason::Failed) | Err(_) => "serving failed: torque off",
        },
    );
    reporter.stop();
    let dropped = plant
        .recorder
        .as_ref()
        .map(Recorder::dropped)
        .unwrap_or_default();
    let s = plant.server.stats();
    let summary = PlantSummary {
        robot,
        clock,
        stop_reason: *served.as_ref().unwrap_or(&StopReason::Failed),
        period_ns,
        periods: s.periods,
        simulated_s: s.periods as f64 * config.control_loop.period_s(),
        elapsed_s,
        commands: s.commands,
        states_published: s.states_published + plant.idle_republished,
        missed_periods: s.missed_periods,
        watchdog_trips: s.watchdog_trips,
        rejected_commands: s.rejected_commands,
        clamped_commands: s.clamped_commands,
        fault_resets: s.fault_resets,
        handshake_repeats: s.handshake_repeats,
        idle_republished: plant.idle_republished,
        out_of_sequence_commands: s.out_of_sequence_commands,
        last_drive_fault_code: s.last_drive_fault_code,
        dropped_cycles: dropped.cycles,
        dropped_events: dropped.events,
        timing: plant.stats.summary(rt),
    };
    drop(plant.recorder.take());
    let record = match writer {
        Some(writer) => Some(finish_log(writer, &summary)?),
        None => None,
    };
    if let Err(error) = served.and(shutdown) {
        return Err(PlantError::Serve {
            periods: s.periods,
            error,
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
        "plant-sim stopped"
    );
    Ok(PlantReport {
        summary,
        log_path,
        record,
        rt,
    })
}

fn finish_log(writer: WriterHandle, summary: &PlantSummary) -> Result<RecordStats, PlantError> {
    let json = serde_json::to_string(summary).ok();
    writer.finish(json).map_err(PlantError::Record)
}

/// `"lockstep"` / `"realtime"`.
pub fn clock_name(clock: PlantClock) -> &'static str {
    match clock {
        PlantClock::Lockstep => "lockstep",
        PlantClock::Realtime => "realtime",
    }
}

/// The serving loop's state (all of it allocated before the loop starts).
struct Serving {
    server: DriveServer<SimArm>,
    recorder: Option<Recorder<PlantCycleRecord>>,
    counters: StatusCounters,
    stats: LoopStats,
    clock_mode: u8,
    prev: DriveServerStats,
    prev_status: u32,
    idle_republished: u64,
    clamp_reported: bool,
    max_periods: Option<u64>,
    stop_when_controller_leaves: bool,
}

impl Serving {
    /// Why to stop now, if at all (checked between periods).
    fn should_stop(&self, stop: &AtomicBool) -> Option<StopReason> {
        if stop.load(Ordering::Relaxed) {
            return Some(StopReason::Signal);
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
        let idle_ns = LOCKSTEP_POLL.as_nanos() as u64;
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
                LockstepOutcome::AwaitingFirstCommand => {}
                LockstepOutcome::Idle => {
                    // Let a controller that connects now (e.g. restarted) see a state.
                    // The same sample again (same seq and stamp); controllers drop duplicates.
                    let state = self.server.last_state();
                    if monotonic_now_ns().saturating_sub(state.stamp_ns) >= idle_ns {
                        self.server
                            .endpoint()
                            .publish_state(state)
                            .map_err(DriveServerError::Send)?;
                        self.idle_republished += 1;
                    }
                }
            }
        }
    }

    fn serve_realtime(
        &mut self,
        stop: &AtomicBool,
        mut lp: PeriodicLoop<MonotonicClock>,
    ) -> Result<StopReason, DriveServerError> {
        // State 0 at once, so that every tick below integrates a period.
        self.server.start(monotonic_now_ns())?;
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
    /// one. Realtime passes `from_loop`, having fed the status counters itself.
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
        let stamp = state.stamp_ns;
        if s.watchdog_trips > prev.watchdog_trips {
            self.event(
                stamp,
                event_code::WATCHDOG_TRIP,
                severity::FAULT,
                "watchdog: no fresh command for watchdog_ms; torque off until FAULT_RESET",
            );
        }
        if s.rejected_commands > prev.rejected_commands {
            self.event(
                stamp,
                event_code::COMMAND_REJECTED,
                severity::FAULT,
                rejection_text(state.status),
            );
        }
        if s.clamped_commands > prev.clamped_commands && !self.clamp_reported {
            self.clamp_reported = true;
            self.event(
                stamp,
                event_code::TORQUE_CLAMPED,
                severity::WARNING,
                "torque clamped to plant.torque_limit_nm (first time; all are counted)",
            );
        }
        if s.fault_resets > prev.fault_resets {
            self.event(
                stamp,
                event_code::FAULT_RESET,
                severity::INFO,
                "fault reset: latched faults cleared, torque off until ENABLED",
            );
        }
        let prev_status = std::mem::replace(&mut self.prev_status, state.status);
        if state.status & status::DRIVE_FAULT != 0 && prev_status & status::DRIVE_FAULT == 0 {
            self.event(
                stamp,
                event_code::PLANT_FAULT,
                severity::FAULT,
                "drive fault (simulated arm state not finite); torque off until FAULT_RESET",
            );
        }
    }

    /// Records the last published state.
    fn record_state(&mut self, fresh: bool, wake_ns: u64, lateness_ns: i64) {
        let state = *self.server.last_state();
        let lockstep = self.clock_mode == crate::record::clock_mode::LOCKSTEP;
        if let Some(recorder) = self.recorder.as_mut() {
            if lockstep {
                // Lockstep is not real time: the log must be complete, so wait for the writer
                // rather than drop (the real-time tick never waits).
                while recorder.free_slots() == 0 {
                    std::thread::sleep(std::time::Duration::from_micros(100));
                }
            }
            recorder.push(PlantCycleRecord {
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
            });
        }
    }

    fn event(&mut self, stamp_ns: u64, code: u32, severity: u8, text: &'static str) {
        let cycle = self.server.last_state().seq;
        if let Some(recorder) = self.recorder.as_mut() {
            recorder.push_event(EventRecord::new(stamp_ns, cycle, code, severity, text));
        }
    }
}

/// The event text of a rejection, from the state's detail bits.
fn rejection_text(bits: u32) -> &'static str {
    if bits & status::REJECTED_VERSION != 0 {
        "command rejected: wrong contract version; torque off until FAULT_RESET"
    } else if bits & status::REJECTED_DOF != 0 {
        "command rejected: wrong dof; torque off until FAULT_RESET"
    } else if bits & status::REJECTED_MODE != 0 {
        "command rejected: unknown mode; torque off until FAULT_RESET"
    } else if bits & status::REJECTED_NON_FINITE != 0 {
        "command rejected: non-finite torque; torque off until FAULT_RESET"
    } else {
        "command rejected; torque off until FAULT_RESET"
    }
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
    fn the_log_path_is_dir_stem_plant_mcap_with_the_overrides() {
        let mut opts = PlantOptions::new(Config::paper_default(), String::new());
        assert!(opts.record);
        assert_eq!(opts.clock(), PlantClock::Lockstep);
        opts.out_dir = Some(PathBuf::from("/tmp/x"));
        opts.log_stem = Some("run7".into());
        opts.clock = Some(PlantClock::Realtime);
        assert_eq!(opts.log_path(), PathBuf::from("/tmp/x/run7-plant.mcap"));
        assert_eq!(opts.clock(), PlantClock::Realtime);
        let default = PlantOptions::new(Config::paper_default(), String::new()).log_path();
        let name = default.file_name().unwrap().to_str().unwrap().to_owned();
        assert!(default.starts_with("runs"), "{default:?}");
        assert!(
            name.starts_with("paper-arm-2") && name.ends_with("-plant.mcap"),
            "{name}"
        );
    }

    #[test]
    fn a_duration_shorter_than_a_period_is_refused_before_anything_is_opened() {
        let mut opts = PlantOptions::new(Config::paper_default(), String::new());
        opts.duration_s = Some(1e-5);
        let stop = AtomicBool::new(true);
        let err = run_plant(opts.clone(), &stop).unwrap_err();
        assert!(matches!(err, PlantError::InvalidDuration { .. }), "{err}");
        opts.duration_s = Some(f64::NAN);
        assert!(matches!(
            run_plant(opts, &stop),
            Err(PlantError::InvalidDuration { .. })
        ));
    }

    #[test]
    fn rejection_texts_name_the_reason() {
        assert!(rejection_text(status::COMMAND_REJECTED | status::REJECTED_DOF).contains("dof"));
        assert!(rejection_text(status::REJECTED_NON_FINITE).contains("non-finite"));
        assert!(rejection_text(status::REJECTED_VERSION).contains("version"));
        assert!(rejection_text(status::REJECTED_MODE).contains("mode"));
    }
}
