//! The relay: the page at `/`, the websocket at `/ws` (axum over hyper; its websocket is
//! tokio-tungstenite), the recorded trial logs at `/sessions` (with the token), the 10 ms
//! safety clock, the 10 Hz state stream and the recorder.
//!
//! One [`Hub`] behind a mutex holds what must change together (the safety state, who
//! controls, the recorder); the board thread ([`crate::board::run`]) owns the serial port and
//! the tracker task the UDP socket. Every path into the hub is a parsed [`ClientMsg`].

use crate::board::{self, BoardConfig, BoardKind, BoardStatus, Calibration, Latencies, Write3};
use crate::camera::{ViewSlot, Viewer};
use crate::recorder::Recorder;
use crate::safety::{Limits, Refusal, Safety};
use crate::tracker::{self, Latest, STALE_S};
use crate::virtual_rig::{Eye, MaestroSettings, VirtualRig};
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use catheter_tracker::source::SourceSpec;
use catheter_twin::rig::effects::Effects;
use catheter_twin::rig::geometry::RigGeometry;
use catheter_wire::{self as wire, ClientMsg, ErrorCode, FirstMoveFrom, ProtoError, Role, ServerMsg, MAX_FRAME_BYTES, MAX_MESSAGE_BYTES, PROTOCOL};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::broadcast;

/// Which rig (`--rig`).
#[derive(Clone, Debug, PartialEq)]
pub enum RigSpec {
    /// The twin behind a virtual Maestro on a pty.
    Virtual,
    /// A real board on a serial port.
    Board(BoardKind, String),
}

impl std::str::FromStr for RigSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once(':') {
            _ if s == "virtual" => Ok(RigSpec::Virtual),
            Some(("maestro", p)) if !p.is_empty() => Ok(RigSpec::Board(BoardKind::Maestro, p.into())),
            Some(("ascii", p)) if !p.is_empty() => Ok(RigSpec::Board(BoardKind::Ascii, p.into())),
            _ => Err(format!("'{s}': expected virtual, maestro:PORT or ascii:PORT (e.g. maestro:/dev/ttyACM0)")),
        }
    }
}

/// Where the tracker's samples come from (`--tracker`).
#[derive(Clone, Debug, PartialEq)]
pub enum TrackerSpec {
    /// The virtual rig's own tracker (only with `--rig virtual`): the twin's tip as its camera
    /// model measures it.
    Virtual,
    /// The virtual rig seen through a rendered camera (only with `--rig virtual`): each step's
    /// frame of the twin's catheter, run through the project's tracker.
    VirtualCamera,
    /// UDP datagrams arriving at this address.
    Udp(SocketAddr),
    /// The bridge runs the tracker itself on a camera or a recording (`camera:DEVICE`,
    /// `frames:DIR`, `mjpeg:FILE`), with `--camera-calibration`.
    Camera(SourceSpec),
}

impl std::fmt::Display for TrackerSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TrackerSpec::Virtual => write!(f, "virtual"),
            TrackerSpec::VirtualCamera => write!(f, "virtual-camera"),
            TrackerSpec::Udp(a) => write!(f, "udp:{a}"),
            TrackerSpec::Camera(s) => write!(f, "{s}"),
        }
    }
}

impl std::str::FromStr for TrackerSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "virtual" => return Ok(TrackerSpec::Virtual),
            "virtual-camera" => return Ok(TrackerSpec::VirtualCamera),
            _ => {}
        }
        if ["camera:", "frames:", "mjpeg:"].iter().any(|p| s.starts_with(p)) {
            return s.parse().map(TrackerSpec::Camera);
        }
        match s.strip_prefix("udp:").map(str::parse::<SocketAddr>) {
            Some(Ok(a)) => Ok(TrackerSpec::Udp(a)),
            _ => Err(format!("'{s}': expected virtual, virtual-camera, udp:ADDR:PORT (e.g. udp:0.0.0.0:5005), camera:DEVICE, frames:DIR or mjpeg:FILE")),
        }
    }
}

/// Everything the bridge is started with.
#[derive(Clone, Debug)]
pub struct Config {
    /// The rig.
    pub rig: RigSpec,
    /// The board's angle-to-pulse calibration.
    pub calibration: Calibration,
    /// The tracker.
    pub tracker: TrackerSpec,
    /// The camera's calibration, for a tracker the bridge runs itself.
    pub camera_calibration: Option<catheter_tracker::calibration::Calibration>,
    /// The token clients must present.
    pub token: String,
    /// Record each session's trials here.
    pub record: Option<PathBuf>,
    /// Origins allowed besides the bridge's own address.
    pub allow_origins: Vec<String>,
    /// The safety limits (the safe pose among them).
    pub limits: Limits,
    /// The built page, if any.
    pub www: Option<PathBuf>,
    /// The virtual rig's effects and seed.
    pub effects: Effects,
    /// The virtual rig's geometry (the paper's rig by default).
    pub geometry: RigGeometry,
    /// The virtual twin's seed.
    pub seed: u64,
    /// How the virtual rig's Maestro is set up (only with [`RigSpec::Virtual`]).
    pub virtual_maestro: MaestroSettings,
    /// Keep the last targets written here, and make the first move after power-up to them
    /// ([`crate::last_targets`]).
    pub state_file: Option<PathBuf>,
    /// Make the first move without asking (`--first-move auto`): for a rig parked where the
    /// first move goes.
    pub first_move_auto: bool,
    /// A model set (`catheter train set`) the page offers in place of the shipped one, served
    /// at `/models/` ([`MODEL_SET_FILES`]).
    pub models: Option<PathBuf>,
}

