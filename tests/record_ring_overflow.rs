//! A producer faster than the writer: records are dropped and counted, `push` never blocks,
//! and the accounting (written + dropped = pushed) holds end to end, including in the log.

use std::time::{Duration, Instant};

use crate::record_support::*;
use crate::support;
use halc::record::{
    ControllerCycleRecord, EventCode, EventRecord, LogReader, RecordWriter, RecorderOptions,
    Severity,
};

#[test]
fn a_ring_filled_faster_than_the_writer_drains_counts_drops_and_never_blocks() {
    // The 5 ms bound on one push is a bound on this thread's scheduling latency too.
    let _timing = support::timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("overflow.mcap");
    let opts = RecorderOptions {
        ring_capacity: 16,
        // The writer needs >= 2 ms per record; the producer pushes every ~20 us.
        test_write_delay: Some(Duration::from_millis(2)),
        ..Default::default()
    };
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, opts, meta(2, 5)).unwrap();
    let counter = handle.drop_counter();
    let mut rng = rng(17);
    let n = 5000u64;
    let records: Vec<_> = (0..n)
        .map(|k| controller_record(&mut rng, k, 2, 5, 1_000_000_000))
        .collect();

    let mut accepted = 0u64;
    let mut refused = 0u64;
    let mut max_push = Duration::ZERO;
    let start = Instant::now();
    for r in &records {
        let t = Instant::now();
        let ok = rec.push(*r);
        max_push = max_push.max(t.elapsed());
        if ok {
            accepted += 1;
        } else {
            refused += 1;
        }
        // ~50 kHz producer: spin, do not sleep, like a busy RT loop.
        while t.elapsed() < Duration::from_micros(20) {
            std::hint::spin_loop();
        }
    }
    let ev = EventRecord::new(1, n, EventCode::Other, Severity::Info, "end");
    let event_ok = rec.push_event(ev);
    let producer_time = start.elapsed();
    println!(
        "pushed {n} in {producer_time:?}: {accepted} accepted, {refused} dropped, max push {max_push:?}"
    );

    assert!(refused > n / 2, "the writer should have fallen far behind");
    assert_eq!(rec.dropped().cycles, refused);
    assert_eq!(counter.get().cycles, refused);
    // Loose bound: a push is a few atomic operations; 5 ms would mean it blocked.
    assert!(max_push < Duration::from_millis(5), "max push {max_push:?}");
    // The producer was never slowed to the writer's pace (5000 * 2 ms = 10 s).
    assert!(producer_time < Duration::from_secs(5), "{producer_time:?}");

    let stats = handle.finish(None).unwrap();
    assert_eq!(stats.cycles_written, accepted);
    assert_eq!(stats.cycles_written + stats.dropped.cycles, n);
    assert_eq!(stats.events_written, u64::from(event_ok));
    assert_eq!(stats.dropped.events, u64::from(!event_ok));

    let log = LogReader::open(&path).unwrap();
    assert_eq!(
        log.drops().unwrap(),
        stats.dropped,
        "drop counts written to the log"
    );
    let cycles = log.controller_cycles().unwrap();
    assert_eq!(cycles.len() as u64, accepted);
    assert!(!log.report().gaps.is_empty(), "drops show as gaps");
    let missing: u64 = log.report().gaps.iter().map(|(a, b)| b - a + 1).sum();
    let last = cycles.last().unwrap().cycle;
    assert_eq!(missing + cycles.len() as u64, last - cycles[0].cycle + 1);
    for c in cycles {
        assert_eq!(
            halc::record::first_difference(&records[c.cycle as usize], &c),
            None
        );
    }
}
