//! The servo board's link as the hub decides it, from the bytes that come back and the times
//! they came (no port, no clock): when to open the port and poll the board, what its answers
//! say (positions, a reset, a refusal), when it counts as gone, and what a write sends.
//!
//! - A **Maestro** is polled with Get Position for the three channels every
//!   [`LinkConfig::poll_s`]; its six answer bytes must arrive within [`MAESTRO_ANSWER_S`]. A poll
//!   left unanswered is missed (the port's input is cleared, so a late answer is not read as the
//!   next one's); [`MAX_MISSED_POLLS`] in a row and it is gone. Bytes that answer no poll are
//!   stale and dropped. It gets its per-channel speed limits at every open. Every write of
//!   targets asks for the positions first and sets the speed limits again: a reset that the
//!   write's targets would hide from the next poll (they turn its channels on) is seen in the
//!   answer, and the speed limits it lost are back.
//! - [`Link::confirmed_s`]: when the latest answer that found the board as the bridge left it
//!   was asked for: the recorder closes no row whose tip came later.
//! - An **ASCII board** is polled with `P`; an `R` soon after a write and before the write's `A`
//!   answers a poll from before the write ([`ASCII_LATE_READY_S`]); a board silent for
//!   [`ASCII_SILENCE_S`] is shown disconnected.
//! - The board is ready anew (a new [`BoardStatus::generation`]) at its first answer after the
//!   port opened, and when a channel written to reports off again (it was reset with the port
//!   open). A closed port is reopened every [`REOPEN_S`].
//! - The serial link's delay is measured on the polls: the longest round trip of the last
//!   [`DELAY_POLLS`] bounds how long a write takes to reach the board.

use crate::board::{
    encode_targets, maestro_speed_limits, parse_ascii_answer, AsciiAnswer, BoardKind, BoardLimit, BoardStatus, Calibration, Positions, AT_TARGET_DEG,
};
use std::collections::VecDeque;

/// A Maestro's answer to a poll must be complete within this, s.
pub const MAESTRO_ANSWER_S: f64 = 0.08;
/// Polls a Maestro may miss in a row before it counts as gone.
pub const MAX_MISSED_POLLS: u32 = 3;
/// An ASCII board that has not answered for this long is shown disconnected, s.
pub const ASCII_SILENCE_S: f64 = 0.5;
/// An `R` from an ASCII board this soon after a write, before the write's `A`, answers a poll
/// sent before the write, s; later, or after the `A`, it means the board was reset.
pub const ASCII_LATE_READY_S: f64 = 0.3;
/// A closed port is opened again after this, s.
pub const REOPEN_S: f64 = 0.25;
/// After the time a move needs at the board's speed limit, this long more before a servo away
/// from its target is a [`BoardLimit`], s (a poll period and the board's own lag).
pub const SETTLE_MARGIN_S: f64 = 0.3;
/// The longest pulse a Maestro sends, quarter-microseconds (4080 us).
const MAESTRO_MAX_Q: u16 = 4080 * 4;
/// The serial link's delay is the longest poll round trip of this many recent polls.
pub const DELAY_POLLS: usize = 10;

/// What the shell must do with the port.
#[derive(Clone, Debug, PartialEq)]
pub enum BoardOp {
    /// Open the port (answer with [`crate::hub::BoardEvent::Opened`] or `OpenFailed`).
    Open,
    /// Write these bytes and flush them. `targets_deg`: the targets they set (to keep in the
    /// state file), `received_s`: when the command behind them arrived (for the latency).
    Write {
        /// The bytes.
        bytes: Vec<u8>,
        /// The targets they set (Servo1, Servo2, Servo3), deg; `None` for a poll.
        targets_deg: Option<[f64; 3]>,
        /// When the command behind them arrived, s on the bridge's clock.
        received_s: Option<f64>,
    },
    /// Drop whatever the port has received and not yet read.
    ClearInput,
    /// Close the port.
    Close,
}

