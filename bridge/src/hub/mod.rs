//! The hub: everything the bridge decides, as one state machine handed its inputs with their
//! times (seconds on the bridge's clock) and returning what to do. It reads no clock, spawns
//! nothing and owns no socket, port or file: the shell (`crate::server`) feeds it and carries
//! out its [`Out`], and the tests feed it on a simulated clock (`crate::sim`).
//!
//! - [`Hub::on_client`]: a websocket message (authentication and roles, commands, the e-stop,
//!   the first move, arm, data collection, recording, ping and stats);
//! - [`Hub::on_board`]: what the port did (opened, bytes read, lost, a write flushed), read by
//!   [`link::Link`] (polls, answers, resets, the serial link's delay);
//! - [`Hub::on_sample`]: what the tracker sent ([`crate::tracker::Latest`]: when it was seen);
//! - [`Hub::tick`]: the clock, every 10 ms or so: the deadman, the rate limit's next step,
//!   polls, the 10 Hz state frame and the recorder's held periods, the auth deadline, stopping;
//! - [`Hub::on_signal`]: stop: the safe pose under the rate limit, then the recording closed.
//!
//! The safety rules are [`crate::safety`]'s, the rows [`crate::recorder::Rows`]'s.

pub mod link;

use crate::board::{latency_summary, Latencies};
use crate::recorder::{trial_name, Dropped, Rows};
use crate::safety::{Limits, Mode, Refusal, Safety};
use crate::tracker::Latest;
use catheter_twin::log::Sample;
use catheter_wire::{self as wire, ClientMsg, ErrorCode, FirstMoveFrom, ProtoError, Role, ServerMsg, TipSample};
use link::{BoardOp, Link, LinkConfig};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// A client's number, given at [`Hub::on_connect`].
pub type ClientId = u64;

/// A client that has not authenticated within this is closed, s.
pub const AUTH_DEADLINE_S: f64 = 10.0;
/// Stopping gives up when the board has been disconnected this long, s.
const STOP_DISCONNECTED_S: f64 = 2.0;
/// Stopping waits at most this for a tip seen after the servos got there, s.
const STOP_TIP_WAIT_S: f64 = 0.3;

/// What the hub is started with.
#[derive(Clone, Debug)]
pub struct HubConfig {
    /// The safety limits.
    pub limits: Limits,
    /// The board's link.
    pub link: LinkConfig,
    /// The token clients must present.
    pub token: String,
    /// Record each session's trials in this folder.
    pub record_dir: Option<PathBuf>,
    /// The session's name (the trial files are `<session>-<n>.csv`).
    pub session: String,
    /// The first free trial number in `record_dir`.
    pub first_trial: u32,
    /// Make the first move without asking.
    pub first_move_auto: bool,
    /// The last targets written by an earlier run (the state file), deg.
    pub last_sent_deg: Option<[f64; 3]>,
    /// The `hello` each client gets first.
    pub hello: wire::Hello,
    /// Stopping gives up after this, s.
    pub stop_timeout_s: f64,
}

/// A message for one client.
// Most replies are states, the large variant: boxing them would only add an allocation each.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// A message.
    Msg(ServerMsg),
    /// A refusal.
    Error(ProtoError),
}

impl Reply {
    /// As the websocket carries it.
    pub fn to_json(&self) -> String {
        match self {
            Reply::Msg(m) => m.to_json(),
            Reply::Error(e) => e.to_json(),
        }
    }
}

fn error(code: ErrorCode, message: impl Into<String>) -> Reply {
    Reply::Error(ProtoError::new(code, message))
}

/// What the port did.
#[derive(Clone, Debug, PartialEq)]
pub enum BoardEvent {
    /// [`BoardOp::Open`] succeeded.
    Opened,
    /// It failed, and why.
    OpenFailed(String),
    /// Bytes read.
    Bytes(Vec<u8>),
    /// A read or write failed (the port is gone), and why.
    Lost(String),
    /// A [`BoardOp::Write`] was flushed; its `received_s`.
    Flushed(Option<f64>),
}

/// What the tracker (or the bridge's own camera loop) sent.
#[derive(Clone, Debug)]
pub enum TrackerEvent {
    /// A sample.
    Sample(TipSample),
    /// A datagram line that was not a sample.
    Rejected,
    /// The bridge's own loop's figures.
    Live(catheter_tracker::live::Status),
    /// The camera's first view is there to serve (the shell sees it in the view's slot).
    View,
}

