//! One emulated EtherCAT SubDevice controller (ESC) with its application (the drive).
//!
//! The ESC owns a flat memory (registers 0x0000-0x0FFF, 8 KiB of process RAM from 0x1000) and
//! applies the access rules of a real ESC on top: read-only registers, sync manager windows
//! (mailbox full/empty handshake on SM0/SM1, buffered process data on SM2/SM3), FMMU mapping of
//! logical datagrams, the SII interface, the AL state machine, DC time registers and the process
//! data watchdog. The frame is processed in three steps: [`Esc::begin_frame`] (time, inputs),
//! the datagram accesses, [`Esc::end_frame`] (AL requests, outputs, mailbox), like an ESC whose
//! application runs between two frames.
//!
//! Here: memory, access rules, FMMU mapping and the frame steps; [`registers`] the addresses;
//! `al_state` the AL state machine, `sii_access` the SII interface, `dc` the time registers,
//! `watchdog` the process data watchdog.

mod al_state;
mod dc;
pub mod registers;
mod sii_access;
mod watchdog;

use crate::coe::{CoeServer, MailboxReply};
use crate::drive::Drive;
use crate::fmmu::Fmmu;
use crate::sii::SiiImage;
use registers as reg;
use registers::{al, al_code, sm};
use std::collections::VecDeque;

/// Propagation delay per SubDevice hop the emulated ring reports in its DC receive times [ns].
pub const HOP_DELAY_NS: u64 = 150;
/// Replies queued for SM1 at most; more are dropped (the MainDevice is not reading).
const MAX_QUEUED_REPLIES: usize = 4;

/// A logical command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Logical {
    /// LRD.
    Read,
    /// LWR.
    Write,
    /// LRW.
    ReadWrite,
}

/// What the ESC reports about itself on the control channel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EscStatus {
    /// Ring position.
    pub position: u16,
    /// Configured station address.
    pub station_address: u16,
    /// AL status register (state and error bit).
    pub al_status: u16,
    /// AL status code.
    pub al_status_code: u16,
    /// CiA 402 statusword.
    pub statusword: u16,
    /// CiA 402 error code.
    pub error_code: u16,
    /// Position actual [counts].
    pub position_counts: i32,
    /// Torque actual [per mille].
    pub torque_permille: i16,
    /// Process data watchdog expirations.
    pub watchdog_expirations: u32,
    /// Malformed mailbox requests answered with a mailbox error.
    pub mailbox_errors: u64,
    /// SYNC0 pulses so far.
    pub sync0_events: u64,
    /// Mean lateness of the SYNC0 handling [ns].
    pub sync0_late_mean_ns: u64,
    /// Largest lateness of the SYNC0 handling [ns].
    pub sync0_late_max_ns: u64,
}

/// One emulated SubDevice.
pub struct Esc {
    position: u16,
    ring_len: u16,
    downstream_link: bool,
    mem: Vec<u8>,
    sii: SiiImage,
    drive: Drive,
    coe: CoeServer,
    al_state: u8,
    al_error: bool,
    al_request: Option<u16>,
    sm0_full: bool,
    sm1_full: bool,
    replies: VecDeque<Vec<u8>>,
    outputs_written: bool,
    /// Outputs written since the last SYNC0 pulse (DC synchronous mode only).
    pending_outputs: Option<Vec<u8>>,
    /// System time of the next SYNC0 pulse, when SYNC0 is active.
    sync0_next: Option<u64>,
    sync0_events: u64,
    sync0_late_max_ns: u64,
    sync0_late_sum_ns: u64,
    sync0_late_count: u64,
    watchdog_last_ns: u64,
    watchdog_expired: bool,
    watchdog_expirations: u32,
    now_ns: u64,
    clock_offset_ns: u64,
    mailbox_errors: u64,
}

impl std::fmt::Debug for Esc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Esc")
            .field("position", &self.position)
            .field("al_state", &self.al_state)
            .field("drive", &self.drive)
            .finish_non_exhaustive()
    }
}

fn get_u16(mem: &[u8], at: u16) -> u16 {
    let a = usize::from(at);
    u16::from_le_bytes([mem[a], mem[a + 1]])
}

fn put_u16(mem: &mut [u8], at: u16, v: u16) {
    let a = usize::from(at);
    mem[a..a + 2].copy_from_slice(&v.to_le_bytes());
}

fn get_u32(mem: &[u8], at: u16) -> u32 {
    let a = usize::from(at);
    u32::from_le_bytes([mem[a], mem[a + 1], mem[a + 2], mem[a + 3]])
}

