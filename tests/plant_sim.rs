//! The real `plant-sim` process against a controller played by this test (a `ControllerEndpoint`
//! over real iceoryx2 services): exit codes, the lockstep numerics against `halc sim`'s
//! `run_sim`, signals, a second plant for one robot, realtime mode, the watchdog, reconnects
//! and the plant log read back with `record::LogReader`.
//!
//! The binary is the one `cargo build --workspace --bins` puts next to `halc`
//! ([`support::plant_sim_path`]). Every test uses its own robot name (pid + tag) and a temporary
//! config and log directory.
//! Timing bounds are generous (the machine is shared): the tests count and check accounting.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use halc::config::Config;
use halc::contract::{CommandMode, ControllerEndpoint, JointState, StatusWord, TorqueCommand};
use halc::experiment::Experiment;
use halc::model::{ArmDynamics, ArmState};
use halc::record::{EventCode, LogReader, PlantCycleRecord};
use halc::sim::{run_sim, SimCycle};

use crate::support;

const WAIT: Duration = Duration::from_secs(20);

struct Setup {
    dir: tempfile::TempDir,
    robot: String,
    config_path: PathBuf,
    config: Config,
}

impl Setup {
    /// A temp dir with a config for a robot of its own: paper defaults, no RT scheduling (shared
    /// machine), logs into the temp dir, plus `extra` TOML lines appended to `[plant]`.
    fn new(tag: &str, plant_extra: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let robot = format!(
            "ps{}-{tag}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let dir = tempfile::tempdir().unwrap();
        let text = format!(
            "[robot]\nname = \"{robot}\"\n\n[rt]\nscheduler = \"other\"\nlock_memory = false\n\n\
             [plant]\n{plant_extra}\n\n[plant.rt]\nscheduler = \"other\"\nlock_memory = false\n\n\
             [record]\ndir = \"{}\"\n",
            dir.path().join("runs").display()
        );
        let config_path = dir.path().join("halc.toml");
        std::fs::write(&config_path, text).unwrap();
        let config = Config::load(&config_path).unwrap();
        Self {
            dir,
            robot,
            config_path,
            config,
        }
    }

    fn log_path(&self, stem: &str) -> PathBuf {
        self.dir
            .path()
            .join("runs")
            .join(format!("{stem}-plant.mcap"))
    }

    /// Starts plant-sim with this config, `--log-name main` and `args`.
    fn spawn(&self, args: &[&str]) -> Plant {
        self.spawn_named("main", args)
    }

    fn spawn_named(&self, stem: &str, args: &[&str]) -> Plant {
        let stderr_path = self.dir.path().join(format!("{stem}.stderr"));
        let child = Command::new(support::plant_sim_path())
            .arg("--config")
            .arg(&self.config_path)
            .args(["--log-name", stem])
            .args(args)
            .current_dir(self.dir.path())
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(File::create(&stderr_path).unwrap())
            .spawn()
            .expect("start plant-sim");
        Plant {
            child: Some(child),
            stderr_path,
        }
    }

    fn connect(&self) -> ControllerEndpoint {
        ControllerEndpoint::wait_for_drive(&self.robot, WAIT).expect("plant-sim appears")
    }
}

/// A running plant-sim; killed on drop if still running.
struct Plant {
    child: Option<Child>,
    stderr_path: PathBuf,
}

impl Plant {
    fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(self.pid() as i32, sig) };
        assert_eq!(rc, 0, "kill({sig})");
    }

    /// Waits (bounded) for the exit.
    fn wait(&mut self) -> ExitStatus {
        let child = self.child.as_mut().unwrap();
        let deadline = Instant::now() + WAIT;
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                self.child = None;
                return status;
            }
            assert!(
                Instant::now() < deadline,
                "plant-sim did not exit: {}",
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn stop(&mut self) -> ExitStatus {
        self.signal(libc::SIGTERM);
        self.wait()
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_path).unwrap_or_default()
    }
}

impl Drop for Plant {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Waits for the handshake's state 0.
fn handshake(ctrl: &mut ControllerEndpoint) -> JointState {
    let s = ctrl.wait_for_state(WAIT).unwrap().expect("state 0");
    assert_eq!(s.seq, 0);
    assert!(s.status.intersects(StatusWord::AWAITING_FIRST_COMMAND));
    s
}

/// Sends `cmd` answering `last` and waits for the answer (lockstep: `seq + 1`).
fn round_trip(
    ctrl: &mut ControllerEndpoint,
    last: &JointState,
    mut cmd: TorqueCommand,
) -> JointState {
    cmd.seq = last.last_command_seq + 1;
    cmd.answers_seq = last.seq;
    ctrl.publish_command(&cmd).unwrap();
    let s = ctrl.wait_for_state(WAIT).unwrap().expect("answer");
    assert_eq!(s.seq, last.seq + 1, "one new state per command");
    s
}

fn arm_state(s: &JointState) -> ArmState {
    ArmState::from_slices(s.q(), s.qd())
}

fn assert_bits(got: &[f64], want: &[f64], what: &str, k: u64) {
    assert_eq!(got.len(), want.len());
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        assert_eq!(
            g.to_bits(),
            w.to_bits(),
            "{what}[{j}] at seq {k}: {g} vs {w}"
        );
    }
}

