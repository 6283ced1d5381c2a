//! The subset of the Foxglove WebSocket protocol the live view speaks (spec:
//! `foxglove/ws-protocol`, `docs/spec.md`; the same messages under both subprotocols):
//! - server to client, JSON text: `serverInfo`, `advertise`, `unadvertise` (when the run
//!   ends), `status` (the run's events as
//!   notifications, and the answers to bad requests), `parameterValues` (only with a
//!   parameter store);
//! - server to client, binary: *Message Data*, opcode `0x01`, then the subscription id (`u32`
//!   LE), the log time (`u64` LE, ns) and the message payload (CDR here);
//! - client to server, JSON text: `subscribe`, `unsubscribe`, `getParameters`, `setParameters`,
//!   `subscribeParameterUpdates`, `unsubscribeParameterUpdates`.
//!
//! Every client frame is parsed into a [`ClientOp`] or a [`ProtocolError`] naming what is
//! wrong; nothing a client sends can panic the server.

use serde::Deserialize;
use serde_json::{json, Value};

use super::ParameterValue;
use crate::record::TapChannel;

/// The subprotocol of the Foxglove SDK and the current Foxglove app.
pub const SUBPROTOCOL_SDK: &str = "foxglove.sdk.v1";
/// The subprotocol of the `@foxglove/ws-protocol` library (Lichtblick, older Foxglove Studio).
pub const SUBPROTOCOL_WS: &str = "foxglove.websocket.v1";
/// Both, in the order the server prefers them.
pub const SUBPROTOCOLS: [&str; 2] = [SUBPROTOCOL_SDK, SUBPROTOCOL_WS];

/// Binary opcode of a server's *Message Data* frame.
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// Status levels of a `status` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatusLevel {
    /// 0.
    Info = 0,
    /// 1.
    Warning = 1,
    /// 2.
    Error = 2,
}

/// The subprotocol to answer for the values of the client's `Sec-WebSocket-Protocol` headers
/// (comma-separated lists): the first of the client's offers that the server speaks.
pub fn negotiate<'a>(offers: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    offers
        .into_iter()
        .flat_map(|h| h.split(','))
        .map(str::trim)
        .find_map(|offer| SUBPROTOCOLS.into_iter().find(|&p| p == offer))
}

/// The `serverInfo` message.
pub fn server_info(name: &str, capabilities: &[&str], session_id: &str, meta: &Value) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": capabilities,
        "metadata": meta,
        "sessionId": session_id,
    })
    .to_string()
}

