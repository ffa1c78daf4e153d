//! `--rig virtual`: the physics twin behind a virtual board on a pseudo-terminal and a virtual
//! tracker on UDP, so every path from the page to the "hardware" runs without a rig.
//!
//! - [`VirtualBoard`] reads the real bytes from the pty's master side ([`Decoder`]: the
//!   Maestro's compact protocol, or the ASCII lines), keeps the targets, and answers position
//!   requests.
//! - As a Maestro it behaves as Pololu's user's guide says a real one does ([`MaestroChannel`]):
//!   a channel is off (position 0) until its first target; the first target after power-up is
//!   reached at once, as the board cannot limit a move from a position it does not know; later
//!   targets are approached at the channel's speed limit (Set Speed); targets outside the
//!   channel's limits (992-2000 us from the factory, unless widened as PROTOCOL.md asks) are
//!   clamped to them without a word; Get Position reports the pulse it sends.
//! - The twin steps every 100 ms of wall time with the board's outputs and sends what its
//!   tracker reports (camera noise included) to the bridge's tracker port as the Pi would, at
//!   30 frames a second (a rendered camera: one frame a step).
//!
//! The bridge opens the pty's slave side by its path, as it would a USB serial port.

use crate::board::{BoardKind, Calibration, MAESTRO_FACTORY_US};
use crate::camera::Viewer;
use crate::tracker::TipSample;
use catheter_twin::rig::{RigParams, ServoCommand, Twin, PERIOD_S};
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
    /// A Maestro's Set Target for a servo (index 0-2), quarter-microseconds (0: off).
    SetTarget(usize, u16),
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
                    out.push(Decoded::SetTarget(i, q));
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

/// How a virtual Maestro is set up.
#[derive(Clone, Debug, PartialEq)]
pub struct MaestroSettings {
    /// Each servo's channel limits (min, max), us.
    pub limits_us: [(f64, f64); 3],
    /// The channels are on at these positions (Servo1, Servo2, Servo3, deg) when the bridge
    /// opens the port (a board that kept its power while the port went away); `None`: off, as
    /// after power-up.
    pub on_at_deg: Option<[f64; 3]>,
}

impl MaestroSettings {
    /// Fresh from the factory: limits 992-2000 us, channels off.
    pub fn factory() -> Self {
        MaestroSettings { limits_us: [MAESTRO_FACTORY_US; 3], on_at_deg: None }
    }

    /// Limits widened to 400-2600 us in the Control Center (what PROTOCOL.md asks), channels off.
    pub fn widened() -> Self {
        MaestroSettings { limits_us: [(400.0, 2600.0); 3], on_at_deg: None }
    }
}

/// One Maestro channel: its target, the pulse it sends, its speed limit and its limits, all in
/// quarter-microseconds, as the Maestro keeps them. Times are seconds on any clock.
#[derive(Clone, Copy, Debug)]
pub struct MaestroChannel {
    min_q: f64,
    max_q: f64,
    /// 0: off.
    target_q: f64,
    /// The pulse sent at `at_s`; 0: off.
    pos_q: f64,
    /// Quarter-microseconds per 10 ms; 0: no limit.
    speed: u16,
    at_s: f64,
}

impl MaestroChannel {
    /// A channel with these limits (us), off, or on at `on_q` quarter-microseconds.
    pub fn new(limits_us: (f64, f64), on_q: Option<f64>, now_s: f64) -> Self {
        let (min_q, max_q) = (limits_us.0 * 4.0, limits_us.1 * 4.0);
        let q = on_q.map_or(0.0, |q| q.clamp(min_q, max_q));
        MaestroChannel { min_q, max_q, target_q: q, pos_q: q, speed: 0, at_s: now_s }
    }

    /// The pulse sent at `t_s` (not before the last change), quarter-microseconds: the output
    /// moves towards the target at the speed limit.
    pub fn pulse_q_at(&self, t_s: f64) -> f64 {
        if self.target_q == 0.0 || self.speed == 0 {
            return self.target_q;
        }
        let max_move = self.speed as f64 * (t_s - self.at_s).max(0.0) / 0.01;
        self.pos_q + (self.target_q - self.pos_q).clamp(-max_move, max_move)
    }

    /// The speed limit, quarter-microseconds per 10 ms (0: none).
    pub fn speed(&self) -> u16 {
        self.speed
    }

    /// The target, quarter-microseconds (0: off).
    pub fn target_q(&self) -> f64 {
        self.target_q
    }

    /// Set Target at `now_s`: clamped to the limits; from off, reached at once; 0 turns it off.
    pub fn set_target(&mut self, q: u16, now_s: f64) {
        self.pos_q = self.pulse_q_at(now_s);
        self.at_s = now_s;
        if q == 0 {
            self.target_q = 0.0;
            self.pos_q = 0.0;
            return;
        }
        self.target_q = (q as f64).clamp(self.min_q, self.max_q);
        if self.pos_q == 0.0 {
            // The first target after power-up: the Maestro does not know where the servo is.
            self.pos_q = self.target_q;
        }
    }