/// What the shell must do with the recordings, each trial file by its number.
#[derive(Clone, Debug, PartialEq)]
pub enum RecordOp {
    /// Start trial `n`'s file.
    Open(u32, PathBuf),
    /// Write this row to trial `n`'s file.
    Row(u32, Sample),
    /// Close trial `n`'s file.
    Close(u32),
}

/// A trial being recorded, or closing.
#[derive(Clone, Debug)]
struct Trial {
    n: u32,
    rows: Rows,
    /// Closing: its file closes by then, s.
    closing_until_s: Option<f64>,
}

/// A trial's file closes at most this long after its recording ended, s: the answers that
/// confirm its last rows come within a poll period.
pub const CLOSE_WAIT_S: f64 = 0.5;

/// What to do, from one input.
#[derive(Clone, Debug, Default)]
pub struct Out {
    /// With the port, in order.
    pub board: Vec<BoardOp>,
    /// To clients, in order.
    pub send: Vec<(ClientId, Reply)>,
    /// Close these clients' connections (after sending what `send` holds for them).
    pub close: Vec<ClientId>,
    /// With the recording, in order.
    pub record: Vec<RecordOp>,
    /// Stopping is over: what happened, for the user.
    pub stopped: Option<String>,
}

#[derive(Clone, Debug)]
struct Client {
    role: Option<Role>,
    since_s: f64,
}

#[derive(Clone, Debug)]
enum Stopping {
    /// On the way to the safe pose.
    Moving {
        since_s: f64,
        connected_s: f64,
    },
    /// There (or not): waiting for a tip seen after `end_s`.
    Ending {
        end_s: f64,
        outcome: String,
    },
    /// Waiting for the recording's file to close.
    Closing {
        outcome: String,
    },
    Done,
}

/// The hub (see the module doc).
pub struct Hub {
    cfg: HubConfig,
    /// The safety state.
    pub safety: Safety,
    /// The board's link.
    pub link: Link,
    /// The tracker's latest sample.
    pub tracker: Latest,
    clients: BTreeMap<ClientId, Client>,
    controller: Option<ClientId>,
    next_client: ClientId,
    last_seq: Option<u64>,
    last_write_s: Option<f64>,
    recording_wanted: bool,
    /// The trial being recorded (last), and those closing.
    trials: Vec<Trial>,
    record_path: Option<PathBuf>,
    next_trial: u32,
    record_error: Option<String>,
    /// Rows decided and periods dropped, over all recordings.
    pub rows_total: u64,
    dropped_before: Dropped,
    board_lost: bool,
    board_gen: u64,
    first_move_from: FirstMoveFrom,
    next_state_s: f64,
    state_seq: u64,
    commands: u64,
    latencies: Latencies,
    view: bool,
    stopping: Option<Stopping>,
    last_now_s: f64,
}

impl Hub {
    /// A hub at time 0 on the bridge's clock: the port is to be opened at the first tick.
    pub fn new(cfg: HubConfig) -> Hub {
        Hub {
            safety: Safety::new(cfg.limits.clone()),
            link: Link::new(cfg.link.clone(), cfg.last_sent_deg),
            tracker: Latest::default(),
            clients: BTreeMap::new(),
            controller: None,
            next_client: 0,
            last_seq: None,
            last_write_s: None,
            recording_wanted: cfg.record_dir.is_some(),
            trials: Vec::new(),
            record_path: None,
            next_trial: cfg.first_trial,
            record_error: None,
            rows_total: 0,
            dropped_before: Dropped::default(),
            board_lost: true,
            board_gen: 0,
            first_move_from: FirstMoveFrom::SafePose,
            next_state_s: 0.0,
            state_seq: 0,
            commands: 0,
            latencies: Latencies::default(),
            view: false,
            stopping: None,
            last_now_s: 0.0,
            cfg,
        }
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.cfg.limits
    }

    /// Times never run backwards inside the hub (inputs from several threads may be stamped
    /// out of order by a few microseconds).
    fn clock(&mut self, now_s: f64) -> f64 {
        self.last_now_s = self.last_now_s.max(now_s);
        self.last_now_s
    }

