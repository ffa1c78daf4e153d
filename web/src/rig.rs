//! The page's side of the bridge (`bridge/PROTOCOL.md`): a websocket to the bridge that served
//! the page (or one typed in), and the loop that drives a run on the live rig.
//!
//! A run on the rig goes in two phases, both paced by the bridge's 10 Hz state stream as
//! `catheter_core::rig_loop` paces them (the command line's `--plant rig` alike):
//! 1. **to the start** ([`ToStart`]): the setup's start command is sent until the board holds
//!    it, the servos report it and the tracker has seen the tip rest there;
//! 2. **running**: the [`Runner`] (built with [`Runner::on_rig`] on the tracker's tip) chooses
//!    its action ahead ([`Runner::prepare`]) and the command goes out. The first state a
//!    period later in which the bridge has applied it and whose tracker sample arrived after
//!    it was sent gives the tip ([`StepWait`], then [`Runner::measured`]), and the step is
//!    taken: a step is one period, as on the paper's rig. The actions are computed in the page.
//!
//! A board that has just powered up cannot rate-limit its first move: the bridge then names it
//! in its state (`first_move`), the panel shows it with a button, and no run starts until the
//! visitor has made it.
//!
//! The run ends, with the reason shown, when the bridge refuses one of its commands, stops
//! following it (e-stop, deadman) or the tracker gives no fresh tip for [`NO_TIP_MS`]; nothing
//! is made up. A manual run waiting for the visitor's action sends the held targets again each
//! period, so the bridge's deadman does not take the rig away meanwhile.
//!
//! [`RigLink`] holds no socket: what it sends goes to its outbox, which the page's store
//! ([`crate::store`]) hands to the [`Socket`] after each action, and what the socket hears
//! comes back as actions. So the whole rig loop runs, and is tested, without a browser's
//! websocket.

use std::rc::Rc;

use catheter_core::rig::ServoCommand;
use catheter_core::rig_loop::{BridgeState, Next, StepWait, ToStart};
use catheter_core::runner::{Models, Runner, Status};
use catheter_wire::{ClientMsg, ErrorCode, Hello, Mode, Role, ServerMsg};
use gloo::events::EventListener;
use wasm_bindgen::JsCast;
use web_sys::{MessageEvent, WebSocket};

use crate::run_loop::now_ms;
use crate::session::Session;

/// Shown when an e-stop could not go out.
pub const ESTOP_NOT_SENT: &str = "E-STOP NOT SENT: there is no connection to the bridge. Stop the rig at the bridge (Ctrl-C) or at its power.";

/// Where the connection stands.
#[derive(Clone, Debug, PartialEq)]
pub enum Conn {
    /// Not connected (why, if it failed or closed).
    Closed(Option<String>),
    /// Opening.
    Connecting,
    /// Open and authenticated in a role.
    Open(Role),
}

/// The rig run's phase.
#[derive(Clone, Debug, PartialEq)]
pub enum Drive {
    /// Not driving.
    Idle,
    /// Bringing the rig to the setup's start (`None`: not begun).
    ToStart(Option<ToStart>),
    /// A command went out, waiting for the tip a period later; `None`: a manual run waiting
    /// for the visitor's next action (the rig holds).
    Running(Option<StepWait>),
}

/// The connection and what it last heard.
#[derive(Debug)]
pub struct RigLink {
    /// The socket is open (it has fired `open` and not `close`).
    open: bool,
    /// Messages for the bridge, sent after the action that wrote them.
    outbox: Vec<ClientMsg>,
    /// The websocket's address.
    pub url: String,
    /// The token.
    pub token: String,
    /// Connection state.
    pub conn: Conn,
    /// The bridge's `hello`.
    pub hello: Option<Hello>,
    /// The latest `state`.
    pub state: Option<BridgeState>,
    /// The round trip of the latest ping, ms.
    pub rtt_ms: Option<f64>,
    last_ping_ms: f64,
    /// The latest error, from the bridge or the loop.
    pub error: Option<String>,
    /// Record each run as a trial (when the bridge records).
    pub record: bool,
    /// The run's phase.
    pub drive: Drive,
    seq: u64,
}