    /// Set Speed at `now_s`.
    pub fn set_speed(&mut self, units: u16, now_s: f64) {
        self.pos_q = self.pulse_q_at(now_s);
        self.at_s = now_s;
        self.speed = units;
    }
}

/// A virtual board on the master side of a pty; see the module doc.
pub struct VirtualBoard {
    /// What it has parsed.
    pub log: Arc<Mutex<BoardLog>>,
    /// A Maestro's channels (Servo1, Servo2, Servo3).
    pub channels: Arc<Mutex<[MaestroChannel; 3]>>,
    /// The channels' clock starts here.
    pub t0: Instant,
    stop: Arc<AtomicBool>,
}

impl VirtualBoard {
    /// Serve `master` on a thread until [`VirtualBoard::stop`] or the pty closes. As a
    /// Maestro it is set up by `settings`; an ASCII board answers `R` until its first target,
    /// then the targets it was sent.
    pub fn spawn(mut master: serialport::TTYPort, kind: BoardKind, cal: Calibration, settings: MaestroSettings) -> VirtualBoard {
        let t0 = Instant::now();
        let ch = cal.channels();
        let channels =
            Arc::new(Mutex::new([0, 1, 2].map(|i| MaestroChannel::new(settings.limits_us[i], settings.on_at_deg.map(|d| ch[i].pulse_us(d[i]) * 4.0), 0.0))));
        let log = Arc::new(Mutex::new(BoardLog::default()));
        // An ASCII board's positions (Servo1, Servo2, Servo3), deg: its targets, once set.
        let positions = Arc::new(Mutex::new([0.0; 3]));
        let stop = Arc::new(AtomicBool::new(false));
        let (l, c, p, s) = (log.clone(), channels.clone(), positions.clone(), stop.clone());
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
                let now_s = now.duration_since(t0).as_secs_f64();
                for d in dec.feed(&buf[..n]) {
                    match d {
                        Decoded::Targets(t) => {
                            let mut g = l.lock().unwrap();
                            g.targets_deg = Some(t);
                            g.writes.push((now, t));
                            if kind == BoardKind::Ascii {
                                *p.lock().unwrap() = t;
                                let _ = master.write_all(format!("A {:.2} {:.2} {:.2}\n", t[0], t[1], t[2]).as_bytes());
                            }
                        }
                        Decoded::SetTarget(i, q) => c.lock().unwrap()[i].set_target(q, now_s),
                        Decoded::Position(Some(i)) => {
                            let q = c.lock().unwrap()[i].pulse_q_at(now_s).round() as u16;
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
                        Decoded::Speed(i, v) => {
                            c.lock().unwrap()[i].set_speed(v, now_s);
                            l.lock().unwrap().speeds[i] = Some(v);
                        }
                        Decoded::Junk(k) => l.lock().unwrap().junk_bytes += k as u64,
                    }
                }
            }
        });
        VirtualBoard { log, channels, t0, stop }
    }

    /// A Maestro's outputs at `t` (Servo1, Servo2, Servo3), deg; `None` for a channel that is
    /// off.
    pub fn outputs_deg_at(&self, cal: &Calibration, t: Instant) -> [Option<f64>; 3] {
        let c = self.channels.lock().unwrap();
        let ch = cal.channels();
        let t_s = t.saturating_duration_since(self.t0).as_secs_f64();
        [0, 1, 2].map(|i| {
            let q = c[i].pulse_q_at(t_s);
            (q != 0.0).then(|| ch[i].angle_deg(q / 4.0))
        })
    }

    /// Stop serving (the pty stays open until its owner drops it).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The direct eye's frames per twin step (a 30 Hz camera, as the paper's).
const FRAMES_PER_STEP: u32 = 3;

