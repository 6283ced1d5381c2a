//! Round trips through the real writer thread and the reader: every field bit-identical,
//! one message per cycle per channel, gap-free sequences, counts matching `RecordStats`, and
//! files the mcap crate's own readers accept.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::record_support::*;
use halc::record::{
    cycle_flags, first_difference, topics, Channel as _, ControllerCycleRecord, CycleRecord,
    EventCode, EventRecord, LogReader, PlantCycleRecord, RecordWriteError, RecordWriter,
    RecorderOptions, Rotation, Severity, CONFIG_ATTACHMENT_NAME,
};

const SUMMARY_JSON: &str = r#"{"periods":[{"rms_error":[0.1,0.2]}]}"#;

fn write_controller_log(
    path: &std::path::Path,
    n: u64,
    dof: usize,
    n_params: usize,
) -> (
    Vec<ControllerCycleRecord>,
    Vec<EventRecord>,
    halc::record::RecordStats,
) {
    let (mut rec, handle) = RecordWriter::spawn::<ControllerCycleRecord>(
        path,
        options(n as usize + 64),
        meta(dof, n_params),
    )
    .unwrap();
    let mut rng = rng(42);
    let t0 = 5_000_000_000;
    let mut written = Vec::new();
    let mut events = Vec::new();
    for k in 0..n {
        let r = controller_record(&mut rng, k, dof, n_params, t0);
        assert!(rec.push(r), "ring sized for the whole run must not drop");
        written.push(r);
        if k % 500 == 0 {
            let ev = EventRecord::new(
                r.wake_ns,
                k,
                EventCode::TorqueClamped,
                Severity::Warning,
                &format!("clamped joint {} at cycle {k}", k % 2),
            );
            assert!(rec.push_event(ev));
            events.push(ev);
        }
    }
    assert_eq!(rec.dropped().total(), 0);
    let stats = handle.finish(Some(SUMMARY_JSON.to_string())).unwrap();
    (written, events, stats)
}

#[test]
fn controller_records_round_trip_bit_for_bit_through_the_writer_thread() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("controller.mcap");
    let n = 3000;
    let (written, events, stats) = write_controller_log(&path, n, 2, 5);

    assert_eq!(stats.cycles_written, n);
    assert_eq!(stats.events_written, events.len() as u64);
    // Stale cycles (the helper makes some) have no command and no controller state.
    let stale = written
        .iter()
        .filter(|r| r.flags & cycle_flags::STALE != 0)
        .count() as u64;
    assert!(stale > 0);
    for channel in ControllerCycleRecord::CHANNELS {
        let topic = channel.spec().topic;
        let expected = written.iter().filter(|r| r.writes(*channel)).count() as u64;
        assert_eq!(stats.messages[topic], expected, "{topic}");
    }
    assert_eq!(stats.messages[topics::CONTROLLER_TORQUE_COMMAND], n - stale);
    assert_eq!(stats.messages[topics::CONTROLLER_STATE], n - stale);
    assert_eq!(stats.messages[topics::CONTROLLER_JOINT_STATE], n);
    assert_eq!(
        stats.messages[topics::CONTROLLER_EVENTS],
        events.len() as u64
    );
    assert_eq!(stats.dropped.total(), 0);
    assert_eq!(stats.rejected_cycles, 0);
    assert_eq!(stats.files, vec![path.clone()]);
    assert_eq!(stats.bytes, std::fs::metadata(&path).unwrap().len());

    let log = LogReader::open(&path).unwrap();
    let report = log.report();
    assert!(report.complete);
    assert!(report.warnings.is_empty(), "{:?}", report.warnings);
    assert!(report.gaps.is_empty());
    let cycle_messages: u64 = ControllerCycleRecord::CHANNELS
        .iter()
        .map(|c| written.iter().filter(|r| r.writes(*c)).count() as u64)
        .sum();
    assert_eq!(report.messages_read, cycle_messages + events.len() as u64);
    let cycles = log.controller_cycles().unwrap();
    assert_eq!(cycles.len(), written.len());
    for (k, (a, b)) in written.iter().zip(cycles).enumerate() {
        assert_eq!(b.cycle, k as u64);
        assert_eq!(first_difference(a, &b), None, "cycle {k}");
    }
    assert_eq!(log.events(), &events[..]);
    assert!(log.plant_cycles().is_err());

    let run = log.run_info().unwrap();
    assert_eq!(log.config_toml(), Some(CONFIG_TOML));
    assert_eq!(run.git_revision.as_deref(), Some("abc1234"));
    assert_eq!(run.crate_version, env!("CARGO_PKG_VERSION"));
    assert_eq!(
        run.rt_obtained_json,
        r#"{"policy":"SCHED_FIFO","priority":80}"#
    );
    assert_eq!(run.entries["extra.run_id"], "test");
    assert_eq!(run.entries["dof"], "2");
    assert_eq!(log.summary_json(), Some(SUMMARY_JSON));
    assert_eq!(log.drops().unwrap().total(), 0);
    assert!(log.final_info().unwrap().last_segment);
    assert_eq!(log.final_info().unwrap().cycles_written, n);
}

