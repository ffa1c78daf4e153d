//! What the bridge sends.

use crate::{ErrorCode, Role};
use serde::{Deserialize, Serialize};

/// Every message the bridge sends on the websocket.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
// The state is nine messages in ten, each made to be serialised once: boxing it saves nothing.
#[allow(clippy::large_enum_variant)]
pub enum ServerMsg {
    /// First, on connection: what the bridge drives and how.
    Hello(Hello),
    /// The `auth` was accepted.
    Authed {
        /// The role granted.
        role: Role,
        /// The client's number (the `by` of an `estopped`).
        client: u64,
    },
    /// Every [`crate::STATE_PERIOD_S`], to every authenticated client.
    State(State),
    /// The answer to a `command`.
    Ack(Ack),
    /// The answer to an `estop`.
    Estopped {
        /// The client that sent it.
        by: u64,
    },
    /// The answer to an `arm` (a variant with no fields refuses extra ones only as a struct).
    Armed {},
    /// The answer to a `collect`.
    Collect {
        /// Collection on or off.
        on: bool,
        /// The rate limit now in force, deg per window.
        collect_step_deg: f64,
        /// The rate limit's window, s.
        window_s: f64,
    },
    /// The answer to a `record`.
    Recording {
        /// Recording on or off.
        on: bool,
        /// The trial file now written, if any.
        file: Option<String>,
        /// Why recording failed, if it did.
        error: Option<String>,
    },
    /// The answer to a `ping`.
    Pong {
        /// The ping's `t`, echoed.
        t: f64,
    },
    /// The answer to a `first_move`.
    FirstMoved {
        /// What the board holds now (Servo1, Servo2, Servo3), deg; `None` before any write.
        targets_deg: Option<[f64; 3]>,
        /// `false` when no first move was waiting.
        moved: bool,
    },
    /// The answer to a `stats`.
    Stats(Stats),
    /// Rows just written to a trial file, to every authenticated client, as the file holds
    /// them: a client reads them as `catheter validate` and `catheter diagnose` read the file.
    Rows(RecordedRows),
    /// A message refused; nothing moved.
    Error {
        /// Stable, for programs.
        code: ErrorCode,
        /// For people.
        message: String,
    },
}

impl ServerMsg {
    /// The message as the JSON text the bridge sends.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a server message always serialises")
    }

    /// Read one message from the bridge.
    pub fn from_json(text: &str) -> Result<ServerMsg, UnreadableMessage> {
        serde_json::from_str(text).map_err(|e| UnreadableMessage { why: e.to_string(), shown: text.chars().take(200).collect() })
    }
}

/// A message from the bridge that is not one of [`ServerMsg`] (another protocol version, or
/// not JSON).
#[derive(Clone, Debug, PartialEq)]
pub struct UnreadableMessage {
    /// serde's reason, with its line and column.
    pub why: String,
    /// The message's first 200 characters.
    pub shown: String,
}

impl std::fmt::Display for UnreadableMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a message from the bridge this client cannot read ({}): {}", self.why, self.shown)
    }
}

impl std::error::Error for UnreadableMessage {}

/// The bridge's `hello`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hello {
    /// [`crate::PROTOCOL`].
    pub protocol: u32,
    /// What it drives.
    pub rig: Rig,
    /// Where the tip comes from: `virtual` or `udp:ADDRESS`.
    pub tracker: String,
    /// The limits it enforces.
    pub limits: Limits,
    /// The session's name (its recordings' prefix).
    pub session: String,
    /// It records sessions.
    pub recording: bool,
    /// [`crate::MAX_MESSAGE_BYTES`].
    pub max_message_bytes: usize,
    /// The state stream's period, s.
    pub state_period_s: f64,
    /// How the first move after power-up is made.
    pub first_move: FirstMovePolicy,
    /// The hash of the model set it serves with the page, if any.
    pub models: Option<String>,
    /// The servos' own speed, deg/s, where the bridge knows it (the virtual rig's twin; a
    /// board's `--servo-speed-deg-s`); the board's speed limit (`limits`) may slow them more.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servo_speed_deg_s: Option<f64>,
    /// The pulse widths each servo's range takes (Servo1, Servo2, Servo3), us.
    pub pulse_range_us: [(f64, f64); 3],
    /// The servos whose range lies outside a Maestro's factory limits, as sentences.
    pub outside_factory_limits: Vec<String>,
}

