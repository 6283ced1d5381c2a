//! The live view's server thread: one thread, non-blocking sockets. Each turn it accepts new
//! connections, advances their handshakes, moves the messages the feed handed over into the
//! queues of the clients that subscribed to them, reads what each client sent, and writes each
//! client as much as its socket takes without blocking. A client whose socket is full simply
//! stops being written to: its queue drops its oldest messages until it reads again.
//!
//! Writing to a socket whose peer has gone gives `EPIPE` (Rust binaries ignore `SIGPIPE`), an
//! error that ends that client only.

use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use tungstenite::handshake::server::{Callback, ErrorResponse, Request, Response, ServerHandshake};
use tungstenite::handshake::{HandshakeError, MidHandshake};
use tungstenite::http::{HeaderValue, StatusCode};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

use super::client_queue::ClientQueue;
use super::feed::{FeedShared, Handoff, Outgoing};
use super::protocol::{self, ClientOp, StatusLevel, Subscription};
use super::{LiveClientStats, LiveStats, ParameterStore, ParameterValue, MAX_CLIENTS};
use crate::record::TapChannel;

/// A handshake not done by then is abandoned.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// The thread's pause between turns.
const TURN: Duration = Duration::from_millis(1);
/// Hand-off messages moved into client queues per turn.
const FAN_OUT_PER_TURN: usize = 8192;
/// Frames read from one client per turn.
const READS_PER_TURN: usize = 64;
/// Frames written to one client per turn before its socket is flushed.
const WRITES_PER_TURN: usize = 256;
/// JSON replies waiting for one client; a client that keeps asking without reading is dropped.
const MAX_CONTROL_QUEUE: usize = 256;
/// Largest frame or message a client may send [bytes].
const MAX_CLIENT_MESSAGE: usize = 1 << 20;
/// How often the shared figures are refreshed.
const STATS_EVERY: Duration = Duration::from_millis(100);
/// After a stop: how long the last queued messages may take to go out.
const FINAL_FLUSH: Duration = Duration::from_millis(200);

/// What the thread is built from.
pub(crate) struct ServerParts {
    pub(crate) listener: TcpListener,
    pub(crate) rx: mpsc::Receiver<Handoff>,
    pub(crate) channels: Vec<TapChannel>,
    pub(crate) shared: Arc<FeedShared>,
    pub(crate) queue_len: usize,
    pub(crate) name: String,
    pub(crate) metadata: BTreeMap<String, String>,
    pub(crate) parameters: Option<Box<dyn ParameterStore>>,
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) stats: Arc<Mutex<LiveStats>>,
}

/// Answers the handshake with the subprotocol the client offered and we speak, or a 400.
struct Negotiator {
    chosen: Rc<Cell<Option<&'static str>>>,
}

impl Callback for Negotiator {
    fn on_request(
        self,
        request: &Request,
        mut response: Response,
    ) -> Result<Response, ErrorResponse> {
        let offers = request
            .headers()
            .get_all("sec-websocket-protocol")
            .iter()
            .filter_map(|v| v.to_str().ok());
        match protocol::negotiate(offers) {
            Some(chosen) => {
                response
                    .headers_mut()
                    .insert("sec-websocket-protocol", HeaderValue::from_static(chosen));
                self.chosen.set(Some(chosen));
                Ok(response)
            }
            None => {
                let mut refusal = ErrorResponse::new(Some(format!(
                    "expected a Sec-WebSocket-Protocol of {} or {}",
                    protocol::SUBPROTOCOL_SDK,
                    protocol::SUBPROTOCOL_WS
                )));
                *refusal.status_mut() = StatusCode::BAD_REQUEST;
                Err(refusal)
            }
        }
    }
}

struct Pending {
    mid: MidHandshake<ServerHandshake<TcpStream, Negotiator>>,
    chosen: Rc<Cell<Option<&'static str>>>,
    peer: SocketAddr,
    since: Instant,
}

struct Client {
    stats: LiveClientStats,
    ws: WebSocket<TcpStream>,
    subs: Vec<(u32, usize)>,
    queue: ClientQueue<(u32, Arc<Outgoing>)>,
    control: VecDeque<String>,
    flush_pending: bool,
    /// Parameters whose updates it subscribed to.
    parameter_subs: BTreeSet<String>,
}

/// Why a client is dropped.
enum Gone {
    Closed,
    Error(String),
}

/// What every client's handling reads: the channels and the parameter store.
struct Context {
    channels: Vec<TapChannel>,
    parameters: Option<Box<dyn ParameterStore>>,
}