fn read_log(path: &Path) -> (LogReader, Vec<PlantCycleRecord>) {
    let log = LogReader::open(path).expect("plant log readable");
    let cycles = log.plant_cycles().expect("a plant log").to_vec();
    (log, cycles)
}

fn summary(log: &LogReader) -> serde_json::Value {
    let json = log.summary_json().expect("final summary in the log");
    serde_json::from_str(json).unwrap()
}

#[test]
fn help_exits_zero_and_lists_the_options() {
    let out = Command::new(support::plant_sim_path())
        .arg("--help")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in [
        "--config",
        "--clock",
        "--out-dir",
        "--log-name",
        "--no-record",
        "--duration",
    ] {
        assert!(text.contains(opt), "{opt} in {text}");
    }
}

#[test]
fn a_bad_config_exits_2_with_one_line_naming_the_key_and_a_bad_argument_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[plant]\nwatchdog_ms = 0\n").unwrap();
    let out = Command::new(support::plant_sim_path())
        .arg("--config")
        .arg(&path)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains("bad.toml") && err.contains("plant.watchdog_ms"),
        "{err}"
    );

    let out = Command::new(support::plant_sim_path())
        .args(["--clock", "sideways"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("sideways"));
}

/// The numerics-preserving core of the two-process equivalence: the test runs the law, the
/// plant-sim process integrates, and every state equals `run_sim`'s bit for bit.
#[test]
fn lockstep_over_iceoryx2_gives_states_bit_identical_to_run_sim_for_2000_cycles() {
    const CYCLES: u64 = 2000;
    let setup = Setup::new("equiv", "");
    let mut config = setup.config.clone();
    config.run.duration_s = CYCLES as f64 * config.control_loop.period_s();

    // The reference: the in-process closed loop.
    let experiment = Experiment::new(&config).unwrap();
    let mut reference = Vec::new();
    let out = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
        reference.push((c.plant.clone(), c.record().tau[..2].to_vec()));
    })
    .unwrap();
    assert_eq!(out.cycles, CYCLES);

    let mut plant = setup.spawn(&[]);
    let mut ctrl = setup.connect();
    let mut law = experiment.law().unwrap();
    let dt = experiment.dt_s();
    let mut s = handshake(&mut ctrl);
    let started = Instant::now();
    for k in 0..CYCLES {
        let (want, want_u) = &reference[k as usize];
        let state = arm_state(&s);
        assert_bits(state.q.as_slice(), want.q.as_slice(), "q", k);
        assert_bits(state.qd.as_slice(), want.qd.as_slice(), "qd", k);
        let desired = experiment.trajectory.sample(k as f64 * dt);
        let u = law
            .step(state.q.as_slice(), state.qd.as_slice(), &desired)
            .unwrap()
            .u
            .clone();
        assert_bits(u.as_slice(), want_u.as_slice(), "u", k);
        s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(u.as_slice()).unwrap());
        assert!(
            !s.status.intersects(StatusWord::FAULT_MASK),
            "no fault at seq {}",
            s.seq
        );
        assert_bits(s.tau_applied(), u.as_slice(), "tau_applied", s.seq);
    }
    let elapsed = started.elapsed();
    let last = arm_state(&s);
    assert_bits(last.q.as_slice(), out.final_state.q.as_slice(), "q", CYCLES);
    assert_bits(
        last.qd.as_slice(),
        out.final_state.qd.as_slice(),
        "qd",
        CYCLES,
    );
    eprintln!(
        "lockstep between two processes: {CYCLES} cycles in {:.3} s = {:.0} cycles/s",
        elapsed.as_secs_f64(),
        CYCLES as f64 / elapsed.as_secs_f64()
    );

    // The controller's last word, then the launcher's SIGTERM.
    let off = round_trip(&mut ctrl, &s, TorqueCommand::torque_off(2).unwrap());
    assert!(off.status.intersects(StatusWord::TORQUE_OFF));
    let exit = plant.stop();
    assert_eq!(exit.code(), Some(0), "{}", plant.stderr());

    let (log, cycles) = read_log(&setup.log_path("main"));
    assert!(log.report().complete, "{:?}", log.report());
    assert_eq!(
        cycles.len() as u64,
        CYCLES + 2,
        "one record per command answered, plus the final STOPPING state"
    );
    for (i, rec) in cycles.iter().take(CYCLES as usize).enumerate() {
        let k = i as u64 + 1;
        assert_eq!(rec.seq, k);
        assert!(rec.fresh_command);
        assert_eq!(rec.command_seq, k);
        let want = if k < CYCLES {
            &reference[k as usize].0
        } else {
            &out.final_state
        };
        assert_bits(&rec.q[..2], want.q.as_slice(), "log q", k);
        assert_bits(&rec.qd[..2], want.qd.as_slice(), "log qd", k);
        assert_bits(
            &rec.tau_applied[..2],
            reference[i].1.as_slice(),
            "log tau",
            k,
        );
    }
    let sum = summary(&log);
    assert_eq!(sum["periods"], CYCLES + 1);
    assert_eq!(sum["commands"], CYCLES + 1);
    assert_eq!(sum["stop_reason"], "signal");
    assert_eq!(sum["dropped_cycles"], 0);
    assert_eq!(sum["clock"], "lockstep");
}

