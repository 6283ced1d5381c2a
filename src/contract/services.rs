//! Service names and service settings: the one place that decides what both processes request
//! from iceoryx2, plus dead-node clean-up.
//!
//! The newest [`super::JointState`] and [`super::TorqueCommand`] each live in a one-entry
//! iceoryx2 blackboard (a lock-free single-writer, multi-reader cell in shared memory: writing
//! and reading never allocate, unlike a publish-subscribe loan in iceoryx2 0.10); two event
//! services carry the wake-ups. Both sides derive the names with [`service_names`] and request
//! the settings of [`blackboard_settings`] / [`event_settings`]. iceoryx2 verifies requested
//! settings as minimums when a service is opened; [`open_blackboard`] and friends additionally
//! compare the existing service's settings for equality and fail with
//! [`ContractOpenError::IncompatibleSettings`].

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMutError, Writer};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::port_factory::{blackboard as bb_factory, event as event_factory};

use super::error::{ContractOpenError, ContractReceiveError, SettingsMismatch};

/// Longest accepted robot name (bytes): the same limit as the config's `robot.name`, so every
/// entry point (config, plant-sim, `halc run`, `halc conformance --robot`, a drive bridge)
/// accepts the same names.
pub const MAX_ROBOT_NAME_LEN: usize = 32;

/// Event id a drive notifies after publishing a [`super::JointState`] and a controller after
/// publishing a [`super::TorqueCommand`].
pub const EVENT_SAMPLE_READY: usize = 1;

/// Event id iceoryx2 emits to listeners when a notifier's node is found dead and cleaned up.
pub const EVENT_PEER_DEAD: usize = 2;

/// Largest event id used by the contract.
pub const EVENT_ID_MAX: usize = 3;

/// The iceoryx2 service names of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// The robot name they were derived from.
    pub robot: String,
    /// `halc/<robot>/joint_state` (blackboard, one [`super::JointState`] entry).
    pub joint_state: ServiceName,
    /// `halc/<robot>/torque_command` (blackboard, one [`super::TorqueCommand`] entry).
    pub torque_command: ServiceName,
    /// `halc/<robot>/joint_state_ready` (event: a new state was published).
    pub joint_state_ready: ServiceName,
    /// `halc/<robot>/torque_command_ready` (event: a new command was published).
    pub torque_command_ready: ServiceName,
    /// `halc/<robot>/drive_description` (blackboard, one [`super::DriveDescription`] entry,
    /// written once by the drive before its first state).
    pub drive_description: ServiceName,
    /// `halc/<robot>/ctl` (request-response, [`super::CtlRequest`] / [`super::CtlResponse`]:
    /// `halc ctl` to the running controller).
    pub ctl: ServiceName,
}

/// Derives the service names of `robot`; the only place the naming scheme lives.
///
/// A robot name is 1 to [`MAX_ROBOT_NAME_LEN`] characters from `[A-Za-z0-9_-]`.
pub fn service_names(robot: &str) -> Result<ServiceNames, ContractOpenError> {
    let invalid = |reason| ContractOpenError::InvalidRobotName {
        robot: robot.to_string(),
        reason,
    };
    if robot.is_empty() {
        return Err(invalid("it is empty"));
    }
    if robot.len() > MAX_ROBOT_NAME_LEN {
        return Err(invalid("it is longer than 32 bytes"));
    }
    if !robot
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(invalid(
            "only ASCII letters, digits, '_' and '-' are allowed",
        ));
    }
    let name = |suffix: &str| {
        ServiceName::new(&format!("halc/{robot}/{suffix}"))
            .map_err(|_| invalid("iceoryx2 rejects the derived service name"))
    };
    Ok(ServiceNames {
        robot: robot.to_string(),
        joint_state: name("joint_state")?,
        torque_command: name("torque_command")?,
        joint_state_ready: name("joint_state_ready")?,
        torque_command_ready: name("torque_command_ready")?,
        drive_description: name("drive_description")?,
        ctl: name("ctl")?,
    })
}

