//! The emulator process: configuration, the ring it builds, and the loop that answers frames on
//! the raw socket, ticks the SubDevices about every millisecond and serves the control channel.

use crate::control::ControlCommand;
use crate::drive::{Drive, DriveConfig, DriveConfigError};
use crate::esc::Esc;
use crate::halc_arm::{HalcArm, HalcArmError};
use crate::joint::{ArmModel, IndependentJoints, JointParamsError};
use crate::ring::{Ring, RingArmError, RingCounters};
use crate::sii::{self, SiiIdentity, SiiImage};
use crate::socket::{RawSocket, SocketIoError, SocketOpenError};
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Idle tick of the loop: joints and watchdogs advance at least this often.
pub const TICK: Duration = Duration::from_millis(1);

/// The arm the drives move.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ArmChoice {
    /// [`IndependentJoints`] with [`EmulatorConfig::inertia_kg_m2`] and
    /// [`EmulatorConfig::damping_nm_s_rad`], one joint per SubDevice.
    #[default]
    Independent,
    /// halc's simulated arm of this config ([`HalcArm`]), `config.dof()` joints.
    Halc(Box<halc::config::Config>),
}

/// What the emulator emulates.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Network interface (one end of the veth pair).
    pub interface: String,
    /// Number of SubDevices in the ring.
    pub subdevices: u16,
    /// Scaling of every drive.
    pub drive: DriveConfig,
    /// Joint inertia [kg m^2].
    pub inertia_kg_m2: f64,
    /// Joint viscous friction [Nm s/rad].
    pub damping_nm_s_rad: f64,
    /// The arm.
    pub arm: ArmChoice,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            interface: String::new(),
            subdevices: 2,
            drive: DriveConfig::default(),
            inertia_kg_m2: 0.05,
            damping_nm_s_rad: 0.1,
            arm: ArmChoice::Independent,
        }
    }
}

