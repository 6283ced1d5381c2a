//! The generic drive server: any [`Drive`] behind a [`DriveEndpoint`], in lockstep or
//! free-running mode, with the start-up handshake, watchdog, validation, clamping and the fault
//! latch.
//!
//! - Lockstep ([`DriveServer::serve_lockstep`] or [`DriveServer::lockstep_step`]): every
//!   received command advances the drive exactly one period and the new state is published at
//!   once. Deterministic, can run faster than real time.
//! - Free-running ([`DriveServer::tick`]): the caller's periodic timer calls `tick(now_ns)`
//!   once per period; the server applies the newest command (or holds the previous one and
//!   counts a missed period) and publishes the new state.
//!
//! Nothing here allocates, locks or logs after [`DriveServer::new`]; counters are read with
//! [`DriveServer::stats`] from the caller's non-real-time code.

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;

use crate::contract::{
    mode, monotonic_now_ns, status, ContractReceiveError, ContractSendError, ContractWaitError,
    DriveEndpoint, JointState, TorqueCommand, MAX_DOF,
};

use super::Drive;

/// Default interval of the handshake repetition of state 0 [ms].
pub const DEFAULT_HANDSHAKE_INTERVAL_MS: u64 = 5;

/// Longest single wait in [`DriveServer::serve_lockstep`], bounding the stop-flag latency.
const MAX_IDLE_WAIT: Duration = Duration::from_millis(20);

/// Settings of a [`DriveServer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveServerConfig {
    /// Control period [ns]; passed to [`Drive::apply_torque`].
    pub period_ns: u64,
    /// No fresh command for this long while enabled trips the watchdog [ms].
    pub watchdog_ms: u64,
    /// Torque limit per joint [Nm]; commands beyond `±limit` are clamped and flagged.
    pub tau_limit_nm: [f64; MAX_DOF],
    /// Lockstep: how often state 0 is republished until the first command arrives [ms].
    pub handshake_interval_ms: u64,
}

impl DriveServerConfig {
    /// A configuration with the given period [ns], watchdog [ms] and the same torque limit
    /// [Nm] on every joint.
    pub fn new(period_ns: u64, watchdog_ms: u64, tau_limit_nm: f64) -> Self {
        Self {
            period_ns,
            watchdog_ms,
            tau_limit_nm: [tau_limit_nm; MAX_DOF],
            handshake_interval_ms: DEFAULT_HANDSHAKE_INTERVAL_MS,
        }
    }
}

/// Why a drive server could not be built or stopped serving.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DriveServerError {
    /// The drive reports a dof outside 1..=MAX_DOF.
    #[error("drive dof {dof} is out of range 1..={max}", max = MAX_DOF)]
    DofOutOfRange {
        /// The drive's dof.
        dof: usize,
    },
    /// A configuration value is unusable.
    #[error("invalid drive server configuration: {reason}")]
    InvalidConfig {
        /// What is wrong.
        reason: &'static str,
    },
    /// Publishing a state failed.
    #[error("cannot publish the joint state: {0}")]
    Send(ContractSendError),
    /// Receiving a command failed.
    #[error("cannot receive a torque command: {0}")]
    Receive(ContractReceiveError),
    /// Waiting for a command failed.
    #[error("cannot wait for a torque command: {0}")]
    Wait(ContractWaitError),
}

/// Counters of a [`DriveServer`], for logs and the conformance check.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveServerStats {
    /// Commands received (accepted or rejected).
    pub commands: u64,
    /// States published, including handshake repetitions.
    pub states_published: u64,
    /// Periods advanced (calls of [`Drive::apply_torque`]).
    pub periods: u64,
    /// Free-running: periods without a fresh command (the previous torque was held).
    pub missed_periods: u64,
    /// Commands rejected (version, dof, mode, non-finite).
    pub rejected_commands: u64,
    /// Commands with at least one torque clamped.
    pub clamped_commands: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Successful fault resets.
    pub fault_resets: u64,
    /// Lockstep: handshake repetitions of state 0.
    pub handshake_repeats: u64,
    /// Lockstep: commands whose `answers_seq` was not the last published state's `seq`.
    pub out_of_sequence_commands: u64,
    /// Code of the last [`super::DriveFault`] reported by the drive (0: none).
    pub last_drive_fault_code: u32,
}

