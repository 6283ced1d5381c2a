//! A drive written from `docs/contract.md` alone (its rules are quoted where they are
//! implemented; nothing here comes from plant-sim's or the drive runner's code), served in a
//! thread of this test over real iceoryx2 services, against the real `halc run`: a first
//! controller runs and stops, a second one connects to the same drive and runs too.
//!
//! The same drive without the rule "while no controller is connected, a lockstep drive
//! republishes its newest state" leaves the second controller without a state: that is the
//! failure the rule is there for.

use std::num::NonZeroU32;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::support::*;
use halc::config::{Config, PlantClock};
use halc::contract::{
    CommandMode, DriveClock, DriveDescription, DriveEndpoint, JointState, StatusWord, MAX_DOF,
};
use halc::experiment::Experiment;
use halc::model::{ArmState, Rk4};

/// "While no fresh command arrives, a lockstep drive republishes its newest state unchanged
/// (same `seq`, same `stamp_ns`) every 5 ms."
const REPUBLISH: Duration = Duration::from_millis(5);

/// The drive of `config`'s arm (the true two-link dynamics, integrated one period per command),
/// lockstep, until `stop`; `republish_when_idle` switches the one rule under test.
fn docs_drive(config: &Config, stop: &AtomicBool, republish_when_idle: bool) -> u64 {
    let experiment = Experiment::new(config).unwrap();
    let dof = experiment.dof();
    let period_ns = config.control_loop.period_ns;
    let watchdog = Duration::from_millis(config.plant.watchdog_ms);
    let limits = &config.plant.torque_limit_nm;
    // "At start-up the drive publishes its description": clock, period, joints, limits, watchdog.
    let mut description = DriveDescription::builder("docs-drive", DriveClock::Lockstep)
        .period_ns(period_ns)
        .watchdog_ms(config.plant.watchdog_ms);
    for (name, limit) in config.trajectory.joint_names().iter().zip(limits) {
        description = description.joint(name, *limit);
    }
    // "The drive opens-or-creates all five services (`DriveEndpoint::create(robot,
    // &description)`) ... only then does it publish any state."
    let endpoint =
        DriveEndpoint::create(&config.robot.name, &description.build().unwrap()).unwrap();
    let model = experiment.plant_model();
    let mut arm: ArmState = experiment.plant_initial_state();
    let mut rk4 = Rk4::new(dof);

    // "publishes `JointState { seq: 0, status: DISABLED | TORQUE_OFF | AWAITING_FIRST_COMMAND }`,
    // then republishes the same state 0 every 5 ms until the first command arrives."
    let mut state =
        JointState::from_slices(arm.q.as_slice(), arm.qd.as_slice(), &vec![0.0; dof]).unwrap();
    state.status =
        StatusWord::DISABLED | StatusWord::TORQUE_OFF | StatusWord::AWAITING_FIRST_COMMAND;
    state.stamp_ns = halc::contract::monotonic_now_ns();
    endpoint.publish_state(&state).unwrap();
    let mut last_publish = Instant::now();
    let (mut enabled, mut latched, mut first_seen) = (false, StatusWord::EMPTY, false);
    let mut last_command = Instant::now();
    let mut commands = 0u64;

    while !stop.load(Ordering::Relaxed) {
        let Some(cmd) = endpoint.wait_for_command(REPUBLISH).unwrap() else {
            // "Watchdog: while enabled, no fresh command for `watchdog_ms` -> torque off,
            // `WATCHDOG_TRIPPED` latched, and (lockstep) one state published at once."
            if enabled && last_command.elapsed() >= watchdog {
                enabled = false;
                latched |= StatusWord::WATCHDOG_TRIPPED;
                state.seq += 1;
                state.tau_applied = [0.0; MAX_DOF];
                state.status = latched | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
                endpoint.publish_state(&state).unwrap();
                last_publish = Instant::now();
            } else if (!first_seen || republish_when_idle) && last_publish.elapsed() >= REPUBLISH {
                endpoint.publish_state(&state).unwrap();
                last_publish = Instant::now();
            }
            continue;
        };
        commands += 1;
        first_seen = true;
        last_command = Instant::now();
        state.last_command_seq = cmd.seq;
        let mut tau = [0.0; MAX_DOF];
        let mut bits = StatusWord::EMPTY;
        // "Command validation order: version, dof, mode, finiteness of `tau[..dof]`. A rejected
        // command means torque off at once."
        match cmd.validate(dof) {
            Err(e) => {
                latched |= StatusWord::COMMAND_REJECTED | e.rejection_bit();
                enabled = false;
            }
            Ok(()) => match cmd.mode() {
                // "`ENABLED`: if no fault is latched: enable (first time), apply `tau` clamped
                // to the limits"; "while latched, `ENABLED` commands are ignored (zero torque)".
                Some(CommandMode::Enabled) if latched.is_empty() => {
                    enabled = true;
                    for j in 0..dof {
                        tau[j] = cmd.tau[j].clamp(-limits[j], limits[j]);
                        if tau[j] != cmd.tau[j] {
                            bits |= StatusWord::TORQUE_CLAMPED;
                        }
                    }
                }
                Some(CommandMode::Enabled) => {}
                // "`FAULT_RESET`: clear latched faults; stay disabled until the next `ENABLED`".
                Some(CommandMode::FaultReset) => {
                    latched = StatusWord::EMPTY;
                    enabled = false;
                }
                // "`TORQUE_OFF`: zero motor torque, disable; not a fault."
                _ => enabled = false,
            },
        }
        // "Lockstep: every command, whatever its mode, advances the drive exactly one period and
        // the new state is published at once." Torque off: this arm has brakes, it holds still.
        if enabled {
            let dt_s = period_ns as f64 / 1e9;
            rk4.step(&model, &mut arm, &tau[..dof], dt_s, NonZeroU32::MIN);
        } else {
            arm.qd.fill(0.0);
        }
        state.seq += 1;
        state.stamp_ns = halc::contract::monotonic_now_ns();
        state.q[..dof].copy_from_slice(arm.q.as_slice());
        state.qd[..dof].copy_from_slice(arm.qd.as_slice());
        state.tau_applied = tau;
        state.status = latched | bits;
        if !enabled {
            state.status |= StatusWord::DISABLED | StatusWord::TORQUE_OFF;
        }
        endpoint.publish_state(&state).unwrap();
        last_publish = Instant::now();
    }
    // "Drive, orderly (stop flag): disable, zero torque, one last state with
    // `STOPPING | TORQUE_OFF | DISABLED`."
    state.seq += 1;
    state.tau_applied = [0.0; MAX_DOF];
    state.status = latched | StatusWord::STOPPING | StatusWord::TORQUE_OFF | StatusWord::DISABLED;
    endpoint.publish_state(&state).unwrap();
    commands
}