/// The bridge that served this page: `ws://HOST/ws`, and the `token` of the page's URL.
pub fn default_address() -> (String, String) {
    let loc = web_sys::window().map(|w| w.location());
    let host = loc.as_ref().and_then(|l| l.host().ok()).unwrap_or_default();
    let scheme = if loc.as_ref().and_then(|l| l.protocol().ok()).as_deref() == Some("https:") { "wss" } else { "ws" };
    let href = loc.and_then(|l| l.href().ok()).unwrap_or_default();
    let token = href.split(['?', '#', '&']).find_map(|kv| kv.strip_prefix("token=")).unwrap_or("").to_string();
    (if host.is_empty() { String::new() } else { format!("{scheme}://{host}/ws") }, token)
}

impl RigLink {
    /// A link to the bridge at `url` (not yet connected).
    pub fn new(url: String, token: String) -> RigLink {
        RigLink {
            open: false,
            outbox: Vec::new(),
            url,
            token,
            conn: Conn::Closed(None),
            hello: None,
            state: None,
            rtt_ms: None,
            last_ping_ms: f64::NEG_INFINITY,
            error: None,
            record: true,
            drive: Drive::Idle,
            seq: 0,
        }
    }

    /// The connection is closed (by the page): nothing more is heard from it.
    pub fn close(&mut self) {
        self.open = false;
        self.outbox.clear();
        self.conn = Conn::Closed(None);
        self.drive = Drive::Idle;
    }

    /// A connection to `self.url` is being opened.
    pub fn connecting(&mut self) {
        self.close();
        self.conn = Conn::Connecting;
        self.error = None;
    }

    /// The socket opened.
    pub fn opened(&mut self) {
        self.open = true;
    }

    /// The socket closed (or never opened: `why`, when the address was refused).
    pub fn closed(&mut self, session: &mut Session, why: Option<String>) {
        let why = why.unwrap_or_else(|| {
            if self.conn == Conn::Connecting {
                format!("could not connect to {}", self.url)
            } else {
                "the bridge closed the connection".to_string()
            }
        });
        self.close();
        self.conn = Conn::Closed(Some(why));
        session.playing = false;
    }

    /// The messages written since the last call, for the socket.
    pub fn take_outbox(&mut self) -> Vec<ClientMsg> {
        std::mem::take(&mut self.outbox)
    }

    /// Queue a message for the bridge, if the socket is open.
    pub fn send(&mut self, m: ClientMsg) {
        if self.open {
            self.outbox.push(m);
        }
    }

    fn command(&mut self, c: ServoCommand) {
        self.seq += 1;
        self.send(ClientMsg::Command { seq: self.seq, servo1: c.servo1_deg, servo3: c.servo3_deg });
    }

    /// E-stop: the bridge holds and latches; the page's run stops. Says so when it could not
    /// be sent.
    pub fn estop(&mut self) {
        if self.open {
            self.send(ClientMsg::Estop);
            if self.drive != Drive::Idle {
                self.error = Some("e-stopped: the run ended (arm, then run again)".into());
            }
        } else {
            self.error = Some(ESTOP_NOT_SENT.into());
        }
        self.drive = Drive::Idle;
    }

    /// Release an e-stop.
    pub fn arm(&mut self) {
        self.send(ClientMsg::Arm);
    }

    /// Confirm the first move after the board powered up (the state's `first_move`).
    pub fn first_move(&mut self) {
        self.send(ClientMsg::FirstMove);
    }

    /// The board waits for its first move to be confirmed.
    fn first_move_waits(&self) -> bool {
        self.state.as_ref().is_some_and(|s| s.first_move.is_some())
    }

    /// The camera view's address (`/camera.mjpeg` on the bridge's HTTP side, with the
    /// token), when the bridge serves one.
    pub fn camera_view_url(&self) -> Option<String> {
        self.state.as_ref().filter(|s| s.tracker_status.view && self.conn != Conn::Connecting)?;
        let base = self.url.strip_suffix("/ws").unwrap_or(&self.url);
        let http = base.strip_prefix("wss://").map(|h| format!("https://{h}")).or_else(|| base.strip_prefix("ws://").map(|h| format!("http://{h}")))?;
        Some(format!("{http}/camera.mjpeg?token={}", self.token))
    }

    /// The bridge records sessions.
    pub fn bridge_records(&self) -> bool {
        self.hello.as_ref().is_some_and(|h| h.recording)
    }

