//! The counting global allocator of the no-allocation tests.
//!
//! Counts, per thread, the allocations and frees a thread makes while it has counting armed, so
//! tests running in parallel threads never see each other's allocations. A test crate installs
//! it with `#[global_allocator] static GLOBAL: alloc_support::Counting = alloc_support::Counting;`.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts the armed thread's allocations, then defers to the system allocator.
pub struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static FREES: Cell<u64> = const { Cell::new(0) };
}

fn bump(counter: &'static std::thread::LocalKey<Cell<u64>>) {
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = counter.try_with(|c| c.set(c.get() + 1));
    }
}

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

/// Whether this thread is counting.
pub fn armed() -> bool {
    ARMED.with(Cell::get)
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
