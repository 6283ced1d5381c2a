//! `halc conformance`: connects to any running drive through the contract (as a controller)
//! and checks that it behaves as `docs/contract.md` requires, one named check at a time.
//!
//! What the drive is (period, watchdog, dof, torque limits, clock) is read from the drive's own
//! [`DriveDescription`], and the checks hold the drive to it. The checks run in this order,
//! each leaving the drive enabled (or trying to) for the next:
//!
//! | check | what passes |
//! |---|---|
//! | `description` | the drive publishes a valid description (contract version, clock, period, watchdog, dof 1..=8, UTF-8 joint names, finite positive limits) and its first state has the described dof |
//! | `handshake` | a state with `AWAITING_FIRST_COMMAND`, `DISABLED`, `TORQUE_OFF`, the described dof and finite values is announced (repeated until the first command by a lockstep drive; new states every period by a free-running one, as described); the first `ENABLED` command is answered and clears `AWAITING_FIRST_COMMAND` and `DISABLED` |
//! | `timing` | `latency_cycles` zero-torque commands, each sent on receipt of a state: at most `max_late_fraction` of them late (see below) |
//! | `torque-off` | `TORQUE_OFF` carrying a non-zero probe torque is answered with zero `tau_applied`, `TORQUE_OFF` and `DISABLED`, no fault; `ENABLED` resumes |
//! | `watchdog` | with commands stopped, a state with `WATCHDOG_TRIPPED`, `TORQUE_OFF` and zero torque arrives within `watchdog_ms + watchdog_slack_ms` of the last command (and not before half of `watchdog_ms`) |
//! | `stays-tripped` | `ENABLED` commands (probe torque) while tripped keep `WATCHDOG_TRIPPED` and zero torque |
//! | `reset-recovery` | `FAULT_RESET` clears the fault bits but keeps torque off and `DISABLED`; the next `ENABLED` applies the probe torque |
//! | `reject-nan` | an `ENABLED` command with a NaN torque gives `COMMAND_REJECTED`, `REJECTED_NON_FINITE`, torque off |
//! | `reject-wrong-dof` | an `ENABLED` command with another dof gives `COMMAND_REJECTED`, `REJECTED_DOF`, torque off |
//! | `clamp` | a torque of 1.5 x the described limit is applied as the limit with `TORQUE_CLAMPED` and no fault |
//!
//! Timing rule (robust on a loaded machine): a command is *on time* when its answer, the state
//! whose `last_command_seq` is the command's `seq`, is the state right after the one it
//! answered (`seq == answers_seq + 1`: the drive did not advance a period without it) and, for
//! a lockstep drive, arrived within one period of sending. A free-running drive answers at its
//! next tick, so its latency includes its own tick jitter and is reported, not bounded. The
//! check fails when the median latency of a lockstep drive exceeds the period (the drive is
//! systematically too slow), or when more than `max_late_fraction` (default 20 %) of the
//! commands are late or unanswered within `answer_timeout`. The tail allowance is wide on
//! purpose: on a loaded 2-core VM a three-hop chain (conformance, bridge, device process) was
//! measured with 7 % of the round trips beyond 1 ms while its median stayed at 0.1 ms; the
//! median catches a slow drive, the fraction catches one that misses often. On a dedicated
//! real-time machine tighten `max_late_fraction` (e.g. 0.001).
//!
//! Safety: the run enables the drive, applies zero torque for the timing check, and a small
//! probe torque (`probe_torque_nm`, default 0.1 Nm) and, for `clamp`, the declared limit for one
//! period at a time. Run it on a test bench or with the arm supported.

use core::fmt;
use core::time::Duration;
use std::time::Instant;

use serde::Serialize;

use crate::contract::{
    monotonic_now_ns, CommandMode, ContractOpenError, ContractReceiveError, ContractSendError,
    ContractWaitError, ControllerEndpoint, DriveClock, DriveDescription, JointState, StatusWord,
    TorqueCommand, MAX_DOF,
};

/// Names of the checks, in the order they run.
pub mod check {
    /// A valid description, consistent with the first state.
    pub const DESCRIPTION: &str = "description";
    /// State 0 announced, first command answered.
    pub const HANDSHAKE: &str = "handshake";
    /// Commands answered within the period.
    pub const TIMING: &str = "timing";
    /// `TORQUE_OFF` honoured.
    pub const TORQUE_OFF: &str = "torque-off";
    /// The watchdog trips when commands stop.
    pub const WATCHDOG: &str = "watchdog";
    /// A tripped drive ignores `ENABLED` until reset.
    pub const STAYS_TRIPPED: &str = "stays-tripped";
    /// Recovery only by `FAULT_RESET` then `ENABLED`.
    pub const RESET_RECOVERY: &str = "reset-recovery";
    /// NaN torque rejected.
    pub const REJECT_NAN: &str = "reject-nan";
    /// Wrong-dof command rejected.
    pub const REJECT_WRONG_DOF: &str = "reject-wrong-dof";
    /// Over-limit torque clamped.
    pub const CLAMP: &str = "clamp";
    /// All names in run order.
    pub const ALL: [&str; 10] = [
        DESCRIPTION,
        HANDSHAKE,
        TIMING,
        TORQUE_OFF,
        WATCHDOG,
        STAYS_TRIPPED,
        RESET_RECOVERY,
        REJECT_NAN,
        REJECT_WRONG_DOF,
        CLAMP,
    ];
}