/// Key type of both blackboards; each holds one entry under [`ENTRY_KEY`].
pub type ContractKey = u64;

/// The key of the single entry of each blackboard.
pub const ENTRY_KEY: ContractKey = 0;

/// Settings of the three blackboard services (`joint_state`, `torque_command`,
/// `drive_description`).
///
/// iceoryx2 fixes the number of writers of a blackboard at one, which is what makes a second
/// drive (or controller) for the same robot fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BlackboardSettings {
    /// Readers per blackboard: the peer plus a recorder and a conformance tool.
    pub max_readers: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
}

/// The settings both sides request for `joint_state`, `torque_command` and
/// `drive_description`.
pub const fn blackboard_settings() -> BlackboardSettings {
    BlackboardSettings {
        max_readers: 4,
        max_nodes: 8,
    }
}

/// Settings of both event services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventSettings {
    /// Notifiers per event service (2: a restarted peer next to its not yet cleaned dead self).
    pub max_notifiers: usize,
    /// Listeners per event service.
    pub max_listeners: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
    /// Largest event id ([`EVENT_ID_MAX`]).
    pub event_id_max_value: usize,
    /// Event id sent to listeners when a notifier's node is found dead ([`EVENT_PEER_DEAD`]).
    pub notifier_dead_event: usize,
}

/// The settings both sides request for `joint_state_ready` and `torque_command_ready`.
pub const fn event_settings() -> EventSettings {
    EventSettings {
        max_notifiers: 2,
        max_listeners: 4,
        max_nodes: 8,
        event_id_max_value: EVENT_ID_MAX,
        notifier_dead_event: EVENT_PEER_DEAD,
    }
}

/// The iceoryx2 blackboard service handle (one entry of a contract message type).
pub type BlackboardService = bb_factory::PortFactory<ipc::Service, ContractKey>;
/// The iceoryx2 event service handle.
pub type EventService = event_factory::PortFactory<ipc::Service>;

fn apply_event(
    builder: iceoryx2::service::builder::event::Builder<ipc::Service>,
) -> iceoryx2::service::builder::event::Builder<ipc::Service> {
    let s = event_settings();
    builder
        .max_notifiers(s.max_notifiers)
        .max_listeners(s.max_listeners)
        .max_nodes(s.max_nodes)
        .event_id_max_value(s.event_id_max_value)
        .notifier_dead_event(EventId::new(s.notifier_dead_event))
}

fn map_blackboard_open_error<T: ZeroCopySend>(
    service: &ServiceName,
    e: BlackboardOpenError,
) -> ContractOpenError {
    let service = service.to_string();
    match e {
        BlackboardOpenError::DoesNotExist => ContractOpenError::ServiceNotFound { service },
        BlackboardOpenError::IncompatibleKeys => ContractOpenError::ContractMismatch {
            service,
            expected_type: type_name::<T>(),
        },
        BlackboardOpenError::InsufficientPermissions => {
            ContractOpenError::InsufficientPermissions { service }
        }
        BlackboardOpenError::DoesNotSupportRequestedAmountOfReaders
        | BlackboardOpenError::DoesNotSupportRequestedAmountOfNodes
        | BlackboardOpenError::IncompatibleMessagingPattern => {
            ContractOpenError::IncompatibleSettings {
                service,
                reason: SettingsMismatch::Blackboard(e),
            }
        }
        source => ContractOpenError::BlackboardOpen { service, source },
    }
}

