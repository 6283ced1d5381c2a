//! The bridge's side of the wire: ethercrab's frames over this crate's raw socket, pumped on
//! the calling thread.
//!
//! ethercrab's own std `tx_rx_task` ends for good on a frame it cannot match, e.g. an answer
//! that arrives after its PDU gave up; on a loaded machine that is a dead bridge. [`Link`]
//! polls an ethercrab future itself, sends the frames it queues, hands every received frame
//! to it and counts the ones it cannot match instead. Every wait is bounded by a deadline, so a
//! dead link costs at most that long; the cyclic exchange uses no other thread.

use std::future::Future;
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};

use ethercrab::{PduRx, PduTx};

use crate::raw_socket::{RawSocket, SocketIoError};

/// Largest Ethernet frame the link receives.
const FRAME_BUFFER: usize = 1536;
/// Longest single wait for the socket while a future is pending: timers inside ethercrab's
/// futures are checked at least this often.
const POLL_SLICE: Duration = Duration::from_micros(200);

/// Why a future did not complete on the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A frame could not be sent: the interface is down or gone.
    #[error("cannot send on the EtherCAT interface")]
    Send(#[source] SocketIoError),
    /// Receiving failed.
    #[error("cannot receive on the EtherCAT interface")]
    Receive(#[source] SocketIoError),
    /// No answer before the deadline; the future was dropped (its frame released).
    #[error("no answer within {0:?}")]
    Timeout(Duration),
}

/// Frames the link could not hand over.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames sent.
    pub sent: u64,
    /// Frames received and matched to a PDU in flight.
    pub received: u64,
    /// Frames received that matched nothing (late answers to abandoned exchanges, foreign
    /// EtherCAT traffic).
    pub unmatched: u64,
}

/// ethercrab's PDU loop on a raw socket.
pub struct Link {
    socket: RawSocket,
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    buf: Box<[u8; FRAME_BUFFER]>,
    counters: LinkCounters,
}

impl Link {
    /// The link over `socket` for the PDU loop halves of one `PduStorage`.
    pub fn new(socket: RawSocket, tx: PduTx<'static>, rx: PduRx<'static>) -> Self {
        Self {
            socket,
            tx,
            rx,
            buf: Box::new([0; FRAME_BUFFER]),
            counters: LinkCounters::default(),
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Runs `future` (one of ethercrab's, on the MainDevice of this link's storage) to its
    /// end, or gives up at `timeout` from now and drops it. Does not allocate.
    pub fn run<F: Future>(&mut self, future: F, timeout: Duration) -> Result<F::Output, LinkError> {
        let deadline = Instant::now() + timeout;
        let mut future = std::pin::pin!(future);
        // The link polls again after every frame and every slice: no waker is needed.
        let mut cx = Context::from_waker(Waker::noop());
        loop {
            if let Poll::Ready(out) = future.as_mut().poll(&mut cx) {
                return Ok(out);
            }
            self.send_pending()?;
            // Answers that came while sending, before waiting.
            if self.receive_all()? {
                continue;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(LinkError::Timeout(timeout));
            }
            let wait = (deadline - now).min(POLL_SLICE);
            let (readable, _) = self.socket.wait(None, wait).map_err(LinkError::Receive)?;
            if readable {
                self.receive_all()?;
            }
        }
    }

    fn send_pending(&mut self) -> Result<(), LinkError> {
        while let Some(frame) = self.tx.next_sendable_frame() {
            let mut failure = None;
            let sent = frame.send_blocking(|bytes| match self.socket.send(bytes) {
                Ok(()) => Ok(bytes.len()),
                Err(e) => {
                    failure = Some(e);
                    Err(ethercrab::error::Error::SendFrame)
                }
            });
            match (sent, failure) {
                (Ok(_), _) => self.counters.sent += 1,
                (Err(_), Some(e)) => return Err(LinkError::Send(e)),
                (Err(e), None) => {
                    return Err(LinkError::Send(SocketIoError::Send {
                        len: 0,
                        source: std::io::Error::other(e.to_string()),
                    }))
                }
            }
        }
        Ok(())
    }

    /// Hands every waiting frame to ethercrab; whether any matched.
    fn receive_all(&mut self) -> Result<bool, LinkError> {
        let mut matched = false;
        while let Some(n) = self
            .socket
            .receive(&mut self.buf[..])
            .map_err(LinkError::Receive)?
        {
            match self.rx.receive_frame(&self.buf[..n]) {
                Ok(ethercrab::ReceiveAction::Processed) => {
                    self.counters.received += 1;
                    matched = true;
                }
                // Not EtherCAT or our own frame seen again.
                Ok(ethercrab::ReceiveAction::Ignored) => {}
                Err(_) => self.counters.unmatched += 1,
            }
        }
        Ok(matched)
    }
}