/// The ring could not be built from the configuration.
#[derive(Debug, thiserror::Error)]
pub enum BuildRingError {
    /// Zero SubDevices.
    #[error("the ring needs at least one SubDevice")]
    NoSubDevices,
    /// Bad scaling.
    #[error("bad drive configuration")]
    Drive(#[from] DriveConfigError),
    /// Bad joint parameters.
    #[error("bad joint parameters")]
    Joint(#[from] JointParamsError),
    /// halc's arm could not be built.
    #[error("cannot build halc's arm")]
    HalcArm(#[from] HalcArmError),
    /// The arm has fewer joints than the ring has drives.
    #[error("the arm does not fit the ring")]
    Arm(#[from] RingArmError),
}

/// Builds the ring of emulated drives (serial number = position + 1) on the chosen arm.
pub fn build_ring(config: &EmulatorConfig) -> Result<Ring, BuildRingError> {
    if config.subdevices == 0 {
        return Err(BuildRingError::NoSubDevices);
    }
    config.drive.validate()?;
    let mut devices = Vec::with_capacity(usize::from(config.subdevices));
    for position in 0..config.subdevices {
        let serial = u32::from(position) + 1;
        let drive = Drive::new(config.drive.clone(), serial);
        let identity = SiiIdentity {
            vendor_id: sii::VENDOR_ID,
            product_code: sii::PRODUCT_CODE,
            revision: sii::REVISION,
            serial,
        };
        devices.push(Esc::new(
            position,
            config.subdevices,
            drive,
            SiiImage::servo_drive(identity, 0),
        ));
    }
    let arm: Box<dyn ArmModel> = match &config.arm {
        ArmChoice::Independent => Box::new(IndependentJoints::new(
            devices.len(),
            config.inertia_kg_m2,
            config.damping_nm_s_rad,
        )?),
        ArmChoice::Halc(halc_config) => Box::new(HalcArm::from_config(halc_config)?),
    };
    Ok(Ring::new(devices, arm)?)
}

/// The emulator stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Bad configuration.
    #[error("cannot build the ring")]
    Build(#[from] BuildRingError),
    /// The socket could not be opened.
    #[error("cannot open the interface")]
    Open(#[from] SocketOpenError),
    /// Waiting on the socket failed (errors sending or receiving are not fatal).
    #[error("raw socket I/O failed")]
    Io(#[from] SocketIoError),
}

/// Socket errors while running: counted, logged once per outage, never fatal.
#[derive(Debug, Default)]
struct LinkErrors {
    count: u64,
    in_outage: bool,
}

impl LinkErrors {
    fn failed(&mut self, error: &SocketIoError) {
        self.count += 1;
        if !self.in_outage {
            self.in_outage = true;
            let mut chain = error.to_string();
            if let Some(source) = std::error::Error::source(error) {
                chain.push_str(&format!(": {source}"));
            }
            tracing::warn!(error = %chain, "link error; SubDevices keep running");
        }
    }

    fn ok(&mut self) {
        if self.in_outage {
            self.in_outage = false;
            tracing::info!(errors = self.count, "link back");
        }
    }
}

/// Executes one control command; `out` gets the answer lines. Returns false on `quit`.
pub fn execute(
    ring: &mut Ring,
    command: ControlCommand,
    out: &mut impl Write,
) -> std::io::Result<bool> {
    match command {
        ControlCommand::Fault { position, code } => match ring.device_mut(position) {
            Some(d) => {
                d.drive_mut().trigger_fault(code);
                tracing::info!(
                    position,
                    code = format_args!("{code:#06x}"),
                    "fault triggered"
                );
                writeln!(out, "ok")?;
            }
            None => writeln!(out, "error no SubDevice at position {position}")?,
        },
        ControlCommand::Status => {
            for d in ring.devices() {
                let s = d.status();
                writeln!(
                    out,
                    "status position={} address={:#06x} al_status={:#06x} al_code={:#06x} statusword={:#06x} error_code={:#06x} position_counts={} torque_permille={} watchdog_expirations={} mailbox_errors={} sync0_events={} sync0_late_mean_ns={} sync0_late_max_ns={}",
                    s.position,
                    s.station_address,
                    s.al_status,
                    s.al_status_code,
                    s.statusword,
                    s.error_code,
                    s.position_counts,
                    s.torque_permille,
                    s.watchdog_expirations,
                    s.mailbox_errors,
                    s.sync0_events,
                    s.sync0_late_mean_ns,
                    s.sync0_late_max_ns
                )?;
            }
            let c = ring.counters();
            writeln!(
                out,
                "ok frames={} malformed={} unknown_commands={}",
                c.frames, c.malformed, c.unknown_commands
            )?;
        }
        ControlCommand::Cut { position } => {
            if position < ring.devices().len() {
                ring.cut_before(position);
                tracing::info!(position, "ring cut");
                writeln!(out, "ok")?;
            } else {
                writeln!(out, "error no SubDevice at position {position}")?;
            }
        }
        ControlCommand::Reconnect => {
            let n = ring.devices().len();
            ring.cut_before(n);
            tracing::info!("ring reconnected");
            writeln!(out, "ok")?;
        }
        ControlCommand::Quit => {
            writeln!(out, "ok")?;
            return Ok(false);
        }
    }
    out.flush()?;
    Ok(true)
}

/// One control command from a program that runs the emulator in a thread, with the sender its
/// answer lines go to.
#[derive(Debug)]
pub struct ControlRequest {
    /// The command.
    pub command: ControlCommand,
    /// Receives the answer lines (as on stdout, last one `ok ...` or `error ...`).
    pub reply: std::sync::mpsc::Sender<Vec<String>>,
}

/// Where the control commands come from.
#[derive(Debug)]
pub enum ControlSource {
    /// Lines on standard input, answers (and the `ready` line) on standard output: the binary.
    Stdin,
    /// A channel, for a test that runs [`run`] in a thread (one that has joined the network
    /// namespace). The first answer also says the socket is open.
    Channel(std::sync::mpsc::Receiver<ControlRequest>),
}

/// Runs until `stop` is set, `quit` arrives or polling the socket fails. With
/// [`ControlSource::Stdin`] it prints `ready <interface> <n>` on stdout once the socket is open.
pub fn run(
    config: &EmulatorConfig,
    stop: &AtomicBool,
    control: ControlSource,
) -> Result<RingCounters, RunError> {
    let mut ring = build_ring(config)?;
    let socket = RawSocket::open(&config.interface)?;
    // The default 50 us timer slack would make every SYNC0 wake-up that much late.
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument and only affects this thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    let start = Instant::now();
    let now_ns = || start.elapsed().as_nanos() as u64;
    let mut stdout = std::io::stdout();
    let (mut stdin_open, channel) = match control {
        ControlSource::Stdin => {
            // A closed stdout (nobody listens) must not stop the emulator.
            let _ = writeln!(stdout, "ready {} {}", config.interface, config.subdevices);
            let _ = stdout.flush();
            (true, None)
        }
        ControlSource::Channel(rx) => (false, Some(rx)),
    };
    tracing::info!(interface = %config.interface, subdevices = config.subdevices, "emulating");

    let mut link = LinkErrors::default();
    let mut line_buf = Vec::new();
    let mut frame = vec![0u8; 9216];
    while !stop.load(Ordering::Relaxed) {
        // Wake for the next SYNC0 pulse if it comes before the idle tick.
        let timeout = ring
            .next_sync0_in(now_ns())
            .map_or(TICK, |ns| TICK.min(Duration::from_nanos(ns)));
        let (frame_ready, stdin_ready) = socket.wait(stdin_open.then_some(0), timeout)?;
        ring.tick(now_ns());
        if frame_ready {
            loop {
                match socket.receive(&mut frame) {
                    Ok(Some(n)) => {
                        link.ok();
                        match ring.process_frame(&mut frame[..n], now_ns()) {
                            Ok(()) => {
                                if let Err(e) = socket.send(&frame[..n]) {
                                    link.failed(&e);
                                }
                            }
                            Err(e) => tracing::debug!(error = %e, "malformed frame dropped"),
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        // Link down (ENETDOWN) and the like: the drives keep running on their
                        // own (their watchdogs expire); the socket works again once it is up.
                        link.failed(&e);
                        std::thread::sleep(TICK);
                        break;
                    }
                }
            }
        }
        if let Some(rx) = &channel {
            while let Ok(request) = rx.try_recv() {
                let mut out = Vec::new();
                let keep_going = execute(&mut ring, request.command, &mut out).unwrap_or(true);
                let lines = String::from_utf8_lossy(&out)
                    .lines()
                    .map(str::to_string)
                    .collect();
                // The requester may have given up waiting; nothing to do then.
                let _ = request.reply.send(lines);
                if !keep_going {
                    return Ok(ring.counters());
                }
            }
        }
        if stdin_ready {
            let mut chunk = [0u8; 512];
            // SAFETY: `chunk` is valid for its length across the call; fd 0 is stdin.
            let n = unsafe { libc::read(0, chunk.as_mut_ptr().cast(), chunk.len()) };
            if n <= 0 {
                stdin_open = false;
                continue;
            }
            line_buf.extend_from_slice(&chunk[..n as usize]);
            while let Some(end) = line_buf.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = line_buf.drain(..=end).collect();
                let line = String::from_utf8_lossy(&line);
                let keep_going = match line.trim().parse::<ControlCommand>() {
                    Ok(command) => execute(&mut ring, command, &mut stdout).unwrap_or(true),
                    Err(e) => {
                        let _ = writeln!(stdout, "error {e}");
                        let _ = stdout.flush();
                        true
                    }
                };
                if !keep_going {
                    return Ok(ring.counters());
                }
            }
        }
    }
    Ok(ring.counters())
}
