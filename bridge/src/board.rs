//! The servo boards: their byte protocols, the angle-to-pulse calibration, and the thread that
//! owns the serial port ([`Pump`]: it opens, writes, clears and reads as the hub says; the
//! hub's `link` decides when to poll, what the answers mean and when the board is gone).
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

use crate::hub::link::BoardOp;
use crate::hub::BoardEvent;
use serde::Deserialize;
use std::io::{Read, Write};
use std::path::Path;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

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

/// A servo is at its target when the board reports it within this, deg (a quarter
/// microsecond is 0.035 deg on the default calibration).
pub const AT_TARGET_DEG: f64 = 0.5;

/// The board thread: owns the serial port and does what the hub says ([`BoardOp`]), handing
/// back what happened ([`BoardEvent`]): opened or not, the bytes read, a write flushed, the
/// port lost. It decides nothing (the hub's [`crate::hub::link`] does); it keeps every target
/// written in its state file ([`crate::last_targets`]).
pub struct Pump {
    /// The serial port.
    pub path: String,
    /// Keep the last targets written here.
    pub state_file: Option<std::path::PathBuf>,
}

impl Pump {
    /// Serve `ops` until they close or `to` returns false.
    pub fn run(self, ops: Receiver<BoardOp>, to: impl Fn(BoardEvent) -> bool) {
        let mut port: Option<Box<dyn serialport::SerialPort>> = None;
        let mut buf = vec![0u8; 4096];
        loop {
            // Wait briefly for an op, then read what the board sent.
            let wait = Duration::from_millis(if port.is_some() { 1 } else { 20 });
            match ops.recv_timeout(wait) {
                Ok(op) => {
                    if !self.op(op, &mut port, &to) {
                        return;
                    }
                    while let Ok(op) = ops.try_recv() {
                        if !self.op(op, &mut port, &to) {
                            return;
                        }
                    }
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return,
            }
            let Some(p) = port.as_mut() else { continue };
            let read = p.bytes_to_read().map_err(std::io::Error::other).and_then(|n| if n == 0 { Ok(0) } else { p.read(&mut buf[..(n as usize).min(4096)]) });
            let event = match read {
                Ok(0) => continue,
                Ok(k) => BoardEvent::Bytes(buf[..k].to_vec()),
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(e) => {
                    port = None;
                    BoardEvent::Lost(format!("{}: read: {e}", self.path))
                }
            };
            if !to(event) {
                return;
            }
        }
    }

    /// Carry out one op; false when the hub has gone.
    fn op(&self, op: BoardOp, port: &mut Option<Box<dyn serialport::SerialPort>>, to: &impl Fn(BoardEvent) -> bool) -> bool {
        let event = match op {
            BoardOp::Open => match serialport::new(&self.path, 115_200).timeout(Duration::from_millis(20)).open() {
                Ok(p) => {
                    *port = Some(p);
                    BoardEvent::Opened
                }
                Err(e) => BoardEvent::OpenFailed(format!("{}: {e}", self.path)),
            },
            BoardOp::Close => {
                *port = None;
                return true;
            }
            BoardOp::ClearInput => {
                if let Some(p) = port.as_mut() {
                    let _ = p.clear(serialport::ClearBuffer::Input);
                }
                return true;
            }
            BoardOp::Write { bytes, targets_deg, received_s } => {
                let Some(p) = port.as_mut() else { return true };
                match p.write_all(&bytes).and_then(|_| p.flush()) {
                    Ok(()) => {
                        if let (Some(f), Some(t)) = (&self.state_file, targets_deg) {
                            if let Err(e) = crate::last_targets::save(f, t, &self.path) {
                                eprintln!("bridge: warning: cannot keep the last targets in {}: {e}", f.display());
                            }
                        }
                        BoardEvent::Flushed(received_s)
                    }
                    Err(e) => {
                        *port = None;
                        BoardEvent::Lost(format!("{}: write: {e}", self.path))
                    }
                }
            }
        };
        to(event)
    }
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