    /// The periods the recorder left out, over all recordings, by why.
    pub fn dropped(&self) -> Dropped {
        let mut d = self.dropped_before;
        for t in &self.trials {
            d.add(t.rows.dropped());
        }
        d
    }

    /// The board may be written to: the safety logic has started from what it reported.
    fn board_ok(&self) -> bool {
        self.link.status.connected && self.board_gen == self.link.status.generation && !self.board_lost
    }

    /// Write targets (Servo1, Servo3) to the board; the recorder's open period holds them from
    /// when they reach it.
    fn write(&mut self, now_s: f64, t: [f64; 2], received_s: Option<f64>, out: &mut Out) {
        let targets = self.cfg.limits.board_targets(t);
        if self.link.write(now_s, targets, self.safety.deg_per_s(), received_s, &mut out.board) {
            let reached = now_s + self.link.delay_s();
            if let Some(r) = self.rows() {
                r.wrote(now_s, reached, targets);
            }
            self.last_write_s = Some(now_s);
        }
    }

    /// The rows of the trial being recorded.
    fn rows(&mut self) -> Option<&mut Rows> {
        self.trials.last_mut().filter(|t| t.closing_until_s.is_none()).map(|t| &mut t.rows)
    }

    /// Every trial's rows, the closing ones too.
    fn all_rows(&mut self) -> impl Iterator<Item = &mut Rows> {
        self.trials.iter_mut().map(|t| &mut t.rows)
    }

    /// Move the rows decided into `out`; close the closing trials that are complete (or have
    /// waited long enough) at `now_s`.
    fn drain_rows(&mut self, now_s: f64, out: &mut Out) {
        let mut k = 0;
        while k < self.trials.len() {
            let t = &mut self.trials[k];
            let done = t.closing_until_s.is_some_and(|u| t.rows.done() || now_s >= u);
            if done {
                t.rows.finish(now_s);
            }
            let rows = t.rows.take();
            if !rows.is_empty() {
                // The clients see the rows as the file holds them.
                let first = t.rows.rows() - rows.len() as u64;
                let msg =
                    ServerMsg::Rows(wire::RecordedRows { file: trial_name(&self.cfg.session, t.n), first, lines: rows.iter().map(|s| s.csv_row()).collect() });
                for (&id, c) in &self.clients {
                    if c.role.is_some() {
                        out.send.push((id, Reply::Msg(msg.clone())));
                    }
                }
            }
            for s in rows {
                self.rows_total += 1;
                out.record.push(RecordOp::Row(t.n, s));
            }
            if done {
                out.record.push(RecordOp::Close(t.n));
                self.dropped_before.add(t.rows.dropped());
                self.trials.remove(k);
            } else {
                k += 1;
            }
        }
    }

    fn start_recording(&mut self, out: &mut Out) {
        let Some(dir) = &self.cfg.record_dir else { return };
        let n = self.next_trial;
        let path = dir.join(trial_name(&self.cfg.session, n));
        self.next_trial += 1;
        self.trials.push(Trial { n, rows: Rows::default(), closing_until_s: None });
        self.record_path = Some(path.clone());
        self.record_error = None;
        out.record.push(RecordOp::Open(n, path));
    }

    /// End the recording at `now_s`: its file closes once the answers that confirm its last
    /// rows are in (at most [`CLOSE_WAIT_S`] later).
    fn stop_recording(&mut self, now_s: f64, out: &mut Out) {
        if let Some(t) = self.trials.last_mut().filter(|t| t.closing_until_s.is_none()) {
            t.rows.end_all(now_s);
            t.closing_until_s = Some(now_s + CLOSE_WAIT_S);
        }
        self.record_path = None;
        self.drain_rows(now_s, out);
    }

    /// The shell could not write trial `n`: it is closed, and the state says why.
    pub fn on_record_error(&mut self, n: u32, why: String) {
        self.record_error = Some(why);
        if self.trials.iter().any(|t| t.n == n && t.closing_until_s.is_none()) {
            self.record_path = None;
        }
        self.trials.retain(|t| t.n != n);
    }

    /// A client connected at `now_s`: its number, and the `hello` to send it.
    pub fn on_connect(&mut self, now_s: f64) -> (ClientId, Out) {
        let now_s = self.clock(now_s);
        self.next_client += 1;
        let id = self.next_client;
        self.clients.insert(id, Client { role: None, since_s: now_s });
        let mut out = Out::default();
        out.send.push((id, Reply::Msg(ServerMsg::Hello(self.cfg.hello.clone()))));
        (id, out)
    }