#[test]
fn sigterm_stops_in_order_with_exit_0_a_stopping_state_and_a_complete_log() {
    const COMMANDS: u64 = 300;
    let setup = Setup::new("term", "");
    let mut plant = setup.spawn(&[]);
    let mut ctrl = setup.connect();
    let mut s = handshake(&mut ctrl);
    for _ in 0..COMMANDS {
        s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.1, 0.0]).unwrap());
    }
    plant.signal(libc::SIGTERM);
    let stopping = ctrl
        .wait_for_state(WAIT)
        .unwrap()
        .expect("the STOPPING state");
    assert_eq!(stopping.seq, s.seq + 1);
    assert!(stopping.status.intersects(StatusWord::STOPPING));
    assert!(stopping.status.intersects(StatusWord::TORQUE_OFF));
    assert_eq!(plant.wait().code(), Some(0), "{}", plant.stderr());

    let (log, cycles) = read_log(&setup.log_path("main"));
    assert!(log.report().complete);
    assert!(log.report().gaps.is_empty());
    // One record per command, plus the final STOPPING state.
    assert_eq!(cycles.len() as u64, COMMANDS + 1);
    assert_eq!(cycles.last().unwrap().seq, COMMANDS + 1);
    assert!(cycles
        .last()
        .unwrap()
        .status
        .intersects(StatusWord::STOPPING));
    let last_event = log.events().last().expect("events");
    assert_eq!(last_event.code(), Some(EventCode::StopRequested));
    let sum = summary(&log);
    assert_eq!(sum["commands"], COMMANDS);
    assert_eq!(sum["periods"], COMMANDS);
    let run = log.run_info().expect("run metadata");
    assert!(run.config_toml.contains(&setup.robot));
}

#[test]
fn a_second_plant_sim_for_the_same_robot_exits_1_naming_the_robot_and_the_first_pid() {
    let setup = Setup::new("twice", "");
    let mut first = setup.spawn(&[]);
    let _ctrl = setup.connect();
    let mut second = setup.spawn_named("second", &[]);
    let exit = second.wait();
    let err = second.stderr();
    assert_eq!(exit.code(), Some(1), "{err}");
    assert!(err.contains(&setup.robot), "{err}");
    assert!(err.contains("already running"), "{err}");
    assert!(err.contains(&format!("pid {}", first.pid())), "{err}");
    assert!(
        !setup.log_path("second").exists(),
        "the refused plant creates no log"
    );
    assert_eq!(first.stop().code(), Some(0));
}

