//! The AL state machine of the ESC application (ETG.1000.6 section 6.4.1): state requests from
//! AL control, the checks of each transition, and what a state means for the sync managers.

use super::registers::{self as reg, al, al_code, sm};
use super::{put_u16, Esc};
use crate::sii;

impl Esc {
    /// Sets AL status and code, and what the state means for the sync managers and drive.
    pub(super) fn set_al_status(&mut self, state: u8, error: bool, code: u16) {
        let left_op = self.al_state == al::OP && state != al::OP;
        self.al_state = state;
        self.al_error = error;
        put_u16(
            &mut self.mem,
            reg::AL_STATUS,
            u16::from(state) | if error { al::ERROR } else { 0 },
        );
        put_u16(&mut self.mem, reg::AL_STATUS_CODE, code);
        // Which sync managers the application (PDI) lets run in this state.
        for n in 0..reg::NUM_SMS {
            let active = match state {
                al::INIT => false,
                al::PRE_OP => n < 2,
                _ => true,
            };
            let pdi = reg::SM_BASE + 8 * n as u16 + sm::PDI_CONTROL;
            self.mem[usize::from(pdi)] = if active { 0 } else { sm::PDI_DEACTIVATE };
            if !active {
                self.deactivated(n);
            }
        }
        if left_op {
            self.drive.outputs_invalid();
        }
    }

    /// The application deactivated sync manager `n`: mailbox state cleared.
    pub(super) fn deactivated(&mut self, n: usize) {
        match n {
            0 => self.sm0_full = false,
            1 => {
                self.sm1_full = false;
                self.replies.clear();
                self.coe.reset();
            }
            _ => {}
        }
        self.set_sm_status(n);
    }

    /// The AL state machine (ETG.1000.6 section 6.4.1), on a write to AL control.
    pub(super) fn al_control(&mut self, request: u16) {
        let ack = request & al::ERROR != 0;
        if self.al_error && !ack {
            // An error must be acknowledged before the next state request is taken.
            return;
        }
        let requested = (request & 0x0f) as u8;
        let current = self.al_state;
        let result = match (current, requested) {
            (_, al::INIT) => Ok(al::INIT),
            (al::INIT, al::PRE_OP) => self.check_mailbox_sms().map(|()| al::PRE_OP),
            (_, al::BOOT) => Err(al_code::BOOT_NOT_SUPPORTED),
            (al::PRE_OP | al::SAFE_OP | al::OP, al::PRE_OP) => Ok(al::PRE_OP),
            (al::PRE_OP, al::SAFE_OP) => self.check_process_data_sms().map(|()| al::SAFE_OP),
            (al::SAFE_OP | al::OP, al::SAFE_OP) => Ok(al::SAFE_OP),
            (al::SAFE_OP | al::OP, al::OP) => Ok(al::OP),
            (_, al::PRE_OP | al::SAFE_OP | al::OP) => Err(al_code::INVALID_STATE_CHANGE),
            _ => Err(al_code::UNKNOWN_STATE),
        };
        match result {
            Ok(state) => {
                if matches!(state, al::SAFE_OP | al::OP) && state != current {
                    self.restart_watchdog();
                }
                self.set_al_status(state, false, al_code::NONE);
                tracing::debug!(position = self.position, state, "AL state");
            }
            Err(code) => {
                tracing::debug!(
                    position = self.position,
                    requested,
                    code,
                    "AL state change refused"
                );
                self.set_al_status(current, true, code);
            }
        }
    }

    /// INIT -> PRE-OP: SM0/SM1 configured as the SII says.
    pub(super) fn check_mailbox_sms(&self) -> Result<(), u16> {
        let expected = [(sii::MBX_OUT_START, true), (sii::MBX_IN_START, false)];
        for (n, (start, writes)) in expected.into_iter().enumerate() {
            let s = self.sync_manager(n);
            let active = self.mem[usize::from(reg::SM_BASE + 8 * n as u16 + sm::ACTIVATE)]
                & sm::ACTIVATE_ENABLE
                != 0;
            if !active
                || s.start != start
                || s.len != sii::MBX_LEN
                || !s.is_mailbox()
                || s.maindevice_writes() != writes
            {
                return Err(al_code::INVALID_MAILBOX_CONFIG);
            }
        }
        Ok(())
    }

    /// PRE-OP -> SAFE-OP: SM2/SM3 sized for the PDO mapping.
    pub(super) fn check_process_data_sms(&self) -> Result<(), u16> {
        let expected = [
            (
                2,
                sii::PD_OUT_START,
                true,
                self.drive.output_len(),
                al_code::INVALID_OUTPUT_CONFIG,
            ),
            (
                3,
                sii::PD_IN_START,
                false,
                self.drive.input_len(),
                al_code::INVALID_INPUT_CONFIG,
            ),
        ];
        if self.drive.dc_sync_mode() && self.sync0_next.is_none() {
            return Err(al_code::INVALID_DC_SYNC_CONFIG);
        }
        for (n, start, writes, len, code) in expected {
            let s = self.sync_manager(n);
            let active = self.mem[usize::from(reg::SM_BASE + 8 * n as u16 + sm::ACTIVATE)]
                & sm::ACTIVATE_ENABLE
                != 0;
            if len == 0 {
                if active {
                    return Err(code);
                }
                continue;
            }
            if !active
                || s.start != start
                || usize::from(s.len) != len
                || s.is_mailbox()
                || s.maindevice_writes() != writes
            {
                return Err(code);
            }
        }
        Ok(())
    }
}