fn put_u64(mem: &mut [u8], at: u16, v: u64) {
    let a = usize::from(at);
    mem[a..a + 8].copy_from_slice(&v.to_le_bytes());
}

fn get_u64(mem: &[u8], at: u16) -> u64 {
    let a = usize::from(at);
    u64::from_le_bytes(mem[a..a + 8].try_into().unwrap_or([0; 8]))
}

/// The sync manager register set `n`, decoded.
#[derive(Debug, Clone, Copy)]
struct SyncManager {
    start: u16,
    len: u16,
    control: u8,
    enabled: bool,
}

impl SyncManager {
    fn is_mailbox(&self) -> bool {
        self.control & sm::CONTROL_MODE_MASK == sm::CONTROL_MODE_MAILBOX
    }

    fn maindevice_writes(&self) -> bool {
        self.control & sm::CONTROL_DIRECTION_MASK == sm::CONTROL_DIRECTION_WRITE
    }

    fn overlaps(&self, addr: usize, len: usize) -> bool {
        let s = usize::from(self.start);
        self.len > 0 && addr < s + usize::from(self.len) && s < addr + len
    }

    fn covers_last_byte(&self, addr: usize, len: usize) -> bool {
        let last = usize::from(self.start) + usize::from(self.len) - 1;
        self.len > 0 && addr <= last && last < addr + len
    }

    /// The buffer in memory, clipped to the emulated memory (a MainDevice may configure a
    /// sync manager beyond it).
    fn range(&self) -> std::ops::Range<usize> {
        let start = usize::from(self.start).min(reg::MEMORY_SIZE);
        start..(usize::from(self.start) + usize::from(self.len)).min(reg::MEMORY_SIZE)
    }
}

impl Esc {
    /// A powered-up SubDevice at `position` in a ring of `ring_len`, in INIT.
    pub fn new(position: u16, ring_len: u16, drive: Drive, sii: SiiImage) -> Self {
        let mut mem = vec![0u8; reg::MEMORY_SIZE];
        // 0xEE: not the type code of a real ESC; ethercrab only counts SubDevices by it.
        mem[usize::from(reg::TYPE)] = 0xee;
        mem[usize::from(reg::REVISION)] = 0x01;
        put_u16(&mut mem, reg::BUILD, 0x0001);
        mem[usize::from(reg::FMMU_COUNT)] = reg::NUM_FMMUS as u8;
        mem[usize::from(reg::SM_COUNT)] = reg::NUM_SMS as u8;
        mem[usize::from(reg::RAM_SIZE)] = 8;
        // Ports 0 and 1 present (EBUS), 2 and 3 not implemented.
        mem[usize::from(reg::PORT_DESCRIPTOR)] = 0x0f;
        // DC supported with 64-bit system time; no FMMU bit operations.
        put_u16(&mut mem, reg::SUPPORT_FLAGS, 0x000c);
        put_u16(&mut mem, reg::STATION_ALIAS, sii.alias());
        // Watchdog defaults: divider 2498 (100 us), process data 1000 (100 ms).
        put_u16(&mut mem, reg::WATCHDOG_DIVIDER, 2498);
        put_u16(&mut mem, reg::WATCHDOG_PDI, 1000);
        put_u16(&mut mem, reg::WATCHDOG_PROCESS_DATA, 1000);
        let mut esc = Self {
            position,
            ring_len,
            downstream_link: position + 1 < ring_len,
            mem,
            sii,
            drive,
            coe: CoeServer::default(),
            al_state: al::INIT,
            al_error: false,
            al_request: None,
            sm0_full: false,
            sm1_full: false,
            replies: VecDeque::new(),
            outputs_written: false,
            pending_outputs: None,
            sync0_next: None,
            sync0_events: 0,
            sync0_late_max_ns: 0,
            sync0_late_sum_ns: 0,
            sync0_late_count: 0,
            watchdog_last_ns: 0,
            watchdog_expired: false,
            watchdog_expirations: 0,
            now_ns: 0,
            // Unsynchronised local clocks: each starts at its own arbitrary offset.
            clock_offset_ns: 1_000_000_007 * (u64::from(position) + 1),
            mailbox_errors: 0,
        };
        esc.set_al_status(al::INIT, false, al_code::NONE);
        esc.update_dl_status();
        esc.update_sii_status(0);
        esc
    }

    /// The drive behind this ESC.
    pub fn drive(&self) -> &Drive {
        &self.drive
    }

    /// The drive behind this ESC, mutable (control channel).
    pub fn drive_mut(&mut self) -> &mut Drive {
        &mut self.drive
    }

