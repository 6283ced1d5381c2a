//! The wait-free hand-off of prepared changes into the controller's loop and of applied ones
//! back out.
//!
//! Two `rtrb` SPSC queues: [`ChangeSender`] (a normal-priority thread: the `halc ctl` server,
//! a test) pushes a boxed [`PreparedChange`]; the loop's [`ChangeInbox`] pops at most one at
//! the start of a cycle, applies it ([`ControlCycle::apply_change`]) and pushes a
//! [`ReturnedChange`] back: its [`ChangeAck`] and, unless the recorder took it for the log, the
//! box with the old values, which the sender's thread drops. Moving a box through a queue
//! neither allocates nor frees; nothing on the loop side blocks or locks.

use std::time::{Duration, Instant};

use super::cycle::ControlCycle;
use crate::change::{ChangeAck, PreparedChange};
use crate::record::Recorder;
use crate::summary::SummaryBuilder;

/// Changes on their way in (the sender waits for each one's ack, so one is enough; a little
/// room lets a test queue a few).
const QUEUE_CAPACITY: usize = 4;

/// An applied change on its way out of the loop.
#[derive(Debug)]
pub struct ReturnedChange {
    /// Where it was applied.
    pub ack: ChangeAck,
    /// The change with the old values, when the recorder did not take it (no recording, or a
    /// full ring: then the log misses it, counted as a dropped event).
    pub change: Option<Box<PreparedChange>>,
}

/// The loop's end of the hand-off.
pub struct ChangeInbox {
    incoming: rtrb::Consumer<Box<PreparedChange>>,
    outgoing: rtrb::Producer<ReturnedChange>,
    /// A returned change the full outgoing queue could not take yet; no change is applied
    /// while one waits, so at most one does.
    held: Option<ReturnedChange>,
}

/// The other end: hands changes in, gets them back applied.
pub struct ChangeSender {
    incoming: rtrb::Producer<Box<PreparedChange>>,
    outgoing: rtrb::Consumer<ReturnedChange>,
}

/// Why a change was not handed in or not acknowledged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ChangeHandOffError {
    /// The loop has not taken the changes sent before.
    #[error("the loop has not taken the changes sent before")]
    Full,
    /// No ack within the time given (the loop stopped, or is not running).
    #[error("the loop did not apply the change within {waited_ms} ms")]
    NoAck {
        /// How long we waited [ms].
        waited_ms: u64,
    },
}

/// A connected sender and inbox.
pub fn change_channel() -> (ChangeSender, ChangeInbox) {
    let (in_tx, in_rx) = rtrb::RingBuffer::new(QUEUE_CAPACITY);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(QUEUE_CAPACITY + 1);
    (
        ChangeSender {
            incoming: in_tx,
            outgoing: out_rx,
        },
        ChangeInbox {
            incoming: in_rx,
            outgoing: out_tx,
            held: None,
        },
    )
}

impl ChangeSender {
    /// Hands `change` to the loop; on a full queue it comes back with the error.
    pub fn send(
        &mut self,
        change: Box<PreparedChange>,
    ) -> Result<(), (ChangeHandOffError, Box<PreparedChange>)> {
        self.incoming
            .push(change)
            .map_err(|rtrb::PushError::Full(back)| (ChangeHandOffError::Full, back))
    }

    /// The next applied change, if one came back.
    pub fn try_returned(&mut self) -> Option<ReturnedChange> {
        self.outgoing.pop().ok()
    }

    /// Waits up to `timeout` for the ack of change `id` (polling every 200 us); returned changes
    /// of other ids are dropped on the way.
    pub fn wait_ack(
        &mut self,
        id: u64,
        timeout: Duration,
    ) -> Result<ChangeAck, ChangeHandOffError> {
        let start = Instant::now();
        loop {
            while let Some(returned) = self.try_returned() {
                if returned.ack.id == id {
                    return Ok(returned.ack);
                }
            }
            if start.elapsed() >= timeout {
                return Err(ChangeHandOffError::NoAck {
                    waited_ms: timeout.as_millis() as u64,
                });
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Whether the loop's end is gone (the run ended).
    pub fn loop_gone(&self) -> bool {
        self.incoming.is_abandoned()
    }
}

impl ChangeInbox {
    /// At the start of cycle `k`: applies the next change, if one is waiting (its record stamped
    /// `stamp_ns()`, called only then), and hands it on (to `recorder` for the log, else back to the
    /// sender).
    /// Wait-free and allocation-free (`wait`, for runs that are not real time: the recorder may
    /// wait for room, see [`Recorder::push_change`]). Returns the ack of the change applied.
    pub fn apply_next<R: Copy + Send + 'static>(
        &mut self,
        k: u64,
        stamp_ns: impl FnOnce() -> u64,
        cycle: &mut ControlCycle,
        summary: &mut SummaryBuilder,
        recorder: Option<&mut Recorder<R>>,
        wait: bool,
    ) -> Option<ChangeAck> {
        if let Some(held) = self.held.take() {
            if let Err(rtrb::PushError::Full(back)) = self.outgoing.push(held) {
                self.held = Some(back);
                return None;
            }
        }
        let mut change = self.incoming.pop().ok()?;
        let ack = cycle.apply_change(k, &mut change, summary);
        let change = match recorder {
            Some(rec) => rec.push_change(stamp_ns(), change, wait).err(),
            None => Some(change),
        };
        if let Err(rtrb::PushError::Full(back)) = self.outgoing.push(ReturnedChange { ack, change })
        {
            self.held = Some(back);
        }
        Some(ack)
    }
}
