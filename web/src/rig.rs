//! The page's side of the bridge (`bridge/PROTOCOL.md`): a websocket to the bridge that served
//! the page (or one typed in), and the loop that drives a run on the live rig.
//!
//! A run on the rig goes in two phases, both paced by the bridge's 10 Hz state stream:
//! 1. **to the start**: the setup's start command is sent until the board's targets are there,
//!    the servos report it and the tracker has seen the tip settle for [`SETTLE_MS`];
//! 2. **running**: the [`Runner`] (built with [`Runner::on_rig`] on the tracker's tip) chooses
//!    its action ahead ([`Runner::prepare`]); the command goes out; the first state at least
//!    [`PERIOD_MS`] later gives the tip ([`Runner::measured`]) and the step is taken, so a
//!    step is one period as on the paper's rig. The actions are computed in the page.
//!
//! A stale or missing tracker pauses the loop (the bridge's deadman then holds the rig);
//! nothing is made up.

use std::cell::RefCell;
use std::rc::Rc;

use catheter_core::rig::ServoCommand;
use catheter_core::runner::{Models, Runner, Status};
use serde_json::{json, Value};
use wasm_bindgen::closure::Closure;
use wasm_bindgen::JsCast;
use web_sys::{MessageEvent, WebSocket};

use crate::run_loop::now_ms;
use crate::session::Session;

/// The rig's control period, ms.
pub const PERIOD_MS: f64 = 95.0;
/// How long the tip must rest at the start before a run begins, ms.
pub const SETTLE_MS: f64 = 1000.0;
/// The servos are at the start when they report it within this, deg.
pub const AT_START_DEG: f64 = 1.0;

/// Where the connection stands.
#[derive(Clone, Debug, PartialEq)]
pub enum Conn {
    /// Not connected (why, if it failed or closed).
    Closed(Option<String>),
    /// Opening.
    Connecting,
    /// Open and authenticated in a role.
    Open(String),
}

/// The rig run's phase.
#[derive(Clone, Debug, PartialEq)]
pub enum Drive {
    /// Not driving.
    Idle,
    /// Bringing the rig to the setup's start; since when it has rested there, ms.
    ToStart(Option<f64>),
    /// A command went out at this time (ms), waiting for the tip a period later; `None`: a
    /// manual run waiting for the visitor's next action (the rig holds).
    Running(Option<f64>),
}

/// The connection and what it last heard.
pub struct RigLink {
    ws: Option<WebSocket>,
    /// The websocket's address.
    pub url: String,
    /// The token.
    pub token: String,
    /// Connection state.
    pub conn: Conn,
    /// The bridge's `hello`.
    pub hello: Option<Value>,
    /// The latest `state`.
    pub state: Option<Value>,
    /// The round trip of the latest ping, ms.
    pub rtt_ms: Option<f64>,
    last_ping_ms: f64,
    /// The latest error the bridge sent.
    pub error: Option<String>,
    /// Record each run as a trial (when the bridge records).
    pub record: bool,
    /// The run's phase.
    pub drive: Drive,
    seq: u64,
    _handlers: Vec<Closure<dyn FnMut(MessageEvent)>>,
    _others: Vec<Closure<dyn FnMut(web_sys::Event)>>,
}

/// The bridge that served this page: `ws://HOST/ws`, and the `token` of the page's URL.
pub fn default_address() -> (String, String) {
    let loc = web_sys::window().map(|w| w.location());
    let host = loc.as_ref().and_then(|l| l.host().ok()).unwrap_or_default();
    let scheme = if loc.as_ref().and_then(|l| l.protocol().ok()).as_deref() == Some("https:") {
        "wss"
    } else {
        "ws"
    };
    let href = loc.and_then(|l| l.href().ok()).unwrap_or_default();
    let token = href
        .split(['?', '#', '&'])
        .find_map(|kv| kv.strip_prefix("token="))
        .map(|t| t.split('&').next().unwrap_or("").to_string())
        .unwrap_or_default();
    (
        if host.is_empty() {
            String::new()
        } else {
            format!("{scheme}://{host}/ws")
        },
        token,
    )
}

