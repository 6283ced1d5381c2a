//! The EtherCAT bridge (`halc-ethercat`) against emulated CiA 402 drives (`ecat-emulator` with
//! halc's paper arm behind them) on a veth pair in a network namespace: conformance, the
//! paper's experiment against `halc sim`, and the faults (a drive fault and its reset, link
//! down, the bridge killed, a SubDevice missing). Needs root; without it each test prints
//! `SKIP ...` and passes.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use halc::config::Config;
use halc::record::{EventCode, LogReader};
use halc_ecat_rig::{can_run, Emulator, Netns, MAIN_IF};

use crate::support::{
    assert_exit, halc, json_stdout, output_within, signal, timing_lock, unique_robot, wait_status,
    write_config,
};

/// `ecat-emulator` and `halc-ethercat`, next to `halc`.
fn bin(name: &str) -> PathBuf {
    crate::support::halc_path().with_file_name(name)
}

fn bus_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/ethercat-emulated.toml")
}

/// The bridge process; killed on drop, so a failed test leaves no bridge behind.
struct Bridge(Child);

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A namespace, the emulated drives (`emulator_args` added) and a config for a unique robot.
struct Rig {
    ns: Netns,
    emulator: Emulator,
    dir: tempfile::TempDir,
    robot: String,
    config: PathBuf,
}

fn rig(tag: &str, emulator_args: &[&str], edit: impl FnOnce(&mut Config)) -> Rig {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot(tag);
    let config = write_config(dir.path(), "cfg", &robot, edit);
    let ns = Netns::create(tag);
    let mut args = vec![
        "--config",
        config.to_str().unwrap(),
        "--max-torque-permille",
        "5000",
        "--rt-priority",
        "70",
    ];
    args.extend_from_slice(emulator_args);
    let emulator = Emulator::start_with(&bin("ecat-emulator"), &ns, &args);
    Rig {
        ns,
        emulator,
        dir,
        robot,
        config,
    }
}

impl Rig {
    /// The bridge in the namespace, logging to `<dir>/bridge-ethercat.mcap`, stderr to a file.
    fn bridge(&self) -> Bridge {
        self.bridge_on(&bus_config())
    }

