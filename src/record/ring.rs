//! The real-time side of recording: [`Recorder`] copies a fixed-size record into a bounded
//! wait-free SPSC ring (`rtrb`). It never blocks, locks, allocates or does I/O; when the ring is
//! full the record is dropped and counted in a shared atomic counter that the writer writes to
//! the log and the summary reports.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::records::{ChangeLog, EventRecord};

/// What travels through the ring: a per-cycle record, an event or an applied change (boxed: a
/// pointer moves, nothing is allocated or freed on the real-time side), in push order.
pub(crate) enum Entry<R> {
    Cycle(R),
    Event(EventRecord),
    Change {
        stamp_ns: u64,
        change: Box<dyn ChangeLog>,
    },
}

/// Counters shared between the recorder, the writer thread and the handle.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    pub(crate) dropped_cycles: AtomicU64,
    pub(crate) dropped_events: AtomicU64,
    /// Set by the writer thread when it stops on an error (the ring is no longer drained).
    pub(crate) writer_failed: AtomicBool,
}

/// Records dropped because the ring was full.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DropCounts {
    /// Per-cycle records dropped.
    pub cycles: u64,
    /// Event records dropped.
    pub events: u64,
}

impl DropCounts {
    /// Cycles plus events.
    pub fn total(&self) -> u64 {
        self.cycles + self.events
    }
}

/// A cheap, cloneable read-only view of the drop counters (for a status thread).
#[derive(Clone, Debug)]
pub struct DropCounter {
    shared: Arc<Shared>,
}

impl DropCounter {
    pub(crate) fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }

    /// The counts so far.
    pub fn get(&self) -> DropCounts {
        DropCounts {
            cycles: self.shared.dropped_cycles.load(Ordering::Relaxed),
            events: self.shared.dropped_events.load(Ordering::Relaxed),
        }
    }

    /// The writer thread stopped on an error; records are no longer written.
    pub fn writer_failed(&self) -> bool {
        self.shared.writer_failed.load(Ordering::Relaxed)
    }
}

/// The producer end of the recording ring, owned by the real-time thread.
pub struct Recorder<R> {
    producer: rtrb::Producer<Entry<R>>,
    shared: Arc<Shared>,
}

