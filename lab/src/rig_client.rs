//! The plant `rig`: the command line as the bridge's controller client (`bridge/PROTOCOL.md`),
//! over a websocket (tokio-tungstenite). Each [`Plant::step`] sends one command and returns
//! the tip the tracker saw a period later; [`Plant::reset`] drives the rig to a start pose
//! under the bridge's rate limit and lets the tip settle. Both are paced by
//! `catheter_core::rig_loop`, as the page paces a run, so the page and the command line run a
//! controller on the rig the same way.
//!
//! The plant never makes a position up. When the bridge e-stops, stops following (the
//! deadman), loses its board, goes away, or the tracker gives no fresh tip for 2 s, the plant
//! fails: it sends nothing more, [`RigPlant::failure`] says why, and the caller keeps what ran
//! before.

use anyhow::{anyhow, bail, Result};
use catheter_core::env::Plant;
use catheter_core::rig::ServoCommand;
use catheter_core::rig_loop::{BridgeState, Next, StepWait, ToStart};
use catheter_wire::{ClientMsg, Hello, Mode, Role, ServerMsg};
use futures_util::{SinkExt, StreamExt};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Where the bridge is (`--bridge`, `--token`) and whether the CLI may make the board's first
/// move (`--first-move`).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct BridgeArgs {
    /// The bridge's websocket, e.g. ws://127.0.0.1:8080/ws (the plant `rig`).
    #[arg(long, value_name = "URL")]
    pub bridge: Option<String>,
    /// The token the bridge printed at start (its URL's ?token=).
    #[arg(long, value_name = "T", default_value = "")]
    pub token: String,
    /// If the servo board has just powered up, make its first move (which the board cannot
    /// rate-limit: to the last targets the bridge wrote, or its safe pose). Only when the
    /// servos rest there.
    #[arg(long)]
    pub first_move: bool,
    /// If the bridge is e-stopped, release the stop (as the page's Arm does) once whatever
    /// made someone press it has been seen to.
    #[arg(long)]
    pub arm: bool,
}

/// A controller's connection to the bridge.
pub struct BridgeClient {
    rt: tokio::runtime::Runtime,
    ws: Ws,
    seq: u64,
    t0: Instant,
    /// The bridge's `hello`.
    pub hello: Hello,
}

/// One step as the rig saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seen {
    /// The tip the tracker saw after the command, mm.
    pub tip_mm: [f64; 2],
    /// What the board held then (Servo1, Servo2, Servo3), deg: the command, unless the
    /// bridge clamped or rate-limited it.
    pub targets_deg: [f64; 3],
}

/// A state can be this long in coming before the bridge counts as gone.
const SILENCE: Duration = Duration::from_secs(2);

impl BridgeClient {
    /// Connect to `a.bridge` as the controller; make the first move if it waits and
    /// `a.first_move` allows it.
    pub fn connect(a: &BridgeArgs) -> Result<BridgeClient> {
        let url = a.bridge.clone().ok_or_else(|| anyhow!("the plant rig needs --bridge ws://HOST:PORT/ws (and --token)"))?;
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let mut ws = rt
            .block_on(async { tokio::time::timeout(Duration::from_secs(10), tokio_tungstenite::connect_async(url.as_str())).await })
            .map_err(|_| anyhow!("{url}: no answer within 10 s"))?
            .map_err(|e| anyhow!("{url}: cannot connect: {e} (is the bridge running?)"))?
            .0;
        let hello = match read(&rt, &mut ws)? {
            ServerMsg::Hello(h) => h,
            other => bail!("{url}: not a bridge (it said {})", other.to_json()),
        };
        let mut c = BridgeClient { rt, ws, seq: 0, t0: Instant::now(), hello };
        c.send(ClientMsg::Auth { token: a.token.clone(), role: Role::Control })?;
        match c.reply()? {
            ServerMsg::Authed { .. } => {}
            other => bail!("{url}: {}", refusal(&other)),
        }
        let st = c.state()?;
        if st.safety == Mode::Estop {
            if !a.arm {
                bail!("the bridge is e-stopped: once the rig is safe, release it with Arm in the page, or run again with --arm");
            }
            c.send(ClientMsg::Arm)?;
            match c.reply()? {
                ServerMsg::Armed {} => eprintln!("the bridge's e-stop released (--arm)"),
                other => bail!("arm was refused: {}", refusal(&other)),
            }
        }
        let st = c.state()?;
        if let Some(f) = st.first_move {
            if !a.first_move {
                bail!("the servo board has just powered up and cannot rate-limit its first move, to {:?} deg ({}): check that the servos rest there, then run again with --first-move (or confirm it in the page)", f.targets_deg, f.from.as_str());
            }
            c.send(ClientMsg::FirstMove)?;
            match c.reply()? {
                ServerMsg::FirstMoved { targets_deg, .. } => eprintln!("first move made: the servos to {targets_deg:?} deg"),
                other => bail!("the first move was refused: {}", refusal(&other)),
            }
        }
        Ok(c)
    }

    fn now_ms(&self) -> f64 {
        self.t0.elapsed().as_secs_f64() * 1000.0
    }

    fn send(&mut self, m: ClientMsg) -> Result<()> {
        let text = m.to_json();
        self.rt.block_on(self.ws.send(Message::Text(text.into()))).map_err(|e| anyhow!("the bridge went away: {e}"))
    }

    /// The next message (within [`SILENCE`]).
    fn next_message(&mut self) -> Result<ServerMsg> {
        read(&self.rt, &mut self.ws)
    }

    /// The next reply that is not of a stream (a state, recorded rows; an `ack` is skipped too).
    fn reply(&mut self) -> Result<ServerMsg> {
        loop {
            let m = self.next_message()?;
            if !matches!(m, ServerMsg::State(_) | ServerMsg::Rows(_) | ServerMsg::Ack(_) | ServerMsg::Pong { .. }) {
                return Ok(m);
            }
        }
    }

