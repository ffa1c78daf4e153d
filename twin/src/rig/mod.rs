//! The physics twin of the paper's rig.
//!
//! Geometry (plate frame, m; the camera looks down on it):
//! - the catheter (10 cm, d = 3 mm, E = 200 kPa, rho = 1100 kg/m^3, four tip magnets) is a
//!   pseudo-rigid-body chain ([`catheter`]) clamped in a slider that Servo3 drives through a
//!   rack and pinion, so the clamp sits at `y = y0 - r theta3` and the catheter points -y;
//! - it lies on a plate under water: buoyancy leaves 9 % of its weight, which the plate
//!   carries, and friction with the plate is the `hysteresis` effect;
//! - two 15 mm N52 cube magnets (3.9 A m^2 each) on coaxial Servo1 and Servo2 sit ahead of
//!   the catheter on its axis, one `z0` above the plate and one `z0` below. The servos are
//!   coupled, `theta2 = theta1 + 180 deg`, and magnet 2 is mounted reversed on its horn, so
//!   both moments lie in the plane along `theta1 + alpha`: in the plate plane their vertical
//!   fields cancel and their in-plane fields add (mounted the same way they would cancel),
//!   and the field at the tip turns with theta1 ([`field`]), roughly as
//!   `(-cos, 2 sin)(theta1 + alpha)` ahead of the pair. Advancing the catheter brings the tip
//!   from 110 to 48 mm of the magnets, so Servo3 changes the field's strength (about 1 to
//!   9 mT) as well as the clamp's position.
//!
//! Each 10 Hz step holds the command for 100 ms, integrated in 2 ms sub-steps: servos
//! ([`servo`]) move at finite speed, the chain relaxes, and the tracker ([`camera`]) reports
//! the latest 30 Hz frame at the end of the step.
//!
//! Why a PRB chain: it is the cheapest model that keeps the elastica's physics (bending
//! against a tip torque and a gradient force, several equilibria, snap-through), runs in
//! microseconds, and takes friction per joint. Why d = 3 mm: the magnetic number
//! `m B L / EI` is then about 2-6 over the 4-10 mT the magnets give, so the tip neither
//! ignores the field nor just aligns with it, and the field's strength (Servo3) matters.

pub mod camera;
pub mod catheter;
pub mod effects;
pub mod field;
pub mod geometry;
pub mod servo;

use crate::rng::Rng;
use camera::CameraParams;
use catheter::{CatheterParams, Chain, Clamp};
use effects::{Effect, Effects, ServoId};
use field::{Dipole, FieldSample};
use serde::{Deserialize, Serialize};
use servo::{Servo, ServoParams};

use crate::log::{Sample, TrialLog};
use crate::protocol::TrialSpec;

/// Servo1's range, deg (the paper's rig).
pub const SERVO1_RANGE_DEG: (f64, f64) = (-175.0, 85.0);
/// Servo2's range, deg: Servo1 + 180.
pub const SERVO2_RANGE_DEG: (f64, f64) = (5.0, 265.0);
/// Servo3's range, deg.
pub const SERVO3_RANGE_DEG: (f64, f64) = (0.0, 88.0);
/// Largest change of one servo's command in one 100 ms step, deg.
pub const MAX_STEP_DEG: f64 = 5.0;
/// Control and sampling period, s (10 Hz).
pub const PERIOD_S: f64 = 0.1;

/// One servo command. Servo2 is always Servo1 + 180 deg (the rig couples them).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ServoCommand {
    /// Servo1, deg.
    pub servo1_deg: f64,
    /// Servo3, deg.
    pub servo3_deg: f64,
}

impl ServoCommand {
    /// A command.
    pub fn new(servo1_deg: f64, servo3_deg: f64) -> Self {
        ServoCommand { servo1_deg, servo3_deg }
    }
    /// Servo2, deg.
    pub fn servo2_deg(&self) -> f64 {
        self.servo1_deg + 180.0
    }
    /// The command clamped to the servos' ranges.
    pub fn clamped(self) -> Self {
        ServoCommand {
            servo1_deg: self.servo1_deg.clamp(SERVO1_RANGE_DEG.0, SERVO1_RANGE_DEG.1),
            servo3_deg: self.servo3_deg.clamp(SERVO3_RANGE_DEG.0, SERVO3_RANGE_DEG.1),
        }
    }
}

