//! The servo boards: their byte protocols, the angle-to-pulse calibration, and the thread that
//! owns the serial port (writes targets as they come, polls the board's positions, reports a
//! vanished port and reopens it when it returns).
//!
//! - **Pololu Maestro, compact protocol**: Set Target `0x84, channel, low 7 bits, high 7 bits`
//!   of the pulse width in quarter-microseconds; Get Position `0x90, channel`, answered by two
//!   bytes (little endian, quarter-microseconds).
//! - **ASCII lines** (`bridge/firmware/`): the bridge writes `T <servo1> <servo2> <servo3>\n`
//!   in degrees and polls with `P\n`; the board answers each with `A <servo1> <servo2>
//!   <servo3>\n`, what it wrote (`R\n` before its first target, `E <why>\n` for a refusal).
//! - A Maestro gets Set Speed `0x87, channel, low 7 bits, high 7 bits` (0.25 us per 10 ms) at
//!   every open: the rate limit enforced by the board itself, for every move but the first
//!   after power-up (a channel that is off reports position 0, and jumps to its first target).
//! - A channel the board holds away from its target once the move should have ended (a
//!   Maestro's channel limits, 992-2000 us from the factory, clamp targets silently) is
//!   reported as a [`BoardLimit`].

use serde::Deserialize;
use std::io::Write;
use std::path::Path;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Which board, on which port (`--rig maestro:PORT|ascii:PORT`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BoardKind {
    /// A Pololu Maestro.
    Maestro,
    /// The ASCII line protocol.
    Ascii,
}

/// One servo's channel and its linear angle-to-pulse map.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    /// The board's channel number.
    pub channel: u8,
    /// Two angles, deg ...
    pub deg: [f64; 2],
    /// ... and the pulse widths that give them, us.
    pub us: [f64; 2],
}

impl Channel {
    /// The pulse width for `deg`, us, kept within the two calibrated widths.
    pub fn pulse_us(&self, deg: f64) -> f64 {
        let f = (deg - self.deg[0]) / (self.deg[1] - self.deg[0]);
        let us = self.us[0] + f * (self.us[1] - self.us[0]);
        us.clamp(self.us[0].min(self.us[1]), self.us[0].max(self.us[1]))
    }
    /// The angle of a pulse width, deg.
    pub fn angle_deg(&self, us: f64) -> f64 {
        self.deg[0] + (us - self.us[0]) / (self.us[1] - self.us[0]) * (self.deg[1] - self.deg[0])
    }
}

/// The calibration file (`--calibration FILE`, JSON): a [`Channel`] per servo.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Servo1.
    pub servo1: Channel,
    /// Servo2.
    pub servo2: Channel,
    /// Servo3.
    pub servo3: Channel,
}

impl Default for Calibration {
    /// Channels 0-2. Servo1 and Servo2 are 270 deg servos on 500-2500 us, of which their
    /// 260 deg ranges use 574-2426 us; Servo3 is a 180 deg servo (11.1 us per deg) whose
    /// 0-88 deg are 1500-2478 us.
    fn default() -> Self {
        Calibration {
            servo1: Channel { channel: 0, deg: [-175.0, 85.0], us: [574.1, 2425.9] },
            servo2: Channel { channel: 1, deg: [5.0, 265.0], us: [574.1, 2425.9] },
            servo3: Channel { channel: 2, deg: [0.0, 88.0], us: [1500.0, 1500.0 + 88.0 * 2000.0 / 180.0] },
        }
    }
}

