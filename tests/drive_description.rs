//! The controller reads the drive's description before its first command (real `halc run` and
//! `plant-sim` processes, real iceoryx2 services):
//!
//! - its time base is the drive's clock, whatever the config's `[plant] clock` says: a lockstep
//!   drive under a config saying `realtime` runs all its cycles with the in-process sim's
//!   figures; a free-running drive under a config saying `lockstep` runs on wall time, and
//!   `--fast` against it is refused;
//! - a drive whose dof, joint names or period differ from the config is refused with one error
//!   listing the differences, before any command;
//! - an invalid description (dof 0, a non-UTF-8 joint name, another contract version) is refused
//!   naming the field.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::support::*;
use halc::config::{Config, PlantClock};
use halc::contract::{
    open_or_create_blackboard, open_or_create_event, reader_entry, service_names, DriveClock,
    DriveDescription, DriveEndpoint, JointState, StatusWord, TorqueCommand, ENTRY_KEY,
    EVENT_SAMPLE_READY,
};
use halc::record::LogReader;
use iceoryx2::prelude::*;

/// A child process killed on drop (a failed assertion must not leave it running).
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// plant-sim on `config` with `clock`, logging to `<dir>/plant-plant.mcap`.
fn plant(config: &Path, dir: &Path, clock: &str) -> Killed {
    Killed(
        Command::new(plant_sim_path())
            .arg("--config")
            .arg(config)
            .args(["--clock", clock, "--log-name", "plant", "--out-dir"])
            .arg(dir)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Stops plant-sim in order and returns its log's final summary.
fn stop_plant(mut plant: Killed, dir: &Path) -> serde_json::Value {
    signal(&plant.0, libc::SIGTERM);
    let status = wait_status(&mut plant.0, Duration::from_secs(30));
    assert!(status.is_some_and(|s| s.success()), "plant-sim: {status:?}");
    let log = LogReader::open(dir.join("plant-plant.mcap")).unwrap();
    serde_json::from_str(log.summary_json().expect("final summary")).unwrap()
}

/// `halc run --fast --no-record` on `config`, against a drive this test plays, with piped output.
fn spawn_fast_run(config: &Path) -> std::process::Child {
    let mut cmd = halc();
    cmd.args([
        "run",
        "--fast",
        "--no-record",
        "--drive-timeout",
        "60",
        "--config",
    ])
    .arg(config)
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    cmd.spawn().unwrap()
}

/// `halc run` on `config` with `args`, logging to `<dir>/run-controller.mcap`.
fn run(config: &Path, dir: &Path, args: &[&str]) -> std::process::Output {
    let mut cmd = halc();
    cmd.args([
        "run",
        "--json",
        "--drive-timeout",
        "60",
        "--log-name",
        "run",
    ])
    .args(args)
    .arg("--out-dir")
    .arg(dir)
    .arg("--config")
    .arg(config);
    output_within(cmd, Duration::from_secs(240))
}

/// The stored config and metadata of the controller log in `dir`.
fn controller_log(dir: &Path) -> (Config, std::collections::BTreeMap<String, String>) {
    let log = LogReader::open(dir.join("run-controller.mcap")).unwrap();
    assert!(log.report().complete, "{:?}", log.report().warnings);
    let config = Config::from_toml_str(log.config_toml().unwrap(), "stored").unwrap();
    (config, log.run_info().unwrap().entries.clone())
}

/// The `halc.run` metadata entry `extra.<key>`.
fn entry<'a>(entries: &'a std::collections::BTreeMap<String, String>, key: &str) -> &'a str {
    entries
        .get(&format!("extra.{key}"))
        .map_or("", String::as_str)
}