impl Default for RigLink {
    fn default() -> Self {
        let (url, token) = default_address();
        RigLink {
            ws: None,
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
            _handlers: Vec::new(),
            _others: Vec::new(),
        }
    }
}

impl RigLink {
    /// Send a message, if open.
    pub fn send(&self, v: Value) {
        if let Some(ws) = &self.ws {
            if ws.ready_state() == WebSocket::OPEN {
                let _ = ws.send_with_str(&v.to_string());
            }
        }
    }

    fn command(&mut self, c: ServoCommand) {
        self.seq += 1;
        self.send(json!({"op": "command", "seq": self.seq, "servo1": c.servo1_deg, "servo3": c.servo3_deg}));
    }

    /// E-stop: the bridge holds and latches; the page's run stops.
    pub fn estop(&mut self) {
        self.send(json!({"op": "estop"}));
        self.drive = Drive::Idle;
    }

    /// Release an e-stop.
    pub fn arm(&self) {
        self.send(json!({"op": "arm"}));
    }

    /// The bridge records sessions.
    pub fn bridge_records(&self) -> bool {
        self.hello.as_ref().is_some_and(|h| h["recording"] == true)
    }

    /// Connected as the controller.
    pub fn controls(&self) -> bool {
        self.conn == Conn::Open("control".into())
    }

    /// The tip of the latest state, if the tracker is fresh.
    fn fresh_tip(&self) -> Option<[f64; 2]> {
        let s = self.state.as_ref()?;
        (s["tracker"] == "ok")
            .then(|| Some([s["tip"]["x_mm"].as_f64()?, s["tip"]["y_mm"].as_f64()?]))
            .flatten()
    }

    /// Start a run of the session's setup: first to its start.
    pub fn begin(&mut self) -> Result<(), String> {
        if !self.controls() {
            return Err("connect to the bridge first (as the controller)".into());
        }
        if self.state.as_ref().is_some_and(|s| s["safety"] == "estop") {
            return Err("the rig is e-stopped: arm it first".into());
        }
        self.drive = Drive::ToStart(None);
        Ok(())
    }

    /// One state from the bridge: advance the run.
    fn tick(&mut self, session: &mut Session, models: &Models) {
        let now = now_ms();
        if now - self.last_ping_ms >= 1000.0 {
            self.last_ping_ms = now;
            self.send(json!({"op": "ping", "t": now}));
        }
        let Some(st) = self.state.clone() else { return };
        if st["safety"] == "estop" {
            self.drive = Drive::Idle;
            session.playing = false;
        }
        match self.drive.clone() {
            Drive::Idle => {}
            Drive::ToStart(since) => {
                let start =
                    ServoCommand::new(session.setup.start_deg[0], session.setup.start_deg[1])
                        .clamped();
                self.command(start);
                let near = |v: &Value, tol: f64| {
                    v[0].as_f64()
                        .is_some_and(|a| (a - start.servo1_deg).abs() <= tol)
                        && v[2]
                            .as_f64()
                            .is_some_and(|a| (a - start.servo3_deg).abs() <= tol)
                };
                let there = near(&st["targets_deg"], 1e-6) && near(&st["actual_deg"], AT_START_DEG);
                match (there, self.fresh_tip(), since) {
                    (true, Some(_), None) => self.drive = Drive::ToStart(Some(now)),
                    (true, Some(tip), Some(t)) if now - t >= SETTLE_MS => {
                        match Runner::on_rig(&session.setup, models, tip) {
                            Ok(r) => {
                                session.runs = vec![r];
                                session.error = None;
                                if let Some(Ok(c)) = Runner::comparison(&session.setup, models) {
                                    session.runs.push(c);
                                }
                                if self.record && self.bridge_records() {
                                    self.send(json!({"op": "record", "on": true}));
                                }
                                self.next_command(session, now);
                            }
                            Err(e) => {
                                session.error = Some(e);
                                self.drive = Drive::Idle;
                            }
                        }
                    }
                    (true, Some(_), Some(_)) => {}
                    _ => self.drive = Drive::ToStart(None),
                }
            }
            Drive::Running(Some(sent)) => {
                let Some(tip) = self.fresh_tip() else { return };
                if now - sent < PERIOD_MS {
                    return;
                }
                if let Some(r) = session.runs.first_mut() {
                    r.measured(tip);
                }
                session.step();
                self.next_command(session, now);
            }
            Drive::Running(None) => self.next_command(session, now),
        }
    }