/// The files of a model set the bridge serves at `/models/NAME`.
pub const MODEL_SET_FILES: [&str; 4] = ["manifest.json", "lstm.safetensors", "dqn.safetensors", "td3.safetensors"];

/// Check the model set in `dir`: its files are there and its manifest's `set_hash` is theirs
/// ([`wire::model_set::Manifest::vouch`]). The hash comes back.
pub fn check_model_set(dir: &std::path::Path) -> Result<String, String> {
    use wire::model_set::{Manifest, SetHash};
    let read = |n: &str| std::fs::read(dir.join(n)).map_err(|e| format!("--models {}: {n}: {e}", dir.display()));
    let files = SetHash::of(&read("lstm.safetensors")?, &read("dqn.safetensors")?, &read("td3.safetensors")?);
    let vouched = Manifest::parse(&read("manifest.json")?).and_then(|m| m.vouch(files));
    vouched.map(String::from).map_err(|e| format!("--models {}: {e}", dir.display()))
}

/// What must change together.
struct Hub {
    safety: Safety,
    controller: Option<u64>,
    next_client: u64,
    observers: usize,
    last_seq: Option<u64>,
    /// The bridge's clock at the last write to the board, s.
    last_write_s: Option<f64>,
    recording_wanted: bool,
    recorder: Option<Recorder>,
    record_error: Option<String>,
    /// The board was gone at the last tick: the safety logic is frozen until it returns.
    board_lost: bool,
    /// The board's [`BoardStatus::generation`] the safety logic started from: a newer one (the
    /// board reopened, or reset) starts it again; writes are tagged with it.
    board_gen: u64,
    /// Where the waiting first move's targets come from: `last-written` or `safe-pose`.
    first_move_from: FirstMoveFrom,
}

impl Hub {
    /// Apply `f` to the recorder, if one is open; an error closes it and is shown.
    fn record(&mut self, f: impl FnOnce(&mut Recorder) -> std::io::Result<()>) {
        if let Some(r) = self.recorder.as_mut() {
            if let Err(e) = f(r) {
                self.record_error = Some(format!("{}: {e}", r.path().display()));
                self.recorder = None;
            }
        }
    }
}

/// The bridge's shared state.
pub struct App {
    cfg: Config,
    origins: Vec<String>,
    hello: String,
    session: String,
    hub: Mutex<Hub>,
    board_tx: Mutex<mpsc::Sender<Write3>>,
    /// The board's side.
    pub board: Arc<Mutex<BoardStatus>>,
    /// Command latencies.
    pub latencies: Arc<Mutex<Latencies>>,
    tracker: Arc<Mutex<Latest>>,
    /// The camera's view for `/camera.mjpeg`, where the bridge tracks frames itself.
    view: Option<ViewSlot>,
    states: broadcast::Sender<Utf8Bytes>,
    t0: Instant,
    /// The virtual rig, when there is one.
    pub virtual_rig: Option<VirtualRig>,
    /// Commands accepted (written at once or not).
    commands: AtomicU64,
    /// The board's port.
    board_path: String,
}

/// A running bridge.
pub struct Bridge {
    /// Its address.
    pub addr: SocketAddr,
    /// The tracker's UDP address.
    pub tracker_addr: SocketAddr,
    /// Its state.
    pub app: Arc<App>,
}

fn now_s(app: &App) -> f64 {
    app.t0.elapsed().as_secs_f64()
}

impl App {
    /// Queue targets for the board at `now_s`, and tell the recorder: the period before ends
    /// here, and the period open now holds them. Called with the hub locked, so that the board gets the writes in the order
    /// the safety logic decided them.
    fn write(&self, h: &mut Hub, t: [f64; 2], received: Option<Instant>, now_s: f64) {
        let w = Write3 { targets_deg: self.cfg.limits.board_targets(t), received, generation: h.board_gen, max_deg_per_s: h.safety.deg_per_s() };
        let _ = self.board_tx.lock().unwrap().send(w);
        let tip = self.tip_for_record();
        h.record(|r| r.wrote(now_s, w.targets_deg, tip));
        h.last_write_s = Some(now_s);
    }

