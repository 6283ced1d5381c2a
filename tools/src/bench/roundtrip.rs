//! State-to-torque round trip: the product path against a bare iceoryx2 ping-pong.
//!
//! Both harnesses run two threads, a "plant" and a "controller", each with its own iceoryx2 node,
//! and measure on the plant side from just before publishing a message to having the answer:
//!
//! - product: the plant publishes a [`JointState`] through a [`DriveEndpoint`] (the arm advanced
//!   by the real RK4 model between round trips), the controller waits for it with
//!   [`ControllerEndpoint::wait_for_state`], runs the real [`ControlCycle::step`] and publishes
//!   the [`TorqueCommand`]; the plant waits with [`DriveEndpoint::wait_for_command`];
//! - bare: the same two message types over two publish-subscribe services with the contract's
//!   settings, each paired with an event service, and the same event waiting
//!   (`Listener::timed_wait`); the answer is a fixed command, no sequence checks, no control.
//!
//! Both threads run at normal priority, unpinned: the figure is the transport and the cycle, not
//! the scheduler.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use halc::contract::{
    monotonic_now_ns, open_or_create_event, ContractOpenError, ContractReceiveError,
    ContractSendError, ContractWaitError, ControllerEndpoint, DriveEndpoint, JointState,
    MessageError, TorqueCommand, EVENT_SAMPLE_READY,
};
use halc::control::LawConfigError;
use halc::experiment::Experiment;
use halc::model::Rk4;
use halc::node::{ControlCycle, CycleStop};
use iceoryx2::prelude::*;
use serde::Serialize;
use thiserror::Error;

use super::dist::Distribution;

/// Round trips run before measuring (connection set-up, caches, page faults).
pub const WARM_UP_ROUND_TRIPS: u64 = 200;

/// Longest wait for an answer before the harness gives up.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// Joints of the messages the bare iceoryx2 ping-pong carries (the paper arm's size).
const BARE_DOF: usize = 2;

/// The product round trip and the control step inside it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProductRoundTrip {
    /// State published -> command received, on the plant side [us].
    pub round_trip: Distribution,
    /// `ControlCycle::step` alone, on the controller side [us].
    pub step: Distribution,
}