/// Every physical parameter of the twin.
#[derive(Clone, Debug, PartialEq)]
pub struct RigParams {
    /// The catheter.
    pub catheter: CatheterParams,
    /// Moment of each actuating magnet, A m^2 (15 mm N52 cube: 1.15e6 A/m * 3.375e-6 m^3).
    pub magnet_moment_am2: f64,
    /// Position of the magnet pair in the plate plane, m.
    pub magnet_pos_m: [f64; 2],
    /// Height of each magnet above (and below) the plate plane, m.
    pub magnet_height_m: f64,
    /// Direction of the magnets' moments at theta1 = 0, deg.
    pub mount_offset_deg: f64,
    /// Clamp position at theta3 = 0, m.
    pub clamp0_m: [f64; 2],
    /// Rack travel per degree of Servo3, m (a 40 mm pitch-radius pinion: 0.70 mm/deg).
    pub rack_m_per_deg: f64,
    /// Servo1 (and the coupled Servo2).
    pub servo1: ServoParams,
    /// Servo3.
    pub servo3: ServoParams,
    /// Camera and tracker.
    pub camera: CameraParams,
    /// Sub-step of the integration, s.
    pub substep_s: f64,
    /// Command latency in control periods (a fraction delays the command within the period).
    pub latency_steps: f64,
    /// Magnet temperature drift: (kelvin, ramp_s, fraction per kelvin).
    pub drift: Option<(f64, f64, f64)>,
}

impl Default for RigParams {
    fn default() -> Self {
        RigParams {
            catheter: CatheterParams::default(),
            magnet_moment_am2: 1.15e6 * 0.015 * 0.015 * 0.015,
            magnet_pos_m: [0.0, -0.210],
            magnet_height_m: 0.020,
            mount_offset_deg: -45.0,
            clamp0_m: [0.0, 0.0],
            rack_m_per_deg: 0.0007,
            servo1: ServoParams::ideal(SERVO1_RANGE_DEG.0, SERVO1_RANGE_DEG.1),
            servo3: ServoParams::ideal(SERVO3_RANGE_DEG.0, SERVO3_RANGE_DEG.1),
            camera: CameraParams { origin_mm: [15.0, 128.0], centre_mm: [15.0, 0.0], ..Default::default() },
            substep_s: 0.002,
            latency_steps: 0.0,
            drift: None,
        }
    }
}

impl RigParams {
    /// The default rig with `effects` applied on top.
    pub fn with_effects(effects: &Effects) -> Self {
        RigParams::default().and_effects(effects)
    }

    /// The speed the servos slew at, deg/s (a geometry sets both servos' alike): what a
    /// collection on this rig records.
    pub fn servo_speed_deg_s(&self) -> f64 {
        self.servo1.speed_deg_s
    }

    /// The latency as whole control periods and the sub-steps of the period after them.
    fn latency_split(&self) -> (usize, usize) {
        let n = (PERIOD_S / self.substep_s).round() as usize;
        let total = (self.latency_steps * n as f64).round() as usize;
        (total / n, total % n)
    }

    /// This rig (another geometry, [`geometry`]) with `effects` applied on top.
    pub fn and_effects(self, effects: &Effects) -> Self {
        let mut p = self;
        let mut extra_noise2 = 0.0;
        for e in effects.iter() {
            match *e {
                Effect::Hysteresis { mu, creep, creep_s } => {
                    p.catheter.plate_mu = mu;
                    p.catheter.creep_ratio = creep;
                    p.catheter.creep_time_s = creep_s;
                }
                Effect::Latency { steps } => p.latency_steps = steps,
                Effect::Backlash { servo, deg } => p.servo_mut(servo).backlash_deg = deg,
                Effect::Deadband { servo, deg } => p.servo_mut(servo).deadband_deg = deg,
                Effect::Gain { servo, pct } => p.servo_mut(servo).gain = pct / 100.0,
                Effect::Offset { servo, deg } => p.servo_mut(servo).offset_deg = deg,
                Effect::CameraOffset { x_mm, y_mm } => p.camera.offset_mm = [x_mm, y_mm],
                Effect::CameraScale { pct } => p.camera.scale = pct / 100.0,
                Effect::CameraRotation { deg } => p.camera.rotation_rad = deg.to_radians(),
                Effect::LensDistortion { k1, k2 } => {
                    p.camera.k1 = k1;
                    p.camera.k2 = k2;
                }
                Effect::Drift { kelvin, ramp_s, pct_per_k } => p.drift = Some((kelvin, ramp_s, pct_per_k / 100.0)),
                Effect::Noise { sigma_mm } => extra_noise2 += sigma_mm * sigma_mm,
            }
        }
        p.camera.noise_mm = libm::sqrt(p.camera.noise_mm * p.camera.noise_mm + extra_noise2);
        p
    }