impl Calibration {
    /// Read a calibration file; an error names the file, line and field.
    pub fn load(path: &Path) -> Result<Calibration, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let c: Calibration = serde_json::from_str(&text).map_err(|e| format!("{}:{}: {e}", path.display(), e.line()))?;
        let chans = [c.servo1.channel, c.servo2.channel, c.servo3.channel];
        if chans.iter().any(|&k| k > 23) || chans[0] == chans[1] || chans[1] == chans[2] || chans[0] == chans[2] {
            return Err(format!("{}: the channels must be three different numbers from 0 to 23 (a Maestro has at most 24), got {chans:?}", path.display()));
        }
        for (name, ch) in [("servo1", &c.servo1), ("servo2", &c.servo2), ("servo3", &c.servo3)] {
            if ch.deg[0] == ch.deg[1] || ch.us[0] == ch.us[1] || ch.us.iter().any(|u| !(400.0..=2600.0).contains(u)) {
                return Err(format!("{}: {name}: needs two different angles and two different pulse widths within 400-2600 us", path.display()));
            }
        }
        Ok(c)
    }

    /// The channels in servo order.
    pub fn channels(&self) -> [&Channel; 3] {
        [&self.servo1, &self.servo2, &self.servo3]
    }
}

/// The Maestro's Set Target for `channel` at `quarter_us`.
pub fn maestro_set_target(channel: u8, quarter_us: u16) -> [u8; 4] {
    [0x84, channel, (quarter_us & 0x7f) as u8, ((quarter_us >> 7) & 0x7f) as u8]
}

/// The bytes that set all three servos to `targets_deg` (Servo1, Servo2, Servo3).
pub fn encode_targets(kind: &BoardKind, cal: &Calibration, targets_deg: [f64; 3]) -> Vec<u8> {
    match kind {
        BoardKind::Maestro => {
            cal.channels().iter().zip(targets_deg).flat_map(|(ch, d)| maestro_set_target(ch.channel, (ch.pulse_us(d) * 4.0).round() as u16)).collect()
        }
        BoardKind::Ascii => format!("T {:.2} {:.2} {:.2}\n", targets_deg[0], targets_deg[1], targets_deg[2]).into_bytes(),
    }
}

/// What the board reports: each servo's position, deg; `None` for a channel that is off (a
/// Maestro reports 0 before a channel's first target, an ASCII board `R`).
pub type Positions = [Option<f64>; 3];

/// A Maestro's channel limits as they leave the factory, us: targets outside are clamped to
/// them without a word.
pub const MAESTRO_FACTORY_US: (f64, f64) = (992.0, 2000.0);

pub use catheter_wire::BoardLimit;

/// The board's side as the bridge sees it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoardStatus {
    /// The port is open and the board has answered a poll since.
    pub connected: bool,
    /// Why not, when not.
    pub problem: Option<String>,
    /// The positions it reported last, deg.
    pub positions_deg: Option<Positions>,
    /// The targets last written to the board since the port was (re)opened (Servo1, Servo2,
    /// Servo3), deg: what the servos hold. A board that answers its first poll with every
    /// channel on holds the positions it reports.
    pub sent_deg: Option<[f64; 3]>,
    /// The last targets ever written (this run, or an earlier one's state file), deg: where
    /// the servos most likely rest when the board comes back with its channels off.
    pub last_sent_deg: Option<[f64; 3]>,
    /// Times the port was reopened after it had been lost.
    pub reopened: u32,
    /// Writes of targets to the board.
    pub writes: u64,
    /// The board's last refusal (an ASCII board's `E` line).
    pub refusal: Option<String>,
    /// Servos held away from their targets ([`BoardLimit`]).
    pub limits: Vec<BoardLimit>,
    /// Counts the times the board became ready anew: its first answer after the port opened,
    /// or a reset seen while the port stayed open (a channel written to reports off again).
    /// The safety logic starts again from what the board reports at each.
    pub generation: u64,
}

/// Something for the board thread to write.
#[derive(Clone, Copy, Debug)]
pub struct Write3 {
    /// Servo1, Servo2, Servo3, deg.
    pub targets_deg: [f64; 3],
    /// When the command behind it arrived (for the latency figure), if a command.
    pub received: Option<Instant>,
    /// The [`BoardStatus::generation`] it was decided for: a write for an earlier one (a board
    /// since reset or reopened) is dropped, never sent.
    pub generation: u64,
    /// The rate limit in force, deg/s: a Maestro gets it as its speed limit before the
    /// targets when it changes (data collection raises it; see `Safety::set_collecting`).
    pub max_deg_per_s: f64,
}