#[test]
fn a_lockstep_drive_under_a_config_saying_realtime_gives_the_lockstep_time_base() {
    // A real-time run that must not fault, and stalls timed by this thread.
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("ls-under-rt");
    let duration_s = 3.0;
    // The controller's config says realtime; plant-sim is started lockstep.
    let config = write_config(dir.path(), "cfg", &robot, |c| {
        c.run.duration_s = duration_s;
        c.plant.clock = PlantClock::Realtime;
        c.rt.scheduler = halc::config::Scheduler::Other;
        c.plant.rt.scheduler = halc::config::Scheduler::Other;
    });
    let plant = plant(&config, dir.path(), "lockstep");
    // Two stalls of the drive during the run (SIGSTOP for 20 ms, below the 50-cycle state
    // timeout): the controller's slots go on while the lockstep drive does not advance. Only
    // a time base counting commands keeps plant and trajectory together across them.
    let stalls = std::thread::spawn({
        let pid = plant.0.id() as libc::pid_t;
        move || {
            for _ in 0..2 {
                std::thread::sleep(Duration::from_millis(1200));
                // SAFETY: kill(2) on our own child.
                unsafe { libc::kill(pid, libc::SIGSTOP) };
                std::thread::sleep(Duration::from_millis(20));
                unsafe { libc::kill(pid, libc::SIGCONT) };
            }
        }
    });
    let out = run(&config, dir.path(), &[]);
    stalls.join().unwrap();
    let plant_summary = stop_plant(plant, dir.path());
    assert_exit(&out, 0);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("the controller takes its time base from the drive"),
        "says which time base it uses: {stderr}"
    );
    let report = json_stdout(&out);
    assert_eq!(report["stop"]["kind"], "completed");
    assert!(
        report["timing"]["stale"].as_u64().unwrap() >= 10,
        "the stalls were seen: {}",
        report["timing"]
    );
    assert_eq!(report["cycles"], 3000, "every cycle of the run, none lost");

    // The figures are the in-process sim's, to the last bit: trajectory time counted commands.
    let mut cmd = halc();
    cmd.args(["sim", "--json", "--config"]).arg(&config);
    let sim = json_stdout(&output_within(cmd, Duration::from_secs(120)));
    for key in ["cycles", "joints", "theta_hat", "fault"] {
        assert_eq!(report[key], sim[key], "`{key}` differs from halc sim");
    }
    assert_eq!(plant_summary["clock"], "lockstep");

    // The log stores the time base in effect, so report, plot and replay use it too.
    let (stored, entries) = controller_log(dir.path());
    assert_eq!(stored.plant.clock, PlantClock::Lockstep);
    assert_eq!(entry(&entries, "drive_clock"), "lockstep");
    assert_eq!(entry(&entries, "drive_name"), "sim-arm");
}

#[test]
fn a_free_running_drive_under_a_config_saying_lockstep_gives_the_wall_time_base_and_refuses_fast() {
    // Two real-time processes that must not fault.
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("rt-under-ls");
    let config = write_config(dir.path(), "cfg", &robot, |c| {
        c.run.duration_s = 2.0;
        c.plant.clock = PlantClock::Lockstep;
        c.rt.scheduler = halc::config::Scheduler::Other;
        c.plant.rt.scheduler = halc::config::Scheduler::Other;
    });
    let plant = plant(&config, dir.path(), "realtime");

    let fast = run(&config, dir.path(), &["--fast", "--no-record"]);
    assert_exit(&fast, 1);
    let stderr = String::from_utf8_lossy(&fast.stderr);
    assert!(
        stderr.contains(&format!(
            "--fast needs a lockstep drive, but the drive 'sim-arm' of robot `{robot}` is \
             free-running"
        )),
        "{stderr}"
    );

    let out = run(&config, dir.path(), &[]);
    let plant_summary = stop_plant(plant, dir.path());
    assert_exit(&out, 0);
    let report = json_stdout(&out);
    assert_eq!(report["stop"]["kind"], "completed");
    assert_eq!(plant_summary["clock"], "free-running");
    let (stored, entries) = controller_log(dir.path());
    assert_eq!(stored.plant.clock, PlantClock::Realtime, "wall time base");
    assert_eq!(entry(&entries, "drive_clock"), "free-running");
}

#[test]
fn a_drive_with_other_joint_names_and_period_is_refused_in_one_error_before_any_command() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("names");
    let controller = write_config(dir.path(), "controller", &robot, |_| {});
    let drive = write_config(dir.path(), "drive", &robot, |c| {
        c.trajectory.joints[1].name = "elbow".into();
        c.control_loop.rate_hz = 500.0;
    });
    let plant = plant(&drive, dir.path(), "lockstep");
    let out = run(&controller, dir.path(), &["--fast", "--no-record"]);
    let plant_summary = stop_plant(plant, dir.path());
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let expected = format!(
        "the drive 'sim-arm' of robot `{robot}` does not match the config: joint 1: the drive \
         calls it `elbow`, the config (trajectory.joint[1].name) `joint2`; period: the drive runs \
         at 2000000 ns (500 Hz), the config's loop.rate_hz gives 1000000 ns (1000 Hz); fix the \
         config or the drive (no command was sent)"
    );
    assert!(stderr.contains(&expected), "{stderr}");
    assert_eq!(
        stderr.matches("does not match").count(),
        1,
        "one error: {stderr}"
    );
    assert_eq!(
        plant_summary["commands"], 0,
        "the drive received no command"
    );
}