    /// The bridge's clock at `t`, s (the state's `t_s`).
    pub fn clock_s(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.t0).as_secs_f64()
    }

    /// The latest tracker sample, as the recorder takes it: arrival (s on the bridge's clock)
    /// and the tip.
    fn tip_for_record(&self) -> Option<crate::recorder::Tip> {
        let l = self.tracker.lock().unwrap();
        let (s, at) = (l.sample?, l.at?);
        Some((at.saturating_duration_since(self.t0).as_secs_f64(), [s.x_mm, s.y_mm]))
    }

    fn origin_allowed(&self, origin: &str) -> bool {
        self.origins.iter().any(|o| o.eq_ignore_ascii_case(origin))
    }

    /// The 10 Hz state message (and the recorder's period).
    fn state(&self, seq: u64) -> String {
        let now = Instant::now();
        let t = now_s(self);
        let (sample, age, health, tracker_status) = {
            let l = self.tracker.lock().unwrap();
            let view = self.view.as_ref().is_some_and(|v| v.lock().unwrap().seq > 0);
            (l.sample, l.age_s(now), l.health(now), l.status(now, view))
        };
        let rejected = self.tracker.lock().unwrap().rejected;
        let tip = self.tip_for_record().filter(|_| age.is_some_and(|a| a <= STALE_S));
        let board = self.board.lock().unwrap().clone();
        let mut hub = self.hub.lock().unwrap();
        // What the board holds: the targets last written to it (as the safety logic decided
        // them: the board thread may not have taken the last one yet); nothing while it is gone.
        let held = hub.safety.written().filter(|_| !hub.board_lost).map(|w| self.cfg.limits.board_targets(w));
        hub.record(|r| r.tick(t, held, tip));
        let recording = hub.recorder.as_ref().map(|r| wire::Recording { file: r.path().display().to_string(), rows: r.rows(), t0_s: r.t0_s() });
        let first_move = hub.safety.first_move().map(|f| wire::FirstMove { targets_deg: self.cfg.limits.board_targets(f), from: hub.first_move_from });
        ServerMsg::State(wire::State {
            seq,
            t_s: t,
            safety: hub.safety.mode(),
            targets_deg: held,
            goal_deg: hub.safety.written().map(|_| hub.safety.goal()),
            actual_deg: board.positions_deg,
            tip: sample,
            tracker: health,
            tracker_age_s: age,
            tracker_rejected: rejected,
            tracker_status,
            // Ok once the safety logic has started from what the board reported.
            board: if board.connected && hub.board_gen == board.generation { wire::BoardLink::Ok } else { wire::BoardLink::Disconnected },
            board_problem: board.problem,
            board_refusal: board.refusal,
            board_limit: (!board.limits.is_empty()).then_some(board.limits),
            first_move,
            stopping: hub.safety.parking(),
            collecting: hub.safety.collecting(),
            step_limit_deg: hub.safety.step_deg(),
            controller: hub.controller.is_some(),
            observers: hub.observers,
            last_seq: hub.last_seq,
            written_t_s: hub.last_write_s,
            recording,
            record_error: hub.record_error.clone(),
        })
        .to_json()
    }
}

/// The clock: the safety tick every 10 ms, the state every [`wire::STATE_PERIOD_S`].
async fn clock(app: Arc<App>) {
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    let mut state = tokio::time::interval(Duration::from_secs_f64(wire::STATE_PERIOD_S));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    // After a stall, the next state comes a full period later (no burst of states).
    state.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut seq = 0u64;
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let (connected, generation, positions, last) = {
                    let b = app.board.lock().unwrap();
                    (b.connected, b.generation, b.positions_deg, b.last_sent_deg)
                };
                let now = now_s(&app);
                let mut hub = app.hub.lock().unwrap();
                if !connected {
                    // Nothing reaches the servos: decide nothing (no deadman approach queued
                    // up to be written in one go when the board returns).
                    if !hub.board_lost {
                        hub.board_lost = true;
                        hub.safety.board_lost(now);
                    }
                    continue;
                }
                if hub.board_gen != generation {
                    // The board is back, or was reset with the port open: start again from
                    // what it reports.
                    if !hub.board_lost {
                        hub.safety.board_lost(now);
                    }
                    hub.board_lost = false;
                    hub.board_gen = generation;
                    hub.first_move_from = if last.is_some() { FirstMoveFrom::LastWritten } else { FirstMoveFrom::SafePose };
                    if let Some(w) = hub.safety.board_ready(positions.unwrap_or([None; 3]), last.map(|s| [s[0], s[2]]), now) {
                        app.write(&mut hub, w, None, now);
                    }
                    if app.cfg.first_move_auto {
                        if let Ok(Some(w)) = hub.safety.confirm_first_move(now) {
                            app.write(&mut hub, w, None, now);
                        }
                    }
                }
                if let Some(w) = hub.safety.tick(now) {
                    app.write(&mut hub, w, None, now);
                }
            }
            _ = state.tick() => {
                seq += 1;
                let s = app.state(seq);
                let _ = app.states.send(Utf8Bytes::from(s));
            }
        }
    }
}

