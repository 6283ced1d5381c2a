//! Addresses and bit layouts of the ESC registers the emulator implements (ETG.1000.4 section 6).
//!
//! Only what a MainDevice (ethercrab, the halc bridge) touches; everything else in the register
//! space reads as zero and ignores writes.

/// Type of the ESC, `u8` (read only).
pub const TYPE: u16 = 0x0000;
/// Revision, `u8`.
pub const REVISION: u16 = 0x0001;
/// Build, `u16`.
pub const BUILD: u16 = 0x0002;
/// Number of supported FMMUs, `u8`.
pub const FMMU_COUNT: u16 = 0x0004;
/// Number of supported sync managers, `u8`.
pub const SM_COUNT: u16 = 0x0005;
/// Process RAM size in KiB, `u8`.
pub const RAM_SIZE: u16 = 0x0006;
/// Port descriptor, `u8` (2 bits per port: 0b11 = EBUS/MII, 0 = not implemented).
pub const PORT_DESCRIPTOR: u16 = 0x0007;
/// ESC features supported, `u16`.
pub const SUPPORT_FLAGS: u16 = 0x0008;
/// Configured station address, `u16`.
pub const STATION_ADDRESS: u16 = 0x0010;
/// Configured station alias, `u16` (loaded from SII word 4).
pub const STATION_ALIAS: u16 = 0x0012;
/// DL control, `u32`.
pub const DL_CONTROL: u16 = 0x0100;
/// DL status, `u16` (read only).
pub const DL_STATUS: u16 = 0x0110;
/// AL control, `u16`.
pub const AL_CONTROL: u16 = 0x0120;
/// AL status, `u16` (read only).
pub const AL_STATUS: u16 = 0x0130;
/// AL status code, `u16` (read only).
pub const AL_STATUS_CODE: u16 = 0x0134;
/// Watchdog divider, `u16` (units of 40 ns, plus 2).
pub const WATCHDOG_DIVIDER: u16 = 0x0400;
/// PDI watchdog time, `u16` (units of the divider).
pub const WATCHDOG_PDI: u16 = 0x0410;
/// Process data (sync manager) watchdog time, `u16` (units of the divider); 0 disables it.
pub const WATCHDOG_PROCESS_DATA: u16 = 0x0420;
/// Watchdog status process data, `u16` (bit 0: 1 = running/ok, 0 = expired).
pub const WATCHDOG_STATUS: u16 = 0x0440;
/// Watchdog counter process data, `u8` (expirations, saturating).
pub const WATCHDOG_COUNTER_PD: u16 = 0x0442;
/// SII configuration (owner), `u16`.
pub const SII_CONFIG: u16 = 0x0500;
/// SII control/status, `u16`.
pub const SII_CONTROL: u16 = 0x0502;
/// SII address in words, `u32`.
pub const SII_ADDRESS: u16 = 0x0504;
/// SII data, 8 bytes (reads) or 2 bytes (writes).
pub const SII_DATA: u16 = 0x0508;
/// FMMU 0; each FMMU is 16 bytes.
pub const FMMU_BASE: u16 = 0x0600;
/// Sync manager 0; each sync manager is 8 bytes.
pub const SM_BASE: u16 = 0x0800;
/// Receive time port 0, `u32` (a write latches the receive times of all ports).
pub const DC_TIME_PORT0: u16 = 0x0900;
/// System time, `u64`.
pub const DC_SYSTEM_TIME: u16 = 0x0910;
/// Local time of the frame start at port 0 on the last latch, `u64`.
pub const DC_RECEIVE_TIME: u16 = 0x0918;
/// System time offset, `u64`.
pub const DC_SYSTEM_TIME_OFFSET: u16 = 0x0920;
/// System time transmission delay, `u32`.
pub const DC_TRANSMISSION_DELAY: u16 = 0x0928;
/// System time difference, `u32`.
pub const DC_SYSTEM_TIME_DIFFERENCE: u16 = 0x092C;
/// Speed counter start (control loop parameter 1), `u16`.
pub const DC_CONTROL_LOOP_1: u16 = 0x0930;
/// Sync activation, `u8`.
pub const DC_SYNC_ACTIVE: u16 = 0x0981;
/// SYNC0 start time, `u64`.
pub const DC_SYNC_START_TIME: u16 = 0x0990;
/// SYNC0 cycle time, `u32`.
pub const DC_SYNC0_CYCLE: u16 = 0x09A0;
/// SYNC1 cycle time, `u32`.
pub const DC_SYNC1_CYCLE: u16 = 0x09A4;
/// First byte of process RAM.
pub const PROCESS_RAM: u16 = 0x1000;
/// Size of the emulated address space (registers and 8 KiB of process RAM).
pub const MEMORY_SIZE: usize = 0x3000;