/// What the bridge drives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Rig {
    /// The twin behind a virtual board.
    Virtual {
        /// The board the twin answers as.
        board: String,
        /// The twin's effects, as in a share link.
        effects: String,
    },
    /// A Pololu Maestro on a serial port.
    Maestro {
        /// The port.
        port: String,
    },
    /// A board speaking the ASCII protocol on a serial port.
    Ascii {
        /// The port.
        port: String,
    },
}

/// How the first move after power-up is made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FirstMovePolicy {
    /// Made at once (`--first-move auto`).
    Auto,
    /// Waits for a client's `first_move`.
    Ask,
}

/// The limits the bridge enforces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Servo1's range, deg.
    pub servo1_deg: (f64, f64),
    /// Servo3's range, deg.
    pub servo3_deg: (f64, f64),
    /// Servo2 is written as Servo1 plus this, deg.
    pub servo2_offset_deg: f64,
    /// The most a target moves within `window_s`, deg.
    pub max_step_deg: f64,
    /// The window of the rate limit, s.
    pub window_s: f64,
    /// The most a target moves within `window_s` while a controller collects data, deg.
    pub collect_step_deg: f64,
    /// A controller silent this long trips the deadman, s.
    pub deadman_s: f64,
    /// How long the deadman holds before moving to the safe pose, s.
    pub hold_s: f64,
    /// The safe pose (Servo1, Servo3), deg.
    pub safe_pose_deg: [f64; 2],
}

impl Limits {
    /// `[t1, t3]` clamped to the ranges.
    pub fn clamp(&self, t: [f64; 2]) -> [f64; 2] {
        [t[0].clamp(self.servo1_deg.0, self.servo1_deg.1), t[1].clamp(self.servo3_deg.0, self.servo3_deg.1)]
    }

    /// The ranges of the three board targets (Servo1, Servo2, Servo3), deg.
    pub fn board_ranges_deg(&self) -> [(f64, f64); 3] {
        let o = self.servo2_offset_deg;
        [self.servo1_deg, (self.servo1_deg.0 + o, self.servo1_deg.1 + o), self.servo3_deg]
    }

    /// The three board targets (Servo1, Servo2, Servo3) of `[t1, t3]`, deg.
    pub fn board_targets(&self, t: [f64; 2]) -> [f64; 3] {
        [t[0], t[0] + self.servo2_offset_deg, t[1]]
    }
}

/// Where the bridge's safety logic stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Nothing written yet.
    Idle,
    /// Following the controller's targets.
    Armed,
    /// The controller went silent or left: holding.
    DeadmanHold,
    /// Moving to (or at) the safe pose after a deadman hold.
    SafePose,
    /// E-stopped: holding, commands refused until arm.
    Estop,
}

impl Mode {
    /// As written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Armed => "armed",
            Mode::DeadmanHold => "deadman-hold",
            Mode::SafePose => "safe-pose",
            Mode::Estop => "estop",
        }
    }
}

/// The camera tracker's freshness.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackerHealth {
    /// A sample younger than the stale age.
    Ok,
    /// The latest sample is too old to use.
    Stale,
    /// No sample yet.
    Missing,
}

impl TrackerHealth {
    /// As written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            TrackerHealth::Ok => "ok",
            TrackerHealth::Stale => "stale",
            TrackerHealth::Missing => "missing",
        }
    }
}

/// The servo board's link as the safety logic sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BoardLink {
    /// Connected, and the safety logic has started from what it reported.
    Ok,
    /// Gone, or not yet reported since it (re)connected.
    Disconnected,
}

impl BoardLink {
    /// As written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            BoardLink::Ok => "ok",
            BoardLink::Disconnected => "disconnected",
        }
    }
}

