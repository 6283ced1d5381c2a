//! `drive::conformance::run` against real drives in other threads, over real iceoryx2 services:
//! a test drive on the drive runner (lockstep and free-running) passes; hand-written drive loops
//! with one deliberate defect each fail, naming the check. What the drive is (period, watchdog,
//! dof, limits, clock) conformance reads from the drive's description.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use halc::contract::{
    CommandMode, ContractOpenError, DriveClock, DriveDescription, DriveEndpoint, JointState,
    StatusWord, MAX_DOF,
};
use halc::drive::conformance::{self, check, CheckOutcome, ConformanceError, ConformanceOptions};
use halc::drive::{run_drive, CycleTime, Drive, DriveFault, RunnerOptions};

const PERIOD_NS: u64 = 1_000_000;
const WATCHDOG_MS: u64 = 100;
const LIMIT_NM: f64 = 5.0;
const DOF: usize = 2;

fn robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-conf-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Unit-mass double integrator per joint.
struct DoubleIntegrator {
    q: [f64; DOF],
    qd: [f64; DOF],
}

impl DoubleIntegrator {
    fn new() -> Self {
        Self {
            q: [0.0; DOF],
            qd: [0.0; DOF],
        }
    }
}

impl Drive for DoubleIntegrator {
    fn dof(&self) -> usize {
        DOF
    }
    fn read(&mut self, _: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q.copy_from_slice(&self.q);
        qd.copy_from_slice(&self.qd);
        Ok(())
    }
    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        let dt = time.period_ns as f64 * 1e-9;
        for ((q, qd), tau) in self.q.iter_mut().zip(self.qd.iter_mut()).zip(tau) {
            *q += *qd * dt;
            *qd += tau * dt;
        }
        Ok(())
    }
}

/// The test drives' description.
fn described(clock: DriveClock, period_ns: u64) -> DriveDescription {
    DriveDescription::builder("double-integrator", clock)
        .period_ns(period_ns)
        .watchdog_ms(WATCHDOG_MS)
        .joints(&["j1", "j2"], &[LIMIT_NM; DOF])
        .build()
        .unwrap()
}

/// Serves the double integrator on the drive runner (no log, default RT settings).
fn runner_drive(robot: &str, clock: DriveClock, period_ns: u64) -> Running {
    Running::spawn(robot, move |robot, stop, ready| {
        ready.send(()).unwrap();
        let opts = RunnerOptions::new(&robot, "test-drive");
        run_drive(
            DoubleIntegrator::new(),
            &described(clock, period_ns),
            &opts,
            stop,
        )
        .unwrap();
    })
}