    fn servo_mut(&mut self, s: ServoId) -> &mut ServoParams {
        match s {
            ServoId::S1 => &mut self.servo1,
            ServoId::S3 => &mut self.servo3,
        }
    }

    /// Where the catheter is clamped for a Servo3 output angle.
    pub fn clamp(&self, servo3_deg: f64) -> Clamp {
        Clamp { pos_m: [self.clamp0_m[0], self.clamp0_m[1] - self.rack_m_per_deg * servo3_deg], angle_rad: -core::f64::consts::FRAC_PI_2 }
    }

    /// The two magnets for a Servo1 output angle, with the remanence factor of the drift.
    pub fn magnets(&self, servo1_deg: f64, remanence: f64) -> [Dipole; 2] {
        let a = (servo1_deg + self.mount_offset_deg).to_radians();
        let m = self.magnet_moment_am2 * remanence;
        let moment = [m * libm::cos(a), m * libm::sin(a)];
        let (pos_m, h) = (self.magnet_pos_m, self.magnet_height_m);
        // Magnet 2 turns to theta1 + 180 and is mounted reversed: the same moment as magnet 1.
        [Dipole { pos_m, height_m: h, moment_am2: moment }, Dipole { pos_m, height_m: -h, moment_am2: moment }]
    }

    /// Field and gradient at `p_m` for a Servo1 output angle.
    pub fn field_at(&self, servo1_deg: f64, remanence: f64, p_m: [f64; 2]) -> FieldSample {
        let mut s = FieldSample::default();
        for d in self.magnets(servo1_deg, remanence) {
            s.add(&d.sample(p_m));
        }
        s
    }

    /// Remanence factor at `session_time_s` (1 without drift).
    pub fn remanence(&self, session_time_s: f64) -> f64 {
        match self.drift {
            Some((kelvin, ramp_s, per_k)) => 1.0 + per_k * kelvin * (session_time_s / ramp_s).min(1.0),
            None => 1.0,
        }
    }
}

/// The twin: the rig's physical state and its random streams.
#[derive(Clone, Debug)]
pub struct Twin {
    params: RigParams,
    servo1: Servo,
    servo3: Servo,
    chain: Chain,
    rng: Rng,
    /// Commands sent but not yet arrived (latency).
    in_flight: Vec<ServoCommand>,
    session_time_s: f64,
    camera_phase_s: f64,
}

/// Time the twin settles at the first command of a trial before recording starts, s.
pub const SETTLE_S: f64 = 3.0;

impl Twin {
    /// A twin with these parameters and random seed, at rest with the catheter straight.
    pub fn new(params: RigParams, seed: u64) -> Self {
        let start = ServoCommand::new(-45.0, 0.0);
        let mut t = Twin {
            servo1: Servo::at_rest(params.servo1, start.servo1_deg),
            servo3: Servo::at_rest(params.servo3, start.servo3_deg),
            params,
            chain: Chain::default(),
            rng: Rng::new(seed),
            in_flight: Vec::new(),
            session_time_s: 0.0,
            camera_phase_s: 0.0,
        };
        t.reset(start);
        t
    }

    /// The nominal lab twin (hysteresis, servo dynamics, camera noise).
    pub fn nominal(seed: u64) -> Self {
        Twin::new(RigParams::with_effects(&Effects::nominal()), seed)
    }

    /// Parameters.
    pub fn params(&self) -> &RigParams {
        &self.params
    }

    /// Session time, s: it runs on across trials (drift depends on it).
    pub fn session_time_s(&self) -> f64 {
        self.session_time_s
    }

    /// A fresh session from `seed`: the random streams restart and the session clock (which
    /// drift follows) returns to 0. The next [`Twin::reset`] settles the catheter.
    pub fn restart(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
        self.session_time_s = 0.0;
    }

    /// The catheter's shape as the camera would see it without error: the clamp and the link
    /// ends, base to tip, in the image frame, mm.
    pub fn shape_mm(&self) -> Vec<[f64; 2]> {
        let clamp = self.params.clamp(self.servo3.output_deg());
        self.chain.pose(&self.params.catheter, &clamp).points_m.iter().map(|&p| self.params.camera.ideal_mm(p)).collect()
    }

    /// Where the servos are now (Servo1, Servo3), deg: what a board with position feedback
    /// reports.
    pub fn servo_deg(&self) -> [f64; 2] {
        [self.servo1.output_deg(), self.servo3.output_deg()]
    }