impl App {
    /// Stop, as on a signal: refuse commands, take the rig to the safe pose under the rate
    /// limit (nothing moves in an e-stop, or when the board holds nothing), wait until the
    /// board reports the servos there (at most `timeout`), then close the recording and keep
    /// the last targets in the state file. What happened, for the user.
    pub async fn stop(&self, timeout: Duration) -> String {
        let moving = self.hub.lock().unwrap().safety.park(now_s(self));
        let safe = self.cfg.limits.board_targets(self.cfg.limits.clamp(self.cfg.limits.safe_pose_deg));
        let t0 = Instant::now();
        let mut connected_at = Instant::now();
        let outcome = loop {
            if !moving {
                break "nothing moved (e-stopped, or the board holds nothing)".to_string();
            }
            let (connected, pos, limited) = {
                let b = self.board.lock().unwrap();
                (b.connected, b.positions_deg, !b.limits.is_empty())
            };
            let (written, mode, first_move) = {
                let h = self.hub.lock().unwrap();
                (h.safety.parked(), h.safety.mode(), h.safety.first_move().is_some())
            };
            let there = pos.is_some_and(|p| (0..3).all(|i| p[i].is_some_and(|v| (v - safe[i]).abs() <= board::AT_TARGET_DEG)));
            if connected {
                connected_at = Instant::now();
            }
            if written && there {
                break format!("parked at the safe pose in {:.1} s", t0.elapsed().as_secs_f64());
            }
            let stuck = match () {
                _ if mode == crate::safety::Mode::Estop => Some("e-stopped on the way"),
                _ if first_move => Some("the board was reset on the way (its channels are off)"),
                _ if written && limited => Some("the board holds a servo short of the safe pose (board_limit)"),
                _ if connected_at.elapsed() > Duration::from_secs(2) => Some("the board is disconnected"),
                _ if t0.elapsed() > timeout => Some("not there in time"),
                _ => None,
            };
            if let Some(why) = stuck {
                break format!("not parked: {why}; the servos stay where they are");
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        // The recording's last period ends with a tip seen after the servos got there.
        let end = now_s(self);
        let wait = Instant::now();
        while self.tip_for_record().is_some_and(|(arrived, _)| arrived <= end) && wait.elapsed() < Duration::from_millis(300) {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let tip = self.tip_for_record();
        {
            let mut h = self.hub.lock().unwrap();
            h.record(|r| r.finish(tip));
            h.recording_wanted = false;
            h.recorder = None;
        }
        if let (Some(f), Some(t)) = (&self.cfg.state_file, self.board.lock().unwrap().last_sent_deg) {
            if let Err(e) = crate::last_targets::save(f, t, &self.board_path) {
                return format!("{outcome}; cannot keep the last targets in {}: {e}", f.display());
            }
        }
        outcome
    }
}

fn reply(m: ServerMsg) -> Message {
    Message::Text(Utf8Bytes::from(m.to_json()))
}

fn error(code: ErrorCode, message: impl Into<String>) -> Message {
    Message::Text(Utf8Bytes::from(ProtoError::new(code, message).to_json()))
}

/// Tokens compared without an early exit.
fn same_token(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// One client's connection.
async fn client(mut socket: WebSocket, app: Arc<App>) {
    if socket.send(Message::Text(Utf8Bytes::from(app.hello.clone()))).await.is_err() {
        return;
    }
    let id = {
        let mut h = app.hub.lock().unwrap();
        h.next_client += 1;
        h.next_client
    };
    let mut role: Option<Role> = None;
    let mut states: Option<broadcast::Receiver<Utf8Bytes>> = None;
    let auth_deadline = tokio::time::sleep(Duration::from_secs(10));
    tokio::pin!(auth_deadline);
    loop {
        let state = async {
            match states.as_mut() {
                Some(rx) => rx.recv().await,
                None => std::future::pending().await,
            }
        };
        let out: Option<Message> = tokio::select! {
            m = socket.recv() => {
                let received = Instant::now();
                match m {
                    Some(Ok(Message::Text(t))) => Some(handle(&app, id, &mut role, &mut states, t.as_str(), received)),
                    Some(Ok(Message::Binary(_))) => Some(error(ErrorCode::BadJson, "binary messages are not part of the protocol; send JSON text")),
                    Some(Ok(_)) => None,
                    Some(Err(_)) | None => break,
                }
            }
            s = state => match s {
                Ok(s) => Some(Message::Text(s)),
                Err(broadcast::error::RecvError::Lagged(_)) => None,
                Err(broadcast::error::RecvError::Closed) => break,
            },
            _ = &mut auth_deadline, if role.is_none() => {
                let _ = socket.send(error(ErrorCode::NotAuthed, "no auth within 10 s")).await;
                break;
            }
        };
        if let Some(m) = out {
            if socket.send(m).await.is_err() {
                break;
            }
        }
    }
    let mut h = app.hub.lock().unwrap();
    match role {
        Some(Role::Control) if h.controller == Some(id) => {
            h.controller = None;
            h.recorder = None;
            let now = now_s(&app);
            h.safety.set_controller(false, now);
        }
        Some(Role::Observe) => h.observers -= 1,
        _ => {}
    }
}

/// Act on one text message from client `id`; the reply.
fn handle(app: &Arc<App>, id: u64, role: &mut Option<Role>, states: &mut Option<broadcast::Receiver<Utf8Bytes>>, text: &str, received: Instant) -> Message {
    let msg = match wire::parse(text) {
        Ok(m) => m,
        Err(e) => return Message::Text(Utf8Bytes::from(e.to_json())),
    };
    let now = now_s(app);
    // The replies that need no hub (a stats request never holds up the safety clock).
    match (&msg, *role) {
        (ClientMsg::Ping { t }, Some(_)) => return reply(ServerMsg::Pong { t: *t }),
        (ClientMsg::Stats, Some(_)) => {
            let (samples, written_at_once) = app.latencies.lock().unwrap().snapshot();
            let (kept, p50, p99, max) = board::latency_summary(samples);
            let (reopened, writes) = {
                let b = app.board.lock().unwrap();
                (b.reopened, b.writes)
            };
            let commands = app.commands.load(Ordering::Relaxed);
            return reply(ServerMsg::Stats(wire::Stats {
                commands,
                commands_written_at_once: written_at_once,
                writes,
                latency_samples: kept,
                latency_p50_us: p50,
                latency_p99_us: p99,
                latency_max_us: max,
                board_reopened: reopened,
            }));
        }
        _ => {}
    }
    let mut h = app.hub.lock().unwrap();
    let controls = h.controller == Some(id);
    match (msg, *role) {
        (ClientMsg::Auth { token, role: want }, None) => {
            if !same_token(&token, &app.cfg.token) {
                return error(ErrorCode::BadToken, "wrong token: use the one the bridge printed at start (or gave with --token)");
            }
            if want == Role::Control {
                if h.controller.is_some() {
                    return error(ErrorCode::ControllerTaken, "another client controls the rig; connect as an observer, or ask it to leave");
                }
                h.controller = Some(id);
                h.safety.set_controller(true, now);
                if h.recording_wanted {
                    start_recording(app, &mut h);
                }
            } else {
                h.observers += 1;
            }
            *role = Some(want);
            *states = Some(app.states.subscribe());
            reply(ServerMsg::Authed { role: want, client: id })
        }
        (ClientMsg::Auth { .. }, Some(_)) => error(ErrorCode::BadField, "already authenticated"),
        (_, None) => error(ErrorCode::NotAuthed, "the first message must be {\"op\":\"auth\",\"token\":...,\"role\":...}"),
        // Answered before the hub was locked.
        (ClientMsg::Ping { .. } | ClientMsg::Stats, _) => error(ErrorCode::BadField, "ping and stats are answered without the hub"),
        (ClientMsg::Estop, _) => {
            h.safety.estop(now);
            reply(ServerMsg::Estopped { by: id })
        }
        (_, Some(_)) if !controls => error(ErrorCode::NotController, "only the controlling client may do that"),
        (ClientMsg::Command { seq, servo1, servo3 }, _) => {
            if !app.board.lock().unwrap().connected {
                return error(ErrorCode::BoardDisconnected, "the servo board is not connected; the command was not applied");
            }
            match h.safety.command([servo1, servo3], now) {
                Ok((a, write)) => {
                    h.last_seq = Some(seq);
                    app.commands.fetch_add(1, Ordering::Relaxed);
                    // The period of the last command ends here; this one's starts with what the
                    // board holds, and with what the rate limit writes to it later in the period.
                    let b = app.cfg.limits.board_targets(a.now_deg);
                    let tip = app.tip_for_record();
                    h.record(|r| r.command(now, b, tip));
                    if let Some(w) = write {
                        app.write(&mut h, w, Some(received), now);
                    }
                    reply(ServerMsg::Ack(wire::Ack {
                        seq,
                        servo1: b[0],
                        servo2: b[1],
                        servo3: b[2],
                        goal_servo1: a.goal_deg[0],
                        goal_servo3: a.goal_deg[1],
                        written: a.written,
                        clamped: a.clamped,
                        rate_limited: a.rate_limited,
                        next_step_in_s: a.next_step_in_s,
                    }))
                }
                Err(r) => refused(r, &app.cfg.limits),
            }
        }
        (ClientMsg::FirstMove, _) => {
            if !app.board.lock().unwrap().connected {
                return error(ErrorCode::BoardDisconnected, "the servo board is not connected; nothing was written");
            }
            match h.safety.confirm_first_move(now) {
                Ok(w) => {
                    if let Some(w) = w {
                        app.write(&mut h, w, None, now);
                    }
                    let b = h.safety.written().map(|w| app.cfg.limits.board_targets(w));
                    reply(ServerMsg::FirstMoved { targets_deg: b, moved: w.is_some() })
                }
                Err(r) => refused(r, &app.cfg.limits),
            }
        }
        (ClientMsg::Arm, _) => match h.safety.arm(now) {
            Ok(()) => reply(ServerMsg::Armed {}),
            Err(r) => refused(r, &app.cfg.limits),
        },
        (ClientMsg::Collect { on }, _) => match h.safety.set_collecting(on) {
            Ok(step) => reply(ServerMsg::Collect { on, collect_step_deg: step, window_s: app.cfg.limits.window_s }),
            Err(r) => refused(r, &app.cfg.limits),
        },
        (ClientMsg::Record { on }, _) => {
            if app.cfg.record.is_none() {
                return error(ErrorCode::NoRecording, "the bridge was started without --record DIR");
            }
            h.recording_wanted = on;
            h.recorder = None;
            if on {
                start_recording(app, &mut h);
            }
            let file = h.recorder.as_ref().map(|r| r.path().display().to_string());
            reply(ServerMsg::Recording { on, file, error: h.record_error.clone() })
        }
    }
}

/// The error for a refusal of the safety logic.
fn refused(r: Refusal, limits: &Limits) -> Message {
    match r {
        Refusal::Estopped => error(ErrorCode::Estopped, "e-stopped: send {\"op\":\"arm\"} to release"),
        Refusal::NotReady => error(ErrorCode::BoardDisconnected, "the servo board has not reported its positions yet; nothing was written"),
        Refusal::Stopping => error(ErrorCode::Stopping, "the bridge is stopping: it takes the rig to the safe pose and exits"),
        Refusal::FirstMove(f) => {
            let b = limits.board_targets(f);
            error(
                ErrorCode::FirstMove,
                format!(
                    "the board cannot limit its first move after power-up (a channel is off): confirm the first move to Servo1 {:.1}, Servo2 {:.1}, Servo3 {:.1} deg (the page's first-move button, or {{\"op\":\"first_move\"}}) once the servos rest there, or park them there by hand",
                    b[0], b[1], b[2]
                ),
            )
        }
    }
}

fn start_recording(app: &App, h: &mut Hub) {
    let Some(dir) = &app.cfg.record else { return };
    match Recorder::start(dir, &app.session) {
        Ok(r) => {
            h.recorder = Some(r);
            h.record_error = None;
        }
        Err(e) => h.record_error = Some(format!("{}: {e}", dir.display())),
    }
}

async fn ws(ws: WebSocketUpgrade, headers: HeaderMap, State(app): State<Arc<App>>) -> Response {
    if let Some(o) = headers.get(header::ORIGIN) {
        let origin = o.to_str().unwrap_or("");
        if !app.origin_allowed(origin) {
            return (StatusCode::FORBIDDEN, format!("origin '{origin}' is not allowed; start the bridge with --allow-origin {origin} to allow it\n"))
                .into_response();
        }
    }
    ws.max_message_size(MAX_FRAME_BYTES).max_frame_size(MAX_FRAME_BYTES).on_upgrade(move |s| client(s, app))
}

/// The query of a route that needs the bridge's token.
#[derive(serde::Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// The layer in front of the routes that need `?token=`: the bridge's token, or 401.
async fn require_token(State(app): State<Arc<App>>, Query(q): Query<TokenQuery>, request: Request, next: Next) -> Response {
    if q.token.is_some_and(|t| same_token(&t, &app.cfg.token)) {
        next.run(request).await
    } else {
        (StatusCode::UNAUTHORIZED, "the token is missing or wrong\n").into_response()
    }
}

/// `GET /sessions?token=T`: the recorded trial logs, newest first, as
/// `{"files":[{"name":...,"bytes":...}]}` (the page's diagnosis reads them).
async fn sessions(State(app): State<Arc<App>>) -> Response {
    let Some(dir) = &app.cfg.record else { return (StatusCode::NOT_FOUND, "this bridge records nothing (start it with --record DIR)\n").into_response() };
    let mut files: Vec<(String, u64)> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| Some((e.file_name().into_string().ok()?, e.metadata().ok()?.len())))
                .filter(|(n, _)| n.ends_with(".csv"))
                .collect()
        })
        .unwrap_or_default();
    files.sort_by(|a, b| b.0.cmp(&a.0));
    let list = wire::SessionList { files: files.into_iter().map(|(name, bytes)| wire::SessionFile { name, bytes }).collect() };
    ([(header::CONTENT_TYPE, "application/json")], serde_json::to_string(&list).expect("a list always serialises")).into_response()
}

/// `GET /sessions/NAME?token=T`: one recorded trial log.
async fn session_file(axum::extract::Path(name): axum::extract::Path<String>, State(app): State<Arc<App>>) -> Response {
    let ok_name = name.ends_with(".csv") && !name.contains(['/', '\\']) && !name.starts_with('.');
    match (&app.cfg.record, ok_name) {
        (Some(dir), true) => match std::fs::read_to_string(dir.join(&name)) {
            Ok(t) => ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], t).into_response(),
            Err(_) => (StatusCode::NOT_FOUND, "no such recording\n").into_response(),
        },
        _ => (StatusCode::NOT_FOUND, "no such recording\n").into_response(),
    }
}