#[test]
fn the_file_opens_with_the_mcap_crates_summary_reader_and_message_stream() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("controller.mcap");
    let n = 1500;
    let (written, events, _) = write_controller_log(&path, n, 3, 7);
    let bytes = std::fs::read(&path).unwrap();

    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let stats = summary.stats.as_ref().unwrap();
    let mut per_topic = BTreeMap::new();
    for (id, count) in &stats.channel_message_counts {
        per_topic.insert(summary.channels[id].topic.clone(), *count);
    }
    for channel in ControllerCycleRecord::CHANNELS {
        let expected = written.iter().filter(|r| r.writes(*channel)).count() as u64;
        assert_eq!(per_topic[channel.spec().topic], expected);
    }
    assert_eq!(per_topic[topics::CONTROLLER_LOOP_TIMING], n);
    assert_eq!(per_topic[topics::CONTROLLER_EVENTS], events.len() as u64);
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(ch.message_encoding, "cdr");
        assert!(schema.name.starts_with("halc_msgs/msg/"));
    }
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| c.compression == "zstd"));

    // Attachment with the config.
    let att = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == CONFIG_ATTACHMENT_NAME)
        .expect("config attachment");
    let att = mcap::read::attachment(&bytes, att).unwrap();
    assert_eq!(&att.data[..], CONFIG_TOML.as_bytes());

    // Every message through the crate's own stream: one per cycle per channel, gap-free.
    let mut next_seq: BTreeMap<String, u32> = BTreeMap::new();
    let mut last_time: BTreeMap<String, u64> = BTreeMap::new();
    let mut count = 0u64;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        count += 1;
        let topic = msg.channel.topic.clone();
        if topic == topics::CONTROLLER_EVENTS {
            continue;
        }
        let expected = next_seq.entry(topic.clone()).or_insert(0);
        if topic == topics::CONTROLLER_TORQUE_COMMAND || topic == topics::CONTROLLER_STATE {
            // Stale cycles have no message here: the sequence (the cycle) only grows.
            assert!(msg.sequence >= *expected, "{topic}");
            *expected = msg.sequence + 1;
        } else {
            assert_eq!(msg.sequence, *expected, "{topic}");
            *expected += 1;
        }
        let t = last_time.entry(topic.clone()).or_insert(0);
        assert!(msg.log_time >= *t, "{topic} log_time went backwards");
        *t = msg.log_time;
        assert_eq!(&msg.data[..4], &[0, 1, 0, 0], "CDR little-endian header");
    }
    let cycle_messages: u64 = ControllerCycleRecord::CHANNELS
        .iter()
        .map(|c| written.iter().filter(|r| r.writes(*c)).count() as u64)
        .sum();
    assert_eq!(count, cycle_messages + events.len() as u64);
    for topic in [
        topics::CONTROLLER_JOINT_STATE,
        topics::CONTROLLER_LOOP_TIMING,
    ] {
        assert_eq!(u64::from(next_seq[topic]), n, "{topic}");
    }
}

#[test]
fn plant_records_round_trip_bit_for_bit_with_the_largest_dof() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plant.mcap");
    let dof = halc::record::MAX_DOF;
    let (mut rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(&path, options(4096), meta(dof, 5)).unwrap();
    let mut rng = rng(7);
    let written: Vec<_> = (0..2000)
        .map(|k| plant_record(&mut rng, k, dof, 1_000_000))
        .collect();
    for r in &written {
        assert!(rec.push(*r));
    }
    let trip = EventRecord::new(
        9,
        1999,
        EventCode::WatchdogTrip,
        Severity::Fault,
        "watchdog",
    );
    assert!(rec.push_event(trip));
    let stats = handle.finish(None).unwrap();
    assert_eq!(stats.messages[topics::PLANT_STATE], 2000);
    assert_eq!(stats.messages[topics::PLANT_TIMING], 2000);

    let log = LogReader::open(&path).unwrap();
    assert_eq!(log.role(), halc::record::Role::Plant);
    assert_eq!(log.layout().dof, dof);
    assert_eq!(log.layout().n_params, 0, "plant logs carry no parameters");
    let cycles = log.plant_cycles().unwrap();
    assert_eq!(cycles.len(), 2000);
    for (a, b) in written.iter().zip(cycles) {
        assert_eq!(first_difference(a, &b), None, "seq {}", a.seq);
    }
    assert_eq!(log.events(), &[trip]);
    assert_eq!(log.summary_json(), None);
    assert!(
        log.report().warnings.is_empty(),
        "{:?}",
        log.report().warnings
    );
}

