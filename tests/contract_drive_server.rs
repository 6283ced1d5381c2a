//! The drive server with a double-integrator test drive, against a real controller endpoint in
//! another thread, over real iceoryx2 services.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use halc::contract::{
    monotonic_now_ns, open_blackboard, open_or_create_blackboard, reader_entry, service_names,
    CommandMode, ContractOpenError, ControllerEndpoint, DriveClock, DriveDescription,
    DriveEndpoint, JointState, StatusWord, TorqueCommand, CONTRACT_VERSION, ENTRY_KEY, MAX_DOF,
};
use halc::drive::runner::LOCKSTEP_POLL;
use halc::drive::{CycleTime, Drive, DriveFault, DriveServer, DriveServerStats};
use iceoryx2::prelude::*;

use crate::support;

const PERIOD_NS: u64 = 1_000_000;
const DT: f64 = 1e-3;
const WAIT: Duration = Duration::from_secs(5);

fn robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Unit-mass double integrator per joint: `qdd = tau`.
#[derive(Debug, Clone)]
struct DoubleIntegrator {
    q: Vec<f64>,
    qd: Vec<f64>,
    enables: u32,
    disables: u32,
}

impl DoubleIntegrator {
    fn new(dof: usize) -> Self {
        Self {
            q: vec![0.0; dof],
            qd: vec![0.0; dof],
            enables: 0,
            disables: 0,
        }
    }

    fn step(q: &mut [f64], qd: &mut [f64], tau: &[f64], dt: f64) {
        for ((q, qd), tau) in q.iter_mut().zip(qd.iter_mut()).zip(tau) {
            *q += *qd * dt + 0.5 * tau * dt * dt;
            *qd += tau * dt;
        }
    }
}

impl Drive for DoubleIntegrator {
    fn dof(&self) -> usize {
        self.q.len()
    }
    fn read(&mut self, _: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q.copy_from_slice(&self.q);
        qd.copy_from_slice(&self.qd);
        Ok(())
    }
    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        Self::step(&mut self.q, &mut self.qd, tau, time.period_ns as f64 * 1e-9);
        Ok(())
    }
    fn enable(&mut self) -> Result<(), DriveFault> {
        self.enables += 1;
        Ok(())
    }
    fn disable(&mut self) -> Result<(), DriveFault> {
        self.disables += 1;
        Ok(())
    }
}

/// What a test drive announces besides its dof and clock.
#[derive(Debug, Clone, Copy)]
struct ServerConfig {
    watchdog_ms: u64,
    tau_limit_nm: [f64; MAX_DOF],
}

impl ServerConfig {
    /// The description of a `dof`-joint test drive with `clock`.
    fn description(&self, dof: usize, clock: DriveClock) -> DriveDescription {
        let mut d = DriveDescription::builder("double-integrator", clock)
            .period_ns(PERIOD_NS)
            .watchdog_ms(self.watchdog_ms);
        for j in 0..dof {
            d = d.joint(&format!("j{j}"), self.tau_limit_nm[j]);
        }
        d.build().unwrap()
    }
}

/// A lockstep server's serving loop: steps until `stop`, then the orderly shutdown.
fn serve_lockstep<D: Drive>(server: &mut DriveServer<D>, stop: &AtomicBool) -> DriveServerStats {
    while !stop.load(Ordering::Relaxed) {
        server.lockstep_step(LOCKSTEP_POLL).expect("serve");
    }
    server
        .shutdown(monotonic_now_ns(), false)
        .expect("shutdown");
    server.stats()
}

struct Server {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<(DriveServerStats, DoubleIntegrator)>>,
}