/// How the link is set up.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// The board's protocol.
    pub kind: BoardKind,
    /// The angle-to-pulse calibration.
    pub cal: Calibration,
    /// Poll the board this often, s.
    pub poll_s: f64,
    /// The rate limit at an open, deg/s: a Maestro's speed limit.
    pub max_deg_per_s: f64,
    /// Where the port is (for the messages).
    pub path: String,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Port {
    /// Closed; opened again at this time.
    Closed(f64),
    /// [`BoardOp::Open`] sent, no answer yet.
    Opening,
    Open,
}

/// The servos' moves in progress, to tell a move still under way from a board that holds a
/// servo short ([`BoardLimit`]).
#[derive(Clone, Debug, Default)]
struct Settling {
    /// Per servo: the target, and when the move should have ended, s.
    due: [Option<(f64, f64)>; 3],
}

impl Settling {
    fn wrote(&mut self, targets_deg: [f64; 3], from: Option<Positions>, deg_per_s: f64, now_s: f64) {
        for i in 0..3 {
            // From a channel that was off, the board jumps.
            let moving_s = from.and_then(|p| p[i]).map_or(0.0, |p| (targets_deg[i] - p).abs() / deg_per_s);
            self.due[i] = Some((targets_deg[i], now_s + moving_s.min(60.0) + SETTLE_MARGIN_S));
        }
    }

    fn limits(&self, cal: &Calibration, pos: &Positions, now_s: f64) -> Vec<BoardLimit> {
        let ch = cal.channels();
        (0..3)
            .filter_map(|i| {
                let (t, due) = self.due[i]?;
                let p = pos[i]?;
                (now_s >= due && (p - t).abs() > AT_TARGET_DEG).then_some(BoardLimit {
                    servo: i as u8 + 1,
                    channel: ch[i].channel,
                    target_deg: t,
                    actual_deg: p,
                })
            })
            .collect()
    }
}

/// The link (see the module doc).
#[derive(Clone, Debug)]
pub struct Link {
    cfg: LinkConfig,
    port: Port,
    /// What the bridge knows of the board.
    pub status: BoardStatus,
    /// The speed limit the board holds, deg/s (a Maestro's; an ASCII board writes at once).
    deg_per_s: f64,
    next_poll_s: f64,
    /// A Maestro's polls in flight, oldest first: when each was sent, whether targets had been
    /// written by then and the generation then (only then, in the same generation, is a channel
    /// off a reset); and the oldest's answer's bytes so far.
    asked: VecDeque<(f64, bool, u64)>,
    got: Vec<u8>,
    /// The time the latest answer that found the board as the bridge left it was asked for, s:
    /// the board held its targets until then.
    pub confirmed_s: f64,
    missed: u32,
    /// Recent poll round trips, s.
    round_trips: VecDeque<f64>,
    ever_connected: bool,
    line: Vec<u8>,
    /// An ASCII board's last write: when, and whether its `A` has been read since.
    ascii_write: Option<(f64, bool)>,
    last_answer_s: f64,
    settling: Settling,
    /// Bytes that answered nothing.
    pub stale_bytes: u64,
    /// An answer that would make the board ready anew, waiting for the next to agree.
    candidate: Option<Positions>,
    /// Answers missed or read out of step: what the board did in between is unknown (a reset
    /// hidden by a write may have gone unseen).
    pub doubts: u64,
}

/// Two answers agree: the same channels on, each within [`AT_TARGET_DEG`].
fn agree(a: &Positions, b: &Positions) -> bool {
    a.iter().zip(b).all(|(x, y)| match (x, y) {
        (Some(x), Some(y)) => (x - y).abs() <= AT_TARGET_DEG,
        (None, None) => true,
        _ => false,
    })
}

impl Link {
    /// A link whose port opens at once.
    pub fn new(cfg: LinkConfig, last_sent_deg: Option<[f64; 3]>) -> Link {
        let deg_per_s = if cfg.kind == BoardKind::Maestro { cfg.max_deg_per_s } else { f64::INFINITY };
        Link {
            cfg,
            port: Port::Closed(f64::NEG_INFINITY),
            status: BoardStatus { problem: Some("opening the port".into()), last_sent_deg, ..BoardStatus::default() },
            deg_per_s,
            next_poll_s: 0.0,
            asked: VecDeque::new(),
            got: Vec::new(),
            confirmed_s: f64::NEG_INFINITY,
            missed: 0,
            round_trips: VecDeque::new(),
            ever_connected: false,
            line: Vec::new(),
            ascii_write: None,
            last_answer_s: 0.0,
            settling: Settling::default(),
            stale_bytes: 0,
            candidate: None,
            doubts: 0,
        }
    }

