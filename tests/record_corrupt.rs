//! Damaged input to the reader: empty, non-MCAP, foreign, truncated and corrupted files give a
//! clear typed error or a warning with what could be read, never a panic; a bounded fuzz loop
//! of random truncations and byte flips on a real log checks that, and that every cycle it does
//! return is bit-identical to what was written (chunks are CRC-checked).

use std::collections::BTreeMap;
use std::path::Path;

use crate::record_support::*;
use halc::record::{
    first_difference, ControllerCycleRecord, LogReader, RecordReadError, RecordWriter,
    RecorderOptions,
};
use rand::Rng;

/// A finished controller log of `n` cycles in many small chunks, and the records written.
fn small_chunk_log(dir: &Path, n: u64) -> (Vec<u8>, Vec<ControllerCycleRecord>) {
    let path = dir.join("base.mcap");
    let opts = RecorderOptions {
        ring_capacity: n as usize + 16,
        chunk_bytes: 4_000,
        ..Default::default()
    };
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, opts, meta(2, 5)).unwrap();
    let mut rng = rng(23);
    let written: Vec<_> = (0..n)
        .map(|k| controller_record(&mut rng, k, 2, 5, 1_000_000_000))
        .collect();
    for r in &written {
        assert!(rec.push(*r));
    }
    handle.finish(Some("{}".into())).unwrap();
    (std::fs::read(&path).unwrap(), written)
}

/// Every cycle the reader returns must be the one written under that number.
fn assert_cycles_genuine(log: &LogReader, written: &[ControllerCycleRecord]) {
    for c in log.controller_cycles().unwrap() {
        let original = written
            .get(c.cycle as usize)
            .unwrap_or_else(|| panic!("invented cycle {}", c.cycle));
        assert_eq!(first_difference(original, &c), None, "cycle {}", c.cycle);
    }
}

#[test]
fn an_empty_file_is_a_clear_error() {
    let err = LogReader::from_bytes("empty.mcap", &[]).unwrap_err();
    assert!(matches!(err, RecordReadError::Empty { .. }));
    assert!(err.to_string().contains("empty"));
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let err = LogReader::open("/nonexistent/dir/log.mcap").unwrap_err();
    assert!(matches!(err, RecordReadError::Open { .. }), "{err}");
}

#[test]
fn a_file_that_is_not_mcap_is_a_clear_error() {
    let err = LogReader::from_bytes("notes.txt", b"hello, this is a text file\n").unwrap_err();
    assert!(matches!(err, RecordReadError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("not an MCAP file"));
}

#[test]
fn a_foreign_mcap_file_is_a_clear_error_naming_its_topics() {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut buf).unwrap();
        let schema = w.add_schema("Point", "jsonschema", b"{}").unwrap();
        let ch = w
            .add_channel(schema, "/camera/points", "json", &BTreeMap::new())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, b"{\"x\":1}").unwrap();
        w.finish().unwrap();
    }
    let err = LogReader::from_bytes("other.mcap", buf.get_ref()).unwrap_err();
    match &err {
        RecordReadError::Foreign { reason, .. } => assert!(reason.contains("/camera/points")),
        other => panic!("expected Foreign, got {other}"),
    }
}

#[test]
fn a_halc_topic_with_another_schema_is_foreign() {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut buf).unwrap();
        let schema = w
            .add_schema(
                "sensor_msgs/msg/JointState",
                "ros2msg",
                b"float64[] position\n",
            )
            .unwrap();
        w.add_channel(schema, "/controller/joint_state", "cdr", &BTreeMap::new())
            .unwrap();
        w.finish().unwrap();
    }
    let err = LogReader::from_bytes("ros.mcap", buf.get_ref()).unwrap_err();
    match &err {
        RecordReadError::Foreign { reason, .. } => {
            assert!(reason.contains("sensor_msgs/msg/JointState"), "{reason}")
        }
        other => panic!("expected Foreign, got {other}"),
    }
}

#[test]
fn truncated_logs_yield_the_cycles_before_the_cut_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, written) = small_chunk_log(dir.path(), 2000);
    for fraction in [0.9, 0.5, 0.2] {
        let cut = (bytes.len() as f64 * fraction) as usize;
        let log = LogReader::from_bytes("cut.mcap", &bytes[..cut]).unwrap();
        let report = log.report();
        assert!(!report.complete);
        assert!(
            report.warnings.iter().any(|w| w.contains("no footer")),
            "{:?}",
            report.warnings
        );
        let cycles = log.controller_cycles().unwrap();
        assert!(!cycles.is_empty(), "cut at {fraction}");
        assert!(report.gaps.is_empty(), "a cut loses only the end");
        assert_eq!(cycles[0].cycle, 0);
        assert!(cycles.len() < written.len());
        assert_cycles_genuine(&log, &written);
        assert!(log.config_toml().is_some());
    }
    // Cut inside the first records: nothing usable, a typed error.
    for cut in [8, 12, 30] {
        let err = LogReader::from_bytes("cut.mcap", &bytes[..cut]).unwrap_err();
        assert!(
            matches!(err, RecordReadError::Unreadable { .. }),
            "{cut}: {err}"
        );
    }
    // Just the magic missing its first byte.
    let err = LogReader::from_bytes("cut.mcap", &bytes[1..]).unwrap_err();
    assert!(matches!(err, RecordReadError::NotMcap { .. }));
}