/// `GET /camera.mjpeg?token=T`: the camera's view (the frame with the workspace's axes and
/// the detection) as an MJPEG stream (`multipart/x-mixed-replace`, which an `<img>` shows),
/// each new view as it is made, at most every [`crate::camera::VIEW_PERIOD_S`].
async fn camera_view(State(app): State<Arc<App>>) -> Response {
    let Some(slot) = app.view.clone() else {
        return (StatusCode::NOT_FOUND, "this bridge's tracker has no camera (--tracker camera:DEVICE or virtual-camera)\n").into_response();
    };
    const BOUNDARY: &str = "catheterframe";
    let period = Duration::from_secs_f64(crate::camera::VIEW_PERIOD_S / 2.0);
    let frames = futures_util::stream::unfold((slot, 0u64), move |(slot, last)| async move {
        loop {
            let next = {
                let v = slot.lock().unwrap();
                (v.seq != last && !v.jpeg.is_empty()).then(|| (v.seq, v.jpeg.clone()))
            };
            match next {
                Some((seq, jpeg)) => {
                    let mut part = format!("--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n", jpeg.len()).into_bytes();
                    part.extend_from_slice(&jpeg);
                    part.extend_from_slice(b"\r\n");
                    return Some((Ok::<_, std::convert::Infallible>(axum::body::Bytes::from(part)), (slot, seq)));
                }
                None => tokio::time::sleep(period).await,
            }
        }
    });
    (
        [(header::CONTENT_TYPE, format!("multipart/x-mixed-replace; boundary={BOUNDARY}")), (header::CACHE_CONTROL, "no-store".to_string())],
        axum::body::Body::from_stream(frames),
    )
        .into_response()
}

