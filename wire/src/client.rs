//! What a client sends, and how the bridge reads it.

use crate::MAX_MESSAGE_BYTES;
use serde::{Deserialize, Serialize};

/// A client's role.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Sends commands (one client at a time).
    Control,
    /// Watches the state stream (any number).
    Observe,
}

impl Role {
    /// As written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Control => "control",
            Role::Observe => "observe",
        }
    }
}

/// What a client may send.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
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

impl ClientMsg {
    /// The message as the JSON text a client sends.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a client message always serialises")
    }
}

/// Why the bridge refused a message: the `code` of an `error` (PROTOCOL.md lists them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// Over [`MAX_MESSAGE_BYTES`].
    TooLarge,
    /// Not JSON text.
    BadJson,
    /// A field missing, unknown or of the wrong type.
    BadField,
    /// An `op` the protocol does not have.
    UnknownOp,
    /// Anything but `auth` before authenticating (or no `auth` in time).
    NotAuthed,
    /// The wrong token.
    BadToken,
    /// Another client controls the rig.
    ControllerTaken,
    /// Only the controlling client may do that.
    NotController,
    /// E-stopped: commands wait for `arm`.
    Estopped,
    /// The servo board is not connected (or has not reported yet): nothing was written.
    BoardDisconnected,
    /// The first move after power-up waits for its confirmation.
    FirstMove,
    /// The bridge is stopping.
    Stopping,
    /// The bridge was started without recording.
    NoRecording,
}

impl ErrorCode {
    /// Every code.
    pub const ALL: [ErrorCode; 13] = {
        use ErrorCode::*;
        [
            TooLarge,
            BadJson,
            BadField,
            UnknownOp,
            NotAuthed,
            BadToken,
            ControllerTaken,
            NotController,
            Estopped,
            BoardDisconnected,
            FirstMove,
            Stopping,
            NoRecording,
        ]
    };

    /// The code as it is written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::TooLarge => "too_large",
            ErrorCode::BadJson => "bad_json",
            ErrorCode::BadField => "bad_field",
            ErrorCode::UnknownOp => "unknown_op",
            ErrorCode::NotAuthed => "not_authed",
            ErrorCode::BadToken => "bad_token",
            ErrorCode::ControllerTaken => "controller_taken",
            ErrorCode::NotController => "not_controller",
            ErrorCode::Estopped => "estopped",
            ErrorCode::BoardDisconnected => "board_disconnected",
            ErrorCode::FirstMove => "first_move",
            ErrorCode::Stopping => "stopping",
            ErrorCode::NoRecording => "no_recording",
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A refusal: its code, and a message for people.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProtoError {
    /// Stable, for programs.
    pub code: ErrorCode,
    /// For people.
    pub message: String,
}

impl ProtoError {
    /// An error with this code and message.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        ProtoError { code, message: message.into() }
    }

    /// The `{"op":"error",...}` message.
    pub fn to_json(&self) -> String {
        crate::ServerMsg::Error { code: self.code, message: self.message.clone() }.to_json()
    }
}

/// The ops a client may send, as written.
const OPS: [&str; 9] = ["auth", "command", "estop", "arm", "first_move", "record", "collect", "ping", "stats"];

/// Read one text message: size, JSON, `op`, fields, then finite numbers.
pub fn parse(text: &str) -> Result<ClientMsg, ProtoError> {
    use ErrorCode::*;
    if text.len() > MAX_MESSAGE_BYTES {
        return Err(ProtoError::new(TooLarge, format!("a message of {} bytes; at most {MAX_MESSAGE_BYTES}", text.len())));
    }
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| ProtoError::new(BadJson, format!("not JSON: {e}")))?;
    let op = match v.get("op") {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(_) => return Err(ProtoError::new(BadField, "`op` must be a string")),
        None => return Err(ProtoError::new(BadField, "no `op` field")),
    };
    if !OPS.contains(&op.as_str()) {
        let shown: String = op.chars().take(40).collect();
        return Err(ProtoError::new(UnknownOp, format!("unknown op '{shown}'; expected one of {}", OPS.join(", "))));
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
        return Err(ProtoError::new(BadField, format!("{op}: unknown field `{shown}`")));
    }
    let msg: ClientMsg = serde_json::from_value(v).map_err(|e| ProtoError::new(BadField, format!("{op}: {e}")))?;
    if let ClientMsg::Command { servo1, servo3, .. } = &msg {
        if !servo1.is_finite() || !servo3.is_finite() {
            return Err(ProtoError::new(BadField, "command: servo1 and servo3 must be finite numbers of degrees"));
        }
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_each_op_and_refuses_the_rest_with_a_code() {
        use ErrorCode::BadField;
        assert_eq!(parse(r#"{"op":"command","seq":3,"servo1":-40.5,"servo3":10}"#), Ok(ClientMsg::Command { seq: 3, servo1: -40.5, servo3: 10.0 }));
        assert_eq!(parse(r#"{"op":"auth","token":"ab","role":"observe"}"#), Ok(ClientMsg::Auth { token: "ab".into(), role: Role::Observe }));
        assert_eq!(parse(r#"{"op":"estop"}"#), Ok(ClientMsg::Estop));
        assert_eq!(parse(r#"{"op":"first_move"}"#), Ok(ClientMsg::FirstMove));
        assert_eq!(parse(r#"{"op":"collect","on":true}"#), Ok(ClientMsg::Collect { on: true }));
        let code = |t: &str| parse(t).unwrap_err().code;
        assert_eq!(code(r#"{"op":"collect","on":true,"fast":1}"#), BadField);
        assert_eq!(code("{"), ErrorCode::BadJson);
        assert_eq!(code(r#"{"op":"fly"}"#), ErrorCode::UnknownOp);
        assert_eq!(code(r#"{"op":7}"#), BadField);
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":"x","servo3":0}"#), BadField);
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":1}"#), BadField);
        assert_eq!(code(r#"{"op":"command","seq":-1,"servo1":1,"servo3":0}"#), BadField);
        assert_eq!(code(r#"{"op":"command","seq":1,"servo1":1e999,"servo3":0}"#), ErrorCode::BadJson);
        assert_eq!(code(r#"{"op":"auth","token":"a","role":"god"}"#), BadField);
        assert_eq!(code(r#"{"op":"arm","x":1}"#), BadField);
        assert_eq!(code(r#"{"op":"estop","servo1":0}"#), BadField);
        assert_eq!(code(&" ".repeat(MAX_MESSAGE_BYTES + 1)), ErrorCode::TooLarge);
    }

    #[test]
    fn the_ops_list_names_every_variant_as_serde_writes_it() {
        let all = [
            ClientMsg::Auth { token: String::new(), role: Role::Control },
            ClientMsg::Command { seq: 0, servo1: 0.0, servo3: 0.0 },
            ClientMsg::Estop,
            ClientMsg::Arm,
            ClientMsg::FirstMove,
            ClientMsg::Record { on: true },
            ClientMsg::Collect { on: true },
            ClientMsg::Ping { t: 0.0 },
            ClientMsg::Stats,
        ];
        let written: Vec<String> = all.iter().map(|m| serde_json::to_value(m).unwrap()["op"].as_str().unwrap().to_string()).collect();
        assert_eq!(written, OPS);
        for m in &all {
            assert_eq!(parse(&m.to_json()).as_ref(), Ok(m), "{}", m.to_json());
        }
    }

    #[test]
    fn every_code_is_written_as_its_name() {
        for c in ErrorCode::ALL {
            assert_eq!(serde_json::to_value(c).unwrap(), c.as_str());
        }
    }
}