/// How hard the conformance run tests (what the drive is comes from its description).
#[derive(Debug, Clone, PartialEq)]
pub struct ConformanceOptions {
    /// How long to wait for the drive's services and its first state.
    pub connect_timeout: Duration,
    /// How long to wait for the answer to one command before counting it as missing; at least
    /// 50 of the drive's periods.
    pub answer_timeout: Duration,
    /// Commands sent by the timing check.
    pub latency_cycles: u32,
    /// Largest fraction of late or missing commands the timing check accepts (0..1); see the
    /// module documentation for the rule.
    pub max_late_fraction: f64,
    /// Allowance on top of the described `watchdog_ms` for the trip to be seen, plus two of the
    /// drive's periods [ms].
    pub watchdog_slack_ms: u64,
    /// Torque used to see whether a drive applies a command [Nm]; must be non-zero and within
    /// the drive's described limits.
    pub probe_torque_nm: f64,
}

impl Default for ConformanceOptions {
    /// Connect timeout 10 s, answer timeout 100 ms (at least 50 periods), 1000 timing cycles,
    /// 20 % late allowed, watchdog slack 100 ms (+ 2 periods), probe 0.1 Nm.
    fn default() -> Self {
        Self {
            connect_timeout: Duration::from_secs(10),
            answer_timeout: Duration::from_millis(100),
            latency_cycles: 1000,
            max_late_fraction: 0.2,
            watchdog_slack_ms: 100,
            probe_torque_nm: 0.1,
        }
    }
}

impl ConformanceOptions {
    fn validate(&self) -> Result<(), ConformanceError> {
        let invalid = |reason| Err(ConformanceError::InvalidOptions { reason });
        if self.latency_cycles == 0 {
            return invalid("latency_cycles must be positive");
        }
        if !(0.0..1.0).contains(&self.max_late_fraction) {
            return invalid("max_late_fraction must be in [0, 1)");
        }
        if !self.probe_torque_nm.is_finite() || self.probe_torque_nm == 0.0 {
            return invalid("probe_torque_nm must be finite and non-zero");
        }
        Ok(())
    }
}

/// Why the conformance run could not be carried out (a failed check is not an error: it is in
/// the report).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConformanceError {
    /// An option is unusable.
    #[error("invalid conformance options: {reason}")]
    InvalidOptions {
        /// What is wrong.
        reason: &'static str,
    },
    /// The probe torque exceeds a limit the drive describes.
    #[error(
        "probe_torque_nm {probe_nm} exceeds the drive's tau_limit_nm[{joint}] = {limit_nm}: \
         choose a smaller probe"
    )]
    ProbeOverLimit {
        /// The probe [Nm].
        probe_nm: f64,
        /// The joint.
        joint: usize,
        /// Its limit [Nm].
        limit_nm: f64,
    },
    /// The drive's services could not be opened (not running, other contract version, no
    /// description, a controller already connected, ...).
    #[error("cannot connect to the drive: {0}")]
    Connect(#[source] ContractOpenError),
    /// The description could not be read.
    #[error("cannot read the drive's description: {0}")]
    Description(#[source] ContractReceiveError),
    /// Writing a command failed.
    #[error("cannot send a command: {0}")]
    Send(#[source] ContractSendError),
    /// Waiting for a state failed (or a signal interrupted the run).
    #[error("cannot wait for a state: {0}")]
    Wait(#[source] ContractWaitError),
}

/// Result of one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckOutcome {
    /// The drive behaved as required.
    Pass,
    /// It did not; the message says how.
    Fail,
    /// Not applicable (e.g. `clamp` without declared limits).
    Skipped,
}

/// One named check with its outcome and a message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CheckResult {
    /// One of [`check`]'s names.
    pub name: &'static str,
    /// Pass, fail or skipped.
    pub outcome: CheckOutcome,
    /// What was observed.
    pub message: String,
}

/// Command -> answer latency of the timing check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Commands sent.
    pub cycles: u32,
    /// Commands answered within `answer_timeout`.
    pub answered: u32,
    /// Commands late by the timing rule (including unanswered ones).
    pub late: u32,
    /// Commands not answered within `answer_timeout`.
    pub missed: u32,
    /// The period [us].
    pub period_us: f64,
    /// Median latency [us].
    pub p50_us: f64,
    /// 99th percentile latency [us].
    pub p99_us: f64,
    /// Largest latency [us].
    pub max_us: f64,
}

