//! The hub on a simulated clock: a virtual Maestro behind a serial link with a delay, the twin,
//! a tracker with its own rate, phase, latency and jitter, and a controller client, all driven
//! by one event queue, so that hours of rig time run in seconds and every timing is chosen.
//!
//! The invariants are checked at every step ([`Report::violations`]):
//! - every recorded row holds the targets the board held when the row's tip was seen;
//! - no sample is used by two rows;
//! - nothing moves a servo whose channel is off (the first move) but the first move the hub
//!   offered, and only once it was confirmed;
//! - the targets the board receives never move more than the rate limit within its window;
//! - after an e-stop nothing moves until the arm; a silent controller's rig holds from the
//!   deadman until the hold ends;
//! - every command is answered once; the recording parses as a trial log after any fault.

use crate::board::{BoardKind, Calibration};
use crate::hub::link::{BoardOp, LinkConfig};
use crate::hub::{BoardEvent, Hub, HubConfig, Out, RecordOp, Reply, TrackerEvent};
use crate::recorder::Dropped;
use crate::safety::{default_limits, Limits, Mode};
use crate::virtual_rig::{Decoded, Decoder, MaestroChannel};
use catheter_twin::log::Sample;
use catheter_twin::rig::{RigParams, ServoCommand, Twin, PERIOD_S};
use catheter_twin::rng::Rng;
use catheter_wire::{self as wire, ServerMsg, TipSample};
use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

/// A fault injected at a time.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// The USB cable is pulled for this long, s (the board keeps its power).
    Unplug(f64),
    /// The board resets (its channels off, its speed limits gone), the port staying open.
    Reset,
    /// The board answers nothing for this long, s.
    Silence(f64),
    /// The board sends this many bytes nobody asked for.
    StaleBytes(usize),
    /// The tracker sends nothing for this long, s.
    TrackerGap(f64),
    /// The controller sends nothing for this long, s (the deadman trips).
    ControllerSilent(f64),
    /// The controller stops reading its socket for this long, s (it still sends).
    StopsReading(f64),
    /// An e-stop, armed again after this long, s.
    Estop(f64),
    /// The controller sends this text: any message, valid or not (not an e-stop or an arm,
    /// which [`Fault::Estop`] sends).
    Message(String),
}

/// One simulated session.
#[derive(Clone, Debug)]
pub struct SimConfig {
    /// Seeds the twin, the controller's walk and the jitter.
    pub seed: u64,
    /// Rig time, s.
    pub duration_s: f64,
    /// The hub's tick, s, and its phase.
    pub tick_s: f64,
    /// The first tick, s.
    pub tick_phase_s: f64,
    /// The controller's command period, s.
    pub command_period_s: f64,
    /// Its first command after the rig is ready, s past a whole period.
    pub command_phase_s: f64,
    /// The largest step of the controller's random walk per command, deg.
    pub walk_deg: f64,
    /// Tracker frames per second.
    pub tracker_hz: f64,
    /// The first frame, s.
    pub tracker_phase_s: f64,
    /// From a frame to its sample's arrival, s, stated in the sample (`latency_s`).
    pub tracker_latency_s: f64,
    /// Up to this much more, uniformly, not stated, s.
    pub tracker_jitter_s: f64,
    /// Whether the tracker states its latency.
    pub tracker_states_latency: bool,
    /// A sample is lost with this probability, and sent twice with this one.
    pub sample_loss: f64,
    /// See `sample_loss`.
    pub sample_duplicate: f64,
    /// The serial link's delay each way, s.
    pub board_latency_s: f64,
    /// Faults, by time.
    pub faults: Vec<(f64, Fault)>,
    /// Record the session.
    pub record: bool,
    /// Confirm the first move by itself (`--first-move auto`), or the controller confirms it.
    pub first_move_auto: bool,
    /// Send the stop signal at the end and run until the hub has stopped.
    pub stop_at_end: bool,
    /// The limits.
    pub limits: Limits,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            duration_s: 10.0,
            tick_s: 0.01,
            tick_phase_s: 0.0047,
            command_period_s: PERIOD_S,
            command_phase_s: 0.0,
            walk_deg: 8.0,
            tracker_hz: 30.0,
            tracker_phase_s: 0.0,
            tracker_latency_s: 0.0,
            tracker_jitter_s: 0.0,
            tracker_states_latency: true,
            sample_loss: 0.0,
            sample_duplicate: 0.0,
            board_latency_s: 0.002,
            faults: Vec::new(),
            record: true,
            first_move_auto: false,
            stop_at_end: false,
            limits: default_limits(),
        }
    }
}