/// `GET /models/NAME`: a file of the model set given with `--models` (the page loads it).
async fn model_file(axum::extract::Path(name): axum::extract::Path<String>, State(app): State<Arc<App>>) -> Response {
    match (&app.cfg.models, MODEL_SET_FILES.contains(&name.as_str())) {
        (Some(dir), true) => match std::fs::read(dir.join(&name)) {
            Ok(b) => {
                let kind = if name.ends_with(".json") { "application/json" } else { "application/octet-stream" };
                ([(header::CONTENT_TYPE, kind)], b).into_response()
            }
            Err(_) => (StatusCode::NOT_FOUND, "no such model file\n").into_response(),
        },
        _ => (StatusCode::NOT_FOUND, "this bridge serves no model set (start it with --models DIR)\n").into_response(),
    }
}

/// The static files of `www`.
fn page(www: Option<PathBuf>) -> Router {
    match www {
        Some(dir) => Router::new().fallback_service(tower_http::services::ServeDir::new(dir)),
        None => Router::new().fallback(|| async { (StatusCode::NOT_FOUND, "this bridge serves no page (start it with --www DIR)\n") }),
    }
}

/// Serve only the files of `root` on `listener` (no rig).
pub async fn serve(listener: tokio::net::TcpListener, root: PathBuf) -> std::io::Result<()> {
    axum::serve(listener, page(Some(root))).await
}

