//! The typed errors of the contract: one flat enum per operation (open, send, receive, wait).
//!
//! Open errors carry the service or robot name (they happen once, off the real-time path, and
//! must name what failed). The per-cycle errors carry only `Copy` values so that returning them
//! never allocates.

use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::reader::ReaderCreateError;
use iceoryx2::port::writer::{EntryHandleMutError, WriterCreateError};
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};

use super::description::DescriptionError;
use super::messages::MessageError;

/// Why an endpoint (or one of its services) could not be opened or created.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContractOpenError {
    /// The robot name cannot be used in a service name.
    #[error("invalid robot name {robot:?}: {reason}")]
    InvalidRobotName {
        /// The name as given.
        robot: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node: {source}")]
    NodeCreation {
        /// The iceoryx2 failure.
        source: NodeCreationFailure,
    },
    /// The iceoryx2 node counter in `/dev/shm` belongs to another user, who can rewrite it at
    /// any time (see `contract::node_counter`).
    #[error(
        "the iceoryx2 node counter {path} belongs to uid {owner}, not to this user (uid {me}): \
         another local user can corrupt it at any time, so halc does not use it; have its owner \
         or root remove it while no iceoryx2 process runs, or give halc a private iceoryx2 \
         `global.prefix` (docs/fault-model.md, Other local users)"
    )]
    NodeCounterForeign {
        /// The counter file.
        path: std::path::PathBuf,
        /// Its owner's uid.
        owner: u32,
        /// Our effective uid.
        me: u32,
    },
    /// Our iceoryx2 node counter could not be made private or, corrupted, removed.
    #[error("the iceoryx2 node counter {path}: {reason}")]
    NodeCounterRepair {
        /// The counter file.
        path: std::path::PathBuf,
        /// What failed.
        reason: String,
    },
    /// The node list could not be read while cleaning up dead nodes (typically: the iceoryx2
    /// directory `/tmp/iceoryx2` belongs to another user).
    #[error(
        "cannot list iceoryx2 nodes (is the iceoryx2 directory owned by another user?): {source}"
    )]
    NodeList {
        /// The iceoryx2 failure.
        source: NodeListFailure,
    },
    /// The service does not exist (the drive is not running yet).
    #[error("service '{service}' not found: is the drive for this robot running?")]
    ServiceNotFound {
        /// Service name.
        service: String,
    },
    /// `wait_for_drive` gave up.
    #[error("no drive for robot '{robot}' appeared within {waited_ms} ms (start plant-sim or the drive bridge first)")]
    DriveNotFound {
        /// Robot name.
        robot: String,
        /// How long it waited [ms].
        waited_ms: u64,
    },
    /// The drive's services exist but its description does not, after `wait_for_drive`'s
    /// timeout: the drive does not publish one before its first state. (A single `open` of a
    /// drive caught in the middle of its start reports `ServiceNotFound` for the description.)
    #[error(
        "the drive of robot '{robot}' created its services but no drive description \
         (halc/{robot}/drive_description) within {waited_ms} ms: a drive publishes its \
         description before its first state (docs/contract.md)"
    )]
    NoDescription {
        /// Robot name.
        robot: String,
        /// How long it waited [ms].
        waited_ms: u64,
    },
    /// The description given to [`super::DriveEndpoint`] is invalid.
    #[error("invalid drive description for robot '{robot}': {source}")]
    InvalidDescription {
        /// Robot name.
        robot: String,
        /// What is wrong, naming the field.
        source: DescriptionError,
    },
    /// The existing service carries another message type, size or alignment: the peer was built
    /// against another contract version.
    #[error("service '{service}' exists with another message type than '{expected_type}': the peer uses another contract version")]
    ContractMismatch {
        /// Service name.
        service: String,
        /// The type name this side requires.
        expected_type: &'static str,
    },
    /// The existing service was created with other settings than [`super::blackboard_settings`] or
    /// [`super::event_settings`] give.
    #[error("service '{service}' has incompatible settings: {reason}")]
    IncompatibleSettings {
        /// Service name.
        service: String,
        /// Which setting differs.
        #[source]
        reason: SettingsMismatch,
    },
    /// The service's files belong to another user or are not accessible.
    #[error("insufficient permissions to open service '{service}' (it belongs to another user?)")]
    InsufficientPermissions {
        /// Service name.
        service: String,
    },
    /// A killed writer still holds the write handle of the blackboard entry. iceoryx2 releases
    /// it only when the service is removed, i.e. when no process keeps the service open.
    #[error("the entry of '{service}' is still held by a killed writer: stop every process using this robot (controller, recorder, conformance) and start again")]
    StaleWriterEntry {
        /// Service name.
        service: String,
    },
    /// A live drive already publishes joint states for this robot.
    #[error("another drive is already running for robot '{robot}'{}", pid_suffix(*pid))]
    DriveAlreadyRunning {
        /// Robot name.
        robot: String,
        /// Process id of the other drive, if readable.
        pid: Option<i32>,
    },
    /// A live controller already publishes torque commands for this robot.
    #[error("another controller is already running for robot '{robot}'{}", pid_suffix(*pid))]
    ControllerAlreadyRunning {
        /// Robot name.
        robot: String,
        /// Process id of the other controller, if readable.
        pid: Option<i32>,
    },
    /// A dead peer still holds the publisher slot and could not be cleaned up in time.
    #[error("a dead process still holds the publisher of '{service}' after {attempts} clean-up attempts")]
    DeadPeerNotCleanedUp {
        /// Service name.
        service: String,
        /// Number of open attempts made.
        attempts: u32,
    },
    /// Any other iceoryx2 failure while opening a blackboard service.
    #[error("cannot open blackboard service '{service}': {source}")]
    BlackboardOpen {
        /// Service name.
        service: String,
        /// The iceoryx2 failure.
        source: BlackboardOpenError,
    },
    /// Any other iceoryx2 failure while creating a blackboard service.
    #[error("cannot create blackboard service '{service}': {source}")]
    BlackboardCreate {
        /// Service name.
        service: String,
        /// The iceoryx2 failure.
        source: BlackboardCreateError,
    },
    /// Any other iceoryx2 failure while opening or creating an event service.
    #[error("cannot open or create event service '{service}': {source}")]
    Event {
        /// Service name.
        service: String,
        /// The iceoryx2 failure.
        source: EventOpenOrCreateError,
    },
    /// A port (reader, writer, notifier, listener) could not be created.
    #[error("cannot create the {port} port of '{service}': {source}")]
    PortCreation {
        /// Service name.
        service: String,
        /// Port kind.
        port: &'static str,
        /// The iceoryx2 failure.
        source: PortError,
    },
}