    /// How long a write may take to reach the board, s: the longest recent poll round trip.
    pub fn delay_s(&self) -> f64 {
        self.round_trips.iter().copied().fold(0.0, f64::max)
    }

    /// The port is open (the board may not have answered yet).
    pub fn port_open(&self) -> bool {
        self.port == Port::Open
    }

    /// The port opened at `now_s`: a Maestro gets its speed limits, then a poll at once.
    pub fn opened(&mut self, now_s: f64, ops: &mut Vec<BoardOp>) {
        self.port = Port::Open;
        self.status.reopened += u32::from(self.ever_connected);
        self.ever_connected = true;
        self.status.connected = false;
        self.status.sent_deg = None;
        self.status.problem = Some("waiting for the board's first answer".to_string());
        self.asked.clear();
        self.got.clear();
        self.candidate = None;
        self.missed = 0;
        self.line.clear();
        self.ascii_write = None;
        self.settling = Settling::default();
        self.last_answer_s = now_s;
        self.next_poll_s = now_s;
        // Nothing an earlier open left in the port is read as an answer.
        ops.push(BoardOp::ClearInput);
        if self.cfg.kind == BoardKind::Maestro {
            self.deg_per_s = self.cfg.max_deg_per_s;
            ops.push(BoardOp::Write { bytes: maestro_speed_limits(&self.cfg.cal, self.deg_per_s), targets_deg: None, received_s: None });
        }
        self.poll(now_s, ops);
    }

    /// The port would not open.
    pub fn open_failed(&mut self, now_s: f64, why: String) {
        self.port = Port::Closed(now_s + REOPEN_S);
        self.status.connected = false;
        self.status.problem = Some(why);
    }

    /// The port failed (a read or write error, or a board gone silent): closed, reopened later.
    pub fn lost(&mut self, now_s: f64, why: String, ops: &mut Vec<BoardOp>) {
        if self.port == Port::Open {
            ops.push(BoardOp::Close);
        }
        self.port = Port::Closed(now_s + REOPEN_S);
        self.status.connected = false;
        self.status.problem = Some(why);
        self.status.positions_deg = None;
        self.status.limits.clear();
        self.asked.clear();
        self.got.clear();
    }

    /// The bytes that ask a Maestro for its three positions, and the ask recorded.
    fn ask(&mut self, now_s: f64) -> Vec<u8> {
        self.asked.push_back((now_s, self.status.sent_deg.is_some(), self.status.generation));
        self.cfg.cal.channels().iter().flat_map(|c| [0x90, c.channel]).collect()
    }

    fn poll(&mut self, now_s: f64, ops: &mut Vec<BoardOp>) {
        self.next_poll_s = now_s + self.cfg.poll_s;
        let bytes = match self.cfg.kind {
            BoardKind::Maestro => self.ask(now_s),
            BoardKind::Ascii => b"P\n".to_vec(),
        };
        ops.push(BoardOp::Write { bytes, targets_deg: None, received_s: None });
    }

    /// The clock at `now_s`: open a closed port when due, give up on an unanswered poll, poll
    /// when due, and tell a silent ASCII board.
    pub fn tick(&mut self, now_s: f64, ops: &mut Vec<BoardOp>) {
        match self.port {
            Port::Closed(at) if now_s >= at => {
                self.port = Port::Opening;
                ops.push(BoardOp::Open);
                return;
            }
            Port::Open => {}
            _ => return,
        }
        if let Some(&(at, ..)) = self.asked.front() {
            if now_s - at < MAESTRO_ANSWER_S {
                return;
            }
            // The answers still owed are given up with it: a late one is not read as the next.
            self.asked.clear();
            self.got.clear();
            self.missed += 1;
            self.doubts += 1;
            if self.missed >= MAX_MISSED_POLLS {
                let why = format!("{}: read: the board did not answer {MAX_MISSED_POLLS} polls", self.cfg.path);
                self.lost(now_s, why, ops);
                return;
            }
            ops.push(BoardOp::ClearInput);
        }
        if now_s >= self.next_poll_s {
            if self.cfg.kind == BoardKind::Ascii && now_s - self.last_answer_s > ASCII_SILENCE_S {
                self.status.connected = false;
                self.status.problem = Some(format!(
                    "{}: the board has not answered for {:.1} s (is bridge/firmware/bridge_ascii on it?)",
                    self.cfg.path,
                    now_s - self.last_answer_s
                ));
            }
            self.poll(now_s, ops);
        }
    }