/// The session's name: the start time, UTC.
fn session_name() -> String {
    let t = time::OffsetDateTime::now_utc();
    format!("session-{:04}{:02}{:02}-{:02}{:02}{:02}", t.year(), u8::from(t.month()), t.day(), t.hour(), t.minute(), t.second())
}

/// Start the bridge on `listener`: the tracker, the rig (virtual or real), the board thread,
/// the clock; serve until the runtime ends.
pub async fn start(cfg: Config, listener: tokio::net::TcpListener) -> Result<Bridge, String> {
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let models_hash = cfg.models.as_deref().map(check_model_set).transpose()?;
    let tracker_bind = match (&cfg.tracker, &cfg.rig) {
        (TrackerSpec::Udp(a), _) => *a,
        (TrackerSpec::Virtual | TrackerSpec::VirtualCamera, RigSpec::Virtual) => "127.0.0.1:0".parse().expect("an address"),
        (TrackerSpec::Virtual | TrackerSpec::VirtualCamera, RigSpec::Board(..)) => {
            return Err("--tracker virtual and virtual-camera need --rig virtual; a real rig's tracker is udp:ADDR:PORT or camera:DEVICE".into())
        }
        // The port stays open for a tracker of the lab's own beside the camera.
        (TrackerSpec::Camera(_), _) => "127.0.0.1:0".parse().expect("an address"),
    };
    match (&cfg.tracker, &cfg.camera_calibration) {
        (TrackerSpec::Camera(s), None) => return Err(format!("--tracker {s} needs --camera-calibration FILE (tracker calibrate writes one)")),
        (TrackerSpec::Virtual | TrackerSpec::Udp(_), Some(_)) => {
            return Err(format!("--camera-calibration is for --tracker camera:DEVICE, frames:DIR, mjpeg:FILE or virtual-camera, not {}", cfg.tracker))
        }
        _ => {}
    }
    let view = matches!(cfg.tracker, TrackerSpec::Camera(_) | TrackerSpec::VirtualCamera).then(ViewSlot::default);
    let udp = tokio::net::UdpSocket::bind(tracker_bind).await.map_err(|e| format!("tracker: cannot listen on udp:{tracker_bind}: {e}"))?;
    let tracker_addr = udp.local_addr().map_err(|e| e.to_string())?;
    let (virtual_rig, kind, path) = match &cfg.rig {
        RigSpec::Virtual => {
            let to = if tracker_addr.ip().is_unspecified() { SocketAddr::from(([127, 0, 0, 1], tracker_addr.port())) } else { tracker_addr };
            let eye = match &view {
                Some(v) if cfg.tracker == TrackerSpec::VirtualCamera => {
                    Eye::Camera { viewer: Viewer::new(v), calibration: cfg.camera_calibration.clone().map(Box::new) }
                }
                _ if matches!(cfg.tracker, TrackerSpec::Camera(_)) => Eye::Blind,
                _ => Eye::Direct,
            };
            let v = VirtualRig::start(cfg.calibration.clone(), cfg.virtual_maestro.clone(), cfg.geometry.params().and_effects(&cfg.effects), cfg.seed, to, eye)
                .map_err(|e| format!("the virtual rig: {e}"))?;
            let p = v.port_path.clone();
            (Some(v), BoardKind::Maestro, p)
        }
        RigSpec::Board(k, p) => (None, k.clone(), p.clone()),
    };
    let latest = Arc::new(Mutex::new(Latest::default()));
    tokio::spawn(tracker::listen(udp, latest.clone()));
    if let (TrackerSpec::Camera(spec), Some(cal), Some(view)) = (&cfg.tracker, &cfg.camera_calibration, &view) {
        crate::camera::spawn(spec.clone(), cal.clone(), &latest, view).map_err(|e| format!("the camera tracker: {e}"))?;
    }
    let (tx, rx) = mpsc::channel();
    let last_sent_deg = match &cfg.state_file {
        Some(f) => crate::last_targets::load(f)?,
        None => None,
    };
    let status = Arc::new(Mutex::new(BoardStatus { problem: Some("opening the port".into()), last_sent_deg, ..BoardStatus::default() }));
    let lat = Arc::new(Mutex::new(Latencies::default()));
    let board_path = path.clone();
    let board_cfg = BoardConfig {
        kind: kind.clone(),
        path,
        cal: cfg.calibration.clone(),
        poll: Duration::from_millis(100),
        max_deg_per_s: cfg.limits.max_step_deg / cfg.limits.window_s,
        state_file: cfg.state_file.clone(),
    };
    let (s2, l2) = (status.clone(), lat.clone());
    std::thread::spawn(move || board::run(board_cfg, rx, s2, l2));
    let mut origins = vec![format!("http://{addr}")];
    if addr.ip().is_loopback() {
        origins.push(format!("http://localhost:{}", addr.port()));
    }
    origins.extend(cfg.allow_origins.iter().map(|o| o.trim_end_matches('/').to_string()));
    let session = session_name();
    let rig = match &cfg.rig {
        RigSpec::Virtual => wire::Rig::Virtual { board: "maestro".into(), effects: cfg.effects.compact() },
        RigSpec::Board(BoardKind::Maestro, p) => wire::Rig::Maestro { port: p.clone() },
        RigSpec::Board(BoardKind::Ascii, p) => wire::Rig::Ascii { port: p.clone() },
    };
    let hello = ServerMsg::Hello(wire::Hello {
        protocol: PROTOCOL,
        rig,
        tracker: cfg.tracker.to_string(),
        limits: cfg.limits.clone(),
        session: session.clone(),
        recording: cfg.record.is_some(),
        max_message_bytes: MAX_MESSAGE_BYTES,
        state_period_s: wire::STATE_PERIOD_S,
        first_move: if cfg.first_move_auto { wire::FirstMovePolicy::Auto } else { wire::FirstMovePolicy::Ask },
        models: models_hash,
        pulse_range_us: [0, 1, 2].map(|i| board::pulse_range_us(cfg.calibration.channels()[i], cfg.limits.board_ranges_deg()[i])),
        outside_factory_limits: if kind == BoardKind::Maestro {
            board::outside_factory_limits(&cfg.calibration, cfg.limits.board_ranges_deg())
        } else {
            Vec::new()
        },
    })
    .to_json();
    let hub = Hub {
        safety: Safety::new(cfg.limits.clone()),
        controller: None,
        next_client: 0,
        observers: 0,
        last_seq: None,
        last_write_s: None,
        recording_wanted: cfg.record.is_some(),
        recorder: None,
        record_error: None,
        board_lost: true,
        board_gen: 0,
        first_move_from: FirstMoveFrom::SafePose,
    };
    let (states, _) = broadcast::channel(16);
    let www = cfg.www.clone();
    let app = Arc::new(App {
        cfg,
        origins,
        hello,
        session,
        hub: Mutex::new(hub),
        board_tx: Mutex::new(tx),
        board: status,
        latencies: lat,
        tracker: latest,
        view,
        states,
        t0: Instant::now(),
        virtual_rig,
        commands: AtomicU64::new(0),
        board_path,
    });
    tokio::spawn(clock(app.clone()));
    let recordings = Router::new()
        .route("/sessions", get(sessions))
        .route("/sessions/{name}", get(session_file))
        .route("/camera.mjpeg", get(camera_view))
        .route_layer(axum::middleware::from_fn_with_state(app.clone(), require_token));
    let router = Router::new().route("/ws", get(ws)).merge(recordings).route("/models/{name}", get(model_file)).with_state(app.clone()).merge(page(www));
    tokio::spawn(async move {
        let _ = axum::serve(listener, router).await;
    });
    Ok(Bridge { addr, tracker_addr, app })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_name_the_accepted_forms() {
        assert_eq!("virtual".parse::<RigSpec>(), Ok(RigSpec::Virtual));
        assert_eq!("maestro:/dev/ttyACM0".parse::<RigSpec>(), Ok(RigSpec::Board(BoardKind::Maestro, "/dev/ttyACM0".into())));
        assert!("maestro:".parse::<RigSpec>().unwrap_err().contains("maestro:PORT"));
        assert_eq!("udp:0.0.0.0:5005".parse::<TrackerSpec>(), Ok(TrackerSpec::Udp("0.0.0.0:5005".parse().unwrap())));
        assert!("udp:nowhere".parse::<TrackerSpec>().is_err());
        assert!(same_token("abc", "abc") && !same_token("abc", "abd") && !same_token("abc", "ab"));
        let name = session_name();
        assert!(name.starts_with("session-20") && name.len() == "session-20261221-021749".len(), "{name}");
    }
}
