//! `--rig virtual`: the physics twin behind a virtual board on a pseudo-terminal and a virtual
//! tracker on UDP, so every path from the page to the "hardware" runs without a rig.
//!
//! - [`VirtualBoard`] reads the real bytes from the pty's master side ([`Decoder`]: the
//!   Maestro's compact protocol, or the ASCII lines), keeps the targets, and answers position
//!   requests with where the twin's servos are.
//! - The twin steps every 100 ms of wall time with the targets in force and sends what its
//!   tracker reports (camera noise included) to the bridge's tracker port as the Pi would.
//!
//! The bridge opens the pty's slave side by its path, as it would a USB serial port.

use crate::board::{BoardKind, Calibration};
use crate::tracker::TipSample;
use catheter_core::rig::{effects::Effects, RigParams, ServoCommand, Twin, PERIOD_S};
use std::io::{Read, Write};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the board has been told and what it has seen.
#[derive(Clone, Debug, Default)]
pub struct BoardLog {
    /// The targets in force (Servo1, Servo2, Servo3), deg, once any were set.
    pub targets_deg: Option<[f64; 3]>,
    /// Every target set, with when it was parsed.
    pub writes: Vec<(Instant, [f64; 3])>,
    /// Bytes that were not part of a command.
    pub junk_bytes: u64,
    /// The Maestro speed limits set, per servo (0.25 us per 10 ms).
    pub speeds: [Option<u16>; 3],
}

/// A byte-level decoder of either protocol.
#[derive(Debug)]
pub struct Decoder {
    kind: BoardKind,
    cal: Calibration,
    buf: Vec<u8>,
    targets: [Option<f64>; 3],
}

/// What one decoded command asks.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoded {
    /// New targets for all three servos (deg, after the calibration), complete.
    Targets([f64; 3]),
    /// A position request: one servo's (a Maestro, index 0-2), or all (`None`, ASCII `P`).
    Position(Option<usize>),
    /// A Maestro speed limit for a servo (index 0-2), 0.25 us per 10 ms.
    Speed(usize, u16),
    /// Bytes that are not a command.
    Junk(usize),
}

impl Decoder {
    /// A decoder of `kind` under `cal`.
    pub fn new(kind: BoardKind, cal: Calibration) -> Self {
        Decoder { kind, cal, buf: Vec::new(), targets: [None; 3] }
    }

    /// Feed bytes; what they completed.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Decoded> {
        let mut out = Vec::new();
        for &b in bytes {
            match self.kind {
                BoardKind::Maestro => self.maestro_byte(b, &mut out),
                BoardKind::Ascii => self.ascii_byte(b, &mut out),
            }
        }
        out
    }

    fn servo_of(&self, channel: u8) -> Option<usize> {
        self.cal.channels().iter().position(|c| c.channel == channel)
    }

    fn maestro_byte(&mut self, b: u8, out: &mut Vec<Decoded>) {
        if b & 0x80 != 0 {
            if !self.buf.is_empty() {
                out.push(Decoded::Junk(self.buf.len()));
            }
            self.buf.clear();
            if b != 0x84 && b != 0x87 && b != 0x90 {
                out.push(Decoded::Junk(1));
                return;
            }
        } else if self.buf.is_empty() {
            out.push(Decoded::Junk(1));
            return;
        }
        self.buf.push(b);
        match (self.buf[0], self.buf.len()) {
            (0x90, 2) => {
                if let Some(i) = self.servo_of(self.buf[1]) {
                    out.push(Decoded::Position(Some(i)));
                }
                self.buf.clear();
            }
            (0x87, 4) => {
                if let Some(i) = self.servo_of(self.buf[1]) {
                    out.push(Decoded::Speed(i, self.buf[2] as u16 | (self.buf[3] as u16) << 7));
                }
                self.buf.clear();
            }
            (0x84, 4) => {
                let q = self.buf[2] as u16 | (self.buf[3] as u16) << 7;
                if let Some(i) = self.servo_of(self.buf[1]) {
                    let ch = self.cal.channels()[i];
                    self.targets[i] = Some(ch.angle_deg(q as f64 / 4.0));
                    if let [Some(a), Some(b), Some(c)] = self.targets {
                        // The bridge writes the three channels together: report after the third.
                        if i == 2 {
                            out.push(Decoded::Targets([a, b, c]));
                        }
                    }
                }
                self.buf.clear();
            }
            _ => {}
        }
    }

    fn ascii_byte(&mut self, b: u8, out: &mut Vec<Decoded>) {
        if b != b'\n' {
            if self.buf.len() < 256 {
                self.buf.push(b);
            }
            return;
        }
        let line = String::from_utf8_lossy(&self.buf).trim().to_string();
        let n = self.buf.len() + 1;
        self.buf.clear();
        if line == "P" {
            out.push(Decoded::Position(None));
            return;
        }
        let mut it = line.split_whitespace();
        let v: Option<Vec<f64>> = match it.next() {
            Some("T") => it.map(|x| x.parse().ok().filter(|v: &f64| v.is_finite())).collect(),
            _ => None,
        };
        match v {
            Some(v) if v.len() == 3 => out.push(Decoded::Targets([v[0], v[1], v[2]])),
            _ => out.push(Decoded::Junk(n)),
        }
    }
}