impl Server {
    /// Starts a lockstep server for `robot` in a thread; returns once its services exist.
    fn spawn(robot: &str, dof: usize, config: ServerConfig) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let robot = robot.to_string();
        let flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let description = config.description(dof, DriveClock::Lockstep);
            let endpoint = DriveEndpoint::create(&robot, &description).expect("drive endpoint");
            let mut server =
                DriveServer::new(DoubleIntegrator::new(dof), endpoint).expect("server");
            ready_tx.send(()).unwrap();
            let stats = serve_lockstep(&mut server, &flag);
            (stats, server.into_drive())
        });
        ready_rx.recv_timeout(WAIT).expect("server ready");
        Self {
            stop,
            handle: Some(handle),
        }
    }

    fn stop(mut self) -> (DriveServerStats, DoubleIntegrator) {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().expect("server thread")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn config(watchdog_ms: u64, limit: f64) -> ServerConfig {
    ServerConfig {
        watchdog_ms,
        tau_limit_nm: [limit; MAX_DOF],
    }
}

/// Waits for the handshake state 0 and returns it.
fn handshake(ctrl: &mut ControllerEndpoint) -> JointState {
    let s = ctrl.wait_for_state(WAIT).unwrap().expect("state 0");
    assert_eq!(s.seq, 0);
    assert!(s.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));
    assert!(s.status.intersects(StatusWord::DISABLED));
    s
}

/// Sends `cmd` answering `last`, waits for the next state and checks it answers.
fn round_trip(
    ctrl: &mut ControllerEndpoint,
    last: &JointState,
    mut cmd: TorqueCommand,
) -> JointState {
    cmd.seq = last.seq + 1;
    cmd.answers_seq = last.seq;
    ctrl.publish_command(&cmd).unwrap();
    let s = ctrl.wait_for_state(WAIT).unwrap().expect("answer state");
    assert_eq!(s.seq, last.seq + 1, "lockstep answers with the next seq");
    assert_eq!(s.last_command_seq, cmd.seq);
    s
}

fn enabled(tau: &[f64]) -> TorqueCommand {
    TorqueCommand::enabled(tau).unwrap()
}

#[test]
fn lockstep_round_trips_advance_the_drive_exactly_one_period_per_command() {
    let r = robot("lockstep");
    let server = Server::spawn(&r, 2, config(1000, 100.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);

    let (mut q, mut qd) = (vec![0.0; 2], vec![0.0; 2]);
    for k in 0..300 {
        let tau = [((k as f64) * 0.01).sin(), -0.5];
        s = round_trip(&mut ctrl, &s, enabled(&tau));
        DoubleIntegrator::step(&mut q, &mut qd, &tau, DT);
        assert_eq!(s.q(), q.as_slice(), "bit-identical positions at k={k}");
        assert_eq!(s.qd(), qd.as_slice());
        assert_eq!(s.tau_applied(), &tau);
        assert!(!s.status.intersects(StatusWord::FAULT_MASK));
        assert!(!s
            .status
            .intersects(StatusWord::DISABLED | StatusWord::TORQUE_OFF));
    }
    let (stats, drive) = server.stop();
    assert_eq!(stats.commands, 300);
    assert_eq!(stats.periods, 300);
    assert_eq!(stats.out_of_sequence_commands, 0);
    assert_eq!(stats.watchdog_trips, 0);
    assert_eq!(drive.enables, 1);
}

#[test]
fn the_handshake_repeats_state_zero_until_the_first_command_and_none_is_lost() {
    let r = robot("handshake");
    let server = Server::spawn(&r, 1, config(1000, 100.0));
    // Start the controller late: the drive has published state 0 many times already.
    std::thread::sleep(Duration::from_millis(50));
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    let s0 = handshake(&mut ctrl);
    // Further repetitions of state 0 are dropped and counted as stale, never returned.
    let start = std::time::Instant::now();
    while ctrl.stale_states() == 0 {
        assert_eq!(
            ctrl.receive_state().unwrap(),
            None,
            "state 0 returned twice"
        );
        assert!(start.elapsed() < WAIT, "no repetition of state 0 seen");
        std::thread::sleep(Duration::from_millis(1));
    }
    let s1 = round_trip(&mut ctrl, &s0, enabled(&[1.0]));
    assert_eq!(s1.tau_applied(), &[1.0]);
    assert!(!s1.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));
    let (stats, _) = server.stop();
    assert!(stats.handshake_repeats >= 2, "{stats:?}");
}