#[test]
fn a_drive_with_another_dof_is_refused_before_any_command() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("dof");
    let config = write_config(dir.path(), "cfg", &robot, |_| {});
    let three = DriveDescription::builder("three-joints", DriveClock::Lockstep)
        .period_ns(1_000_000)
        .watchdog_ms(100)
        .joints(&["joint1", "joint2", "joint3"], &[50.0; 3])
        .build()
        .unwrap();
    let drive = DriveEndpoint::create(&robot, &three).unwrap();
    let mut state = JointState::zeroed(3).unwrap();
    state.status =
        StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
    let mut child = spawn_fast_run(&config);
    // The handshake: state 0 every 5 ms until the controller gives up.
    while child.try_wait().unwrap().is_none() {
        drive.publish_state(&state).unwrap();
        assert!(
            drive
                .wait_for_command(Duration::from_millis(5))
                .unwrap()
                .is_none(),
            "the controller sent a command"
        );
    }
    let out = child.wait_with_output().unwrap();
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!(
            "the drive 'three-joints' of robot `{robot}` does not match the config: dof: the \
             drive has 3 joints, the config's arm has 2"
        )),
        "{stderr}"
    );
}

/// A drive's five services made by hand with `description` as it is (valid or not), with a
/// writer on `joint_state`: what a drive written against the bytes could publish.
struct HandMadeDrive {
    state_writer: iceoryx2::port::writer::Writer<ipc::Service, u64>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    command_reader: iceoryx2::port::reader::Reader<ipc::Service, u64>,
    _services: Vec<Box<dyn std::any::Any>>,
    node: Node<ipc::Service>,
}

impl HandMadeDrive {
    fn new(robot: &str, description: DriveDescription) -> Self {
        let names = service_names(robot).unwrap();
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let description_service =
            open_or_create_blackboard(&node, &names.drive_description, description).unwrap();
        let state_service =
            open_or_create_blackboard(&node, &names.joint_state, JointState::zeroed(1).unwrap())
                .unwrap();
        let command_service = open_or_create_blackboard(
            &node,
            &names.torque_command,
            TorqueCommand::torque_off(1).unwrap(),
        )
        .unwrap();
        let state_ready = open_or_create_event(&node, &names.joint_state_ready).unwrap();
        let command_ready = open_or_create_event(&node, &names.torque_command_ready).unwrap();
        let state_writer = state_service.writer_builder().create().unwrap();
        let command_reader = command_service.reader_builder().create().unwrap();
        let notifier = state_ready
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_SAMPLE_READY))
            .create()
            .unwrap();
        Self {
            state_writer,
            notifier,
            command_reader,
            _services: vec![
                Box::new(description_service),
                Box::new(state_service),
                Box::new(command_service),
                Box::new(state_ready),
                Box::new(command_ready),
            ],
            node,
        }
    }

    fn publish(&self, state: &JointState) {
        self.state_writer
            .entry::<JointState>(&ENTRY_KEY)
            .unwrap()
            .update_with_copy(*state);
        self.notifier.notify().unwrap();
    }

    /// The `seq` of the newest command in `torque_command` (0: the initial value, none sent).
    fn newest_command_seq(&self, robot: &str) -> u64 {
        let names = service_names(robot).unwrap();
        let entry =
            reader_entry::<TorqueCommand>(&names.torque_command, &self.command_reader).unwrap();
        let _ = &self.node;
        entry.get().seq
    }
}

#[test]
fn an_invalid_description_is_refused_naming_the_field_before_any_command() {
    let dir = tempfile::tempdir().unwrap();
    let valid = halc::experiment::drive_description(
        &Config::paper_default(),
        "hand-made",
        PlantClock::Lockstep,
    )
    .unwrap();
    let mut dof_zero = valid;
    dof_zero.dof = 0;
    let mut not_utf8 = valid;
    not_utf8.joint_names[1][..2].copy_from_slice(&[0xc3, 0x28]);
    let mut version = valid;
    version.contract_version = 2;
    let cases = [
        (dof_zero, "dof: 0 is out of range 1..=8"),
        (not_utf8, "joint_names[1]: is not valid UTF-8"),
        (
            version,
            "contract_version: the drive speaks contract version 2, this halc speaks 1",
        ),
    ];
    for (description, field) in cases {
        let robot = unique_robot("bad-description");
        let config = write_config(dir.path(), "cfg", &robot, |_| {});
        let drive = HandMadeDrive::new(&robot, description);
        let mut state = JointState::zeroed(2).unwrap();
        state.status =
            StatusWord::AWAITING_FIRST_COMMAND | StatusWord::DISABLED | StatusWord::TORQUE_OFF;
        let mut child = spawn_fast_run(&config);
        while child.try_wait().unwrap().is_none() {
            drive.publish(&state);
            std::thread::sleep(Duration::from_millis(5));
        }
        let out = child.wait_with_output().unwrap();
        assert_exit(&out, 1);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!(
                "the drive of robot `{robot}` published an invalid description: {field}"
            )),
            "{stderr}"
        );
        assert_eq!(drive.newest_command_seq(&robot), 0, "no command was sent");
    }
}