    /// Bytes the board sent, read at `now_s`.
    pub fn bytes(&mut self, now_s: f64, bytes: &[u8]) {
        if self.port != Port::Open {
            self.stale_bytes += bytes.len() as u64;
            return;
        }
        match self.cfg.kind {
            BoardKind::Maestro => self.maestro_bytes(now_s, bytes),
            BoardKind::Ascii => {
                for &b in bytes {
                    if b == b'\n' {
                        let line = String::from_utf8_lossy(&self.line).to_string();
                        self.line.clear();
                        if let Some(a) = parse_ascii_answer(&line) {
                            self.ascii_answer(now_s, a);
                        } else {
                            self.stale_bytes += line.len() as u64 + 1;
                        }
                    } else if self.line.len() < 256 {
                        self.line.push(b);
                    }
                }
            }
        }
    }

    fn maestro_bytes(&mut self, now_s: f64, mut bytes: &[u8]) {
        while !bytes.is_empty() {
            let Some(&(at, sent, generation)) = self.asked.front() else {
                self.stale_bytes += bytes.len() as u64;
                return;
            };
            let take = (6 - self.got.len()).min(bytes.len());
            self.got.extend_from_slice(&bytes[..take]);
            bytes = &bytes[take..];
            if self.got.len() == 6 {
                self.asked.pop_front();
                let b = std::mem::take(&mut self.got);
                let sent = sent && generation == self.status.generation;
                self.maestro_answer(now_s, at, sent, &b);
            }
        }
    }

    /// A Maestro's answer can be what the board holds: every channel on is near where it was
    /// sent, or near where it last was (a servo held short), as far as it can have moved.
    fn plausible(&self, pos: &Positions, now_s: f64) -> bool {
        let (Some(sent), true) = (self.status.sent_deg, self.status.connected) else { return true };
        let last = self.status.positions_deg;
        let lag = self.deg_per_s * 0.3 + 1.0;
        let moved = self.deg_per_s * (now_s - self.last_answer_s).max(0.0) + 1.0;
        (0..3).all(|i| match pos[i] {
            None => true,
            Some(p) => (p - sent[i]).abs() <= lag || last.and_then(|l| l[i]).is_some_and(|l| (p - l).abs() <= moved),
        })
    }

    /// A Maestro's six answer bytes to the poll asked at `at`, with targets written by then or
    /// not (`sent`).
    fn maestro_answer(&mut self, now_s: f64, at: f64, sent: bool, b: &[u8]) {
        self.missed = 0;
        self.round_trips.push_back(now_s - at);
        if self.round_trips.len() > DELAY_POLLS {
            self.round_trips.pop_front();
        }
        let ch = self.cfg.cal.channels();
        let q = [0, 1, 2].map(|i| u16::from_le_bytes([b[2 * i], b[2 * i + 1]]));
        if q.iter().any(|&q| q > MAESTRO_MAX_Q) {
            // Out of step: no Maestro sends such a pulse. Start afresh at the next poll.
            self.asked.clear();
            self.got.clear();
            self.stale_bytes += 6;
            self.doubts += 1;
            return;
        }
        let pos: Positions = [0, 1, 2].map(|i| (q[i] != 0).then(|| ch[i].angle_deg(q[i] as f64 / 4.0)));
        if !self.plausible(&pos, now_s) {
            // Out of step too: a channel on far from both where it was sent and where it was.
            self.asked.clear();
            self.got.clear();
            self.stale_bytes += 6;
            self.doubts += 1;
            return;
        }
        let generation = self.status.generation;
        self.answered(pos, sent, now_s);
        self.last_answer_s = now_s;
        // Found as it was left: not ready anew, and no reset waiting to be agreed.
        if self.status.generation == generation && self.candidate.is_none() && self.status.connected {
            self.confirmed_s = self.confirmed_s.max(at);
        }
    }

