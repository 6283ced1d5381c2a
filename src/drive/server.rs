//! The generic drive server: any [`Drive`] behind a [`DriveEndpoint`], in lockstep or
//! free-running mode (as the endpoint's [`DriveDescription`] says), with the start-up
//! handshake, the idle republication, the watchdog, validation, clamping and the fault latch.
//!
//! - Lockstep ([`DriveServer::lockstep_step`]): every received command advances the drive
//!   exactly one period and the new state is published at once; while no command arrives the
//!   newest state is republished every [`REPUBLISH_INTERVAL_MS`]. Deterministic, can run faster
//!   than real time.
//! - Free-running ([`DriveServer::tick`]): the caller's periodic timer calls `tick(now_ns)`
//!   once per period; the server applies the newest command (or holds the previous one and
//!   counts a missed period) and publishes the new state.
//!
//! Period, watchdog, torque limits and dof come from the description the endpoint published, so
//! what the drive announces is what it does. Nothing here allocates, locks or logs after
//! [`DriveServer::new`]; counters are read with [`DriveServer::stats`] from the caller's
//! non-real-time code. The serving loop around it is [`super::run_drive`].

use core::time::Duration;

use crate::contract::{
    monotonic_now_ns, CommandMode, ContractReceiveError, ContractSendError, ContractWaitError,
    DriveClock, DriveDescription, DriveEndpoint, JointState, StatusWord, TorqueCommand, MAX_DOF,
};

use super::{CycleTime, Drive, DriveFault};

/// While no command arrives (before the first one, and between controllers), a lockstep drive
/// republishes its newest state this often [ms], so that a controller that opens its reader
/// later receives a state to answer.
pub const REPUBLISH_INTERVAL_MS: u64 = 5;

/// Why a drive server could not be built or stopped serving.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DriveServerError {
    /// The drive's dof differs from the one its description announces.
    #[error("the drive has {drive} joints but its description announces {described}")]
    DofMismatch {
        /// [`Drive::dof`].
        drive: usize,
        /// The description's dof.
        described: usize,
    },
    /// `lockstep_step` on a free-running drive or `tick` on a lockstep one: the drive would do
    /// something else than it announced.
    #[error("the drive is described as {described} but was served as {served}")]
    WrongClock {
        /// The description's clock.
        described: DriveClock,
        /// The serving call's clock.
        served: DriveClock,
    },
    /// Publishing a state failed.
    #[error("cannot publish the joint state: {0}")]
    Send(#[source] ContractSendError),
    /// Receiving a command failed.
    #[error("cannot receive a torque command: {0}")]
    Receive(#[source] ContractReceiveError),
    /// Waiting for a command failed.
    #[error("cannot wait for a torque command: {0}")]
    Wait(#[source] ContractWaitError),
}

/// Counters of a [`DriveServer`], for logs and the conformance check.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveServerStats {
    /// Commands received (accepted or rejected).
    pub commands: u64,
    /// States published, including handshake repetitions and idle republications.
    pub states_published: u64,
    /// Periods advanced (calls of [`Drive::write`]).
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
    /// Lockstep: republications of the newest state while idle after the first command.
    pub idle_republished: u64,
    /// Lockstep: commands whose `answers_seq` was not the last published state's `seq`.
    pub out_of_sequence_commands: u64,
    /// Code of the last [`DriveFault`] reported by the drive (0: none).
    pub last_drive_fault_code: u32,
    /// Drive method calls that returned a [`DriveFault`].
    pub drive_faults: u64,
}

/// What one [`DriveServer::lockstep_step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepOutcome {
    /// A command arrived; the drive advanced one period and state `seq` was published.
    Advanced {
        /// `seq` of the published state.
        seq: u64,
    },
    /// No command yet; state 0 was republished (start-up handshake) if it was due.
    AwaitingFirstCommand,
    /// No command within the timeout after the first one; the newest state was republished if
    /// it was due (`republished`).
    Idle {
        /// Whether the newest state was republished.
        republished: bool,
    },
    /// No command for `watchdog_ms` while enabled: torque is off, state `seq` with
    /// `WATCHDOG_TRIPPED` was published.
    WatchdogTripped {
        /// `seq` of the published state.
        seq: u64,
    },
}

