//! The websocket protocol (`bridge/PROTOCOL.md`): JSON text messages with an `op` field.
//!
//! [`parse`] turns any text into a [`ClientMsg`] or a [`ProtoError`] with a stable `code`;
//! it never panics, whatever the bytes (the fuzz test in `tests/` holds it to that). Nothing
//! here moves a servo: the server acts on a parsed message only.

use serde::{Deserialize, Serialize};

/// The protocol's version, sent in `hello`.
pub const PROTOCOL: u32 = 1;

/// The largest message the bridge reads, bytes; a longer one is answered `too_large` and
/// ignored (frames over [`MAX_FRAME_BYTES`] close the socket).
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// The largest websocket frame accepted at all, bytes.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;

/// A client's role.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Sends commands (one client at a time).
    Control,
    /// Watches the state stream (any number).
    Observe,
}

/// What a client may send.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "lowercase", deny_unknown_fields)]
pub enum ClientMsg {
    /// The first message: the bridge's token and the role asked for.
    Auth {
        /// The token the bridge printed (or was given with `--token`).
        token: String,
        /// `control` or `observe`.
        role: Role,
    },
    /// New servo targets, deg (Servo2 follows Servo1 + 180).
    Command {
        /// The client's sequence number, echoed in the `ack`.
        seq: u64,
        /// Servo1 target, deg.
        servo1: f64,
        /// Servo3 target, deg.
        servo3: f64,
    },
    /// Stop: hold where the servos are, refuse commands until `arm`. Any client may send it.
    Estop,
    /// Release an e-stop (the controller only).
    Arm,
    /// Confirm the first move after the board powered up (the controller only): the bridge
    /// writes the targets the state's `first_move` names, which the board cannot rate-limit.
    #[serde(rename = "first_move")]
    FirstMove,
    /// Start (`on: true`, a new trial file) or stop recording (the controller only).
    Record {
        /// Recording on or off.
        on: bool,
    },
    /// Data collection on (`on: true`) or off (the controller only): while on and the rig
    /// follows the controller, targets move at most `limits.collect_step_deg` per window
    /// instead of `limits.max_step_deg`. Any hold (deadman, e-stop, the controller leaving,
    /// the board lost) or a stop ends it.
    Collect {
        /// Collection on or off.
        on: bool,
    },
    /// Answered by `pong` with the same `t` (the client's clock): the round trip.
    Ping {
        /// Any number; echoed.
        t: f64,
    },
    /// Answered by `stats`: the command latencies measured so far.
    Stats,
}

/// Why a message was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProtoError {
    /// Stable machine-readable code (PROTOCOL.md lists them).
    pub code: &'static str,
    /// For people.
    pub message: String,
}

impl ProtoError {
    /// An error with this code and message.
    pub fn new(code: &'static str, message: impl Into<String>) -> Self {
        ProtoError { code, message: message.into() }
    }

    /// The `{"op":"error",...}` message.
    pub fn to_json(&self) -> String {
        serde_json::json!({"op": "error", "code": self.code, "message": self.message}).to_string()
    }
}

/// Read one text message: size, JSON, `op`, fields, then finite numbers.
pub fn parse(text: &str) -> Result<ClientMsg, ProtoError> {
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(ProtoError::new("too_large", format!("a message of {} bytes; at most {MAX_MESSAGE_BYTES}", text.len())));
    }
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| ProtoError::new("bad_json", format!("not JSON: {e}")))?;
    let op = match v.get("op") {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(_) => return Err(ProtoError::new("bad_field", "`op` must be a string")),
        None => return Err(ProtoError::new("bad_field", "no `op` field")),
    };
    const OPS: [&str; 9] = ["auth", "command", "estop", "arm", "first_move", "record", "collect", "ping", "stats"];
    if !OPS.contains(&op.as_str()) {
        let shown: String = op.chars().take(40).collect();
        return Err(ProtoError::new("unknown_op", format!("unknown op '{shown}'; expected one of {}", OPS.join(", "))));
    }
    // serde ignores extra fields of a variant without fields: check every op's keys here.
    let fields: &[&str] = match op.as_str() {
        "auth" => &["token", "role"],
        "command" => &["seq", "servo1", "servo3"],
        "record" | "collect" => &["on"],
        "ping" => &["t"],
        _ => &[],
    };
    if let Some(extra) = v.as_object().and_then(|o| o.keys().find(|k| *k != "op" && !fields.contains(&k.as_str()))) {
        let shown: String = extra.chars().take(40).collect();
        return Err(ProtoError::new("bad_field", format!("{op}: unknown field `{shown}`")));
    }
    let msg: ClientMsg = serde_json::from_value(v).map_err(|e| ProtoError::new("bad_field", format!("{op}: {e}")))?;
    if let ClientMsg::Command { servo1, servo3, .. } = &msg {
        if !servo1.is_finite() || !servo3.is_finite() {
            return Err(ProtoError::new("bad_field", "command: servo1 and servo3 must be finite numbers of degrees"));
        }
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_each_op_and_refuses_the_rest_with_a_code() {
        assert_eq!(parse(r#"{"op":"command","seq":3,"servo1":-40.5,"servo3":10}"#), Ok(ClientMsg::Command { seq: 3, servo1: -40.5, servo3: 10.0 }));
        assert_eq!(parse(r#"{"op":"auth","token":"ab","role":"observe"}"#), Ok(ClientMsg::Auth { token: "ab".into(), role: Role::Observe }));
        assert_eq!(parse(r#"{"op":"estop"}"#), Ok(ClientMsg::Estop));
        assert_eq!(parse(r#"{"op":"first_move"}"#), Ok(ClientMsg::FirstMove));
        assert_eq!(parse(r#"{"op":"collect","on":true}"#), Ok(ClientMsg::Collect { on: true }));
        assert_eq!(parse(r#"{"op":"collect","on":true,"fast":1}"#).unwrap_err().code, "bad_field");
        let code = |t: &str| parse(t).unwrap_err().code;
        assert_eq!(code("{"), "bad_json");
        assert_eq!(code(r#"{"op":"fly"}"#), "unknown_op");
        assert_eq!(code(r#"{"op":7}"#), "bad_field");
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":"x","servo3":0}"#), "bad_field");
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":1}"#), "bad_field");
        assert_eq!(code(r#"{"op":"command","seq":-1,"servo1":1,"servo3":0}"#), "bad_field");
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":1e999,"servo3":0}"#), "bad_json");
        assert_eq!(code(r#"{"op":"auth","token":"a","role":"god"}"#), "bad_field");
        assert_eq!(code(r#"{"op":"arm","x":1}"#), "bad_field");
        assert_eq!(code(r#"{"op":"estop","servo1":0}"#), "bad_field");
        assert_eq!(code(&" ".repeat(MAX_MESSAGE_BYTES + 1)), "too_large");
    }
}
