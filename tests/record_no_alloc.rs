//! `Recorder::push` and `push_event` (accepted or dropped) do not allocate: a counting global
//! allocator counts the allocations made by the pushing thread only (the writer thread, which
//! allocates freely, runs concurrently).

mod record_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use halc::record::{
    event_code, severity, ControllerCycleRecord, EventRecord, RecordWriter, RecorderOptions,
};
use record_support::*;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    // Per thread, so tests running in parallel do not count each other's allocations.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note() {
    // `try_with`: the slots may already be gone while the thread exits.
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
    }
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator; the counting has no effect on the memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    COUNTING.with(|c| c.set(true));
    for (k, r) in records.iter().enumerate() {
        accepted += u64::from(rec.push(*r));
        if k % 100 == 0 {
            let ev = EventRecord::new(
                r.wake_ns,
                k as u64,
                event_code::OTHER,
                severity::INFO,
                "tick",
            );
            rec.push_event(ev);
        }
        let _ = rec.dropped();
    }
    COUNTING.with(|c| c.set(false));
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
    COUNTING.with(|c| c.set(true));
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    drop(v);
    let after = allocations();
    COUNTING.with(|c| c.set(false));
    assert!(after >= before + 2);
}
