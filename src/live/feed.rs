//! The writer thread's side of the live view: [`LiveFeed`] is the [`MessageTap`] the record
//! writer offers each encoded message to. It takes a message only if some client subscribed to
//! its channel and the channel's rate limit allows it, copies it once (shared by every client)
//! and hands it to the server thread through a bounded channel with `try_send`: when the server
//! falls behind the message is dropped and counted, the writer never waits.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};

use super::protocol::StatusLevel;
use crate::record::{EventRecord, MessageTap, Severity};

/// Messages the hand-off from the writer to the server thread holds (about 0.4 s of the
/// controller's five channels at 1 kHz).
pub(crate) const HANDOFF_CAPACITY: usize = 2048;

/// What the hand-off carries: a message for the subscribers of its channel, or an event's
/// notification (a `status` message) for every client.
#[derive(Debug)]
pub(crate) enum Handoff {
    Message(Arc<Outgoing>),
    Status { level: StatusLevel, text: String },
}

/// One message on its way to the clients.
#[derive(Debug)]
pub(crate) struct Outgoing {
    /// Channel index (`tap_channels` order).
    pub(crate) channel: usize,
    /// Log time [ns], as in the MCAP file.
    pub(crate) log_time_ns: u64,
    /// The CDR payload, as in the MCAP file.
    pub(crate) payload: Vec<u8>,
}

/// Counters and the subscription mask shared by the feed, the server thread and the handle.
#[derive(Debug, Default)]
pub(crate) struct FeedShared {
    /// Bit `i`: some client subscribes to channel `i` (channels beyond 63 always pass).
    pub(crate) subscribed: AtomicU64,
    /// Messages handed to the server thread.
    pub(crate) offered: AtomicU64,
    /// Messages dropped because the hand-off was full.
    pub(crate) handoff_dropped: AtomicU64,
    /// Messages skipped by a channel's rate limit.
    pub(crate) rate_limited: AtomicU64,
    /// Clients connected now.
    pub(crate) clients: AtomicU64,
}

impl FeedShared {
    pub(crate) fn is_subscribed(&self, channel: usize) -> bool {
        channel >= 64 || self.subscribed.load(Ordering::Relaxed) & (1 << channel) != 0
    }
}

/// The [`MessageTap`] that feeds a live-view server.
pub struct LiveFeed {
    tx: mpsc::SyncSender<Handoff>,
    shared: Arc<FeedShared>,
    /// Per channel: the shortest interval between two messages [ns] (0: no limit).
    min_interval_ns: Vec<u64>,
    /// Per channel: log time of the last message taken.
    last_ns: Vec<Option<u64>>,
}

impl LiveFeed {
    pub(crate) fn new(
        tx: mpsc::SyncSender<Handoff>,
        shared: Arc<FeedShared>,
        min_interval_ns: Vec<u64>,
    ) -> Self {
        let n = min_interval_ns.len();
        Self {
            tx,
            shared,
            min_interval_ns,
            last_ns: vec![None; n],
        }
    }
}

impl MessageTap for LiveFeed {
    fn wants(&mut self, channel: usize, log_time_ns: u64) -> bool {
        if !self.shared.is_subscribed(channel) {
            return false;
        }
        let min = self.min_interval_ns.get(channel).copied().unwrap_or(0);
        let Some(last) = self.last_ns.get_mut(channel) else {
            return true;
        };
        if min > 0 && last.is_some_and(|t| log_time_ns < t.saturating_add(min)) {
            self.shared.rate_limited.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        *last = Some(log_time_ns);
        true
    }

    fn offer(&mut self, channel: usize, log_time_ns: u64, payload: &[u8]) {
        let msg = Arc::new(Outgoing {
            channel,
            log_time_ns,
            payload: payload.to_vec(),
        });
        match self.tx.try_send(Handoff::Message(msg)) {
            Ok(()) => {
                self.shared.offered.fetch_add(1, Ordering::Relaxed);
            }
            Err(mpsc::TrySendError::Full(_)) => {
                self.shared.handoff_dropped.fetch_add(1, Ordering::Relaxed);
            }
            // The server has stopped: nobody is watching any more.
            Err(mpsc::TrySendError::Disconnected(_)) => {}
        }
    }

    fn event(&mut self, event: &EventRecord) {
        if self.shared.clients.load(Ordering::Relaxed) == 0 {
            return;
        }
        let level = match event.severity() {
            Some(Severity::Info) => StatusLevel::Info,
            Some(Severity::Warning) => StatusLevel::Warning,
            Some(Severity::Fault) | None => StatusLevel::Error,
        };
        let text = format!(
            "cycle {}: {}: {}",
            event.cycle,
            event.code_name(),
            event.text()
        );
        if let Err(mpsc::TrySendError::Full(_)) = self.tx.try_send(Handoff::Status { level, text })
        {
            self.shared.handoff_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_subscribed_channels_pass_and_the_rate_limit_thins_them() {
        let (tx, rx) = mpsc::sync_channel(2);
        let shared = Arc::new(FeedShared::default());
        let mut feed = LiveFeed::new(tx, shared.clone(), vec![0, 10_000_000]);
        assert!(!feed.wants(0, 0), "nobody subscribed");
        shared.subscribed.store(0b11, Ordering::Relaxed);
        assert!(
            feed.wants(0, 0) && feed.wants(0, 1),
            "no limit on channel 0"
        );
        // Channel 1 at most every 10 ms of log time.
        let taken: Vec<u64> = (0..50)
            .map(|ms| ms * 1_000_000)
            .filter(|&t| feed.wants(1, t))
            .collect();
        assert_eq!(taken, [0, 10_000_000, 20_000_000, 30_000_000, 40_000_000]);
        assert_eq!(shared.rate_limited.load(Ordering::Relaxed), 45);
        for i in 0..3 {
            feed.offer(0, i, &[1, 2]);
        }
        assert_eq!(shared.offered.load(Ordering::Relaxed), 2);
        assert_eq!(
            shared.handoff_dropped.load(Ordering::Relaxed),
            1,
            "full: dropped"
        );
        let Handoff::Message(first) = rx.try_recv().unwrap() else {
            panic!("a message first")
        };
        assert_eq!(
            (first.channel, first.log_time_ns, &first.payload[..]),
            (0, 0, &[1u8, 2][..])
        );
        let _ = rx.try_recv();
        let ev = EventRecord::new(5, 9, crate::record::EventCode::Other, Severity::Fault, "x");
        feed.event(&ev);
        assert!(rx.try_recv().is_err(), "no client: no notification");
        shared.clients.store(1, Ordering::Relaxed);
        feed.event(&ev);
        match rx.try_recv().unwrap() {
            Handoff::Status { level, text } => {
                assert_eq!(level, StatusLevel::Error);
                assert!(text.starts_with("cycle 9: "), "{text}");
            }
            other => panic!("{other:?}"),
        }
        drop(rx);
        feed.offer(0, 9, &[]);
        assert_eq!(
            shared.handoff_dropped.load(Ordering::Relaxed),
            1,
            "gone: not a drop"
        );
    }
}