pub(crate) struct ServerThread {
    listener: TcpListener,
    rx: mpsc::Receiver<Handoff>,
    ctx: Context,
    shared: Arc<FeedShared>,
    queue_len: usize,
    name: String,
    metadata: serde_json::Value,
    session_id: String,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<LiveStats>>,
    address: String,
    pending: Vec<Pending>,
    clients: Vec<Client>,
    gone: Vec<LiveClientStats>,
    next_id: u64,
    refused: u64,
    ws_config: WebSocketConfig,
}

impl ServerThread {
    pub(crate) fn new(p: ServerParts) -> Self {
        let address = p
            .listener
            .local_addr()
            .map(|a| a.to_string())
            .unwrap_or_default();
        let ws_config = WebSocketConfig::default()
            .read_buffer_size(4096)
            .write_buffer_size(64 * 1024)
            .max_write_buffer_size(8 << 20)
            .max_message_size(Some(MAX_CLIENT_MESSAGE))
            .max_frame_size(Some(MAX_CLIENT_MESSAGE));
        Self {
            listener: p.listener,
            rx: p.rx,
            ctx: Context {
                channels: p.channels,
                parameters: p.parameters,
            },
            shared: p.shared,
            queue_len: p.queue_len,
            name: p.name,
            metadata: serde_json::to_value(p.metadata).unwrap_or_default(),
            session_id: crate::rt::monotonic_now_ns().to_string(),
            stop: p.stop,
            stats: p.stats,
            address,
            pending: Vec::new(),
            clients: Vec::new(),
            gone: Vec::new(),
            next_id: 1,
            refused: 0,
            ws_config,
        }
    }

    /// Serves until the stop flag is set, then sends what is queued (briefly), closes every
    /// connection and returns the final figures.
    pub(crate) fn run(mut self) -> LiveStats {
        let mut last_stats = Instant::now();
        while !self.stop.load(Ordering::Relaxed) {
            self.turn(true);
            if last_stats.elapsed() >= STATS_EVERY {
                self.publish_stats();
                last_stats = Instant::now();
            }
            std::thread::sleep(TURN);
        }
        let deadline = Instant::now() + FINAL_FLUSH;
        loop {
            self.turn(false);
            let busy = self
                .clients
                .iter()
                .any(|c| !c.flush_pending && (c.queue.len() > 0 || !c.control.is_empty()));
            if !busy || Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(TURN);
        }
        let unadvertise = protocol::unadvertise(self.ctx.channels.len());
        for mut c in std::mem::take(&mut self.clients) {
            // Best effort: a client that does not read gets its socket closed all the same.
            let _ = c.ws.write(Message::Text(unadvertise.clone().into()));
            let _ = c.ws.close(None);
            let _ = c.ws.flush();
            c.stats.connected = false;
            self.retire(c, "the run ended");
        }
        self.publish_stats();
        self.snapshot()
    }

    fn turn(&mut self, accept: bool) {
        if accept {
            self.accept();
            self.advance_handshakes();
        }
        self.fan_out();
        self.parameter_updates();
        let mut i = 0;
        while i < self.clients.len() {
            let result = serve_client(&mut self.clients[i], &mut self.ctx);
            match result {
                Ok(changed_subscriptions) => {
                    if changed_subscriptions {
                        self.update_mask();
                    }
                    i += 1;
                }
                Err(gone) => {
                    let c = self.clients.swap_remove(i);
                    let why = match gone {
                        Gone::Closed => "closed".to_owned(),
                        Gone::Error(e) => e,
                    };
                    self.retire(c, &why);
                    self.update_mask();
                }
            }
        }
    }

    fn accept(&mut self) {
        loop {
            let (stream, peer) = match self.listener.accept() {
                Ok(conn) => conn,
                Err(e) if e.kind() == ErrorKind::WouldBlock => return,
                Err(e) => {
                    tracing::debug!("live view: accept failed: {e}");
                    return;
                }
            };
            if self.clients.len() + self.pending.len() >= MAX_CLIENTS {
                tracing::warn!(%peer, "live view: refusing a client beyond {MAX_CLIENTS}");
                self.refused += 1;
                continue; // dropping the stream closes it
            }
            if let Err(e) = stream
                .set_nonblocking(true)
                .and_then(|()| stream.set_nodelay(true))
                .and_then(|()| limit_send_buffer(&stream))
            {
                tracing::debug!(%peer, "live view: cannot set up the socket: {e}");
                self.refused += 1;
                continue;
            }
            let chosen = Rc::new(Cell::new(None));
            let negotiator = Negotiator {
                chosen: chosen.clone(),
            };
            match tungstenite::accept_hdr_with_config(stream, negotiator, Some(self.ws_config)) {
                Ok(ws) => self.connected(ws, peer, chosen.get()),
                Err(HandshakeError::Interrupted(mid)) => self.pending.push(Pending {
                    mid,
                    chosen,
                    peer,
                    since: Instant::now(),
                }),
                Err(HandshakeError::Failure(e)) => self.handshake_failed(peer, &e),
            }
        }
    }