/// The iceoryx2 type name of a contract message (`halc::JointState::v1`, ...).
pub(crate) fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: reading the type name has no preconditions; `unsafe` only marks the layout
    // promise made by the ZeroCopySend implementation.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn map_event_error(service: &ServiceName, e: EventOpenOrCreateError) -> ContractOpenError {
    use iceoryx2::service::builder::event::EventOpenError;
    let service = service.to_string();
    match e {
        EventOpenOrCreateError::EventOpenError(EventOpenError::DoesNotExist) => {
            ContractOpenError::ServiceNotFound { service }
        }
        EventOpenOrCreateError::EventOpenError(EventOpenError::InsufficientPermissions) => {
            ContractOpenError::InsufficientPermissions { service }
        }
        EventOpenOrCreateError::EventOpenError(
            open @ (EventOpenError::DoesNotSupportRequestedAmountOfNotifiers
            | EventOpenError::DoesNotSupportRequestedAmountOfListeners
            | EventOpenError::DoesNotSupportRequestedMaxEventId
            | EventOpenError::DoesNotSupportRequestedAmountOfNodes
            | EventOpenError::IncompatibleNotifierDeadEvent
            | EventOpenError::IncompatibleMessagingPattern),
        ) => ContractOpenError::IncompatibleSettings {
            service,
            reason: SettingsMismatch::Event(open),
        },
        other => ContractOpenError::Event {
            service,
            source: other,
        },
    }
}

fn verify_blackboard(
    name: &ServiceName,
    service: &BlackboardService,
) -> Result<(), ContractOpenError> {
    let c = service.static_config();
    let want = blackboard_settings();
    let have = BlackboardSettings {
        max_readers: c.max_readers(),
        max_nodes: c.max_nodes(),
    };
    if have != want {
        return Err(ContractOpenError::IncompatibleSettings {
            service: name.to_string(),
            reason: SettingsMismatch::Differs {
                have: format!("{have:?}"),
                want: format!("{want:?}"),
            },
        });
    }
    Ok(())
}

fn verify_event(name: &ServiceName, service: &EventService) -> Result<(), ContractOpenError> {
    let c = service.static_config();
    let want = event_settings();
    let have = EventSettings {
        max_notifiers: c.max_notifiers(),
        max_listeners: c.max_listeners(),
        max_nodes: c.max_nodes(),
        event_id_max_value: c.event_id_max_value(),
        notifier_dead_event: c
            .notifier_dead_event()
            .map_or(usize::MAX, |id| id.as_value()),
    };
    if have != want {
        return Err(ContractOpenError::IncompatibleSettings {
            service: name.to_string(),
            reason: SettingsMismatch::Differs {
                have: format!("{have:?}"),
                want: format!("{want:?}"),
            },
        });
    }
    Ok(())
}

/// Attempts of [`open_or_create_blackboard`] while another process creates or removes the
/// same service concurrently.
const OPEN_OR_CREATE_ATTEMPTS: u32 = 20;

/// Opens the blackboard `name` holding one `T` with the contract settings, creating it with
/// `initial` under [`ENTRY_KEY`] if it does not exist (the drive side). The entry's type is
/// checked when a port takes its entry handle (see [`reader_entry`], [`check_writer_entry`]).
pub fn open_or_create_blackboard<T: Debug + Copy + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    initial: T,
) -> Result<BlackboardService, ContractOpenError> {
    let mut attempt = 0;
    loop {
        attempt += 1;
        match open_blackboard::<T>(node, name) {
            Err(ContractOpenError::ServiceNotFound { .. }) => {}
            Err(ContractOpenError::BlackboardOpen {
                source:
                    BlackboardOpenError::IsMarkedForDestruction | BlackboardOpenError::HangsInCreation,
                ..
            }) if attempt < OPEN_OR_CREATE_ATTEMPTS => {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            other => return other,
        }
        let s = blackboard_settings();
        match node
            .service_builder(name)
            .blackboard_creator::<ContractKey>()
            .max_readers(s.max_readers)
            .max_nodes(s.max_nodes)
            .add::<T>(ENTRY_KEY, initial)
            .create()
        {
            Ok(service) => {
                verify_blackboard(name, &service)?;
                return Ok(service);
            }
            Err(
                BlackboardCreateError::AlreadyExists
                | BlackboardCreateError::IsBeingCreatedByAnotherInstance,
            ) if attempt < OPEN_OR_CREATE_ATTEMPTS => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(BlackboardCreateError::InsufficientPermissions) => {
                return Err(ContractOpenError::InsufficientPermissions {
                    service: name.to_string(),
                })
            }
            Err(source) => {
                return Err(ContractOpenError::BlackboardCreate {
                    service: name.to_string(),
                    source,
                })
            }
        }
    }
}

/// Opens the existing blackboard `name` (the controller side and tools); fails with
/// [`ContractOpenError::ServiceNotFound`] if it does not exist.
pub fn open_blackboard<T: ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<BlackboardService, ContractOpenError> {
    let s = blackboard_settings();
    let service = node
        .service_builder(name)
        .blackboard_opener::<ContractKey>()
        .max_readers(s.max_readers)
        .max_nodes(s.max_nodes)
        .open()
        .map_err(|e| map_blackboard_open_error::<T>(name, e))?;
    verify_blackboard(name, &service)?;
    Ok(service)
}

/// The read handle of the entry of type `T`; [`ContractOpenError::ContractMismatch`] if the
/// blackboard holds another type (name, size or alignment).
pub fn reader_entry<T: Copy + ZeroCopySend + 'static>(
    name: &ServiceName,
    reader: &Reader<ipc::Service, ContractKey>,
) -> Result<EntryHandle<ipc::Service, ContractKey, T>, ContractOpenError> {
    reader
        .entry::<T>(&ENTRY_KEY)
        .map_err(|_| ContractOpenError::ContractMismatch {
            service: name.to_string(),
            expected_type: type_name::<T>(),
        })
}

