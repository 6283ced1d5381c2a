//! The plant side of the seam: the [`Drive`] trait a simulated arm or a real drive bridge
//! implements, and the [`DriveServer`] that runs any `Drive` behind the iceoryx2 contract.
//!
//! The server owns everything a drive must do the same way whatever the hardware: the start-up
//! handshake, the command watchdog, command validation (contract version, dof, finiteness),
//! torque clamping, the fault latch and the status bits. A `Drive` only reads its state and
//! applies a torque for one period. See `docs/contract.md` for the protocol and
//! `docs/drive-interface.md` for writing a new drive. [`conformance::run`] checks any running
//! drive against the contract.

pub mod bridge;
pub mod conformance;
mod server;
pub mod sim_arm;

pub use server::{
    DriveServer, DriveServerConfig, DriveServerError, DriveServerStats, LockstepOutcome,
    DEFAULT_HANDSHAKE_INTERVAL_MS,
};
pub use sim_arm::{SimArm, SIM_FAULT_NON_FINITE_STATE};

/// A drive-internal fault (hardware, encoder, over-temperature, ...), by drive-specific code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveFault {
    /// Drive-specific fault code, reported in [`DriveServerStats::last_drive_fault_code`].
    pub code: u32,
}

/// One drive (simulated or real) as the [`DriveServer`] sees it.
///
/// All methods are called from the server's (real-time) thread and must not block, allocate
/// or log. Slices have exactly [`Drive::dof`] entries. Lifecycle: the server starts disabled,
/// calls [`Drive::enable`] on the first accepted `ENABLED` command, [`Drive::disable`] on
/// torque-off, on any fault and on stop, and [`Drive::fault_reset`] on `FAULT_RESET`.
pub trait Drive {
    /// Human-readable name for messages (e.g. `"sim-two-link"`).
    fn name(&self) -> &str;

    /// Number of joints, 1..=[`crate::contract::MAX_DOF`].
    fn dof(&self) -> usize;

    /// Writes the current joint positions [rad] and velocities [rad/s].
    fn read_state(&mut self, q: &mut [f64], qd: &mut [f64]);

    /// Applies `tau` [Nm] for one period of `period_ns`: a simulation advances by exactly one
    /// period (zero-order hold); hardware sets its torque output, held until the next call.
    /// `tau` is already validated and clamped; it is all zeros while the drive is disabled.
    fn apply_torque(&mut self, tau: &[f64], period_ns: u64);

    /// Called before the first torque after being disabled. An error keeps the drive disabled
    /// and latches `DRIVE_FAULT`.
    fn enable(&mut self) -> Result<(), DriveFault> {
        Ok(())
    }

    /// Called when torque goes off (torque-off command, fault, watchdog, stop): e.g. engage a
    /// brake. The server applies zero torque afterwards in any case.
    fn disable(&mut self) {}

    /// Called on a `FAULT_RESET` command while a fault is latched. An error keeps the fault.
    fn fault_reset(&mut self) -> Result<(), DriveFault> {
        Ok(())
    }

    /// A drive-internal fault, checked once per period. Latches `DRIVE_FAULT`.
    fn fault(&self) -> Option<DriveFault> {
        None
    }
}