/// Command latencies, websocket receipt to the bytes written and flushed, us: the latest
/// [`Latencies::MAX`] of them.
#[derive(Debug, Default)]
pub struct Latencies {
    samples_us: Vec<u32>,
    next: usize,
    count: u64,
}

impl Latencies {
    /// Keep this many.
    pub const MAX: usize = 100_000;
    /// Record one.
    pub fn push(&mut self, d: Duration) {
        let v = d.as_micros().min(u32::MAX as u128) as u32;
        if self.samples_us.len() < Self::MAX {
            self.samples_us.push(v);
        } else {
            self.samples_us[self.next] = v;
            self.next = (self.next + 1) % Self::MAX;
        }
        self.count += 1;
    }
    /// The samples kept, and how many were recorded in all.
    pub fn snapshot(&self) -> (Vec<u32>, u64) {
        (self.samples_us.clone(), self.count)
    }
}

/// (count, p50, p99, max) of latency samples, us.
pub fn latency_summary(mut v: Vec<u32>) -> (usize, u32, u32, u32) {
    v.sort_unstable();
    let q = |f: f64| v.get(((v.len() as f64 - 1.0) * f).round() as usize).copied().unwrap_or(0);
    (v.len(), q(0.5), q(0.99), v.last().copied().unwrap_or(0))
}

/// What an ASCII board said in one line.
#[derive(Clone, Debug, PartialEq)]
pub enum AsciiAnswer {
    /// `A s1 s2 s3`: the positions written, deg.
    Positions([f64; 3]),
    /// `R`: ready, nothing written yet.
    Ready,
    /// `E text`: a refusal.
    Refused(String),
}

/// Parse one line from an ASCII board.
pub fn parse_ascii_answer(line: &str) -> Option<AsciiAnswer> {
    let line = line.trim();
    let mut it = line.split_whitespace();
    match it.next()? {
        "A" => {
            let v: Vec<f64> = it.map(|x| x.parse::<f64>()).collect::<Result<_, _>>().ok()?;
            (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| AsciiAnswer::Positions([v[0], v[1], v[2]]))
        }
        "R" => Some(AsciiAnswer::Ready),
        "E" => Some(AsciiAnswer::Refused(line[1..].trim().to_string())),
        _ => None,
    }
}

/// The Maestro's Set Speed for `channel`: at most `units` quarter-microseconds per 10 ms.
pub fn maestro_set_speed(channel: u8, units: u16) -> [u8; 4] {
    [0x87, channel, (units & 0x7f) as u8, ((units >> 7) & 0x7f) as u8]
}

/// The Set Speed commands that hold each servo to `max_deg_per_s` in the board itself, so
/// that no write can move a servo faster (whatever reaches the board, and when).
pub fn maestro_speed_limits(cal: &Calibration, max_deg_per_s: f64) -> Vec<u8> {
    cal.channels()
        .iter()
        .flat_map(|ch| {
            let us_per_deg = ((ch.us[1] - ch.us[0]) / (ch.deg[1] - ch.deg[0])).abs();
            // Units of 0.25 us per 10 ms; at least 1 (0 would mean unlimited).
            let units = (max_deg_per_s * us_per_deg * 4.0 / 100.0).floor().max(1.0) as u16;
            maestro_set_speed(ch.channel, units)
        })
        .collect()
}

fn open(path: &str) -> Result<Box<dyn serialport::SerialPort>, String> {
    serialport::new(path, 115_200).timeout(Duration::from_millis(20)).open().map_err(|e| format!("{path}: {e}"))
}

