//! The controller-side endpoint: reads the drive's [`DriveDescription`] and the newest fresh
//! [`JointState`] from the `joint_state` blackboard (waiting for state events with a timeout),
//! writes [`TorqueCommand`]s into the `torque_command` blackboard plus a wake-up event.
//!
//! The controller only opens services: the drive creates them. [`ControllerEndpointBuilder::
//! wait_for_drive`] retries the open for a bounded time so the controller may start first.
//! States whose `seq` is not newer than the last one returned are dropped and counted as stale
//! (the drive repeats state 0 during the start-up handshake).

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{Writer, WriterCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::BlackboardOpenError;

use super::description::DriveDescription;
use super::error::{
    ContractOpenError, ContractReceiveError, ContractSendError, ContractWaitError, PortError,
};
use super::messages::{JointState, TorqueCommand};
use super::node_counter::create_node;
use super::services::{
    check_writer_entry, cleanup_dead_nodes, open_blackboard, open_event, read_newest, reader_entry,
    service_names, writer_owner, BlackboardService, ContractKey, EventService, OwnerState,
    ServiceNames, ENTRY_KEY, EVENT_SAMPLE_READY,
};
use super::WaitStrategy;

/// How often `wait_for_drive` retries the open.
const DRIVE_POLL_INTERVAL: Duration = Duration::from_millis(10);

/// Attempts when a dead controller still holds the command writer slot.
const OPEN_ATTEMPTS: u32 = 10;

/// Delay between those attempts.
const RETRY_DELAY: Duration = Duration::from_millis(50);

/// Builder of a [`ControllerEndpoint`].
#[derive(Debug, Clone)]
pub struct ControllerEndpointBuilder {
    robot: String,
    wait: WaitStrategy,
}

impl ControllerEndpointBuilder {
    /// How [`ControllerEndpoint::wait_for_state`] waits (default [`WaitStrategy::Events`]).
    pub fn wait_strategy(mut self, wait: WaitStrategy) -> Self {
        self.wait = wait;
        self
    }

    /// Opens the drive's services once; [`ContractOpenError::ServiceNotFound`] if the drive is
    /// not (yet) there. A drive in the middle of its start has `joint_state` but not yet
    /// `drive_description`: that is `ServiceNotFound` for the description service too.
    pub fn open(&self) -> Result<ControllerEndpoint, ContractOpenError> {
        let names = service_names(&self.robot)?;
        cleanup_dead_nodes()?;
        let node_name =
            NodeName::new(&format!("halc-controller-{}", self.robot)).map_err(|_| {
                ContractOpenError::InvalidRobotName {
                    robot: self.robot.clone(),
                    reason: "iceoryx2 rejects the derived node name",
                }
            })?;
        let node = create_node(&node_name)?;
        let state_service = open_blackboard::<JointState>(&node, &names.joint_state)?;
        let state_reader = state_service
            .reader_builder()
            .create()
            .map_err(|e| port_error(&names.joint_state, "reader", e))?;
        let state_entry = reader_entry::<JointState>(&names.joint_state, &state_reader)?;
        // History 0: a state written before this controller opened is not delivered; the
        // drive's handshake repeats state 0 until the first command.
        let seen =
            read_newest(&state_entry).map_err(|e| port_error(&names.joint_state, "reader", e))?;
        // The drive creates the description right after `joint_state` and before any state; if
        // it is missing, the drive is starting right now (or never publishes one, which
        // `wait_for_drive` tells apart by waiting).
        let description_service =
            open_blackboard::<DriveDescription>(&node, &names.drive_description)?;
        let description_reader = description_service
            .reader_builder()
            .create()
            .map_err(|e| port_error(&names.drive_description, "reader", e))?;
        let description_entry =
            reader_entry::<DriveDescription>(&names.drive_description, &description_reader)?;
        let state_ready = open_event(&node, &names.joint_state_ready)?;
        let command_ready = open_event(&node, &names.torque_command_ready)?;

        let mut attempt = 0;
        let (command_service, command_writer) = loop {
            attempt += 1;
            let command_service = open_blackboard::<TorqueCommand>(&node, &names.torque_command)?;
            match command_service.writer_builder().create() {
                Ok(w) => {
                    check_writer_entry::<TorqueCommand>(&names.torque_command, &w)?;
                    break (command_service, w);
                }
                Err(WriterCreateError::ExceedsMaxSupportedWriters) => {
                    match writer_owner(&node, &command_service) {
                        OwnerState::Alive(pid) => {
                            return Err(ContractOpenError::ControllerAlreadyRunning {
                                robot: names.robot.clone(),
                                pid,
                            })
                        }
                        OwnerState::Inaccessible => {
                            return Err(ContractOpenError::ControllerAlreadyRunning {
                                robot: names.robot.clone(),
                                pid: None,
                            })
                        }
                        OwnerState::Dead => {
                            if attempt >= OPEN_ATTEMPTS {
                                return Err(ContractOpenError::DeadPeerNotCleanedUp {
                                    service: names.torque_command.to_string(),
                                    attempts: attempt,
                                });
                            }
                            drop(command_service);
                            node.try_cleanup_dead_nodes();
                            std::thread::sleep(RETRY_DELAY);
                        }
                    }
                }
                Err(e) => {
                    return Err(port_error(&names.torque_command, "writer", e));
                }
            }
        };

        let state_listener = state_ready
            .listener_builder()
            .create()
            .map_err(|e| port_error(&names.joint_state_ready, "listener", e))?;
        let command_notifier = command_ready
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_SAMPLE_READY))
            .create()
            .map_err(|e| port_error(&names.torque_command_ready, "notifier", e))?;
        Ok(ControllerEndpoint {
            description_entry,
            _description_reader: description_reader,
            _description_service: description_service,
            state_entry,
            last_state_value: Some(seen),
            _state_reader: state_reader,
            state_listener,
            command_writer,
            command_notifier,
            state_service,
            _command_service: command_service,
            _state_ready: state_ready,
            _command_ready: command_ready,
            names,
            wait: self.wait,
            last_seq: None,
            stale_states: 0,
            peer_dead_events: 0,
            node,
        })
    }

    /// Retries [`Self::open`] while the drive's services (or its description) do not exist, for
    /// at most `timeout`; then fails with [`ContractOpenError::DriveNotFound`], or with
    /// [`ContractOpenError::NoDescription`] if only the description was missing. A blackboard
    /// caught while the drive creates it (iceoryx2 reports `HangsInCreation`, or, for a process
    /// that may read files being written, as root can, `ServiceInCorruptedState`) is retried
    /// too, and returned as it is once `timeout` has passed. Other errors return at once.
    pub fn wait_for_drive(
        &self,
        timeout: Duration,
    ) -> Result<ControllerEndpoint, ContractOpenError> {
        let start = Instant::now();
        let description = service_names(&self.robot)?.drive_description.to_string();
        loop {
            match self.open() {
                Err(ContractOpenError::ServiceNotFound { service }) => {
                    if start.elapsed() >= timeout {
                        let robot = self.robot.clone();
                        let waited_ms = start.elapsed().as_millis() as u64;
                        return Err(if service == description {
                            ContractOpenError::NoDescription { robot, waited_ms }
                        } else {
                            ContractOpenError::DriveNotFound { robot, waited_ms }
                        });
                    }
                    std::thread::sleep(DRIVE_POLL_INTERVAL);
                }
                Err(ContractOpenError::BlackboardOpen {
                    source:
                        BlackboardOpenError::ServiceInCorruptedState
                        | BlackboardOpenError::HangsInCreation,
                    ..
                }) if start.elapsed() < timeout => std::thread::sleep(DRIVE_POLL_INTERVAL),
                other => return other,
            }
        }
    }
}

