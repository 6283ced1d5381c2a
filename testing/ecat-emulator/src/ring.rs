//! The ring of emulated SubDevices: every datagram of a frame passes each SubDevice in order,
//! which applies the addressing of its command (ETG.1000.4 section 5.4): auto-increment (the
//! SubDevice that sees position 0 is addressed; every SubDevice increments the address),
//! configured station address, broadcast (reads are ORed), logical (through the FMMUs), and
//! read-multiple-write (the addressed SubDevice reads, all others write). The working counter
//! grows by 1 per successful read or write and by 3 for a read-write.
//!
//! Time: the ring owns the arm ([`ArmModel`]) and integrates it in emulator time (the
//! monotonic clock of the emulator process) before every frame and at every idle tick of the
//! emulator loop (about 1 ms), in sub-steps of at most [`MAX_STEP_NS`], with the torques the
//! drives apply since their last process-data exchange (one exchange of latency, as in a real
//! drive). In DC synchronous operation a SYNC0 pulse handled late is integrated up to at its
//! nominal time with the old torques, the new ones from there (a zero-order hold on the SYNC0
//! grid). Before each interval the arm is told which joints' drives are in Operation enabled.

use crate::cia402::PowerState;
use crate::esc::{Esc, Logical};
use crate::frame::{self, Command, FrameError, DATAGRAM_HEADER_LEN};
use crate::joint::ArmModel;

/// Longest integration sub-step [ns].
pub const MAX_STEP_NS: u64 = 1_000_000;
/// Longest interval integrated at once [ns]; a longer gap (the emulator was stopped) is cut.
pub const MAX_GAP_NS: u64 = 100_000_000;

/// The `dt` [s] of an integration step of `ns` [ns]: the expression of halc's `SimArm`
/// (`period_ns as f64 / 1e9`), so that a 1 ms step is bit-identical there and here.
pub fn step_s(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// The arm does not fit the ring.
#[derive(Debug, thiserror::Error, Clone, Copy, PartialEq, Eq)]
#[error("an arm with {dof} joints cannot carry {drives} drives")]
pub struct RingArmError {
    /// Joints of the arm.
    pub dof: usize,
    /// Drives in the ring.
    pub drives: usize,
}

/// Frame statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RingCounters {
    /// Frames processed and sent back.
    pub frames: u64,
    /// Frames dropped as malformed.
    pub malformed: u64,
    /// Datagrams with a command code the emulator does not know (passed unchanged).
    pub unknown_commands: u64,
}

/// The SubDevices, in ring order, and the arm they move.
pub struct Ring {
    devices: Vec<Esc>,
    arm: Box<dyn ArmModel>,
    torques_nm: Vec<f64>,
    /// Per joint: its drive is in Operation enabled.
    enabled: Vec<bool>,
    last_advance_ns: Option<u64>,
    /// How many SubDevices the frames reach (all, unless the cable is cut).
    reachable: usize,
    counters: RingCounters,
}

