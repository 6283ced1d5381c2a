//! The process data (sync manager) watchdog: restarted by every complete write of the output
//! sync manager, and on expiry in SAFE-OP/OP the fault reaction of the drive and, in OP, the drop
//! to SAFE-OP with AL status code 0x001B.

use super::registers::{self as reg, al, al_code, sm};
use super::{get_u16, put_u16, Esc};

impl Esc {
    /// The process data watchdog time [ns], if it is enabled (SM2 watchdog bit, time > 0).
    pub(super) fn watchdog_timeout_ns(&self) -> Option<u64> {
        let divider = u64::from(get_u16(&self.mem, reg::WATCHDOG_DIVIDER));
        let time = u64::from(get_u16(&self.mem, reg::WATCHDOG_PROCESS_DATA));
        let sm2 = self.sync_manager(2);
        (time > 0 && sm2.control & sm::CONTROL_WATCHDOG != 0).then(|| (divider + 2) * 40 * time)
    }

    /// Expires the watchdog when no complete output write came for longer than its time.
    pub(super) fn check_watchdog(&mut self, now_ns: u64) {
        if !matches!(self.al_state, al::SAFE_OP | al::OP) || self.watchdog_expired {
            return;
        }
        let Some(timeout) = self.watchdog_timeout_ns() else {
            return;
        };
        if now_ns.saturating_sub(self.watchdog_last_ns) <= timeout {
            return;
        }
        self.watchdog_expired = true;
        self.watchdog_expirations = self.watchdog_expirations.saturating_add(1);
        let counter = &mut self.mem[usize::from(reg::WATCHDOG_COUNTER_PD)];
        *counter = counter.saturating_add(1);
        put_u16(&mut self.mem, reg::WATCHDOG_STATUS, 0);
        tracing::warn!(
            position = self.position,
            "process data watchdog expired: torque off"
        );
        self.drive.watchdog_expired();
        if self.al_state == al::OP {
            self.set_al_status(al::SAFE_OP, true, al_code::SM_WATCHDOG);
        }
    }

    /// A complete output write (or entering SAFE-OP/OP) restarts the watchdog.
    pub(super) fn restart_watchdog(&mut self) {
        self.watchdog_last_ns = self.now_ns;
        self.watchdog_expired = false;
        put_u16(&mut self.mem, reg::WATCHDOG_STATUS, 1);
    }
}
