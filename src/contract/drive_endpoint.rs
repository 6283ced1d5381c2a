//! The plant-side endpoint: publishes [`JointState`]s (plus a wake-up event) and receives the
//! newest [`TorqueCommand`], waiting for command events with a timeout.
//!
//! The drive creates the services (open-or-create); exactly one drive per robot can hold the
//! `joint_state` publisher. A second drive for the same robot fails with
//! [`ContractOpenError::DriveAlreadyRunning`]; a publisher left by a killed drive is cleaned up
//! and the open retried (the restart race).

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use super::error::{ContractOpenError, ContractReceiveError, ContractSendError, ContractWaitError};
use super::messages::{JointState, TorqueCommand};
use super::services::{
    cleanup_dead_nodes, open_or_create_event, open_or_create_pubsub, publisher_owner,
    service_names, EventService, OwnerState, PubSubService, ServiceNames, EVENT_SAMPLE_READY,
};
use super::WaitStrategy;

/// Default number of open attempts when a dead drive still holds the publisher slot.
pub const DEFAULT_OPEN_ATTEMPTS: u32 = 10;
/// Default delay between such attempts.
pub const DEFAULT_RETRY_DELAY: Duration = Duration::from_millis(50);

/// Builder of a [`DriveEndpoint`].
#[derive(Debug, Clone)]
pub struct DriveEndpointBuilder {
    robot: String,
    open_attempts: u32,
    retry_delay: Duration,
    wait: WaitStrategy,
}

impl DriveEndpointBuilder {
    /// How many times to retry when the publisher slot is held by a dead node (default 10).
    pub fn open_attempts(mut self, attempts: u32) -> Self {
        self.open_attempts = attempts.max(1);
        self
    }

    /// Delay between retries (default 50 ms).
    pub fn retry_delay(mut self, delay: Duration) -> Self {
        self.retry_delay = delay;
        self
    }

    /// How [`DriveEndpoint::wait_for_command`] waits (default [`WaitStrategy::Events`]).
    pub fn wait_strategy(mut self, wait: WaitStrategy) -> Self {
        self.wait = wait;
        self
    }

    /// Cleans up dead nodes, opens or creates the four services and creates the ports.
    pub fn create(self) -> Result<DriveEndpoint, ContractOpenError> {
        let names = service_names(&self.robot)?;
        cleanup_dead_nodes()?;
        let node_name = NodeName::new(&format!("halc-drive-{}", self.robot)).map_err(|_| {
            ContractOpenError::InvalidRobotName {
                robot: self.robot.clone(),
                reason: "iceoryx2 rejects the derived node name",
            }
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|source| ContractOpenError::NodeCreation { source })?;

        let mut attempt = 0;
        loop {
            attempt += 1;
            let state_service = open_or_create_pubsub::<JointState>(&node, &names.joint_state)?;
            match state_service.publisher_builder().create() {
                Ok(state_publisher) => {
                    return finish(self.wait, names, node, state_service, state_publisher)
                }
                Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                    match publisher_owner(&node, &state_service) {
                        OwnerState::Alive(pid) => {
                            return Err(ContractOpenError::DriveAlreadyRunning {
                                robot: names.robot.clone(),
                                pid,
                            })
                        }
                        OwnerState::Inaccessible => {
                            return Err(ContractOpenError::DriveAlreadyRunning {
                                robot: names.robot.clone(),
                                pid: None,
                            })
                        }
                        OwnerState::Dead => {
                            drop(state_service);
                            if attempt >= self.open_attempts {
                                return Err(ContractOpenError::DeadPeerNotCleanedUp {
                                    service: names.joint_state.to_string(),
                                    attempts: attempt,
                                });
                            }
                            node.try_cleanup_dead_nodes();
                            std::thread::sleep(self.retry_delay);
                        }
                    }
                }
                Err(e) => {
                    return Err(ContractOpenError::PortCreation {
                        service: names.joint_state.to_string(),
                        port: "publisher",
                        reason: format!("{e:?}"),
                    })
                }
            }
        }
    }
}

fn port_error(
    service: &ServiceName,
    port: &'static str,
    e: impl core::fmt::Debug,
) -> ContractOpenError {
    ContractOpenError::PortCreation {
        service: service.to_string(),
        port,
        reason: format!("{e:?}"),
    }
}