/// Checks once, at open, that `writer` can take the write handle of the entry of type `T`:
/// [`ContractOpenError::ContractMismatch`] for another type,
/// [`ContractOpenError::StaleWriterEntry`] if a killed writer still holds it.
pub fn check_writer_entry<T: Copy + ZeroCopySend + 'static>(
    name: &ServiceName,
    writer: &Writer<ipc::Service, ContractKey>,
) -> Result<(), ContractOpenError> {
    match writer.entry::<T>(&ENTRY_KEY) {
        Ok(_) => Ok(()),
        Err(EntryHandleMutError::EntryDoesNotExist) => Err(ContractOpenError::ContractMismatch {
            service: name.to_string(),
            expected_type: type_name::<T>(),
        }),
        Err(EntryHandleMutError::HandleAlreadyExists) => Err(ContractOpenError::StaleWriterEntry {
            service: name.to_string(),
        }),
    }
}

/// Reads the newest value of `entry` together with its exact generation: repeats the read
/// while the writer updated the entry in between (at most `MAX_READ_ATTEMPTS` times).
/// Allocation-free.
pub(crate) fn read_newest<T: Copy>(
    entry: &EntryHandle<ipc::Service, ContractKey, T>,
) -> Result<BlackboardValue<T>, ContractReceiveError> {
    for _ in 0..MAX_READ_ATTEMPTS {
        let value = entry.get();
        if entry.is_up_to_date(&value) {
            return Ok(value);
        }
    }
    Err(ContractReceiveError::Unstable {
        attempts: MAX_READ_ATTEMPTS,
    })
}

/// Reads of [`read_newest`] before it gives up: the writer updates at most once per period,
/// so more than one retry means something is badly wrong.
pub const MAX_READ_ATTEMPTS: u32 = 64;