/// The `advertise` message for `channels`; channel `i` has id `i + 1`.
pub fn advertise(channels: &[TapChannel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            json!({
                "id": channel_id(i),
                "topic": c.topic,
                "encoding": c.message_encoding,
                "schemaName": c.schema_name,
                "schema": c.schema_text,
                "schemaEncoding": c.schema_encoding,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// The `unadvertise` message for every channel.
pub fn unadvertise(channels: usize) -> String {
    let ids: Vec<u32> = (0..channels).map(channel_id).collect();
    json!({ "op": "unadvertise", "channelIds": ids }).to_string()
}

/// A `status` message.
pub fn status(level: StatusLevel, message: &str) -> String {
    json!({ "op": "status", "level": level as u8, "message": message }).to_string()
}

/// A `parameterValues` message answering request `id`.
pub fn parameter_values(values: &[ParameterValue], id: Option<&str>) -> String {
    let list: Vec<Value> = values
        .iter()
        .map(|p| {
            let mut v = json!({ "name": p.name, "value": p.value });
            if let Some(t) = &p.type_hint {
                v["type"] = Value::from(t.as_str());
            }
            v
        })
        .collect();
    let mut msg = json!({ "op": "parameterValues", "parameters": list });
    if let Some(id) = id {
        msg["id"] = Value::from(id);
    }
    msg.to_string()
}

/// The protocol's channel id of channel index `i`.
pub fn channel_id(i: usize) -> u32 {
    u32::try_from(i + 1).unwrap_or(u32::MAX)
}

/// A *Message Data* frame: opcode, subscription id, log time [ns], payload.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(OP_MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// One subscription of a `subscribe` request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase", deny_unknown_fields)]
pub struct Subscription {
    /// The client's id for it (the *Message Data* frames carry it).
    pub id: u32,
    /// The advertised channel.
    pub channel_id: u32,
}

/// One parameter of a `setParameters` request.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct ParameterArg {
    /// The parameter's name.
    pub name: String,
    /// The new value; absent or `null` asks to unset it.
    #[serde(default)]
    pub value: Value,
    /// The value's type hint (`byte_array`, `float64`, `float64_array`), if given.
    #[serde(default, rename = "type")]
    pub type_hint: Option<String>,
}

/// What a client asked for.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientOp {
    /// `subscribe`.
    Subscribe(Vec<Subscription>),
    /// `unsubscribe` (subscription ids).
    Unsubscribe(Vec<u32>),
    /// `getParameters`.
    GetParameters {
        /// Names asked for; empty: all.
        names: Vec<String>,
        /// Request id, echoed in the answer.
        id: Option<String>,
    },
    /// `setParameters`.
    SetParameters {
        /// The new values.
        parameters: Vec<ParameterArg>,
        /// Request id, echoed in the answer.
        id: Option<String>,
    },
    /// `subscribeParameterUpdates` (names; empty: every parameter).
    SubscribeParameterUpdates(Vec<String>),
    /// `unsubscribeParameterUpdates` (names; empty: every parameter).
    UnsubscribeParameterUpdates(Vec<String>),
    /// A well-formed operation this server does not implement (named).
    Unsupported(String),
}

/// A client frame the server cannot use.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// Not JSON, or not an object with a string `op`.
    #[error("not a JSON object with a string \"op\": {0}")]
    NotAnOp(#[source] serde_json::Error),
    /// The fields of a known operation are wrong.
    #[error("malformed {op} message: {source}")]
    Malformed {
        /// The operation.
        op: &'static str,
        /// What serde found.
        source: serde_json::Error,
    },
}

#[derive(Deserialize)]
struct Op {
    op: String,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct SubscribeMsg {
    subscriptions: Vec<Subscription>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct UnsubscribeMsg {
    subscription_ids: Vec<u32>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct GetParametersMsg {
    #[serde(default)]
    parameter_names: Vec<String>,
    #[serde(default)]
    id: Option<String>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct ParameterNamesMsg {
    #[serde(default)]
    parameter_names: Vec<String>,
}

#[derive(Deserialize)]
struct SetParametersMsg {
    parameters: Vec<ParameterArg>,
    #[serde(default)]
    id: Option<String>,
}

/// Parses a client's JSON text frame.
pub fn parse_client_text(text: &str) -> Result<ClientOp, ProtocolError> {
    let value: Value = serde_json::from_str(text).map_err(ProtocolError::NotAnOp)?;
    let Op { op } = Op::deserialize(&value).map_err(ProtocolError::NotAnOp)?;
    fn fields<T: for<'de> Deserialize<'de>>(
        value: Value,
        op: &'static str,
    ) -> Result<T, ProtocolError> {
        T::deserialize(value).map_err(|source| ProtocolError::Malformed { op, source })
    }
    Ok(match op.as_str() {
        "subscribe" => {
            ClientOp::Subscribe(fields::<SubscribeMsg>(value, "subscribe")?.subscriptions)
        }
        "unsubscribe" => {
            ClientOp::Unsubscribe(fields::<UnsubscribeMsg>(value, "unsubscribe")?.subscription_ids)
        }
        "getParameters" => {
            let m: GetParametersMsg = fields(value, "getParameters")?;
            ClientOp::GetParameters {
                names: m.parameter_names,
                id: m.id,
            }
        }
        "setParameters" => {
            let m: SetParametersMsg = fields(value, "setParameters")?;
            ClientOp::SetParameters {
                parameters: m.parameters,
                id: m.id,
            }
        }
        "subscribeParameterUpdates" => ClientOp::SubscribeParameterUpdates(
            fields::<ParameterNamesMsg>(value, "subscribeParameterUpdates")?.parameter_names,
        ),
        "unsubscribeParameterUpdates" => ClientOp::UnsubscribeParameterUpdates(
            fields::<ParameterNamesMsg>(value, "unsubscribeParameterUpdates")?.parameter_names,
        ),
        _ => ClientOp::Unsupported(op),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_subprotocols_are_accepted_in_the_clients_order() {
        assert_eq!(negotiate(["foxglove.websocket.v1"]), Some(SUBPROTOCOL_WS));
        assert_eq!(
            negotiate(["x, foxglove.sdk.v1 ,foxglove.websocket.v1"]),
            Some(SUBPROTOCOL_SDK)
        );
        assert_eq!(
            negotiate(["a", "foxglove.websocket.v1"]),
            Some(SUBPROTOCOL_WS)
        );
        assert_eq!(negotiate(["foxglove.websocket.v2", ""]), None);
        assert_eq!(negotiate([]), None);
    }

    #[test]
    fn a_message_data_frame_is_opcode_subscription_time_payload() {
        let f = message_data(0x0102_0304, 0x1122_3344_5566_7788, &[9, 8]);
        assert_eq!(
            f,
            [1, 4, 3, 2, 1, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, 9, 8]
        );
    }

    #[test]
    fn client_operations_parse_and_bad_frames_are_errors() {
        let sub =
            parse_client_text(r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2}]}"#)
                .unwrap();
        assert_eq!(
            sub,
            ClientOp::Subscribe(vec![Subscription {
                id: 7,
                channel_id: 2
            }])
        );
        assert_eq!(
            parse_client_text(r#"{"op":"unsubscribe","subscriptionIds":[7]}"#).unwrap(),
            ClientOp::Unsubscribe(vec![7])
        );
        assert_eq!(
            parse_client_text(r#"{"op":"subscribeParameterUpdates","parameterNames":["a"]}"#)
                .unwrap(),
            ClientOp::SubscribeParameterUpdates(vec!["a".into()])
        );
        assert_eq!(
            parse_client_text(r#"{"op":"unsubscribeParameterUpdates"}"#).unwrap(),
            ClientOp::UnsubscribeParameterUpdates(vec![])
        );
        assert_eq!(
            parse_client_text(r#"{"op":"advertise","channels":[]}"#).unwrap(),
            ClientOp::Unsupported("advertise".into())
        );
        for bad in [
            "",
            "[1]",
            "{\"op\":3}",
            "{\"subscriptions\":[]}",
            "\u{0}\u{ff}",
        ] {
            assert!(
                matches!(parse_client_text(bad), Err(ProtocolError::NotAnOp(_))),
                "{bad:?}"
            );
        }
        for bad in [
            r#"{"op":"subscribe"}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":1}]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":1e99}]}"#,
            r#"{"op":"unsubscribe","subscriptionIds":"x"}"#,
            r#"{"op":"setParameters","parameters":[{"value":1}]}"#,
            r#"{"op":"subscribeParameterUpdates","parameterNames":"controller.k"}"#,
        ] {
            let e = parse_client_text(bad).unwrap_err();
            assert!(matches!(e, ProtocolError::Malformed { .. }), "{bad}: {e}");
        }
    }

    #[test]
    fn advertise_names_topic_encoding_and_schema_of_each_channel() {
        let layout = crate::record::LogLayout::new(2, 5).unwrap();
        let channels = crate::record::tap_channels::<crate::record::ControllerCycleRecord>(layout);
        let v: Value = serde_json::from_str(&advertise(&channels)).unwrap();
        assert_eq!(v["op"], "advertise");
        let first = &v["channels"][0];
        assert_eq!(first["id"], 1);
        assert_eq!(first["topic"], "/controller/joint_state");
        assert_eq!(first["encoding"], "cdr");
        assert_eq!(first["schemaEncoding"], "ros2msg");
        assert_eq!(first["schemaName"], "halc_msgs/msg/JointStateSample");
        assert_eq!(first["schema"], channels[0].schema_text.as_str());
        assert_eq!(v["channels"].as_array().unwrap().len(), 6);
    }
}