/// How the camera tracker is doing: measured by the bridge on the samples that arrive over
/// UDP, or taken from its own tracking loop (`--tracker camera:...`, `virtual-camera`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerStatus {
    /// Frames (in process) or samples (over UDP) per second, over the last second or so.
    pub fps: f64,
    /// The last frame's latency from its capture to its sample, s, where it is known.
    pub latency_s: Option<f64>,
    /// The last frame's confidence (0 where it found no tip), where it is known.
    pub confidence: Option<f64>,
    /// Why the last frame has no position (`no_tip`, `ambiguous`, `saturated`, `dark`).
    pub why_not: Option<String>,
    /// The camera's failure while it lasts (a device missing or unplugged: it is reopened).
    pub problem: Option<String>,
    /// The bridge serves the camera's view (`/camera.mjpeg`).
    pub view: bool,
}

/// One tracker sample: the tip in the image frame of the paper's logs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TipSample {
    /// The tracker's clock at the frame, s.
    pub t_s: f64,
    /// Tip X, mm.
    pub x_mm: f64,
    /// Tip Y, mm.
    pub y_mm: f64,
    /// The tracker's confidence, 0-1, if it gives one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// From the frame's capture to this sample, s, if the tracker measures it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latency_s: Option<f64>,
}

/// A first move that waits for its confirmation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirstMove {
    /// Where it goes (Servo1, Servo2, Servo3), deg.
    pub targets_deg: [f64; 3],
    /// Why there.
    pub from: FirstMoveFrom,
}

/// Where a first move goes: where the servos most likely rest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FirstMoveFrom {
    /// The last targets written (this run, or an earlier one's state file).
    LastWritten,
    /// The safe pose (nothing written before).
    SafePose,
}

impl FirstMoveFrom {
    /// As written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            FirstMoveFrom::LastWritten => "last-written",
            FirstMoveFrom::SafePose => "safe-pose",
        }
    }
}

/// A servo the board holds away from its target after the move should have ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardLimit {
    /// Servo 1, 2 or 3.
    pub servo: u8,
    /// Its board channel.
    pub channel: u8,
    /// The target written, deg.
    pub target_deg: f64,
    /// Where the board holds it, deg.
    pub actual_deg: f64,
}

/// The recording in progress.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    /// The trial file.
    pub file: String,
    /// Rows written.
    pub rows: u64,
    /// The bridge's clock at the first row, s (its timestamps count from it).
    pub t0_s: Option<f64>,
}

/// Rows of a trial file (see [`ServerMsg::Rows`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedRows {
    /// The trial file's name in the recording folder.
    pub file: String,
    /// The index of the first of them among the file's rows (0: the first after the header),
    /// so that a client that missed some knows it.
    pub first: u64,
    /// The rows, each a line of the file without its newline (`timestamp,Servo1,Servo2,Servo3,X,Y`).
    pub lines: Vec<String>,
}

/// The bridge's state, every [`crate::STATE_PERIOD_S`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Counts the states: a gap is a missed frame.
    pub seq: u64,
    /// The bridge's clock since start, s.
    pub t_s: f64,
    /// The safety logic's mode.
    pub safety: Mode,
    /// What the board holds (Servo1, Servo2, Servo3), deg; `None` before the first write and
    /// while the board is gone.
    pub targets_deg: Option<[f64; 3]>,
    /// Where the rate limit takes the servos (Servo1, Servo3), deg.
    pub goal_deg: Option<[f64; 2]>,
    /// What the board reports, per servo (`None` for a channel that is off), deg.
    pub actual_deg: Option<[Option<f64>; 3]>,
    /// The latest tracker sample.
    pub tip: Option<TipSample>,
    /// Its freshness.
    pub tracker: TrackerHealth,
    /// How long ago it arrived, s.
    pub tracker_age_s: Option<f64>,
    /// Datagrams that were not samples.
    pub tracker_rejected: u64,
    /// The tracker's frame rate, latency and last confidence.
    pub tracker_status: TrackerStatus,
    /// The board's link.
    pub board: BoardLink,
    /// Why the board is not connected, when not.
    pub board_problem: Option<String>,
    /// An ASCII board's last refusal (its `E` line).
    pub board_refusal: Option<String>,
    /// Servos the board holds away from their targets.
    pub board_limit: Option<Vec<BoardLimit>>,
    /// A first move that waits for its confirmation.
    pub first_move: Option<FirstMove>,
    /// The bridge has had a signal and is stopping.
    pub stopping: bool,
    /// Data collection is on.
    pub collecting: bool,
    /// The rate limit in force, deg per window.
    pub step_limit_deg: f64,
    /// A client controls the rig.
    pub controller: bool,
    /// Observers connected.
    pub observers: usize,
    /// The last command the bridge applied.
    pub last_seq: Option<u64>,
    /// The bridge's clock at the last write to the board, s.
    pub written_t_s: Option<f64>,
    /// The recording in progress.
    pub recording: Option<Recording>,
    /// Why recording failed, if it did.
    pub record_error: Option<String>,
}

