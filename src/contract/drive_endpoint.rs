//! The plant-side endpoint: publishes the drive's [`DriveDescription`] once, writes
//! [`JointState`]s into the `joint_state` blackboard (plus a wake-up event) and reads the newest
//! [`TorqueCommand`] from the `torque_command` blackboard, waiting for command events with a
//! timeout.
//!
//! The drive creates the services (open-or-create); exactly one drive per robot can hold the
//! `joint_state` writer. Only the drive holding it writes the description (so a refused second
//! drive never overwrites the first one's), and it does so before the endpoint exists, hence
//! before any state. A second drive for the same robot fails with
//! [`ContractOpenError::DriveAlreadyRunning`]; a writer left by a killed drive is cleaned up
//! and the open retried (the restart race).

use core::time::Duration;
use std::time::Instant;

use core::cell::Cell;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{Writer, WriterCreateError};
use iceoryx2::prelude::*;

use super::description::DriveDescription;
use super::error::{
    ContractOpenError, ContractReceiveError, ContractSendError, ContractWaitError, PortError,
};
use super::messages::{JointState, TorqueCommand};
use super::node_counter::create_node;
use super::services::{
    check_writer_entry, cleanup_dead_nodes, open_or_create_blackboard, open_or_create_event,
    read_newest, reader_entry, service_names, writer_owner, BlackboardService, ContractKey,
    EventService, OwnerState, ServiceNames, ENTRY_KEY, EVENT_SAMPLE_READY,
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

    /// Checks `description`, cleans up dead nodes, opens or creates the five services, writes
    /// the description and creates the ports.
    pub fn create(
        self,
        description: &DriveDescription,
    ) -> Result<DriveEndpoint, ContractOpenError> {
        let names = service_names(&self.robot)?;
        description
            .validate()
            .map_err(|source| ContractOpenError::InvalidDescription {
                robot: self.robot.clone(),
                source,
            })?;
        cleanup_dead_nodes()?;
        let node_name = NodeName::new(&format!("halc-drive-{}", self.robot)).map_err(|_| {
            ContractOpenError::InvalidRobotName {
                robot: self.robot.clone(),
                reason: "iceoryx2 rejects the derived node name",
            }
        })?;
        let node = create_node(&node_name)?;

        // The initial value of a new blackboard is never delivered: readers only take values
        // written after they opened (see `DriveEndpoint::receive_command`).
        let initial_state = JointState::zeroed(1).expect("one joint is a valid dof");
        let mut attempt = 0;
        loop {
            attempt += 1;
            let state_service =
                open_or_create_blackboard(&node, &names.joint_state, initial_state)?;
            match state_service.writer_builder().create() {
                Ok(state_writer) => {
                    check_writer_entry::<JointState>(&names.joint_state, &state_writer)?;
                    return finish(
                        self.wait,
                        names,
                        node,
                        (state_service, state_writer),
                        *description,
                    );
                }
                Err(WriterCreateError::ExceedsMaxSupportedWriters) => {
                    match writer_owner(&node, &state_service) {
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
                Err(e) => return Err(port_error(&names.joint_state, "writer", e)),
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

fn finish(
    wait: WaitStrategy,
    names: ServiceNames,
    node: Node<ipc::Service>,
    (state_service, state_writer): (BlackboardService, Writer<ipc::Service, ContractKey>),
    description: DriveDescription,
) -> Result<DriveEndpoint, ContractOpenError> {
    // The description first: it exists (and holds this drive's value) before any state does.
    // A new service starts with it; an existing one (kept open by a reader of an earlier drive)
    // gets it written.
    let description_service =
        open_or_create_blackboard(&node, &names.drive_description, description)?;
    let description_writer = description_service
        .writer_builder()
        .create()
        .map_err(|e| port_error(&names.drive_description, "writer", e))?;
    check_writer_entry::<DriveDescription>(&names.drive_description, &description_writer)?;
    description_writer
        .entry::<DriveDescription>(&ENTRY_KEY)
        .map_err(|e| port_error(&names.drive_description, "writer", e))?
        .update_with_copy(description);
    // A zeroed command is TORQUE_OFF: safe even if it were ever read.
    let initial_command = TorqueCommand::torque_off(1).expect("one joint is a valid dof");
    let command_service = open_or_create_blackboard(&node, &names.torque_command, initial_command)?;
    let state_ready = open_or_create_event(&node, &names.joint_state_ready)?;
    let command_ready = open_or_create_event(&node, &names.torque_command_ready)?;
    let command_reader = command_service
        .reader_builder()
        .create()
        .map_err(|e| port_error(&names.torque_command, "reader", e))?;
    let command_entry = reader_entry::<TorqueCommand>(&names.torque_command, &command_reader)?;
    // History 0: a command written before this drive opened (by a controller of an earlier
    // drive) is not delivered.
    let seen =
        read_newest(&command_entry).map_err(|e| port_error(&names.torque_command, "reader", e))?;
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
        description,
        _description_writer: description_writer,
        _description_service: description_service,
        state_writer,
        command_entry,
        last_command: Cell::new(Some(seen)),
        _command_reader: command_reader,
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
    description: DriveDescription,
    _description_writer: Writer<ipc::Service, ContractKey>,
    _description_service: BlackboardService,
    state_writer: Writer<ipc::Service, ContractKey>,
    command_entry: EntryHandle<ipc::Service, ContractKey, TorqueCommand>,
    /// The last command value taken (its generation marks what is new).
    last_command: Cell<Option<BlackboardValue<TorqueCommand>>>,
    _command_reader: Reader<ipc::Service, ContractKey>,
    state_notifier: Notifier<ipc::Service>,
    command_listener: Listener<ipc::Service>,
    _state_service: BlackboardService,
    command_service: BlackboardService,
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

    /// Shorthand for `builder(robot).create(description)`.
    pub fn create(robot: &str, description: &DriveDescription) -> Result<Self, ContractOpenError> {
        Self::builder(robot).create(description)
    }

    /// The description this drive published.
    pub fn description(&self) -> &DriveDescription {
        &self.description
    }

    /// The service names in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The iceoryx2 node (for dead-node checks off the real-time path).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Writes `state` as the newest joint state and wakes the listeners. Allocation-free.
    ///
    /// The entry's write handle is taken only for the copy, so a drive killed at a random
    /// moment almost never leaves it taken (see [`ContractOpenError::StaleWriterEntry`]).
    pub fn publish_state(&self, state: &JointState) -> Result<(), ContractSendError> {
        self.state_writer
            .entry::<JointState>(&ENTRY_KEY)
            .map_err(ContractSendError::Write)?
            .update_with_copy(*state);
        self.state_notifier
            .notify()
            .map_err(ContractSendError::Notify)?;
        Ok(())
    }

    /// The newest command, if one was written since the last call (or, the first time, since
    /// the endpoint was created). Commands overwritten before this call are not seen: only the
    /// newest matters. Allocation-free.
    pub fn receive_command(&self) -> Result<Option<TorqueCommand>, ContractReceiveError> {
        let last = self.last_command.take();
        if last
            .as_ref()
            .is_some_and(|last| self.command_entry.is_up_to_date(last))
        {
            self.last_command.set(last);
            return Ok(None);
        }
        match read_newest(&self.command_entry) {
            Ok(value) => {
                let command = *value;
                self.last_command.set(Some(value));
                Ok(Some(command))
            }
            Err(e) => {
                self.last_command.set(last);
                Err(e)
            }
        }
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
            // A dead controller is noticed by the watchdog, not here.
            let _dead = self.wait.sleep(&self.command_listener, deadline - now)?;
            if let Some(cmd) = self.receive_command()? {
                return Ok(Some(cmd));
            }
        }
    }

    /// Number of writers currently connected to `torque_command` (0: no controller, 1: one).
    pub fn controller_count(&self) -> usize {
        self.command_service.dynamic_config().number_of_writers()
    }
}