    /// [`Self::bridge`] with the bus config `bus`.
    fn bridge_on(&self, bus: &Path) -> Bridge {
        let err = std::fs::File::create(self.dir.path().join("bridge.err")).unwrap();
        Command::new("ip")
            .args(["netns", "exec", &self.ns.name])
            .arg(bin("halc-ethercat"))
            .arg("--config")
            .arg(&self.config)
            .arg("--bus")
            .arg(bus)
            .arg("--out-dir")
            .arg(self.dir.path())
            .args(["--log-name", "bridge"])
            .env("RUST_LOG", "info,ethercrab=warn,ethercrab::pdu_loop=off")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err)
            .spawn()
            .map(Bridge)
            .expect("start halc-ethercat")
    }

    fn bridge_stderr(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("bridge.err")).unwrap_or_default()
    }

    /// Starts the bridge and waits until it serves.
    fn serving_bridge(&self) -> Bridge {
        self.serving_bridge_on(&bus_config())
    }

    /// [`Self::serving_bridge`] with the bus config `bus`.
    fn serving_bridge_on(&self, bus: &Path) -> Bridge {
        let mut bridge = self.bridge_on(bus);
        let deadline = Instant::now() + Duration::from_secs(30);
        while !self.bridge_stderr().contains("serving") {
            if let Ok(Some(status)) = bridge.0.try_wait() {
                panic!("the bridge exited ({status}):\n{}", self.bridge_stderr());
            }
            assert!(
                Instant::now() < deadline,
                "bridge not serving:\n{}",
                self.bridge_stderr()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        bridge
    }

    /// `halc run` against the bridge.
    fn controller(&self, extra: &[&str]) -> Command {
        let mut cmd = halc();
        cmd.arg("run")
            .arg("--config")
            .arg(&self.config)
            .arg("--out-dir")
            .arg(self.dir.path())
            .args(extra);
        cmd
    }

    /// Stops the bridge in order; its exit status must be 0 within 10 s.
    fn stop_bridge(&self, mut bridge: Bridge) {
        signal(&bridge.0, libc::SIGINT);
        let status = wait_status(&mut bridge.0, Duration::from_secs(10));
        assert_eq!(
            status.and_then(|s| s.code()),
            Some(0),
            "bridge did not stop in order:\n{}",
            self.bridge_stderr()
        );
    }

    fn bridge_log(&self) -> LogReader {
        LogReader::open(self.dir.path().join("bridge-ethercat.mcap")).expect("bridge log")
    }

    /// The emulator's `status` of drive `i` once `done` holds for it (within `within`).
    fn drive_status_when(
        &mut self,
        i: usize,
        within: Duration,
        done: impl Fn(&std::collections::HashMap<String, String>) -> bool,
    ) -> std::collections::HashMap<String, String> {
        let deadline = Instant::now() + within;
        loop {
            let s = self.emulator.status().swap_remove(i);
            if done(&s) || Instant::now() > deadline {
                return s;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// A rig with the bridge serving and `halc run` (paper-ethercat gains, 30 s) 2 s into its run.
fn running(tag: &str) -> (Rig, Bridge, Child) {
    let rig = rig(tag, &[], |c| {
        c.controller.k = vec![1.0, 1.0];
        c.controller.k_l = vec![0.5, 0.5];
        c.run.duration_s = 30.0;
    });
    let bridge = rig.serving_bridge();
    let mut run = rig.controller(&["--no-record"]);
    run.stdout(Stdio::piped()).stderr(Stdio::piped());
    let controller = run.spawn().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    (rig, bridge, controller)
}

fn num(s: &std::collections::HashMap<String, String>, key: &str) -> i64 {
    let v = &s[key];
    v.strip_prefix("0x")
        .map(|h| i64::from_str_radix(h, 16).unwrap())
        .unwrap_or_else(|| v.parse().unwrap())
}

/// `halc conformance` against the rig's robot passes every check; its report.
fn conformance_passes(rig: &Rig) -> String {
    let mut cmd = halc();
    cmd.args(["conformance", "--robot", &rig.robot]);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let report = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        report.contains("PASS: 10 passed, 0 failed, 0 skipped"),
        "{report}"
    );
    report
}

/// The log's first drive fault event.
fn fault_event(log: &LogReader) -> &halc::record::EventRecord {
    log.events()
        .iter()
        .find(|e| e.code() == Some(EventCode::PlantFault))
        .expect("a drive fault event")
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_subdevice_missing_at_start_up_is_named_and_the_bridge_exits_1() {
    if !can_run("a_subdevice_missing_at_start_up_is_named_and_the_bridge_exits_1") {
        return;
    }
    let rig = rig("ecmiss", &["--subdevices", "1"], |_| {});
    let mut bridge = rig.bridge();
    let status = wait_status(&mut bridge.0, Duration::from_secs(30)).expect("the bridge exits");
    assert_eq!(status.code(), Some(1), "{}", rig.bridge_stderr());
    let err = rig.bridge_stderr();
    assert!(
        err.contains(&format!(
            "SubDevice missing: joint 2 is driven by the SubDevice at position 1, but the ring on {MAIN_IF} has 1 SubDevice(s)"
        )),
        "{err}"
    );
}

#[test]
fn conformance_passes_through_the_bridge_and_its_log_has_every_periods_fieldbus_words() {
    if !can_run(
        "conformance_passes_through_the_bridge_and_its_log_has_every_periods_fieldbus_words",
    ) {
        return;
    }
    let _timing = timing_lock();
    let rig = rig("ecconf", &[], |_| {});
    let bridge = rig.serving_bridge();
    let report = conformance_passes(&rig);
    assert!(report.contains("drive 'ethercat'"), "{report}");
    rig.stop_bridge(bridge);

    let log = rig.bridge_log();
    let cycles = log.plant_cycles().unwrap();
    assert!(
        cycles.len() > 1000,
        "{} periods: {:?}",
        cycles.len(),
        log.report()
    );
    assert!(cycles.iter().all(|c| c.has_fieldbus));
    let answered = cycles
        .iter()
        .filter(|c| c.fieldbus.working_counter == 6)
        .count();
    assert!(
        cycles
            .iter()
            .all(|c| c.fieldbus.expected_working_counter == 6
                && matches!(c.fieldbus.working_counter, 0 | 6)),
        "3 per drive (LRW read + write) or a lost exchange"
    );
    assert!(
        answered * 100 > cycles.len() * 95,
        "{answered} of {} answered",
        cycles.len()
    );
    // The conformance's enabled phases: both drives in Operation enabled (0x6041 & 0x6f =
    // 0x27), in OP, with the torque sent in per mille of the rated 10 Nm.
    let enabled: Vec<_> = cycles
        .iter()
        .filter(|c| c.fieldbus.statusword[..2].iter().all(|&s| s & 0x6f == 0x27))
        .collect();
    assert!(enabled.len() > 100, "{} periods enabled", enabled.len());
    assert!(enabled.iter().all(|c| c.fieldbus.al_status[..2] == [8, 8]));
    assert!(enabled
        .iter()
        .any(|c| c.fieldbus.target_torque[0] == 10 && c.fieldbus.controlword[0] == 0x0f));
    let clamped = enabled
        .iter()
        .any(|c| c.fieldbus.target_torque[..2] == [5000, -5000]);
    assert!(clamped, "the clamp check's 50 Nm as 5000 per mille");
}

#[test]
fn with_dc_sync0_the_drives_take_their_outputs_on_sync0_and_conformance_passes() {
    if !can_run("with_dc_sync0_the_drives_take_their_outputs_on_sync0_and_conformance_passes") {
        return;
    }
    let _timing = timing_lock();
    let mut rig = rig("ecdc", &[], |_| {});
    let text = std::fs::read_to_string(bus_config()).unwrap();
    assert!(text.contains("sync = \"free-run\""));
    let bus = rig.dir.path().join("bus-dc.toml");
    std::fs::write(
        &bus,
        text.replace("sync = \"free-run\"", "sync = \"dc-sync0\""),
    )
    .unwrap();
    let bridge = rig.serving_bridge_on(&bus);
    conformance_passes(&rig);
    for i in 0..2 {
        let s = rig.drive_status_when(i, Duration::ZERO, |_| true);
        // SYNC0 at the 1 ms period since OP: the drives took their outputs on the pulses.
        assert!(num(&s, "sync0_events") > 1000, "{s:?}");
    }
    rig.stop_bridge(bridge);
    assert!(
        rig.bridge_stderr().contains("sync=DcSync0"),
        "{}",
        rig.bridge_stderr()
    );
}

/// The paper's per-period figures through controller -> iceoryx2 -> bridge -> veth -> emulated
/// drives against `halc sim` of the same config (`config/paper-ethercat.toml`'s gains).
#[test]
fn the_paper_experiment_through_the_bridge_agrees_with_halc_sim() {
    if !can_run("the_paper_experiment_through_the_bridge_agrees_with_halc_sim") {
        return;
    }
    let _timing = timing_lock();
    let rig = rig("ecpaper", &[], |c| {
        c.controller.k = vec![1.0, 1.0];
        c.controller.k_l = vec![0.5, 0.5];
        c.run.duration_s = 8.0;
    });
    let bridge = rig.serving_bridge();
    let out = output_within(
        rig.controller(&["--json", "--no-record"]),
        Duration::from_secs(60),
    );
    rig.stop_bridge(bridge);
    assert_exit(&out, 0);
    let through = json_stdout(&out);
    let mut cmd = halc();
    cmd.arg("sim")
        .arg("--config")
        .arg(&rig.config)
        .arg("--json");
    let sim = json_stdout(&output_within(cmd, Duration::from_secs(60)));
    for j in 0..2 {
        let periods = |v: &serde_json::Value| -> Vec<f64> {
            v["joints"][j]["periods"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["max_abs_error"].as_f64().unwrap())
                .collect()
        };
        let (a, b) = (periods(&through), periods(&sim));
        assert_eq!(a.len(), b.len());
        // Whole periods: within 5 % of halc sim. The quantisation (2 pi /
        // 131072 rad, 0.01 Nm) and one period of fieldbus delay explain differences of ~1 %.
        // The first two periods are whole in an 8 s run for both joints (4 s and 3 s periods).
        for (k, (x, y)) in a.iter().zip(&b).take(2).enumerate() {
            assert!(
                (x - y).abs() <= 0.05 * y,
                "joint {} period {k}: {x} through the bridge, {y} in halc sim",
                j + 1
            );
        }
    }
}

#[test]
fn a_drive_fault_stops_the_controller_naming_the_error_code_and_a_new_run_resets_and_re_enables() {
    if !can_run("a_drive_fault_stops_the_controller_naming_the_error_code_and_a_new_run_resets_and_re_enables") {
        return;
    }
    let _timing = timing_lock();
    let (mut rig, bridge, controller) = running("ecfault");
    assert_eq!(rig.emulator.command("fault 1 0x2310").last().unwrap(), "ok");
    let out = crate::support::wait_output(controller, Duration::from_secs(10));
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("DRIVE_FAULT"), "{}", stderr(&out));
    let s = rig.drive_status_when(1, Duration::ZERO, |_| true);
    assert_eq!(num(&s, "error_code"), 0x2310);
    assert_eq!(num(&s, "torque_permille"), 0);

    // A new controller run resets the fault (FAULT_RESET: the bridge's fault reset edge) and
    // enables again.
    let out = output_within(
        rig.controller(&["--no-record", "--duration", "2"]),
        Duration::from_secs(60),
    );
    if out.status.code() != Some(0) {
        let status = rig.emulator.status();
        rig.stop_bridge(bridge);
        let events: Vec<String> = rig
            .bridge_log()
            .events()
            .iter()
            .map(|e| format!("{} {:?} {}", e.cycle, e.code(), e.text()))
            .collect();
        panic!(
            "reset run failed:\n{}\nbridge events:\n{}\ndrives: {status:?}",
            stderr(&out),
            events.join("\n")
        );
    }
    let s = rig.drive_status_when(1, Duration::ZERO, |_| true);
    assert_eq!(num(&s, "error_code"), 0, "the fault was reset");
    rig.stop_bridge(bridge);
    let log = rig.bridge_log();
    let fault = fault_event(&log);
    assert_eq!(
        fault.text(),
        "joint 2 (SubDevice 1): error 0x2310 (continuous over-current): torque off until FAULT_RESET"
    );
    assert!(log
        .events()
        .iter()
        .any(|e| e.code() == Some(EventCode::FaultReset)));
}

#[test]
fn link_down_mid_run_is_reported_within_a_few_cycles_and_the_drives_watchdog_turns_torque_off() {
    if !can_run("link_down_mid_run_is_reported_within_a_few_cycles_and_the_drives_watchdog_turns_torque_off") {
        return;
    }
    let _timing = timing_lock();
    let (mut rig, bridge, controller) = running("eclink");
    let before = rig.drive_status_when(0, Duration::ZERO, |_| true);
    assert_ne!(
        num(&before, "torque_permille"),
        0,
        "the controller drives joint 1"
    );
    let down_ns = halc::contract::monotonic_now_ns();
    let ip = Command::new("ip")
        .args(["-n", &rig.ns.name, "link", "set", MAIN_IF, "down"])
        .status()
        .unwrap();
    assert!(ip.success());
    let out = crate::support::wait_output(controller, Duration::from_secs(10));
    assert_exit(&out, 1);
    assert!(stderr(&out).contains("DRIVE_FAULT"), "{}", stderr(&out));
    // The drives see no frames: their process data watchdog (100 ms) turns torque off.
    for i in 0..2 {
        let s = rig.drive_status_when(i, Duration::from_secs(2), |s| {
            num(s, "watchdog_expirations") >= 1 && num(s, "torque_permille") == 0
        });
        assert!(num(&s, "watchdog_expirations") >= 1, "{s:?}");
        assert_eq!(num(&s, "torque_permille"), 0, "{s:?}");
    }
    // Nothing hangs: the bridge stops in order with the link still down.
    rig.stop_bridge(bridge);
    let log = rig.bridge_log();
    let fault = fault_event(&log);
    assert!(
        fault.text().starts_with("EtherCAT: link down"),
        "{}",
        fault.text()
    );
    let after_ms = (fault.stamp_ns.saturating_sub(down_ns)) as f64 / 1e6;
    assert!(
        after_ms < 100.0,
        "reported {after_ms} ms after the link went down"
    );
}

#[test]
fn a_killed_bridge_leaves_the_drives_torque_off_by_their_own_watchdog() {
    if !can_run("a_killed_bridge_leaves_the_drives_torque_off_by_their_own_watchdog") {
        return;
    }
    let _timing = timing_lock();
    let (mut rig, mut bridge, controller) = running("eckill");
    let before = rig.drive_status_when(0, Duration::ZERO, |_| true);
    assert_ne!(
        num(&before, "torque_permille"),
        0,
        "the controller drives joint 1"
    );
    // `ip netns exec` execs the bridge: the child is the bridge itself.
    signal(&bridge.0, libc::SIGKILL);
    let _ = bridge.0.wait();
    for i in 0..2 {
        let s = rig.drive_status_when(i, Duration::from_secs(2), |s| {
            num(s, "watchdog_expirations") >= 1 && num(s, "torque_permille") == 0
        });
        assert!(num(&s, "watchdog_expirations") >= 1, "{s:?}");
        assert_eq!(num(&s, "torque_permille"), 0, "{s:?}");
    }
    let out = crate::support::wait_output(controller, Duration::from_secs(10));
    assert_exit(&out, 1);
}

/// The bridge's cycle (`Drive::write` + `Drive::read`: one exchange) and its enable and
/// disable allocate and free nothing, run in this process on the emulated ring.
#[test]
fn the_bridges_exchange_enable_and_disable_allocate_nothing() {
    use halc::drive::{CycleTime, Drive};
    if !can_run("the_bridges_exchange_enable_and_disable_allocate_nothing") {
        return;
    }
    let rig = rig("ecalloc", &[], |_| {});
    let ns = rig.ns.name.clone();
    let counted = std::thread::spawn(move || {
        halc_ecat_rig::enter_namespace(&ns);
        let period = Duration::from_millis(1);
        let bus = halc_ethercat::BusConfig::load(&bus_config()).expect("bus config");
        let ring = halc_ethercat::bring_up(&bus, period).expect("ring up");
        let mut drive =
            halc_ethercat::EthercatDrive::new(ring, &bus, period).expect("first exchange");
        let time = CycleTime {
            now_ns: 0,
            period_ns: 1_000_000,
        };
        let (mut q, mut qd) = ([0.0; 2], [0.0; 2]);
        let mut cycle = |drive: &mut halc_ethercat::EthercatDrive, tau: [f64; 2]| {
            drive.write(&time, &tau).expect("exchange");
            drive.read(&time, &mut q, &mut qd).expect("state");
            std::thread::sleep(period);
        };
        // Warm-up: every path once (lazy statics, the timers' reactor).
        for _ in 0..50 {
            cycle(&mut drive, [0.0, 0.0]);
        }
        drive.enable().expect("enable");
        for _ in 0..50 {
            cycle(&mut drive, [0.1, -0.1]);
        }
        drive.disable().expect("disable");
        let (allocs, frees, ()) = crate::alloc_support::count(|| {
            for _ in 0..200 {
                cycle(&mut drive, [0.0, 0.0]);
            }
            drive.enable().expect("enable");
            for _ in 0..500 {
                cycle(&mut drive, [0.2, -0.2]);
            }
            drive.disable().expect("disable");
            for _ in 0..100 {
                cycle(&mut drive, [0.0, 0.0]);
            }
        });
        let counters = drive.counters();
        (allocs, frees, counters)
    });
    let (allocs, frees, counters) = counted.join().expect("the counting thread");
    assert!(counters.link.received > 800, "{counters:?}");
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations and frees in 800 periods, an enable and two disables"
    );
}
