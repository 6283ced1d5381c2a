//! Both processes record every cycle to MCAP: one message per cycle per channel (a stale
//! controller cycle has no command and no controller state; the final torque-off is one more
//! command), gap-free sequence numbers, counts that match the summary, and a readable log
//! after SIGKILL.

use std::collections::BTreeMap;
use std::process::Stdio;
use std::time::Duration;

use crate::support::*;
use halc::record::{topics, LogReader};

/// Message counts per topic, from the file's MCAP summary section (the crate's summary reader).
fn channel_counts(path: &std::path::Path) -> BTreeMap<String, u64> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .expect("summary readable")
        .expect("a finished file has a summary");
    let stats = summary.stats.expect("statistics record");
    summary
        .channels
        .iter()
        .map(|(id, ch)| {
            (
                ch.topic.clone(),
                stats.channel_message_counts.get(id).copied().unwrap_or(0),
            )
        })
        .collect()
}

#[test]
fn a_ten_second_run_records_one_message_per_cycle_per_channel_in_both_logs() {
    let dir = tempfile::tempdir().unwrap();
    let robot = unique_robot("rec");
    let config = write_config(dir.path(), "cfg", &robot, |c| c.run.duration_s = 10.0);
    let mut cmd = halc();
    cmd.args([
        "launch",
        "--fast",
        "--json",
        "--log-name",
        "rec",
        "--config",
    ])
    .arg(&config)
    .arg("--out-dir")
    .arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(240));
    assert_exit(&out, 0);
    let summary = json_stdout(&out);
    let cycles = summary["timing"]["cycles"].as_u64().unwrap();
    assert_eq!(cycles, 10_000);
    assert_eq!(summary["cycles"], 10_000);
    assert_eq!(summary["record_drops"], 0);

    let controller = dir.path().join("rec-controller.mcap");
    let counts = channel_counts(&controller);
    for topic in [
        topics::CONTROLLER_JOINT_STATE,
        topics::CONTROLLER_STATE,
        topics::CONTROLLER_LOOP_TIMING,
    ] {
        assert_eq!(counts.get(topic), Some(&cycles), "{topic}: {counts:?}");
    }
    // Every command sent: one per cycle, then the final torque-off.
    assert_eq!(
        counts.get(topics::CONTROLLER_TORQUE_COMMAND),
        Some(&(cycles + 1)),
        "{counts:?}"
    );
    let log = LogReader::open(&controller).unwrap();
    assert!(log.report().complete);
    let records = log.controller_cycles().unwrap();
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r.cycle, i as u64, "controller cycles without gaps");
        assert_eq!(r.command_seq, i as u64 + 1, "command seq without gaps");
    }
    assert!(
        log.config_toml().unwrap().contains(&robot),
        "resolved config stored"
    );

    let plant = dir.path().join("rec-plant.mcap");
    let counts = channel_counts(&plant);
    let plant_log = LogReader::open(&plant).unwrap();
    let states = plant_log.plant_cycles().unwrap();
    // One record per period the plant advanced: one per command, the final torque-off included.
    let commands = cycles + 1;
    for topic in [topics::PLANT_STATE, topics::PLANT_TIMING] {
        assert!(
            counts.get(topic).is_some_and(|&n| n >= commands),
            "{topic}: {counts:?}, {commands} commands"
        );
        assert_eq!(counts.get(topic).copied(), Some(states.len() as u64));
    }
    for w in states.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "plant seq without gaps");
    }
}