    /// Client `id` went away: a controller leaving trips the deadman and ends its recording.
    pub fn on_disconnect(&mut self, now_s: f64, id: ClientId) -> Out {
        let now_s = self.clock(now_s);
        let mut out = Out::default();
        self.clients.remove(&id);
        if self.controller == Some(id) {
            self.controller = None;
            self.stop_recording(now_s, &mut out);
            self.safety.set_controller(false, now_s);
        }
        out
    }

    /// A binary message from client `id`.
    pub fn on_binary(&mut self, _now_s: f64, id: ClientId) -> Out {
        let mut out = Out::default();
        out.send.push((id, error(ErrorCode::BadJson, "binary messages are not part of the protocol; send JSON text")));
        out
    }

    /// A text message from client `id` at `now_s`.
    pub fn on_client(&mut self, now_s: f64, id: ClientId, text: &str) -> Out {
        let now_s = self.clock(now_s);
        let mut out = Out::default();
        let reply = match wire::parse(text) {
            Ok(m) => self.handle(now_s, id, m, &mut out),
            Err(e) => Reply::Error(e),
        };
        out.send.push((id, reply));
        self.drain_rows(now_s, &mut out);
        out
    }

    fn handle(&mut self, now_s: f64, id: ClientId, msg: ClientMsg, out: &mut Out) -> Reply {
        let Some(client) = self.clients.get(&id) else { return error(ErrorCode::NotAuthed, "no such client") };
        let role = client.role;
        let controls = self.controller == Some(id);
        match (msg, role) {
            (ClientMsg::Auth { token, role: want }, None) => self.auth(now_s, id, &token, want, out),
            (ClientMsg::Auth { .. }, Some(_)) => error(ErrorCode::BadField, "already authenticated"),
            (_, None) => error(ErrorCode::NotAuthed, "the first message must be {\"op\":\"auth\",\"token\":...,\"role\":...}"),
            (ClientMsg::Ping { t }, _) => Reply::Msg(ServerMsg::Pong { t }),
            (ClientMsg::Stats, _) => self.stats(),
            (ClientMsg::Estop, _) => {
                self.safety.estop(now_s);
                Reply::Msg(ServerMsg::Estopped { by: id })
            }
            (_, Some(_)) if !controls => error(ErrorCode::NotController, "only the controlling client may do that"),
            (ClientMsg::Command { seq, servo1, servo3 }, _) => self.command(now_s, seq, [servo1, servo3], out),
            (ClientMsg::FirstMove, _) => {
                if !self.board_ok() {
                    return error(ErrorCode::BoardDisconnected, "the servo board is not connected; nothing was written");
                }
                match self.safety.confirm_first_move(now_s) {
                    Ok(w) => {
                        if let Some(w) = w {
                            self.write(now_s, w, None, out);
                        }
                        let b = self.safety.written().map(|w| self.cfg.limits.board_targets(w));
                        Reply::Msg(ServerMsg::FirstMoved { targets_deg: b, moved: w.is_some() })
                    }
                    Err(r) => refused(r, &self.cfg.limits),
                }
            }
            (ClientMsg::Arm, _) => match self.safety.arm(now_s) {
                Ok(()) => Reply::Msg(ServerMsg::Armed {}),
                Err(r) => refused(r, &self.cfg.limits),
            },
            (ClientMsg::Collect { on }, _) => match self.safety.set_collecting(on) {
                Ok(step) => Reply::Msg(ServerMsg::Collect { on, collect_step_deg: step, window_s: self.cfg.limits.window_s }),
                Err(r) => refused(r, &self.cfg.limits),
            },
            (ClientMsg::Record { on }, _) => {
                if self.cfg.record_dir.is_none() {
                    return error(ErrorCode::NoRecording, "the bridge was started without --record DIR");
                }
                self.recording_wanted = on;
                self.stop_recording(now_s, out);
                if on {
                    self.start_recording(out);
                }
                let file = self.record_path.as_ref().map(|p| p.display().to_string());
                Reply::Msg(ServerMsg::Recording { on, file, error: self.record_error.clone() })
            }
        }
    }