/// How the virtual rig's tracker sees the twin.
pub enum Eye {
    /// The twin's tip as its camera model measures it (its camera effects and noise).
    Direct,
    /// A frame of the twin's catheter rendered through the virtual camera each step and run
    /// through the project's tracker; a frame without a position sends nothing. The twin's
    /// camera effects (offset, scale, rotation, lens distortion) are the rendered camera's
    /// own: the camera is moved to carry them. The tracker uses `calibration` (a calibration
    /// of that camera removes them), or else the unmoved camera's exact one (the calibration
    /// skipped: the effects show in the tip). The frames' view goes to `viewer`.
    Camera {
        /// Where the view goes.
        viewer: Viewer,
        /// The tracker's calibration, if not the unmoved camera's.
        calibration: Option<Box<catheter_tracker::calibration::Calibration>>,
    },
    /// None: the tip comes from a camera tracker the bridge runs (`--tracker camera:...`).
    Blind,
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
    /// Start the twin of `rig` (its geometry and effects; seeded `seed`) behind a virtual Maestro set up by
    /// `settings`; its tracker sends to `tracker_to`. The twin rests at the safe pose (-45, 0
    /// deg) until the board's channels come on; each 100 ms step it is commanded where the
    /// board's pulses will be halfway through the step (a Maestro's speed-limited ramp is one
    /// command a step to the twin). `eye` says how its tracker sees the twin.
    pub fn start(cal: Calibration, settings: MaestroSettings, rig: RigParams, seed: u64, tracker_to: SocketAddr, eye: Eye) -> std::io::Result<VirtualRig> {
        let (master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::other)?;
        let port_path = serialport::SerialPort::name(&slave).ok_or_else(|| std::io::Error::other("the pty has no name"))?;
        let mut twin = Twin::new(rig, seed);
        let rest = twin.servo_deg();
        let board = VirtualBoard::spawn(master, BoardKind::Maestro, cal.clone(), settings);
        let stop = Arc::new(AtomicBool::new(false));
        let steps = Arc::new(AtomicU64::new(0));
        let (channels, s, n, board_t0) = (board.channels.clone(), stop.clone(), steps.clone(), board.t0);
        let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
        socket.connect(tracker_to)?;
        std::thread::spawn(move || {
            let blind = matches!(eye, Eye::Blind);
            let mut camera = match eye {
                Eye::Camera { viewer, calibration } => Some(RenderedEye::new(&twin, seed, viewer, calibration.map(|c| *c))),
                Eye::Direct | Eye::Blind => None,
            };
            let t0 = Instant::now();
            let period = Duration::from_secs_f64(PERIOD_S);
            let mut cmd = ServoCommand::new(rest[0], rest[1]);
            let mut k = 0u32;
            let ch = cal.channels();
            while !s.load(Ordering::Relaxed) {
                k += 1;
                let mid = (Instant::now() + period / 2).saturating_duration_since(board_t0).as_secs_f64();
                let out = {
                    let c = channels.lock().unwrap();
                    [c[0].pulse_q_at(mid), c[2].pulse_q_at(mid)]
                };
                // A channel that is off sends no pulse: its servo stays where it is.
                if out[0] != 0.0 {
                    cmd.servo1_deg = ch[0].angle_deg(out[0] / 4.0);
                }
                if out[1] != 0.0 {
                    cmd.servo3_deg = ch[2].angle_deg(out[1] / 4.0);
                }
                let tip = twin.step(cmd);
                n.fetch_add(1, Ordering::Relaxed);
                let t_s = twin.session_time_s();
                let seen = match &mut camera {
                    None if blind => None,
                    None => Some((tip, 1.0, None)),
                    Some(c) => c.look(&twin, t_s),
                };
                // The direct eye is a 30 Hz camera: three frames a step, of the tip the step
                // left (a rendered frame is costly: one a step).
                let frames = if camera.is_none() { FRAMES_PER_STEP } else { 1 };
                for f in 0..frames {
                    let at = t0 + period * (k - 1) + period * f / frames;
                    std::thread::sleep(at.saturating_duration_since(Instant::now()));
                    if let Some((p, confidence, latency_s)) = seen {
                        let t_s = t_s + PERIOD_S * f as f64 / frames as f64;
                        let sample = TipSample { t_s, x_mm: p[0], y_mm: p[1], confidence: Some(confidence), latency_s };
                        let _ = socket.send(serde_json::to_string(&sample).expect("a sample").as_bytes());
                    }
                }
                let next = t0 + period * k;
                std::thread::sleep(next.saturating_duration_since(Instant::now()));
            }
        });
        Ok(VirtualRig { port_path, board, steps, _slave: slave, stop })
    }
}

/// [`Eye::Camera`]: the virtual camera, the look of the scene, the tracker and the last tip.
struct RenderedEye {
    camera: catheter_tracker::camera::CameraModel,
    look: catheter_tracker::render::Look,
    tracker: catheter_tracker::track::Tracker,
    noise: catheter_twin::rng::Rng,
    last_mm: [f64; 2],
    viewer: Viewer,
}

impl RenderedEye {
    fn new(twin: &Twin, seed: u64, viewer: Viewer, calibration: Option<catheter_tracker::calibration::Calibration>) -> RenderedEye {
        use catheter_tracker::{calibration::Calibration, render::Look, track, virtual_camera};
        let (nominal, look) = (virtual_camera::camera(), Look::default());
        let camera = virtual_camera::with_camera_effects(nominal.clone(), &twin.params().camera);
        let calibration = calibration.unwrap_or_else(|| Calibration::rendered(nominal, look.tip_diameter_mm));
        let tracker = track::Tracker::new(calibration, track::TrackerConfig::default());
        let last_mm = *twin.shape_mm().last().expect("a chain has a tip");
        RenderedEye { camera, look, tracker, noise: catheter_twin::rng::Rng::derive(seed, 7), last_mm, viewer }
    }