/// The drive in a thread until dropped; yields the commands it answered.
struct Served {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<u64>>,
}

impl Served {
    fn start(config: &Config, republish_when_idle: bool) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (flag, config) = (stop.clone(), config.clone());
        let handle = std::thread::spawn(move || docs_drive(&config, &flag, republish_when_idle));
        Self {
            stop,
            handle: Some(handle),
        }
    }

    fn stop(mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn controller(config: &Path, drive_timeout_s: &str) -> std::process::Output {
    let mut cmd = halc();
    cmd.args(["run", "--fast", "--no-record", "--json", "--drive-timeout"])
        .arg(drive_timeout_s)
        .arg("--config")
        .arg(config);
    output_within(cmd, Duration::from_secs(120))
}

fn setup(tag: &str) -> (tempfile::TempDir, std::path::PathBuf, Config) {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot(tag);
    let path = write_config(dir.path(), "cfg", &robot, |c| {
        c.run.duration_s = 1.0;
        c.plant.clock = PlantClock::Lockstep;
    });
    let config = Config::load(&path).unwrap();
    (dir, path, config)
}

#[test]
fn a_second_controller_connects_to_a_drive_built_from_the_contract_alone() {
    let (_dir, path, config) = setup("docs-drive");
    let drive = Served::start(&config, true);
    for run in ["first", "second"] {
        let out = controller(&path, "30");
        assert_exit(&out, 0);
        let report = json_stdout(&out);
        assert_eq!(report["stop"]["kind"], "completed", "{run} controller");
        assert_eq!(report["cycles"], 1000, "{run} controller");
    }
    let commands = drive.stop();
    assert!(commands >= 2000, "{commands} commands answered");
}

#[test]
fn without_the_idle_republication_the_second_controller_gets_no_state() {
    let (_dir, path, config) = setup("docs-drive-mute");
    let drive = Served::start(&config, false);
    let first = controller(&path, "30");
    assert_exit(&first, 0);
    let second = controller(&path, "2");
    assert_exit(&second, 1);
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(
        stderr.contains("opened its services but sent no joint state within 2000 ms"),
        "{stderr}"
    );
    drive.stop();
}