/// A virtual board on the master side of a pty; see the module doc.
pub struct VirtualBoard {
    /// What it has parsed.
    pub log: Arc<Mutex<BoardLog>>,
    /// Where its servos are (Servo1, Servo2, Servo3), deg: set by whoever moves them.
    pub positions_deg: Arc<Mutex<[f64; 3]>>,
    stop: Arc<AtomicBool>,
}

impl VirtualBoard {
    /// Serve `master` on a thread until [`VirtualBoard::stop`] or the pty closes. Alone (no
    /// twin moving its servos), its positions are its targets as soon as they are set.
    pub fn spawn(master: serialport::TTYPort, kind: BoardKind, cal: Calibration, start_deg: [f64; 3]) -> VirtualBoard {
        Self::spawn_with(master, kind, cal, start_deg, true)
    }

    fn spawn_with(mut master: serialport::TTYPort, kind: BoardKind, cal: Calibration, start_deg: [f64; 3], alone: bool) -> VirtualBoard {
        let log = Arc::new(Mutex::new(BoardLog::default()));
        let positions = Arc::new(Mutex::new(start_deg));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, p, s) = (log.clone(), positions.clone(), stop.clone());
        use serialport::SerialPort;
        let _ = master.set_timeout(Duration::from_millis(20));
        std::thread::spawn(move || {
            let mut dec = Decoder::new(kind.clone(), cal.clone());
            let mut buf = [0u8; 512];
            while !s.load(Ordering::Relaxed) {
                let n = match master.read(&mut buf) {
                    Ok(0) => continue,
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                    Err(_) => {
                        std::thread::sleep(Duration::from_millis(20));
                        continue;
                    }
                };
                let now = Instant::now();
                for d in dec.feed(&buf[..n]) {
                    match d {
                        Decoded::Targets(t) => {
                            let mut g = l.lock().unwrap();
                            g.targets_deg = Some(t);
                            g.writes.push((now, t));
                            if alone {
                                *p.lock().unwrap() = t;
                            }
                            if kind == BoardKind::Ascii {
                                let _ = master.write_all(format!("A {:.2} {:.2} {:.2}\n", t[0], t[1], t[2]).as_bytes());
                            }
                        }
                        Decoded::Position(Some(i)) => {
                            let deg = p.lock().unwrap()[i];
                            let q = (cal.channels()[i].pulse_us(deg) * 4.0).round() as u16;
                            let _ = master.write_all(&q.to_le_bytes());
                        }
                        Decoded::Position(None) => {
                            let answer = match l.lock().unwrap().targets_deg {
                                None => "R\n".to_string(),
                                Some(_) => {
                                    let d = *p.lock().unwrap();
                                    format!("A {:.2} {:.2} {:.2}\n", d[0], d[1], d[2])
                                }
                            };
                            let _ = master.write_all(answer.as_bytes());
                        }
                        Decoded::Speed(i, v) => l.lock().unwrap().speeds[i] = Some(v),
                        Decoded::Junk(k) => l.lock().unwrap().junk_bytes += k as u64,
                    }
                }
            }
        });
        VirtualBoard { log, positions_deg: positions, stop }
    }

    /// Stop serving (the pty stays open until its owner drops it).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The whole virtual rig: board, twin and tracker.