/// What a simulated session did.
#[derive(Clone, Debug, Default)]
pub struct Report {
    /// The rows recorded, in order.
    pub rows: Vec<Sample>,
    /// The periods the recorder left out, by why.
    pub dropped: Dropped,
    /// Commands sent, and replies to them.
    pub commands: u64,
    /// See `commands`.
    pub command_replies: u64,
    /// Target writes that reached the board.
    pub board_writes: u64,
    /// Samples sent by the tracker, and those the hub dropped as late or repeated.
    pub samples: u64,
    /// See `samples`.
    pub samples_late: u64,
    /// Messages a client that stopped reading lost.
    pub lost_to_slow_client: u64,
    /// Times the hub reopened the port.
    pub reopened: u32,
    /// Writes that reached a board reset since its last answer (before the hub could know),
    /// each within the rate limit of where the servo was.
    pub writes_into_reset: u64,
    /// The stop's outcome, with `stop_at_end`.
    pub stopped: Option<String>,
    /// The trial logs recorded, as CSV texts.
    pub files: Vec<String>,
    /// Every set of targets the board received: when, and the targets (Servo1, Servo2,
    /// Servo3), deg.
    pub board_log: Vec<(f64, [f64; 3])>,
    /// When the hub took each of the controller's commands, s.
    pub commands_at: Vec<f64>,
    /// The states the controller read: their time and safety mode.
    pub modes: Vec<(f64, Mode)>,
    /// Rows the controller heard in `rows` messages (each as the files hold it: an invariant).
    pub heard_rows: usize,
    /// Every invariant broken, with its time.
    pub violations: Vec<String>,
}

#[derive(Clone, Debug)]
enum Ev {
    Tick,
    Command,
    /// Bytes reach the board.
    BoardRx(Vec<u8>),
    /// Bytes reach the bridge.
    HostRx(Vec<u8>),
    /// The port opens (or not).
    OpenResult,
    TwinStep,
    Frame,
    Arrive(TipSample),
    Fault(Fault),
    /// A fault's end.
    Unplugged(bool),
    Silent(bool),
    TrackerOff(bool),
    ControllerOff(bool),
    Reading(bool),
    Arm,
}

struct At {
    t: f64,
    n: u64,
    ev: Ev,
}

impl PartialEq for At {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for At {}
impl PartialOrd for At {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for At {
    /// The earliest first (a max-heap, reversed); equal times in the order scheduled.
    fn cmp(&self, o: &Self) -> Ordering {
        o.t.total_cmp(&self.t).then(o.n.cmp(&self.n))
    }
}

/// The virtual Maestro of the simulation.
struct Board {
    dec: Decoder,
    ch: [MaestroChannel; 3],
    cal: Calibration,
    limits_us: [(f64, f64); 3],
    /// The complete targets it holds, once it has any (Servo1, Servo2, Servo3), deg.
    targets: Option<[f64; 3]>,
    /// Targets received within the last rate-limit window, per servo (time, deg).
    recent: [VecDeque<(f64, f64)>; 3],
    plugged: bool,
    silent: bool,
}

impl Board {
    fn new(cal: Calibration, now_s: f64) -> Board {
        let limits_us = [(400.0, 2600.0); 3];
        Board {
            dec: Decoder::new(BoardKind::Maestro, cal.clone()),
            ch: [0, 1, 2].map(|i| MaestroChannel::new(limits_us[i], None, now_s)),
            cal,
            limits_us,
            targets: None,
            recent: Default::default(),
            plugged: true,
            silent: false,
        }
    }

    fn reset(&mut self, now_s: f64) {
        self.dec = Decoder::new(BoardKind::Maestro, self.cal.clone());
        self.ch = [0, 1, 2].map(|i| MaestroChannel::new(self.limits_us[i], None, now_s));
        self.targets = None;
        self.recent = Default::default();
    }

