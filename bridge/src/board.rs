//! The servo boards: their byte protocols, the angle-to-pulse calibration, and the thread that
//! owns the serial port (writes targets as they come, polls the board's positions, reports a
//! vanished port and reopens it when it returns).
//!
//! - **Pololu Maestro, compact protocol**: Set Target `0x84, channel, low 7 bits, high 7 bits`
//!   of the pulse width in quarter-microseconds; Get Position `0x90, channel`, answered by two
//!   bytes (little endian, quarter-microseconds).
//! - **ASCII lines** (`bridge/firmware/`): the bridge writes `T <servo1> <servo2> <servo3>\n`
//!   in degrees; the board answers each with `A <servo1> <servo2> <servo3>\n`, what it wrote.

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
        BoardKind::Maestro => cal
            .channels()
            .iter()
            .zip(targets_deg)
            .flat_map(|(ch, d)| maestro_set_target(ch.channel, (ch.pulse_us(d) * 4.0).round() as u16))
            .collect(),
        BoardKind::Ascii => format!("T {:.2} {:.2} {:.2}\n", targets_deg[0], targets_deg[1], targets_deg[2]).into_bytes(),
    }
}

/// What the board reports: each servo's position, deg.
pub type Positions = [f64; 3];

/// The board's side as the bridge sees it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BoardStatus {
    /// The port is open and answering.
    pub connected: bool,
    /// Why not, when not.
    pub problem: Option<String>,
    /// The positions it reported last, deg.
    pub positions_deg: Option<Positions>,
    /// Targets written (Servo1, Servo2, Servo3), deg.
    pub written_deg: Option<[f64; 3]>,
    /// Times the port was reopened.
    pub reopened: u32,
}

/// Something for the board thread to write.
#[derive(Clone, Copy, Debug)]
pub struct Write3 {
    /// Servo1, Servo2, Servo3, deg.
    pub targets_deg: [f64; 3],
    /// When the command behind it arrived (for the latency figure), if a command.
    pub received: Option<Instant>,
}

/// Command latencies, websocket receipt to the bytes written and flushed, us.
#[derive(Debug, Default)]
pub struct Latencies {
    samples_us: Vec<u32>,
}

impl Latencies {
    /// Keep at most this many.
    const MAX: usize = 1_000_000;
    /// Record one.
    pub fn push(&mut self, d: Duration) {
        if self.samples_us.len() < Self::MAX {
            self.samples_us.push(d.as_micros().min(u32::MAX as u128) as u32);
        }
    }
    /// (count, p50, p99, max), us.
    pub fn summary(&self) -> (usize, u32, u32, u32) {
        let mut v = self.samples_us.clone();
        v.sort_unstable();
        let q = |f: f64| v.get(((v.len() as f64 - 1.0) * f).round() as usize).copied().unwrap_or(0);
        (v.len(), q(0.5), q(0.99), v.last().copied().unwrap_or(0))
    }
}

/// Parse the positions an ASCII board reported in `line` (`A s1 s2 s3`).
pub fn parse_ascii_answer(line: &str) -> Option<Positions> {
    let mut it = line.split_whitespace();
    if it.next()? != "A" {
        return None;
    }
    let v: Vec<f64> = it.map(|x| x.parse::<f64>()).collect::<Result<_, _>>().ok()?;
    (v.len() == 3 && v.iter().all(|x| x.is_finite())).then(|| [v[0], v[1], v[2]])
}

fn open(path: &str) -> Result<Box<dyn serialport::SerialPort>, String> {
    serialport::new(path, 115_200).timeout(Duration::from_millis(20)).open().map_err(|e| format!("{path}: {e}"))
}

