//! The controller daemon's `halc ctl` server: a normal-priority thread that answers requests on
//! `halc/<robot>/ctl`, hands changes to the run's [`super::change_desk`] (which validates and
//! prepares them off the loop thread and hands them to the loop) and replies once the loop has
//! applied them; `status` reads
//! the loop's [`StatusCounters`] (atomics: reading them does not disturb the loop).

use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use super::change_desk::{ChangeDesk, DeskError};
use crate::change::{current_values, ChangeRequest, ChangeSource, NO_SWITCH};
use crate::contract::{
    CtlCommand, CtlOutcome, CtlRequest, CtlResponse, CtlServerPort, CtlServiceError, CtlSource,
};
use crate::experiment::Experiment;
use crate::record::DropCounter;
use crate::rt::StatusCounters;
use crate::trajectory::SwitchTime;

/// How often the server looks for requests.
const POLL: Duration = Duration::from_millis(1);

/// The running server thread.
pub(super) struct CtlServer {
    done: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

impl CtlServer {
    /// Stops the thread (after the loop ended) and waits for it.
    pub(super) fn stop(self) {
        self.done.store(true, Ordering::Relaxed);
        let _ = self.thread.join();
    }
}

/// What the server reads to answer.
pub(super) struct CtlContext {
    pub(super) experiment: Experiment,
    /// The run's change path, shared with the live view's parameter panel.
    pub(super) desk: ChangeDesk,
    pub(super) counters: StatusCounters,
    pub(super) drops: Option<DropCounter>,
    /// Whether the run writes a log (the recorder may also feed only the live view).
    pub(super) recording: bool,
}

/// Starts the server for `robot`; fails if the service cannot be created (another controller
/// for the robot serves it).
pub(super) fn spawn_ctl_server(
    robot: &str,
    context: CtlContext,
) -> Result<CtlServer, CtlServiceError> {
    let done = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    let robot = robot.to_owned();
    let stop = done.clone();
    let thread = std::thread::Builder::new()
        .name("controller-ctl".into())
        .spawn(move || {
            // iceoryx2 ports stay on the thread that made them.
            let port = match CtlServerPort::create(&robot) {
                Ok(port) => {
                    let _ = ready_tx.send(Ok(()));
                    port
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut state = ServerState::new(context);
            while !stop.load(Ordering::Relaxed) {
                state.collect_returns();
                if let Err(e) = port.serve(|request| state.answer(request)) {
                    tracing::warn!("halc ctl server: {e}");
                }
                std::thread::sleep(POLL);
            }
            state.collect_returns();
        })
        .map_err(|e| CtlServiceError::Port {
            robot: String::new(),
            what: "server thread",
            reason: e.to_string(),
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(CtlServer { done, thread }),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(_) => {
            let _ = thread.join();
            Err(CtlServiceError::Port {
                robot: String::new(),
                what: "server thread",
                reason: "it ended before creating the service".into(),
            })
        }
    }
}

struct ServerState {
    context: CtlContext,
}

impl ServerState {
    fn new(context: CtlContext) -> Self {
        Self { context }
    }

    /// Changes the loop handed back: a late ack commits its change; the boxes drop here.
    fn collect_returns(&mut self) {
        self.context.desk.collect_returns();
    }

    fn answer(&mut self, request: &CtlRequest) -> CtlResponse {
        match request.decode() {
            Err(e) => CtlResponse::new(CtlOutcome::Malformed, &format!("malformed request: {e}")),
            Ok(r) if r.command == CtlCommand::Status => {
                CtlResponse::new(CtlOutcome::Ok, &self.status())
            }
            Ok(r) => {
                let source = match r.source {
                    CtlSource::Ctl => ChangeSource::Ctl,
                    CtlSource::Foxglove => ChangeSource::Foxglove,
                };
                self.set(source, r.switch_at_s, r.text)
            }
        }
    }

    fn set(&mut self, source: ChangeSource, switch_at_s: Option<f64>, text: &str) -> CtlResponse {
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let switch = switch_at_s.map_or(SwitchTime::NextPeriodBoundary, SwitchTime::At);
        let request = match ChangeRequest::from_assignments(source, &lines, switch) {
            Ok(request) => request,
            Err(e) => return CtlResponse::new(CtlOutcome::Refused, &e.to_string()),
        };
        let ack = match self.context.desk.set(&request) {
            Ok(ack) => ack,
            Err(e @ DeskError::Refused(_)) => {
                return CtlResponse::new(CtlOutcome::Refused, &e.to_string())
            }
            Err(e @ DeskError::NotApplied { .. }) => {
                return CtlResponse::new(CtlOutcome::NotApplied, &e.to_string())
            }
        };
        let id = ack.id;
        let mut text = format!(
            "applied change {id} at cycle {} (t = {:.3} s)",
            ack.cycle, ack.t_s
        );
        let dt_s = self.context.experiment.dt_s();
        for (joint, &k) in ack.switch_k.iter().enumerate() {
            if k != NO_SWITCH {
                let _ = write!(
                    text,
                    "; joint {joint} switches at {:.3} s (q_d jump {:+.6} rad)",
                    k as f64 * dt_s,
                    ack.jump_rad[joint]
                );
            }
        }
        let mut reply = CtlResponse::new(CtlOutcome::Ok, &text);
        reply.change_id = id;
        reply.cycle = ack.cycle;
        reply.t_s = ack.t_s;
        reply
    }

    /// The loop's state: counters, the parameters in use, the changes applied.
    fn status(&self) -> String {
        let s = self.context.counters.snapshot();
        let mut out = String::new();
        let (robot, kind, values) = self.context.desk.with_config(|c| {
            (
                c.robot.name.clone(),
                c.controller.kind.to_string(),
                current_values(c),
            )
        });
        let _ = writeln!(out, "robot {robot}: running");
        let _ = writeln!(
            out,
            "cycle {} | skipped {} | deadline misses {} | stale {} | lateness last {:.1} us, \
             max {:.1} us | {} {:.6}",
            s.cycles,
            s.skipped,
            s.misses,
            s.stale,
            s.last_lateness_ns as f64 / 1e3,
            s.max_lateness_ns as f64 / 1e3,
            self.context.counters.user_label(),
            s.user
        );
        let drops = self.context.drops.as_ref().map(DropCounter::get);
        let _ = writeln!(
            out,
            "faults: none (a fault stops the run) | record drops {} | recording {}",
            drops.map_or(0, |d| d.total()),
            match &self.context.drops {
                _ if !self.context.recording => "off",
                Some(d) if d.writer_failed() => "FAILED",
                _ => "on",
            }
        );
        let _ = writeln!(out, "changes applied: {}", self.context.desk.applied());
        let _ = writeln!(out, "controller.kind = \"{kind}\"");
        for (key, value) in values {
            let _ = writeln!(out, "{key} = {value}");
        }
        out
    }
}
