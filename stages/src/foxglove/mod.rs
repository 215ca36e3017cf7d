//! Foxglove's live connection: the Foxglove WebSocket protocol (subprotocol
//! `foxglove.websocket.v1`), server side, publishing only. Foxglove (or any client of the
//! protocol) connects, is told the server's name (`serverInfo`) and its channels
//! (`advertise`), subscribes to those it wants, and gets each message of them as a binary
//! frame: opcode 1, its subscription id, a receive time in ns and the message.
//!
//! The channels are posewatch's ROS 2 topics ([`crate::ros2`]), with the same `ros2msg`
//! schemas and CDR bytes as its MCAP files: what Foxglove shows live is what it shows of
//! the recording after. The server ([`server::Hub`]) is a [`crate::ros2::Sink`].

pub mod server;

use serde_json::{json, Value};

/// The WebSocket subprotocol a client must offer.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Opcode of a binary frame that carries a message.
const MESSAGE_DATA: u8 = 1;

/// A channel as `advertise` describes it.
pub struct Channel {
    pub id: u32,
    pub topic: String,
    pub schema_name: &'static str,
    pub schema: String,
}

pub fn server_info(name: &str, session: &str) -> String {
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": { "posewatch": env!("CARGO_PKG_VERSION") },
        "sessionId": session,
    })
    .to_string()
}

pub fn advertise<'a>(channels: impl IntoIterator<Item = &'a Channel>) -> String {
    let channels: Vec<Value> = channels
        .into_iter()
        .map(|c| {
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": "cdr",
                "schemaName": c.schema_name,
                "schema": c.schema,
                "schemaEncoding": "ros2msg",
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// A `status` message: level 0 info, 1 warning, 2 error.
pub fn status(level: u8, message: &str) -> String {
    json!({ "op": "status", "level": level, "message": message }).to_string()
}

/// A message for subscription `subscription`, received at `receive_ns`.
pub fn message_data(subscription: u32, receive_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(MESSAGE_DATA);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&receive_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// What a client asks for, of what this server does.
#[derive(Debug, PartialEq)]
pub enum Request {
    /// Subscription ids, each with its channel.
    Subscribe(Vec<(u32, u32)>),
    Unsubscribe(Vec<u32>),
    /// Any other op, named: this server only publishes.
    Other(String),
}

/// A client's text message. An error says what was expected.
pub fn parse_request(text: &str) -> Result<Request, String> {
    let v: Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
    let op = v["op"].as_str().ok_or("a message without a text `op`")?;
    let ids = |key: &str| -> Result<&Vec<Value>, String> {
        v[key].as_array().ok_or_else(|| format!("`{op}` without a `{key}` array"))
    };
    let id = |x: &Value, what: &str| -> Result<u32, String> {
        x.as_u64()
            .and_then(|n| u32::try_from(n).ok())
            .ok_or_else(|| format!("`{op}`: {what} {x} is not a 32-bit unsigned id"))
    };
    match op {
        "subscribe" => ids("subscriptions")?
            .iter()
            .map(|s| Ok((id(&s["id"], "subscription id")?, id(&s["channelId"], "channel id")?)))
            .collect::<Result<_, String>>()
            .map(Request::Subscribe),
        "unsubscribe" => ids("subscriptionIds")?
            .iter()
            .map(|s| id(s, "subscription id"))
            .collect::<Result<_, String>>()
            .map(Request::Unsubscribe),
        other => Ok(Request::Other(other.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The requests as the protocol's spec writes them, and what is wrong with others.
    #[test]
    fn requests_read_as_the_spec_writes_them() {
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":5}]}"#;
        assert_eq!(parse_request(sub).unwrap(), Request::Subscribe(vec![(0, 3), (1, 5)]));
        let unsub = r#"{"op":"unsubscribe","subscriptionIds":[1]}"#;
        assert_eq!(parse_request(unsub).unwrap(), Request::Unsubscribe(vec![1]));
        assert_eq!(parse_request(r#"{"op":"advertise","channels":[]}"#).unwrap(), Request::Other("advertise".into()));
        for (bad, why) in [
            ("{", "not JSON"),
            (r#"{"subscriptions":[]}"#, "without a text `op`"),
            (r#"{"op":"subscribe"}"#, "without a `subscriptions` array"),
            (r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":3}]}"#, "subscription id -1"),
            (r#"{"op":"unsubscribe","subscriptionIds":[4294967296]}"#, "subscription id 4294967296"),
        ] {
            let e = parse_request(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    /// Opcode, subscription id and time little-endian, then the message as it is.
    #[test]
    fn a_message_frame_is_laid_out_as_the_spec_says() {
        let f = message_data(0x0102_0304, 0x0a0b_0c0d_0e0f_1011, b"cdr");
        assert_eq!(f, [1, 4, 3, 2, 1, 0x11, 0x10, 0x0f, 0x0e, 0x0d, 0x0c, 0x0b, 0x0a, b'c', b'd', b'r']);
    }
}