    fn advance_handshakes(&mut self) {
        for p in std::mem::take(&mut self.pending) {
            if p.since.elapsed() > HANDSHAKE_TIMEOUT {
                tracing::info!(peer = %p.peer, "live view: handshake timed out");
                self.refused += 1;
                continue;
            }
            let Pending {
                mid,
                chosen,
                peer,
                since,
            } = p;
            match mid.handshake() {
                Ok(ws) => self.connected(ws, peer, chosen.get()),
                Err(HandshakeError::Interrupted(mid)) => self.pending.push(Pending {
                    mid,
                    chosen,
                    peer,
                    since,
                }),
                Err(HandshakeError::Failure(e)) => self.handshake_failed(peer, &e),
            }
        }
    }

    fn handshake_failed(&mut self, peer: SocketAddr, e: &tungstenite::Error) {
        tracing::info!(%peer, "live view: refused a connection: {e}");
        self.refused += 1;
    }

    fn connected(
        &mut self,
        ws: WebSocket<TcpStream>,
        peer: SocketAddr,
        subprotocol: Option<&'static str>,
    ) {
        let id = self.next_id;
        self.next_id += 1;
        let subprotocol = subprotocol.unwrap_or(protocol::SUBPROTOCOL_SDK);
        let capabilities: &[&str] = if self.ctx.parameters.is_some() {
            &["parameters", "parametersSubscribe"]
        } else {
            &[]
        };
        let mut control = VecDeque::new();
        control.push_back(protocol::server_info(
            &self.name,
            capabilities,
            &self.session_id,
            &self.metadata,
        ));
        control.push_back(protocol::advertise(&self.ctx.channels));
        tracing::info!(%peer, id, subprotocol, "live view: client connected");
        self.clients.push(Client {
            stats: LiveClientStats {
                id,
                peer: peer.to_string(),
                subprotocol: subprotocol.to_owned(),
                connected: true,
                ..LiveClientStats::default()
            },
            ws,
            subs: Vec::new(),
            queue: ClientQueue::new(self.queue_len),
            control,
            flush_pending: false,
            parameter_subs: BTreeSet::new(),
        });
    }

    fn retire(&mut self, mut c: Client, why: &str) {
        c.stats.connected = false;
        c.stats.dropped = c.queue.dropped();
        c.stats.subscriptions = c.subs.len();
        tracing::info!(
            peer = %c.stats.peer,
            id = c.stats.id,
            sent = c.stats.sent,
            dropped = c.stats.dropped,
            "live view: client left ({why})"
        );
        self.gone.push(c.stats);
    }

    fn fan_out(&mut self) {
        for item in self.rx.try_iter().take(FAN_OUT_PER_TURN) {
            match item {
                Handoff::Message(msg) => {
                    for c in &mut self.clients {
                        for &(sub, channel) in &c.subs {
                            if channel == msg.channel {
                                c.queue.push((sub, msg.clone()));
                            }
                        }
                    }
                }
                Handoff::Status { level, text } => {
                    let status = protocol::status(level, &text);
                    for c in &mut self.clients {
                        // A client that reads nothing does not collect notifications either.
                        if c.control.len() < MAX_CONTROL_QUEUE / 2 {
                            c.control.push_back(status.clone());
                        }
                    }
                }
            }
        }
        self.shared
            .clients
            .store(self.clients.len() as u64, Ordering::Relaxed);
    }

    /// Changed parameters to the clients subscribed to them.
    fn parameter_updates(&mut self) {
        let Some(values) = self.ctx.parameters.as_mut().and_then(|p| p.changed()) else {
            return;
        };
        for c in &mut self.clients {
            let mine: Vec<ParameterValue> = values
                .iter()
                .filter(|v| c.parameter_subs.contains(&v.name))
                .cloned()
                .collect();
            if !mine.is_empty() && c.control.len() < MAX_CONTROL_QUEUE / 2 {
                c.control.push_back(protocol::parameter_values(&mine, None));
            }
        }
    }

