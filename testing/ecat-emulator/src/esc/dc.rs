//! Distributed clock time registers: a free-running local clock per SubDevice, receive time
//! latching, system time and its offset, and the difference measured on a reference write. No
//! SYNC0/SYNC1 generation and no clock steering.

use super::registers as reg;
use super::{get_u32, get_u64, put_u64, Esc, HOP_DELAY_NS};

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

    pub(super) fn system_time_written(&mut self, data: &[u8]) {
        // Drift compensation: the difference to the reference is measured and reported
        // (0x092C, sign-magnitude); the local clock is not steered (there is no drift here).
        let mut raw = [0u8; 8];
        let n = data.len().min(8);
        raw[..n].copy_from_slice(&data[..n]);
        let received = u64::from_le_bytes(raw) as u32;
        let delay = get_u32(&self.mem, reg::DC_TRANSMISSION_DELAY);
        let own = get_u64(&self.mem, reg::DC_SYSTEM_TIME) as u32;
        let diff = own.wrapping_sub(received.wrapping_add(delay)) as i32;
        let encoded = if diff < 0 {
            0x8000_0000 | diff.unsigned_abs()
        } else {
            diff as u32
        };
        let at = usize::from(reg::DC_SYSTEM_TIME_DIFFERENCE);
        self.mem[at..at + 4].copy_from_slice(&encoded.to_le_bytes());
    }
}
