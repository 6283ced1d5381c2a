//! A Foxglove WebSocket client for section 5's "recording + live view" runs: it connects to a
//! running controller's live view (retrying until the server is up), subscribes to every
//! advertised channel and reads until the server closes the connection, counting what came.
//! Written against the protocol (JSON `serverInfo` / `advertise` / `subscribe`, binary
//! Message Data frames), not against halc's server code.

use std::net::TcpStream;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;
use tungstenite::client::IntoClientRequest as _;
use tungstenite::http::HeaderValue;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The subprotocol of `@foxglove/ws-protocol` clients (Lichtblick); the server accepts the
/// SDK's `foxglove.sdk.v1` as well.
const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// What one client received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ClientFigures {
    /// Binary Message Data frames.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Channels it subscribed to.
    pub channels: u64,
}

/// Why a client could not watch the run.
#[derive(Debug, thiserror::Error)]
pub enum LiveClientError {
    /// No server answered on the port in time.
    #[error("no live view on 127.0.0.1:{port} within {within:?}: {source}")]
    Connect {
        /// The port.
        port: u16,
        /// How long it tried.
        within: Duration,
        /// The last error.
        #[source]
        source: tungstenite::Error,
    },
    /// The server broke the protocol (or the connection failed before any advertisement).
    #[error("live view on port {port}: {what}")]
    Protocol {
        /// The port.
        port: u16,
        /// What went wrong.
        what: String,
    },
}

/// Starts a client thread that watches the live view on `127.0.0.1:port` until the server
/// closes the connection.
pub fn spawn_client(port: u16) -> JoinHandle<Result<ClientFigures, LiveClientError>> {
    std::thread::spawn(move || watch(port, Duration::from_secs(30)))
}

fn watch(port: u16, within: Duration) -> Result<ClientFigures, LiveClientError> {
    let mut ws = connect(port, within)?;
    let protocol = |what: String| LiveClientError::Protocol { port, what };
    let mut figures = ClientFigures::default();
    let mut subscribed = false;
    loop {
        match ws.read() {
            Ok(Message::Text(text)) => {
                let v: serde_json::Value = serde_json::from_str(text.as_str())
                    .map_err(|e| protocol(format!("a text frame is not JSON: {e}")))?;
                if v["op"] == "advertise" && !subscribed {
                    let subs: Vec<serde_json::Value> = v["channels"]
                        .as_array()
                        .ok_or_else(|| protocol("advertise without channels".into()))?
                        .iter()
                        .filter_map(|c| c["id"].as_u64())
                        .map(|id| serde_json::json!({ "id": id, "channelId": id }))
                        .collect();
                    figures.channels = subs.len() as u64;
                    let msg = serde_json::json!({ "op": "subscribe", "subscriptions": subs });
                    ws.send(Message::Text(msg.to_string().into()))
                        .map_err(|e| protocol(format!("cannot subscribe: {e}")))?;
                    subscribed = true;
                }
            }
            Ok(Message::Binary(b)) => {
                if b.first() == Some(&0x01) {
                    figures.messages += 1;
                    figures.bytes += b.len() as u64;
                }
            }
            Ok(_) => {}
            // The run ended: the server closed the connection (or the process went away).
            Err(_) if subscribed => return Ok(figures),
            Err(e) => return Err(protocol(format!("closed before advertising: {e}"))),
        }
    }
}

fn connect(
    port: u16,
    within: Duration,
) -> Result<WebSocket<MaybeTlsStream<TcpStream>>, LiveClientError> {
    let start = Instant::now();
    loop {
        let mut request = format!("ws://127.0.0.1:{port}/")
            .into_client_request()
            .expect("a literal ws:// URL is a valid request");
        request.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(SUBPROTOCOL),
        );
        match tungstenite::connect(request) {
            Ok((ws, _)) => return Ok(ws),
            Err(_) if start.elapsed() < within => std::thread::sleep(Duration::from_millis(20)),
            Err(source) => {
                return Err(LiveClientError::Connect {
                    port,
                    within,
                    source,
                })
            }
        }
    }
}