fn finish(
    wait: WaitStrategy,
    names: ServiceNames,
    node: Node<ipc::Service>,
    state_service: PubSubService<JointState>,
    state_publisher: Publisher<ipc::Service, JointState, ()>,
) -> Result<DriveEndpoint, ContractOpenError> {
    let command_service = open_or_create_pubsub::<TorqueCommand>(&node, &names.torque_command)?;
    let state_ready = open_or_create_event(&node, &names.joint_state_ready)?;
    let command_ready = open_or_create_event(&node, &names.torque_command_ready)?;
    let command_subscriber = command_service
        .subscriber_builder()
        .create()
        .map_err(|e| port_error(&names.torque_command, "subscriber", e))?;
    let state_notifier = state_ready
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_READY))
        .create()
        .map_err(|e| port_error(&names.joint_state_ready, "notifier", e))?;
    let command_listener = command_ready
        .listener_builder()
        .create()
        .map_err(|e| port_error(&names.torque_command_ready, "listener", e))?;
    Ok(DriveEndpoint {
        state_publisher,
        command_subscriber,
        state_notifier,
        command_listener,
        _state_service: state_service,
        command_service,
        _state_ready: state_ready,
        _command_ready: command_ready,
        names,
        wait,
        node,
    })
}

/// The plant side of the contract. Not `Send`: create it on the thread that uses it.
pub struct DriveEndpoint {
    state_publisher: Publisher<ipc::Service, JointState, ()>,
    command_subscriber: Subscriber<ipc::Service, TorqueCommand, ()>,
    state_notifier: Notifier<ipc::Service>,
    command_listener: Listener<ipc::Service>,
    _state_service: PubSubService<JointState>,
    command_service: PubSubService<TorqueCommand>,
    _state_ready: EventService,
    _command_ready: EventService,
    names: ServiceNames,
    wait: WaitStrategy,
    node: Node<ipc::Service>,
}

impl core::fmt::Debug for DriveEndpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DriveEndpoint")
            .field("robot", &self.names.robot)
            .field("wait", &self.wait)
            .finish_non_exhaustive()
    }
}

impl DriveEndpoint {
    /// Starts building the endpoint of `robot`.
    pub fn builder(robot: &str) -> DriveEndpointBuilder {
        DriveEndpointBuilder {
            robot: robot.to_string(),
            open_attempts: DEFAULT_OPEN_ATTEMPTS,
            retry_delay: DEFAULT_RETRY_DELAY,
            wait: WaitStrategy::Events,
        }
    }

    /// Shorthand for `builder(robot).create()`.
    pub fn create(robot: &str) -> Result<Self, ContractOpenError> {
        Self::builder(robot).create()
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The iceoryx2 node (for dead-node checks off the real-time path).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Publishes `state` and wakes the listeners. Allocation-free.
    pub fn publish_state(&self, state: &JointState) -> Result<(), ContractSendError> {
        self.state_publisher
            .send_copy(*state)
            .map_err(ContractSendError::Publish)?;
        self.state_notifier
            .notify()
            .map_err(ContractSendError::Notify)?;
        Ok(())
    }

    /// The newest command, if one arrived since the last call. Allocation-free.
    pub fn receive_command(&self) -> Result<Option<TorqueCommand>, ContractReceiveError> {
        let mut newest = None;
        while let Some(sample) = self
            .command_subscriber
            .receive()
            .map_err(ContractReceiveError::Receive)?
        {
            newest = Some(*sample);
        }
        Ok(newest)
    }

    /// Waits up to `timeout` for a command; `Ok(None)` on timeout.
    pub fn wait_for_command(
        &self,
        timeout: Duration,
    ) -> Result<Option<TorqueCommand>, ContractWaitError> {
        if let Some(cmd) = self.receive_command()? {
            return Ok(Some(cmd));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let left = deadline - now;
            match self.wait {
                WaitStrategy::Events => {
                    self.command_listener.timed_wait(|_| {}, left)?;
                }
                WaitStrategy::Poll { interval } => std::thread::sleep(interval.min(left)),
            }
            if let Some(cmd) = self.receive_command()? {
                return Ok(Some(cmd));
            }
        }
    }

    /// Number of publishers currently connected to `torque_command` (0: no controller).
    pub fn controller_count(&self) -> usize {
        self.command_service.dynamic_config().number_of_publishers()
    }
}