    /// This step's frame, tracked: the tip in mm, the confidence and the latency from the
    /// rendered frame to the fix (s), or nothing.
    fn look(&mut self, twin: &Twin, t_s: f64) -> Option<([f64; 2], f64, Option<f64>)> {
        let scene = catheter_tracker::virtual_camera::step_scene(twin.shape_mm(), self.last_mm);
        self.last_mm = scene.tip_mm[1];
        let frame = catheter_tracker::render::render(&self.camera, &self.look, &scene, &mut self.noise);
        let at = Instant::now();
        let fix = self.tracker.track(&frame, t_s, "the virtual camera").ok()?;
        let seen = fix.mm.map(|p| (p, fix.confidence, Some(at.elapsed().as_secs_f64())));
        self.viewer.offer(&frame, self.tracker.calibration(), fix.px);
        seen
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
    fn the_rendered_eye_finds_the_twins_tip_within_hundredths_of_a_mm() {
        let mut twin = Twin::nominal(2);
        let slot = crate::camera::ViewSlot::default();
        let mut eye = RenderedEye::new(&twin, 2, crate::camera::Viewer::new(&slot), None);
        for k in 0..4 {
            let before = *twin.shape_mm().last().unwrap();
            twin.step(ServoCommand::new(-45.0 + 5.0 * k as f64, 10.0 + 3.0 * k as f64));
            let (p, confidence, _) = eye.look(&twin, 0.1 * k as f64).expect("the tip is in view");
            // The truth is the tip's mean over the exposure, which ends with the step.
            let truth = catheter_tracker::virtual_camera::step_scene(twin.shape_mm(), before).truth_mm();
            assert!((p[0] - truth[0]).hypot(p[1] - truth[1]) < 0.05 && confidence > 0.5, "step {k}: {p:?} against {truth:?}");
        }
    }

    #[test]
    fn the_twins_camera_offset_is_the_rendered_cameras_and_its_calibration_removes_it() {
        use catheter_tracker::{calibration::Calibration, virtual_camera};
        let effects = catheter_twin::rig::effects::Effects::parse("camera_offset").unwrap();
        let twin = Twin::new(RigParams::default().and_effects(&effects), 3);
        let slot = crate::camera::ViewSlot::default();
        let moved = virtual_camera::with_camera_effects(virtual_camera::camera(), &twin.params().camera);
        let own = Calibration::rendered(moved, 2.0);
        let mut skipped = RenderedEye::new(&twin, 3, crate::camera::Viewer::new(&slot), None);
        let mut calibrated = RenderedEye::new(&twin, 3, crate::camera::Viewer::new(&slot), Some(own));
        let truth = *twin.shape_mm().last().unwrap();
        let (a, b) = (skipped.look(&twin, 0.0).unwrap().0, calibrated.look(&twin, 0.0).unwrap().0);
        // The offset effect's default: (0.8, -0.5) mm.
        assert!((a[0] - truth[0] - 0.8).hypot(a[1] - truth[1] + 0.5) < 0.05, "{a:?} against {truth:?}");
        assert!((b[0] - truth[0]).hypot(b[1] - truth[1]) < 0.05, "{b:?} against {truth:?}");
        assert!(slot.lock().unwrap().seq > 0, "a view was made");
    }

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

    #[test]
    fn a_maestro_channel_is_off_then_jumps_then_ramps_within_its_limits() {
        let ms = |m: u64| m as f64 / 1000.0;
        let mut c = MaestroChannel::new(MAESTRO_FACTORY_US, None, 0.0);
        assert_eq!(c.pulse_q_at(ms(5)), 0.0, "off before its first target");
        c.set_speed(14, 0.0);
        // The first target: reached at once, whatever the speed limit.
        c.set_target(6000, ms(10));
        assert_eq!(c.pulse_q_at(ms(10)), 6000.0);
        // The next: 14 quarter-us per 10 ms.
        c.set_target(7000, ms(100));
        assert_eq!(c.pulse_q_at(ms(200)), 6000.0 + 140.0);
        assert_eq!(c.pulse_q_at(ms(2000)), 7000.0);
        // Beyond the factory's 2000 us: held at 2000 us.
        c.set_target(9000, ms(2000));
        assert_eq!(c.pulse_q_at(ms(60_000)), 8000.0);
        c.set_target(0, ms(60_000));
        assert_eq!(c.pulse_q_at(ms(60_001)), 0.0, "0 turns it off");
    }
}