    /// Direction of the actuating field at the tip, rad from the X axis (the image frame is
    /// the plate frame shifted, so the angle is the same in both).
    pub fn field_direction_rad(&self) -> f64 {
        let tip = self.tip_plate_m();
        let f = self.params.field_at(self.servo1.output_deg(), self.params.remanence(self.session_time_s), tip);
        libm::atan2(f.b_t[1], f.b_t[0])
    }

    /// Start a trial: servos at rest at `cmd`, the catheter straight, then `SETTLE_S` of
    /// settling (not recorded, session time does not run). Draws a new camera phase.
    pub fn reset(&mut self, cmd: ServoCommand) {
        let cmd = cmd.clamped();
        self.servo1 = Servo::at_rest(self.params.servo1, cmd.servo1_deg);
        self.servo3 = Servo::at_rest(self.params.servo3, cmd.servo3_deg);
        self.chain = Chain::default();
        self.in_flight = vec![cmd; self.params.latency_split().0];
        self.camera_phase_s = self.rng.uniform() / self.params.camera.fps;
        let n = (SETTLE_S / self.params.substep_s).round() as usize;
        let rem = self.params.remanence(self.session_time_s);
        for _ in 0..n {
            self.substep(rem);
        }
    }

    fn substep(&mut self, remanence: f64) {
        let dt = self.params.substep_s;
        let a1 = self.servo1.advance(dt);
        let a3 = self.servo3.advance(dt);
        let p = &self.params;
        let clamp = p.clamp(a3);
        let pose = self.chain.pose(&p.catheter, &clamp);
        let field = p.field_at(a1, remanence, pose.points_m[catheter::LINKS]);
        let g = self.chain.forces(&p.catheter, &pose, &field);
        self.chain.relax(&p.catheter, &g, dt);
    }

    /// The tip's true position in the plate frame, m.
    pub fn tip_plate_m(&self) -> [f64; 2] {
        let clamp = self.params.clamp(self.servo3.output_deg());
        self.chain.pose(&self.params.catheter, &clamp).points_m[catheter::LINKS]
    }

    /// The tip's true position in the image frame, mm (no calibration error, no noise).
    pub fn tip_mm(&self) -> [f64; 2] {
        self.params.camera.ideal_mm(self.tip_plate_m())
    }

    /// Send `cmd` (clamped to the servos' ranges), run 100 ms, and return what the tracker
    /// reports at the end of the step, in the image frame (mm).
    pub fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        let cmd = cmd.clamped();
        self.in_flight.push(cmd);
        let arrived = self.in_flight.remove(0);
        let n = (PERIOD_S / self.params.substep_s).round() as usize;
        // A fractional latency: the servos hold the last command for that part of the period.
        let arrives_at = self.params.latency_split().1;
        // The frame the tracker reports was exposed `camera_phase_s` before the step's end.
        let frame_at = n - ((self.camera_phase_s / self.params.substep_s) as usize).min(n - 1);
        let mut frame_m = [0.0; 2];
        for i in 1..=n {
            if i == arrives_at + 1 {
                self.servo1.command(arrived.servo1_deg);
                self.servo3.command(arrived.servo3_deg);
            }
            let rem = self.params.remanence(self.session_time_s + i as f64 * self.params.substep_s);
            self.substep(rem);
            if i == frame_at {
                frame_m = self.tip_plate_m();
            }
        }
        self.session_time_s += PERIOD_S;
        self.params.camera.measure_mm(frame_m, &mut self.rng)
    }
}

impl Twin {
    /// Run one trial: settle at its first command, then step through all of them. Row `k` has
    /// the session time at which command `k` was sent and the position the tracker reported
    /// 100 ms later (the rig's send-wait-read loop).
    pub fn run_trial(&mut self, spec: &TrialSpec) -> TrialLog {
        self.run_from(spec, true, 0)
    }

    /// Run a trial as a session logs it, without a reset: the twin goes from where it is to
    /// the trial's first command in `transit_steps` unlogged steps (a ramp; the catheter's
    /// friction and creep state carry over), then runs the trial. The first trial of a twin
    /// that has run none is reset and settled as [`Twin::run_trial`] does.
    pub fn run_trial_in_session(&mut self, spec: &TrialSpec, transit_steps: usize) -> TrialLog {
        let fresh = self.session_time_s == 0.0;
        self.run_from(spec, fresh, transit_steps)
    }