/// A drive running in its own thread until dropped.
struct Running {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl Running {
    /// Runs `serve(robot, stop)` in a thread; returns once it signalled readiness.
    fn spawn(
        robot: &str,
        serve: impl FnOnce(String, &AtomicBool, mpsc::Sender<()>) + Send + 'static,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let (flag, robot) = (stop.clone(), robot.to_string());
        let handle = std::thread::spawn(move || serve(robot, &flag, ready_tx));
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("drive ready");
        Self {
            stop,
            handle: Some(handle),
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn lockstep_server(robot: &str) -> Running {
    runner_drive(robot, DriveClock::Lockstep, PERIOD_NS)
}

fn options() -> ConformanceOptions {
    ConformanceOptions {
        connect_timeout: Duration::from_secs(10),
        latency_cycles: 500,
        ..ConformanceOptions::default()
    }
}

fn assert_all_passed(report: &conformance::ConformanceReport) {
    assert!(report.all_passed(), "{report}");
    for name in check::ALL {
        let c = report
            .check(name)
            .unwrap_or_else(|| panic!("{name} missing"));
        assert_eq!(c.outcome, CheckOutcome::Pass, "{name}: {}", c.message);
    }
}

#[test]
fn conformance_passes_against_a_lockstep_drive_server() {
    let r = robot("lockstep");
    let _drive = lockstep_server(&r);
    let report = conformance::run(&r, &options()).unwrap();
    println!("{report}");
    assert_eq!(report.clock, Some(DriveClock::Lockstep));
    assert_eq!(report.drive, "double-integrator");
    assert_eq!(
        (report.dof, report.period_ns, report.watchdog_ms),
        (DOF, PERIOD_NS, WATCHDOG_MS)
    );
    assert_eq!(report.tau_limit_nm, vec![LIMIT_NM; DOF]);
    assert_eq!(report.joint_names, ["j1", "j2"]);
    assert_all_passed(&report);
    let latency = report.latency.expect("latency figures");
    assert_eq!(latency.cycles, 500);
    assert_eq!(latency.answered, 500);
    assert!(latency.p50_us > 0.0 && latency.p50_us <= latency.max_us);
    assert!(report.to_string().contains("PASS: 10 passed, 0 failed"));
}

#[test]
fn conformance_passes_against_a_free_running_drive_server() {
    // A 4 ms period leaves the controller side time to answer on a loaded machine.
    const PERIOD: u64 = 4_000_000;
    let r = robot("free");
    let _drive = runner_drive(&r, DriveClock::FreeRunning, PERIOD);
    let mut opts = options();
    opts.latency_cycles = 200;
    let report = conformance::run(&r, &opts).unwrap();
    println!("{report}");
    assert_eq!(report.clock, Some(DriveClock::FreeRunning));
    assert_all_passed(&report);
}

/// Defects a hand-written drive loop can have.
#[derive(Clone, Copy, Default)]
struct Defects {
    ignore_torque_off: bool,
    never_trip: bool,
    no_handshake_repeat: bool,
    /// Answer each command only after this long.
    answer_delay: Option<Duration>,
    /// Describe the (lockstep) drive as free-running.
    wrong_clock: bool,
}

/// A minimal lockstep drive written directly against `DriveEndpoint` (not `DriveServer`):
/// handshake, validation, fault latch, watchdog and clamping, each of which a defect can break.
fn hand_written_drive(robot: &str, defects: Defects) -> Running {
    Running::spawn(robot, move |robot, stop, ready| {
        let clock = if defects.wrong_clock {
            DriveClock::FreeRunning
        } else {
            DriveClock::Lockstep
        };
        let endpoint = DriveEndpoint::create(&robot, &described(clock, PERIOD_NS)).unwrap();
        let mut state = JointState::zeroed(DOF).unwrap();
        state.status =
            StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
        endpoint.publish_state(&state).unwrap();
        ready.send(()).unwrap();
        let watchdog = Duration::from_millis(WATCHDOG_MS);
        let (mut enabled, mut latched, mut first) = (false, StatusWord::EMPTY, false);
        let mut last_command = Instant::now();
        let publish =
            |state: &mut JointState, enabled: bool, latched: StatusWord, bits: StatusWord| {
                state.seq += 1;
                state.status = latched | bits;
                if !enabled {
                    state.status |= StatusWord::DISABLED | StatusWord::TORQUE_OFF;
                }
                endpoint.publish_state(state).unwrap();
            };
        while !stop.load(Ordering::Relaxed) {
            match endpoint.wait_for_command(Duration::from_millis(5)).unwrap() {
                Some(cmd) => {
                    if let Some(delay) = defects.answer_delay {
                        std::thread::sleep(delay);
                    }
                    first = true;
                    last_command = Instant::now();
                    state.last_command_seq = cmd.seq;
                    let mut tau = [0.0; MAX_DOF];
                    let mut bits = StatusWord::EMPTY;
                    match cmd.validate(DOF) {
                        Err(e) => {
                            latched |= StatusWord::COMMAND_REJECTED | e.rejection_bit();
                            enabled = false;
                        }
                        Ok(()) => match cmd.mode() {
                            Some(CommandMode::FaultReset) => {
                                latched = StatusWord::EMPTY;
                                enabled = false;
                            }
                            Some(CommandMode::Enabled) if latched.is_empty() => {
                                enabled = true;
                                for (out, want) in tau.iter_mut().zip(cmd.tau()) {
                                    *out = want.clamp(-LIMIT_NM, LIMIT_NM);
                                    if out != want {
                                        bits |= StatusWord::TORQUE_CLAMPED;
                                    }
                                }
                            }
                            Some(CommandMode::Enabled) => {}
                            _ if defects.ignore_torque_off => {
                                // The defect: torque-off is treated like ENABLED.
                                enabled = true;
                                tau[..DOF].copy_from_slice(&cmd.tau[..DOF]);
                            }
                            _ => enabled = false,
                        },
                    }
                    for ((q, qd), tau) in state.q.iter_mut().zip(state.qd.iter_mut()).zip(tau) {
                        *qd += tau * 1e-3;
                        *q += *qd * 1e-3;
                    }
                    state.tau_applied = tau;
                    publish(&mut state, enabled, latched, bits);
                }
                None if !first => {
                    if !defects.no_handshake_repeat {
                        endpoint.publish_state(&state).unwrap();
                    }
                }
                None => {
                    let due = last_command.elapsed() >= watchdog;
                    if !defects.never_trip
                        && enabled
                        && !latched.intersects(StatusWord::WATCHDOG_TRIPPED)
                        && due
                    {
                        latched |= StatusWord::WATCHDOG_TRIPPED;
                        enabled = false;
                        state.tau_applied = [0.0; MAX_DOF];
                        publish(&mut state, enabled, latched, StatusWord::EMPTY);
                    }
                }
            }
        }
    })
}

#[test]
fn a_hand_written_drive_without_defects_passes_so_the_doubles_below_differ_by_one_defect() {
    let r = robot("hand-ok");
    let _drive = hand_written_drive(&r, Defects::default());
    let report = conformance::run(&r, &options()).unwrap();
    assert_all_passed(&report);
}

#[test]
fn a_drive_that_ignores_torque_off_fails_the_torque_off_check_and_only_it() {
    let r = robot("ignore-off");
    let _drive = hand_written_drive(
        &r,
        Defects {
            ignore_torque_off: true,
            ..Defects::default()
        },
    );
    let report = conformance::run(&r, &options()).unwrap();
    println!("{report}");
    assert!(!report.all_passed());
    assert_eq!(report.failed(), vec![check::TORQUE_OFF], "{report}");
    let c = report.check(check::TORQUE_OFF).unwrap();
    assert!(c.message.contains("expected zero"), "{}", c.message);
    let table = report.to_string();
    assert!(
        table.contains("torque-off") && table.contains("FAIL"),
        "{table}"
    );
}

#[test]
fn a_drive_that_never_trips_its_watchdog_fails_the_watchdog_check() {
    let r = robot("no-trip");
    let _drive = hand_written_drive(
        &r,
        Defects {
            never_trip: true,
            ..Defects::default()
        },
    );
    let report = conformance::run(&r, &options()).unwrap();
    println!("{report}");
    assert!(!report.all_passed());
    let c = report.check(check::WATCHDOG).unwrap();
    assert_eq!(c.outcome, CheckOutcome::Fail);
    assert!(
        c.message.contains("no state with WATCHDOG_TRIPPED"),
        "{}",
        c.message
    );
    // The checks that need a trip are reported as not run; the others still pass.
    for name in [check::STAYS_TRIPPED, check::RESET_RECOVERY] {
        let c = report.check(name).unwrap();
        assert_eq!(c.outcome, CheckOutcome::Fail);
        assert!(c.message.contains("not run"), "{name}: {}", c.message);
    }
    for name in [
        check::HANDSHAKE,
        check::TIMING,
        check::TORQUE_OFF,
        check::REJECT_NAN,
        check::REJECT_WRONG_DOF,
        check::CLAMP,
    ] {
        assert_eq!(
            report.check(name).unwrap().outcome,
            CheckOutcome::Pass,
            "{name}"
        );
    }
}

#[test]
fn a_drive_slower_than_the_period_fails_the_timing_check() {
    let r = robot("slow");
    let _drive = hand_written_drive(
        &r,
        Defects {
            answer_delay: Some(Duration::from_millis(3)),
            ..Defects::default()
        },
    );
    let mut opts = options();
    opts.latency_cycles = 40;
    let report = conformance::run(&r, &opts).unwrap();
    println!("{report}");
    let c = report.check(check::TIMING).unwrap();
    assert_eq!(c.outcome, CheckOutcome::Fail, "{}", c.message);
    assert!(
        c.message.contains("40 of 40 commands late"),
        "{}",
        c.message
    );
    let latency = report.latency.unwrap();
    assert!(latency.p50_us >= 3000.0, "{latency:?}");
    assert_eq!(report.failed(), vec![check::TIMING], "{report}");
}

#[test]
fn a_drive_that_announces_state_zero_only_once_fails_the_handshake() {
    let r = robot("no-repeat");
    let _drive = hand_written_drive(
        &r,
        Defects {
            no_handshake_repeat: true,
            ..Defects::default()
        },
    );
    let mut opts = options();
    opts.connect_timeout = Duration::from_millis(300);
    let report = conformance::run(&r, &opts).unwrap();
    let c = report.check(check::HANDSHAKE).unwrap();
    assert_eq!(c.outcome, CheckOutcome::Fail);
    assert!(c.message.contains("repeat"), "{}", c.message);
    assert_eq!(
        report.check(check::DESCRIPTION).unwrap().outcome,
        CheckOutcome::Pass
    );
    assert_eq!(report.failed().len(), check::ALL.len() - 1, "{report}");
}

#[test]
fn the_json_report_carries_the_description_and_every_check_in_order() {
    let r = robot("json");
    let _drive = lockstep_server(&r);
    let mut opts = options();
    opts.latency_cycles = 50;
    let report = conformance::run(&r, &opts).unwrap();
    assert!(report.all_passed(), "{report}");
    let json = serde_json::to_value(&report).unwrap();
    let checks = json["checks"].as_array().unwrap();
    assert_eq!(checks.len(), check::ALL.len());
    assert_eq!(checks[0]["name"], "description");
    assert_eq!(checks[1]["name"], "handshake");
    assert_eq!(checks[9]["name"], "clamp");
    assert!(checks.iter().all(|c| c["outcome"] == "pass"), "{json}");
    assert_eq!(json["clock"], "lockstep");
    assert_eq!(json["drive"], "double-integrator");
    assert_eq!(json["joint_names"], serde_json::json!(["j1", "j2"]));
    assert!(json["latency"]["p99_us"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_drive_that_describes_another_clock_than_it_runs_fails_the_handshake() {
    let r = robot("wrong-clock");
    let _drive = hand_written_drive(
        &r,
        Defects {
            wrong_clock: true,
            ..Defects::default()
        },
    );
    let report = conformance::run(&r, &options()).unwrap();
    println!("{report}");
    let c = report.check(check::HANDSHAKE).unwrap();
    assert_eq!(c.outcome, CheckOutcome::Fail);
    assert!(
        c.message.contains("described as free-running"),
        "{}",
        c.message
    );
    assert_eq!(
        report.check(check::DESCRIPTION).unwrap().outcome,
        CheckOutcome::Pass
    );
}

#[test]
fn a_probe_beyond_the_described_limit_is_refused() {
    let r = robot("probe");
    let _drive = lockstep_server(&r);
    let mut opts = options();
    opts.probe_torque_nm = 2.0 * LIMIT_NM;
    let err = conformance::run(&r, &opts).unwrap_err();
    assert!(
        matches!(err, ConformanceError::ProbeOverLimit { joint: 0, .. }),
        "{err}"
    );
}

#[test]
fn without_a_drive_conformance_fails_to_connect_with_drive_not_found() {
    let mut opts = options();
    opts.connect_timeout = Duration::from_millis(100);
    let err = conformance::run(&robot("absent"), &opts).unwrap_err();
    assert!(
        matches!(
            err,
            ConformanceError::Connect(ContractOpenError::DriveNotFound { .. })
        ),
        "{err}"
    );
}

#[test]
fn unusable_options_are_refused_before_connecting() {
    let base = options();
    let mut cases = Vec::new();
    let mut o = base.clone();
    o.latency_cycles = 0;
    cases.push(o);
    let mut o = base.clone();
    o.max_late_fraction = 1.5;
    cases.push(o);
    let mut o = base;
    o.probe_torque_nm = 0.0;
    cases.push(o);
    for opts in cases {
        let err = conformance::run(&robot("bad-options"), &opts).unwrap_err();
        assert!(
            matches!(err, ConformanceError::InvalidOptions { .. }),
            "{err}"
        );
    }
}