    fn auth(&mut self, now_s: f64, id: ClientId, token: &str, want: Role, out: &mut Out) -> Reply {
        if !same_token(token, &self.cfg.token) {
            return error(ErrorCode::BadToken, "wrong token: use the one the bridge printed at start (or gave with --token)");
        }
        if want == Role::Control {
            if self.controller.is_some() {
                return error(ErrorCode::ControllerTaken, "another client controls the rig; connect as an observer, or ask it to leave");
            }
            self.controller = Some(id);
            self.safety.set_controller(true, now_s);
            if self.recording_wanted {
                self.start_recording(out);
            }
        }
        if let Some(c) = self.clients.get_mut(&id) {
            c.role = Some(want);
        }
        Reply::Msg(ServerMsg::Authed { role: want, client: id })
    }

    fn stats(&self) -> Reply {
        let (samples, written_at_once) = self.latencies.snapshot();
        let (kept, p50, p99, max) = latency_summary(samples);
        Reply::Msg(ServerMsg::Stats(wire::Stats {
            commands: self.commands,
            commands_written_at_once: written_at_once,
            writes: self.link.status.writes,
            latency_samples: kept,
            latency_p50_us: p50,
            latency_p99_us: p99,
            latency_max_us: max,
            board_reopened: self.link.status.reopened,
        }))
    }