#[test]
fn realtime_mode_publishes_every_period_and_logs_one_record_per_period() {
    // It counts the states received in 2 s of wall time.
    let _timing = support::timing_lock();
    let setup = Setup::new("rt", "");
    let mut plant = setup.spawn(&["--clock", "realtime"]);
    let mut ctrl = setup.connect();
    let arm = halc::experiment::plant_model(&setup.config).unwrap();
    let first = ctrl.wait_for_state(WAIT).unwrap().expect("a state");
    let (mut last, mut received, mut consecutive, mut command_seq) = (first.seq, 1u64, 0u64, 0);
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(2) {
        let Some(s) = ctrl.wait_for_state(Duration::from_secs(1)).unwrap() else {
            panic!("states stopped coming after seq {last}");
        };
        assert!(s.seq > last, "seq increases: {} after {last}", s.seq);
        consecutive += u64::from(s.seq == last + 1);
        last = s.seq;
        received += 1;
        // Gravity compensation: the arm stays where it is.
        let mut gravity = [0.0; 2];
        arm.gravity_into(s.q(), &mut gravity);
        let mut cmd = TorqueCommand::enabled(&gravity).unwrap();
        command_seq += 1;
        cmd.seq = command_seq;
        cmd.answers_seq = s.seq;
        ctrl.publish_command(&cmd).unwrap();
    }
    assert!(received >= 500, "only {received} states in 2 s");
    assert!(
        consecutive * 2 >= received,
        "{consecutive} of {received} consecutive"
    );
    let mut off = TorqueCommand::torque_off(2).unwrap();
    off.seq = command_seq + 1;
    ctrl.publish_command(&off).unwrap();
    assert_eq!(plant.stop().code(), Some(0), "{}", plant.stderr());

    let (log, cycles) = read_log(&setup.log_path("main"));
    assert!(log.report().complete);
    assert!(log.report().gaps.is_empty(), "{:?}", log.report().gaps);
    let sum = summary(&log);
    let periods = sum["periods"].as_u64().unwrap();
    assert_eq!(
        cycles.len() as u64,
        periods + 1,
        "one record per period, plus the final STOPPING state"
    );
    assert!(periods >= 1000, "{periods} periods in more than 2 s");
    for (i, rec) in cycles.iter().enumerate() {
        assert_eq!(rec.seq, i as u64 + 1);
        assert_eq!(rec.clock_mode, halc::record::clock_mode::REALTIME);
    }
    let fresh = cycles.iter().filter(|r| r.fresh_command).count() as u64;
    let missed = sum["missed_periods"].as_u64().unwrap();
    let stale_flagged = cycles
        .iter()
        .filter(|r| r.status.intersects(StatusWord::STALE_COMMAND))
        .count() as u64;
    assert!(
        fresh >= received / 2,
        "{fresh} fresh of {received} answered"
    );
    let commands = sum["commands"].as_u64().unwrap();
    assert!(
        commands <= command_seq + 1 && commands >= fresh,
        "{commands} commands"
    );
    assert!(
        missed >= stale_flagged,
        "{missed} missed vs {stale_flagged} flagged"
    );
    assert_eq!(sum["clock"], "free-running");
    assert_eq!(sum["watchdog_trips"], 0);
    assert_eq!(sum["timing"]["cycles"], periods);
}

#[test]
fn a_silent_controller_trips_the_watchdog_fault_bit_in_the_states_and_an_event_in_the_log() {
    // A 30 ms watchdog: a longer stall of this thread between two round trips trips it early.
    let _timing = support::timing_lock();
    let setup = Setup::new("wd", "watchdog_ms = 30");
    let mut plant = setup.spawn(&[]);
    let mut ctrl = setup.connect();
    let mut s = handshake(&mut ctrl);
    for _ in 0..50 {
        s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.2, 0.1]).unwrap());
    }
    // Silence.
    let tripped = ctrl
        .wait_for_state(WAIT)
        .unwrap()
        .expect("the watchdog state");
    assert_eq!(tripped.seq, s.seq + 1);
    assert!(tripped.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert!(tripped.status.intersects(StatusWord::TORQUE_OFF));
    // Latched: an ENABLED command is ignored, the arm is braked.
    let after = round_trip(
        &mut ctrl,
        &tripped,
        TorqueCommand::enabled(&[1.0, 1.0]).unwrap(),
    );
    assert!(after.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert_eq!(after.tau_applied(), &[0.0, 0.0]);
    assert_eq!(after.q(), tripped.q());
    assert_eq!(plant.stop().code(), Some(0), "{}", plant.stderr());

    let (log, cycles) = read_log(&setup.log_path("main"));
    assert!(log.report().gaps.is_empty());
    assert_eq!(
        cycles.len(),
        53,
        "50 commands + the watchdog state + 1 ignored command + the final STOPPING state"
    );
    let trip = &cycles[50];
    assert_eq!(trip.seq, 51);
    assert!(!trip.fresh_command);
    assert!(trip.status.intersects(StatusWord::WATCHDOG_TRIPPED));
    assert!(cycles[51].status.intersects(StatusWord::WATCHDOG_TRIPPED));
    let events: Vec<_> = log
        .events()
        .iter()
        .filter(|e| e.code() == Some(EventCode::WatchdogTrip))
        .collect();
    assert_eq!(events.len(), 1);
    assert_eq!(events[0].cycle, 51);
    assert!(events[0].text().contains("watchdog"));
    assert_eq!(summary(&log)["watchdog_trips"], 1);
}

#[test]
fn a_rejected_command_turns_torque_off_with_its_reason_in_the_log() {
    let setup = Setup::new("rej", "");
    let mut plant = setup.spawn(&[]);
    let mut ctrl = setup.connect();
    let mut s = handshake(&mut ctrl);
    s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.2, 0.1]).unwrap());
    let mut nan = TorqueCommand::enabled(&[0.2, 0.1]).unwrap();
    nan.tau[0] = f64::NAN;
    s = round_trip(&mut ctrl, &s, nan);
    assert!(s.status.intersects(StatusWord::COMMAND_REJECTED));
    assert!(s.status.intersects(StatusWord::REJECTED_NON_FINITE));
    assert_eq!(s.tau_applied(), &[0.0, 0.0]);
    assert_eq!(plant.stop().code(), Some(0));
    let (log, _) = read_log(&setup.log_path("main"));
    let ev = log
        .events()
        .iter()
        .find(|e| e.code() == Some(EventCode::CommandRejected))
        .expect("rejection event");
    assert_eq!(ev.cycle, 2);
    assert!(ev.text().contains("non-finite"), "{}", ev.text());
    assert_eq!(summary(&log)["rejected_commands"], 1);
}