    fn update_mask(&self) {
        let mask = self
            .clients
            .iter()
            .flat_map(|c| c.subs.iter())
            .filter(|&&(_, ch)| ch < 64)
            .fold(0u64, |m, &(_, ch)| m | 1 << ch);
        self.shared.subscribed.store(mask, Ordering::Relaxed);
    }

    fn snapshot(&self) -> LiveStats {
        let mut clients: Vec<LiveClientStats> = self.gone.clone();
        clients.extend(self.clients.iter().map(|c| LiveClientStats {
            dropped: c.queue.dropped(),
            subscriptions: c.subs.len(),
            ..c.stats.clone()
        }));
        clients.sort_by_key(|c| c.id);
        LiveStats {
            address: self.address.clone(),
            offered: self.shared.offered.load(Ordering::Relaxed),
            handoff_dropped: self.shared.handoff_dropped.load(Ordering::Relaxed),
            rate_limited: self.shared.rate_limited.load(Ordering::Relaxed),
            clients,
            refused: self.refused,
        }
    }

    fn publish_stats(&self) {
        let snap = self.snapshot();
        if let Ok(mut s) = self.stats.lock() {
            *s = snap;
        }
    }
}

/// Kernel send buffer per client [bytes] (Linux doubles it): about 0.2 s of the controller's
/// channels at 1 kHz. Without a cap the kernel grows it to megabytes, seconds of stale data
/// that a client which stalled would have to read before it sees the present; with it, a slow
/// client's backlog is its queue, which drops the oldest and counts.
const SEND_BUFFER_BYTES: libc::c_int = 64 * 1024;

fn limit_send_buffer(stream: &TcpStream) -> std::io::Result<()> {
    use std::os::fd::AsRawFd as _;
    let value = SEND_BUFFER_BYTES;
    // SAFETY: setsockopt on a socket this thread owns, with a pointer to a live c_int and its
    // size; it reads exactly that many bytes.
    let rc = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            std::ptr::from_ref(&value).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn would_block(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(io) if io.kind() == ErrorKind::WouldBlock)
}

/// One turn of one client: read its requests, then write. `Ok(true)`: its subscriptions changed.
fn serve_client(c: &mut Client, ctx: &mut Context) -> Result<bool, Gone> {
    let mut changed = false;
    for _ in 0..READS_PER_TURN {
        match c.ws.read() {
            Ok(Message::Text(text)) => changed |= handle_text(c, ctx, text.as_str()),
            Ok(Message::Binary(_)) => reply(
                c,
                protocol::status(
                    StatusLevel::Error,
                    "binary client messages are not supported (no clientPublish capability)",
                ),
            ),
            Ok(_) => {} // ping / pong (answered by tungstenite), close (handshake continues)
            Err(e) if would_block(&e) => break,
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return Err(Gone::Closed)
            }
            Err(e) => return Err(Gone::Error(e.to_string())),
        }
    }
    if c.control.len() > MAX_CONTROL_QUEUE {
        return Err(Gone::Error("too many unanswered requests".into()));
    }
    write_client(c)?;
    Ok(changed)
}

fn write_client(c: &mut Client) -> Result<(), Gone> {
    let fail = |e: tungstenite::Error| match e {
        tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed => Gone::Closed,
        e => Gone::Error(e.to_string()),
    };
    if c.flush_pending {
        match c.ws.flush() {
            Ok(()) => c.flush_pending = false,
            Err(e) if would_block(&e) => return Ok(()),
            Err(e) => return Err(fail(e)),
        }
    }
    let mut written = 0;
    while written < WRITES_PER_TURN {
        let (msg, data) = if let Some(text) = c.control.pop_front() {
            (Message::Text(text.into()), false)
        } else if let Some((sub, m)) = c.queue.pop() {
            let frame = protocol::message_data(sub, m.log_time_ns, &m.payload);
            (Message::Binary(frame.into()), true)
        } else {
            break;
        };
        written += 1;
        match c.ws.write(msg) {
            Ok(()) => c.stats.sent += u64::from(data),
            Err(e) if would_block(&e) => {
                // Queued in tungstenite's buffer: it goes out with the next flush.
                c.stats.sent += u64::from(data);
                c.flush_pending = true;
                return Ok(());
            }
            Err(tungstenite::Error::WriteBufferFull(_)) => {
                // Not reached while writes stop at the first WouldBlock (the buffer then holds
                // one turn's frames, far below its cap); counted if it ever is.
                if data {
                    c.queue.count_drop();
                }
                c.flush_pending = true;
                return Ok(());
            }
            Err(e) => return Err(fail(e)),
        }
    }
    if written > 0 {
        match c.ws.flush() {
            Ok(()) => {}
            Err(e) if would_block(&e) => c.flush_pending = true,
            Err(e) => return Err(fail(e)),
        }
    }
    Ok(())
}

