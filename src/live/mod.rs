//! The live view: a Foxglove WebSocket server in the controller and the drive processes, so
//! that the Foxglove app (or Lichtblick, or any client of the protocol) shows a run while it
//! runs, with the same channels, ros2msg schemas and CDR payloads as the MCAP logs.
//!
//! # Path of a message
//! The loop thread is not involved: it pushes its fixed-size record into the recording ring as
//! always. The ring's consumer, the record writer thread, encodes each record to its channels
//! once and offers every message to a [`MessageTap`]; [`LiveFeed`] is that tap. It passes on
//! only what some client subscribed to (and what the channel's rate limit lets through),
//! through a bounded hand-off to the server thread ([`LiveServer::start`]); a full hand-off
//! drops and counts. With recording off the writer runs without a file and feeds only the tap.
//! The server thread (`SCHED_OTHER`) owns the sockets: non-blocking accept, handshake, reads
//! and writes, and one bounded queue per client that drops its oldest message when the client
//! does not keep up (counted per client: [`LiveClientStats::dropped`]). A client that stalls or
//! vanishes costs that client its messages, nothing else.
//!
//! # Protocol
//! The subset of the Foxglove WebSocket protocol in [`protocol`], under either subprotocol
//! `foxglove.sdk.v1` (the Foxglove SDK and app) or `foxglove.websocket.v1`
//! (`@foxglove/ws-protocol`, used by Lichtblick). There is **no authentication and no TLS**:
//! anyone who can reach the port sees the run. The server binds loopback unless the config
//! says `live.allow_remote = true`.
//!
//! # Why not the `foxglove` crate
//! `foxglove` 0.25 (the newest that builds with this project's rust-version; 0.30 needs rustc
//! 1.88) accepts only `foxglove.sdk.v1` (hard-coded in its `websocket/handshake.rs`), so
//! Lichtblick's client is refused, it exposes no per-client drop counts, and it brings tokio
//! and its runtime threads. The subset needed here (serverInfo, advertise, subscribe,
//! message data, status, parameters) is a few hundred lines on the sync `tungstenite` crate
//! (no TLS features), with one thread and no async runtime.
//!
//! # Parameters
//! [`ParameterStore`] is the seam for Foxglove's parameter panel: with a store the server
//! advertises the `parameters` and `parametersSubscribe` capabilities, answers `getParameters`
//! and `setParameters` through it, and sends `parameterValues` to the clients subscribed to a
//! parameter whenever [`ParameterStore::changed`] reports new values; without one it advertises
//! neither and answers those requests with an error status. [`parameter_json`] converts between
//! config values and the protocol's typed JSON values.

mod client_queue;
mod feed;
pub mod parameter_json;
pub mod protocol;
mod server;

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;

use serde::Serialize;

pub use feed::LiveFeed;

use crate::record::{MessageTap, TapChannel};
use feed::{FeedShared, HANDOFF_CAPACITY};

/// Clients served at once; further connections are closed at once (and logged).
pub const MAX_CLIENTS: usize = 16;

/// How a live-view server is set up.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveOptions {
    /// Where to listen (port 0: any free port, see [`LiveServer::local_addr`]).
    pub address: SocketAddr,
    /// Messages each client's queue holds before it drops its oldest.
    pub queue_len: usize,
    /// Per topic: the most messages per second sent [Hz]; topics not named are not limited.
    pub max_rate_hz: BTreeMap<String, f64>,
    /// The server's name in `serverInfo`, e.g. `halc controller`.
    pub name: String,
}

/// The live view could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address could not be bound (in use, not local, not permitted).
    #[error("cannot serve the live view on {address}: {source}")]
    Bind {
        /// The address.
        address: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The listening socket could not be set up.
    #[error("cannot set up the live view's socket on {address}: {source}")]
    Socket {
        /// The address.
        address: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The server thread could not be started.
    #[error("cannot start the live view's server thread: {0}")]
    Spawn(#[source] std::io::Error),
}

/// One parameter's value, as the protocol's JSON carries it.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterValue {
    /// The name (for halc: the config key, e.g. `controller.beta`).
    pub name: String,
    /// The value.
    pub value: serde_json::Value,
    /// The protocol's `type` (`float64`, `float64_array`, `byte_array`), if any.
    pub type_hint: Option<String>,
}

/// What a `setParameters` did.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterSet {
    /// The values now in effect of the names set (the new ones if applied, the old ones if
    /// refused).
    pub values: Vec<ParameterValue>,
    /// Why the whole set was refused (names the key), if it was.
    pub refused: Option<String>,
}