    /// The next state. A refused command is an error (the run cannot go on as if it ran).
    fn state(&mut self) -> Result<BridgeState> {
        loop {
            match self.next_message()? {
                ServerMsg::State(st) => return Ok(st),
                e @ ServerMsg::Error { .. } => bail!("the bridge refused a command: {}", refusal(&e)),
                _ => {}
            }
        }
    }

    fn command(&mut self, c: ServoCommand) -> Result<u64> {
        self.seq += 1;
        self.send(ClientMsg::Command { seq: self.seq, servo1: c.servo1_deg, servo3: c.servo3_deg })?;
        Ok(self.seq)
    }

    /// Drive to `start` under the rate limit, let the tip settle there, and return it.
    pub fn go_to(&mut self, start: ServoCommand) -> Result<[f64; 2]> {
        let mut t = ToStart::new(start, self.now_ms());
        loop {
            let st = self.state()?;
            match t.on_state(&st, self.now_ms()) {
                Next::Send(c) => {
                    self.command(c)?;
                }
                Next::Wait => {}
                Next::Tip(tip) => return Ok(tip),
                Next::Fail(why) => return Err(why.into()),
            }
        }
    }

    /// Data collection on or off (the bridge's `collect`): while on, the bridge's collection
    /// rate limit applies to this client's commands until a hold ends it. Its step limit (deg
    /// per window) comes back.
    pub fn set_collecting(&mut self, on: bool) -> Result<f64> {
        self.send(ClientMsg::Collect { on })?;
        match self.reply()? {
            ServerMsg::Collect { collect_step_deg, .. } => Ok(collect_step_deg),
            other => bail!("the bridge refused data collection: {}", refusal(&other)),
        }
    }

    /// Send `c`, hold it one period, and return the tip the tracker saw after it.
    pub fn step(&mut self, c: ServoCommand) -> Result<[f64; 2]> {
        self.step_seen(c).map(|s| s.tip_mm)
    }

    /// [`BridgeClient::step`], with what the board held when the tip was seen.
    pub fn step_seen(&mut self, c: ServoCommand) -> Result<Seen> {
        let seq = self.command(c)?;
        let mut w = StepWait { command: c, seq, sent_ms: self.now_ms() };
        loop {
            let st = self.state()?;
            match w.on_state(&st, self.now_ms()) {
                // The same command again: the rig holds it and the deadman stays quiet; the
                // tip must follow the copy the bridge applied last.
                Next::Send(c) => w.seq = self.command(c)?,
                Next::Wait => {}
                Next::Tip(tip_mm) => {
                    let targets_deg = st.targets_deg.ok_or_else(|| anyhow!("the bridge gave a tip with no targets on the board"))?;
                    return Ok(Seen { tip_mm, targets_deg });
                }
                Next::Fail(why) => return Err(why.into()),
            }
        }
    }

    /// Close the connection (the bridge's deadman then holds the rig and parks it).
    pub fn close(mut self) {
        let _ = self.rt.block_on(self.ws.close(None));
    }
}

/// The next message on `ws` (within [`SILENCE`]).
fn read(rt: &tokio::runtime::Runtime, ws: &mut Ws) -> Result<ServerMsg> {
    loop {
        let m = rt.block_on(async { tokio::time::timeout(SILENCE, ws.next()).await });
        match m {
            Err(_) => bail!("the bridge went silent (nothing for {:.0} s)", SILENCE.as_secs_f64()),
            Ok(None) | Ok(Some(Ok(Message::Close(_)))) => bail!("the bridge closed the connection"),
            Ok(Some(Err(e))) => bail!("the bridge went away: {e}"),
            Ok(Some(Ok(Message::Text(t)))) => return ServerMsg::from_json(t.as_str()).map_err(|e| anyhow!(e)),
            Ok(Some(Ok(_))) => {}
        }
    }
}

/// A refusal as people read it: the error's message and code, or the message that came instead.
fn refusal(m: &ServerMsg) -> String {
    match m {
        ServerMsg::Error { code, message } => format!("{message} ({code})"),
        other => format!("the bridge answered {}", other.to_json()),
    }
}

/// A [`BridgeClient`] as the environment's plant (see the module doc).
pub struct RigPlant {
    client: Option<BridgeClient>,
    failure: Option<String>,
    last_mm: [f64; 2],
    /// Steps taken on the rig.
    pub steps: u64,
}

impl RigPlant {
    /// A plant on the bridge `a` names.
    pub fn connect(a: &BridgeArgs) -> Result<RigPlant> {
        Ok(RigPlant { client: Some(BridgeClient::connect(a)?), failure: None, last_mm: [0.0; 2], steps: 0 })
    }

    /// Why the plant stopped, if it did.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    fn run(&mut self, f: impl FnOnce(&mut BridgeClient) -> Result<[f64; 2]>) -> [f64; 2] {
        let Some(c) = self.client.as_mut() else { return self.last_mm };
        match f(c) {
            Ok(tip) => self.last_mm = tip,
            Err(e) => {
                self.failure = Some(e.to_string());
                if let Some(c) = self.client.take() {
                    c.close();
                }
            }
        }
        self.last_mm
    }

    /// Close the connection.
    pub fn close(mut self) {
        if let Some(c) = self.client.take() {
            c.close();
        }
    }
}

impl Plant for RigPlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.run(|c| c.go_to(cmd))
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.steps += 1;
        self.run(|c| c.step(cmd))
    }
    fn name(&self) -> &'static str {
        "rig"
    }
    fn reseed(&mut self, _seed: u64) {}
}
