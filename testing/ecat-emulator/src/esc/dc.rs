//! Distributed clocks: a free-running local clock per SubDevice, receive time latching, system
//! time and its offset, drift compensation on a reference write, and SYNC0 pulses.
//!
//! The clocks do not drift; a write of the reference's system time (FRMW) steers the offset at
//! once by the measured difference (an ideal control loop), so 0x092C shows the difference
//! before the correction. SYNC0 (0x0981 = cyclic operation + SYNC0, cycle 0x09A0 > 0) pulses at
//! start time 0x0990 + k x cycle; the emulator looks at the clock at every frame and before every
//! pulse, so a pulse is handled when the loop wakes for it (microseconds late), and missed pulses
//! are skipped, not replayed. SYNC1 and latch units are not emulated.

use super::registers as reg;
use super::{get_u32, get_u64, put_u64, Esc, HOP_DELAY_NS};

/// 0x0981: cyclic operation enabled.
const SYNC_CYCLIC: u8 = 0x01;
/// 0x0981: SYNC0 activated.
const SYNC_SYNC0: u8 = 0x02;

impl Esc {
    /// The free-running local clock [ns] at emulator time `now_ns`.
    pub(super) fn local_time(&self, now_ns: u64) -> u64 {
        now_ns.wrapping_add(self.clock_offset_ns)
    }

    /// A write to 0x0900: latch the receive times of the frame at ports 0 and 1.
    pub(super) fn latch_receive_times(&mut self) {
        let t0 = self.now_ns + u64::from(self.position) * HOP_DELAY_NS;
        let port0 = self.local_time(t0);
        // The frame returns through port 1 after the rest of the ring.
        let back = 2 * u64::from(self.ring_len - self.position - 1) * HOP_DELAY_NS;
        let port1 = if self.has_downstream() {
            self.local_time(t0 + back) as u32
        } else {
            0
        };
        let at = usize::from(reg::DC_TIME_PORT0);
        self.mem[at..at + 4].copy_from_slice(&(port0 as u32).to_le_bytes());
        self.mem[at + 4..at + 8].copy_from_slice(&port1.to_le_bytes());
        self.mem[at + 8..at + 16].fill(0);
        put_u64(&mut self.mem, reg::DC_RECEIVE_TIME, port0);
    }

    /// The system time [ns] at emulator time `now_ns`: local time plus offset.
    pub(super) fn system_time(&self, now_ns: u64) -> u64 {
        let offset = get_u64(&self.mem, reg::DC_SYSTEM_TIME_OFFSET);
        self.local_time(now_ns).wrapping_add(offset)
    }

    /// A write of the reference's system time (0x0910): the difference to our own, corrected by
    /// the transmission delay, is reported (0x092C, sign-magnitude) and removed from the offset.
    pub(super) fn system_time_written(&mut self, data: &[u8]) {
        let mut raw = [0u8; 8];
        let n = data.len().min(8);
        raw[..n].copy_from_slice(&data[..n]);
        let own = get_u64(&self.mem, reg::DC_SYSTEM_TIME);
        // A 32-bit write compares the low 32 bits only.
        let received = if n >= 8 {
            u64::from_le_bytes(raw)
        } else {
            (own & !0xffff_ffff) | u64::from(u32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]]))
        };
        let delay = u64::from(get_u32(&self.mem, reg::DC_TRANSMISSION_DELAY));
        let diff = own.wrapping_sub(received.wrapping_add(delay)) as i64;
        let magnitude = diff.unsigned_abs().min(0x7fff_ffff) as u32;
        let encoded = if diff < 0 {
            0x8000_0000 | magnitude
        } else {
            magnitude
        };
        let at = usize::from(reg::DC_SYSTEM_TIME_DIFFERENCE);
        self.mem[at..at + 4].copy_from_slice(&encoded.to_le_bytes());
        let offset = get_u64(&self.mem, reg::DC_SYSTEM_TIME_OFFSET);
        put_u64(
            &mut self.mem,
            reg::DC_SYSTEM_TIME_OFFSET,
            offset.wrapping_sub(diff as u64),
        );
        put_u64(
            &mut self.mem,
            reg::DC_SYSTEM_TIME,
            own.wrapping_sub(diff as u64),
        );
    }

    /// The SYNC0 registers were written: (re)arms or stops the pulses.
    pub(super) fn sync0_configure(&mut self) {
        let active = self.mem[usize::from(reg::DC_SYNC_ACTIVE)];
        let cycle = get_u32(&self.mem, reg::DC_SYNC0_CYCLE);
        self.sync0_next = (active & (SYNC_CYCLIC | SYNC_SYNC0) == SYNC_CYCLIC | SYNC_SYNC0
            && cycle > 0)
            .then(|| get_u64(&self.mem, reg::DC_SYNC_START_TIME));
        if self.sync0_next.is_none() {
            self.pending_outputs = None;
        }
    }

    /// Emulator time [ns] until the next SYNC0 pulse, if armed.
    pub fn next_sync0_in(&self, now_ns: u64) -> Option<u64> {
        let next = self.sync0_next?;
        Some(next.saturating_sub(self.system_time(now_ns)))
    }

    /// In DC synchronous operation, the emulator time [ns] of the latest SYNC0 pulse due by
    /// `now_ns` that has not fired yet (its nominal time, not when it is handled).
    pub fn sync0_due_at(&self, now_ns: u64) -> Option<u64> {
        let next = self.sync0_next.filter(|_| self.dc_synchronous())?;
        let now = self.system_time(now_ns);
        if now < next {
            return None;
        }
        let cycle = u64::from(get_u32(&self.mem, reg::DC_SYNC0_CYCLE)).max(1);
        let late = (now - next) % cycle;
        Some(now_ns.saturating_sub(late))
    }

    /// Fires the SYNC0 pulse if its time has come. Returns whether it fired.
    pub(super) fn check_sync0(&mut self, now_ns: u64) -> bool {
        let Some(next) = self.sync0_next else {
            return false;
        };
        let now = self.system_time(now_ns);
        if now < next {
            return false;
        }
        let cycle = u64::from(get_u32(&self.mem, reg::DC_SYNC0_CYCLE)).max(1);
        self.sync0_next = Some(next + ((now - next) / cycle + 1) * cycle);
        self.sync0_events += 1;
        // Lateness of the handling; pulses long missed (the arming start in the past) excluded.
        let late = now - next;
        if late < cycle {
            self.sync0_late_max_ns = self.sync0_late_max_ns.max(late);
            self.sync0_late_sum_ns += late;
            self.sync0_late_count += 1;
        }
        true
    }
}
