//! One joint's repetitive-learning memory: a ring of `N_i = T_i / dt` slots with the `Q` filter.
//!
//! Slot `c` (the cursor) holds the value written one period ago and due now. Each cycle reads
//! `U_l(k) = Q(m)(k)` and then overwrites the slot with `beta U_l(k) - K_l s(k)` (due one period later).
//! The buffer is a `Vec` preallocated to the largest period at construction; resizing on a period change
//! stays within that capacity, so nothing here allocates after construction.

use super::LearningFilter;

/// The learning memory of one joint.
#[derive(Debug, Clone)]
pub(crate) struct LearningMemory {
    /// The ring; its length is the current period in samples (0 until the first period is known).
    buf: Vec<f64>,
    /// Index of the slot due now.
    cursor: usize,
    /// The value the slot before the cursor held before it was last overwritten (the `k-1`
    /// neighbour of the previous period for the zero-phase filter).
    prev_old: f64,
    /// Whether one full period has been written, i.e. the memory holds a previous period.
    warm: bool,
    /// Slots skipped before the period was known; applied when it is.
    pending_skip: u64,
}

/// The memory cannot hold the requested period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CapacityExceeded {
    /// The preallocated capacity [samples].
    pub capacity: usize,
}

impl LearningMemory {
    /// An empty memory able to hold periods of up to `capacity` samples.
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            buf: Vec::with_capacity(capacity),
            cursor: 0,
            prev_old: 0.0,
            warm: false,
            pending_skip: 0,
        }
    }

    /// The preallocated capacity [samples].
    #[cfg(test)]
    pub(crate) fn capacity(&self) -> usize {
        self.buf.capacity()
    }

    /// The current period [samples] (0 before the first cycle).
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.buf.len()
    }

    /// Make the ring `n` samples long. On a change, rotate so the slot due now is first, then zero-fill
    /// added slots at the end or drop the surplus from the end. Never reallocates.
    pub(crate) fn ensure_period(&mut self, n: usize) -> Result<(), CapacityExceeded> {
        if n == self.buf.len() {
            return Ok(());
        }
        if n > self.buf.capacity() || n == 0 {
            return Err(CapacityExceeded {
                capacity: self.buf.capacity(),
            });
        }
        if self.buf.is_empty() {
            self.buf.resize(n, 0.0);
            let skip = self.pending_skip;
            self.pending_skip = 0;
            self.advance(skip);
            return Ok(());
        }
        self.buf.rotate_left(self.cursor);
        self.cursor = 0;
        if n > self.buf.len() {
            self.buf.resize(n, 0.0);
        } else {
            self.buf.truncate(n);
        }
        Ok(())
    }

    /// `U_l(k)`: the filtered memory due now, exactly 0 until one full period has been written.
    pub(crate) fn output(&self, filter: LearningFilter) -> f64 {
        if !self.warm {
            return 0.0;
        }
        let n = self.buf.len();
        let c = self.cursor;
        match filter {
            LearningFilter::None => self.buf[c],
            LearningFilter::ZeroPhase3 => {
                // The ring is circular: slot 0 is the k+1 neighbour of slot n-1.
                let next = self.buf[if c + 1 == n { 0 } else { c + 1 }];
                0.25 * self.prev_old + 0.5 * self.buf[c] + 0.25 * next
            }
        }
    }

    /// Overwrite the slot due now with `value` (due one period later) and advance the cursor.
    pub(crate) fn commit(&mut self, value: f64) {
        let c = self.cursor;
        self.prev_old = self.buf[c];
        self.buf[c] = value;
        self.cursor += 1;
        if self.cursor == self.buf.len() {
            self.cursor = 0;
            self.warm = true;
        }
    }

    /// Advance the cursor `n` slots without writing (missed real-time slots).
    pub(crate) fn advance(&mut self, n: u64) {
        if n == 0 {
            return;
        }
        let len = self.buf.len() as u64;
        if len == 0 {
            self.pending_skip = self.pending_skip.saturating_add(n);
            return;
        }
        if self.cursor as u64 + n >= len {
            self.warm = true;
        }
        self.cursor = ((self.cursor as u64 + n) % len) as usize;
        // The slot before the cursor was not overwritten, so it still holds the previous period's value.
        let before = if self.cursor == 0 {
            self.buf.len() - 1
        } else {
            self.cursor - 1
        };
        self.prev_old = self.buf[before];
    }

    /// The stored samples in time order, starting with the one due now.
    #[cfg(test)]
    pub(crate) fn in_time_order(&self) -> Vec<f64> {
        let (a, b) = self.buf.split_at(self.cursor);
        b.iter().chain(a).copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A memory in steady state holding `values` (in time order from slot 0), cursor at 0: written
    /// over two periods so that the previous period's neighbours exist.
    fn filled(values: &[f64], capacity: usize) -> LearningMemory {
        let mut m = LearningMemory::with_capacity(capacity);
        m.ensure_period(values.len()).unwrap();
        for &v in values.iter().chain(values) {
            m.commit(v);
        }
        m
    }

    #[test]
    fn growing_keeps_order_from_the_sample_due_now_and_zero_fills() {
        let mut m = filled(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 10);
        m.advance(2);
        assert_eq!(m.in_time_order(), [2.0, 3.0, 4.0, 5.0, 0.0, 1.0]);
        let ptr = m.buf.as_ptr();
        m.ensure_period(9).unwrap();
        assert_eq!(m.len(), 9);
        assert_eq!(
            m.in_time_order(),
            [2.0, 3.0, 4.0, 5.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(m.cursor, 0);
        assert_eq!(m.buf.as_ptr(), ptr, "resizing must not reallocate");
    }

    #[test]
    fn shrinking_drops_the_surplus_at_the_end() {
        let mut m = filled(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 6);
        m.advance(4);
        m.ensure_period(3).unwrap();
        assert_eq!(m.in_time_order(), [4.0, 5.0, 0.0]);
    }

    #[test]
    fn a_period_beyond_the_capacity_is_refused_without_reallocating() {
        let mut m = filled(&[1.0; 4], 5);
        assert_eq!(m.ensure_period(6), Err(CapacityExceeded { capacity: 5 }));
        assert_eq!(m.capacity(), 5);
        assert_eq!(m.in_time_order(), [1.0; 4]);
    }

    #[test]
    fn the_zero_phase_filter_passes_a_constant_memory_unchanged() {
        let mut m = filled(&[0.7; 8], 8);
        for _ in 0..24 {
            let u = m.output(LearningFilter::ZeroPhase3);
            assert!((u - 0.7).abs() < 1e-15);
            m.commit(u);
        }
    }

    #[test]
    fn the_zero_phase_filter_removes_the_alternating_mode() {
        let alt: Vec<f64> = (0..8)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let mut m = filled(&alt, 8);
        for i in 0..16 {
            assert_eq!(m.output(LearningFilter::ZeroPhase3), 0.0, "slot {i}");
            assert_eq!(m.output(LearningFilter::None), alt[i % 8]);
            // Keep the memory as it was, so every slot sees the previous period's neighbours.
            m.commit(alt[i % 8]);
        }
    }

    #[test]
    fn the_zero_phase_filter_uses_the_previous_periods_neighbours() {
        let mut m = filled(&[1.0, 2.0, 3.0, 4.0], 4);
        // Slot 0: neighbours are the old slot 3 (4.0, kept in prev_old) and slot 1 (2.0).
        assert_eq!(
            m.output(LearningFilter::ZeroPhase3),
            0.25 * 4.0 + 0.5 * 1.0 + 0.25 * 2.0
        );
        m.commit(100.0);
        // Slot 1: the k-1 neighbour is the old value of slot 0, not the 100 just written.
        assert_eq!(
            m.output(LearningFilter::ZeroPhase3),
            0.25 * 1.0 + 0.5 * 2.0 + 0.25 * 3.0
        );
        m.commit(0.0);
        m.commit(0.0);
        // Slot 3: its k+1 neighbour is slot 0 (circular), written one period minus one sample ago.
        assert_eq!(
            m.output(LearningFilter::ZeroPhase3),
            0.25 * 3.0 + 0.5 * 4.0 + 0.25 * 100.0
        );
    }

    #[test]
    fn output_is_exactly_zero_until_a_full_period_is_written() {
        let mut m = LearningMemory::with_capacity(5);
        m.ensure_period(5).unwrap();
        for _ in 0..5 {
            assert_eq!(m.output(LearningFilter::ZeroPhase3), 0.0);
            assert_eq!(m.output(LearningFilter::None), 0.0);
            m.commit(1.0);
        }
        assert_eq!(m.output(LearningFilter::None), 1.0);
    }

    #[test]
    fn skipping_before_the_period_is_known_is_applied_once_it_is() {
        let mut m = LearningMemory::with_capacity(4);
        m.advance(6);
        m.ensure_period(4).unwrap();
        assert_eq!(m.cursor, 2);
        assert!(m.warm);
    }
}