    /// Configured station address (0x0010).
    pub fn station_address(&self) -> u16 {
        get_u16(&self.mem, reg::STATION_ADDRESS)
    }

    /// The AL state (low nibble of 0x0130).
    pub fn al_state(&self) -> u8 {
        self.al_state
    }

    /// A snapshot for the control channel.
    pub fn status(&self) -> EscStatus {
        EscStatus {
            position: self.position,
            station_address: self.station_address(),
            al_status: get_u16(&self.mem, reg::AL_STATUS),
            al_status_code: get_u16(&self.mem, reg::AL_STATUS_CODE),
            statusword: self.drive.statusword(),
            error_code: self.drive.error_code(),
            position_counts: self.drive.position_counts(),
            torque_permille: self.drive.torque_actual_permille(),
            watchdog_expirations: self.watchdog_expirations,
            mailbox_errors: self.mailbox_errors,
            sync0_events: self.sync0_events,
            sync0_late_mean_ns: self
                .sync0_late_sum_ns
                .checked_div(self.sync0_late_count)
                .unwrap_or(0),
            sync0_late_max_ns: self.sync0_late_max_ns,
        }
    }

    fn sync_manager(&self, n: usize) -> SyncManager {
        let base = reg::SM_BASE + 8 * n as u16;
        let activate = self.mem[usize::from(base + sm::ACTIVATE)];
        let pdi = self.mem[usize::from(base + sm::PDI_CONTROL)];
        SyncManager {
            start: get_u16(&self.mem, base + sm::START),
            len: get_u16(&self.mem, base + sm::LENGTH),
            control: self.mem[usize::from(base + sm::CONTROL)],
            enabled: activate & sm::ACTIVATE_ENABLE != 0 && pdi & sm::PDI_DEACTIVATE == 0,
        }
    }

    fn fmmu(&self, n: usize) -> Fmmu {
        let a = usize::from(reg::FMMU_BASE) + 16 * n;
        let mut raw = [0u8; 16];
        raw.copy_from_slice(&self.mem[a..a + 16]);
        Fmmu::decode(&raw)
    }

    fn has_downstream(&self) -> bool {
        self.downstream_link
    }

    /// Whether port 1 has a link to a next SubDevice (false: the loop closes here).
    pub fn set_downstream_link(&mut self, link: bool) {
        self.downstream_link = link;
        self.update_dl_status();
    }

    /// Time passes without a frame (the emulator's idle tick): the watchdog, SYNC0.
    pub fn tick(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
        self.check_watchdog(now_ns);
        if self.check_sync0(now_ns) && self.dc_synchronous() {
            // The application runs on SYNC0: outputs written since the last pulse take effect,
            // inputs are sampled.
            if let Some(data) = self.pending_outputs.take() {
                self.drive.write_outputs(&data, self.al_state == al::OP);
            }
            self.sample_inputs();
        }
    }

    /// Whether the drive runs DC synchronous: SYNC0 active and sync mode 2 in 0x1C32:01.
    pub(super) fn dc_synchronous(&self) -> bool {
        self.sync0_next.is_some() && self.drive.dc_sync_mode()
    }

    /// A frame arrives at this SubDevice at `now_ns` (emulator time at the ring's entry).
    pub fn begin_frame(&mut self, now_ns: u64) {
        self.tick(now_ns);
        let arrival = self.local_time(now_ns + u64::from(self.position) * HOP_DELAY_NS);
        let offset = get_u64(&self.mem, reg::DC_SYSTEM_TIME_OFFSET);
        put_u64(
            &mut self.mem,
            reg::DC_SYSTEM_TIME,
            arrival.wrapping_add(offset),
        );
        self.refresh_inputs();
    }

    /// The frame has passed: the application takes AL requests, outputs and mailbox messages.
    pub fn end_frame(&mut self) {
        if let Some(request) = self.al_request.take() {
            self.al_control(request);
        }
        if self.outputs_written {
            self.outputs_written = false;
            let sm2 = self.sync_manager(2);
            let data = self.mem[sm2.range()].to_vec();
            if self.dc_synchronous() {
                self.pending_outputs = Some(data);
            } else {
                self.drive.write_outputs(&data, self.al_state == al::OP);
            }
        }
        if self.sm0_full {
            self.sm0_full = false;
            self.set_sm_status(0);
            let sm0 = self.sync_manager(0);
            let request = self.mem[sm0.range()].to_vec();
            let pre_op = self.al_state == al::PRE_OP;
            match self
                .coe
                .handle(&request, request.len(), &mut self.drive, pre_op)
            {
                MailboxReply::Message(m) => self.queue_reply(m),
                MailboxReply::Error(e, m) => {
                    self.mailbox_errors += 1;
                    tracing::debug!(position = self.position, error = %e, "mailbox request refused");
                    self.queue_reply(m);
                }
                MailboxReply::None => {}
            }
        }
        self.fill_read_mailbox();
        self.refresh_inputs();
    }