/// Why a round-trip harness failed.
#[derive(Debug, Error)]
pub enum RoundTripError {
    /// An endpoint or service could not be opened.
    #[error("{0}")]
    Open(#[from] ContractOpenError),
    /// Publishing failed.
    #[error("{0}")]
    Send(#[from] ContractSendError),
    /// Receiving failed.
    #[error("{0}")]
    Receive(#[from] ContractReceiveError),
    /// Waiting failed.
    #[error("{0}")]
    Wait(#[from] ContractWaitError),
    /// A message could not be built.
    #[error("{0}")]
    Message(#[from] MessageError),
    /// The config does not make a drive description.
    #[error("{0}")]
    Description(#[from] halc::contract::DescriptionError),
    /// The control law could not be built.
    #[error("{0}")]
    Law(#[from] LawConfigError),
    /// The control cycle stopped (fault) during the benchmark.
    #[error("{0}")]
    Cycle(#[from] CycleStop),
    /// A raw iceoryx2 call of the bare harness failed.
    #[error("iceoryx2 {what}: {reason}")]
    Iceoryx2 {
        /// What was attempted.
        what: &'static str,
        /// The error, formatted.
        reason: String,
    },
    /// No answer came within [`ANSWER_TIMEOUT`].
    #[error("no answer to message {seq} within {ANSWER_TIMEOUT:?}")]
    Timeout {
        /// The unanswered message.
        seq: u64,
    },
    /// The answer was not for the message just sent.
    #[error("message {sent} was answered by an answer to {answered}")]
    WrongAnswer {
        /// The message sent.
        sent: u64,
        /// What the answer says it answers.
        answered: u64,
    },
    /// A harness thread could not be started.
    #[error("cannot start a harness thread: {0}")]
    Thread(std::io::Error),
    /// A harness thread panicked.
    #[error("a harness thread panicked")]
    Panicked,
}

fn ice(what: &'static str) -> impl Fn(&dyn core::fmt::Debug) -> RoundTripError {
    move |e| RoundTripError::Iceoryx2 {
        what,
        reason: format!("{e:?}"),
    }
}

/// A name no other harness in this or another process uses.
fn unique_name(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "bench-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn join<T>(
    handle: std::thread::JoinHandle<Result<T, RoundTripError>>,
) -> Result<T, RoundTripError> {
    handle.join().map_err(|_| RoundTripError::Panicked)?
}

/// Runs `round_trips` (after [`WARM_UP_ROUND_TRIPS`]) product round trips of `experiment`.
pub fn product_round_trip(
    experiment: &Experiment,
    round_trips: u64,
) -> Result<ProductRoundTrip, RoundTripError> {
    let robot = unique_name("rt");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let total = WARM_UP_ROUND_TRIPS + round_trips;

    let plant = {
        let (robot, stop, experiment) = (robot.clone(), stop.clone(), experiment.clone());
        std::thread::Builder::new()
            .name("bench-plant".into())
            .spawn(move || -> Result<Vec<u64>, RoundTripError> {
                let result = serve_plant(&robot, &experiment, total, ready_tx);
                stop.store(true, Ordering::Relaxed);
                result
            })
            .map_err(RoundTripError::Thread)?
    };
    // The plant creates the services; the controller opens them.
    if ready_rx.recv_timeout(ANSWER_TIMEOUT).is_err() {
        stop.store(true, Ordering::Relaxed);
        join(plant)?;
        return Err(RoundTripError::Timeout { seq: 0 });
    }
    let controller = {
        let (robot, stop, experiment) = (robot.clone(), stop.clone(), experiment.clone());
        std::thread::Builder::new()
            .name("bench-controller".into())
            .spawn(move || -> Result<Vec<u64>, RoundTripError> {
                let result = serve_controller(&robot, &experiment, &stop, total);
                if result.is_err() {
                    stop.store(true, Ordering::Relaxed);
                }
                result
            })
            .map_err(RoundTripError::Thread)?
    };
    let plant_result = join(plant);
    let controller_result = join(controller);
    let mut rtt = plant_result?;
    let mut step = controller_result?;
    // The controller's first steps answer the handshake and the warm-up.
    let skip = (step.len() as u64).saturating_sub(round_trips) as usize;
    let mut step = step.split_off(skip.min(step.len()));
    Ok(ProductRoundTrip {
        round_trip: Distribution::from_ns(&mut rtt),
        step: Distribution::from_ns(&mut step),
    })
}

/// The plant side of the product harness: returns the measured round trips [ns].
fn serve_plant(
    robot: &str,
    experiment: &Experiment,
    total: u64,
    ready: mpsc::Sender<()>,
) -> Result<Vec<u64>, RoundTripError> {
    let description = halc::experiment::drive_description(
        &experiment.config,
        "bench-plant",
        halc::config::PlantClock::Lockstep,
    )?;
    let endpoint = DriveEndpoint::create(robot, &description)?;
    let _ = ready.send(());
    let model = experiment.plant_model();
    let mut arm = experiment.plant_initial_state();
    let dof = experiment.dof();
    let mut rk4 = Rk4::new(dof);
    let substeps = experiment.substeps();
    let dt_s = experiment.dt_s();
    let mut state = JointState::from_slices(arm.q.as_slice(), arm.qd.as_slice(), &vec![0.0; dof])?;

    // Handshake: state 0 until the controller answers (it may not be subscribed yet).
    let waited = std::time::Instant::now();
    let mut command = loop {
        state.stamp_ns = monotonic_now_ns();
        endpoint.publish_state(&state)?;
        if let Some(c) = endpoint.wait_for_command(Duration::from_millis(5))? {
            break c;
        }
        if waited.elapsed() > ANSWER_TIMEOUT {
            return Err(RoundTripError::Timeout { seq: 0 });
        }
    };
    let mut samples = Vec::with_capacity(total as usize);
    for i in 0..total {
        let tau = &command.tau[..dof];
        rk4.step(&model, &mut arm, tau, dt_s, substeps);
        state.seq = i + 1;
        state.q[..dof].copy_from_slice(arm.q.as_slice());
        state.qd[..dof].copy_from_slice(arm.qd.as_slice());
        state.tau_applied[..dof].copy_from_slice(tau);
        state.last_command_seq = command.seq;
        let t0 = monotonic_now_ns();
        state.stamp_ns = t0;
        endpoint.publish_state(&state)?;
        command = endpoint
            .wait_for_command(ANSWER_TIMEOUT)?
            .ok_or(RoundTripError::Timeout { seq: state.seq })?;
        let t1 = monotonic_now_ns();
        if command.answers_seq != state.seq {
            return Err(RoundTripError::WrongAnswer {
                sent: state.seq,
                answered: command.answers_seq,
            });
        }
        if i >= WARM_UP_ROUND_TRIPS {
            samples.push(t1 - t0);
        }
    }
    Ok(samples)
}

/// The controller side of the product harness: returns the step times [ns].
fn serve_controller(
    robot: &str,
    experiment: &Experiment,
    stop: &AtomicBool,
    total: u64,
) -> Result<Vec<u64>, RoundTripError> {
    let mut endpoint = ControllerEndpoint::open(robot)?;
    let mut cycle = ControlCycle::new(experiment)?;
    let mut steps = Vec::with_capacity(total as usize + 1);
    let mut k = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some(state) = endpoint.wait_for_state(Duration::from_millis(50))? else {
            continue;
        };
        let t0 = monotonic_now_ns();
        let out = cycle.step(k, &state)?;
        let t1 = monotonic_now_ns();
        let mut command = out.command;
        command.stamp_ns = t1;
        endpoint.publish_command(&command)?;
        steps.push(t1 - t0);
        k += 1;
    }
    Ok(steps)
}

/// Runs `round_trips` (after [`WARM_UP_ROUND_TRIPS`]) bare iceoryx2 ping-pongs with the product's
/// message types and event waiting; returns the round trips [us].
pub fn bare_ping_pong(round_trips: u64) -> Result<Distribution, RoundTripError> {
    let base = unique_name("pp");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let total = WARM_UP_ROUND_TRIPS + round_trips;
    let pinger = {
        let (base, stop) = (base.clone(), stop.clone());
        std::thread::Builder::new()
            .name("bench-ping".into())
            .spawn(move || -> Result<Vec<u64>, RoundTripError> {
                let result = ping(&base, total, ready_tx);
                stop.store(true, Ordering::Relaxed);
                result
            })
            .map_err(RoundTripError::Thread)?
    };
    if ready_rx.recv_timeout(ANSWER_TIMEOUT).is_err() {
        stop.store(true, Ordering::Relaxed);
        join(pinger)?;
        return Err(RoundTripError::Timeout { seq: 0 });
    }
    let ponger = {
        let (base, stop) = (base.clone(), stop.clone());
        std::thread::Builder::new()
            .name("bench-pong".into())
            .spawn(move || -> Result<(), RoundTripError> {
                let result = pong(&base, &stop);
                if result.is_err() {
                    stop.store(true, Ordering::Relaxed);
                }
                result
            })
            .map_err(RoundTripError::Thread)?
    };
    let ping_result = join(pinger);
    let pong_result = join(ponger);
    let mut samples = ping_result?;
    pong_result?;
    Ok(Distribution::from_ns(&mut samples))
}

/// A raw iceoryx2 publish-subscribe service.
type BarePubSub<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// Plain iceoryx2 publish-subscribe with the contract's semantics (history 0, only the newest
/// sample kept), the textbook iceoryx2 ping-pong the product's blackboard transport is
/// compared with.
fn bare_pubsub<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> Result<BarePubSub<T>, RoundTripError> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(4)
        .open_or_create()
        .map_err(|e| ice("publish-subscribe service")(&e))
}

/// The four raw iceoryx2 services of the bare ping-pong.
struct BareServices {
    _node: Node<ipc::Service>,
    ping: BarePubSub<JointState>,
    pong: BarePubSub<TorqueCommand>,
    ping_ready: halc::contract::EventService,
    pong_ready: halc::contract::EventService,
}

fn bare_services(base: &str, side: &str) -> Result<BareServices, RoundTripError> {
    let node_name = NodeName::new(&format!("{base}-{side}")).map_err(|e| ice("node name")(&e))?;
    // The node counter is guarded like the daemon's (see `halc::contract::create_node`).
    let node = halc::contract::create_node(&node_name).map_err(|e| ice("node")(&e))?;
    let name = |suffix: &str| {
        ServiceName::new(&format!("halc-bench/{base}/{suffix}"))
            .map_err(|e| ice("service name")(&e))
    };
    Ok(BareServices {
        ping: bare_pubsub::<JointState>(&node, &name("ping")?)?,
        pong: bare_pubsub::<TorqueCommand>(&node, &name("pong")?)?,
        ping_ready: open_or_create_event(&node, &name("ping_ready")?)?,
        pong_ready: open_or_create_event(&node, &name("pong_ready")?)?,
        _node: node,
    })
}

fn ping(base: &str, total: u64, ready: mpsc::Sender<()>) -> Result<Vec<u64>, RoundTripError> {
    let s = bare_services(base, "ping")?;
    let publisher = s
        .ping
        .publisher_builder()
        .create()
        .map_err(|e| ice("publisher")(&e))?;
    let subscriber = s
        .pong
        .subscriber_builder()
        .create()
        .map_err(|e| ice("subscriber")(&e))?;
    let notifier = s
        .ping_ready
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_READY))
        .create()
        .map_err(|e| ice("notifier")(&e))?;
    let listener = s
        .pong_ready
        .listener_builder()
        .create()
        .map_err(|e| ice("listener")(&e))?;
    let _ = ready.send(());
    let mut message = JointState::zeroed(BARE_DOF)?;
    let receive = || -> Result<Option<TorqueCommand>, RoundTripError> {
        let mut newest = None;
        while let Some(sample) = subscriber.receive().map_err(|e| ice("receive")(&e))? {
            newest = Some(*sample);
        }
        Ok(newest)
    };
    // Handshake: ping 0 until the ponger answers (it may not be subscribed yet).
    let waited = std::time::Instant::now();
    loop {
        publisher.send_copy(message).map_err(|e| ice("send")(&e))?;
        notifier.notify().map_err(|e| ice("notify")(&e))?;
        listener
            .timed_wait(|_| {}, Duration::from_millis(5))
            .map_err(|e| ice("wait")(&e))?;
        if receive()?.is_some() {
            break;
        }
        if waited.elapsed() > ANSWER_TIMEOUT {
            return Err(RoundTripError::Timeout { seq: 0 });
        }
    }
    let mut samples = Vec::with_capacity(total as usize);
    for i in 0..total {
        message.seq = i + 1;
        let t0 = monotonic_now_ns();
        message.stamp_ns = t0;
        publisher.send_copy(message).map_err(|e| ice("send")(&e))?;
        notifier.notify().map_err(|e| ice("notify")(&e))?;
        let answer = loop {
            if let Some(a) = receive()? {
                break a;
            }
            if monotonic_now_ns() - t0 > ANSWER_TIMEOUT.as_nanos() as u64 {
                return Err(RoundTripError::Timeout { seq: message.seq });
            }
            listener
                .timed_wait(|_| {}, ANSWER_TIMEOUT)
                .map_err(|e| ice("wait")(&e))?;
        };
        let t1 = monotonic_now_ns();
        if answer.answers_seq != message.seq {
            return Err(RoundTripError::WrongAnswer {
                sent: message.seq,
                answered: answer.answers_seq,
            });
        }
        if i >= WARM_UP_ROUND_TRIPS {
            samples.push(t1 - t0);
        }
    }
    Ok(samples)
}

fn pong(base: &str, stop: &AtomicBool) -> Result<(), RoundTripError> {
    let s = bare_services(base, "pong")?;
    let publisher = s
        .pong
        .publisher_builder()
        .create()
        .map_err(|e| ice("publisher")(&e))?;
    let subscriber = s
        .ping
        .subscriber_builder()
        .create()
        .map_err(|e| ice("subscriber")(&e))?;
    let notifier = s
        .pong_ready
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_SAMPLE_READY))
        .create()
        .map_err(|e| ice("notifier")(&e))?;
    let listener = s
        .ping_ready
        .listener_builder()
        .create()
        .map_err(|e| ice("listener")(&e))?;
    let mut answer = TorqueCommand::enabled(&[0.0; BARE_DOF])?;
    while !stop.load(Ordering::Relaxed) {
        let mut newest = None;
        while let Some(sample) = subscriber.receive().map_err(|e| ice("receive")(&e))? {
            newest = Some(sample.seq);
        }
        match newest {
            Some(seq) => {
                answer.seq += 1;
                answer.answers_seq = seq;
                publisher.send_copy(answer).map_err(|e| ice("send")(&e))?;
                notifier.notify().map_err(|e| ice("notify")(&e))?;
            }
            None => {
                listener
                    .timed_wait(|_| {}, Duration::from_millis(50))
                    .map_err(|e| ice("wait")(&e))?;
            }
        }
    }
    Ok(())
}