/// Opens the event service `name` with the contract settings, creating it if needed.
pub fn open_or_create_event(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<EventService, ContractOpenError> {
    let service = apply_event(node.service_builder(name).event())
        .open_or_create()
        .map_err(|e| map_event_error(name, e))?;
    verify_event(name, &service)?;
    Ok(service)
}

/// Opens the existing event service `name`.
pub fn open_event(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<EventService, ContractOpenError> {
    let service = apply_event(node.service_builder(name).event())
        .open()
        .map_err(|e| map_event_error(name, e.into()))?;
    verify_event(name, &service)?;
    Ok(service)
}

/// Result of [`cleanup_dead_nodes`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose resources were removed.
    pub cleaned: u64,
    /// Dead nodes that could not be removed (other user's, or another process is cleaning).
    pub failed: u64,
    /// Nodes found alive.
    pub alive: u64,
}

/// Removes the stale iceoryx2 resources of every dead node (a process killed with SIGKILL),
/// using the global iceoryx2 configuration. Both sides call it before opening their services.
pub fn cleanup_dead_nodes() -> Result<CleanupReport, ContractOpenError> {
    let mut report = CleanupReport::default();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        match state {
            NodeState::Alive(_) => report.alive += 1,
            NodeState::Dead(view) => {
                match view.blocking_remove_stale_resources(Duration::from_millis(100)) {
                    Ok(()) => report.cleaned += 1,
                    Err(_) => report.failed += 1,
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (),
        }
        CallbackProgression::Continue
    })
    .map_err(|source| ContractOpenError::NodeList { source })?;
    Ok(report)
}

/// Liveness of the node that owns a publisher, as seen from the node list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum OwnerState {
    /// Alive, with its process id if readable.
    Alive(Option<i32>),
    /// Dead or already gone: a clean-up and a retry can free the slot.
    Dead,
    /// Belongs to another user: cannot tell, treat as alive.
    Inaccessible,
}

/// Liveness of the node owning the (single) writer of `service`.
pub(crate) fn writer_owner(node: &Node<ipc::Service>, service: &BlackboardService) -> OwnerState {
    let mut owner = None;
    service.dynamic_config().list_writers(|details| {
        owner = Some(details.node_id);
        CallbackProgression::Stop
    });
    let Some(owner) = owner else {
        return OwnerState::Dead;
    };
    match Node::<ipc::Service>::state_of(node.config(), owner) {
        Ok(Some(NodeState::Alive(view))) => {
            OwnerState::Alive(view.details().as_ref().map(|d| d.process_id().value()))
        }
        Ok(Some(NodeState::Dead(_))) | Ok(None) => OwnerState::Dead,
        Ok(Some(NodeState::Inaccessible(_))) | Ok(Some(NodeState::Undefined(_))) | Err(_) => {
            OwnerState::Inaccessible
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_follow_the_halc_robot_scheme() {
        let n = service_names("arm-2_a").unwrap();
        assert_eq!(n.joint_state.as_str(), "halc/arm-2_a/joint_state");
        assert_eq!(n.torque_command.as_str(), "halc/arm-2_a/torque_command");
        assert_eq!(
            n.joint_state_ready.as_str(),
            "halc/arm-2_a/joint_state_ready"
        );
        assert_eq!(
            n.torque_command_ready.as_str(),
            "halc/arm-2_a/torque_command_ready"
        );
        assert_eq!(
            n.drive_description.as_str(),
            "halc/arm-2_a/drive_description"
        );
    }

    #[test]
    fn bad_robot_names_are_rejected_with_a_reason() {
        for bad in ["", "a/b", "arm 1", "ä", &"x".repeat(MAX_ROBOT_NAME_LEN + 1)] {
            let err = service_names(bad).unwrap_err();
            assert!(
                matches!(err, ContractOpenError::InvalidRobotName { .. }),
                "{bad:?}: {err}"
            );
        }
    }

    #[test]
    fn the_contract_and_the_config_accept_the_same_robot_names() {
        let config = |name: &str| {
            crate::config::Config::from_toml_str(&format!("[robot]\nname = \"{name}\"\n"), "t")
        };
        let longest = "r".repeat(MAX_ROBOT_NAME_LEN);
        assert!(service_names(&longest).is_ok());
        assert!(config(&longest).is_ok());
        let longer = "r".repeat(MAX_ROBOT_NAME_LEN + 1);
        assert!(service_names(&longer).is_err());
        assert!(config(&longer).is_err());
    }

    #[test]
    fn blackboard_settings_leave_room_for_the_peer_a_recorder_and_a_conformance_tool() {
        let s = blackboard_settings();
        assert!(s.max_readers >= 3);
        assert!(s.max_nodes >= 4);
    }
}