    /// The servos' outputs (Servo1, Servo2, Servo3), deg; `None` for a channel that is off.
    fn outputs_deg(&self, t_s: f64) -> [Option<f64>; 3] {
        let ch = self.cal.channels();
        [0, 1, 2].map(|i| {
            let q = self.ch[i].pulse_q_at(t_s);
            (q != 0.0).then(|| ch[i].angle_deg(q / 4.0))
        })
    }
}

/// Within this, two angles are the same (a quarter microsecond is 0.035 deg), deg.
const SAME_DEG: f64 = 0.05;

fn same(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= SAME_DEG)
}

/// The simulation's world.
struct World {
    cfg: SimConfig,
    hub: Hub,
    queue: BinaryHeap<At>,
    n: u64,
    board: Board,
    twin: Twin,
    cmd: ServoCommand,
    rng: Rng,
    walk: [f64; 2],
    client: u64,
    seq: u64,
    /// The controller's view: the latest state.
    state: Option<wire::State>,
    commands_unanswered: u64,
    controller_off: bool,
    reading: bool,
    slow_queue: usize,
    tracker_off: bool,
    frame: u64,
    /// Recent samples: their x (a key), when they were seen and what the board held then.
    seen: VecDeque<(u64, f64, Option<[f64; 3]>)>,
    used: VecDeque<u64>,
    /// The last first move the hub offered (board targets).
    offered: Option<[f64; 3]>,
    /// What the board held before its last reset.
    before_reset: Option<[f64; 3]>,
    /// Where each servo's pulse left it at the last reset, deg.
    rest_deg: [Option<f64>; 3],
    estop_since: Option<f64>,
    last_command_s: f64,
    /// The last time the board was lost, reset or came back, s.
    board_fault_s: f64,
    /// The trial files open, by number.
    files: std::collections::BTreeMap<u32, String>,
    /// The rows the controller heard (`rows` messages), in order, and the next row each file's
    /// messages must start at.
    heard_rows: Vec<String>,
    heard_next: std::collections::BTreeMap<String, u64>,
    report: Report,
    now: f64,
    started: bool,
    /// A [`Fault::Message`] is being sent.
    injected: bool,
}

impl World {
    fn at(&mut self, t: f64, ev: Ev) {
        self.n += 1;
        self.queue.push(At { t, n: self.n, ev });
    }

    fn violation(&mut self, what: String) {
        if self.report.violations.len() < 100 {
            self.report.violations.push(format!("{:.3} s: {what}", self.now));
        }
    }

    /// Carry out what the hub returned.
    fn apply(&mut self, out: Out) {
        let now = self.now;
        for op in out.board {
            match op {
                BoardOp::Open => self.at(now + 0.001, Ev::OpenResult),
                BoardOp::Close | BoardOp::ClearInput => {}
                BoardOp::Write { bytes, targets_deg, .. } => {
                    if !self.board.plugged {
                        let o = self.hub.on_board(now, BoardEvent::Lost("write: the port is gone".into()));
                        self.apply(o);
                        continue;
                    }
                    if let Some(t) = targets_deg {
                        self.check_write(t);
                    }
                    self.at(now + self.cfg.board_latency_s, Ev::BoardRx(bytes));
                }
            }
        }
        for (id, reply) in out.send {
            if id != self.client {
                continue;
            }
            if !self.reading {
                self.slow_queue += 1;
                if self.slow_queue > crate::server::CLIENT_QUEUE_LEN {
                    self.report.lost_to_slow_client += 1;
                    // A lost ack is the shell's doing, not the hub's: it was answered.
                    if (matches!(reply, Reply::Msg(ServerMsg::Ack(_))) && !self.injected) || self.is_command_error(&reply) {
                        self.report.command_replies += 1;
                        self.commands_unanswered = self.commands_unanswered.saturating_sub(1);
                    }
                    continue;
                }
            }
            self.receive(reply);
        }
        for op in out.record {
            match op {
                RecordOp::Open(n, _) => drop(self.files.insert(n, format!("{}\n", catheter_twin::log::HEADER))),
                RecordOp::Row(n, s) => {
                    self.check_row(&s);
                    if let Some(f) = self.files.get_mut(&n) {
                        f.push_str(&s.csv_row());
                        f.push('\n');
                    }
                    self.report.rows.push(s);
                }
                RecordOp::Close(n) => self.report.files.extend(self.files.remove(&n)),
            }
        }
        if out.stopped.is_some() {
            self.report.stopped = out.stopped;
        }
        if let Some(f) = self.hub.safety.offered_first_move() {
            self.offered = Some(self.hub.limits().board_targets(f));
        }
    }

    fn is_command_error(&self, r: &Reply) -> bool {
        matches!(r, Reply::Error(_)) && self.commands_unanswered > 0 && !self.injected
    }

    /// A message reaches the controller.
    fn receive(&mut self, reply: Reply) {
        match reply {
            Reply::Msg(ServerMsg::State(s)) => {
                self.report.modes.push((s.t_s, s.safety));
                self.state = Some(s);
            }
            Reply::Msg(ServerMsg::Ack(_)) if !self.injected => self.answered(),
            Reply::Error(_) if self.commands_unanswered > 0 && !self.injected => self.answered(),
            Reply::Msg(ServerMsg::Rows(r)) => {
                let next = self.heard_next.entry(r.file.clone()).or_insert(0);
                if r.first != *next && self.report.lost_to_slow_client == 0 {
                    let (file, first, want) = (r.file.clone(), r.first, *next);
                    self.violation(format!("rows of {file} from {first}, after {want} heard"));
                }
                *self.heard_next.get_mut(&r.file).expect("inserted") = r.first + r.lines.len() as u64;
                self.heard_rows.extend(r.lines);
            }
            _ => {}
        }
    }

