//! `Recorder::push` and `push_event` (accepted or dropped) do not allocate: the harness's
//! counting allocator (`alloc_support`) counts the allocations and frees made by the pushing
//! thread only (the writer thread, which allocates freely, runs concurrently).

use std::time::Duration;

use crate::record_support::*;
use halc::record::{
    ControllerCycleRecord, EventCode, EventRecord, RecordWriter, RecorderOptions, Severity,
};

use crate::alloc_support;

/// The allocations and frees this thread counted so far (a `realloc` is one of each).
fn allocations() -> u64 {
    let (allocs, frees) = alloc_support::counts();
    allocs + frees
}

#[test]
fn pushing_records_and_events_does_not_allocate_even_when_the_ring_is_full() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecorderOptions {
        ring_capacity: 64,
        test_write_delay: Some(Duration::from_micros(500)),
        ..Default::default()
    };
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(dir.path().join("a.mcap"), opts, meta(2, 5))
            .unwrap();
    let mut rng = rng(3);
    let records: Vec<_> = (0..3000)
        .map(|k| controller_record(&mut rng, k, 2, 5, 0))
        .collect();

    let mut accepted = 0u64;
    let before = allocations();
    alloc_support::arm(true);
    for (k, r) in records.iter().enumerate() {
        accepted += u64::from(rec.push(*r));
        if k % 100 == 0 {
            let ev = EventRecord::new(
                r.wake_ns,
                k as u64,
                EventCode::Other,
                Severity::Info,
                "tick",
            );
            rec.push_event(ev);
        }
        let _ = rec.dropped();
    }
    alloc_support::arm(false);
    let allocations = allocations() - before;

    let dropped = rec.dropped().cycles;
    let stats = handle.finish(None).unwrap();
    assert!(dropped > 0, "the full-ring path was exercised");
    assert!(accepted > 0, "the accepted path was exercised");
    assert_eq!(stats.cycles_written, accepted);
    assert_eq!(allocations, 0, "push allocated {allocations} times");
}

#[test]
fn the_counting_allocator_does_see_allocations_on_this_thread() {
    alloc_support::arm(true);
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    drop(v);
    let after = allocations();
    alloc_support::arm(false);
    assert!(after >= before + 2);
}
