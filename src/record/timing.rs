//! The one conversion between the loop's [`CycleTiming`] and the timing fields of the records:
//! the loops write it in, the report reads it back out.

use super::records::{cycle_flags, ControllerCycleRecord, PlantCycleRecord};
use crate::rt::CycleTiming;

impl ControllerCycleRecord {
    /// Stores the loop's timing of this cycle and its timing flags (`DEADLINE_MISS`, `LATE`
    /// beyond `deadline_ns`, `STALE`, `SKIPPED`).
    pub fn set_timing(&mut self, t: &CycleTiming, deadline_ns: u64) {
        self.slot_start_ns = t.slot_start_ns;
        self.wake_ns = t.wake_ns;
        self.publish_ns = t.publish_ns;
        self.lateness_ns = i64::try_from(t.lateness_ns).unwrap_or(i64::MAX);
        self.compute_ns = t.compute_ns;
        self.skipped_before = t.skipped_before.min(u64::from(u32::MAX)) as u32;
        for (set, flag) in [
            (!t.deadline_met, cycle_flags::DEADLINE_MISS),
            (t.lateness_ns > deadline_ns, cycle_flags::LATE),
            (t.stale, cycle_flags::STALE),
            (t.skipped_before > 0, cycle_flags::SKIPPED),
        ] {
            if set {
                self.flags |= flag;
            }
        }
    }

    /// The loop timing of this cycle as the periodic loop measured it (a negative lateness,
    /// possible only with fake clocks, reads as 0).
    pub fn timing(&self) -> CycleTiming {
        CycleTiming {
            k: self.cycle,
            slot_start_ns: self.slot_start_ns,
            wake_ns: self.wake_ns,
            publish_ns: self.publish_ns,
            lateness_ns: u64::try_from(self.lateness_ns).unwrap_or(0),
            compute_ns: self.compute_ns,
            deadline_met: self.flags & cycle_flags::DEADLINE_MISS == 0,
            skipped_before: u64::from(self.skipped_before),
            stale: self.flags & cycle_flags::STALE != 0,
        }
    }
}

impl PlantCycleRecord {
    /// The drive's period timing as recorded: woken at `wake_ns` (`lateness_ns` after its
    /// slot), state published at `stamp_ns`; a period without a fresh command counts as stale.
    pub fn timing(&self) -> CycleTiming {
        let lateness_ns = u64::try_from(self.lateness_ns).unwrap_or(0);
        CycleTiming {
            k: self.seq,
            slot_start_ns: self.wake_ns.saturating_sub(lateness_ns),
            wake_ns: self.wake_ns,
            publish_ns: self.stamp_ns,
            lateness_ns,
            compute_ns: self.stamp_ns.saturating_sub(self.wake_ns),
            deadline_met: true,
            skipped_before: 0,
            stale: !self.fresh_command,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timing_written_into_a_record_reads_back_the_same() {
        let t = CycleTiming {
            k: 7,
            slot_start_ns: 1_000,
            wake_ns: 1_250,
            publish_ns: 1_900,
            lateness_ns: 250,
            compute_ns: 650,
            deadline_met: false,
            skipped_before: 2,
            stale: true,
        };
        let mut r = ControllerCycleRecord::zeroed(2, 5);
        r.cycle = 7;
        r.set_timing(&t, 200);
        assert_eq!(r.timing(), t);
        let f = r.flags;
        for flag in [
            cycle_flags::DEADLINE_MISS,
            cycle_flags::LATE,
            cycle_flags::STALE,
            cycle_flags::SKIPPED,
        ] {
            assert_ne!(f & flag, 0, "flag {flag:#x}");
        }
        let mut on_time = ControllerCycleRecord::zeroed(2, 5);
        on_time.set_timing(
            &CycleTiming {
                deadline_met: true,
                skipped_before: 0,
                stale: false,
                ..t
            },
            300,
        );
        assert_eq!(on_time.flags, 0);
    }
}