/// Number of FMMUs the emulated ESC has.
pub const NUM_FMMUS: usize = 4;
/// Number of sync managers the emulated ESC has.
pub const NUM_SMS: usize = 4;

/// AL state codes (low nibble of AL control/status).
pub mod al {
    /// INIT.
    pub const INIT: u8 = 0x01;
    /// PRE-OPERATIONAL.
    pub const PRE_OP: u8 = 0x02;
    /// BOOTSTRAP (not supported by the emulator: refused).
    pub const BOOT: u8 = 0x03;
    /// SAFE-OPERATIONAL.
    pub const SAFE_OP: u8 = 0x04;
    /// OPERATIONAL.
    pub const OP: u8 = 0x08;
    /// Error indication (AL status) / error acknowledge (AL control).
    pub const ERROR: u16 = 0x0010;
}

/// AL status codes (ETG.1000.6 Table 11) the emulator reports.
pub mod al_code {
    /// No error.
    pub const NONE: u16 = 0x0000;
    /// Invalid requested state change.
    pub const INVALID_STATE_CHANGE: u16 = 0x0011;
    /// Unknown requested state.
    pub const UNKNOWN_STATE: u16 = 0x0012;
    /// Bootstrap not supported.
    pub const BOOT_NOT_SUPPORTED: u16 = 0x0013;
    /// Invalid mailbox configuration (PRE-OP).
    pub const INVALID_MAILBOX_CONFIG: u16 = 0x0016;
    /// Invalid sync manager configuration.
    pub const INVALID_SM_CONFIG: u16 = 0x0017;
    /// Sync manager watchdog.
    pub const SM_WATCHDOG: u16 = 0x001B;
    /// Invalid output configuration.
    pub const INVALID_OUTPUT_CONFIG: u16 = 0x001D;
    /// Invalid input configuration.
    pub const INVALID_INPUT_CONFIG: u16 = 0x001E;
    /// Invalid DC SYNC configuration.
    pub const INVALID_DC_SYNC_CONFIG: u16 = 0x0030;
}

/// Sync manager register layout (8 bytes from `SM_BASE + 8 n`).
pub mod sm {
    /// Offset of the physical start address (`u16`).
    pub const START: u16 = 0;
    /// Offset of the length in bytes (`u16`).
    pub const LENGTH: u16 = 2;
    /// Offset of the control byte.
    pub const CONTROL: u16 = 4;
    /// Offset of the status byte (read only).
    pub const STATUS: u16 = 5;
    /// Offset of the activate byte.
    pub const ACTIVATE: u16 = 6;
    /// Offset of the PDI control byte (read only from EtherCAT).
    pub const PDI_CONTROL: u16 = 7;
    /// Control: operation mode bits (0b10 = mailbox, 0b00 = 3-buffer).
    pub const CONTROL_MODE_MASK: u8 = 0b0000_0011;
    /// Control: mailbox mode.
    pub const CONTROL_MODE_MAILBOX: u8 = 0b0000_0010;
    /// Control: direction bits (0b01 = written by the MainDevice).
    pub const CONTROL_DIRECTION_MASK: u8 = 0b0000_1100;
    /// Control: direction "MainDevice writes".
    pub const CONTROL_DIRECTION_WRITE: u8 = 0b0000_0100;
    /// Control: the process data watchdog is triggered by writes to this sync manager.
    pub const CONTROL_WATCHDOG: u8 = 0b0100_0000;
    /// Status: mailbox full.
    pub const STATUS_MAILBOX_FULL: u8 = 0b0000_1000;
    /// Activate: sync manager enabled.
    pub const ACTIVATE_ENABLE: u8 = 0b0000_0001;
    /// PDI control: the application deactivated the sync manager.
    pub const PDI_DEACTIVATE: u8 = 0b0000_0001;
}