#[test]
fn rotation_by_size_splits_the_run_into_self_contained_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.mcap");
    let opts = RecorderOptions {
        ring_capacity: 8192,
        chunk_bytes: 8_000,
        rotate: Some(Rotation::AtBytes(20_000)),
        ..Default::default()
    };
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, opts, meta(2, 5)).unwrap();
    let mut rng = rng(3);
    let n = 3000;
    for k in 0..n {
        assert!(rec.push(controller_record(&mut rng, k, 2, 5, 0)));
    }
    let stats = handle.finish(Some(SUMMARY_JSON.into())).unwrap();
    assert!(stats.files.len() > 2, "{:?}", stats.files);
    assert_eq!(stats.files[1], dir.path().join("long-0001.mcap"));
    assert_eq!(stats.cycles_written, n);

    let mut all = Vec::new();
    let mut total_bytes = 0;
    for (i, file) in stats.files.iter().enumerate() {
        let log = LogReader::open(file).unwrap();
        assert!(log.report().complete, "{file:?}");
        assert!(
            log.report().warnings.is_empty(),
            "{:?}",
            log.report().warnings
        );
        assert_eq!(
            log.config_toml(),
            Some(CONFIG_TOML),
            "every file has the config"
        );
        assert_eq!(log.run_info().unwrap().segment, i as u32);
        let fin = log.final_info().unwrap();
        let last = i + 1 == stats.files.len();
        assert_eq!(fin.last_segment, last);
        if last {
            assert_eq!(log.summary_json(), Some(SUMMARY_JSON));
        } else {
            let next = stats.files[i + 1].file_name().unwrap().to_str().unwrap();
            assert_eq!(fin.next_file.as_deref(), Some(next));
        }
        all.extend(log.controller_cycles().unwrap().iter().map(|c| c.cycle));
        total_bytes += std::fs::metadata(file).unwrap().len();
    }
    assert_eq!(all, (0..n).collect::<Vec<_>>());
    assert_eq!(stats.bytes, total_bytes);
}

#[test]
fn records_of_another_layout_are_rejected_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.mcap");
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, options(64), meta(2, 5)).unwrap();
    let mut rng = rng(1);
    assert!(rec.push(controller_record(&mut rng, 0, 2, 5, 0)));
    assert!(rec.push(controller_record(&mut rng, 1, 3, 5, 0)));
    assert!(rec.push(controller_record(&mut rng, 2, 2, 5, 0)));
    let stats = handle.finish(None).unwrap();
    assert_eq!(stats.cycles_written, 2);
    assert_eq!(stats.rejected_cycles, 1);
    let log = LogReader::open(&path).unwrap();
    assert_eq!(log.final_info().unwrap().rejected_cycles, 1);
    assert_eq!(log.report().gaps, vec![(1, 1)]);
}

#[test]
fn an_invalid_layout_or_an_uncreatable_path_is_a_typed_error() {
    let bad = RecordWriter::spawn::<ControllerCycleRecord>(
        "/tmp/never.mcap",
        options(8),
        RunMetadata::new(
            String::new(),
            halc::record::LogLayout {
                dof: 9,
                n_params: 0,
            },
        ),
    );
    assert!(matches!(
        bad,
        Err(RecordWriteError::InvalidLayout { dof: 9, .. })
    ));
    let missing_dir = RecordWriter::spawn::<ControllerCycleRecord>(
        "/nonexistent-dir/x.mcap",
        options(8),
        meta(2, 5),
    );
    assert!(matches!(
        missing_dir,
        Err(RecordWriteError::File(
            halc::record::LogFileError::Create { .. }
        ))
    ));
}

use halc::record::RunMetadata;

/// Throughput of encoding + writing, and the file size per cycle (printed for the report).
#[test]
fn the_writer_keeps_up_with_far_more_than_1_khz() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fast.mcap");
    let n = 20_000u64;
    let mut rng = rng(11);
    // Realistic values: smooth signals compress like real runs, unlike random bits.
    let records: Vec<_> = (0..n)
        .map(|k| {
            let mut r = controller_record(&mut rng, k, 2, 5, 1_000_000_000);
            let t = k as f64 * 1e-3;
            for j in 0..2 {
                let w = 1.0 + j as f64;
                r.q[j] = (w * t).sin();
                r.qd[j] = w * (w * t).cos();
                r.q_d[j] = (w * t).sin() + 1e-3 * (7.0 * t).sin();
                r.qd_d[j] = w * (w * t).cos();
                r.qdd_d[j] = -w * w * (w * t).sin();
                r.error[j] = r.q_d[j] - r.q[j];
                r.s[j] = 0.5 * r.error[j];
                r.u_a[j] = 3.0 * (w * t).cos();
                r.u_l[j] = 0.2 * (w * t).sin();
                r.u_pd[j] = 10.0 * r.error[j];
                r.tau[j] = r.u_a[j] + r.u_l[j] + r.u_pd[j];
            }
            for p in 0..5 {
                r.theta_hat[p] = 1.0 + 1e-4 * k as f64 * p as f64;
            }
            r.flags = 0;
            r
        })
        .collect();
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, options(n as usize), meta(2, 5))
            .unwrap();
    let start = Instant::now();
    for r in &records {
        assert!(rec.push(*r));
    }
    let stats = handle.finish(None).unwrap();
    let secs = start.elapsed().as_secs_f64();
    let rate = n as f64 / secs;
    let per_cycle = stats.bytes as f64 / n as f64;
    println!(
        "writer throughput: {rate:.0} cycles/s ({n} cycles in {secs:.3} s), {per_cycle:.1} bytes/cycle on disk"
    );
    assert!(rate > 2_000.0, "writer too slow: {rate:.0} cycles/s");
}