    fn queue_reply(&mut self, message: Vec<u8>) {
        if self.replies.len() < MAX_QUEUED_REPLIES {
            self.replies.push_back(message);
        }
    }

    fn fill_read_mailbox(&mut self) {
        let sm1 = self.sync_manager(1);
        if self.sm1_full || !sm1.enabled || !sm1.is_mailbox() {
            return;
        }
        let Some(reply) = self.replies.pop_front() else {
            return;
        };
        let area = &mut self.mem[sm1.range()];
        area.fill(0);
        let n = reply.len().min(area.len());
        area[..n].copy_from_slice(&reply[..n]);
        self.sm1_full = true;
        self.set_sm_status(1);
    }

    /// Free run: inputs follow the drive at every frame. DC synchronous: at SYNC0 only.
    fn refresh_inputs(&mut self) {
        if !self.dc_synchronous() {
            self.sample_inputs();
        }
    }

    fn sample_inputs(&mut self) {
        let sm3 = self.sync_manager(3);
        if sm3.enabled && sm3.len > 0 && matches!(self.al_state, al::SAFE_OP | al::OP) {
            self.drive.read_inputs(&mut self.mem[sm3.range()]);
        }
    }

    fn set_sm_status(&mut self, n: usize) {
        let full = match n {
            0 => self.sm0_full,
            1 => self.sm1_full,
            _ => false,
        };
        let at = usize::from(reg::SM_BASE + 8 * n as u16 + sm::STATUS);
        self.mem[at] = if full { sm::STATUS_MAILBOX_FULL } else { 0 };
    }

    fn update_dl_status(&mut self) {
        let down = self.has_downstream();
        let mut v: u16 = 0b11; // PDI operational, PDI watchdog ok
        v |= 1 << 4; // link port 0
        v |= 1 << 9; // communication on port 0, loop open
        if down {
            v |= 1 << 5 | 1 << 11; // link and communication on port 1, loop open
        } else {
            v |= 1 << 10; // port 1 loop closed
        }
        v |= 1 << 12 | 1 << 14; // ports 2 and 3 closed
        put_u16(&mut self.mem, reg::DL_STATUS, v);
    }

    /// Whether the MainDevice may write the byte at `a` (the state before the write).
    fn writable(&self, a: usize) -> bool {
        let Ok(a16) = u16::try_from(a) else {
            return false;
        };
        match a16 {
            0x0010..=0x0011 | 0x0100..=0x0103 | 0x0120..=0x0121 => true,
            0x0400..=0x0401 | 0x0410..=0x0411 | 0x0420..=0x0421 => true,
            0x0500 | 0x0504..=0x050f => true,
            0x0600..=0x06ff => a < usize::from(reg::FMMU_BASE) + 16 * reg::NUM_FMMUS,
            0x0800..=0x087f => {
                let n = (a - usize::from(reg::SM_BASE)) / 8;
                let offset = ((a - usize::from(reg::SM_BASE)) % 8) as u16;
                if n >= reg::NUM_SMS {
                    return false;
                }
                let activate = self.mem[usize::from(reg::SM_BASE) + 8 * n + 6];
                match offset {
                    sm::ACTIVATE => true,
                    sm::STATUS | sm::PDI_CONTROL => false,
                    // Start, length, control: only while the sync manager is disabled.
                    _ => activate & sm::ACTIVATE_ENABLE == 0,
                }
            }
            0x0920..=0x092f | 0x0930..=0x0935 | 0x0980..=0x09af => true,
            0x1000.. => a < reg::MEMORY_SIZE,
            _ => false,
        }
    }

    /// A physical read of `out.len()` bytes at `addr`. Returns whether the access counts (the
    /// working counter); bytes outside memory read as zero.
    pub fn read(&mut self, addr: u16, out: &mut [u8]) -> bool {
        let a = usize::from(addr);
        let len = out.len();
        let mut counts = true;
        let mut consumed_mailbox = false;
        for n in 0..reg::NUM_SMS {
            let s = self.sync_manager(n);
            if !s.enabled || !s.overlaps(a, len) {
                continue;
            }
            if s.maindevice_writes() {
                // Reading a buffer the MainDevice writes is not served.
                counts = false;
            } else if s.is_mailbox() {
                if !self.sm1_full {
                    counts = false;
                } else if s.covers_last_byte(a, len) {
                    consumed_mailbox = true;
                }
            }
        }
        if !counts {
            // Not served: the datagram keeps what it carried.
            return false;
        }
        for (i, byte) in out.iter_mut().enumerate() {
            *byte = self.mem.get(a + i).copied().unwrap_or(0);
        }
        if consumed_mailbox {
            self.sm1_full = false;
            self.set_sm_status(1);
        }
        true
    }

