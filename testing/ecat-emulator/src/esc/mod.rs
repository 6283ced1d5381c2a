//! One emulated EtherCAT SubDevice controller (ESC) with its application (the drive).
//!
//! The ESC owns a flat memory (registers 0x0000-0x0FFF, 8 KiB of process RAM from 0x1000) and
//! applies the access rules of a real ESC on top: read-only registers, sync manager windows
//! (mailbox full/empty handshake on SM0/SM1, buffered process data on SM2/SM3), FMMU mapping of
//! logical datagrams, the SII interface, the AL state machine, DC time registers and the process
//! data watchdog. The frame is processed in three steps: [`Esc::begin_frame`] (time, inputs),
//! the datagram accesses, [`Esc::end_frame`] (AL requests, outputs, mailbox), like an ESC whose
//! application runs between two frames.

pub mod registers;

use crate::coe::{CoeServer, MailboxReply};
use crate::drive::Drive;
use crate::fmmu::Fmmu;
use crate::sii::{self, SiiImage};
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

    fn range(&self) -> std::ops::Range<usize> {
        usize::from(self.start)..usize::from(self.start) + usize::from(self.len)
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

    fn local_time(&self, now_ns: u64) -> u64 {
        now_ns.wrapping_add(self.clock_offset_ns)
    }

    fn has_downstream(&self) -> bool {
        self.downstream_link
    }

    /// Whether port 1 has a link to a next SubDevice (false: the loop closes here).
    pub fn set_downstream_link(&mut self, link: bool) {
        self.downstream_link = link;
        self.update_dl_status();
    }

    fn watchdog_timeout_ns(&self) -> Option<u64> {
        let divider = u64::from(get_u16(&self.mem, reg::WATCHDOG_DIVIDER));
        let time = u64::from(get_u16(&self.mem, reg::WATCHDOG_PROCESS_DATA));
        let sm2 = self.sync_manager(2);
        (time > 0 && sm2.control & sm::CONTROL_WATCHDOG != 0).then(|| (divider + 2) * 40 * time)
    }

    /// Time passes without a frame (the emulator's idle tick): the watchdog.
    pub fn tick(&mut self, now_ns: u64) {
        self.now_ns = now_ns;
        self.check_watchdog(now_ns);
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
            self.drive.write_outputs(&data, self.al_state == al::OP);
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

    fn refresh_inputs(&mut self) {
        let sm3 = self.sync_manager(3);
        if sm3.enabled && sm3.len > 0 && matches!(self.al_state, al::SAFE_OP | al::OP) {
            let mut buf = vec![0u8; usize::from(sm3.len)];
            self.drive.read_inputs(&mut buf);
            self.mem[sm3.range()].copy_from_slice(&buf);
        }
    }

    fn check_watchdog(&mut self, now_ns: u64) {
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

    fn restart_watchdog(&mut self) {
        self.watchdog_last_ns = self.now_ns;
        self.watchdog_expired = false;
        put_u16(&mut self.mem, reg::WATCHDOG_STATUS, 1);
    }

    fn set_al_status(&mut self, state: u8, error: bool, code: u16) {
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

    fn deactivated(&mut self, n: usize) {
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

    fn update_sii_status(&mut self, errors: u16) {
        // Read size 8 bytes (bit 6), two address bytes (bit 7), never busy.
        put_u16(&mut self.mem, reg::SII_CONTROL, 0x00c0 | errors);
    }

    /// The AL state machine (ETG.1000.6 section 6.4.1), on a write to AL control.
    fn al_control(&mut self, request: u16) {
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

    fn check_mailbox_sms(&self) -> Result<(), u16> {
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

    fn check_process_data_sms(&self) -> Result<(), u16> {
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
            0x0920..=0x092b | 0x0930..=0x0935 | 0x0980..=0x09af => true,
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
        for (i, byte) in out.iter_mut().enumerate() {
            *byte = self.mem.get(a + i).copied().unwrap_or(0);
        }
        if !counts {
            return false;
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

    fn sii_command(&mut self, control: u16) {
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

    fn latch_receive_times(&mut self) {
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

    fn system_time_written(&mut self, data: &[u8]) {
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