fn reply(c: &mut Client, text: String) {
    c.control.push_back(text);
}

/// Handles one JSON request; returns whether the subscriptions changed.
fn handle_text(c: &mut Client, ctx: &mut Context, text: &str) -> bool {
    let op = match protocol::parse_client_text(text) {
        Ok(op) => op,
        Err(e) => {
            reply(c, protocol::status(StatusLevel::Error, &e.to_string()));
            return false;
        }
    };
    match op {
        ClientOp::Subscribe(subs) => subscribe(c, ctx, &subs),
        ClientOp::Unsubscribe(ids) => {
            let before = c.subs.len();
            for id in &ids {
                if !c.subs.iter().any(|&(s, _)| s == *id) {
                    reply(
                        c,
                        protocol::status(
                            StatusLevel::Warning,
                            &format!("unsubscribe: no subscription {id}"),
                        ),
                    );
                }
            }
            c.subs.retain(|(s, _)| !ids.contains(s));
            c.subs.len() != before
        }
        ClientOp::GetParameters { names, id } => {
            match ctx.parameters.as_mut() {
                Some(store) => {
                    let values = store.get(&names);
                    reply(c, protocol::parameter_values(&values, id.as_deref()));
                    warn_unknown(c, "getParameters", &names, &values);
                }
                None => no_parameters(c),
            }
            false
        }
        ClientOp::SetParameters { parameters, id } => {
            match ctx.parameters.as_mut() {
                Some(store) => {
                    let values = parameters
                        .into_iter()
                        .map(|p| ParameterValue {
                            name: p.name,
                            value: p.value,
                            type_hint: p.type_hint,
                        })
                        .collect();
                    let set = store.set(values);
                    reply(c, protocol::parameter_values(&set.values, id.as_deref()));
                    if let Some(why) = set.refused {
                        reply(
                            c,
                            protocol::status(
                                StatusLevel::Error,
                                &format!("setParameters refused: {why}"),
                            ),
                        );
                    }
                }
                None => no_parameters(c),
            }
            false
        }
        ClientOp::SubscribeParameterUpdates(names) => {
            match ctx.parameters.as_mut() {
                Some(store) => {
                    let known = store.get(&names);
                    warn_unknown(c, "subscribeParameterUpdates", &names, &known);
                    c.parameter_subs.extend(known.into_iter().map(|v| v.name));
                }
                None => no_parameters(c),
            }
            false
        }
        ClientOp::UnsubscribeParameterUpdates(names) => {
            if names.is_empty() {
                c.parameter_subs.clear();
            } else {
                for n in &names {
                    c.parameter_subs.remove(n);
                }
            }
            false
        }
        ClientOp::Unsupported(op) => {
            reply(
                c,
                protocol::status(
                    StatusLevel::Warning,
                    &format!("operation {op:?} is not supported by this server"),
                ),
            );
            false
        }
    }
}

/// A warning naming the `names` asked for that are not among the store's `values`.
fn warn_unknown(c: &mut Client, op: &str, names: &[String], values: &[ParameterValue]) {
    let unknown: Vec<&String> = names
        .iter()
        .filter(|n| !values.iter().any(|v| &v.name == *n))
        .collect();
    for n in unknown {
        reply(
            c,
            protocol::status(StatusLevel::Warning, &format!("{op}: no parameter {n:?}")),
        );
    }
}

fn no_parameters(c: &mut Client) {
    reply(
        c,
        protocol::status(
            StatusLevel::Error,
            "this server has no parameters (no parameters capability)",
        ),
    );
}

fn subscribe(c: &mut Client, ctx: &Context, subs: &[Subscription]) -> bool {
    let mut changed = false;
    for s in subs {
        let index = (s.channel_id as usize).checked_sub(1);
        let Some(index) = index.filter(|&i| i < ctx.channels.len()) else {
            reply(
                c,
                protocol::status(
                    StatusLevel::Error,
                    &format!("subscribe: no channel {}", s.channel_id),
                ),
            );
            continue;
        };
        if c.subs.iter().any(|&(id, _)| id == s.id) {
            reply(
                c,
                protocol::status(
                    StatusLevel::Error,
                    &format!("subscribe: subscription id {} is in use", s.id),
                ),
            );
            continue;
        }
        c.subs.push((s.id, index));
        changed = true;
    }
    changed
}