/// What one [`DriveServer::lockstep_step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepOutcome {
    /// A command arrived; the drive advanced one period and state `seq` was published.
    Advanced {
        /// `seq` of the published state.
        seq: u64,
    },
    /// No command yet; state 0 was republished (start-up handshake).
    AwaitingFirstCommand,
    /// No command within the timeout; nothing was published.
    Idle,
    /// No command for `watchdog_ms` while enabled: torque is off, state `seq` with
    /// `WATCHDOG_TRIPPED` was published.
    WatchdogTripped {
        /// `seq` of the published state.
        seq: u64,
    },
}

/// Runs a [`Drive`] behind the contract. Not `Send` (the endpoint is not): build it on the
/// thread that serves.
pub struct DriveServer<D: Drive> {
    drive: D,
    endpoint: DriveEndpoint,
    config: DriveServerConfig,
    dof: usize,
    watchdog_ns: u64,
    state: JointState,
    started: bool,
    first_command_seen: bool,
    enabled: bool,
    latched: u32,
    period_bits: u32,
    tau: [f64; MAX_DOF],
    last_command_ns: u64,
    stats: DriveServerStats,
}

impl<D: Drive> core::fmt::Debug for DriveServer<D> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DriveServer")
            .field("drive", &self.drive.name())
            .field("config", &self.config)
            .field("seq", &self.state.seq)
            .field("enabled", &self.enabled)
            .field("latched", &self.latched)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl<D: Drive> DriveServer<D> {
    /// Wraps `drive` behind `endpoint`. Checks the dof and the configuration; publishes nothing
    /// yet.
    pub fn new(
        drive: D,
        endpoint: DriveEndpoint,
        config: DriveServerConfig,
    ) -> Result<Self, DriveServerError> {
        let dof = drive.dof();
        if dof == 0 || dof > MAX_DOF {
            return Err(DriveServerError::DofOutOfRange { dof });
        }
        if config.period_ns == 0 {
            return Err(DriveServerError::InvalidConfig {
                reason: "period_ns must be positive",
            });
        }
        if config.watchdog_ms == 0 {
            return Err(DriveServerError::InvalidConfig {
                reason: "watchdog_ms must be positive",
            });
        }
        if config.handshake_interval_ms == 0 {
            return Err(DriveServerError::InvalidConfig {
                reason: "handshake_interval_ms must be positive",
            });
        }
        if !config.tau_limit_nm[..dof]
            .iter()
            .all(|l| l.is_finite() && *l > 0.0)
        {
            return Err(DriveServerError::InvalidConfig {
                reason: "tau_limit_nm must be finite and positive for every joint",
            });
        }
        let state = JointState::zeroed(dof).map_err(|_| DriveServerError::DofOutOfRange { dof })?;
        Ok(Self {
            drive,
            endpoint,
            config,
            dof,
            watchdog_ns: config.watchdog_ms.saturating_mul(1_000_000),
            state,
            started: false,
            first_command_seen: false,
            enabled: false,
            latched: 0,
            period_bits: 0,
            tau: [0.0; MAX_DOF],
            last_command_ns: 0,
            stats: DriveServerStats::default(),
        })
    }

    /// The served drive.
    pub fn drive(&self) -> &D {
        &self.drive
    }

    /// The served drive, mutable (e.g. to inject a fault in a test).
    pub fn drive_mut(&mut self) -> &mut D {
        &mut self.drive
    }

    /// The contract endpoint.
    pub fn endpoint(&self) -> &DriveEndpoint {
        &self.endpoint
    }

    /// The counters.
    pub fn stats(&self) -> DriveServerStats {
        self.stats
    }

    /// The last published state (its `status` bits describe the server's state).
    pub fn last_state(&self) -> &JointState {
        &self.state
    }

    /// True while the drive is enabled (applying commanded torque).
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Consumes the server and returns the drive.
    pub fn into_drive(self) -> D {
        self.drive
    }

    /// Publishes state 0 once (both modes call it implicitly on first use).
    pub fn start(&mut self, now_ns: u64) -> Result<(), DriveServerError> {
        if !self.started {
            self.started = true;
            self.publish(now_ns, false)?;
        }
        Ok(())
    }

    /// One lockstep iteration: waits up to `timeout` for a command; on a command advances one
    /// period and publishes the new state; before the first command republishes state 0.
    pub fn lockstep_step(
        &mut self,
        timeout: Duration,
    ) -> Result<LockstepOutcome, DriveServerError> {
        self.start(monotonic_now_ns())?;
        let command = match self.endpoint.wait_for_command(timeout) {
            Ok(c) => c,
            Err(ContractWaitError::Interrupted) => None,
            Err(e) => return Err(DriveServerError::Wait(e)),
        };
        let now = monotonic_now_ns();
        match command {
            Some(cmd) => {
                if cmd.answers_seq != self.state.seq {
                    self.stats.out_of_sequence_commands += 1;
                }
                self.period_bits = 0;
                self.process_command(&cmd, now);
                self.check_drive_fault();
                self.advance();
                self.publish(now, true)?;
                Ok(LockstepOutcome::Advanced {
                    seq: self.state.seq,
                })
            }
            None if !self.first_command_seen => {
                self.stats.handshake_repeats += 1;
                self.publish(now, false)?;
                Ok(LockstepOutcome::AwaitingFirstCommand)
            }
            None => {
                if self.check_watchdog(now) {
                    self.period_bits = 0;
                    self.publish(now, true)?;
                    return Ok(LockstepOutcome::WatchdogTripped {
                        seq: self.state.seq,
                    });
                }
                Ok(LockstepOutcome::Idle)
            }
        }
    }

    /// Serves in lockstep until `stop` is set, then calls [`Self::shutdown`]. Wakes at least
    /// every 20 ms to check `stop` and the watchdog.
    pub fn serve_lockstep(
        &mut self,
        stop: &AtomicBool,
    ) -> Result<DriveServerStats, DriveServerError> {
        let handshake = Duration::from_millis(self.config.handshake_interval_ms);
        let watchdog = Duration::from_millis(self.config.watchdog_ms);
        while !stop.load(Ordering::Relaxed) {
            let timeout = if self.first_command_seen {
                watchdog.min(MAX_IDLE_WAIT)
            } else {
                handshake.min(MAX_IDLE_WAIT)
            };
            self.lockstep_step(timeout)?;
        }
        self.shutdown(monotonic_now_ns())?;
        Ok(self.stats)
    }

    /// One free-running period at `now_ns` (`CLOCK_MONOTONIC` [ns], from the caller's timer):
    /// applies the newest command or holds the previous torque (counting a missed period),
    /// checks the watchdog, advances the drive one period and publishes the new state.
    /// Returns the published state's `seq`.
    pub fn tick(&mut self, now_ns: u64) -> Result<u64, DriveServerError> {
        if !self.started {
            // The first tick publishes state 0 and starts the clock: the initial state is a
            // sample like any other in free-running mode.
            self.start(now_ns)?;
            return Ok(self.state.seq);
        }
        self.period_bits = 0;
        match self
            .endpoint
            .receive_command()
            .map_err(DriveServerError::Receive)?
        {
            Some(cmd) => self.process_command(&cmd, now_ns),
            None => {
                if self.first_command_seen {
                    self.stats.missed_periods += 1;
                    if self.enabled {
                        self.period_bits |= status::STALE_COMMAND;
                    }
                }
            }
        }
        self.check_watchdog(now_ns);
        self.check_drive_fault();
        self.advance();
        self.publish(now_ns, true)?;
        Ok(self.state.seq)
    }

    /// Orderly stop: torque off ([`Drive::disable`]), then one last state with `STOPPING`.
    pub fn shutdown(&mut self, now_ns: u64) -> Result<(), DriveServerError> {
        self.go_safe();
        self.period_bits = status::STOPPING;
        self.publish(now_ns, true)
    }

    fn process_command(&mut self, cmd: &TorqueCommand, now_ns: u64) {
        self.first_command_seen = true;
        self.last_command_ns = now_ns;
        self.state.last_command_seq = cmd.seq;
        self.stats.commands += 1;
        if let Err(e) = cmd.validate(self.dof) {
            self.stats.rejected_commands += 1;
            self.latched |= status::COMMAND_REJECTED | e.rejection_bit();
            self.go_safe();
            return;
        }
        match cmd.mode {
            mode::FAULT_RESET => {
                if self.latched != 0 {
                    match self.drive.fault_reset() {
                        Ok(()) => {
                            self.latched = 0;
                            self.stats.fault_resets += 1;
                        }
                        Err(fault) => self.stats.last_drive_fault_code = fault.code,
                    }
                }
                self.go_safe();
            }
            mode::ENABLED => {
                if self.latched != 0 {
                    // Faulted: commands are ignored until FAULT_RESET.
                    self.tau = [0.0; MAX_DOF];
                    return;
                }
                if !self.enabled {
                    match self.drive.enable() {
                        Ok(()) => self.enabled = true,
                        Err(fault) => {
                            self.stats.last_drive_fault_code = fault.code;
                            self.latched |= status::DRIVE_FAULT;
                            self.go_safe();
                            return;
                        }
                    }
                }
                let mut clamped = false;
                for (j, (out, cmd_tau)) in
                    self.tau[..self.dof].iter_mut().zip(cmd.tau()).enumerate()
                {
                    let limit = self.config.tau_limit_nm[j];
                    *out = cmd_tau.clamp(-limit, limit);
                    clamped |= *out != *cmd_tau;
                }
                if clamped {
                    self.stats.clamped_commands += 1;
                    self.period_bits |= status::TORQUE_CLAMPED;
                }
            }
            // TORQUE_OFF (validate() admits only known modes).
            _ => self.go_safe(),
        }
    }

    /// Trips the watchdog if enabled and no command came for `watchdog_ms`; true if it tripped
    /// now.
    fn check_watchdog(&mut self, now_ns: u64) -> bool {
        if self.enabled
            && self.latched & status::WATCHDOG_TRIPPED == 0
            && now_ns.saturating_sub(self.last_command_ns) >= self.watchdog_ns
        {
            self.stats.watchdog_trips += 1;
            self.latched |= status::WATCHDOG_TRIPPED;
            self.go_safe();
            return true;
        }
        false
    }

    fn check_drive_fault(&mut self) {
        if let Some(fault) = self.drive.fault() {
            self.stats.last_drive_fault_code = fault.code;
            if self.latched & status::DRIVE_FAULT == 0 {
                self.latched |= status::DRIVE_FAULT;
                self.go_safe();
            }
        }
    }

    fn go_safe(&mut self) {
        if self.enabled {
            self.drive.disable();
        }
        self.enabled = false;
        self.tau = [0.0; MAX_DOF];
    }

    fn advance(&mut self) {
        if !self.enabled {
            self.tau = [0.0; MAX_DOF];
        }
        self.drive
            .apply_torque(&self.tau[..self.dof], self.config.period_ns);
        self.stats.periods += 1;
        self.state.tau_applied = self.tau;
    }

    fn publish(&mut self, now_ns: u64, new_seq: bool) -> Result<(), DriveServerError> {
        let dof = self.dof;
        let (q, qd) = (&mut self.state.q, &mut self.state.qd);
        self.drive.read_state(&mut q[..dof], &mut qd[..dof]);
        if new_seq && self.stats.states_published > 0 {
            self.state.seq += 1;
        }
        self.state.stamp_ns = now_ns;
        let mut bits = self.latched | self.period_bits;
        if !self.enabled {
            bits |= status::DISABLED | status::TORQUE_OFF;
        }
        if !self.first_command_seen {
            bits |= status::AWAITING_FIRST_COMMAND;
        }
        self.state.status = bits;
        self.endpoint
            .publish_state(&self.state)
            .map_err(DriveServerError::Send)?;
        self.stats.states_published += 1;
        Ok(())
    }
}