fn port_error(
    service: &ServiceName,
    port: &'static str,
    e: impl Into<PortError>,
) -> ContractOpenError {
    ContractOpenError::PortCreation {
        service: service.to_string(),
        port,
        source: e.into(),
    }
}

/// The controller side of the contract. Not `Send`: create it on the thread that uses it.
pub struct ControllerEndpoint {
    description_entry: EntryHandle<ipc::Service, ContractKey, DriveDescription>,
    _description_reader: Reader<ipc::Service, ContractKey>,
    _description_service: BlackboardService,
    state_entry: EntryHandle<ipc::Service, ContractKey, JointState>,
    /// The last state value taken (its generation marks what is new).
    last_state_value: Option<BlackboardValue<JointState>>,
    _state_reader: Reader<ipc::Service, ContractKey>,
    state_listener: Listener<ipc::Service>,
    command_writer: Writer<ipc::Service, ContractKey>,
    command_notifier: Notifier<ipc::Service>,
    state_service: BlackboardService,
    _command_service: BlackboardService,
    _state_ready: EventService,
    _command_ready: EventService,
    names: ServiceNames,
    wait: WaitStrategy,
    last_seq: Option<u64>,
    stale_states: u64,
    peer_dead_events: u64,
    node: Node<ipc::Service>,
}