    fn answered(&mut self) {
        self.report.command_replies += 1;
        self.commands_unanswered = self.commands_unanswered.saturating_sub(1);
    }

    /// A write the hub decided: while e-stopped or held by the deadman it must move nothing.
    fn check_write(&mut self, t: [f64; 3]) {
        let now = self.now;
        let out = self.board.outputs_deg(now);
        // A servo whose channel is off (reset) rests where its pulse left it.
        let rest = [0, 1, 2].map(|i| out[i].or(self.rest_deg[i]));
        let moves = (0..3).any(|i| rest[i].is_none_or(|o| (o - t[i]).abs() > SAME_DEG));
        let held = self.board.targets.is_some_and(|h| same(h, t));
        if !moves || held {
            return;
        }
        if let Some(e) = self.estop_since {
            self.violation(format!("a write that moves the servos {:.3} s into an e-stop: {t:?}", now - e));
        }
        let l = self.cfg.limits.clone();
        let silent_for = now - self.last_command_s;
        // (A first move, to a board whose channels are off, is the controller's confirmation;
        // an armed rig follows the controller's last command.)
        let first_move = out.iter().any(Option::is_none);
        if self.hub.safety.mode() == Mode::Armed || first_move || !self.started {
            return;
        }
        // After the deadman, nothing heads anywhere but the safe pose ...
        let after_deadman = silent_for > l.deadman_s + 2.0 * self.cfg.tick_s;
        let safe = l.board_targets(l.clamp(l.safe_pose_deg));
        let away = self.board.targets.is_some_and(|p| (0..3).any(|i| (t[i] - safe[i]).abs() > (p[i] - safe[i]).abs() + SAME_DEG));
        if after_deadman && away {
            self.violation(format!("a write that heads away from the safe pose {silent_for:.3} s after the last command: {t:?}"));
        }
        // ... and, unless the board was lost or reset since (a new hold), nothing moves until
        // the hold is over.
        let in_hold = after_deadman && silent_for < l.deadman_s + l.hold_s - 2.0 * self.cfg.tick_s && self.board_fault_s < self.last_command_s;
        if in_hold && !self.hub.safety.parking() {
            self.violation(format!("a write that moves the servos {silent_for:.3} s after the last command (the deadman holds): {t:?}"));
        }
    }

    /// Bytes reach the board.
    fn board_rx(&mut self, bytes: Vec<u8>) {
        let now = self.now;
        if !self.board.plugged {
            return;
        }
        for d in self.board.dec.feed(&bytes) {
            match d {
                Decoded::SetTarget(i, q) => {
                    if self.board.ch[i].target_q() == 0.0 && q != 0 {
                        // A jump: only to the first move offered, or (a write that left before
                        // the hub could know of a reset) no farther than the rate limit from
                        // where the servo was.
                        let want = self.offered.map(|f| f[i]);
                        let got = self.board.cal.channels()[i].angle_deg(q as f64 / 4.0);
                        let first = want.is_some_and(|w| (w - got).abs() <= SAME_DEG);
                        let near = self.before_reset.is_some_and(|b| (b[i] - got).abs() <= self.cfg.limits.max_step_deg + SAME_DEG);
                        if near && !first {
                            self.report.writes_into_reset += 1;
                        }
                        if !first && !near {
                            self.violation(format!("servo{} jumped from off to {got:.2} deg; the first move offered was {want:?}", i + 1));
                        }
                    }
                    self.board.ch[i].set_target(q, now);
                }
                Decoded::Targets(t) => {
                    self.report.board_writes += 1;
                    self.report.board_log.push((now, t));
                    let jumped = self.board.targets.is_none();
                    if !jumped && self.board.ch.iter().any(|c| c.speed() == 0) {
                        self.violation(format!("targets {t:?} reached a board without its speed limits"));
                    }
                    self.check_rate(t);
                    self.board.targets = Some(t);
                }
                Decoded::Position(Some(i)) => {
                    if !self.board.silent {
                        let q = self.board.ch[i].pulse_q_at(now).round() as u16;
                        self.at(now + self.cfg.board_latency_s, Ev::HostRx(q.to_le_bytes().to_vec()));
                    }
                }
                Decoded::Position(None) | Decoded::Junk(_) => {}
                Decoded::Speed(i, v) => self.board.ch[i].set_speed(v, now),
            }
        }
    }