impl std::fmt::Debug for Ring {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ring")
            .field("devices", &self.devices)
            .field("dof", &self.arm.dof())
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Ring {
    /// A ring of the given SubDevices (position 0 first); the drive at position `i` moves joint
    /// `i` of `arm`. The arm may have more joints than there are drives (a SubDevice missing):
    /// those joints get no torque.
    pub fn new(devices: Vec<Esc>, arm: Box<dyn ArmModel>) -> Result<Self, RingArmError> {
        let dof = arm.dof();
        if dof < devices.len() {
            return Err(RingArmError {
                dof,
                drives: devices.len(),
            });
        }
        let mut ring = Self {
            devices,
            arm,
            torques_nm: vec![0.0; dof],
            enabled: vec![false; dof],
            last_advance_ns: None,
            reachable: 0,
            counters: RingCounters::default(),
        };
        ring.reachable = ring.devices.len();
        ring.publish_joint_states();
        Ok(ring)
    }

    /// Time passes up to `now_ns`: SYNC0 pulses due in DC synchronous operation fire at their
    /// nominal times (the arm integrated up to there first), then the arm and every SubDevice
    /// advance to `now_ns`.
    fn run_until(&mut self, now_ns: u64) {
        let mut due: Vec<(u64, usize)> = (self.devices.iter().enumerate())
            .filter_map(|(i, d)| d.sync0_due_at(now_ns).map(|at| (at, i)))
            .collect();
        due.sort_unstable();
        for (at, i) in due {
            self.advance(at);
            self.devices[i].tick(now_ns);
        }
        self.advance(now_ns);
        for d in &mut self.devices {
            d.tick(now_ns);
        }
    }

    /// Integrates the arm up to `now_ns` with the torques the drives apply now.
    fn advance(&mut self, now_ns: u64) {
        if self.last_advance_ns.is_some_and(|last| now_ns < last) {
            return;
        }
        let Some(last) = self.last_advance_ns.replace(now_ns) else {
            return;
        };
        let mut remaining = now_ns.saturating_sub(last).min(MAX_GAP_NS);
        if remaining == 0 {
            return;
        }
        for (tau, d) in self.torques_nm.iter_mut().zip(&self.devices) {
            *tau = d.drive().joint_torque_nm();
        }
        for (i, enabled) in self.enabled.iter_mut().enumerate() {
            *enabled = self
                .devices
                .get(i)
                .is_some_and(|d| d.drive().power_state() == PowerState::OperationEnabled);
        }
        self.arm.set_drives_enabled(&self.enabled);
        while remaining > 0 {
            let step = remaining.min(MAX_STEP_NS);
            self.arm.step(&self.torques_nm, step_s(step));
            remaining -= step;
        }
        self.publish_joint_states();
    }

    fn publish_joint_states(&mut self) {
        for (i, d) in self.devices.iter_mut().enumerate() {
            let (q, qd) = (self.arm.position_rad(i), self.arm.velocity_rad_s(i));
            d.drive_mut().set_joint_state(q, qd);
        }
    }

    /// The SubDevices.
    pub fn devices(&self) -> &[Esc] {
        &self.devices
    }

    /// One SubDevice, mutable.
    pub fn device_mut(&mut self, position: usize) -> Option<&mut Esc> {
        self.devices.get_mut(position)
    }

    /// Pulls the cable in front of `position`: the SubDevices from there on no longer see
    /// frames (they keep running: their watchdogs expire), the one before it closes its port 1.
    /// `position` = the ring length reconnects everything.
    pub fn cut_before(&mut self, position: usize) {
        self.reachable = position.min(self.devices.len());
        let reachable = self.reachable;
        for (i, d) in self.devices.iter_mut().enumerate() {
            d.set_downstream_link(i + 1 < reachable);
        }
    }

    /// Emulator time [ns] until the next SYNC0 pulse of any SubDevice, if one is armed.
    pub fn next_sync0_in(&self, now_ns: u64) -> Option<u64> {
        self.devices
            .iter()
            .filter_map(|d| d.next_sync0_in(now_ns))
            .min()
    }

    /// How many SubDevices the frames reach.
    pub fn reachable(&self) -> usize {
        self.reachable
    }

    /// The counters.
    pub fn counters(&self) -> RingCounters {
        self.counters
    }

    /// Time passes without frames.
    pub fn tick(&mut self, now_ns: u64) {
        self.run_until(now_ns);
    }

    /// Processes a frame in place; on success it is the frame to send back. A malformed frame
    /// is counted and left as it was.
    pub fn process_frame(&mut self, frame: &mut [u8], now_ns: u64) -> Result<(), FrameError> {
        let layout = match frame::parse(frame) {
            Ok(l) => l,
            Err(e) => {
                self.counters.malformed += 1;
                return Err(e);
            }
        };
        self.run_until(now_ns);
        let reachable = self.reachable;
        for d in &mut self.devices[..reachable] {
            d.begin_frame(now_ns);
        }
        for &(at, len) in &layout.datagrams {
            let (header, rest) = frame[at..].split_at_mut(DATAGRAM_HEADER_LEN);
            let (data, tail) = rest.split_at_mut(len);
            let mut wkc = u16::from_le_bytes([tail[0], tail[1]]);
            self.datagram(header, data, &mut wkc);
            tail[..2].copy_from_slice(&wkc.to_le_bytes());
        }
        for d in &mut self.devices[..reachable] {
            d.end_frame();
        }
        // The first SubDevice sets the locally administered bit of the source address, which is
        // how a MainDevice tells its own frame from the one that went round the ring.
        frame[6] |= 0x02;
        self.counters.frames += 1;
        Ok(())
    }

    fn datagram(&mut self, header: &mut [u8], data: &mut [u8], wkc: &mut u16) {
        let devices = &mut self.devices[..self.reachable];
        let command = Command::from(header[0]);
        let mut adp = u16::from_le_bytes([header[2], header[3]]);
        let ado = u16::from_le_bytes([header[4], header[5]]);
        let logical = u32::from_le_bytes([header[2], header[3], header[4], header[5]]);
        let original = data.to_vec();
        match command {
            Command::Nop => {}
            Command::Unknown(_) => self.counters.unknown_commands += 1,
            Command::Aprd | Command::Apwr | Command::Aprw | Command::Armw => {
                let mut reader_done = false;
                for d in devices.iter_mut() {
                    let addressed = adp == 0;
                    adp = adp.wrapping_add(1);
                    if command == Command::Armw {
                        rmw(d, addressed, &mut reader_done, ado, data, wkc);
                    } else if addressed {
                        physical(d, command, ado, data, &original, wkc);
                    }
                }
                header[2..4].copy_from_slice(&adp.to_le_bytes());
            }
            Command::Fprd | Command::Fpwr | Command::Fprw | Command::Frmw => {
                let mut reader_done = false;
                for d in devices.iter_mut() {
                    let addressed = d.station_address() == adp;
                    if command == Command::Frmw {
                        rmw(d, addressed, &mut reader_done, ado, data, wkc);
                    } else if addressed {
                        physical(d, command, ado, data, &original, wkc);
                    }
                }
            }
            Command::Brd | Command::Bwr | Command::Brw => {
                if command != Command::Bwr {
                    // Reads are ORed into what the MainDevice sent.
                    for d in devices.iter_mut() {
                        let mut buf = vec![0u8; data.len()];
                        let read = d.read(ado, &mut buf);
                        let wrote = command == Command::Brw && d.write(ado, &original);
                        if read {
                            for (o, b) in data.iter_mut().zip(&buf) {
                                *o |= b;
                            }
                            *wkc = wkc.wrapping_add(1);
                        }
                        if wrote {
                            *wkc = wkc.wrapping_add(2);
                        }
                        adp = adp.wrapping_add(1);
                    }
                } else {
                    for d in devices.iter_mut() {
                        if d.write(ado, &original) {
                            *wkc = wkc.wrapping_add(1);
                        }
                        adp = adp.wrapping_add(1);
                    }
                }
                header[2..4].copy_from_slice(&adp.to_le_bytes());
            }
            Command::Lrd | Command::Lwr | Command::Lrw => {
                let kind = match command {
                    Command::Lrd => Logical::Read,
                    Command::Lwr => Logical::Write,
                    _ => Logical::ReadWrite,
                };
                for d in devices.iter_mut() {
                    let inc = d.logical(kind, logical, data);
                    *wkc = wkc.wrapping_add(inc);
                }
            }
        }
    }
}

/// An addressed physical read, write or read-write.
fn physical(
    d: &mut Esc,
    command: Command,
    ado: u16,
    data: &mut [u8],
    original: &[u8],
    wkc: &mut u16,
) {
    match command {
        Command::Aprd | Command::Fprd => {
            if d.read(ado, data) {
                *wkc = wkc.wrapping_add(1);
            }
        }
        Command::Apwr | Command::Fpwr => {
            if d.write(ado, original) {
                *wkc = wkc.wrapping_add(1);
            }
        }
        _ => {
            let mut buf = vec![0u8; data.len()];
            if d.read(ado, &mut buf) {
                data.copy_from_slice(&buf);
                *wkc = wkc.wrapping_add(1);
            }
            if d.write(ado, original) {
                *wkc = wkc.wrapping_add(2);
            }
        }
    }
}

/// Read multiple write: the addressed SubDevice reads, every other one writes what it carries.
fn rmw(
    d: &mut Esc,
    addressed: bool,
    reader_done: &mut bool,
    ado: u16,
    data: &mut [u8],
    wkc: &mut u16,
) {
    if addressed && !*reader_done {
        *reader_done = true;
        if d.read(ado, data) {
            *wkc = wkc.wrapping_add(1);
        }
    } else if d.write(ado, data) {
        *wkc = wkc.wrapping_add(1);
    }
}