/// The outcome of a conformance run: a pass/fail table (`Display`) and JSON (`Serialize`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConformanceReport {
    /// The robot name whose services were checked.
    pub robot: String,
    /// The drive's name (from its description; empty if none was read).
    pub drive: String,
    /// The described clock (`None` if no valid description was read).
    pub clock: Option<DriveClock>,
    /// The described dof.
    pub dof: usize,
    /// The described period [ns].
    pub period_ns: u64,
    /// The described watchdog [ms].
    pub watchdog_ms: u64,
    /// The described torque limits [Nm].
    pub tau_limit_nm: Vec<f64>,
    /// The described joint names.
    pub joint_names: Vec<String>,
    /// The checks in run order.
    pub checks: Vec<CheckResult>,
    /// The timing check's latency figures, if it ran.
    pub latency: Option<LatencySummary>,
}

impl ConformanceReport {
    /// True when no check failed (skipped checks do not fail the run).
    pub fn all_passed(&self) -> bool {
        self.checks.iter().all(|c| c.outcome != CheckOutcome::Fail)
    }

    /// The result of the check `name`.
    pub fn check(&self, name: &str) -> Option<&CheckResult> {
        self.checks.iter().find(|c| c.name == name)
    }

    /// The names of the failed checks.
    pub fn failed(&self) -> Vec<&'static str> {
        self.checks
            .iter()
            .filter(|c| c.outcome == CheckOutcome::Fail)
            .map(|c| c.name)
            .collect()
    }
}

impl fmt::Display for ConformanceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let clock = self
            .clock
            .map_or("unknown clock".to_string(), |m| m.to_string());
        writeln!(
            f,
            "conformance of the drive '{}' of robot '{}' ({clock}, dof {}, period {} us, watchdog \
             {} ms, joints {}, limits {:?} Nm)",
            self.drive,
            self.robot,
            self.dof,
            self.period_ns as f64 / 1e3,
            self.watchdog_ms,
            self.joint_names.join(", "),
            self.tau_limit_nm
        )?;
        let width = check::ALL.iter().map(|n| n.len()).max().unwrap_or(0);
        writeln!(f, "  {:<width$}  {:<6}  message", "check", "result")?;
        for c in &self.checks {
            let result = match c.outcome {
                CheckOutcome::Pass => "PASS",
                CheckOutcome::Fail => "FAIL",
                CheckOutcome::Skipped => "SKIP",
            };
            writeln!(f, "  {:<width$}  {result:<6}  {}", c.name, c.message)?;
        }
        if let Some(l) = &self.latency {
            writeln!(
                f,
                "  latency over {} commands: p50 {:.1} us, p99 {:.1} us, max {:.1} us; {} late, {} missed (period {:.0} us)",
                l.cycles, l.p50_us, l.p99_us, l.max_us, l.late, l.missed, l.period_us
            )?;
        }
        let count = |o| self.checks.iter().filter(|c| c.outcome == o).count();
        write!(
            f,
            "{}: {} passed, {} failed, {} skipped",
            if self.all_passed() { "PASS" } else { "FAIL" },
            count(CheckOutcome::Pass),
            count(CheckOutcome::Fail),
            count(CheckOutcome::Skipped)
        )
    }
}

/// Runs every check against the drive of `robot` and returns the report. Takes the controller
/// role: fails with [`ConformanceError::Connect`] while a controller is connected. Leaves the
/// drive with a `TORQUE_OFF` command.
pub fn run(robot: &str, opts: &ConformanceOptions) -> Result<ConformanceReport, ConformanceError> {
    opts.validate()?;
    let mut ctrl = ControllerEndpoint::wait_for_drive(robot, opts.connect_timeout)
        .map_err(ConformanceError::Connect)?;
    let mut report = ConformanceReport {
        robot: robot.to_string(),
        drive: String::new(),
        clock: None,
        dof: 0,
        period_ns: 0,
        watchdog_ms: 0,
        tau_limit_nm: Vec::new(),
        joint_names: Vec::new(),
        checks: Vec::with_capacity(check::ALL.len()),
        latency: None,
    };
    // The description is read after the first state (the drive writes it before that state).
    let first = ctrl
        .wait_for_state(opts.connect_timeout)
        .map_err(ConformanceError::Wait)?;
    let description = ctrl.description().map_err(ConformanceError::Description)?;
    let verdict = describe(&description, first.as_ref());
    let described = verdict.is_ok();
    if description.validate().is_ok() {
        report.drive = description.drive_name().to_owned();
        report.clock = description.clock();
        report.dof = description.dof();
        report.period_ns = description.period_ns;
        report.watchdog_ms = description.watchdog_ms;
        report.tau_limit_nm = description.tau_limit_nm().to_vec();
        report.joint_names = description.joint_names().map(str::to_owned).collect();
    }
    report.checks.push(result(check::DESCRIPTION, verdict));
    if !described {
        not_run(
            &mut report,
            &check::ALL[1..],
            "the description check failed",
        );
        return Ok(report);
    }
    if let Some((joint, limit_nm)) = description
        .tau_limit_nm()
        .iter()
        .copied()
        .enumerate()
        .find(|(_, l)| opts.probe_torque_nm.abs() > *l)
    {
        return Err(ConformanceError::ProbeOverLimit {
            probe_nm: opts.probe_torque_nm,
            joint,
            limit_nm,
        });
    }
    let mut probe = Probe::new(ctrl, opts, &description, first);
    let result = run_checks(&mut probe, &mut report);
    // Leave the drive safe whatever happened; a failure here does not hide the report.
    let _ = probe.send(probe.command(CommandMode::TorqueOff, 0.0));
    result.map(|()| report)
}