/// Read the Maestro's three positions (0, a channel that is off, is `None`).
fn maestro_positions(port: &mut dyn serialport::SerialPort, cal: &Calibration) -> std::io::Result<Positions> {
    let ch = cal.channels();
    port.write_all(&[0x90, ch[0].channel, 0x90, ch[1].channel, 0x90, ch[2].channel])?;
    let mut b = [0u8; 6];
    port.read_exact(&mut b)?;
    Ok([0, 1, 2].map(|i| {
        let q = u16::from_le_bytes([b[2 * i], b[2 * i + 1]]);
        (q != 0).then(|| ch[i].angle_deg(q as f64 / 4.0))
    }))
}

/// The calibrated pulse widths a servo's range of angles needs, us (lowest, highest).
pub fn pulse_range_us(ch: &Channel, range_deg: (f64, f64)) -> (f64, f64) {
    let (a, b) = (ch.pulse_us(range_deg.0), ch.pulse_us(range_deg.1));
    (a.min(b), a.max(b))
}

/// For a Maestro left at its factory channel limits: each servo whose range (Servo1, Servo2,
/// Servo3, deg) needs pulses outside them, as a line for the user.
pub fn outside_factory_limits(cal: &Calibration, ranges_deg: [(f64, f64); 3]) -> Vec<String> {
    let (lo, hi) = MAESTRO_FACTORY_US;
    cal.channels()
        .iter()
        .zip(ranges_deg)
        .enumerate()
        .filter_map(|(i, (ch, r))| {
            let (a, b) = pulse_range_us(ch, r);
            (a < lo - 0.5 || b > hi + 0.5).then(|| format!("servo{} (channel {}) needs {a:.0}-{b:.0} us for {:.0}..{:.0} deg", i + 1, ch.channel, r.0, r.1))
        })
        .collect()
}

/// An ASCII board that has not answered for this long is shown disconnected.
const ASCII_SILENCE: Duration = Duration::from_millis(500);

/// Polls a Maestro may miss in a row (20 ms each) before it counts as gone.
const MAX_MISSED_POLLS: u32 = 3;

/// A servo is at its target when the board reports it within this, deg (a quarter
/// microsecond is 0.035 deg on the default calibration).
pub const AT_TARGET_DEG: f64 = 0.5;

/// After the time a move needs at the board's speed limit, this long more before a servo away
/// from its target is a [`BoardLimit`] (a poll period and the board's own lag).
const SETTLE_MARGIN: Duration = Duration::from_millis(300);

/// What the board thread is started with.
#[derive(Clone, Debug)]
pub struct BoardConfig {
    /// The board's protocol.
    pub kind: BoardKind,
    /// Its serial port.
    pub path: String,
    /// The angle-to-pulse calibration.
    pub cal: Calibration,
    /// Poll the board's positions this often.
    pub poll: Duration,
    /// The rate limit, deg/s: a Maestro's speed limit, and how long a move takes.
    pub max_deg_per_s: f64,
    /// Keep the last targets written here ([`crate::last_targets`]).
    pub state_file: Option<std::path::PathBuf>,
}

/// The servos' moves in progress, to tell a move still under way from a board that holds a
/// servo short ([`BoardLimit`]).
#[derive(Default)]
struct Settling {
    /// Per servo: the target, and when the move should have ended.
    due: [Option<(f64, Instant)>; 3],
}

impl Settling {
    /// Targets were written at `now`, with the servos last reported at `from`.
    fn wrote(&mut self, targets_deg: [f64; 3], from: Option<Positions>, deg_per_s: f64, now: Instant) {
        for i in 0..3 {
            // From a channel that was off, the board jumps.
            let moving_s = from.and_then(|p| p[i]).map_or(0.0, |p| (targets_deg[i] - p).abs() / deg_per_s);
            self.due[i] = Some((targets_deg[i], now + Duration::from_secs_f64(moving_s.min(60.0)) + SETTLE_MARGIN));
        }
    }