/// The answer to a command.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ack {
    /// The command's `seq`.
    pub seq: u64,
    /// What the board holds right after the command, Servo1, deg.
    pub servo1: f64,
    /// Servo2, deg.
    pub servo2: f64,
    /// Servo3, deg.
    pub servo3: f64,
    /// The clamped target, Servo1, deg.
    pub goal_servo1: f64,
    /// The clamped target, Servo3, deg.
    pub goal_servo3: f64,
    /// The command wrote to the board at once.
    pub written: bool,
    /// The command was outside the ranges.
    pub clamped: bool,
    /// The rate limit holds part of the move for later periods.
    pub rate_limited: bool,
    /// When rate limited: how long until the next step goes out, s.
    pub next_step_in_s: Option<f64>,
}

/// The command latencies so far.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    /// Commands accepted.
    pub commands: u64,
    /// Of them, those that wrote to the board at once.
    pub commands_written_at_once: u64,
    /// Writes of targets to the board (the rate limit's and the deadman's steps too).
    pub writes: u64,
    /// Latencies kept (the latest of the commands written at once).
    pub latency_samples: usize,
    /// Receipt to bytes flushed to the port, median, us.
    pub latency_p50_us: u32,
    /// 99th percentile, us.
    pub latency_p99_us: u32,
    /// Largest, us.
    pub latency_max_us: u32,
    /// Times the port was reopened after it had been lost.
    pub board_reopened: u32,
}

/// The bridge's `GET /sessions`: the recorded trial files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionList {
    /// The files, by name.
    pub files: Vec<SessionFile>,
}

/// One recorded trial file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionFile {
    /// Its name in the recording folder.
    pub name: String,
    /// Its size, bytes.
    pub bytes: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `as_str` of each variant is what serde writes for it.
    fn same_as_serde<T: Serialize + Copy>(all: &[T], as_str: fn(T) -> &'static str) {
        for &v in all {
            assert_eq!(serde_json::to_value(v).unwrap(), serde_json::Value::from(as_str(v)));
        }
    }

    /// Every variant of an enum, listed once: a variant added to the enum and not here fails
    /// to compile (the `match` is exhaustive).
    macro_rules! every {
        ($t:ident: $($v:ident),+) => {{
            let all = [$($t::$v),+];
            for x in all {
                match x {
                    $($t::$v)|+ => {}
                }
            }
            all
        }};
    }

    #[test]
    fn the_names_written_by_hand_are_the_names_serde_writes() {
        same_as_serde(&every!(Mode: Idle, Armed, DeadmanHold, SafePose, Estop), Mode::as_str);
        same_as_serde(&every!(TrackerHealth: Ok, Stale, Missing), TrackerHealth::as_str);
        same_as_serde(&every!(BoardLink: Ok, Disconnected), BoardLink::as_str);
        same_as_serde(&every!(FirstMoveFrom: LastWritten, SafePose), FirstMoveFrom::as_str);
        same_as_serde(&every!(Role: Control, Observe), Role::as_str);
        same_as_serde(&ErrorCode::ALL, ErrorCode::as_str);
    }
}