    fn run_from(&mut self, spec: &TrialSpec, reset: bool, transit_steps: usize) -> TrialLog {
        let Some(first) = spec.commands.first() else {
            return TrialLog::default();
        };
        if reset {
            self.reset(*first);
        } else {
            let from = self.in_flight.last().copied().unwrap_or(ServoCommand::new(self.servo1.output_deg(), self.servo3.output_deg()));
            for k in 1..=transit_steps {
                let f = k as f64 / transit_steps as f64;
                let c =
                    ServoCommand::new(from.servo1_deg + f * (first.servo1_deg - from.servo1_deg), from.servo3_deg + f * (first.servo3_deg - from.servo3_deg));
                self.step(c.clamped());
            }
        }
        let samples = spec
            .commands
            .iter()
            .map(|c| {
                let c = c.clamped();
                let t_s = self.session_time_s;
                let [x_mm, y_mm] = self.step(c);
                Sample { t_s, servo1_deg: c.servo1_deg, servo2_deg: c.servo2_deg(), servo3_deg: c.servo3_deg, x_mm, y_mm }
            })
            .collect();
        TrialLog { samples }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chain is overdamped, so at rest it sits still from one 2 ms sub-step to the next. At
    /// full extension (Servo3 88 deg, the tip nearest the magnets) with Servo1 between -85 and
    /// -10 deg, explicit Euler once flipped it between two shapes 15 mm apart every sub-step,
    /// and the tracker saw one or the other by its frame's phase.
    #[test]
    fn the_chain_at_rest_does_not_flip_between_sub_steps() {
        let mut twin = Twin::nominal(5);
        for s3 in [0.0, 44.0, 80.0, 86.0, 88.0] {
            for k in 0..=52 {
                let c = ServoCommand::new(-175.0 + 5.0 * k as f64, s3);
                twin.reset(c);
                for _ in 0..5 {
                    twin.step(c);
                }
                let rem = twin.params.remanence(twin.session_time_s);
                let a = twin.tip_mm();
                twin.substep(rem);
                let b = twin.tip_mm();
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                assert!(d < 0.01, "at {c:?} the tip moved {d:.3} mm in one sub-step at rest");
            }
        }
    }

    /// While the servos move at full speed near full extension (where the chain once flipped),
    /// the tip never turns back between two sub-steps: the implicit step, once taken, does not
    /// leave an explicit one to overshoot again.
    #[test]
    fn the_moving_chain_does_not_zigzag_between_sub_steps() {
        let mut twin = Twin::nominal(5);
        let moves = [
            ((-175.0, 85.0), (88.0, 88.0)),
            ((85.0, -175.0), (86.0, 86.0)),
            ((-85.0, -10.0), (88.0, 88.0)),
            ((-10.0, -85.0), (80.0, 88.0)),
            ((-50.0, -50.0), (60.0, 88.0)),
            ((-20.0, -20.0), (88.0, 0.0)),
        ];
        for ((s1, s1_to), (s3, s3_to)) in moves {
            twin.reset(ServoCommand::new(s1, s3));
            twin.servo1.command(s1_to);
            twin.servo3.command(s3_to);
            let rem = twin.params.remanence(twin.session_time_s);
            let mut tips = vec![twin.tip_mm()];
            for _ in 0..500 {
                twin.substep(rem);
                tips.push(twin.tip_mm());
            }
            for (k, w) in tips.windows(3).enumerate() {
                let d0 = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
                let d1 = [w[2][0] - w[1][0], w[2][1] - w[1][1]];
                let back = d0[0] * d1[0] + d0[1] * d1[1] < 0.0;
                let zig = d0[0].hypot(d0[1]).min(d1[0].hypot(d1[1]));
                assert!(!back || zig < 0.005, "servo1 {s1} -> {s1_to}, servo3 {s3} -> {s3_to}: the tip turned back by {zig:.3} mm at sub-step {k}");
            }
        }
    }

    #[test]
    fn deterministic_from_seed() {
        let run = |seed| {
            let mut t = Twin::nominal(seed);
            (0..30).map(|k| t.step(ServoCommand::new(-45.0 + 2.0 * k as f64, 40.0))).collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn field_at_tip_turns_with_servo1() {
        let p = RigParams::default();
        let tip = [0.0, -0.12];
        let angles: Vec<f64> = (0..6)
            .map(|i| {
                let b = p.field_at(-175.0 + 52.0 * i as f64, 1.0, tip).b_t;
                libm::atan2(b[1], b[0]).to_degrees()
            })
            .collect();
        // The direction changes monotonically (modulo wrap) and spans well over 180 deg.
        let mut total = 0.0;
        for w in angles.windows(2) {
            let mut d = w[1] - w[0];
            if d > 180.0 {
                d -= 360.0;
            }
            if d < -180.0 {
                d += 360.0;
            }
            assert!(d.abs() > 10.0, "{angles:?}");
            total += d;
        }
        assert!(total.abs() > 180.0, "{angles:?}");
    }
}