    /// The servos held away from their targets at `now`, by what the board reports.
    fn limits(&self, cal: &Calibration, pos: &Positions, now: Instant) -> Vec<BoardLimit> {
        let ch = cal.channels();
        (0..3)
            .filter_map(|i| {
                let (t, due) = self.due[i]?;
                let p = pos[i]?;
                (now >= due && (p - t).abs() > AT_TARGET_DEG).then_some(BoardLimit { servo: i as u8 + 1, channel: ch[i].channel, target_deg: t, actual_deg: p })
            })
            .collect()
    }
}

/// The board thread: owns the port, writes what arrives on `rx`, polls the board every
/// `cfg.poll` (Get Position on a Maestro, `P` on an ASCII board: the polls also keep a board's
/// own serial timeout from firing while the bridge lives), and on an I/O error (or an ASCII
/// board silent for 0.5 s) shows the board disconnected and reopens the port every 250 ms.
///
/// A Maestro gets its per-channel speed limit at every open. Nothing else is written at an
/// open: the board counts as connected once it has answered a poll, and the server's safety
/// logic then starts from what it reports (a channel that is off needs a confirmed first
/// move). A write decided for an earlier [`BoardStatus::generation`], or arriving before the
/// board's first answer, is dropped. Every target written is kept in `cfg.state_file`. Ends
/// when `rx` closes.
pub fn run(cfg: BoardConfig, rx: Receiver<Write3>, status: Arc<Mutex<BoardStatus>>, lat: Arc<Mutex<Latencies>>) {
    let BoardConfig { kind, path, cal, poll, max_deg_per_s, state_file } = cfg;
    // An ASCII board writes its targets at once.
    let mut deg_per_s = if kind == BoardKind::Maestro { max_deg_per_s } else { f64::INFINITY };
    let mut port: Option<Box<dyn serialport::SerialPort>> = None;
    let mut next_poll = Instant::now();
    let mut next_open = Instant::now();
    let mut last_answer = Instant::now();
    let mut ever_connected = false;
    let mut line = Vec::<u8>::new();
    let mut settling = Settling::default();
    let mut missed = 0;
    // An ASCII board answers a `T` with `A`: an `R` read after a write but before that `A`,
    // and soon after the write, answers a poll sent before it (late, under load) and says
    // nothing about a reset.
    let mut ascii = AsciiWrite::default();
    let lost = |port: &mut Option<Box<dyn serialport::SerialPort>>, e: String| {
        *port = None;
        let mut s = status.lock().unwrap();
        s.connected = false;
        s.problem = Some(e);
        s.positions_deg = None;
        s.limits.clear();
    };
    loop {
        if port.is_none() && Instant::now() >= next_open {
            next_open = Instant::now() + Duration::from_millis(250);
            match open(&path) {
                Ok(mut p) => {
                    let first = if kind == BoardKind::Maestro { maestro_speed_limits(&cal, max_deg_per_s) } else { Vec::new() };
                    if kind == BoardKind::Maestro {
                        deg_per_s = max_deg_per_s;
                    }
                    // Nothing decided before this open reaches the board; nor a late answer
                    // that an earlier open left in the port.
                    while rx.try_recv().is_ok() {}
                    let _ = p.clear(serialport::ClearBuffer::Input);
                    missed = 0;
                    ascii = AsciiWrite::default();
                    line.clear();
                    if p.write_all(&first).and_then(|_| p.flush()).is_ok() {
                        let mut s = status.lock().unwrap();
                        s.reopened += u32::from(ever_connected);
                        ever_connected = true;
                        s.connected = false;
                        s.sent_deg = None;
                        s.problem = Some("waiting for the board's first answer".to_string());
                        last_answer = Instant::now();
                        settling = Settling::default();
                        // Poll at once: the board counts as there once it has said what it holds.
                        next_poll = Instant::now();
                        port = Some(p);
                    }
                }
                Err(e) => {
                    let mut s = status.lock().unwrap();
                    s.connected = false;
                    s.problem = Some(e);
                }
            }
        }
        let wait = next_poll.saturating_duration_since(Instant::now()).min(Duration::from_millis(250));
        match rx.recv_timeout(wait) {
            Ok(w) => {
                let current = {
                    let s = status.lock().unwrap();
                    s.connected && s.generation == w.generation
                };
                if let (Some(p), true) = (port.as_mut(), current) {
                    let mut bytes = Vec::new();
                    let speed_changed = kind == BoardKind::Maestro && w.max_deg_per_s != deg_per_s;
                    if speed_changed {
                        bytes.extend(maestro_speed_limits(&cal, w.max_deg_per_s));
                    }
                    bytes.extend(encode_targets(&kind, &cal, w.targets_deg));
                    match p.write_all(&bytes).and_then(|_| p.flush()) {
                        Ok(()) => {
                            ascii.wrote(Instant::now());
                            if speed_changed {
                                deg_per_s = w.max_deg_per_s;
                            }
                            let mut s = status.lock().unwrap();
                            s.sent_deg = Some(w.targets_deg);
                            s.last_sent_deg = Some(w.targets_deg);
                            s.writes += 1;
                            settling.wrote(w.targets_deg, s.positions_deg, deg_per_s, Instant::now());
                            drop(s);
                            // The latency is to the bytes flushed, not to the state file.
                            if let Some(r) = w.received {
                                lat.lock().unwrap().push(r.elapsed());
                            }
                            if let Some(f) = &state_file {
                                if let Err(e) = crate::last_targets::save(f, w.targets_deg, &path) {
                                    eprintln!("bridge: warning: cannot keep the last targets in {}: {e}", f.display());
                                }
                            }
                        }
                        Err(e) => lost(&mut port, format!("{path}: write: {e}")),
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        if Instant::now() >= next_poll {
            next_poll = Instant::now() + poll;
            let Some(p) = port.as_mut() else { continue };
            match kind {
                BoardKind::Maestro => match maestro_positions(p.as_mut(), &cal) {
                    Ok(pos) => {
                        missed = 0;
                        let mut s = status.lock().unwrap();
                        answered(&mut s, pos);
                        s.limits = settling.limits(&cal, &pos, Instant::now());
                    }
                    // A late answer is dropped with the port's input; a Maestro that misses
                    // several polls in a row has gone.
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut && missed + 1 < MAX_MISSED_POLLS => {
                        missed += 1;
                        let _ = p.clear(serialport::ClearBuffer::Input);
                    }
                    Err(e) => lost(&mut port, format!("{path}: read: {e}")),
                },
                BoardKind::Ascii => {
                    let asked = p.write_all(b"P\n").and_then(|_| p.flush());
                    match asked.and_then(|_| read_ascii(p.as_mut(), &mut line)) {
                        Ok(answers) => {
                            let now = Instant::now();
                            let mut s = status.lock().unwrap();
                            // Whether the board said anything but a late `R`, which is dropped as
                            // unheard: it neither resets the board nor brings a silent one back.
                            let mut heard = false;
                            for a in &answers {
                                if matches!(a, AsciiAnswer::Ready) && ascii.late_ready(now) {
                                    continue;
                                }
                                heard = true;
                                match a {
                                    AsciiAnswer::Positions(pos) => {
                                        ascii.acked = true;
                                        answered(&mut s, pos.map(Some));
                                        s.limits = settling.limits(&cal, &pos.map(Some), Instant::now());
                                    }
                                    AsciiAnswer::Ready => answered(&mut s, [None; 3]),
                                    AsciiAnswer::Refused(e) => s.refusal = Some(e.clone()),
                                }
                            }
                            if heard {
                                last_answer = Instant::now();
                                if !s.connected {
                                    let pos = s.positions_deg.unwrap_or([None; 3]);
                                    answered(&mut s, pos);
                                }
                            } else if last_answer.elapsed() > ASCII_SILENCE {
                                s.connected = false;
                                s.problem = Some(format!(
                                    "{path}: the board has not answered for {:.1} s (is bridge/firmware/bridge_ascii on it?)",
                                    last_answer.elapsed().as_secs_f64()
                                ));
                            }
                        }
                        Err(e) => lost(&mut port, format!("{path}: {e}")),
                    }
                }
            }
        }
    }
}

/// An `R` from an ASCII board this soon after a write, before the write's `A`, answers a poll
/// sent before the write; later, or after the `A`, it means the board was reset.
const ASCII_LATE_READY: Duration = Duration::from_millis(300);

/// The last write to an ASCII board, and whether an `A` has been read since.
#[derive(Default)]
struct AsciiWrite {
    at: Option<Instant>,
    acked: bool,
}

impl AsciiWrite {
    /// Targets were written at `now`.
    fn wrote(&mut self, now: Instant) {
        self.at = Some(now);
        self.acked = false;
    }

    /// An `R` read at `now` is a late answer to a poll from before the last write.
    fn late_ready(&self, now: Instant) -> bool {
        self.at.is_some_and(|at| !self.acked && now.duration_since(at) < ASCII_LATE_READY)
    }
}

/// The board answered a poll with `pos`: it is there. At its first answer since the port
/// opened it is ready anew (a new generation), and so it is when a channel written to since
/// reports off again (the board was reset while the port stayed open): it holds nothing then.
fn answered(s: &mut BoardStatus, pos: Positions) {
    let reset = s.connected && s.sent_deg.is_some() && pos.iter().any(Option::is_none);
    if !s.connected || reset {
        s.connected = true;
        s.problem = None;
        s.generation += 1;
        s.sent_deg = None;
    }
    s.positions_deg = Some(pos);
}

/// Read what an ASCII board has sent; the answers it holds.
fn read_ascii(p: &mut dyn serialport::SerialPort, line: &mut Vec<u8>) -> std::io::Result<Vec<AsciiAnswer>> {
    let n = p.bytes_to_read().map_err(std::io::Error::other)? as usize;
    let mut out = Vec::new();
    if n == 0 {
        return Ok(out);
    }
    let mut buf = vec![0u8; n.min(4096)];
    let k = p.read(&mut buf)?;
    for &b in &buf[..k] {
        if b == b'\n' {
            out.extend(parse_ascii_answer(&String::from_utf8_lossy(line)));
            line.clear();
        } else if line.len() < 256 {
            line.push(b);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maestro_bytes_and_calibration() {
        // 1500 us = 6000 quarter-us = 0x1770: low 7 bits 0x70, high 0x2e.
        assert_eq!(maestro_set_target(5, 6000), [0x84, 5, 0x70, 0x2e]);
        let c = Calibration::default();
        assert_eq!(c.servo1.pulse_us(-175.0), 574.1);
        assert!((c.servo1.angle_deg(c.servo1.pulse_us(-40.0)) + 40.0).abs() < 1e-9);
        assert_eq!(c.servo3.pulse_us(200.0), c.servo3.us[1]);
        let b = encode_targets(&BoardKind::Maestro, &c, [-45.0, 135.0, 0.0]);
        assert_eq!(b.len(), 12);
        assert_eq!(&b[8..], &maestro_set_target(2, 6000));
        assert_eq!(encode_targets(&BoardKind::Ascii, &c, [-45.0, 135.0, 1.234]), b"T -45.00 135.00 1.23\n");
        assert_eq!(parse_ascii_answer("A -45 135 1.5\r"), Some(AsciiAnswer::Positions([-45.0, 135.0, 1.5])));
        assert_eq!(parse_ascii_answer("A 1 2"), None);
        assert_eq!(parse_ascii_answer("E line too long"), Some(AsciiAnswer::Refused("line too long".into())));
        // 5 deg per 100 ms: Servo1 at 7.12 us per deg is 14 units of 0.25 us per 10 ms.
        let sp = maestro_speed_limits(&c, 50.0);
        assert_eq!(&sp[..4], &maestro_set_speed(0, 14));
        assert_eq!(&sp[8..], &maestro_set_speed(2, 22));
    }
}
