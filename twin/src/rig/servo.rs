//! A hobby servo with finite speed and the servo-side effects of the catalogue.
//!
//! The command passes the dead band, then gain and offset errors about the servo's mid-range,
//! then drives the motor: `d(theta)/dt = clamp((target - theta) / tau, -omega, omega)`, a
//! first-order position loop saturated at the no-load speed. What the servo drives follows
//! the motor through an optional gear play (backlash, a play operator of width `b`):
//! `out = max(theta - b/2, min(theta + b/2, out_prev))`.

/// Parameters of one servo (degrees and seconds).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoParams {
    /// Lowest command, deg.
    pub min_deg: f64,
    /// Highest command, deg.
    pub max_deg: f64,
    /// No-load speed, deg/s (a standard servo: 0.15 s / 60 deg = 400 deg/s).
    pub speed_deg_s: f64,
    /// Time constant of the position loop, s.
    pub tau_s: f64,
    /// Dead band half-width, deg (0: none).
    pub deadband_deg: f64,
    /// Gain error as a fraction (0.05 = turns 5 % too far), about mid-range.
    pub gain: f64,
    /// Offset, deg.
    pub offset_deg: f64,
    /// Total backlash width, deg (0: none).
    pub backlash_deg: f64,
}

impl ServoParams {
    /// An ideal servo over `[min_deg, max_deg]`.
    pub fn ideal(min_deg: f64, max_deg: f64) -> Self {
        ServoParams { min_deg, max_deg, speed_deg_s: 400.0, tau_s: 0.02, deadband_deg: 0.0, gain: 0.0, offset_deg: 0.0, backlash_deg: 0.0 }
    }
    fn mid_deg(&self) -> f64 {
        0.5 * (self.min_deg + self.max_deg)
    }
}

/// The state of one servo.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Servo {
    /// Parameters.
    pub params: ServoParams,
    /// Last command accepted past the dead band, deg.
    held_cmd_deg: f64,
    /// Motor angle, deg.
    motor_deg: f64,
    /// Output angle after the gear play, deg.
    out_deg: f64,
}

impl Servo {
    /// A servo at rest at `cmd_deg`.
    pub fn at_rest(params: ServoParams, cmd_deg: f64) -> Self {
        let mut s = Servo { params, held_cmd_deg: cmd_deg, motor_deg: 0.0, out_deg: 0.0 };
        s.motor_deg = s.target_deg();
        s.out_deg = s.motor_deg;
        s
    }

    fn target_deg(&self) -> f64 {
        let p = &self.params;
        p.mid_deg() + (1.0 + p.gain) * (self.held_cmd_deg - p.mid_deg()) + p.offset_deg
    }

    /// Send a new command (deg); the servo clamps it to its range and ignores it inside the
    /// dead band.
    pub fn command(&mut self, cmd_deg: f64) {
        let c = cmd_deg.clamp(self.params.min_deg, self.params.max_deg);
        if (c - self.held_cmd_deg).abs() > self.params.deadband_deg {
            self.held_cmd_deg = c;
        }
    }

    /// Advance by `dt_s`; returns the output angle in deg.
    pub fn advance(&mut self, dt_s: f64) -> f64 {
        let p = &self.params;
        let rate = ((self.target_deg() - self.motor_deg) / p.tau_s).clamp(-p.speed_deg_s, p.speed_deg_s);
        // Exact first-order step when unsaturated would need exp; dt << tau keeps Euler close.
        self.motor_deg += rate * dt_s;
        let half = 0.5 * p.backlash_deg;
        self.out_deg = self.out_deg.clamp(self.motor_deg - half, self.motor_deg + half);
        self.out_deg
    }

    /// Output angle, deg.
    pub fn output_deg(&self) -> f64 {
        self.out_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(s: &mut Servo, secs: f64) -> f64 {
        let n = (secs / 0.002).round() as usize;
        for _ in 0..n {
            s.advance(0.002);
        }
        s.output_deg()
    }

    #[test]
    fn reaches_its_command_at_finite_speed() {
        let mut s = Servo::at_rest(ServoParams::ideal(-175.0, 85.0), 0.0);
        s.command(60.0);
        let after_50ms = run(&mut s, 0.05);
        assert!(after_50ms < 21.0 && after_50ms > 15.0, "{after_50ms}");
        assert!((run(&mut s, 0.5) - 60.0).abs() < 1e-6);
    }

    #[test]
    fn clamps_to_range() {
        let mut s = Servo::at_rest(ServoParams::ideal(0.0, 88.0), 10.0);
        s.command(120.0);
        assert!((run(&mut s, 1.0) - 88.0).abs() < 1e-6);
    }

    #[test]
    fn backlash_leaves_half_the_play_after_a_reversal() {
        let mut p = ServoParams::ideal(-175.0, 85.0);
        p.backlash_deg = 2.0;
        let mut s = Servo::at_rest(p, 0.0);
        s.command(10.0);
        let up = run(&mut s, 1.0);
        assert!((up - 9.0).abs() < 1e-6, "{up}");
        s.command(0.0);
        let down = run(&mut s, 1.0);
        assert!((down - 1.0).abs() < 1e-6, "{down}");
    }

    #[test]
    fn deadband_gain_offset() {
        let mut p = ServoParams::ideal(-175.0, 85.0);
        p.deadband_deg = 1.0;
        let mut s = Servo::at_rest(p, -45.0);
        s.command(-44.5);
        assert!((run(&mut s, 1.0) + 45.0).abs() < 1e-9, "a change inside the dead band is ignored");
        let mut p = ServoParams::ideal(-175.0, 85.0);
        p.gain = 0.05;
        p.offset_deg = 2.0;
        let mut s = Servo::at_rest(p, 55.0);
        // mid-range -45: 100 deg above it becomes 105, plus 2 of offset.
        assert!((run(&mut s, 0.1) - (-45.0 + 105.0 + 2.0)).abs() < 1e-9);
    }
}