#[test]
fn a_controller_that_connects_after_another_left_gets_the_last_state_and_continues() {
    let setup = Setup::new("again", "");
    let mut plant = setup.spawn(&[]);
    let last = {
        let mut ctrl = setup.connect();
        let mut s = handshake(&mut ctrl);
        for _ in 0..10 {
            s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.0, 0.0]).unwrap());
        }
        round_trip(&mut ctrl, &s, TorqueCommand::torque_off(2).unwrap())
    };
    let mut ctrl = setup.connect();
    let s = ctrl
        .wait_for_state(WAIT)
        .unwrap()
        .expect("the idle plant republishes");
    assert_eq!((s.seq, s.q()), (last.seq, last.q()));
    let next = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.0, 0.0]).unwrap());
    assert_eq!(next.seq, 12);
    assert_eq!(plant.stop().code(), Some(0));
}

#[test]
fn the_duration_limit_stops_the_plant_by_itself_after_whole_periods() {
    let setup = Setup::new("dur", "");
    let mut plant = setup.spawn(&["--duration", "0.05", "--out-dir", "elsewhere"]);
    let mut ctrl = setup.connect();
    let mut s = handshake(&mut ctrl);
    for _ in 0..49 {
        s = round_trip(&mut ctrl, &s, TorqueCommand::enabled(&[0.0, 0.0]).unwrap());
    }
    // The 50th period ends the run: only the newest state is kept, so its answer (seq 50) may
    // already be replaced by the STOPPING state (seq 51) when we look.
    let mut cmd = TorqueCommand::enabled(&[0.0, 0.0]).unwrap();
    cmd.seq = s.last_command_seq + 1;
    cmd.answers_seq = s.seq;
    ctrl.publish_command(&cmd).unwrap();
    let mut stopping = ctrl.wait_for_state(WAIT).unwrap().expect("answer");
    if !stopping.status.intersects(StatusWord::STOPPING) {
        assert_eq!(stopping.seq, 50);
        stopping = ctrl.wait_for_state(WAIT).unwrap().expect("STOPPING");
    }
    assert_eq!(stopping.seq, 51);
    assert!(stopping.status.intersects(StatusWord::STOPPING));
    assert_eq!(plant.wait().code(), Some(0), "{}", plant.stderr());
    let path = setup.dir.path().join("elsewhere").join("main-plant.mcap");
    let (log, cycles) = read_log(&path);
    assert_eq!(cycles.len(), 51, "50 periods and the final STOPPING state");
    assert_eq!(summary(&log)["stop_reason"], "duration");
}

#[test]
fn with_no_record_nothing_is_written_and_the_mode_field_of_commands_is_honoured() {
    let setup = Setup::new("norec", "");
    let mut plant = setup.spawn(&["--no-record"]);
    let mut ctrl = setup.connect();
    let s = handshake(&mut ctrl);
    let mut connect_only = TorqueCommand::torque_off(2).unwrap();
    connect_only.mode = CommandMode::TorqueOff.code();
    let s1 = round_trip(&mut ctrl, &s, connect_only);
    assert!(s1.status.intersects(StatusWord::DISABLED));
    assert_eq!(s1.q(), s.q(), "a disabled arm is braked");
    assert_eq!(plant.stop().code(), Some(0));
    assert!(!setup.dir.path().join("runs").exists());
}