/// Starts plant-sim (real-time clock) and `halc run` for a long run; returns both children.
fn start_pair(dir: &std::path::Path, robot: &str) -> (std::process::Child, std::process::Child) {
    let config = write_config(dir, "cfg", robot, |c| {
        c.run.duration_s = 60.0;
        c.plant.clock = halc::config::PlantClock::Lockstep;
    });
    let plant = std::process::Command::new(plant_sim_path())
        .arg("--config")
        .arg(&config)
        .arg("--out-dir")
        .arg(dir)
        .args(["--log-name", "kill"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let controller = halc()
        .args(["run", "--log-name", "kill", "--config"])
        .arg(&config)
        .arg("--out-dir")
        .arg(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (plant, controller)
}

#[test]
fn after_sigkill_of_either_process_its_log_is_readable_up_to_the_last_chunk() {
    for victim in ["controller", "plant"] {
        let dir = tempfile::tempdir().unwrap();
        let robot = unique_robot("kill");
        let (mut plant, mut controller) = start_pair(dir.path(), &robot);
        std::thread::sleep(Duration::from_secs(3));
        let (killed, survivor) = if victim == "controller" {
            (&mut controller, &mut plant)
        } else {
            (&mut plant, &mut controller)
        };
        killed.kill().unwrap();
        killed.wait().unwrap();
        if victim == "controller" {
            // The plant's watchdog trips; stop it in order so its log is finalised.
            std::thread::sleep(Duration::from_millis(300));
            signal(survivor, libc::SIGTERM);
        }
        let status = wait_status(survivor, Duration::from_secs(20)).expect("survivor stops");
        if victim == "plant" {
            assert!(
                !status.success(),
                "the controller must fail when its plant dies"
            );
        }

        let controller_log = LogReader::open(dir.path().join("kill-controller.mcap")).unwrap();
        let plant_log = LogReader::open(dir.path().join("kill-plant.mcap")).unwrap();
        let commands = controller_log.controller_cycles().unwrap();
        let states = plant_log.plant_cycles().unwrap();
        assert!(!commands.is_empty() && !states.is_empty());
        // The survivor's log is complete; it tells how far the victim got.
        let (victim_log, victim_last, survivor_last) = if victim == "controller" {
            assert!(plant_log.report().complete);
            let last_command_seen = states.iter().map(|s| s.command_seq).max().unwrap();
            let last_recorded = commands.last().unwrap().command_seq;
            (&controller_log, last_recorded, last_command_seen)
        } else {
            assert!(controller_log.report().complete);
            let last_state_seen = commands.iter().map(|c| c.state_seq).max().unwrap();
            let last_recorded = states.last().unwrap().seq;
            (&plant_log, last_recorded, last_state_seen)
        };
        let lost = survivor_last.saturating_sub(victim_last);
        println!(
            "SIGKILL {victim}: log readable up to {victim_last}, peer saw {survivor_last}: {lost} \
             cycles lost; warnings {:?}",
            victim_log.report().warnings
        );
        assert!(
            survivor_last > 1_000,
            "the run was too short to be meaningful"
        );
        // Chunks close every 100 ms (100 cycles at 1 kHz); allow a second chunk of slack for
        // the writer thread's scheduling on a loaded machine.
        assert!(lost <= 250, "{victim}: {lost} cycles lost after SIGKILL");
    }
}

/// A stall of the plant gives the controller stale cycles (no fresh state, nothing computed or
/// sent). Their records keep `/controller/joint_state` (the state last received) and
/// `/controller/loop_timing` (flag `stale`), but write no `/controller/torque_command` (nothing
/// was sent) and no `/controller/state` (nothing was computed); the command topic ends with
/// the TORQUE_OFF that was sent. `halc replay` of the log stays bit-exact.
#[test]
fn stale_cycles_write_no_command_and_no_state_and_the_command_topic_ends_with_the_torque_off() {
    use crate::faults_support as fs;
    use halc::contract::CommandMode;
    use halc::record::{cycle_flags, EventCode};
    let dir = tempfile::tempdir().unwrap();
    let tag = "stale-rec";
    let mut config = fs::robust_config(&fs::unique_robot(tag));
    config.run.duration_s = 600.0;
    let cfg = fs::write(dir.path(), "cfg", &config);
    let mut plant = fs::spawn_plant(dir.path(), &cfg, tag, &[]);
    let mut run = fs::spawn_run(dir.path(), &cfg, tag, &[]);
    let path = fs::controller_log(dir.path(), tag);
    fs::wait_for_cycles(&path, 500, &mut run);
    plant.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(150));
    plant.signal(libc::SIGCONT);
    let before = fs::log_cycles(&path);
    fs::wait_for_cycles(&path, before + 300, &mut run);
    run.signal(libc::SIGINT);
    assert_eq!(run.wait(fs::SOON).code(), Some(0), "{}", run.output());
    plant.signal(libc::SIGINT);
    assert_eq!(plant.wait(fs::SOON).code(), Some(0), "{}", plant.output());

    let log = fs::complete_log(&path);
    let records = log.controller_cycles().unwrap();
    let n = records.len() as u64;
    let stale = records
        .iter()
        .filter(|r| r.flags & cycle_flags::STALE != 0)
        .count() as u64;
    assert!(stale >= 50, "the stall gave {stale} stale cycles");
    let counts = channel_counts(&path);
    assert_eq!(counts[topics::CONTROLLER_JOINT_STATE], n);
    assert_eq!(counts[topics::CONTROLLER_LOOP_TIMING], n);
    assert_eq!(
        counts[topics::CONTROLLER_STATE],
        n - stale,
        "no state on stale cycles"
    );
    assert_eq!(
        counts[topics::CONTROLLER_TORQUE_COMMAND],
        n - stale + 1,
        "one command per fresh cycle, then the torque-off"
    );
    // What was sent: command seqs 1, 2, ... without a hole, then the torque-off.
    let sent: Vec<u64> = records
        .iter()
        .filter(|r| r.flags & cycle_flags::STALE == 0)
        .map(|r| r.command_seq)
        .collect();
    assert!(sent.windows(2).all(|w| w[1] == w[0] + 1), "command seqs");
    let last = log.final_command().expect("the torque-off is recorded");
    assert_eq!(last.mode, CommandMode::TorqueOff.code() as u8);
    assert_eq!(last.command_seq, sent.last().unwrap() + 1);
    assert!(last.cycle > records.last().unwrap().cycle);
    assert!(last.tau[..2].iter().all(|t| *t == 0.0));
    let off = fs::find_event(&log, EventCode::Other, "torque-off sent");
    assert!(
        off.text()
            .contains(&format!("torque-off sent: command {} ", last.command_seq)),
        "{:?}",
        off.text()
    );
    // Stale records hold no invented command or controller state.
    for r in records.iter().filter(|r| r.flags & cycle_flags::STALE != 0) {
        assert_eq!(r.command_seq, 0);
        assert!(r
            .tau
            .iter()
            .chain(&r.q_d)
            .chain(&r.theta_hat)
            .all(|v| *v == 0.0));
    }
    let mut cmd = halc();
    cmd.arg("replay").arg(&path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
}

/// `halc launch --fast` of a short run into `out` (which does not exist yet) as `run1`, with
/// `edit` applied to the config; panics unless it succeeds.
fn launch_into(
    dir: &std::path::Path,
    out: &std::path::Path,
    edit: impl FnOnce(&mut halc::config::Config),
) {
    let robot = unique_robot("mode");
    let config = write_config(dir, "cfg", &robot, |c| {
        c.run.duration_s = 0.2;
        edit(c);
    });
    // Under umask 0: the modes must not depend on the caller's umask.
    let mut cmd = std::process::Command::new("sh");
    cmd.args(["-c", "umask 0; exec \"$0\" \"$@\""])
        .arg(halc_path())
        .env("RUST_LOG", "warn")
        .args(["launch", "--fast", "--log-name", "run1", "--config"])
        .arg(&config)
        .arg("--out-dir")
        .arg(out);
    let run = output_within(cmd, Duration::from_secs(120));
    assert_exit(&run, 0);
}

/// Mode bits and group of `path`.
fn mode_and_gid(path: &std::path::Path) -> (u32, u32) {
    use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
    let meta = std::fs::metadata(path).unwrap();
    (meta.permissions().mode() & 0o7777, meta.gid())
}

#[test]
fn a_launched_runs_logs_config_and_new_directories_are_private_to_its_user() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("new").join("runs");
    launch_into(dir.path(), &out, |_| {});
    for d in [dir.path().join("new"), out.clone()] {
        assert_eq!(
            mode_and_gid(&d).0,
            0o700,
            "{} (created by halc)",
            d.display()
        );
    }
    for f in ["run1.toml", "run1-controller.mcap", "run1-plant.mcap"] {
        assert_eq!(mode_and_gid(&out.join(f)).0, 0o600, "{f}");
    }
}

#[test]
fn with_a_record_group_the_files_are_group_readable_and_belong_to_that_group() {
    // Any group of this host that is not the user's own primary group.
    // SAFETY: getegid has no preconditions.
    let own = unsafe { libc::getegid() };
    let Some((group, gid)) = ["nogroup", "users", "daemon", "adm", "staff"]
        .into_iter()
        .filter_map(|g| halc::record::group_id(g).map(|id| (g, id)))
        .find(|&(_, id)| id != own)
    else {
        println!("skipped: no second group on this host");
        return;
    };
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("skipped: not root, and membership of {group} unknown");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("team");
    launch_into(dir.path(), &out, |c| {
        c.record.group = Some(group.to_owned())
    });
    assert_eq!(mode_and_gid(&out), (0o750, gid), "{}", out.display());
    for f in ["run1.toml", "run1-controller.mcap", "run1-plant.mcap"] {
        assert_eq!(mode_and_gid(&out.join(f)), (0o640, gid), "{f}");
    }
}
