//! The SII (EEPROM) interface registers 0x0500-0x050F: read, write and reload commands on the
//! SubDevice's [`crate::sii::SiiImage`]; commands complete at once (never busy).

use super::registers as reg;
use super::{get_u16, get_u32, put_u16, Esc};

impl Esc {
    /// SII control/status: 8-byte reads, 2 address bytes, never busy, with the error bits.
    pub(super) fn update_sii_status(&mut self, errors: u16) {
        // Read size 8 bytes (bit 6), two address bytes (bit 7), never busy.
        put_u16(&mut self.mem, reg::SII_CONTROL, 0x00c0 | errors);
    }

    /// Executes a command written to SII control (read, write, reload).
    pub(super) fn sii_command(&mut self, control: u16) {
        if self.mem[usize::from(reg::SII_CONFIG)] & 0x01 != 0 {
            // The PDI owns the SII: EtherCAT commands are not executed.
            return;
        }
        let commands = control & 0x0700;
        let address = get_u32(&self.mem, reg::SII_ADDRESS);
        const COMMAND_ERROR: u16 = 1 << 13;
        const WRITE_ERROR: u16 = 1 << 14;
        let errors = match commands {
            0 => 0,
            0x0100 => {
                let data: [u8; 8] = self.sii.read(address);
                let at = usize::from(reg::SII_DATA);
                self.mem[at..at + 8].copy_from_slice(&data);
                0
            }
            0x0200 => {
                let value = get_u16(&self.mem, reg::SII_DATA);
                if control & 0x0001 == 0 {
                    WRITE_ERROR
                } else if self.sii.write_word(address, value) {
                    0
                } else {
                    COMMAND_ERROR
                }
            }
            0x0400 => {
                put_u16(&mut self.mem, reg::STATION_ALIAS, self.sii.alias());
                0
            }
            _ => COMMAND_ERROR,
        };
        self.update_sii_status(errors);
    }
}
