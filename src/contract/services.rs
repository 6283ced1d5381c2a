//! Service names and service settings: the one place that decides what both processes request
//! from iceoryx2, plus dead-node clean-up.
//!
//! Both sides derive the names with [`service_names`] and request the settings of
//! [`pubsub_settings`] / [`event_settings`]. iceoryx2 verifies requested settings as minimums
//! when a service is opened; [`open_pubsub`] and friends additionally compare the existing
//! service's settings for equality and fail with [`ContractOpenError::IncompatibleSettings`].

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};

use super::error::ContractOpenError;

/// Longest accepted robot name (bytes).
pub const MAX_ROBOT_NAME_LEN: usize = 64;

/// Event id a drive notifies after publishing a [`super::JointState`] and a controller after
/// publishing a [`super::TorqueCommand`].
pub const EVENT_SAMPLE_READY: usize = 1;

/// Event id iceoryx2 emits to listeners when a notifier's node is found dead and cleaned up.
pub const EVENT_PEER_DEAD: usize = 2;

/// Largest event id used by the contract.
pub const EVENT_ID_MAX: usize = 3;

/// The four iceoryx2 service names of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// The robot name they were derived from.
    pub robot: String,
    /// `halc/<robot>/joint_state` (publish-subscribe, [`super::JointState`]).
    pub joint_state: ServiceName,
    /// `halc/<robot>/torque_command` (publish-subscribe, [`super::TorqueCommand`]).
    pub torque_command: ServiceName,
    /// `halc/<robot>/joint_state_ready` (event: a new state was published).
    pub joint_state_ready: ServiceName,
    /// `halc/<robot>/torque_command_ready` (event: a new command was published).
    pub torque_command_ready: ServiceName,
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
        return Err(invalid("it is longer than 64 bytes"));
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
    })
}

/// Settings of both publish-subscribe services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PubSubSettings {
    /// Samples a late subscriber receives on connect (0: only fresh data).
    pub history_size: usize,
    /// Samples a subscriber buffers (1: only the newest).
    pub subscriber_max_buffer_size: usize,
    /// A full buffer drops its oldest sample instead of blocking or failing the publisher.
    pub enable_safe_overflow: bool,
    /// Samples a subscriber may hold at once (we copy out and release at once).
    pub subscriber_max_borrowed_samples: usize,
    /// Publishers per service: one drive, one controller.
    pub max_publishers: usize,
    /// Subscribers per service: the peer plus a recorder and a conformance tool.
    pub max_subscribers: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
}

/// The settings both sides request for `joint_state` and `torque_command`.
pub const fn pubsub_settings() -> PubSubSettings {
    PubSubSettings {
        history_size: 0,
        subscriber_max_buffer_size: 1,
        enable_safe_overflow: true,
        subscriber_max_borrowed_samples: 1,
        max_publishers: 1,
        max_subscribers: 4,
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

/// The iceoryx2 publish-subscribe service handle for payload `T`.
pub type PubSubService<T> = ps_factory::PortFactory<ipc::Service, T, ()>;
/// The iceoryx2 event service handle.
pub type EventService = event_factory::PortFactory<ipc::Service>;

fn apply_pubsub<T: Debug + ZeroCopySend>(
    builder: iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service>,
) -> iceoryx2::service::builder::publish_subscribe::Builder<T, (), ipc::Service> {
    let s = pubsub_settings();
    builder
        .history_size(s.history_size)
        .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
        .enable_safe_overflow(s.enable_safe_overflow)
        .subscriber_max_borrowed_samples(s.subscriber_max_borrowed_samples)
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .max_nodes(s.max_nodes)
}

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

fn map_pubsub_error<T: ZeroCopySend>(
    service: &ServiceName,
    e: PublishSubscribeOpenOrCreateError,
) -> ContractOpenError {
    let service = service.to_string();
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(open) => match open {
            PublishSubscribeOpenError::DoesNotExist => {
                ContractOpenError::ServiceNotFound { service }
            }
            PublishSubscribeOpenError::IncompatibleTypes => ContractOpenError::ContractMismatch {
                service,
                // SAFETY: reading the type name has no preconditions; `unsafe` only marks the
                // layout promise made by the ZeroCopySend implementation.
                expected_type: unsafe { <T as ZeroCopySend>::type_name() },
            },
            PublishSubscribeOpenError::InsufficientPermissions => {
                ContractOpenError::InsufficientPermissions { service }
            }
            PublishSubscribeOpenError::DoesNotSupportRequestedMinBufferSize
            | PublishSubscribeOpenError::DoesNotSupportRequestedMinHistorySize
            | PublishSubscribeOpenError::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfPublishers
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfSubscribers
            | PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfNodes
            | PublishSubscribeOpenError::IncompatibleOverflowBehavior
            | PublishSubscribeOpenError::IncompatibleMessagingPattern => {
                ContractOpenError::IncompatibleSettings {
                    service,
                    reason: format!("{open:?}"),
                }
            }
            other => ContractOpenError::PublishSubscribe {
                service,
                source: other.into(),
            },
        },
        other => ContractOpenError::PublishSubscribe {
            service,
            source: other,
        },
    }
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
            reason: format!("{open:?}"),
        },
        other => ContractOpenError::Event {
            service,
            source: other,
        },
    }
}