    /// A physical write of `data` at `addr`. Returns whether the access counts.
    pub fn write(&mut self, addr: u16, data: &[u8]) -> bool {
        let a = usize::from(addr);
        let len = data.len();
        let mut fills_mailbox = false;
        let mut fills_outputs = false;
        for n in 0..reg::NUM_SMS {
            let s = self.sync_manager(n);
            if !s.enabled || !s.overlaps(a, len) {
                continue;
            }
            if !s.maindevice_writes() || (s.is_mailbox() && self.sm0_full) {
                // A read buffer, or a full write mailbox: the write is not taken.
                return false;
            }
            if s.covers_last_byte(a, len) {
                if s.is_mailbox() {
                    fills_mailbox = true;
                } else {
                    fills_outputs = true;
                }
            }
        }
        let writable: Vec<bool> = (0..len).map(|i| self.writable(a + i)).collect();
        for (i, (&byte, ok)) in data.iter().zip(writable).enumerate() {
            if ok {
                self.mem[a + i] = byte;
            }
        }
        let touches = |start: u16, n: usize| {
            let s = usize::from(start);
            a < s + n && s < a + len
        };
        if touches(reg::AL_CONTROL, 2) {
            self.al_request = Some(get_u16(&self.mem, reg::AL_CONTROL));
        }
        if touches(reg::SII_CONFIG, 1) {
            // Bit 0: PDI owns the SII; bit 1 (force EtherCAT access) is a command, not stored.
            let at = usize::from(reg::SII_CONFIG);
            self.mem[at] &= 0x01;
        }
        if touches(reg::SII_CONTROL + 1, 1) {
            let offset = usize::from(reg::SII_CONTROL).saturating_sub(a);
            let lo = if a <= usize::from(reg::SII_CONTROL) {
                data.get(offset).copied().unwrap_or(0)
            } else {
                0
            };
            let hi = data
                .get(usize::from(reg::SII_CONTROL + 1) - a)
                .copied()
                .unwrap_or(0);
            self.sii_command(u16::from_le_bytes([lo, hi]));
        }
        if touches(reg::DC_TIME_PORT0, 4) {
            self.latch_receive_times();
        }
        if touches(reg::DC_SYSTEM_TIME, 8) && a == usize::from(reg::DC_SYSTEM_TIME) && len >= 4 {
            self.system_time_written(data);
        }
        if touches(reg::DC_SYNC_ACTIVE, 1)
            || touches(reg::DC_SYNC0_CYCLE, 4)
            || touches(reg::DC_SYNC_START_TIME, 8)
        {
            self.sync0_configure();
        }
        if fills_mailbox {
            self.sm0_full = true;
            self.set_sm_status(0);
        }
        if fills_outputs {
            self.outputs_written = true;
            self.restart_watchdog();
        }
        true
    }

    /// A logical access: the FMMUs map the datagram onto this ESC's memory. Returns the working
    /// counter increment (LRD/LWR +1; LRW +1 read, +2 write).
    pub fn logical(&mut self, command: Logical, address: u32, data: &mut [u8]) -> u16 {
        let original = data.to_vec();
        let mut read_hit = false;
        let mut write_hit = false;
        for n in 0..reg::NUM_FMMUS {
            let f = self.fmmu(n);
            let Some(o) = f.overlap(address, data.len()) else {
                continue;
            };
            let window = o.data_offset..o.data_offset + o.len;
            if f.read && command != Logical::Write {
                let mut buf = vec![0u8; o.len];
                if self.read(o.physical, &mut buf) {
                    data[window.clone()].copy_from_slice(&buf);
                    read_hit = true;
                }
            }
            if f.write && command != Logical::Read && self.write(o.physical, &original[window]) {
                write_hit = true;
            }
        }
        match command {
            Logical::Read => u16::from(read_hit),
            Logical::Write => u16::from(write_hit),
            Logical::ReadWrite => u16::from(read_hit) + 2 * u16::from(write_hit),
        }
    }
}

#[cfg(test)]
mod tests;
