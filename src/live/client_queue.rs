//! A client's bounded queue of outgoing messages: full, it drops its oldest message and counts
//! the drop, so a client that reads slowly (or not at all) sees the newest data and costs a
//! bounded amount of memory, and nothing upstream ever waits for it.

use std::collections::VecDeque;

/// A FIFO of at most `capacity` items that drops its oldest item when full.
#[derive(Debug)]
pub(crate) struct ClientQueue<T> {
    items: VecDeque<T>,
    capacity: usize,
    dropped: u64,
}

impl<T> ClientQueue<T> {
    /// An empty queue of `capacity` (at least 1) items, allocated up front.
    pub(crate) fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            items: VecDeque::with_capacity(capacity),
            capacity,
            dropped: 0,
        }
    }

    /// Appends `item`; a full queue first drops (and counts) its oldest item.
    pub(crate) fn push(&mut self, item: T) {
        if self.items.len() == self.capacity {
            self.items.pop_front();
            self.dropped += 1;
        }
        self.items.push_back(item);
    }

    /// Counts a drop of an item already taken out (the socket refused it).
    pub(crate) fn count_drop(&mut self) {
        self.dropped += 1;
    }

    /// The oldest item.
    pub(crate) fn pop(&mut self) -> Option<T> {
        self.items.pop_front()
    }

    /// Items waiting.
    pub(crate) fn len(&self) -> usize {
        self.items.len()
    }

    /// Items dropped so far because the queue was full.
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_its_oldest_items_and_counts_them() {
        let mut q = ClientQueue::new(3);
        for i in 0..5 {
            q.push(i);
        }
        assert_eq!(q.len(), 3);
        assert_eq!(q.dropped(), 2);
        assert_eq!(q.pop(), Some(2));
        q.push(5);
        assert_eq!(q.dropped(), 2, "room again: no drop");
        q.count_drop();
        assert_eq!(q.dropped(), 3);
        assert_eq!(
            [q.pop(), q.pop(), q.pop(), q.pop()],
            [Some(3), Some(4), Some(5), None]
        );
    }

    #[test]
    fn a_zero_capacity_is_one() {
        let mut q = ClientQueue::new(0);
        q.push('a');
        q.push('b');
        assert_eq!((q.pop(), q.dropped()), (Some('b'), 1));
    }
}