#[test]
fn watchdog_trips_without_commands_and_resumes_only_after_reset_then_enable() {
    let r = robot("watchdog");
    let server = Server::spawn(&r, 2, config(100, 100.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);
    for _ in 0..5 {
        s = round_trip(&mut ctrl, &s, enabled(&[1.0, 1.0]));
    }
    // Go silent: the drive trips and publishes a state with the latched bit.
    let tripped = ctrl.wait_for_state(WAIT).unwrap().expect("watchdog state");
    assert_eq!(tripped.seq, s.seq + 1);
    assert!(tripped.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert!(tripped.status.intersects(StatusWord::TORQUE_OFF));
    s = tripped;

    // ENABLED alone does not resume.
    s = round_trip(&mut ctrl, &s, enabled(&[1.0, 1.0]));
    assert!(s.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert_eq!(s.tau_applied(), &[0.0, 0.0]);

    // FAULT_RESET clears the latch but leaves torque off.
    s = round_trip(&mut ctrl, &s, TorqueCommand::fault_reset(2).unwrap());
    assert!(!s.status.intersects(StatusWord::FAULT_MASK));
    assert!(s.status.intersects(StatusWord::DISABLED));
    assert_eq!(s.tau_applied(), &[0.0, 0.0]);

    // Then ENABLED resumes.
    s = round_trip(&mut ctrl, &s, enabled(&[0.5, -0.5]));
    assert!(!s
        .status
        .intersects(StatusWord::FAULT_MASK | StatusWord::DISABLED));
    assert_eq!(s.tau_applied(), &[0.5, -0.5]);

    let (stats, drive) = server.stop();
    assert_eq!(stats.watchdog_trips, 1);
    assert_eq!(stats.fault_resets, 1);
    assert_eq!(drive.enables, 2);
    assert!(drive.disables >= 2, "watchdog and stop disable the drive");
}

#[test]
fn nan_wrong_dof_and_wrong_version_commands_are_rejected_with_torque_off() {
    let r = robot("reject");
    let server = Server::spawn(&r, 2, config(1000, 100.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);
    s = round_trip(&mut ctrl, &s, enabled(&[1.0, 1.0]));

    let mut nan = enabled(&[1.0, 1.0]);
    nan.tau[1] = f64::NAN;
    let mut wrong_dof = enabled(&[1.0, 1.0, 1.0]);
    wrong_dof.tau[2] = 0.0;
    let mut wrong_version = enabled(&[1.0, 1.0]);
    wrong_version.contract_version = CONTRACT_VERSION + 1;
    let mut unknown_mode = enabled(&[1.0, 1.0]);
    unknown_mode.mode = 42;

    let cases = [
        (nan, StatusWord::REJECTED_NON_FINITE),
        (wrong_dof, StatusWord::REJECTED_DOF),
        (wrong_version, StatusWord::REJECTED_VERSION),
        (unknown_mode, StatusWord::REJECTED_MODE),
    ];
    for (bad, detail) in cases {
        s = round_trip(&mut ctrl, &s, bad);
        assert!(s.status.intersects(StatusWord::COMMAND_REJECTED));
        assert!(
            s.status.contains(detail),
            "detail bit {detail:#x} in {:#x}",
            s.status
        );
        assert!(s.status.intersects(StatusWord::TORQUE_OFF));
        assert_eq!(s.tau_applied(), &[0.0, 0.0]);
        assert!(s.tau_applied().iter().all(|t| t.is_finite()));

        // Good commands are ignored until reset.
        s = round_trip(&mut ctrl, &s, enabled(&[1.0, 1.0]));
        assert!(s.status.intersects(StatusWord::COMMAND_REJECTED));
        assert_eq!(s.tau_applied(), &[0.0, 0.0]);

        s = round_trip(&mut ctrl, &s, TorqueCommand::fault_reset(2).unwrap());
        assert!(!s
            .status
            .intersects(StatusWord::FAULT_MASK | StatusWord::REJECTED_MASK));
        s = round_trip(&mut ctrl, &s, enabled(&[1.0, 1.0]));
        assert_eq!(s.tau_applied(), &[1.0, 1.0]);
    }
    let (stats, _) = server.stop();
    assert_eq!(stats.rejected_commands, 4);
    assert_eq!(stats.fault_resets, 4);
}

#[test]
fn torques_beyond_the_limit_are_clamped_and_flagged() {
    let r = robot("clamp");
    let mut cfg = config(1000, 2.0);
    cfg.tau_limit_nm[1] = 1.0;
    let server = Server::spawn(&r, 2, cfg);
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);
    s = round_trip(&mut ctrl, &s, enabled(&[5.0, -0.5]));
    assert_eq!(s.tau_applied(), &[2.0, -0.5]);
    assert!(s.status.intersects(StatusWord::TORQUE_CLAMPED));
    assert!(
        !s.status.intersects(StatusWord::FAULT_MASK),
        "clamping is not a fault"
    );
    s = round_trip(&mut ctrl, &s, enabled(&[-3.0, -7.0]));
    assert_eq!(s.tau_applied(), &[-2.0, -1.0]);
    s = round_trip(&mut ctrl, &s, enabled(&[1.5, 0.5]));
    assert_eq!(s.tau_applied(), &[1.5, 0.5]);
    assert!(!s.status.intersects(StatusWord::TORQUE_CLAMPED));
    let (stats, _) = server.stop();
    assert_eq!(stats.clamped_commands, 2);
}

#[test]
fn torque_off_mode_disables_and_enabled_re_enables() {
    let r = robot("off");
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);
    s = round_trip(&mut ctrl, &s, enabled(&[1.0]));
    s = round_trip(&mut ctrl, &s, TorqueCommand::torque_off(1).unwrap());
    assert!(s.status.intersects(StatusWord::TORQUE_OFF));
    assert!(s.status.intersects(StatusWord::DISABLED));
    assert!(
        !s.status.intersects(StatusWord::FAULT_MASK),
        "torque-off is not a fault"
    );
    assert_eq!(s.tau_applied(), &[0.0]);
    s = round_trip(&mut ctrl, &s, enabled(&[2.0]));
    assert_eq!(s.tau_applied(), &[2.0]);
    let (_, drive) = server.stop();
    assert_eq!(drive.enables, 2);
}

#[test]
fn setting_the_stop_flag_publishes_a_last_stopping_state_with_torque_off() {
    let r = robot("stop");
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let mut s = handshake(&mut ctrl);
    s = round_trip(&mut ctrl, &s, enabled(&[1.0]));
    let (stats, drive) = server.stop();
    let last = ctrl.wait_for_state(WAIT).unwrap().expect("stopping state");
    assert_eq!(last.seq, s.seq + 1);
    assert!(last.status.intersects(StatusWord::STOPPING));
    assert!(last.status.intersects(StatusWord::TORQUE_OFF));
    assert_eq!(stats.commands, 1);
    assert_eq!(drive.disables, 1);
}

#[test]
fn a_second_drive_for_the_same_robot_fails_with_drive_already_running() {
    let r = robot("second");
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let err = DriveEndpoint::create(&r, &config(1000, 10.0).description(1, DriveClock::Lockstep))
        .unwrap_err();
    match &err {
        ContractOpenError::DriveAlreadyRunning { robot, pid } => {
            assert_eq!(robot, &r);
            assert_eq!(*pid, Some(std::process::id() as i32));
        }
        other => panic!("expected DriveAlreadyRunning, got {other}"),
    }
    assert!(
        err.to_string().contains("another drive is already running"),
        "{err}"
    );
    // A second controller is refused the same way.
    let _ctrl = ControllerEndpoint::open(&r).unwrap();
    let err = ControllerEndpoint::open(&r).unwrap_err();
    assert!(
        matches!(err, ContractOpenError::ControllerAlreadyRunning { .. }),
        "{err}"
    );
    drop(server);
}

/// A joint state as an older contract version would have defined it: same service name,
/// other type name.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("halc::JointState::v0")]
struct JointStateV0 {
    seq: u64,
    stamp_ns: u64,
    dof: u32,
    status: u32,
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    tau_applied: [f64; MAX_DOF],
    last_command_seq: u64,
}

#[test]
fn a_peer_with_another_contract_version_fails_at_open_with_a_clear_error() {
    // A v0 tool against a running v1 drive.
    let r = robot("version");
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let names = service_names(&r).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let board = open_blackboard::<JointStateV0>(&node, &names.joint_state).unwrap();
    let reader = board.reader_builder().create().unwrap();
    let Err(err) = reader_entry::<JointStateV0>(&names.joint_state, &reader) else {
        panic!("a v0 reader must not get the v1 entry");
    };
    assert!(
        matches!(
            err,
            ContractOpenError::ContractMismatch {
                expected_type: "halc::JointState::v0",
                ..
            }
        ),
        "{err}"
    );
    assert!(
        err.to_string().contains("another contract version"),
        "{err}"
    );
    drop(server);

    // A v1 controller and a v1 drive against services created by a v0 drive.
    let r = robot("version-old");
    let names = service_names(&r).unwrap();
    let v0 = JointStateV0 {
        seq: 0,
        stamp_ns: 0,
        dof: 1,
        status: 0,
        q: [0.0; MAX_DOF],
        qd: [0.0; MAX_DOF],
        tau_applied: [0.0; MAX_DOF],
        last_command_seq: 0,
    };
    let _old = open_or_create_blackboard(&node, &names.joint_state, v0).unwrap();
    let err = ControllerEndpoint::open(&r).unwrap_err();
    assert!(
        matches!(
            err,
            ContractOpenError::ContractMismatch {
                expected_type: "halc::JointState::v1",
                ..
            }
        ),
        "{err}"
    );
    let err = DriveEndpoint::create(&r, &config(1000, 10.0).description(1, DriveClock::Lockstep))
        .unwrap_err();
    assert!(
        matches!(err, ContractOpenError::ContractMismatch { .. }),
        "{err}"
    );
}

#[test]
fn a_controller_started_before_the_drive_waits_and_then_runs() {
    let r = robot("early");
    let r2 = r.clone();
    let ctrl = std::thread::spawn(move || {
        let mut ctrl = ControllerEndpoint::wait_for_drive(&r2, WAIT).unwrap();
        let s = handshake(&mut ctrl);
        round_trip(&mut ctrl, &s, enabled(&[1.0])).seq
    });
    std::thread::sleep(Duration::from_millis(150));
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    assert_eq!(ctrl.join().unwrap(), 1);
    drop(server);
}

#[test]
fn waiting_for_a_missing_drive_gives_up_with_drive_not_found() {
    let r = robot("missing");
    let err = ControllerEndpoint::wait_for_drive(&r, Duration::from_millis(100)).unwrap_err();
    match &err {
        ContractOpenError::DriveNotFound { robot, waited_ms } => {
            assert_eq!(robot, &r);
            assert!(*waited_ms >= 100);
        }
        other => panic!("expected DriveNotFound, got {other}"),
    }
}

#[test]
fn free_running_ticks_hold_the_last_torque_count_misses_and_trip_the_watchdog() {
    // Both endpoints on this thread and a fake clock: fully deterministic.
    let r = robot("free");
    let description = config(5, 10.0).description(1, DriveClock::FreeRunning);
    let endpoint = DriveEndpoint::create(&r, &description).unwrap();
    let mut server = DriveServer::new(DoubleIntegrator::new(1), endpoint).unwrap();
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    let ms = 1_000_000;

    assert_eq!(server.tick(0).unwrap(), 0);
    let s0 = ctrl.receive_state().unwrap().expect("state 0");
    assert!(s0.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));

    let mut cmd = enabled(&[3.0]);
    cmd.seq = 1;
    ctrl.publish_command(&cmd).unwrap();
    assert_eq!(server.tick(ms).unwrap(), 1);
    let s1 = ctrl.receive_state().unwrap().unwrap();
    assert_eq!(s1.tau_applied(), &[3.0]);
    assert!(!s1.status.intersects(StatusWord::STALE_COMMAND));

    // No fresh command: the torque is held, the period counted as missed.
    for k in 2..=5 {
        server.tick(k * ms).unwrap();
        let s = ctrl.receive_state().unwrap().unwrap();
        assert_eq!(s.tau_applied(), &[3.0], "zero-order hold at tick {k}");
        assert!(s.status.intersects(StatusWord::STALE_COMMAND));
        assert!(!s.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    }
    // 5 ms after the last command the watchdog trips: torque off, latched.
    server.tick(6 * ms).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert!(s.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert_eq!(s.tau_applied(), &[0.0]);
    let stats = server.stats();
    assert_eq!(stats.missed_periods, 5);
    assert_eq!(stats.watchdog_trips, 1);

    // Reset then enable resumes.
    let mut reset = TorqueCommand::fault_reset(1).unwrap();
    reset.seq = 2;
    ctrl.publish_command(&reset).unwrap();
    server.tick(7 * ms).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert!(!s.status.intersects(StatusWord::FAULT_MASK));
    let mut cmd = enabled(&[-1.0]);
    cmd.seq = 3;
    ctrl.publish_command(&cmd).unwrap();
    server.tick(8 * ms).unwrap();
    let s = ctrl.receive_state().unwrap().unwrap();
    assert_eq!(s.tau_applied(), &[-1.0]);
    assert_eq!(s.seq, 8);
    assert_eq!(s.last_command_seq, 3);
}

#[test]
fn only_the_newest_state_is_kept_for_a_slow_controller() {
    let r = robot("newest");
    let description = config(1000, 10.0).description(1, DriveClock::FreeRunning);
    let endpoint = DriveEndpoint::create(&r, &description).unwrap();
    let mut server = DriveServer::new(DoubleIntegrator::new(1), endpoint).unwrap();
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    for k in 0..10 {
        server.tick(k * 1_000_000).unwrap();
    }
    let s = ctrl.receive_state().unwrap().unwrap();
    assert_eq!(s.seq, 9);
    assert!(ctrl.receive_state().unwrap().is_none());
    assert_eq!(CommandMode::Enabled.code(), 1);
}

/// Child-process helper for the restart test: serves a drive until killed.
#[test]
#[ignore = "helper run as a child process by a_drive_restarted_after_sigkill_opens_without_manual_cleanup"]
fn child_drive_helper() {
    let robot = std::env::var("HALC_CHILD_ROBOT").expect("HALC_CHILD_ROBOT");
    let description = config(1000, 10.0).description(1, DriveClock::Lockstep);
    let endpoint = DriveEndpoint::create(&robot, &description).unwrap();
    let mut server = DriveServer::new(DoubleIntegrator::new(1), endpoint).unwrap();
    let never = AtomicBool::new(false);
    serve_lockstep(&mut server, &never);
}

#[test]
fn a_drive_restarted_after_sigkill_opens_without_manual_cleanup() {
    let r = robot("restart");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            &support::test_name(module_path!(), "child_drive_helper"),
            "--ignored",
            "--nocapture",
        ])
        .env("HALC_CHILD_ROBOT", &r)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The controller connects to the child drive and keeps the services alive.
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, Duration::from_secs(30)).unwrap();
    let s = handshake(&mut ctrl);
    let s = round_trip(&mut ctrl, &s, enabled(&[1.0]));
    assert_eq!(s.seq, 1);
    assert!(ctrl.drive_alive());

    // SIGKILL: the child's publisher stays registered in the services.
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!ctrl.drive_alive(), "the killed drive is detected as dead");

    // A new drive for the same robot cleans up the dead node and starts.
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    drop(ctrl);
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    let s = handshake(&mut ctrl);
    assert_eq!(round_trip(&mut ctrl, &s, enabled(&[1.0])).seq, 1);
    drop(server);
}