/// The seam for Foxglove's parameter panel (online changes): called on the server thread.
pub trait ParameterStore: Send {
    /// The current values of `names` (empty: all of them); unknown names are left out.
    fn get(&mut self, names: &[String]) -> Vec<ParameterValue>;
    /// Applies `values` as one change, or refuses all of it with a reason naming the key.
    fn set(&mut self, values: Vec<ParameterValue>) -> ParameterSet;
    /// Called every server turn: the current values of every parameter if any changed (from
    /// any source) since the last call that returned some, else `None`. Must be cheap when
    /// nothing changed.
    fn changed(&mut self) -> Option<Vec<ParameterValue>> {
        None
    }
}

/// One client's figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveClientStats {
    /// Server-assigned number (1, 2, ... in connection order).
    pub id: u64,
    /// The client's address.
    pub peer: String,
    /// The subprotocol negotiated.
    pub subprotocol: String,
    /// Channels subscribed (now, or when it left).
    pub subscriptions: usize,
    /// Message Data frames handed to its socket.
    pub sent: u64,
    /// Messages its queue dropped (oldest first) because it did not keep up.
    pub dropped: u64,
    /// Whether it is still connected.
    pub connected: bool,
}

/// What a live-view server did: in the run's summary JSON.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveStats {
    /// The address served.
    pub address: String,
    /// Messages the writer handed to the server.
    pub offered: u64,
    /// Messages dropped because the server thread did not keep up with the writer.
    pub handoff_dropped: u64,
    /// Messages skipped by a channel's `max_rate_hz`.
    pub rate_limited: u64,
    /// Every client of the run, in connection order.
    pub clients: Vec<LiveClientStats>,
    /// Connections refused (handshake failed, no usable subprotocol, too many clients).
    pub refused: u64,
}

impl LiveStats {
    /// Messages dropped by all client queues.
    pub fn client_drops(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }
}

/// A bound, not yet serving live-view server: bind first (a busy port fails before the run
/// starts), start once the channels are known.
#[derive(Debug)]
pub struct LiveServer {
    listener: TcpListener,
    address: SocketAddr,
    options: LiveOptions,
}

impl LiveServer {
    /// Binds `options.address`.
    pub fn bind(options: &LiveOptions) -> Result<Self, LiveError> {
        let requested = options.address;
        let listener = TcpListener::bind(requested).map_err(|source| LiveError::Bind {
            address: requested,
            source,
        })?;
        let socket_err = |source| LiveError::Socket {
            address: requested,
            source,
        };
        listener.set_nonblocking(true).map_err(socket_err)?;
        let address = listener.local_addr().map_err(socket_err)?;
        Ok(Self {
            listener,
            address,
            options: options.clone(),
        })
    }

    /// The address bound (the port chosen, for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.address
    }

    /// Starts the server thread for `channels` (`record::tap_channels` of the run's record
    /// type and layout). Returns the tap for the record writer and the handle that stops the
    /// server. `metadata` goes to the clients in `serverInfo`.
    pub fn start(
        self,
        channels: Vec<TapChannel>,
        parameters: Option<Box<dyn ParameterStore>>,
        metadata: BTreeMap<String, String>,
    ) -> Result<(Box<dyn MessageTap>, LiveHandle), LiveError> {
        let shared = Arc::new(FeedShared::default());
        let min_interval_ns = channels
            .iter()
            .map(|c| {
                self.options
                    .max_rate_hz
                    .get(c.topic)
                    .map_or(0, |&hz| (1e9 / hz) as u64)
            })
            .collect();
        let (tx, rx) = mpsc::sync_channel(HANDOFF_CAPACITY);
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(LiveStats {
            address: self.address.to_string(),
            ..LiveStats::default()
        }));
        let parts = server::ServerParts {
            listener: self.listener,
            rx,
            channels,
            shared: shared.clone(),
            queue_len: self.options.queue_len,
            name: self.options.name.clone(),
            metadata,
            parameters,
            stop: stop.clone(),
            stats: stats.clone(),
        };
        let join = std::thread::Builder::new()
            .name("halc-live".into())
            .spawn(move || {
                crate::rt::set_normal_priority();
                // Built here: its handshakes are not `Send`.
                server::ServerThread::new(parts).run()
            })
            .map_err(LiveError::Spawn)?;
        tracing::info!(
            "live view of {}: ws://{} (Foxglove: Open connection; no authentication)",
            self.options.name,
            self.address
        );
        let feed = LiveFeed::new(tx, shared, min_interval_ns);
        Ok((
            Box::new(feed),
            LiveHandle {
                thread: Some(join),
                stop,
                stats,
            },
        ))
    }
}