    /// No servo's targets moved more than the rate limit within its window.
    fn check_rate(&mut self, t: [f64; 3]) {
        let now = self.now;
        let (w, step) = (self.cfg.limits.window_s, self.cfg.limits.max_step_deg);
        let mut broke = None;
        for (i, &ti) in t.iter().enumerate() {
            let r = &mut self.board.recent[i];
            while r.front().is_some_and(|(at, _)| now - at >= w - 1e-9) {
                r.pop_front();
            }
            if let Some((_, v)) = r.iter().find(|(_, v)| (ti - v).abs() > step + SAME_DEG) {
                broke = Some((i, *v, ti));
            }
            r.push_back((now, ti));
        }
        if let (Some((i, from, to)), Some(_)) = (broke, self.board.targets) {
            self.violation(format!("servo{} moved {from:.2} -> {to:.2} deg within {w} s", i + 1));
        }
    }

    /// A row holds the targets the board held when its tip was seen, and a sample of its own.
    fn check_row(&mut self, s: &Sample) {
        let key = s.x_mm.to_bits();
        let row = [s.servo1_deg, s.servo2_deg, s.servo3_deg];
        match self.seen.iter().rev().find(|(k, ..)| *k == key) {
            None => self.violation(format!("a row's tip ({:.4}, {:.4}) is no sample's", s.x_mm, s.y_mm)),
            Some((_, t, held)) => {
                let t = *t;
                match held {
                    Some(h) if same(*h, row) => {}
                    h => {
                        let h = *h;
                        self.violation(format!("a row holds {row:?} but the board held {h:?} when its tip was seen at {t:.3} s"));
                    }
                }
            }
        }
        if self.used.contains(&key) {
            self.violation(format!("the sample ({:.4}, {:.4}) is used by two rows", s.x_mm, s.y_mm));
        }
        self.used.push_back(key);
        if self.used.len() > 64 {
            self.used.pop_front();
        }
    }
}

impl World {
    fn handle(&mut self, ev: Ev) {
        let now = self.now;
        match ev {
            Ev::Tick => {
                let o = self.hub.tick(now);
                self.apply(o);
                self.at(now + self.cfg.tick_s, Ev::Tick);
            }
            Ev::Command => self.command(),
            Ev::BoardRx(b) => self.board_rx(b),
            Ev::HostRx(b) => {
                if self.board.plugged {
                    let o = self.hub.on_board(now, BoardEvent::Bytes(b));
                    self.apply(o);
                }
            }
            Ev::OpenResult => {
                let e = if self.board.plugged { BoardEvent::Opened } else { BoardEvent::OpenFailed("no such port".into()) };
                let o = self.hub.on_board(now, e);
                self.apply(o);
            }
            Ev::TwinStep => {
                let mid = now + PERIOD_S / 2.0;
                let out = self.board.outputs_deg(mid);
                // A channel that is off sends no pulse: its servo stays where it is.
                if let Some(a) = out[0] {
                    self.cmd.servo1_deg = a;
                }
                if let Some(b) = out[2] {
                    self.cmd.servo3_deg = b;
                }
                self.twin.step(self.cmd);
                self.at(now + PERIOD_S, Ev::TwinStep);
            }
            Ev::Frame => {
                self.frame();
                self.at(now + 1.0 / self.cfg.tracker_hz, Ev::Frame);
            }
            Ev::Arrive(sample) => {
                self.report.samples += 1;
                let late = self.hub.tracker.late;
                let o = self.hub.on_sample(now, TrackerEvent::Sample(sample));
                self.report.samples_late += self.hub.tracker.late - late;
                self.apply(o);
            }
            Ev::Fault(f) => self.fault(f),
            Ev::Unplugged(on) => {
                self.board_fault_s = now;
                self.board.plugged = !on;
                if on {
                    let o = self.hub.on_board(now, BoardEvent::Lost("read: the port is gone".into()));
                    self.apply(o);
                }
            }
            Ev::Silent(on) => {
                self.board_fault_s = now;
                self.board.silent = on;
            }
            Ev::TrackerOff(on) => self.tracker_off = on,
            Ev::ControllerOff(on) => self.controller_off = on,
            Ev::Reading(on) => {
                self.reading = on;
                self.slow_queue = 0;
            }
            Ev::Arm => {
                self.estop_since = None;
                let _ = self.send(r#"{"op":"arm"}"#.into());
            }
        }
    }

    fn fault(&mut self, f: Fault) {
        let now = self.now;
        match f {
            Fault::Unplug(d) => {
                self.handle(Ev::Unplugged(true));
                self.at(now + d, Ev::Unplugged(false));
            }
            Fault::Reset => {
                self.board_fault_s = now;
                // (A second reset before any write leaves the servos where the first did.)
                self.before_reset = self.board.targets.or(self.before_reset);
                let out = self.board.outputs_deg(now);
                self.rest_deg = [0, 1, 2].map(|i| out[i].or(self.rest_deg[i]));
                self.board.reset(now);
            }
            Fault::Silence(d) => {
                self.board_fault_s = now;
                self.board.silent = true;
                self.at(now + d, Ev::Silent(false));
            }
            Fault::StaleBytes(n) => {
                let b: Vec<u8> = (0..n).map(|_| (self.rng.uniform() * 256.0) as u8).collect();
                self.at(now + self.cfg.board_latency_s, Ev::HostRx(b));
            }
            Fault::TrackerGap(d) => {
                self.tracker_off = true;
                self.at(now + d, Ev::TrackerOff(false));
            }
            Fault::ControllerSilent(d) => {
                self.controller_off = true;
                self.at(now + d, Ev::ControllerOff(false));
            }
            Fault::StopsReading(d) => {
                self.reading = false;
                self.at(now + d, Ev::Reading(true));
            }
            Fault::Message(text) => {
                // Its reply is not a command's answer, unless it was a command the hub took.
                self.injected = true;
                let acked = self.send(text);
                self.injected = false;
                if acked {
                    self.last_command_s = now;
                    self.report.commands_at.push(now);
                    self.started = true;
                }
            }
            Fault::Estop(d) => {
                let _ = self.send(r#"{"op":"estop"}"#.into());
                self.estop_since = Some(now);
                self.at(now + d, Ev::Arm);
            }
        }
    }

    /// Send the hub a message; whether it was a command the hub took (acked).
    fn send(&mut self, text: String) -> bool {
        let o = self.hub.on_client(self.now, self.client, &text);
        let acked = o.send.iter().any(|(id, r)| *id == self.client && matches!(r, Reply::Msg(ServerMsg::Ack(_))));
        self.apply(o);
        acked
    }

    /// The controller's period: confirm a first move it is offered, else the next step of its
    /// walk.
    fn command(&mut self) {
        self.at(self.now + self.cfg.command_period_s, Ev::Command);
        if self.controller_off || self.estop_since.is_some() {
            return;
        }
        let Some(state) = self.state.clone() else { return };
        if state.board != wire::BoardLink::Ok {
            return;
        }
        if state.first_move.is_some() {
            let _ = self.send(r#"{"op":"first_move"}"#.into());
            return;
        }
        let l = self.cfg.limits.clone();
        let w = self.cfg.walk_deg;
        let (a, b) = (self.rng.range(-w, w), self.rng.range(-w, w));
        self.walk = [(self.walk[0] + a).clamp(l.servo1_deg.0, l.servo1_deg.1), (self.walk[1] + b).clamp(l.servo3_deg.0, l.servo3_deg.1)];
        self.seq += 1;
        self.commands_unanswered += 1;
        self.report.commands += 1;
        let text = format!(r#"{{"op":"command","seq":{},"servo1":{},"servo3":{}}}"#, self.seq, self.walk[0], self.walk[1]);
        // The deadman counts from the last command the hub took.
        if self.send(text) {
            self.last_command_s = self.now;
            self.report.commands_at.push(self.now);
            self.started = true;
        }
    }

    /// A tracker frame: the twin's tip, sent after the tracker's latency (and jitter), unless
    /// lost; what the board held now is kept to check the row that uses it.
    fn frame(&mut self) {
        if self.tracker_off {
            return;
        }
        self.frame += 1;
        let now = self.now;
        let tip = self.twin.tip_mm();
        // Each frame's tip is its own (the twin's tip changes only at its steps).
        let x = tip[0] + self.frame as f64 * 1e-9;
        let held = self.board.targets.filter(|_| self.board.outputs_deg(now).iter().all(Option::is_some));
        self.seen.push_back((x.to_bits(), now, held));
        if self.seen.len() > 512 {
            self.seen.pop_front();
        }
        if self.rng.uniform() < self.cfg.sample_loss {
            return;
        }
        let latency = self.cfg.tracker_latency_s;
        let sample =
            TipSample { t_s: 1000.0 + now, x_mm: x, y_mm: tip[1], confidence: Some(1.0), latency_s: self.cfg.tracker_states_latency.then_some(latency) };
        let arrive = now + latency + self.rng.uniform() * self.cfg.tracker_jitter_s;
        self.at(arrive, Ev::Arrive(sample));
        if self.rng.uniform() < self.cfg.sample_duplicate {
            let again = arrive + self.rng.uniform() * 0.02;
            self.at(again, Ev::Arrive(sample));
        }
    }
}

/// The world of one session at time 0: the hub, the board, the twin, the controller.
fn world(cfg: &SimConfig) -> World {
    let cal = Calibration::default();
    let limits = cfg.limits.clone();
    let hello = wire::Hello {
        protocol: wire::PROTOCOL,
        rig: wire::Rig::Virtual { board: "maestro".into(), effects: String::new() },
        tracker: "simulated".into(),
        limits: limits.clone(),
        session: "sim".into(),
        recording: cfg.record,
        max_message_bytes: wire::MAX_MESSAGE_BYTES,
        state_period_s: wire::STATE_PERIOD_S,
        first_move: wire::FirstMovePolicy::Ask,
        models: None,
        servo_speed_deg_s: None,
        pulse_range_us: [(574.1, 2425.9); 3],
        outside_factory_limits: Vec::new(),
    };
    let hub = Hub::new(HubConfig {
        limits: limits.clone(),
        link: LinkConfig { kind: BoardKind::Maestro, cal: cal.clone(), poll_s: 0.1, max_deg_per_s: limits.max_step_deg / limits.window_s, path: "sim".into() },
        token: "t".into(),
        record_dir: cfg.record.then(|| std::path::PathBuf::from("sim")),
        session: "sim".into(),
        first_trial: 1,
        first_move_auto: cfg.first_move_auto,
        last_sent_deg: None,
        hello,
        stop_timeout_s: 60.0,
    });
    let twin = Twin::new(RigParams::default(), cfg.seed);
    let rest = twin.servo_deg();
    World {
        cfg: cfg.clone(),
        hub,
        queue: BinaryHeap::new(),
        n: 0,
        board: Board::new(cal, 0.0),
        cmd: ServoCommand::new(rest[0], rest[1]),
        twin,
        rng: Rng::derive(cfg.seed, 41),
        walk: limits.safe_pose_deg,
        client: 0,
        seq: 0,
        state: None,
        commands_unanswered: 0,
        controller_off: false,
        reading: true,
        slow_queue: 0,
        tracker_off: false,
        frame: 0,
        seen: VecDeque::new(),
        used: VecDeque::new(),
        offered: None,
        before_reset: None,
        rest_deg: [None; 3],
        estop_since: None,
        last_command_s: 0.0,
        board_fault_s: f64::NEG_INFINITY,
        files: Default::default(),
        heard_rows: Vec::new(),
        heard_next: Default::default(),
        report: Report::default(),
        now: 0.0,
        started: false,
        injected: false,
    }
}

/// Run one simulated session.
pub fn run(cfg: &SimConfig) -> Report {
    let mut w = world(cfg);
    let (id, o) = w.hub.on_connect(0.0);
    w.client = id;
    w.apply(o);
    let _ = w.send(r#"{"op":"auth","token":"t","role":"control"}"#.into());
    w.at(cfg.tick_phase_s, Ev::Tick);
    w.at(0.5 + cfg.command_phase_s, Ev::Command);
    w.at(0.0, Ev::TwinStep);
    w.at(cfg.tracker_phase_s, Ev::Frame);
    for (t, f) in &cfg.faults {
        w.at(*t, Ev::Fault(f.clone()));
    }
    let mut end = cfg.duration_s;
    let mut signalled = false;
    while let Some(At { t, ev, .. }) = w.queue.pop() {
        if t > end {
            if cfg.stop_at_end && !signalled {
                signalled = true;
                w.now = t.max(w.now);
                w.controller_off = true;
                let o = w.hub.on_signal(w.now);
                w.apply(o);
                end = w.now + 120.0;
            } else if !cfg.stop_at_end || w.report.stopped.is_some() {
                break;
            }
        }
        if cfg.stop_at_end && signalled && w.report.stopped.is_some() {
            break;
        }
        w.now = t.max(w.now);
        w.handle(ev);
    }
    if !cfg.stop_at_end {
        // The recording ends with the session, and its file once its last rows are confirmed.
        w.controller_off = true;
        let o = w.hub.on_disconnect(w.now, w.client);
        w.apply(o);
        let end = w.now + 1.0;
        while let Some(At { t, ev, .. }) = w.queue.pop() {
            if t > end || w.files.is_empty() {
                break;
            }
            w.now = t.max(w.now);
            w.handle(ev);
        }
    }
    let open = std::mem::take(&mut w.files);
    w.report.files.extend(open.into_values());
    w.finish()
}

impl World {
    /// The session is over: the report, with the last checks.
    fn finish(mut self) -> Report {
        let w = &mut self;
        w.report.dropped = w.hub.dropped();
        w.report.reopened = w.hub.link.status.reopened;
        // The controller heard the rows as the files hold them (all but those after it left).
        let written: Vec<String> = w.report.rows.iter().map(|s| s.csv_row()).collect();
        w.report.heard_rows = w.heard_rows.len();
        if w.report.lost_to_slow_client == 0 && (w.heard_rows.len() > written.len() || w.heard_rows[..] != written[..w.heard_rows.len()]) {
            let (h, n) = (w.heard_rows.len(), written.len());
            w.violation(format!("the controller heard {h} rows that are not the first of the {n} written"));
        }
        if w.commands_unanswered > 0 || w.report.command_replies != w.report.commands {
            let (a, b) = (w.report.commands, w.report.command_replies);
            w.violation(format!("{a} commands, {b} answered"));
        }
        for (k, f) in w.report.files.clone().iter().enumerate() {
            if f.lines().count() > 1 {
                if let Err(e) = catheter_twin::log::TrialLog::parse(&format!("sim-{k}.csv"), f) {
                    w.violation(format!("the recording does not parse: {e}"));
                }
            }
        }
        self.report
    }
}

/// One cell of [`sweep`]: every phase of the tracker's frames against the controller's
/// commands, in 1 ms steps over the tracker's period, at one rate, link delay and jitter.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SweepCell {
    /// Tracker frames per second.
    pub tracker_hz: f64,
    /// The serial link's delay each way, s.
    pub board_latency_s: f64,
    /// The tracker's unstated jitter, s.
    pub jitter_s: f64,
    /// Sessions run (phases).
    pub runs: usize,
    /// Rows recorded.
    pub rows: u64,
    /// Periods left out, by why.
    pub dropped: Dropped,
    /// Invariants broken.
    pub violations: usize,
    /// The first one, if any.
    pub first_violation: Option<String>,
}

impl SweepCell {
    /// Rows kept of all periods, %.
    pub fn kept_pct(&self) -> f64 {
        100.0 * self.rows as f64 / (self.rows + self.dropped.total()).max(1) as f64
    }
}

/// The sweep: for each tracker rate, link delay and jitter, one session of `duration_s` per
/// 1 ms of phase over the tracker's period (`base` sets the rest).
pub fn sweep(base: &SimConfig, rates_hz: &[f64], latencies_s: &[f64], jitters_s: &[f64]) -> Vec<SweepCell> {
    let mut cells = Vec::new();
    for &hz in rates_hz {
        for &lat in latencies_s {
            for &jit in jitters_s {
                let mut c = SweepCell { tracker_hz: hz, board_latency_s: lat, jitter_s: jit, ..SweepCell::default() };
                let period_ms = (1000.0 / hz).round() as usize;
                for ms in 0..period_ms {
                    let cfg = SimConfig {
                        seed: base.seed + ms as u64,
                        tracker_hz: hz,
                        tracker_phase_s: ms as f64 / 1000.0,
                        board_latency_s: lat,
                        tracker_jitter_s: jit,
                        ..base.clone()
                    };
                    let r = run(&cfg);
                    c.runs += 1;
                    c.rows += r.rows.len() as u64;
                    c.dropped.add(r.dropped);
                    c.violations += r.violations.len();
                    if c.first_violation.is_none() {
                        c.first_violation = r.violations.first().cloned();
                    }
                }
                cells.push(c);
            }
        }
    }
    cells
}

/// The sweep's table, in Markdown.
pub fn sweep_table(cells: &[SweepCell]) -> String {
    let mut t = String::from(
        "| tracker Hz | link delay ms | jitter ms | sessions | rows kept | kept % | no tip | tip before targets | tip used | board gone | invariants broken |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for c in cells {
        let d = c.dropped;
        t.push_str(&format!(
            "| {} | {:.0} | {:.0} | {} | {} | {:.1} | {} | {} | {} | {} | {} |\n",
            c.tracker_hz,
            c.board_latency_s * 1000.0,
            c.jitter_s * 1000.0,
            c.runs,
            c.rows,
            c.kept_pct(),
            d.no_tip,
            d.tip_before_targets,
            d.tip_used + d.same_ms,
            d.board_gone,
            c.violations
        ));
    }
    t
}

/// A fault every `every_s` for `hours` of rig time, cycling through every kind.
pub fn soak_faults(hours: f64, every_s: f64) -> Vec<(f64, Fault)> {
    let kinds = [
        Fault::Unplug(2.0),
        Fault::Reset,
        Fault::TrackerGap(1.5),
        Fault::StopsReading(10.0),
        Fault::Silence(0.5),
        Fault::StaleBytes(7),
        Fault::ControllerSilent(2.0),
        Fault::Estop(1.0),
    ];
    let n = (hours * 3600.0 / every_s) as usize;
    (1..n).map(|k| (k as f64 * every_s, kinds[k % kinds.len()].clone())).collect()
}