    /// Connected as the controller.
    pub fn controls(&self) -> bool {
        self.conn == Conn::Open(Role::Control)
    }

    /// Stop driving, with the reason shown.
    fn abort(&mut self, session: &mut Session, why: String) {
        self.error = Some(why);
        self.drive = Drive::Idle;
        session.playing = false;
        if self.bridge_records() {
            self.send(ClientMsg::Record { on: false });
        }
    }

    /// Stop the run on the rig where it stands (pause, a step, reset, another setup): the
    /// bridge holds the last targets, the run's recording closes.
    pub fn stop(&mut self, session: &mut Session) {
        if matches!(self.drive, Drive::Running(_)) && self.record && self.bridge_records() {
            self.send(ClientMsg::Record { on: false });
        }
        self.drive = Drive::Idle;
        session.playing = false;
    }

    /// Start a run of the session's setup: first to its start.
    pub fn begin(&mut self) -> Result<(), String> {
        if !self.controls() {
            return Err("connect to the bridge first (as the controller)".into());
        }
        if self.state.as_ref().is_some_and(|s| s.safety == Mode::Estop) {
            return Err("the rig is e-stopped: arm it first".into());
        }
        if self.first_move_waits() {
            return Err("the servo board has just powered up: make its first move first (the button in the rig panel)".into());
        }
        self.error = None;
        self.drive = Drive::ToStart(None);
        Ok(())
    }

    /// One state from the bridge, heard at `now` (ms): advance the run.
    fn tick(&mut self, session: &mut Session, models: &Models, now: f64) {
        if now - self.last_ping_ms >= 1000.0 {
            self.last_ping_ms = now;
            self.send(ClientMsg::Ping { t: now });
        }
        let Some(st) = self.state.clone() else { return };
        if st.safety == Mode::Estop && self.drive != Drive::Idle {
            return self.abort(session, "e-stopped: the run ended".into());
        }
        match self.drive.clone() {
            Drive::Idle => {}
            Drive::ToStart(t) => self.bring_to_start(session, models, &st, t, now),
            Drive::Running(Some(w)) => match w.on_state(&st, now) {
                Next::Wait => {}
                // The same command again meanwhile: the rig holds it and the bridge's deadman
                // stays quiet.
                Next::Send(c) => {
                    self.command(c);
                    self.drive = Drive::Running(Some(StepWait { seq: self.seq, ..w }));
                }
                Next::Tip(tip) => {
                    if let Some(r) = session.runs.first_mut() {
                        r.measured(tip);
                    }
                    session.step();
                    self.next_command(session, now);
                }
                Next::Fail(why) => self.abort(session, format!("{why}; the run ended")),
            },
            Drive::Running(None) => self.next_command(session, now),
        }
    }

    /// Phase 1: the start command until the rig rests there, then the run.
    fn bring_to_start(&mut self, session: &mut Session, models: &Models, st: &BridgeState, t: Option<ToStart>, now: f64) {
        let start = ServoCommand::new(session.setup.start_deg[0], session.setup.start_deg[1]);
        let mut t = t.unwrap_or_else(|| ToStart::new(start, now));
        match t.on_state(st, now) {
            Next::Send(c) => {
                self.command(c);
                self.drive = Drive::ToStart(Some(t));
            }
            Next::Wait => self.drive = Drive::ToStart(Some(t)),
            Next::Fail(why) => self.abort(session, format!("{why}; the run ended")),
            Next::Tip(tip) => match Runner::on_rig(&session.setup, models, tip) {
                Ok(r) => {
                    session.runs = vec![r];
                    session.error = None;
                    if let Some(Ok(c)) = Runner::comparison(&session.setup, models) {
                        session.runs.push(c);
                    }
                    if self.record && self.bridge_records() {
                        self.send(ClientMsg::Record { on: true });
                    }
                    self.next_command(session, now);
                }
                Err(e) => self.abort(session, e.to_string()),
            },
        }
    }