/// Stops the server thread (on [`LiveHandle::finish`] or drop) and reports its figures.
#[derive(Debug)]
pub struct LiveHandle {
    thread: Option<JoinHandle<LiveStats>>,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<LiveStats>>,
}

impl LiveHandle {
    /// The figures so far (updated by the server thread about every 100 ms).
    pub fn stats(&self) -> LiveStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Closes every connection, stops the thread and returns the final figures. Call it after
    /// the record writer has finished, so that the run's last messages went out.
    pub fn finish(mut self) -> LiveStats {
        self.stop_thread().unwrap_or_else(|| self.stats())
    }

    fn stop_thread(&mut self) -> Option<LiveStats> {
        let thread = self.thread.take()?;
        self.stop.store(true, Ordering::Relaxed);
        match thread.join() {
            Ok(stats) => Some(stats),
            Err(_) => {
                tracing::error!("the live view's server thread panicked");
                None
            }
        }
    }
}

impl Drop for LiveHandle {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{tap_channels, ControllerCycleRecord, LogLayout};
    use serde_json::{json, Value};
    use std::time::{Duration, Instant};
    use tungstenite::client::IntoClientRequest as _;
    use tungstenite::Message;

    /// A parameter store that knows `controller.beta`, refuses every change and reports a
    /// change (from elsewhere) when `changed` is set.
    struct Store {
        changed: Arc<AtomicBool>,
    }

    impl ParameterStore for Store {
        fn get(&mut self, _names: &[String]) -> Vec<ParameterValue> {
            vec![ParameterValue {
                name: "controller.beta".into(),
                value: json!(0.5),
                type_hint: Some("float64".into()),
            }]
        }
        fn set(&mut self, values: Vec<ParameterValue>) -> ParameterSet {
            ParameterSet {
                values: self.get(&[]),
                refused: Some(format!("{}: read-only in this test", values[0].name)),
            }
        }
        fn changed(&mut self) -> Option<Vec<ParameterValue>> {
            self.changed
                .swap(false, Ordering::Relaxed)
                .then(|| self.get(&[]))
        }
    }

    type Ws = tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>>;

    fn next(ws: &mut Ws) -> Message {
        let end = Instant::now() + Duration::from_secs(5);
        loop {
            assert!(Instant::now() < end, "no message from the server");
            match ws.read() {
                Ok(Message::Ping(_) | Message::Pong(_)) => {}
                Ok(m) => return m,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(e) => panic!("{e}"),
            }
        }
    }

    fn next_json(ws: &mut Ws) -> Value {
        match next(ws) {
            Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
            other => panic!("expected JSON, got {other:?}"),
        }
    }

    fn send(ws: &mut Ws, v: Value) {
        ws.send(Message::Text(v.to_string().into())).unwrap();
    }