/// The iceoryx2 failure behind [`ContractOpenError::PortCreation`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PortError {
    /// A blackboard reader.
    #[error(transparent)]
    Reader(#[from] ReaderCreateError),
    /// A blackboard writer.
    #[error(transparent)]
    Writer(#[from] WriterCreateError),
    /// The write handle of a blackboard entry.
    #[error(transparent)]
    Entry(#[from] EntryHandleMutError),
    /// The first read of a blackboard entry.
    #[error(transparent)]
    Read(#[from] ContractReceiveError),
    /// An event listener.
    #[error(transparent)]
    Listener(#[from] ListenerCreateError),
    /// An event notifier.
    #[error(transparent)]
    Notifier(#[from] NotifierCreateError),
}

/// How an existing service's settings differ from the contract's.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingsMismatch {
    /// iceoryx2 refused to open the blackboard with the contract's settings.
    #[error("{0}")]
    Blackboard(BlackboardOpenError),
    /// iceoryx2 refused to open the event service with the contract's settings.
    #[error("{0}")]
    Event(EventOpenError),
    /// The service opened, but its settings are not the contract's.
    #[error("existing {have}, required {want}")]
    Differs {
        /// The service's settings.
        have: String,
        /// The contract's.
        want: String,
    },
}

fn pid_suffix(pid: Option<i32>) -> String {
    match pid {
        Some(pid) => format!(" (pid {pid})"),
        None => String::new(),
    }
}

/// Why a message could not be sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ContractSendError {
    /// The message is invalid (checked before sending).
    #[error("invalid message: {0}")]
    InvalidMessage(#[source] MessageError),
    /// The write handle of the blackboard entry could not be taken (only if a killed writer
    /// left it taken; checked at open).
    #[error("blackboard write failed: {0}")]
    Write(#[source] EntryHandleMutError),
    /// The wake-up event could not be sent.
    #[error("notify failed: {0}")]
    Notify(#[source] NotifierNotifyError),
}

/// Why the newest sample could not be received.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ContractReceiveError {
    /// The writer updated the entry during every one of `attempts` reads, so no value with a
    /// known generation could be taken (a writer far faster than the period).
    #[error("the blackboard entry changed during each of {attempts} reads")]
    Unstable {
        /// Reads attempted.
        attempts: u32,
    },
}

/// Why waiting for a sample failed (a timeout is not an error: the wait returns `None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ContractWaitError {
    /// Reading the newest sample failed.
    #[error("receive failed: {0}")]
    Receive(#[source] ContractReceiveError),
    /// The event listener failed.
    #[error("event wait failed: {0}")]
    Listener(#[source] ListenerWaitError),
    /// A signal (SIGINT/SIGTERM) interrupted the wait; the caller should check its stop flag.
    #[error("wait interrupted by a signal")]
    Interrupted,
}

impl From<ContractReceiveError> for ContractWaitError {
    fn from(value: ContractReceiveError) -> Self {
        ContractWaitError::Receive(value)
    }
}

impl From<ListenerWaitError> for ContractWaitError {
    fn from(value: ListenerWaitError) -> Self {
        match value {
            ListenerWaitError::InterruptSignal => ContractWaitError::Interrupted,
            e => ContractWaitError::Listener(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn iceoryx2_errors_are_kept_as_sources() {
        let e = ContractSendError::Notify(NotifierNotifyError::EventIdOutOfBounds);
        assert!(e.source().unwrap().is::<NotifierNotifyError>());
        let e = ContractOpenError::PortCreation {
            service: "halc/r/joint_state".into(),
            port: "reader",
            source: ReaderCreateError::ExceedsMaxSupportedReaders.into(),
        };
        assert_eq!(
            e.to_string(),
            "cannot create the reader port of 'halc/r/joint_state': \
             ReaderCreateError::ExceedsMaxSupportedReaders"
        );
        // `PortError` is transparent: the chain goes straight to the iceoryx2 error.
        assert!(e.source().unwrap().source().is_none());
    }
}