fn verify_pubsub<T: Debug + ZeroCopySend>(
    name: &ServiceName,
    service: &PubSubService<T>,
) -> Result<(), ContractOpenError> {
    let c = service.static_config();
    let want = pubsub_settings();
    let have = PubSubSettings {
        history_size: c.history_size(),
        subscriber_max_buffer_size: c.subscriber_max_buffer_size(),
        enable_safe_overflow: c.has_safe_overflow(),
        subscriber_max_borrowed_samples: c.subscriber_max_borrowed_samples(),
        max_publishers: c.max_publishers(),
        max_subscribers: c.max_subscribers(),
        max_nodes: c.max_nodes(),
    };
    if have != want {
        return Err(ContractOpenError::IncompatibleSettings {
            service: name.to_string(),
            reason: format!("existing {have:?}, required {want:?}"),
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
            reason: format!("existing {have:?}, required {want:?}"),
        });
    }
    Ok(())
}

/// Opens the publish-subscribe service `name` for payload `T` with the contract settings,
/// creating it if it does not exist (the drive side).
pub fn open_or_create_pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<PubSubService<T>, ContractOpenError> {
    let service = apply_pubsub(node.service_builder(name).publish_subscribe::<T>())
        .open_or_create()
        .map_err(|e| map_pubsub_error::<T>(name, e))?;
    verify_pubsub(name, &service)?;
    Ok(service)
}

/// Opens the existing publish-subscribe service `name` for payload `T` (the controller side and
/// tools); fails with [`ContractOpenError::ServiceNotFound`] if it does not exist.
pub fn open_pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<PubSubService<T>, ContractOpenError> {
    let service = apply_pubsub(node.service_builder(name).publish_subscribe::<T>())
        .open()
        .map_err(|e| map_pubsub_error::<T>(name, e.into()))?;
    verify_pubsub(name, &service)?;
    Ok(service)
}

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

/// Liveness of the node owning the (single) publisher of `service`.
pub(crate) fn publisher_owner<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    service: &PubSubService<T>,
) -> OwnerState {
    let mut owner = None;
    service.dynamic_config().list_publishers(|details| {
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
    }

    #[test]
    fn bad_robot_names_are_rejected_with_a_reason() {
        for bad in ["", "a/b", "arm 1", "ä", &"x".repeat(65)] {
            let err = service_names(bad).unwrap_err();
            assert!(
                matches!(err, ContractOpenError::InvalidRobotName { .. }),
                "{bad:?}: {err}"
            );
        }
    }

    #[test]
    fn pubsub_settings_keep_only_the_newest_sample_with_one_publisher() {
        let s = pubsub_settings();
        assert_eq!(s.history_size, 0);
        assert_eq!(s.subscriber_max_buffer_size, 1);
        assert!(s.enable_safe_overflow);
        assert_eq!(s.max_publishers, 1);
        assert!(s.max_subscribers >= 2);
    }
}
