//! The `halc/<robot>/ctl` request-response service: its settings, the controller's server
//! port and `halc ctl`'s one-shot call. The message layouts are in [`super::ctl`].

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory;

use super::ctl::{CtlRequest, CtlResponse};
use super::error::ContractOpenError;
use super::node_counter::create_node;
use super::services::service_names;

/// Settings of the ctl service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CtlSettings {
    /// One server: the robot's controller.
    pub max_servers: usize,
    /// `halc ctl` processes at a time.
    pub max_clients: usize,
    /// Nodes that may open the service.
    pub max_nodes: usize,
    /// Requests one client may have open (`halc ctl` sends one).
    pub max_active_requests_per_client: usize,
}

/// The settings server and clients request.
pub const fn ctl_settings() -> CtlSettings {
    CtlSettings {
        max_servers: 1,
        max_clients: 8,
        max_nodes: 10,
        max_active_requests_per_client: 1,
    }
}

type CtlFactory = PortFactory<ipc::Service, CtlRequest, (), CtlResponse, ()>;

/// Why the ctl service could not be served or called.
#[derive(Debug, thiserror::Error)]
pub enum CtlServiceError {
    /// The robot name or the node.
    #[error(transparent)]
    Open(#[from] ContractOpenError),
    /// No controller serves the robot.
    #[error(
        "no controller is running for robot `{robot}` (service `halc/{robot}/ctl` not found): \
         start `halc run` or `halc launch` first"
    )]
    NoController {
        /// The robot.
        robot: String,
    },
    /// The service exists but could not be opened or created (another layout, settings).
    #[error("service `halc/{robot}/ctl`: {reason}")]
    Service {
        /// The robot.
        robot: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// A port could not be created or used.
    #[error("service `halc/{robot}/ctl`: {what}: {reason}")]
    Port {
        /// The robot.
        robot: String,
        /// What failed.
        what: &'static str,
        /// iceoryx2's error.
        reason: String,
    },
    /// No reply in time.
    #[error(
        "the controller of robot `{robot}` did not answer within {waited_ms} ms (it may be \
         stopping)"
    )]
    NoReply {
        /// The robot.
        robot: String,
        /// How long [ms].
        waited_ms: u64,
    },
}

fn builder_for<'a>(
    node: &'a Node<ipc::Service>,
    name: &'a ServiceName,
) -> iceoryx2::service::builder::request_response::Builder<
    CtlRequest,
    (),
    CtlResponse,
    (),
    ipc::Service,
> {
    let s = ctl_settings();
    node.service_builder(name)
        .request_response::<CtlRequest, CtlResponse>()
        .max_servers(s.max_servers)
        .max_clients(s.max_clients)
        .max_nodes(s.max_nodes)
        .max_active_requests_per_client(s.max_active_requests_per_client)
}

/// The controller's end: a server port on `halc/<robot>/ctl`.
pub struct CtlServerPort {
    robot: String,
    server: Server<ipc::Service, CtlRequest, (), CtlResponse, ()>,
    _service: CtlFactory,
    _node: Node<ipc::Service>,
}

impl CtlServerPort {
    /// Creates the service for `robot` (one controller per robot: a second one fails).
    pub fn create(robot: &str) -> Result<Self, CtlServiceError> {
        let names = service_names(robot)?;
        let node = create_node(&NodeName::new("halc-ctl-server").expect("a valid node name"))?;
        let service =
            builder_for(&node, &names.ctl)
                .create()
                .map_err(|e| CtlServiceError::Service {
                    robot: robot.to_owned(),
                    reason: format!("{e:?}"),
                })?;
        let server = service
            .server_builder()
            .create()
            .map_err(|e| CtlServiceError::Port {
                robot: robot.to_owned(),
                what: "server",
                reason: format!("{e:?}"),
            })?;
        Ok(Self {
            robot: robot.to_owned(),
            server,
            _service: service,
            _node: node,
        })
    }

    /// Answers every request waiting with `answer`; returns how many. Never blocks.
    pub fn serve(
        &self,
        mut answer: impl FnMut(&CtlRequest) -> CtlResponse,
    ) -> Result<usize, CtlServiceError> {
        let port_err = |what, e: &dyn core::fmt::Debug| CtlServiceError::Port {
            robot: self.robot.clone(),
            what,
            reason: format!("{e:?}"),
        };
        let mut served = 0;
        while let Some(active) = self.server.receive().map_err(|e| port_err("receive", &e))? {
            let reply = answer(&active);
            let response = active
                .loan_uninit()
                .map_err(|e| port_err("loan a response", &e))?;
            response
                .write_payload(reply)
                .send()
                .map_err(|e| port_err("send the response", &e))?;
            served += 1;
        }
        Ok(served)
    }
}

/// Sends `request` to the controller of `robot` and waits up to `timeout` for its reply.
pub fn ctl_call(
    robot: &str,
    request: &CtlRequest,
    timeout: Duration,
) -> Result<CtlResponse, CtlServiceError> {
    let names = service_names(robot)?;
    let node = create_node(&NodeName::new("halc-ctl").expect("a valid node name"))?;
    let exists = ipc::Service::does_exist(
        &names.ctl,
        Config::global_config(),
        MessagingPattern::RequestResponse,
    )
    .unwrap_or(false);
    if !exists {
        return Err(CtlServiceError::NoController {
            robot: robot.to_owned(),
        });
    }
    let service = builder_for(&node, &names.ctl)
        .open()
        .map_err(|e| CtlServiceError::Service {
            robot: robot.to_owned(),
            reason: format!("{e:?}"),
        })?;
    let port_err = |what, e: &dyn core::fmt::Debug| CtlServiceError::Port {
        robot: robot.to_owned(),
        what,
        reason: format!("{e:?}"),
    };
    let client: Client<ipc::Service, CtlRequest, (), CtlResponse, ()> = service
        .client_builder()
        .create()
        .map_err(|e| port_err("client", &e))?;
    let pending = client
        .loan_uninit()
        .map_err(|e| port_err("loan a request", &e))?
        .write_payload(*request)
        .send()
        .map_err(|e| port_err("send the request", &e))?;
    let start = Instant::now();
    loop {
        if let Some(response) = pending.receive().map_err(|e| port_err("receive", &e))? {
            return Ok(*response);
        }
        if start.elapsed() >= timeout {
            return Err(CtlServiceError::NoReply {
                robot: robot.to_owned(),
                waited_ms: timeout.as_millis() as u64,
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}