/// Child-process helper for the stale-entry test: takes the write handle of the `joint_state`
/// entry and holds it until killed (what a drive killed in the middle of a write leaves).
#[test]
#[ignore = "helper run as a child process by a_write_handle_left_by_a_killed_writer_is_reported_as_a_stale_entry"]
fn child_entry_holder_helper() {
    let robot = std::env::var("HALC_CHILD_ROBOT").expect("HALC_CHILD_ROBOT");
    let names = service_names(&robot).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let board =
        open_or_create_blackboard(&node, &names.joint_state, JointState::zeroed(1).unwrap())
            .unwrap();
    let writer = board.writer_builder().create().unwrap();
    let _held = writer.entry::<JointState>(&ENTRY_KEY).unwrap();
    loop {
        std::thread::sleep(Duration::from_secs(1));
    }
}

#[test]
fn a_write_handle_left_by_a_killed_writer_is_reported_as_a_stale_entry() {
    let r = robot("stale-entry");
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            &support::test_name(module_path!(), "child_entry_holder_helper"),
            "--ignored",
            "--nocapture",
        ])
        .env("HALC_CHILD_ROBOT", &r)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Keep the service open from here (as a controller or recorder would) so that it
    // outlives the child.
    let names = service_names(&r).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let start = std::time::Instant::now();
    let board = loop {
        if let Ok(board) = open_blackboard::<JointState>(&node, &names.joint_state) {
            if board.dynamic_config().number_of_writers() == 1 {
                break board;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "child never wrote"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    // Give the child time to take the entry handle after creating its writer.
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap();
    child.wait().unwrap();

    let err = DriveEndpoint::create(&r, &config(1000, 10.0).description(1, DriveClock::Lockstep))
        .unwrap_err();
    assert!(
        matches!(err, ContractOpenError::StaleWriterEntry { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("stop every process"), "{err}");

    // The documented remedy: once nobody keeps the service open, a new drive starts.
    drop(board);
    drop(node);
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let s = handshake(&mut ctrl);
    assert_eq!(round_trip(&mut ctrl, &s, enabled(&[1.0])).seq, 1);
    drop(server);
}

#[test]
fn the_description_is_there_before_the_first_state_and_reads_back_as_published() {
    let r = robot("describe");
    let server = Server::spawn(&r, 2, config(250, 7.5));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    handshake(&mut ctrl);
    let d = ctrl.description().unwrap();
    assert_eq!(d, config(250, 7.5).description(2, DriveClock::Lockstep));
    assert_eq!(d.validate(), Ok(()));
    assert_eq!(d.clock(), Some(DriveClock::Lockstep));
    assert_eq!((d.period_ns, d.watchdog_ms, d.dof()), (PERIOD_NS, 250, 2));
    assert_eq!(d.joint_names().collect::<Vec<_>>(), ["j0", "j1"]);
    assert_eq!(d.tau_limit_nm(), &[7.5, 7.5]);
    assert_eq!(d.drive_name(), "double-integrator");
    drop(server);
}

#[test]
fn an_idle_lockstep_drive_republishes_its_newest_state_for_a_controller_that_opens_later() {
    let r = robot("idle");
    let server = Server::spawn(&r, 1, config(1000, 10.0));
    let mut ctrl = ControllerEndpoint::wait_for_drive(&r, WAIT).unwrap();
    let s = handshake(&mut ctrl);
    let s = round_trip(&mut ctrl, &s, enabled(&[1.0]));
    let off = round_trip(&mut ctrl, &s, TorqueCommand::torque_off(1).unwrap());
    assert_eq!(off.seq, 2, "the final TORQUE_OFF advances one period too");
    drop(ctrl);
    // A second controller opens after the last state was written: the republication reaches it.
    let mut second = ControllerEndpoint::open(&r).unwrap();
    let again = second
        .wait_for_state(Duration::from_millis(200))
        .unwrap()
        .expect("the newest state, republished");
    assert_eq!(again.seq, off.seq);
    assert!(again.status.intersects(StatusWord::DISABLED));
    assert!(!again.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));
    let next = round_trip(&mut second, &again, enabled(&[0.5]));
    assert_eq!(next.tau_applied(), &[0.5]);
    let (stats, _) = server.stop();
    assert!(stats.idle_republished > 0, "{stats:?}");
}

#[test]
fn serving_a_drive_on_another_clock_than_it_describes_is_refused() {
    let r = robot("wrong-clock");
    let lockstep = config(1000, 10.0).description(1, DriveClock::Lockstep);
    let endpoint = DriveEndpoint::create(&r, &lockstep).unwrap();
    let mut server = DriveServer::new(DoubleIntegrator::new(1), endpoint).unwrap();
    let err = server.tick(0).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the drive is described as lockstep but was served as free-running"
    );
    drop(server);
    let free = config(1000, 10.0).description(1, DriveClock::FreeRunning);
    let endpoint = DriveEndpoint::create(&r, &free).unwrap();
    let mut server = DriveServer::new(DoubleIntegrator::new(1), endpoint).unwrap();
    assert!(server.lockstep_step(Duration::ZERO).is_err());
}

#[test]
fn a_drive_with_another_dof_than_its_description_is_refused() {
    let r = robot("dof-described");
    let d = config(1000, 10.0).description(2, DriveClock::Lockstep);
    let endpoint = DriveEndpoint::create(&r, &d).unwrap();
    let err = DriveServer::new(DoubleIntegrator::new(3), endpoint).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the drive has 3 joints but its description announces 2"
    );
}

/// A drive whose `write` fails from the third period on (a link that died).
struct FailingWrite {
    writes: u32,
}

impl Drive for FailingWrite {
    fn dof(&self) -> usize {
        1
    }
    fn read(&mut self, _: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        q[0] = 0.0;
        qd[0] = 0.0;
        Ok(())
    }
    fn write(&mut self, _: &CycleTime, _tau: &[f64]) -> Result<(), DriveFault> {
        self.writes += 1;
        if self.writes >= 3 {
            return Err(DriveFault { code: 0x4242 });
        }
        Ok(())
    }
}

#[test]
fn a_fault_returned_by_write_latches_drive_fault_in_that_periods_state_with_its_code() {
    let r = robot("write-fault");
    let d = config(1000, 10.0).description(1, DriveClock::FreeRunning);
    let endpoint = DriveEndpoint::create(&r, &d).unwrap();
    let mut server = DriveServer::new(FailingWrite { writes: 0 }, endpoint).unwrap();
    let mut ctrl = ControllerEndpoint::open(&r).unwrap();
    let ms = 1_000_000;
    server.tick(0).unwrap();
    for k in 1..=3u64 {
        let mut cmd = enabled(&[1.0]);
        cmd.seq = k;
        ctrl.publish_command(&cmd).unwrap();
        server.tick(k * ms).unwrap();
    }
    let s = ctrl.receive_state().unwrap().unwrap();
    assert_eq!(s.seq, 3);
    assert!(
        s.status.intersects(StatusWord::DRIVE_FAULT),
        "{}",
        (s.status).names()
    );
    assert!(s.status.intersects(StatusWord::TORQUE_OFF));
    assert_eq!(s.tau_applied(), &[0.0]);
    assert_eq!(server.stats().last_drive_fault_code, 0x4242);
    assert_eq!(server.stats().drive_faults, 1);
}