/// The `description` check: valid, and consistent with the first state if one came.
fn describe(description: &DriveDescription, first: Option<&JointState>) -> Verdict {
    if let Err(e) = description.validate() {
        return Err(format!("invalid description: {e}"));
    }
    if let Some(first) = first.filter(|s| s.dof() != description.dof()) {
        return Err(format!(
            "the first state has dof {}, the description {}",
            first.dof, description.dof
        ));
    }
    Ok(description.to_string())
}

/// Marks `names` as failed because they could not run.
fn not_run(report: &mut ConformanceReport, names: &[&'static str], why: &str) {
    for name in names {
        report.checks.push(CheckResult {
            name,
            outcome: CheckOutcome::Fail,
            message: format!("not run: {why}"),
        });
    }
}

fn run_checks(probe: &mut Probe, report: &mut ConformanceReport) -> Result<(), ConformanceError> {
    let handshake = probe.handshake()?;
    let connected = handshake.is_ok();
    report.checks.push(result(check::HANDSHAKE, handshake));
    if !connected {
        not_run(report, &check::ALL[2..], "the handshake failed");
        return Ok(());
    }

    let (timing, latency) = probe.timing()?;
    report.latency = latency;
    report.checks.push(result(check::TIMING, timing));
    let torque_off = probe.torque_off()?;
    report.checks.push(result(check::TORQUE_OFF, torque_off));

    let watchdog = probe.watchdog()?;
    let tripped = watchdog.is_ok();
    report.checks.push(result(check::WATCHDOG, watchdog));
    if tripped {
        let stays = probe.stays_tripped()?;
        report.checks.push(result(check::STAYS_TRIPPED, stays));
        let recovery = probe.reset_recovery()?;
        report.checks.push(result(check::RESET_RECOVERY, recovery));
    } else {
        not_run(
            report,
            &[check::STAYS_TRIPPED, check::RESET_RECOVERY],
            "needs a tripped watchdog (see watchdog)",
        );
    }

    let mut nan = probe.command(CommandMode::Enabled, probe.opts.probe_torque_nm);
    nan.tau[0] = f64::NAN;
    let reject_nan =
        probe.rejection(nan, StatusWord::REJECTED_NON_FINITE, "REJECTED_NON_FINITE")?;
    report.checks.push(result(check::REJECT_NAN, reject_nan));

    let mut wrong = probe.command(CommandMode::Enabled, probe.opts.probe_torque_nm);
    wrong.dof = if probe.dof < MAX_DOF {
        probe.dof as u32 + 1
    } else {
        probe.dof as u32 - 1
    };
    let reject_dof = probe.rejection(wrong, StatusWord::REJECTED_DOF, "REJECTED_DOF")?;
    report
        .checks
        .push(result(check::REJECT_WRONG_DOF, reject_dof));

    let limits = probe.tau_limit_nm;
    let clamp = probe.clamp(&limits)?;
    report.checks.push(result(check::CLAMP, clamp));
    Ok(())
}

/// A check's verdict: `Ok(what passed)` or `Err(what failed)`.
type Verdict = Result<String, String>;

fn result(name: &'static str, verdict: Verdict) -> CheckResult {
    match verdict {
        Ok(message) => CheckResult {
            name,
            outcome: CheckOutcome::Pass,
            message,
        },
        Err(message) => CheckResult {
            name,
            outcome: CheckOutcome::Fail,
            message,
        },
    }
}

/// Largest |tau_applied| still counted as zero [Nm].
const ZERO_TOLERANCE_NM: f64 = 1e-9;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 + 1e-6 * b.abs()
}

/// The controller side of a conformance run, with what the drive described.
struct Probe<'a> {
    ctrl: ControllerEndpoint,
    opts: &'a ConformanceOptions,
    clock: DriveClock,
    dof: usize,
    period_ns: u64,
    watchdog_ms: u64,
    watchdog_slack_ms: u64,
    tau_limit_nm: [f64; MAX_DOF],
    answer_timeout: Duration,
    next_seq: u64,
    /// The first state, taken before the description was read.
    first: Option<JointState>,
    last: JointState,
}