#[test]
fn a_flipped_byte_in_a_chunk_skips_only_that_chunk_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, written) = small_chunk_log(dir.path(), 2000);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks: Vec<_> = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    assert!(chunks.len() > 10, "{} chunks", chunks.len());
    let victim = &chunks[chunks.len() / 2];
    let at = (victim.chunk_start_offset + victim.chunk_length / 2) as usize;

    let mut bad = bytes.clone();
    bad[at] ^= 0x5a;
    // Finished file (summary fast path) and the same damage in a crashed file (linear path).
    let crashed_len = bytes.len() - 200;
    for (name, data) in [("finished", &bad[..]), ("crashed", &bad[..crashed_len])] {
        let log = LogReader::from_bytes(name, data).unwrap();
        let report = log.report();
        assert_eq!(report.chunks_skipped, 1, "{name}: {:?}", report.warnings);
        assert!(
            report.warnings.iter().any(|w| w.contains("damaged chunk")),
            "{name}: {:?}",
            report.warnings
        );
        assert!(
            !report.gaps.is_empty(),
            "{name}: the lost chunk shows as a gap"
        );
        let lost: u64 = report.gaps.iter().map(|(a, b)| b - a + 1).sum();
        assert!(
            lost < 200,
            "{name}: only one small chunk lost, not {lost} cycles"
        );
        assert_cycles_genuine(&log, &written);
    }
    // In the finished file the whole-file CRC notices too.
    let log = LogReader::from_bytes("finished", &bad).unwrap();
    assert!(log.report().complete);
    assert!(log
        .report()
        .warnings
        .iter()
        .any(|w| w.contains("data section CRC")));
}

#[test]
fn a_damaged_summary_falls_back_to_the_linear_read() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, written) = small_chunk_log(dir.path(), 1000);
    let summary_start = mcap::read::footer(&bytes).unwrap().summary_start as usize;
    let mut bad = bytes.clone();
    bad[summary_start + 40] ^= 0xff;
    let log = LogReader::from_bytes("bad-summary.mcap", &bad).unwrap();
    assert!(!log.report().complete);
    assert!(log
        .report()
        .warnings
        .iter()
        .any(|w| w.contains("summary CRC mismatch")));
    assert_eq!(log.controller_cycles().unwrap().len(), written.len());
    assert_cycles_genuine(&log, &written);
}

#[test]
fn random_truncations_and_byte_flips_never_panic_nor_invent_cycles() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, written) = small_chunk_log(dir.path(), 300);
    let mut rng = rng(0xfa11);
    let mut outcomes: BTreeMap<&'static str, u32> = BTreeMap::new();
    // 300 in the suite; `HALC_FUZZ_CASES=N` for a longer manual run (docs/fault-model.md).
    let cases: u32 = std::env::var("HALC_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    for i in 0..cases {
        let mut data = bytes.clone();
        if rng.gen_bool(0.5) {
            let cut = rng.gen_range(0..=data.len());
            data.truncate(cut);
        }
        let flips = if rng.gen_bool(0.2) {
            0
        } else {
            rng.gen_range(1..=8)
        };
        for _ in 0..flips {
            if data.is_empty() {
                break;
            }
            let at = rng.gen_range(0..data.len());
            data[at] ^= 1 << rng.gen_range(0..8);
        }
        let result = std::panic::catch_unwind(|| LogReader::from_bytes("fuzz.mcap", &data));
        let result = result.unwrap_or_else(|_| {
            let p = dir.path().join(format!("crash-{i}.mcap"));
            std::fs::write(&p, &data).unwrap();
            panic!("reader panicked on iteration {i}; input kept at {p:?}")
        });
        let kind = match &result {
            Ok(log) => {
                assert_cycles_genuine(log, &written);
                if log.report().warnings.is_empty() {
                    "clean"
                } else {
                    "warnings"
                }
            }
            Err(RecordReadError::Empty { .. }) => "empty",
            Err(RecordReadError::NotMcap { .. }) => "not-mcap",
            Err(RecordReadError::Foreign { .. }) => "foreign",
            Err(RecordReadError::Unreadable { .. }) => "unreadable",
            Err(e) => panic!("unexpected error kind: {e}"),
        };
        *outcomes.entry(kind).or_default() += 1;
    }
    println!("fuzz outcomes: {outcomes:?}");
    assert!(
        outcomes.get("warnings").copied().unwrap_or(0) > cases / 2,
        "{outcomes:?}"
    );
}