    #[test]
    fn a_client_subscribes_gets_message_data_and_bad_requests_get_an_error_status() {
        let server = LiveServer::bind(&LiveOptions {
            address: "127.0.0.1:0".parse().unwrap(),
            queue_len: 8,
            max_rate_hz: BTreeMap::new(),
            name: "unit".into(),
        })
        .unwrap();
        let port = server.local_addr().port();
        let channels = tap_channels::<ControllerCycleRecord>(LogLayout::new(2, 5).unwrap());
        let changed = Arc::new(AtomicBool::new(false));
        let (mut tap, handle) = server
            .start(
                channels,
                Some(Box::new(Store {
                    changed: changed.clone(),
                })),
                BTreeMap::new(),
            )
            .unwrap();
        let mut request = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            tungstenite::http::HeaderValue::from_static("foxglove.websocket.v1"),
        );
        let (mut ws, _) = tungstenite::connect(request).unwrap();
        if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        }
        let info = next_json(&mut ws);
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(
            info["capabilities"],
            json!(["parameters", "parametersSubscribe"])
        );
        assert_eq!(next_json(&mut ws)["op"], "advertise");

        // Bad requests: each gets an error status, the connection stays.
        ws.send(Message::Text("not json".into())).unwrap();
        let s = next_json(&mut ws);
        assert_eq!(
            (s["op"].as_str(), s["level"].as_u64()),
            (Some("status"), Some(2))
        );
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99}]}),
        );
        assert!(next_json(&mut ws)["message"]
            .as_str()
            .unwrap()
            .contains("no channel 99"));
        ws.send(Message::Binary(vec![1, 2, 3].into())).unwrap();
        assert!(next_json(&mut ws)["message"]
            .as_str()
            .unwrap()
            .contains("binary"));

        // Subscribe to the loop timing (channel id 4, index 3) and get a message.
        assert!(!tap.wants(3, 0), "nobody subscribed yet");
        send(
            &mut ws,
            json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": 4}]}),
        );
        let end = Instant::now() + Duration::from_secs(5);
        while !tap.wants(3, 42) {
            assert!(
                Instant::now() < end,
                "the subscription never reached the feed"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!tap.wants(0, 42), "only the channel subscribed");
        tap.offer(3, 42, &[9, 8, 7]);
        match next(&mut ws) {
            Message::Binary(b) => {
                assert_eq!(&b[..], &[1, 7, 0, 0, 0, 42, 0, 0, 0, 0, 0, 0, 0, 9, 8, 7])
            }
            other => panic!("{other:?}"),
        }

        // Parameters go through the store.
        send(
            &mut ws,
            json!({"op": "getParameters", "parameterNames": [], "id": "q1"}),
        );
        let v = next_json(&mut ws);
        assert_eq!(v["op"], "parameterValues");
        assert_eq!(v["id"], "q1");
        assert_eq!(
            v["parameters"][0],
            json!({"name": "controller.beta", "value": 0.5, "type": "float64"})
        );
        send(
            &mut ws,
            json!({"op": "setParameters", "parameters": [{"name": "controller.beta", "value": 2}], "id": "s1"}),
        );
        let v = next_json(&mut ws);
        assert_eq!(
            (v["op"].as_str(), v["id"].as_str()),
            (Some("parameterValues"), Some("s1"))
        );
        assert_eq!(v["parameters"][0]["value"], 0.5, "the unchanged value");
        let v = next_json(&mut ws);
        assert_eq!(v["level"], 2);
        assert!(v["message"].as_str().unwrap().contains("read-only"), "{v}");
        send(
            &mut ws,
            json!({"op": "getParameters", "parameterNames": ["controller.beta", "nosuch"]}),
        );
        assert_eq!(next_json(&mut ws)["op"], "parameterValues");
        let v = next_json(&mut ws);
        assert!(
            v["message"]
                .as_str()
                .unwrap()
                .contains("no parameter \"nosuch\""),
            "{v}"
        );

        // A subscriber hears of a change made elsewhere, without an id.
        send(
            &mut ws,
            json!({"op": "subscribeParameterUpdates", "parameterNames": ["controller.beta"]}),
        );
        // A round trip: the subscription is in place before the change.
        send(
            &mut ws,
            json!({"op": "getParameters", "parameterNames": [], "id": "q1"}),
        );
        assert_eq!(next_json(&mut ws)["id"], "q1");
        changed.store(true, Ordering::Relaxed);
        let v = next_json(&mut ws);
        assert_eq!(v["op"], "parameterValues", "{v}");
        assert!(v.get("id").is_none(), "{v}");
        assert_eq!(v["parameters"][0]["name"], "controller.beta");
        send(
            &mut ws,
            json!({"op": "unsubscribeParameterUpdates", "parameterNames": []}),
        );
        send(
            &mut ws,
            json!({"op": "getParameters", "parameterNames": [], "id": "q2"}),
        );
        let v = next_json(&mut ws);
        assert_eq!(v["id"], "q2", "{v}");
        changed.store(true, Ordering::Relaxed);
        send(
            &mut ws,
            json!({"op": "getParameters", "parameterNames": [], "id": "q3"}),
        );
        let v = next_json(&mut ws);
        assert_eq!(v["id"], "q3", "unsubscribed: no update: {v}");

        send(
            &mut ws,
            json!({"op": "unsubscribe", "subscriptionIds": [7]}),
        );
        let end = Instant::now() + Duration::from_secs(5);
        while tap.wants(3, 1_000_000_000) {
            assert!(
                Instant::now() < end,
                "the unsubscription never reached the feed"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(ws);
        let stats = handle.finish();
        assert_eq!(stats.clients.len(), 1);
        let c = &stats.clients[0];
        assert_eq!((c.sent, c.dropped, c.connected), (1, 0, false));
        assert_eq!(c.subprotocol, "foxglove.websocket.v1");
        assert_eq!(stats.offered, 1);
    }
}