impl<R: Copy + Send + 'static> Recorder<R> {
    pub(crate) fn new(producer: rtrb::Producer<Entry<R>>, shared: Arc<Shared>) -> Self {
        Self { producer, shared }
    }

    /// Hands one cycle record to the writer. Wait-free: returns `false` (and counts a drop)
    /// if the ring is full. Never blocks or allocates.
    #[inline]
    pub fn push(&mut self, rec: R) -> bool {
        match self.producer.push(Entry::Cycle(rec)) {
            Ok(()) => true,
            Err(_) => {
                self.shared.dropped_cycles.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Hands one event to the writer, with the same guarantees as [`Recorder::push`].
    #[inline]
    pub fn push_event(&mut self, ev: EventRecord) -> bool {
        match self.producer.push(Entry::Event(ev)) {
            Ok(()) => true,
            Err(_) => {
                self.shared.dropped_events.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Hands an applied change to the writer (its records and an event; the writer frees it).
    /// Wait-free: on a full ring (or with `wait` unset) it comes back and a dropped event is
    /// counted. With `wait` (the runs that are not real time) it waits while the ring is full,
    /// as [`Recorder::push_waiting`]. Never allocates or frees.
    pub fn push_change<C: ChangeLog + 'static>(
        &mut self,
        stamp_ns: u64,
        change: Box<C>,
        wait: bool,
    ) -> Result<(), Box<C>> {
        // The producer is this thread's alone: free slots only grow until it pushes.
        while self.producer.is_full() {
            if !wait || self.shared.writer_failed.load(Ordering::Relaxed) {
                self.shared.dropped_events.fetch_add(1, Ordering::Relaxed);
                return Err(change);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        if self
            .producer
            .push(Entry::Change { stamp_ns, change })
            .is_err()
        {
            unreachable!("a free slot was checked for");
        }
        Ok(())
    }

    /// Hands one cycle record to the writer, waiting while the ring is full: for the runs that
    /// are not real time (lockstep, `--fast`, replay, tools), whose log must be complete.
    /// Returns `false` (and counts a drop) only if the writer thread has stopped on an error.
    pub fn push_waiting(&mut self, rec: R) -> bool {
        self.push_entry_waiting(Entry::Cycle(rec))
    }

    /// [`Recorder::push_waiting`] for an event.
    pub fn push_event_waiting(&mut self, ev: EventRecord) -> bool {
        self.push_entry_waiting(Entry::Event(ev))
    }

    fn push_entry_waiting(&mut self, mut entry: Entry<R>) -> bool {
        loop {
            match self.producer.push(entry) {
                Ok(()) => return true,
                Err(rtrb::PushError::Full(back)) => {
                    if self.shared.writer_failed.load(Ordering::Relaxed) {
                        let counter = match back {
                            Entry::Cycle(_) => &self.shared.dropped_cycles,
                            Entry::Event(_) | Entry::Change { .. } => &self.shared.dropped_events,
                        };
                        counter.fetch_add(1, Ordering::Relaxed);
                        return false;
                    }
                    entry = back;
                    std::thread::sleep(Duration::from_micros(100));
                }
            }
        }
    }

    /// The writer thread has stopped on an error or a panic: records pushed now are never
    /// written. One atomic load, wait-free: the loops check it every cycle and stop the run.
    #[inline]
    pub fn writer_failed(&self) -> bool {
        self.shared.writer_failed.load(Ordering::Acquire)
    }

    /// Free slots in the ring right now.
    pub fn free_slots(&self) -> usize {
        self.producer.slots()
    }

    /// Drops so far.
    pub fn dropped(&self) -> DropCounts {
        DropCounts {
            cycles: self.shared.dropped_cycles.load(Ordering::Relaxed),
            events: self.shared.dropped_events.load(Ordering::Relaxed),
        }
    }

    /// A read-only view of the drop counters for another thread (clones an `Arc`: call it at
    /// set-up, not in the loop).
    pub fn drop_counter(&self) -> DropCounter {
        DropCounter::new(self.shared.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_and_counts_instead_of_blocking() {
        let shared = Arc::new(Shared::default());
        let (p, mut c) = rtrb::RingBuffer::<Entry<u32>>::new(2);
        let mut rec = Recorder::new(p, shared);
        assert!(rec.push(1));
        assert!(rec.push(2));
        assert!(!rec.push(3));
        assert!(!rec.push_event(EventRecord::new(
            0,
            0,
            Default::default(),
            Default::default(),
            "x"
        )));
        assert_eq!(
            rec.dropped(),
            DropCounts {
                cycles: 1,
                events: 1
            }
        );
        assert!(matches!(c.pop(), Ok(Entry::Cycle(1))));
        assert!(rec.push(4));
        assert_eq!(rec.free_slots(), 0);
    }

    #[test]
    fn a_waiting_push_waits_for_the_writer_and_gives_up_only_when_it_failed() {
        let shared = Arc::new(Shared::default());
        let (p, mut c) = rtrb::RingBuffer::<Entry<u32>>::new(1);
        let mut rec = Recorder::new(p, shared.clone());
        assert!(rec.push(1));
        let drain = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            let first = c.pop().ok();
            while c.is_empty() {
                std::thread::yield_now();
            }
            (first, c)
        });
        assert!(rec.push_waiting(2), "waits until the consumer makes room");
        let (first, mut c) = drain.join().unwrap();
        assert!(matches!(first, Some(Entry::Cycle(1))));
        assert!(matches!(c.pop(), Ok(Entry::Cycle(2))));
        assert!(rec.push(3));
        shared.writer_failed.store(true, Ordering::Relaxed);
        assert!(!rec.push_waiting(4));
        assert!(!rec.push_event_waiting(EventRecord::new(
            0,
            0,
            Default::default(),
            Default::default(),
            "x"
        )));
        assert_eq!(
            rec.dropped(),
            DropCounts {
                cycles: 1,
                events: 1
            }
        );
    }
}