    fn command(&mut self, now_s: f64, seq: u64, t: [f64; 2], out: &mut Out) -> Reply {
        if !self.board_ok() {
            return error(ErrorCode::BoardDisconnected, "the servo board is not connected; the command was not applied");
        }
        match self.safety.command(t, now_s) {
            Ok((a, write)) => {
                self.last_seq = Some(seq);
                self.commands += 1;
                // The period of the last command ends here; this one's starts with what the
                // board holds, and with what the rate limit writes to it later in the period.
                let b = self.cfg.limits.board_targets(a.now_deg);
                if let Some(r) = self.rows() {
                    r.command(now_s, b);
                }
                if let Some(w) = write {
                    self.write(now_s, w, Some(now_s), out);
                }
                Reply::Msg(ServerMsg::Ack(wire::Ack {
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
            Err(r) => refused(r, &self.cfg.limits),
        }
    }

    /// What the port did at `now_s`.
    pub fn on_board(&mut self, now_s: f64, event: BoardEvent) -> Out {
        let now_s = self.clock(now_s);
        let mut out = Out::default();
        let doubts = self.link.doubts;
        match event {
            BoardEvent::Opened => self.link.opened(now_s, &mut out.board),
            BoardEvent::OpenFailed(why) => self.link.open_failed(now_s, why),
            BoardEvent::Bytes(b) => self.link.bytes(now_s, &b),
            BoardEvent::Lost(why) => self.link.lost(now_s, why, &mut out.board),
            BoardEvent::Flushed(received) => {
                if let Some(r) = received {
                    self.latencies.push(std::time::Duration::from_secs_f64((now_s - r).max(0.0)));
                }
            }
        }
        self.doubt(doubts);
        // A board found reset, or back, is taken from what it reports at once: no command
        // may reach a board the safety logic has not started from.
        self.sync_board(now_s, &mut out);
        if self.board_ok() {
            let confirmed = self.link.confirmed_s;
            self.all_rows().for_each(|r| r.confirmed(now_s, confirmed));
        }
        self.drain_rows(now_s, &mut out);
        out
    }

    /// What the tracker sent at `now_s`.
    pub fn on_sample(&mut self, now_s: f64, event: TrackerEvent) -> Out {
        let now_s = self.clock(now_s);
        match event {
            TrackerEvent::Sample(s) => {
                if self.tracker.take(s, now_s) {
                    if let Some(tip) = self.tracker.tip() {
                        self.all_rows().for_each(|r| r.sample(now_s, tip));
                    }
                }
            }
            TrackerEvent::Rejected => self.tracker.rejected += 1,
            TrackerEvent::Live(status) => self.tracker.live = Some(status),
            TrackerEvent::View => self.view = true,
        }
        let mut out = Out::default();
        self.drain_rows(now_s, &mut out);
        out
    }

    /// The link missed an answer, or read one out of step, since it counted `before`: the rows
    /// no answer has confirmed are left out (a reset may have gone unseen).
    fn doubt(&mut self, before: u64) {
        if self.link.doubts != before {
            self.all_rows().for_each(Rows::board_gone);
        }
    }

    /// Follow the board's link: a lost board freezes the safety logic; a new generation (back,
    /// or reset) starts it again from what the board reports.
    fn sync_board(&mut self, now_s: f64, out: &mut Out) {
        let s = &self.link.status;
        if !s.connected {
            // Nothing reaches the servos: decide nothing (no deadman approach queued up to be
            // written in one go when the board returns).
            if !self.board_lost {
                self.board_lost = true;
                self.safety.board_lost(now_s);
                self.all_rows().for_each(Rows::board_gone);
            }
            return;
        }
        if self.board_gen == s.generation {
            return;
        }
        let (generation, positions, last) = (s.generation, s.positions_deg, s.last_sent_deg);
        if !self.board_lost {
            self.safety.board_lost(now_s);
        }
        self.all_rows().for_each(Rows::board_gone);
        self.board_lost = false;
        self.board_gen = generation;
        self.first_move_from = if last.is_some() { FirstMoveFrom::LastWritten } else { FirstMoveFrom::SafePose };
        if let Some(w) = self.safety.board_ready(positions.unwrap_or([None; 3]), last.map(|s| [s[0], s[2]]), now_s) {
            self.write(now_s, w, None, out);
        }
        if self.cfg.first_move_auto {
            if let Ok(Some(w)) = self.safety.confirm_first_move(now_s) {
                self.write(now_s, w, None, out);
            }
        }
    }

    /// The clock at `now_s`.
    pub fn tick(&mut self, now_s: f64) -> Out {
        let now_s = self.clock(now_s);
        let mut out = Out::default();
        let doubts = self.link.doubts;
        self.link.tick(now_s, &mut out.board);
        self.doubt(doubts);
        self.sync_board(now_s, &mut out);
        if self.board_ok() {
            if let Some(w) = self.safety.tick(now_s) {
                self.write(now_s, w, None, &mut out);
            }
        }
        if now_s >= self.next_state_s {
            self.next_state_s += wire::STATE_PERIOD_S;
            if self.next_state_s <= now_s {
                // After a stall, the next state comes a full period later (no burst of states).
                self.next_state_s = now_s + wire::STATE_PERIOD_S;
            }
            self.state(now_s, &mut out);
        }
        for (&id, c) in &self.clients {
            if c.role.is_none() && now_s - c.since_s >= AUTH_DEADLINE_S && !out.close.contains(&id) {
                out.send.push((id, error(ErrorCode::NotAuthed, "no auth within 10 s")));
                out.close.push(id);
            }
        }
        self.stopping(now_s, &mut out);
        self.drain_rows(now_s, &mut out);
        out
    }

    /// The state frame, to every authenticated client, and the recorder's held period.
    fn state(&mut self, now_s: f64, out: &mut Out) {
        self.state_seq += 1;
        let age = self.tracker.age_s(now_s);
        // What the board holds: the targets last written to it; nothing while it is gone.
        let held = self.safety.written().filter(|_| !self.board_lost).map(|w| self.cfg.limits.board_targets(w));
        if let Some(r) = self.rows() {
            r.tick(now_s, held);
        }
        let b = &self.link.status;
        let current = self.trials.last().filter(|t| t.closing_until_s.is_none());
        let recording = match (&self.record_path, current) {
            (Some(p), Some(t)) => Some(wire::Recording { file: p.display().to_string(), rows: t.rows.rows(), t0_s: t.rows.t0_s() }),
            _ => None,
        };
        let first_move = self.safety.first_move().map(|f| wire::FirstMove { targets_deg: self.cfg.limits.board_targets(f), from: self.first_move_from });
        let state = ServerMsg::State(wire::State {
            seq: self.state_seq,
            t_s: now_s,
            safety: self.safety.mode(),
            targets_deg: held,
            goal_deg: self.safety.written().map(|_| self.safety.goal()),
            actual_deg: b.positions_deg,
            tip: self.tracker.sample,
            tracker: self.tracker.health(now_s),
            tracker_age_s: age,
            tracker_rejected: self.tracker.rejected,
            tracker_status: self.tracker.status(now_s, self.view),
            // Ok once the safety logic has started from what the board reported.
            board: if self.board_ok() { wire::BoardLink::Ok } else { wire::BoardLink::Disconnected },
            board_problem: b.problem.clone(),
            board_refusal: b.refusal.clone(),
            board_limit: (!b.limits.is_empty()).then(|| b.limits.clone()),
            first_move,
            stopping: self.safety.parking(),
            collecting: self.safety.collecting(),
            step_limit_deg: self.safety.step_deg(),
            controller: self.controller.is_some(),
            observers: self.clients.values().filter(|c| c.role == Some(Role::Observe)).count(),
            last_seq: self.last_seq,
            written_t_s: self.last_write_s,
            recording,
            record_error: self.record_error.clone(),
        });
        for (&id, c) in &self.clients {
            if c.role.is_some() {
                out.send.push((id, Reply::Msg(state.clone())));
            }
        }
    }

    /// A signal at `now_s`: refuse commands, take the rig to the safe pose under the rate
    /// limit (nothing moves in an e-stop, or when the board holds nothing), wait until the
    /// board reports the servos there, then close the recording ([`Out::stopped`] says how it
    /// went). A second signal is the shell's: it exits at once.
    pub fn on_signal(&mut self, now_s: f64) -> Out {
        let now_s = self.clock(now_s);
        let mut out = Out::default();
        if self.stopping.is_some() {
            return out;
        }
        self.stopping = Some(if self.safety.park(now_s) {
            Stopping::Moving { since_s: now_s, connected_s: now_s }
        } else {
            Stopping::Ending { end_s: now_s, outcome: "nothing moved (e-stopped, or the board holds nothing)".into() }
        });
        self.stopping(now_s, &mut out);
        out
    }

    /// Stopping's progress at `now_s`.
    fn stopping(&mut self, now_s: f64, out: &mut Out) {
        match self.stopping.clone() {
            Some(Stopping::Moving { since_s, mut connected_s }) => {
                let safe = self.cfg.limits.board_targets(self.cfg.limits.clamp(self.cfg.limits.safe_pose_deg));
                let b = &self.link.status;
                let there = b.positions_deg.is_some_and(|p| (0..3).all(|i| p[i].is_some_and(|v| (v - safe[i]).abs() <= crate::board::AT_TARGET_DEG)));
                if b.connected {
                    connected_s = now_s;
                }
                let written = self.safety.parked();
                let outcome = if written && there {
                    Some(format!("parked at the safe pose in {:.1} s", now_s - since_s))
                } else {
                    let stuck = match () {
                        _ if self.safety.mode() == Mode::Estop => Some("e-stopped on the way"),
                        _ if self.safety.first_move().is_some() => Some("the board was reset on the way (its channels are off)"),
                        _ if written && !b.limits.is_empty() => Some("the board holds a servo short of the safe pose (board_limit)"),
                        _ if now_s - connected_s > STOP_DISCONNECTED_S => Some("the board is disconnected"),
                        _ if now_s - since_s > self.cfg.stop_timeout_s => Some("not there in time"),
                        _ => None,
                    };
                    stuck.map(|why| format!("not parked: {why}; the servos stay where they are"))
                };
                self.stopping = Some(match outcome {
                    Some(outcome) => Stopping::Ending { end_s: now_s, outcome },
                    None => Stopping::Moving { since_s, connected_s },
                });
                if matches!(self.stopping, Some(Stopping::Ending { .. })) {
                    self.stopping(now_s, out);
                }
            }
            Some(Stopping::Ending { end_s, outcome }) => {
                // The recording's last period ends with a tip seen after the servos got there.
                let fresh = self.tracker.seen_s.is_some_and(|s| s > end_s);
                if fresh || self.tracker.seen_s.is_none() || now_s - end_s >= STOP_TIP_WAIT_S {
                    self.recording_wanted = false;
                    self.stop_recording(now_s, out);
                    self.stopping = Some(Stopping::Closing { outcome });
                    self.stopping(now_s, out);
                }
            }
            Some(Stopping::Closing { outcome }) => {
                // Stopped once the recording's file is closed, its last rows confirmed.
                if self.trials.is_empty() {
                    self.stopping = Some(Stopping::Done);
                    out.stopped = Some(outcome);
                }
            }
            Some(Stopping::Done) | None => {}
        }
    }
}

/// Tokens compared without an early exit.
pub fn same_token(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The error for a refusal of the safety logic.
fn refused(r: Refusal, limits: &Limits) -> Reply {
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
