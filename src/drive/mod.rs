//! The plant side of the seam: the [`Drive`] trait a simulated arm or a real drive bridge
//! implements, the [`DriveServer`] that puts any `Drive` behind the iceoryx2 contract, and the
//! drive runner ([`run_drive`]) every drive process serves with.
//!
//! The server owns everything a drive must do the same way whatever the hardware: the start-up
//! handshake, the idle republication, the command watchdog, command validation (contract
//! version, dof, finiteness), torque clamping, the fault latch and the status bits. The runner
//! owns the process around it: the periodic loop or lockstep serving (per the drive's
//! described clock), RT set-up, the MCAP log, events, the status line and the stop flag. A
//! `Drive` only reads its state and applies a torque for one period. [`LocalDrive`] is the
//! server's logic without the endpoint, for `halc sim`. See `docs/contract.md`
//! for the protocol and `docs/drive-interface.md` for writing a new drive.
//! [`conformance::run`] checks any running drive against the contract.

pub mod bridge;
pub mod conformance;
pub mod runner;
mod server;
pub mod sim_arm;

pub use crate::record::FieldbusCycle;
pub use runner::{
    install_stop_signals, run_drive, DriveLog, RunnerError, RunnerOptions, RunnerReport,
    RunnerSummary, StopReason,
};
pub use server::{
    DriveServer, DriveServerError, DriveServerStats, LocalDrive, LockstepOutcome,
    REPUBLISH_INTERVAL_MS,
};
pub use sim_arm::{SimArm, SIM_FAULT_NON_FINITE_STATE};

/// A drive-internal fault (hardware, link, encoder, over-temperature, ...), by drive-specific
/// code: what a [`Drive`] method returns when it cannot do its job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("drive fault {code:#06x}")]
pub struct DriveFault {
    /// Drive-specific fault code, reported in [`DriveServerStats::last_drive_fault_code`].
    pub code: u32,
}

/// The timestamps of one drive cycle, passed to [`Drive::read`] and [`Drive::write`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleTime {
    /// The cycle's time, `CLOCK_MONOTONIC` [ns]: the free-running tick's wake-up or the
    /// lockstep command's arrival. It is the `stamp_ns` of the state published at the end of
    /// the cycle.
    pub now_ns: u64,
    /// The drive's period [ns] (from its description): how long a [`Drive::write`] holds.
    pub period_ns: u64,
}

/// One drive (simulated or real) as the [`DriveServer`] sees it: read -> (controller) -> write,
/// as in ros2_control, each returning a typed result.
///
/// All methods are called from the server's (real-time) thread and must not block, allocate
/// or log; I/O must be bounded (a read timeout). Slices have exactly [`Drive::dof`] entries.
/// Lifecycle: the server starts disabled, calls [`Drive::enable`] on the first accepted
/// `ENABLED` command, [`Drive::disable`] on torque-off, on any fault and on stop, and
/// [`Drive::fault_reset`] on `FAULT_RESET` while a fault is latched. An `Err` from any method
/// latches `DRIVE_FAULT` with its code and turns torque off; the server goes on calling
/// [`Drive::write`] with zero torque every period.
pub trait Drive {
    /// Number of joints, 1..=[`crate::contract::MAX_DOF`]; must equal the description's.
    fn dof(&self) -> usize;

    /// Writes the joint positions [rad] and velocities [rad/s] at `time.now_ns`; called before
    /// every published state (the handshake's repetitions included).
    fn read(&mut self, time: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault>;

    /// Applies `tau` [Nm] for one period from `time.now_ns`: a simulation advances by exactly
    /// `time.period_ns` (zero-order hold); hardware sets its torque output, held until the next
    /// call. `tau` is already validated and clamped; it is all zeros while the drive is
    /// disabled or faulted.
    fn write(&mut self, time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault>;

    /// Called before the first torque after being disabled. An error keeps the drive disabled.
    fn enable(&mut self) -> Result<(), DriveFault> {
        Ok(())
    }

    /// Called when torque goes off (torque-off command, fault, watchdog, stop): e.g. engage a
    /// brake. The server applies zero torque afterwards in any case.
    fn disable(&mut self) -> Result<(), DriveFault> {
        Ok(())
    }

    /// Called on a `FAULT_RESET` command while a fault is latched. An error keeps the fault.
    fn fault_reset(&mut self) -> Result<(), DriveFault> {
        Ok(())
    }

    /// A fieldbus drive's raw words of the last exchange, recorded with every period on
    /// `/plant/fieldbus`; `None` (the default) for a drive without one.
    fn fieldbus(&self) -> Option<&FieldbusCycle> {
        None
    }

    /// Writes what fault `code` (a [`DriveFault::code`] this drive returned) means, for the
    /// fault event and the log, e.g. which joint and which error code. Called on the serving
    /// thread: must not allocate (`out` is a fixed buffer). The default names the code.
    fn describe_fault(&self, code: u32, out: &mut dyn core::fmt::Write) -> core::fmt::Result {
        write!(out, "drive fault {code:#06x}")
    }
}