    fn ascii_answer(&mut self, now_s: f64, a: AsciiAnswer) {
        let late_ready = self.ascii_write.is_some_and(|(at, acked)| !acked && now_s - at < ASCII_LATE_READY_S);
        if a == AsciiAnswer::Ready && late_ready {
            // Unheard: it neither resets the board nor brings a silent one back.
            return;
        }
        self.last_answer_s = now_s;
        match a {
            AsciiAnswer::Positions(pos) => {
                if let Some((_, acked)) = self.ascii_write.as_mut() {
                    *acked = true;
                }
                let generation = self.status.generation;
                self.answered(pos.map(Some), true, now_s);
                // An answer to a line sent a poll period ago at most.
                if self.status.generation == generation && self.status.connected {
                    self.confirmed_s = self.confirmed_s.max(now_s - self.cfg.poll_s);
                }
            }
            AsciiAnswer::Ready => self.answered([None; 3], true, now_s),
            AsciiAnswer::Refused(e) => {
                self.status.refusal = Some(e);
                if !self.status.connected {
                    let pos = self.status.positions_deg.unwrap_or([None; 3]);
                    self.answered(pos, true, now_s);
                }
            }
        }
    }

    /// The board answered with `pos`: it is there. At its first answer since the port opened
    /// it is ready anew, and so it is when a channel written to before the question (`sent`)
    /// reports off again.
    fn answered(&mut self, pos: Positions, sent: bool, now_s: f64) {
        let s = &mut self.status;
        let reset = s.connected && sent && s.sent_deg.is_some() && pos.iter().any(Option::is_none);
        if !s.connected || reset {
            // A Maestro's answer read out of step (a stray byte) is garbage: the board is taken
            // as ready anew from what it reports only once two answers in a row agree. A reset
            // with every channel off is taken at once (the next write would hide it, and it
            // only asks for a first move to the last targets); one with a channel still on
            // needs the second answer, since the first move keeps that channel where it says.
            let all_off = pos.iter().all(Option::is_none);
            let agreed = (reset && all_off) || self.cfg.kind != BoardKind::Maestro || self.candidate.is_some_and(|c| agree(&c, &pos));
            self.candidate = Some(pos);
            if !agreed {
                return;
            }
            self.candidate = None;
            s.connected = true;
            s.problem = None;
            s.generation += 1;
            s.sent_deg = None;
        } else {
            self.candidate = None;
        }
        s.positions_deg = Some(pos);
        s.limits = self.settling.limits(&self.cfg.cal, &pos, now_s);
    }

    /// Write `targets_deg` (Servo1, Servo2, Servo3) at `now_s` under the rate limit
    /// `deg_per_s` (a Maestro gets it as its speed limits first). Nothing when
    /// the board is not connected.
    pub fn write(&mut self, now_s: f64, targets_deg: [f64; 3], deg_per_s: f64, received_s: Option<f64>, ops: &mut Vec<BoardOp>) -> bool {
        if self.port != Port::Open || !self.status.connected {
            return false;
        }
        let mut bytes = Vec::new();
        if self.cfg.kind == BoardKind::Maestro {
            // Before every write, the positions asked for (the answer shows the board as the
            // write found it: a reset that the write's targets would hide is seen), and the
            // speed limits (a reset board has lost them).
            bytes.extend(self.ask(now_s));
            bytes.extend(maestro_speed_limits(&self.cfg.cal, deg_per_s));
            self.deg_per_s = deg_per_s;
        }
        bytes.extend(encode_targets(&self.cfg.kind, &self.cfg.cal, targets_deg));
        if self.cfg.kind == BoardKind::Ascii {
            self.ascii_write = Some((now_s, false));
        }
        let s = &mut self.status;
        s.sent_deg = Some(targets_deg);
        s.last_sent_deg = Some(targets_deg);
        s.writes += 1;
        self.settling.wrote(targets_deg, s.positions_deg, self.deg_per_s, now_s);
        ops.push(BoardOp::Write { bytes, targets_deg: Some(targets_deg), received_s });
        true
    }
}