/// Read the Maestro's three positions.
fn maestro_positions(port: &mut dyn serialport::SerialPort, cal: &Calibration) -> std::io::Result<Positions> {
    let ch = cal.channels();
    port.write_all(&[0x90, ch[0].channel, 0x90, ch[1].channel, 0x90, ch[2].channel])?;
    let mut b = [0u8; 6];
    port.read_exact(&mut b)?;
    Ok([0, 1, 2].map(|i| ch[i].angle_deg(u16::from_le_bytes([b[2 * i], b[2 * i + 1]]) as f64 / 4.0)))
}

/// The board thread: owns the port at `path`, writes what arrives on `rx`, polls positions
/// every `poll`, and on any I/O error marks the board disconnected and tries to reopen it
/// every 250 ms (rewriting the last targets when it is back). Ends when `rx` closes.
pub fn run(kind: BoardKind, path: String, cal: Calibration, rx: Receiver<Write3>, status: Arc<Mutex<BoardStatus>>, lat: Arc<Mutex<Latencies>>, poll: Duration) {
    let mut port: Option<Box<dyn serialport::SerialPort>> = None;
    let mut last: Option<[f64; 3]> = None;
    let mut next_poll = Instant::now();
    let mut next_open = Instant::now();
    let mut line = Vec::<u8>::new();
    let fail = |port: &mut Option<Box<dyn serialport::SerialPort>>, e: String| {
        *port = None;
        let mut s = status.lock().unwrap();
        s.connected = false;
        s.problem = Some(e);
        s.positions_deg = None;
    };
    loop {
        if port.is_none() && Instant::now() >= next_open {
            next_open = Instant::now() + Duration::from_millis(250);
            match open(&path) {
                Ok(mut p) => {
                    let ok = last.map(|t| p.write_all(&encode_targets(&kind, &cal, t)).and_then(|_| p.flush())).unwrap_or(Ok(()));
                    if ok.is_ok() {
                        let mut s = status.lock().unwrap();
                        s.reopened += u32::from(s.problem.is_some());
                        s.connected = true;
                        s.problem = None;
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
                last = Some(w.targets_deg);
                status.lock().unwrap().written_deg = Some(w.targets_deg);
                if let Some(p) = port.as_mut() {
                    let bytes = encode_targets(&kind, &cal, w.targets_deg);
                    match p.write_all(&bytes).and_then(|_| p.flush()) {
                        Ok(()) => {
                            if let Some(r) = w.received {
                                lat.lock().unwrap().push(r.elapsed());
                            }
                        }
                        Err(e) => fail(&mut port, format!("{path}: write: {e}")),
                    }
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        if Instant::now() >= next_poll {
            next_poll = Instant::now() + poll;
            let Some(p) = port.as_mut() else { continue };
            let got = match kind {
                BoardKind::Maestro => maestro_positions(p.as_mut(), &cal).map(Some),
                BoardKind::Ascii => read_ascii(p.as_mut(), &mut line),
            };
            match got {
                Ok(Some(pos)) => status.lock().unwrap().positions_deg = Some(pos),
                Ok(None) => {}
                // A Maestro that does not answer in time has gone.
                Err(e) => fail(&mut port, format!("{path}: read: {e}")),
            }
        }
    }
}

/// Read what an ASCII board has sent; its latest answer, if any.
fn read_ascii(p: &mut dyn serialport::SerialPort, line: &mut Vec<u8>) -> std::io::Result<Option<Positions>> {
    let n = p.bytes_to_read().map_err(std::io::Error::other)? as usize;
    let mut latest = None;
    if n == 0 {
        return Ok(None);
    }
    let mut buf = vec![0u8; n.min(4096)];
    let k = p.read(&mut buf)?;
    for &b in &buf[..k] {
        if b == b'\n' {
            latest = parse_ascii_answer(&String::from_utf8_lossy(line)).or(latest);
            line.clear();
        } else if line.len() < 256 {
            line.push(b);
        }
    }
    Ok(latest)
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
        assert_eq!(parse_ascii_answer("A -45 135 1.5\r"), Some([-45.0, 135.0, 1.5]));
        assert_eq!(parse_ascii_answer("A 1 2"), None);
    }
}