    fn next_command(&mut self, session: &mut Session, now: f64) {
        let main = session.runs.first_mut();
        let waiting = main.as_ref().is_some_and(|r| r.status() == Status::Waiting);
        match main.and_then(Runner::prepare) {
            Some(c) => {
                self.command(c);
                self.drive = Drive::Running(Some(StepWait { command: c, seq: self.seq, sent_ms: now }));
            }
            None if waiting => {
                // The held targets again while the visitor chooses.
                if let Some(c) = session.runs.first().map(|r| r.env.observation().command) {
                    self.command(c);
                }
                self.drive = Drive::Running(None);
            }
            None => {
                // Finished: the comparison (on a simulated plant) runs to its end.
                for r in session.runs.iter_mut().skip(1) {
                    r.run_to_end();
                }
                if self.bridge_records() {
                    self.send(ClientMsg::Record { on: false });
                }
                self.drive = Drive::Idle;
                session.playing = false;
            }
        }
    }

    /// One message from the bridge, heard at `now_ms`.
    pub fn heard(&mut self, m: ServerMsg, session: &mut Session, models: &Models, now_ms: f64) {
        match m {
            ServerMsg::Hello(h) => {
                // A message came: the socket is open (whether or not `open` was seen first).
                self.open = true;
                self.hello = Some(h);
                self.send(ClientMsg::Auth { token: self.token.clone(), role: Role::Control });
            }
            ServerMsg::Authed { role, .. } => self.conn = Conn::Open(role),
            ServerMsg::FirstMoved { .. } => self.error = None,
            ServerMsg::State(st) => {
                self.state = Some(st);
                self.tick(session, models, now_ms);
            }
            ServerMsg::Pong { t } => self.rtt_ms = Some(now_ms - t),
            ServerMsg::Error { code, message } => {
                if code == ErrorCode::ControllerTaken {
                    self.send(ClientMsg::Auth { token: self.token.clone(), role: Role::Observe });
                }
                let msg = format!("{code}: {message}");
                use ErrorCode::*;
                if matches!(code, Estopped | BoardDisconnected | NotController | FirstMove | Stopping) && self.drive != Drive::Idle {
                    // A command of the run was refused: the run cannot go on as if it ran.
                    self.abort(session, format!("the bridge refused a command of the run ({msg}); the run ended"));
                } else {
                    self.error = Some(msg);
                }
            }
            ServerMsg::Ack(_)
            | ServerMsg::Estopped { .. }
            | ServerMsg::Armed {}
            | ServerMsg::Collect { .. }
            | ServerMsg::Recording { .. }
            | ServerMsg::Stats(_)
            // The shadow's (`crate::shadow`), taken by the store.
            | ServerMsg::Rows(_) => {}
        }
    }
}

/// The websocket to the bridge: what it hears goes to `on_event`.
pub struct Socket {
    ws: WebSocket,
    _listeners: [EventListener; 3],
}

/// What the socket heard.
pub enum SocketEvent {
    /// It opened.
    Opened,
    /// A message, read into its type (or why it could not be: a bridge of another protocol
    /// version is named rather than guessed at), and when it came, ms.
    Heard(Box<Result<ServerMsg, String>>, f64),
    /// It closed, or could not connect.
    Closed,
}

impl Socket {
    /// Open a websocket to `url`.
    pub fn open(url: &str, on_event: Rc<dyn Fn(SocketEvent)>) -> Result<Socket, String> {
        let ws = WebSocket::new(url).map_err(|e| format!("cannot open {url}: {}", e.as_string().unwrap_or_else(|| "bad address".into())))?;
        let on = on_event.clone();
        let opened = EventListener::new(&ws, "open", move |_| on(SocketEvent::Opened));
        let on = on_event.clone();
        let message = EventListener::new(&ws, "message", move |e| {
            if let Some(text) = e.dyn_ref::<MessageEvent>().and_then(|m| m.data().as_string()) {
                on(SocketEvent::Heard(Box::new(ServerMsg::from_json(&text).map_err(|e| e.to_string())), now_ms()));
            }
        });
        let closed = EventListener::new(&ws, "close", move |_| on_event(SocketEvent::Closed));
        Ok(Socket { ws, _listeners: [opened, message, closed] })
    }

    /// Send `m`, if the socket is open; whether it went out.
    pub fn send(&self, m: &ClientMsg) -> bool {
        self.ws.ready_state() == WebSocket::OPEN && self.ws.send_with_str(&m.to_json()).is_ok()
    }
}

impl Drop for Socket {
    fn drop(&mut self) {
        // The listeners go with it (removed from the socket, so a late event is not heard).
        let _ = self.ws.close();
    }
}
