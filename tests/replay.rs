//! `halc replay` and `halc report` on a fresh two-process log: the replay is bit-identical, a
//! one-ULP change is found and named, and the report equals the live run's summary.

use std::path::Path;
use std::time::Duration;

use crate::support::*;
use halc::record::{
    ControllerCycleRecord, LogLayout, LogReader, RecordWriter, RecorderOptions, RunMetadata,
};

/// A fresh `launch --fast` log of `duration_s` and the launch JSON.
fn fresh_log(dir: &Path, duration_s: f64) -> serde_json::Value {
    let robot = unique_robot("replay");
    let config = write_config(dir, "cfg", &robot, |c| c.run.duration_s = duration_s);
    let mut cmd = halc();
    cmd.args([
        "launch",
        "--fast",
        "--json",
        "--log-name",
        "fresh",
        "--config",
    ])
    .arg(&config)
    .arg("--out-dir")
    .arg(dir);
    let out = output_within(cmd, Duration::from_secs(240));
    assert_exit(&out, 0);
    json_stdout(&out)
}

/// Copies the controller log at `from` to `to` with `edit` applied to its records.
fn rewrite(from: &Path, to: &Path, edit: impl Fn(&mut [ControllerCycleRecord])) {
    let log = LogReader::open(from).unwrap();
    let mut records = log.controller_cycles().unwrap().to_vec();
    edit(&mut records);
    let meta = RunMetadata::new(
        log.config_toml().unwrap().to_owned(),
        LogLayout::new(2, 5).unwrap(),
    );
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(to, RecorderOptions::default(), meta).unwrap();
    for r in records {
        assert!(rec.push_waiting(r));
    }
    drop(rec);
    handle
        .finish(log.summary_json().map(str::to_owned))
        .unwrap();
}

#[test]
fn a_fresh_log_replays_identically_and_a_one_ulp_change_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let launched = fresh_log(dir.path(), 5.0);
    let log = dir.path().join("fresh-controller.mcap");

    let mut cmd = halc();
    cmd.arg("replay").arg(&log);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("5000 cycles identical"), "{stdout}");

    let changed = dir.path().join("changed-controller.mcap");
    rewrite(&log, &changed, |records| {
        let r = &mut records[1234];
        r.tau[0] = f64::from_bits(r.tau[0].to_bits() + 1);
    });
    let mut cmd = halc();
    cmd.arg("replay").arg(&changed);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("cycle 1234 differs"), "{stderr}");
    assert!(stderr.contains("tau[0]"), "names the field: {stderr}");
    assert!(
        stderr.contains("0 of the 3765 following cycles differ"),
        "{stderr}"
    );

    // The report of the log equals the live run's summary and timing.
    let mut cmd = halc();
    cmd.arg("report").arg("--json").arg(&log);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let reported = json_stdout(&out);
    for (key, value) in reported.as_object().unwrap() {
        assert_eq!(
            &launched[key], value,
            "report key `{key}` differs from launch --json"
        );
    }
    assert!(reported.get("timing").is_some() && reported.get("joints").is_some());
}

#[test]
fn replay_refuses_a_plant_log_and_a_what_if_writes_its_output() {
    let dir = tempfile::tempdir().unwrap();
    fresh_log(dir.path(), 2.0);
    let mut cmd = halc();
    cmd.arg("replay").arg(dir.path().join("fresh-plant.mcap"));
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 2);
    assert!(String::from_utf8_lossy(&out.stderr).contains("controller log"));

    let robot = unique_robot("whatif");
    let other = write_config(dir.path(), "pd", &robot, |c| {
        c.controller.kind = halc::control::ControllerKind::Pd;
    });
    let out_log = dir.path().join("whatif.mcap");
    let mut cmd = halc();
    cmd.arg("replay")
        .arg(dir.path().join("fresh-controller.mcap"))
        .arg("--config")
        .arg(&other)
        .arg("--out")
        .arg(&out_log);
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 0);
    assert!(String::from_utf8_lossy(&out.stderr).contains("not re-simulated"));
    let what_if = LogReader::open(&out_log).unwrap();
    let records = what_if.controller_cycles().unwrap();
    assert_eq!(records.len(), 2000);
    assert!(
        records.iter().all(|r| r.u_a[0] == 0.0 && r.u_l[0] == 0.0),
        "pd only"
    );
}

#[test]
fn a_plant_log_re_simulates_identically_and_a_changed_torque_is_found() {
    use halc::record::PlantCycleRecord;
    let dir = tempfile::tempdir().unwrap();
    fresh_log(dir.path(), 2.0);
    let plant_log = dir.path().join("fresh-plant.mcap");
    let mut cmd = halc();
    cmd.args(["replay", "--plant"]).arg(&plant_log);
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let n: u64 = stdout
        .strip_suffix(" plant states re-simulated identically\n")
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(n >= 2000, "one state per command: {n}");

    // The same log with one applied torque changed by 1 uNm (a one-ULP torque change can vanish
    // below the resolution of q after one 1 ms step).
    let log = LogReader::open(&plant_log).unwrap();
    let mut records = log.plant_cycles().unwrap().to_vec();
    records[700].tau_applied[1] += 1e-6;
    let changed = dir.path().join("changed-plant.mcap");
    let meta = RunMetadata::new(
        log.config_toml().unwrap().to_owned(),
        LogLayout::new(2, 0).unwrap(),
    );
    let (mut rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(&changed, RecorderOptions::default(), meta)
            .unwrap();
    for r in records {
        assert!(rec.push_waiting(r));
    }
    drop(rec);
    handle.finish(None).unwrap();
    let mut cmd = halc();
    cmd.args(["replay", "--plant"]).arg(&changed);
    let out = output_within(cmd, Duration::from_secs(60));
    assert_exit(&out, 1);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("plant state 701 differs"), "{stderr}");
}

#[test]
fn replay_of_a_log_without_a_complete_cycle_is_an_error_not_zero_cycles_identical() {
    use halc::record::PlantCycleRecord;
    let dir = tempfile::tempdir().unwrap();
    let config = halc::config::Config::paper_default()
        .to_toml_string()
        .unwrap();
    // A finished controller log and a finished plant log of runs that stopped before their
    // first cycle: channels, config and final metadata, no cycle.
    let controller = dir.path().join("none-controller.mcap");
    let meta = RunMetadata::new(config.clone(), LogLayout::new(2, 5).unwrap());
    let (rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&controller, RecorderOptions::default(), meta)
            .unwrap();
    drop(rec);
    handle.finish(None).unwrap();
    let plant = dir.path().join("none-plant.mcap");
    let meta = RunMetadata::new(config, LogLayout::new(2, 0).unwrap());
    let (rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(&plant, RecorderOptions::default(), meta).unwrap();
    drop(rec);
    handle.finish(None).unwrap();
    assert_eq!(LogReader::open(&controller).unwrap().cycle_count(), 0);

    // The same controller log cut after its first records (the footer and summary lost).
    let bytes = std::fs::read(&controller).unwrap();
    let cut = dir.path().join("cut-controller.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 4]).unwrap();

    for (args, log) in [
        (&["replay"][..], &controller),
        (&["replay"][..], &cut),
        (&["replay", "--json"][..], &controller),
        (&["replay", "--plant"][..], &plant),
    ] {
        let mut cmd = halc();
        cmd.args(args).arg(log);
        let out = output_within(cmd, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_exit(&out, 2);
        assert!(
            out.stdout.is_empty(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(
            stderr.contains(&*log.to_string_lossy()) && stderr.contains("nothing to replay"),
            "{args:?}: {stderr}"
        );
    }
}
