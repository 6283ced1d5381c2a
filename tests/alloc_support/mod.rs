//! The counting global allocator of the no-allocation tests, the one `#[global_allocator]` of the
//! test harness (installed in `tests/tests.rs`).
//!
//! Counts, per thread, the allocations and frees a thread makes while it has counting armed, so
//! tests running in parallel threads never see each other's allocations. A `realloc` counts as
//! one allocation and one free. A thread can also tie its counting to a window that another
//! thread opens and closes ([`count_only_while`]): it then counts only while armed *and* the
//! window is open. A test that needs a thread's counts elsewhere has that thread report its own
//! [`counts`] (e.g. as its return value).
//!
//! The allocator itself never allocates: its thread-locals are const-initialised and read with
//! `try_with` (they may already be gone while a thread exits).
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};

/// Counts the armed thread's allocations, then defers to the system allocator.
pub struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static WINDOW: Cell<Option<&'static AtomicBool>> = const { Cell::new(None) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static FREES: Cell<u64> = const { Cell::new(0) };
}

fn counting() -> bool {
    ARMED.try_with(Cell::get).unwrap_or(false)
        && WINDOW
            .try_with(Cell::get)
            .ok()
            .flatten()
            .is_none_or(|open| open.load(Ordering::Relaxed))
}

fn bump(counter: &'static std::thread::LocalKey<Cell<u64>>) {
    if counting() {
        let _ = counter.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: forwards to the system allocator; the counting has no effect on the memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump(&ALLOCS);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        bump(&FREES);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump(&ALLOCS);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump(&ALLOCS);
        bump(&FREES);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Arms (or disarms) counting on this thread.
pub fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Whether this thread has counting armed.
pub fn armed() -> bool {
    ARMED.with(Cell::get)
}

/// From now on this thread counts only while it is armed and `window` is set (by any thread);
/// `None` drops the condition.
pub fn count_only_while(window: Option<&'static AtomicBool>) {
    WINDOW.with(|w| w.set(window));
}

/// This thread's counts so far: (allocations, frees).
pub fn counts() -> (u64, u64) {
    (ALLOCS.with(Cell::get), FREES.with(Cell::get))
}

/// The allocations and frees this thread makes while running `f`.
pub fn count<R>(f: impl FnOnce() -> R) -> (u64, u64, R) {
    let (a0, f0) = counts();
    arm(true);
    let r = f();
    arm(false);
    let (a1, f1) = counts();
    (a1 - a0, f1 - f0, r)
}