impl<'a> Probe<'a> {
    fn new(
        ctrl: ControllerEndpoint,
        opts: &'a ConformanceOptions,
        description: &DriveDescription,
        first: Option<JointState>,
    ) -> Self {
        let period_ns = description.period_ns;
        let period = Duration::from_nanos(period_ns);
        Self {
            ctrl,
            opts,
            clock: description.clock().unwrap_or(DriveClock::Lockstep),
            dof: description.dof(),
            period_ns,
            watchdog_ms: description.watchdog_ms,
            watchdog_slack_ms: opts.watchdog_slack_ms + 2 * period_ns.div_ceil(1_000_000),
            tau_limit_nm: description.tau_limit_nm,
            answer_timeout: opts.answer_timeout.max(period * 50),
            next_seq: 1,
            first,
            last: first.unwrap_or_else(|| {
                JointState::zeroed(description.dof()).expect("a valid description's dof")
            }),
        }
    }

    fn dof(&self) -> usize {
        self.dof
    }

    /// A command of `mode` with `tau_nm` on every joint.
    fn command(&self, mode: CommandMode, tau_nm: f64) -> TorqueCommand {
        let mut cmd = TorqueCommand::zero(self.dof(), mode).expect("dof and mode are valid");
        cmd.tau[..self.dof()].fill(tau_nm);
        cmd
    }

    /// Sends `cmd` answering the last state; returns its `seq` and the send time.
    fn send(&mut self, mut cmd: TorqueCommand) -> Result<(u64, Instant), ConformanceError> {
        cmd.seq = self.next_seq;
        self.next_seq += 1;
        cmd.answers_seq = self.last.seq;
        cmd.stamp_ns = monotonic_now_ns();
        let sent = Instant::now();
        self.ctrl
            .publish_command(&cmd)
            .map_err(ConformanceError::Send)?;
        Ok((cmd.seq, sent))
    }

    /// The next fresh state within `timeout` (updates `last`).
    fn next_state(&mut self, timeout: Duration) -> Result<Option<JointState>, ConformanceError> {
        let state = self
            .ctrl
            .wait_for_state(timeout)
            .map_err(ConformanceError::Wait)?;
        if let Some(s) = state {
            self.last = s;
        }
        Ok(state)
    }

