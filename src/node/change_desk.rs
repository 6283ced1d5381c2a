//! The controller's one way in for online changes, whoever asks: `halc ctl` (through the ctl
//! server, [`super::ctl_server`]) and the live view's parameter panel
//! ([`super::live_parameters`]) both hand a [`ChangeRequest`] to the [`ChangeDesk`], which
//! validates and prepares it against the run's current parameters ([`ChangeBuilder`]), hands it
//! to the loop ([`ChangeSender`]), waits for the loop's ack and commits it.
//!
//! Both callers are normal-priority threads of the controller process; the desk's state is
//! behind a mutex that only they take (never the loop thread, which sees only the wait-free
//! hand-off). One change is on its way at a time, so a second caller waits for the first one's
//! ack (about one cycle). [`ChangeDesk::applied`] counts committed changes, for readers that
//! want to know when the parameters changed (the parameter panel's subscribers).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use super::change_inbox::ChangeSender;
use crate::change::{ChangeAck, ChangeBuilder, ChangeError, ChangeRequest};
use crate::config::Config;
use crate::experiment::Experiment;
use crate::rt::StatusCounters;

/// How long a request waits for the loop to apply its change.
const APPLY_TIMEOUT: Duration = Duration::from_secs(2);

/// Why a change request did not take effect.
#[derive(Debug, thiserror::Error)]
pub enum DeskError {
    /// Refused whole (names the key and the reason); the run is untouched.
    #[error(transparent)]
    Refused(#[from] ChangeError),
    /// Accepted but not applied: the loop has ended, or did not take it in time (then a
    /// later ack still commits it).
    #[error("change {id}: {reason}")]
    NotApplied {
        /// The change's id.
        id: u64,
        /// Why.
        reason: String,
    },
}

struct DeskState {
    builder: ChangeBuilder,
    sender: ChangeSender,
    /// The loop's counters: the run's time for stated switch times.
    counters: StatusCounters,
    dt_s: f64,
}

/// The shared change path of one controller run (cheap to clone: a handle).
#[derive(Clone)]
pub(crate) struct ChangeDesk {
    state: Arc<Mutex<DeskState>>,
    applied: Arc<AtomicU64>,
}

impl ChangeDesk {
    /// A desk for a run of `experiment` whose loop takes changes from `sender`'s inbox.
    pub(crate) fn new(
        experiment: &Experiment,
        sender: ChangeSender,
        counters: StatusCounters,
    ) -> Self {
        Self {
            state: Arc::new(Mutex::new(DeskState {
                builder: ChangeBuilder::new(experiment),
                sender,
                counters,
                dt_s: experiment.dt_s(),
            })),
            applied: Arc::new(AtomicU64::new(0)),
        }
    }

    fn lock(&self) -> MutexGuard<'_, DeskState> {
        // A caller that panicked left the builder consistent (prepare and commit are whole).
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Changes committed so far (from any source).
    pub(crate) fn applied(&self) -> u64 {
        self.applied.load(Ordering::Acquire)
    }

    /// Commits late acks and drops the changes the loop handed back.
    pub(crate) fn collect_returns(&self) {
        let mut state = self.lock();
        self.collect(&mut state);
    }

    fn collect(&self, state: &mut DeskState) {
        while let Some(returned) = state.sender.try_returned() {
            if state.builder.commit(&returned.ack) {
                self.applied.fetch_add(1, Ordering::AcqRel);
            }
        }
    }

    /// Reads the run's current parameters (every committed change applied).
    pub(crate) fn with_config<T>(&self, read: impl FnOnce(&Config) -> T) -> T {
        read(self.lock().builder.config())
    }

    /// Validates `request`, hands it to the loop and waits until the loop applied it: one
    /// change, every key in the same cycle, or refused whole.
    pub(crate) fn set(&self, request: &ChangeRequest) -> Result<ChangeAck, DeskError> {
        let mut state = self.lock();
        self.collect(&mut state);
        // The loop's cycle count: never behind its trajectory time (during the move to the
        // start it is ahead, so a stated time is judged conservatively).
        let now_s = state.counters.snapshot().cycles as f64 * state.dt_s;
        state.builder.set_trajectory_time(now_s);
        let change = state.builder.prepare(request)?;
        let id = change.id();
        if state.sender.loop_gone() {
            state.builder.abandon();
            return Err(DeskError::NotApplied {
                id,
                reason: "the loop has ended".into(),
            });
        }
        if let Err((e, _change)) = state.sender.send(change) {
            state.builder.abandon();
            return Err(DeskError::NotApplied {
                id,
                reason: e.to_string(),
            });
        }
        let ack = state
            .sender
            .wait_ack(id, APPLY_TIMEOUT)
            // Still pending: a later ack commits it (collect_returns).
            .map_err(|e| DeskError::NotApplied {
                id,
                reason: e.to_string(),
            })?;
        if state.builder.commit(&ack) {
            self.applied.fetch_add(1, Ordering::AcqRel);
        }
        Ok(ack)
    }
}