/// A [`Drive`] served in process, without IPC: the drive server's command handling
/// (validation, enable, clamping, fault latch, watchdog) and state building (`seq`, status
/// bits, `tau_applied`). [`DriveServer`] publishes its states; the in-process sim
/// ([`crate::sim::run_sim`]) hands them to the controller's cycle directly.
pub struct LocalDrive<D: Drive> {
    drive: D,
    period_ns: u64,
    tau_limit_nm: [f64; MAX_DOF],
    dof: usize,
    watchdog_ns: u64,
    state: JointState,
    /// A state has been built (the next new one gets the next `seq`).
    any_state: bool,
    first_command_seen: bool,
    enabled: bool,
    latched: StatusWord,
    period_bits: StatusWord,
    tau: [f64; MAX_DOF],
    last_command_ns: u64,
    stats: DriveServerStats,
}

impl<D: Drive> core::fmt::Debug for LocalDrive<D> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LocalDrive")
            .field("seq", &self.state.seq)
            .field("enabled", &self.enabled)
            .field("latched", &self.latched)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl<D: Drive> LocalDrive<D> {
    /// `drive` with the period, watchdog and torque limits of `description`; refuses a drive
    /// whose dof differs from it.
    pub fn new(drive: D, description: &DriveDescription) -> Result<Self, DriveServerError> {
        let dof = description.dof();
        let mismatch = DriveServerError::DofMismatch {
            drive: drive.dof(),
            described: dof,
        };
        if drive.dof() != dof {
            return Err(mismatch);
        }
        let state = JointState::zeroed(dof).map_err(|_| mismatch)?;
        Ok(Self {
            drive,
            period_ns: description.period_ns,
            tau_limit_nm: description.tau_limit_nm,
            dof,
            watchdog_ns: description.watchdog_ms.saturating_mul(1_000_000),
            state,
            any_state: false,
            first_command_seen: false,
            enabled: false,
            latched: StatusWord::EMPTY,
            period_bits: StatusWord::EMPTY,
            tau: [0.0; MAX_DOF],
            last_command_ns: 0,
            stats: DriveServerStats::default(),
        })
    }

    /// State 0 (read from the drive, disabled, awaiting the first command): call once, first.
    pub fn start(&mut self, now_ns: u64) -> &JointState {
        self.build_state(now_ns, false);
        self.stats.states_published += 1;
        &self.state
    }

    /// One lockstep period: applies `command`, advances the drive one period and returns the
    /// new state (as [`DriveServer::lockstep_step`] publishes it).
    pub fn step(&mut self, command: &TorqueCommand, now_ns: u64) -> &JointState {
        self.apply_lockstep(command, now_ns);
        self.build_state(now_ns, true);
        self.stats.states_published += 1;
        &self.state
    }

    /// The newest state.
    pub fn state(&self) -> &JointState {
        &self.state
    }

    /// The drive.
    pub fn drive(&self) -> &D {
        &self.drive
    }

    /// The drive, mutable (e.g. to inject a fault in a test).
    pub fn drive_mut(&mut self) -> &mut D {
        &mut self.drive
    }

    /// The counters.
    pub fn stats(&self) -> DriveServerStats {
        self.stats
    }

    /// True while the drive is enabled (applying commanded torque).
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// True once the first command has arrived.
    pub fn first_command_seen(&self) -> bool {
        self.first_command_seen
    }

    /// Consumes it and returns the drive.
    pub fn into_drive(self) -> D {
        self.drive
    }
    fn process_command(&mut self, cmd: &TorqueCommand, now_ns: u64) {
        self.first_command_seen = true;
        self.last_command_ns = now_ns;
        self.state.last_command_seq = cmd.seq;
        self.stats.commands += 1;
        if let Err(e) = cmd.validate(self.dof) {
            self.stats.rejected_commands += 1;
            self.latched |= StatusWord::COMMAND_REJECTED | e.rejection_bit();
            self.go_safe();
            return;
        }
        match cmd.mode() {
            Some(CommandMode::FaultReset) => {
                if !self.latched.is_empty() {
                    match self.drive.fault_reset() {
                        Ok(()) => {
                            self.latched = StatusWord::EMPTY;
                            self.stats.fault_resets += 1;
                        }
                        Err(fault) => self.note_fault(fault),
                    }
                }
                self.go_safe();
            }
            Some(CommandMode::Enabled) => {
                if !self.latched.is_empty() {
                    // Faulted: commands are ignored until FAULT_RESET.
                    self.tau = [0.0; MAX_DOF];
                    return;
                }
                if !self.enabled {
                    match self.drive.enable() {
                        Ok(()) => self.enabled = true,
                        Err(fault) => {
                            self.latch_fault(fault);
                            return;
                        }
                    }
                }
                let mut clamped = false;
                for (j, (out, cmd_tau)) in
                    self.tau[..self.dof].iter_mut().zip(cmd.tau()).enumerate()
                {
                    let limit = self.tau_limit_nm[j];
                    *out = cmd_tau.clamp(-limit, limit);
                    clamped |= *out != *cmd_tau;
                }
                if clamped {
                    self.stats.clamped_commands += 1;
                    self.period_bits |= StatusWord::TORQUE_CLAMPED;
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
            && !self.latched.intersects(StatusWord::WATCHDOG_TRIPPED)
            && now_ns.saturating_sub(self.last_command_ns) >= self.watchdog_ns
        {
            self.stats.watchdog_trips += 1;
            self.latched |= StatusWord::WATCHDOG_TRIPPED;
            self.go_safe();
            return true;
        }
        false
    }

    /// Records a fault the drive returned (its code and the count).
    fn note_fault(&mut self, fault: DriveFault) {
        self.stats.last_drive_fault_code = fault.code;
        self.stats.drive_faults += 1;
    }

    /// A fault the drive returned: latch `DRIVE_FAULT` and turn torque off.
    fn latch_fault(&mut self, fault: DriveFault) {
        self.note_fault(fault);
        self.latched |= StatusWord::DRIVE_FAULT;
        self.go_safe();
    }

    fn go_safe(&mut self) {
        let was_enabled = self.enabled;
        self.enabled = false;
        self.tau = [0.0; MAX_DOF];
        if was_enabled {
            if let Err(fault) = self.drive.disable() {
                self.note_fault(fault);
                self.latched |= StatusWord::DRIVE_FAULT;
            }
        }
    }

    /// A lockstep command: counted, applied, and one period advanced.
    fn apply_lockstep(&mut self, command: &TorqueCommand, now_ns: u64) {
        if command.answers_seq != self.state.seq {
            self.stats.out_of_sequence_commands += 1;
        }
        self.period_bits = StatusWord::EMPTY;
        self.process_command(command, now_ns);
        self.advance(now_ns);
    }

    fn time(&self, now_ns: u64) -> CycleTime {
        CycleTime {
            now_ns,
            period_ns: self.period_ns,
        }
    }

    /// Applies the period's torque (zero unless enabled) through [`Drive::write`].
    fn advance(&mut self, now_ns: u64) {
        if !self.enabled {
            self.tau = [0.0; MAX_DOF];
        }
        let time = self.time(now_ns);
        let written = self.drive.write(&time, &self.tau[..self.dof]);
        self.stats.periods += 1;
        match written {
            Ok(()) => self.state.tau_applied = self.tau,
            Err(fault) => {
                if !self.latched.intersects(StatusWord::DRIVE_FAULT) {
                    self.latch_fault(fault);
                } else {
                    self.note_fault(fault);
                }
                // What the device did with the torque is unknown; from now on it is zero.
                self.state.tau_applied = [0.0; MAX_DOF];
            }
        }
    }

    /// Reads the drive into the state and sets `seq` (the next one if `new_seq` and a state
    /// was built before), the stamp and the status bits.
    fn build_state(&mut self, now_ns: u64, new_seq: bool) {
        let dof = self.dof;
        let time = self.time(now_ns);
        let (q, qd) = (&mut self.state.q, &mut self.state.qd);
        if let Err(fault) = self.drive.read(&time, &mut q[..dof], &mut qd[..dof]) {
            if !self.latched.intersects(StatusWord::DRIVE_FAULT) {
                self.latch_fault(fault);
            } else {
                self.note_fault(fault);
            }
        }
        if new_seq && self.any_state {
            self.state.seq += 1;
        }
        self.any_state = true;
        self.state.stamp_ns = now_ns;
        let mut bits = self.latched | self.period_bits;
        if !self.enabled {
            bits |= StatusWord::DISABLED | StatusWord::TORQUE_OFF;
        }
        if !self.first_command_seen {
            bits |= StatusWord::AWAITING_FIRST_COMMAND;
        }
        self.state.status = bits;
    }
}

/// Runs a [`Drive`] behind the contract. Not `Send` (the endpoint is not): build it on the
/// thread that serves.
pub struct DriveServer<D: Drive> {
    local: LocalDrive<D>,
    endpoint: DriveEndpoint,
    clock: DriveClock,
    republish_ns: u64,
    last_publish_ns: u64,
    started: bool,
}

impl<D: Drive> core::fmt::Debug for DriveServer<D> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DriveServer")
            .field("description", self.endpoint.description())
            .field("seq", &self.local.state.seq)
            .field("enabled", &self.local.enabled)
            .field("latched", &self.local.latched)
            .field("stats", &self.local.stats)
            .finish_non_exhaustive()
    }
}

impl<D: Drive> DriveServer<D> {
    /// Wraps `drive` behind `endpoint`, with the period, watchdog, torque limits and clock of
    /// the description the endpoint published; refuses a drive whose dof differs from it.
    /// Publishes nothing yet.
    pub fn new(drive: D, endpoint: DriveEndpoint) -> Result<Self, DriveServerError> {
        let description = *endpoint.description();
        Ok(Self {
            local: LocalDrive::new(drive, &description)?,
            clock: description.clock().unwrap_or(DriveClock::Lockstep),
            republish_ns: REPUBLISH_INTERVAL_MS * 1_000_000,
            last_publish_ns: 0,
            endpoint,
            started: false,
        })
    }

    /// How the drive's time advances (from its description).
    pub fn clock(&self) -> DriveClock {
        self.clock
    }

    /// The drive's period [ns] (from its description).
    pub fn period_ns(&self) -> u64 {
        self.local.period_ns
    }

    /// True once the first command has arrived.
    pub fn first_command_seen(&self) -> bool {
        self.local.first_command_seen
    }

    /// The served drive.
    pub fn drive(&self) -> &D {
        &self.local.drive
    }

    /// The served drive, mutable (e.g. to inject a fault in a test).
    pub fn drive_mut(&mut self) -> &mut D {
        &mut self.local.drive
    }

    /// The contract endpoint.
    pub fn endpoint(&self) -> &DriveEndpoint {
        &self.endpoint
    }

    /// The counters.
    pub fn stats(&self) -> DriveServerStats {
        self.local.stats
    }

    /// The last published state (its `status` bits describe the server's state).
    pub fn last_state(&self) -> &JointState {
        &self.local.state
    }

    /// True while the drive is enabled (applying commanded torque).
    pub fn is_enabled(&self) -> bool {
        self.local.enabled
    }

    /// Consumes the server and returns the drive.
    pub fn into_drive(self) -> D {
        self.local.drive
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
    /// period and publishes the new state. Without one, trips the watchdog if due (publishing
    /// the trip at once), else republishes the newest state if the last publication is
    /// [`REPUBLISH_INTERVAL_MS`] old (state 0 before the first command). Call it with a timeout
    /// of at most [`REPUBLISH_INTERVAL_MS`].
    pub fn lockstep_step(
        &mut self,
        timeout: Duration,
    ) -> Result<LockstepOutcome, DriveServerError> {
        self.expect_clock(DriveClock::Lockstep)?;
        self.start(monotonic_now_ns())?;
        let command = match self.endpoint.wait_for_command(timeout) {
            Ok(Some(c)) => Some(c),
            // Timed out or interrupted (SIGCONT after a SIGSTOP, a stop signal): before the
            // watchdog judges the silence, take the newest command that may be waiting. After
            // a stall of this process the wait can end (EINTR, or a deadline passed while
            // stopped) without looking at the command that arrived meanwhile: that command
            // (often the controller's TORQUE_OFF) is applied, not tripped over.
            Ok(None) | Err(ContractWaitError::Interrupted) => self
                .endpoint
                .receive_command()
                .map_err(DriveServerError::Receive)?,
            Err(e) => return Err(DriveServerError::Wait(e)),
        };
        let now = monotonic_now_ns();
        match command {
            Some(cmd) => {
                self.local.apply_lockstep(&cmd, now);
                self.publish(now, true)?;
                Ok(LockstepOutcome::Advanced {
                    seq: self.local.state.seq,
                })
            }
            None if !self.local.first_command_seen => {
                if self.republish_due(now) {
                    self.local.stats.handshake_repeats += 1;
                    self.publish(now, false)?;
                }
                Ok(LockstepOutcome::AwaitingFirstCommand)
            }
            None => {
                if self.local.check_watchdog(now) {
                    self.local.period_bits = StatusWord::EMPTY;
                    self.publish(now, true)?;
                    return Ok(LockstepOutcome::WatchdogTripped {
                        seq: self.local.state.seq,
                    });
                }
                let republished = self.republish_due(now);
                if republished {
                    self.republish()?;
                }
                Ok(LockstepOutcome::Idle { republished })
            }
        }
    }

    /// One free-running period at `now_ns` (`CLOCK_MONOTONIC` [ns], from the caller's timer):
    /// applies the newest command or holds the previous torque (counting a missed period),
    /// checks the watchdog, advances the drive one period and publishes the new state.
    /// Returns the published state's `seq`.
    pub fn tick(&mut self, now_ns: u64) -> Result<u64, DriveServerError> {
        self.expect_clock(DriveClock::FreeRunning)?;
        if !self.started {
            // The first tick publishes state 0 and starts the clock: the initial state is a
            // sample like any other in free-running mode.
            self.start(now_ns)?;
            return Ok(self.local.state.seq);
        }
        self.local.period_bits = StatusWord::EMPTY;
        match self
            .endpoint
            .receive_command()
            .map_err(DriveServerError::Receive)?
        {
            Some(cmd) => self.local.process_command(&cmd, now_ns),
            None => {
                if self.local.first_command_seen {
                    self.local.stats.missed_periods += 1;
                    if self.local.enabled {
                        self.local.period_bits |= StatusWord::STALE_COMMAND;
                    }
                }
            }
        }
        self.local.check_watchdog(now_ns);
        self.local.advance(now_ns);
        self.publish(now_ns, true)?;
        Ok(self.local.state.seq)
    }

    /// Stop: torque off ([`Drive::disable`]), then one last state with `STOPPING`, and with
    /// `DRIVE_FAULT` too when the drive stops because it failed (`faulted`: e.g. its log's
    /// writer died), so that a controller does not take it for an orderly stop.
    pub fn shutdown(&mut self, now_ns: u64, faulted: bool) -> Result<(), DriveServerError> {
        self.local.go_safe();
        self.local.period_bits = if faulted {
            StatusWord::STOPPING | StatusWord::DRIVE_FAULT
        } else {
            StatusWord::STOPPING
        };
        self.publish(now_ns, true)
    }

    fn expect_clock(&self, served: DriveClock) -> Result<(), DriveServerError> {
        if self.clock != served {
            return Err(DriveServerError::WrongClock {
                described: self.clock,
                served,
            });
        }
        Ok(())
    }

    fn republish_due(&self, now_ns: u64) -> bool {
        now_ns.saturating_sub(self.last_publish_ns) >= self.republish_ns
    }

    /// The newest state again, unchanged (same `seq` and stamp): readers that opened after it
    /// was first written take it, the others drop it as already seen.
    fn republish(&mut self) -> Result<(), DriveServerError> {
        self.endpoint
            .publish_state(&self.local.state)
            .map_err(DriveServerError::Send)?;
        self.last_publish_ns = monotonic_now_ns();
        self.local.stats.idle_republished += 1;
        self.local.stats.states_published += 1;
        Ok(())
    }

    fn publish(&mut self, now_ns: u64, new_seq: bool) -> Result<(), DriveServerError> {
        self.local.build_state(now_ns, new_seq);
        self.endpoint
            .publish_state(&self.local.state)
            .map_err(DriveServerError::Send)?;
        self.last_publish_ns = now_ns;
        self.local.stats.states_published += 1;
        Ok(())
    }
}