pub struct VirtualRig {
    /// The pty's slave path the bridge opens.
    pub port_path: String,
    /// The board.
    pub board: VirtualBoard,
    /// Twin steps taken.
    pub steps: Arc<AtomicU64>,
    _slave: serialport::TTYPort,
    stop: Arc<AtomicBool>,
}

impl VirtualRig {
    /// Start a twin with `effects` (seeded `seed`) behind a virtual `kind` board; its tracker
    /// sends to `tracker_to`.
    pub fn start(kind: BoardKind, cal: Calibration, effects: &Effects, seed: u64, tracker_to: SocketAddr) -> std::io::Result<VirtualRig> {
        let (master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::other)?;
        let port_path = serialport::SerialPort::name(&slave).ok_or_else(|| std::io::Error::other("the pty has no name"))?;
        let mut twin = Twin::new(RigParams::with_effects(effects), seed);
        let rest = twin.servo_deg();
        let board = VirtualBoard::spawn_with(master, kind, cal, [rest[0], rest[0] + 180.0, rest[1]], false);
        let stop = Arc::new(AtomicBool::new(false));
        let steps = Arc::new(AtomicU64::new(0));
        let (log, positions, s, n) = (board.log.clone(), board.positions_deg.clone(), stop.clone(), steps.clone());
        let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        socket.connect(tracker_to)?;
        std::thread::spawn(move || {
            let t0 = Instant::now();
            let period = Duration::from_secs_f64(PERIOD_S);
            let mut cmd = ServoCommand::new(rest[0], rest[1]);
            let mut k = 0u32;
            while !s.load(Ordering::Relaxed) {
                k += 1;
                if let Some(t) = log.lock().unwrap().targets_deg {
                    cmd = ServoCommand::new(t[0], t[2]);
                }
                let tip = twin.step(cmd);
                n.fetch_add(1, Ordering::Relaxed);
                let sd = twin.servo_deg();
                *positions.lock().unwrap() = [sd[0], sd[0] + 180.0, sd[1]];
                let sample = TipSample { t_s: twin.session_time_s(), x_mm: tip[0], y_mm: tip[1], confidence: Some(1.0) };
                let _ = socket.send(serde_json::to_string(&sample).expect("a sample").as_bytes());
                let next = t0 + period * k;
                std::thread::sleep(next.saturating_duration_since(Instant::now()));
            }
        });
        Ok(VirtualRig { port_path, board, steps, _slave: slave, stop })
    }
}

impl Drop for VirtualRig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.board.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::encode_targets;

    #[test]
    fn decodes_what_the_bridge_encodes_and_counts_junk() {
        let cal = Calibration::default();
        for kind in [BoardKind::Maestro, BoardKind::Ascii] {
            let mut d = Decoder::new(kind.clone(), cal.clone());
            let mut bytes = b"\x01zz\n".to_vec();
            bytes.extend(encode_targets(&kind, &cal, [-40.0, 140.0, 12.5]));
            let got = d.feed(&bytes);
            let Some(Decoded::Targets(t)) = got.last().cloned() else { panic!("{kind:?}: {got:?}") };
            for (a, b) in t.iter().zip([-40.0, 140.0, 12.5]) {
                assert!((a - b).abs() < 0.02, "{kind:?}: {t:?}");
            }
            assert!(got.iter().any(|g| matches!(g, Decoded::Junk(_))), "{kind:?}");
        }
        let mut d = Decoder::new(BoardKind::Maestro, cal.clone());
        assert_eq!(d.feed(&[0x90, 2]), vec![Decoded::Position(Some(2))]);
        assert_eq!(d.feed(&crate::board::maestro_set_speed(1, 300)), vec![Decoded::Speed(1, 300)]);
        assert_eq!(Decoder::new(BoardKind::Ascii, cal).feed(b"P\n"), vec![Decoded::Position(None)]);
    }
}
