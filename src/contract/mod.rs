//! The iceoryx2 contract between a drive (plant-sim or a real drive bridge) and the controller:
//! message types, service names and settings, and one endpoint per side.
//!
//! Only this module knows iceoryx2 message layouts. The newest state and the newest command
//! each live in a one-entry blackboard (single writer, lock-free, allocation-free reads and
//! writes); event services carry the wake-ups. Both processes derive their service names from
//! the robot name with [`service_names`] and request the settings of [`blackboard_settings`] /
//! [`event_settings`]; opening verifies the existing service against them and fails with a
//! typed [`ContractOpenError`]. The full contract (layouts, timing, handshake, fault bits) is
//! written down in `docs/contract.md`.
//!
//! - [`DriveDescription`]: what a drive announces about itself (clock, period, joints, limits,
//!   watchdog) once at start-up, before its first state.
//! - [`DriveEndpoint`]: plant side, publishes its [`DriveDescription`], writes [`JointState`],
//!   reads [`TorqueCommand`].
//! - [`ControllerEndpoint`]: controller side, reads the description and [`JointState`], writes
//!   [`TorqueCommand`].

mod controller_endpoint;
mod ctl;
mod ctl_service;
mod description;
mod drive_endpoint;
mod error;
mod logging;
mod messages;
mod node_counter;
mod services;

use core::time::Duration;

pub use controller_endpoint::{ControllerEndpoint, ControllerEndpointBuilder};
pub use ctl::{
    CtlCommand, CtlDecodeError, CtlOutcome, CtlRequest, CtlResponse, CtlSource, DecodedCtlRequest,
    CTL_TEXT_CAPACITY, CTL_VERSION,
};
pub use ctl_service::{ctl_call, ctl_settings, CtlServerPort, CtlServiceError, CtlSettings};
pub use description::{
    clock_code, DescriptionError, DriveClock, DriveDescription, DriveDescriptionBuilder,
    NameProblem, MAX_NAME_LEN, NAME_CAPACITY,
};
pub use drive_endpoint::{
    DriveEndpoint, DriveEndpointBuilder, DEFAULT_OPEN_ATTEMPTS, DEFAULT_RETRY_DELAY,
};
pub use error::{
    ContractOpenError, ContractReceiveError, ContractSendError, ContractWaitError, PortError,
    SettingsMismatch,
};
pub use logging::init_iceoryx2_logging;
pub use messages::{
    CommandMode, JointState, MessageError, StatusWord, TorqueCommand, CONTRACT_VERSION, MAX_DOF,
};
pub use node_counter::{create_node, guard_node_counter, node_counter_files};
pub use services::{
    blackboard_settings, check_writer_entry, cleanup_dead_nodes, event_settings, open_blackboard,
    open_event, open_or_create_blackboard, open_or_create_event, reader_entry, service_names,
    BlackboardService, BlackboardSettings, CleanupReport, ContractKey, EventService, EventSettings,
    ServiceNames, ENTRY_KEY, EVENT_ID_MAX, EVENT_PEER_DEAD, EVENT_SAMPLE_READY, MAX_READ_ATTEMPTS,
    MAX_ROBOT_NAME_LEN,
};

/// How an endpoint waits for the peer's next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitStrategy {
    /// Sleep in the iceoryx2 event listener until the peer notifies (default; no busy-spin).
    #[default]
    Events,
    /// Check for a sample, then sleep `interval`; for comparison and for peers that do not
    /// notify.
    Poll {
        /// Sleep between checks.
        interval: Duration,
    },
}

impl WaitStrategy {
    /// Sleeps for at most `left` until the peer may have written: in `listener` (events) or one
    /// poll interval. Returns the "notifier dead" events seen (iceoryx2 cleaned up a dead peer).
    pub(crate) fn sleep(
        self,
        listener: &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
        left: Duration,
    ) -> Result<u64, ContractWaitError> {
        match self {
            WaitStrategy::Events => {
                let mut dead = 0;
                listener.timed_wait(
                    |event| {
                        if event.id.as_value() == EVENT_PEER_DEAD {
                            dead += 1;
                        }
                    },
                    left,
                )?;
                Ok(dead)
            }
            WaitStrategy::Poll { interval } => {
                std::thread::sleep(interval.min(left));
                Ok(0)
            }
        }
    }
}

/// Current `CLOCK_MONOTONIC` time [ns], the time base of every `*_ns` field.
pub fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