    fn next_command(&mut self, session: &mut Session, now: f64) {
        let main = session.runs.first_mut();
        let waiting = main.as_ref().is_some_and(|r| r.status() == Status::Waiting);
        match main.and_then(Runner::prepare) {
            Some(c) => {
                self.command(c);
                self.drive = Drive::Running(Some(now));
            }
            None if waiting => {
                // The same targets again: the rig holds, and the bridge's deadman stays quiet
                // while the visitor chooses.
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
                    self.send(json!({"op": "record", "on": false}));
                }
                self.drive = Drive::Idle;
                session.playing = false;
            }
        }
    }
}

/// Open the websocket `link.url`, authenticate as the controller (or observer if another
/// client controls), and drive `session` on each state; `redraw` after each message.
pub fn connect(
    link: &Rc<RefCell<RigLink>>,
    session: Rc<RefCell<Session>>,
    models: Rc<Models>,
    redraw: Rc<dyn Fn()>,
) {
    let url = link.borrow().url.clone();
    let ws = match WebSocket::new(&url) {
        Ok(ws) => ws,
        Err(e) => {
            link.borrow_mut().conn = Conn::Closed(Some(format!(
                "cannot open {url}: {}",
                e.as_string().unwrap_or_else(|| "bad address".into())
            )));
            redraw();
            return;
        }
    };
    let on_message = {
        let (link, redraw) = (link.clone(), redraw.clone());
        Closure::<dyn FnMut(MessageEvent)>::new(move |e: MessageEvent| {
            let Some(text) = e.data().as_string() else {
                return;
            };
            let Ok(v) = serde_json::from_str::<Value>(&text) else {
                return;
            };
            {
                let mut l = link.borrow_mut();
                match v["op"].as_str().unwrap_or("") {
                    "hello" => {
                        l.hello = Some(v.clone());
                        let token = l.token.clone();
                        l.send(json!({"op": "auth", "token": token, "role": "control"}));
                    }
                    "authed" => l.conn = Conn::Open(v["role"].as_str().unwrap_or("").to_string()),
                    "state" => {
                        l.state = Some(v);
                        l.tick(&mut session.borrow_mut(), &models);
                    }
                    "pong" => l.rtt_ms = v["t"].as_f64().map(|t| now_ms() - t),
                    "error" => {
                        let code = v["code"].as_str().unwrap_or("");
                        if code == "controller_taken" {
                            let token = l.token.clone();
                            l.send(json!({"op": "auth", "token": token, "role": "observe"}));
                        }
                        l.error = Some(format!("{code}: {}", v["message"].as_str().unwrap_or("")));
                    }
                    _ => {}
                }
            }
            redraw();
        })
    };
    let on_close = {
        let (link, redraw) = (link.clone(), redraw.clone());
        Closure::<dyn FnMut(web_sys::Event)>::new(move |_e: web_sys::Event| {
            {
                let mut l = link.borrow_mut();
                let why = if l.conn == Conn::Connecting {
                    format!("could not connect to {}", l.url)
                } else {
                    "the bridge closed the connection".to_string()
                };
                l.conn = Conn::Closed(Some(why));
                l.drive = Drive::Idle;
                l.ws = None;
            }
            redraw();
        })
    };
    ws.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
    ws.set_onclose(Some(on_close.as_ref().unchecked_ref()));
    let mut l = link.borrow_mut();
    if let Some(old) = l.ws.take() {
        let _ = old.close();
    }
    l.ws = Some(ws);
    l.conn = Conn::Connecting;
    l.error = None;
    l._handlers = vec![on_message];
    l._others = vec![on_close];
}