impl core::fmt::Debug for ControllerEndpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ControllerEndpoint")
            .field("robot", &self.names.robot)
            .field("wait", &self.wait)
            .field("last_seq", &self.last_seq)
            .field("stale_states", &self.stale_states)
            .finish_non_exhaustive()
    }
}

impl ControllerEndpoint {
    /// Starts building the endpoint of `robot`.
    pub fn builder(robot: &str) -> ControllerEndpointBuilder {
        ControllerEndpointBuilder {
            robot: robot.to_string(),
            wait: WaitStrategy::Events,
        }
    }

    /// Shorthand for `builder(robot).open()`.
    pub fn open(robot: &str) -> Result<Self, ContractOpenError> {
        Self::builder(robot).open()
    }

    /// Shorthand for `builder(robot).wait_for_drive(timeout)`.
    pub fn wait_for_drive(robot: &str, timeout: Duration) -> Result<Self, ContractOpenError> {
        Self::builder(robot).wait_for_drive(timeout)
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The iceoryx2 node (for dead-node checks off the real-time path).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The drive's description as it is now. The drive writes it before its first state, so
    /// read it after [`Self::wait_for_state`] returned a state (before the first command) and
    /// check it with [`DriveDescription::validate`].
    pub fn description(&self) -> Result<DriveDescription, ContractReceiveError> {
        read_newest(&self.description_entry).map(|value| *value)
    }

    /// The newest state, if one was written since the last call (the first time: since the
    /// endpoint opened) and its `seq` is greater than the last one returned (any `seq` the
    /// first time); otherwise `None`. A newly written state with an old or repeated `seq` is
    /// dropped and counted in [`Self::stale_states`]. Allocation-free.
    pub fn receive_state(&mut self) -> Result<Option<JointState>, ContractReceiveError> {
        if self
            .last_state_value
            .as_ref()
            .is_some_and(|last| self.state_entry.is_up_to_date(last))
        {
            return Ok(None);
        }
        let value = read_newest(&self.state_entry)?;
        let state = *value;
        self.last_state_value = Some(value);
        match self.last_seq {
            Some(last) if state.seq <= last => {
                self.stale_states += 1;
                Ok(None)
            }
            _ => {
                self.last_seq = Some(state.seq);
                Ok(Some(state))
            }
        }
    }

    /// Waits up to `timeout` for a fresh state (see [`Self::receive_state`]); `Ok(None)` on
    /// timeout. With [`WaitStrategy::Events`] the thread sleeps in the event listener.
    pub fn wait_for_state(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<JointState>, ContractWaitError> {
        if let Some(state) = self.receive_state()? {
            return Ok(Some(state));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.peer_dead_events += self.wait.sleep(&self.state_listener, deadline - now)?;
            if let Some(state) = self.receive_state()? {
                return Ok(Some(state));
            }
        }
    }

    /// Writes `command` as the newest command and wakes the drive. Allocation-free.
    pub fn publish_command(&self, command: &TorqueCommand) -> Result<(), ContractSendError> {
        self.command_writer
            .entry::<TorqueCommand>(&ENTRY_KEY)
            .map_err(ContractSendError::Write)?
            .update_with_copy(*command);
        self.command_notifier
            .notify()
            .map_err(ContractSendError::Notify)?;
        Ok(())
    }

    /// `seq` of the last state returned, if any.
    pub fn last_seq(&self) -> Option<u64> {
        self.last_seq
    }

    /// States dropped because their `seq` was not newer than the last one.
    pub fn stale_states(&self) -> u64 {
        self.stale_states
    }

    /// "Notifier dead" events seen: iceoryx2 cleaned up a dead drive's notifier.
    pub fn peer_dead_events(&self) -> u64 {
        self.peer_dead_events
    }

    /// True while a live process holds the `joint_state` writer. Lists nodes and allocates:
    /// call it off the real-time thread (e.g. once per second or after a state timeout).
    pub fn drive_alive(&self) -> bool {
        matches!(
            writer_owner(&self.node, &self.state_service),
            OwnerState::Alive(_) | OwnerState::Inaccessible
        )
    }
}