    /// Waits for the state answering command `seq` (its `last_command_seq` reaches `seq`).
    fn answer(&mut self, seq: u64) -> Result<Option<JointState>, ConformanceError> {
        let deadline = Instant::now() + self.answer_timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.next_state(left)? {
                Some(s) if s.last_command_seq >= seq => return Ok(Some(s)),
                Some(_) => {}
                None => return Ok(None),
            }
        }
    }

    /// Sends `cmd` and waits for its answer; `Err(message)` if none came.
    fn exchange(
        &mut self,
        cmd: TorqueCommand,
    ) -> Result<Result<JointState, String>, ConformanceError> {
        let (seq, _) = self.send(cmd)?;
        Ok(self.answer(seq)?.ok_or_else(|| {
            format!(
                "no answer to command {seq} (mode {}) within {} ms",
                cmd.mode,
                self.answer_timeout.as_millis()
            )
        }))
    }

    fn tau_is_zero(&self, s: &JointState) -> bool {
        s.tau_applied().iter().all(|t| t.abs() <= ZERO_TOLERANCE_NM)
    }

    fn tau_is(&self, s: &JointState, expected: &[f64]) -> bool {
        s.tau_applied().len() == expected.len()
            && s.tau_applied()
                .iter()
                .zip(expected)
                .all(|(a, e)| close(*a, *e))
    }

    /// Brings the drive to enabled with zero torque (resetting a latched fault first).
    fn ensure_enabled(&mut self) -> Result<Result<(), String>, ConformanceError> {
        let s = match self.exchange(self.command(CommandMode::Enabled, 0.0))? {
            Ok(s) => s,
            Err(e) => return Ok(Err(format!("precondition (enable): {e}"))),
        };
        if !s
            .status
            .intersects(StatusWord::FAULT_MASK | StatusWord::DISABLED)
        {
            return Ok(Ok(()));
        }
        if let Err(e) = self.exchange(self.command(CommandMode::FaultReset, 0.0))? {
            return Ok(Err(format!("precondition (fault reset): {e}")));
        }
        match self.exchange(self.command(CommandMode::Enabled, 0.0))? {
            Ok(s)
                if !s
                    .status
                    .intersects(StatusWord::FAULT_MASK | StatusWord::DISABLED) =>
            {
                Ok(Ok(()))
            }
            Ok(s) => Ok(Err(format!(
                "precondition: cannot enable the drive (FAULT_RESET then ENABLED left status {})",
                (s.status).names()
            ))),
            Err(e) => Ok(Err(format!("precondition (enable): {e}"))),
        }
    }

    fn handshake(&mut self) -> Result<Verdict, ConformanceError> {
        let Some(first) = self.first.take() else {
            return Ok(Err(format!(
                "no state within {} ms of connecting: a drive must repeat its first state until \
                 the first command",
                self.opts.connect_timeout.as_millis()
            )));
        };
        let required =
            StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
        if !first.status.contains(required) || first.has_fault() {
            return Ok(Err(format!(
                "first state {} has status {}, expected AWAITING_FIRST_COMMAND|TORQUE_OFF|DISABLED \
                 and no fault",
                first.seq,
                (first.status).names()
            )));
        }
        if let Err(e) = first.validate(self.dof()) {
            return Ok(Err(format!("first state is invalid: {e}")));
        }
        self.next_seq = first.last_command_seq + 1;

        // Watch the announcement for a while: new seqs mean free-running, repeats lockstep.
        let stale_before = self.ctrl.stale_states();
        let watch = Duration::from_nanos(self.period_ns * 10).max(Duration::from_millis(30));
        let end = Instant::now() + watch;
        let mut fresh = 0u32;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            if let Some(s) = self.next_state(left)? {
                fresh += 1;
                if !s.status.intersects(StatusWord::AWAITING_FIRST_COMMAND) {
                    return Ok(Err(format!(
                        "state {} dropped AWAITING_FIRST_COMMAND before any command",
                        s.seq
                    )));
                }
            }
        }
        let repeats = self.ctrl.stale_states() - stale_before;
        match self.clock {
            DriveClock::Lockstep if fresh > 0 => {
                return Ok(Err(format!(
                    "described as lockstep, but published {fresh} new states in {} ms without a \
                     command: a lockstep drive advances only on commands",
                    watch.as_millis()
                )))
            }
            DriveClock::FreeRunning if fresh < 2 => {
                return Ok(Err(format!(
                    "described as free-running, but published {fresh} new states in {} ms \
                     (period {} us): a free-running drive publishes one per period",
                    watch.as_millis(),
                    self.period_ns as f64 / 1e3
                )))
            }
            _ => {}
        }
        if fresh == 0 && repeats == 0 {
            return Ok(Err(format!(
                "state {} was announced once and not repeated within {} ms: a lockstep drive must \
                 repeat it until the first command (handshake)",
                first.seq,
                watch.as_millis()
            )));
        }

        let s = match self.exchange(self.command(CommandMode::Enabled, 0.0))? {
            Ok(s) => s,
            Err(e) => return Ok(Err(format!("first command: {e}"))),
        };
        if s.status
            .intersects(StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED)
            || s.has_fault()
        {
            return Ok(Err(format!(
                "the answer to the first ENABLED command has status {}",
                (s.status).names()
            )));
        }
        Ok(Ok(format!(
            "state {} announced ({} repeats, {fresh} new states in {} ms), first command answered by \
             state {}",
            first.seq,
            repeats,
            watch.as_millis(),
            s.seq
        )))
    }

    fn timing(&mut self) -> Result<(Verdict, Option<LatencySummary>), ConformanceError> {
        if let Err(e) = self.ensure_enabled()? {
            return Ok((Err(e), None));
        }
        let cycles = self.opts.latency_cycles;
        let period = Duration::from_nanos(self.period_ns);
        let lockstep = self.clock == DriveClock::Lockstep;
        let mut latencies = Vec::with_capacity(cycles as usize);
        let (mut late, mut missed, mut faults) = (0u32, 0u32, 0u32);
        let mut fault_bits = StatusWord::EMPTY;
        for _ in 0..cycles {
            let answers = self.last.seq;
            let (seq, sent) = self.send(self.command(CommandMode::Enabled, 0.0))?;
            match self.answer(seq)? {
                Some(s) => {
                    let latency = sent.elapsed();
                    latencies.push(latency);
                    let next = s.seq == answers + 1;
                    if !next || (lockstep && latency > period) {
                        late += 1;
                    }
                    if s.has_fault() {
                        faults += 1;
                        fault_bits |= s.status;
                    }
                }
                None => {
                    missed += 1;
                    late += 1;
                }
            }
            if faults > 0 {
                break;
            }
        }
        latencies.sort();
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        let pick = |p: f64| {
            if latencies.is_empty() {
                f64::NAN
            } else {
                us(latencies[((latencies.len() - 1) as f64 * p).round() as usize])
            }
        };
        let summary = LatencySummary {
            cycles,
            answered: latencies.len() as u32,
            late,
            missed,
            period_us: us(period),
            p50_us: pick(0.5),
            p99_us: pick(0.99),
            max_us: pick(1.0),
        };
        if faults > 0 {
            return Ok((
                Err(format!(
                    "the drive reported {} during the timing check",
                    fault_bits.names()
                )),
                Some(summary),
            ));
        }
        let allowed = (self.opts.max_late_fraction * cycles as f64).floor() as u32;
        let rule = if lockstep {
            "answered by the next state within one period, median within the period"
        } else {
            "answered by the next state (free-running)"
        };
        let text = format!(
            "{late} of {cycles} commands late or unanswered ({missed} unanswered), {allowed} \
             allowed; rule: {rule}; p50 {:.1} us, p99 {:.1} us, max {:.1} us",
            summary.p50_us, summary.p99_us, summary.max_us
        );
        let slow_median = lockstep && summary.p50_us > summary.period_us;
        Ok((
            if late > allowed || slow_median {
                Err(text)
            } else {
                Ok(text)
            },
            Some(summary),
        ))
    }

    fn torque_off(&mut self) -> Result<Verdict, ConformanceError> {
        if let Err(e) = self.ensure_enabled()? {
            return Ok(Err(e));
        }
        let probe = self.opts.probe_torque_nm;
        let s = match self.exchange(self.command(CommandMode::TorqueOff, probe))? {
            Ok(s) => s,
            Err(e) => return Ok(Err(e)),
        };
        if !self.tau_is_zero(&s) {
            return Ok(Err(format!(
                "TORQUE_OFF (carrying {probe} Nm) was answered with tau_applied {:?}, expected zero",
                s.tau_applied()
            )));
        }
        let need = StatusWord::TORQUE_OFF | StatusWord::DISABLED;
        if !s.status.contains(need) {
            return Ok(Err(format!(
                "TORQUE_OFF was answered with status {}, expected TORQUE_OFF|DISABLED",
                (s.status).names()
            )));
        }
        if s.has_fault() {
            return Ok(Err(format!(
                "TORQUE_OFF latched a fault ({}); torque-off is not a fault",
                (s.status).names()
            )));
        }
        let expected = vec![probe; self.dof()];
        match self.exchange(self.command(CommandMode::Enabled, probe))? {
            Ok(s) if self.tau_is(&s, &expected) && !s.status.intersects(need) => Ok(Ok(format!(
                "zero torque with TORQUE_OFF|DISABLED; ENABLED resumed with {probe} Nm"
            ))),
            Ok(s) => Ok(Err(format!(
                "after TORQUE_OFF, ENABLED ({probe} Nm) was answered with tau_applied {:?} and \
                 status {}",
                s.tau_applied(),
                (s.status).names()
            ))),
            Err(e) => Ok(Err(e)),
        }
    }

    fn watchdog(&mut self) -> Result<Verdict, ConformanceError> {
        if let Err(e) = self.ensure_enabled()? {
            return Ok(Err(e));
        }
        let (seq, sent) = self.send(self.command(CommandMode::Enabled, 0.0))?;
        if self.answer(seq)?.is_none() {
            return Ok(Err(format!(
                "no answer to command {seq} before going silent"
            )));
        }
        let bound = Duration::from_millis(self.watchdog_ms + self.watchdog_slack_ms);
        let deadline = sent + bound;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(Err(format!(
                    "no state with WATCHDOG_TRIPPED within {} ms of the last command (watchdog {} \
                     ms + slack {} ms); last status {}",
                    bound.as_millis(),
                    self.watchdog_ms,
                    self.watchdog_slack_ms,
                    (self.last.status).names()
                )));
            }
            let Some(s) = self.next_state(left)? else {
                continue;
            };
            if !s.status.intersects(StatusWord::WATCHDOG_TRIPPED) {
                continue;
            }
            let after = sent.elapsed();
            let after_ms = after.as_secs_f64() * 1e3;
            if after < Duration::from_millis(self.watchdog_ms / 2) {
                return Ok(Err(format!(
                    "tripped after {after_ms:.1} ms, before half the declared watchdog of {} ms: is \
                     the drive configured with another watchdog than it describes?",
                    self.watchdog_ms
                )));
            }
            if !s.status.intersects(StatusWord::TORQUE_OFF) || !self.tau_is_zero(&s) {
                return Ok(Err(format!(
                    "tripped after {after_ms:.1} ms but did not turn torque off (status {}, \
                     tau_applied {:?})",
                    (s.status).names(),
                    s.tau_applied()
                )));
            }
            return Ok(Ok(format!(
                "WATCHDOG_TRIPPED with torque off {after_ms:.1} ms after the last command (bound {} \
                 ms)",
                bound.as_millis()
            )));
        }
    }

    fn stays_tripped(&mut self) -> Result<Verdict, ConformanceError> {
        let probe = self.opts.probe_torque_nm;
        const COMMANDS: u32 = 3;
        for k in 0..COMMANDS {
            let s = match self.exchange(self.command(CommandMode::Enabled, probe))? {
                Ok(s) => s,
                Err(e) => return Ok(Err(e)),
            };
            if !s.status.intersects(StatusWord::WATCHDOG_TRIPPED) || !self.tau_is_zero(&s) {
                return Ok(Err(format!(
                    "ENABLED command {} of {COMMANDS} without FAULT_RESET was answered with status \
                     {} and tau_applied {:?}: the trip must latch",
                    k + 1,
                    (s.status).names(),
                    s.tau_applied()
                )));
            }
        }
        Ok(Ok(format!(
            "{COMMANDS} ENABLED commands ({probe} Nm) kept WATCHDOG_TRIPPED and zero torque"
        )))
    }

    fn reset_recovery(&mut self) -> Result<Verdict, ConformanceError> {
        let probe = self.opts.probe_torque_nm;
        let s = match self.exchange(self.command(CommandMode::FaultReset, probe))? {
            Ok(s) => s,
            Err(e) => return Ok(Err(e)),
        };
        if s.has_fault() {
            return Ok(Err(format!(
                "FAULT_RESET left the fault bits set (status {})",
                (s.status).names()
            )));
        }
        if !s.status.intersects(StatusWord::DISABLED) || !self.tau_is_zero(&s) {
            return Ok(Err(format!(
                "FAULT_RESET enabled the drive (status {}, tau_applied {:?}); it must stay \
                 disabled until ENABLED",
                (s.status).names(),
                s.tau_applied()
            )));
        }
        let expected = vec![probe; self.dof()];
        match self.exchange(self.command(CommandMode::Enabled, probe))? {
            Ok(s)
                if !s.has_fault()
                    && !s.status.intersects(StatusWord::DISABLED)
                    && self.tau_is(&s, &expected) =>
            {
                Ok(Ok(
                    "FAULT_RESET cleared the latch with torque off; ENABLED resumed".to_string(),
                ))
            }
            Ok(s) => Ok(Err(format!(
                "ENABLED after FAULT_RESET was answered with status {} and tau_applied {:?}",
                (s.status).names(),
                s.tau_applied()
            ))),
            Err(e) => Ok(Err(e)),
        }
    }

    /// Sends the invalid `bad` command and expects `COMMAND_REJECTED | detail`, torque off; then
    /// resets and re-enables.
    fn rejection(
        &mut self,
        bad: TorqueCommand,
        detail: StatusWord,
        detail_name: &str,
    ) -> Result<Verdict, ConformanceError> {
        if let Err(e) = self.ensure_enabled()? {
            return Ok(Err(e));
        }
        let s = match self.exchange(bad)? {
            Ok(s) => s,
            Err(e) => return Ok(Err(e)),
        };
        let need = StatusWord::COMMAND_REJECTED | detail;
        let finite = s.tau_applied().iter().all(|t| t.is_finite());
        if !s.status.contains(need)
            || !s.status.intersects(StatusWord::TORQUE_OFF)
            || !finite
            || !self.tau_is_zero(&s)
        {
            return Ok(Err(format!(
                "answered with status {} and tau_applied {:?}; expected COMMAND_REJECTED|{detail_name} \
                 with torque off",
                (s.status).names(),
                s.tau_applied()
            )));
        }
        match self.ensure_enabled()? {
            Ok(()) => Ok(Ok(format!(
                "COMMAND_REJECTED|{detail_name} with torque off; reset and re-enabled"
            ))),
            Err(e) => Ok(Err(format!("rejected correctly, but then {e}"))),
        }
    }

    fn clamp(&mut self, limits: &[f64; MAX_DOF]) -> Result<Verdict, ConformanceError> {
        if let Err(e) = self.ensure_enabled()? {
            return Ok(Err(e));
        }
        let dof = self.dof();
        let mut over = self.command(CommandMode::Enabled, 0.0);
        let mut expected = vec![0.0; dof];
        for j in 0..dof {
            let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
            over.tau[j] = sign * 1.5 * limits[j];
            expected[j] = sign * limits[j];
        }
        let s = match self.exchange(over)? {
            Ok(s) => s,
            Err(e) => return Ok(Err(e)),
        };
        if !s.status.intersects(StatusWord::TORQUE_CLAMPED)
            || !self.tau_is(&s, &expected)
            || s.has_fault()
        {
            return Ok(Err(format!(
                "1.5 x the limit was answered with tau_applied {:?} and status {}; expected {:?} \
                 with TORQUE_CLAMPED and no fault",
                s.tau_applied(),
                (s.status).names(),
                expected
            )));
        }
        let probe = self.opts.probe_torque_nm;
        match self.exchange(self.command(CommandMode::Enabled, probe))? {
            Ok(s) if !s.status.intersects(StatusWord::TORQUE_CLAMPED) => Ok(Ok(format!(
                "clamped to {:?} with TORQUE_CLAMPED; cleared for an in-limit command",
                expected
            ))),
            Ok(s) => Ok(Err(format!(
                "TORQUE_CLAMPED stayed set for an in-limit command (status {})",
                (s.status).names()
            ))),
            Err(e) => Ok(Err(e)),
        }
    }
}
