//! The candidate effects as small parametric operators, generic rather than the twin's code:
//! parts of the model (a calibrated or grey-box surrogate runs them around its network), which
//! the diagnosis (`crate::diagnose`) fits.
//!
//! Command operators act on a servo's logged sequence before the surrogate sees it (a servo
//! effect on Servo1 moves Servo2 with it where Servo2 follows Servo1, as the paper's coupled
//! magnets do; a rig whose Servo2 is held or moves on its own keeps it, [`servo2_follows`]):
//! - latency `d`: `u'(t) = u(t - d)`, linearly interpolated, held at the first sample before it;
//! - gear play (backlash) of total width `w`: `z_k = clamp(z_{k-1}, u_k - w/2, u_k + w/2)`;
//! - dead band of half-width `b`: `z_k = u_k` if `|u_k - z_{k-1}| > b`, else `z_{k-1}`;
//! - gain `g` about the servo's mid-range `c`: `c + (1 + g)(u - c)`; offset `o`: `u + o`;
//! - Prandtl-Ishlinskii hysteresis: `u + sum_i a_i (play_{r_i}(u) - u)` over fixed thresholds.
//!
//! Position operators act on the predicted tip `p` (mm) after the surrogate. Each is linear in
//! its parameters given a centre, so it is fitted by least squares ([`features`]):
//! - camera offset `b`: `p + b`;
//! - camera scale `s` about a centre `c`: `c + (1 + s)(p - c)`, i.e. `p + s p + b` with `b = -s c`;
//! - camera rotation `th` about `c`: `c + R(th)(p - c)`, to first order `p + th J p + b`,
//!   `J` the quarter turn, `c = J b / th`;
//! - radial lens distortion about `c`: `p + k (p - c) |p - c|^2` (`k = k1 / f^2` for a
//!   focal length `f` in plate mm);
//! - drift: a mapping that changes linearly with session time, `p + t (A p + b)`.

use crate::rig::effects::ServoId;

/// The columns of the logged commands `cmd` a servo's effect moves: Servo1 moves Servo2 with
/// it where Servo2 follows Servo1 ([`servo2_follows`]).
fn columns(servo: ServoId, cmd: &[[f64; 3]]) -> &'static [usize] {
    match servo {
        ServoId::S1 if servo2_follows(cmd) => &[0, 1],
        ServoId::S1 => &[0],
        ServoId::S3 => &[2],
    }
}

/// Whether Servo2 follows Servo1 in `cmd` (the paper's rig: Servo2 = Servo1 + 180 deg): their
/// difference the same at every sample, and Servo2 moving wherever Servo1 does. A rig with one
/// actuator (Servo2 held) or with two independent ones does not.
pub fn servo2_follows(cmd: &[[f64; 3]]) -> bool {
    let Some(first) = cmd.first() else { return true };
    let d0 = first[1] - first[0];
    let same_gap = cmd.iter().all(|u| (u[1] - u[0] - d0).abs() <= 1e-6 * (1.0 + d0.abs()));
    let servo1_moves = cmd.iter().any(|u| u[0] != first[0]);
    same_gap && (servo1_moves || cmd.iter().all(|u| u[1] == first[1]))
}

/// The sequence of the servo's own column (Servo1 or Servo3).
pub fn servo_sequence(cmd: &[[f64; 3]], servo: ServoId) -> Vec<f64> {
    let c = columns(servo, &[])[0];
    cmd.iter().map(|u| u[c]).collect()
}

/// `cmd` with the servo's sequence replaced by `z` (Servo2 follows Servo1's change where it
/// follows Servo1 in `cmd`).
pub fn with_sequence(cmd: &[[f64; 3]], servo: ServoId, z: &[f64]) -> Vec<[f64; 3]> {
    let cols = columns(servo, cmd);
    cmd.iter()
        .zip(z)
        .map(|(u, &z)| {
            let mut v = *u;
            let d = z - u[cols[0]];
            for &c in cols {
                v[c] += d;
            }
            v
        })
        .collect()
}

/// A play operator of total width `w` (deg) over `u`, starting at rest on the first value.
pub fn play(u: &[f64], w: f64) -> Vec<f64> {
    let r = 0.5 * w;
    let mut z = u.first().copied().unwrap_or(0.0);
    u.iter()
        .map(|&x| {
            z = z.clamp(x - r, x + r);
            z
        })
        .collect()
}

/// A dead band of half-width `b` (deg): a new value closer than `b` to the held one is ignored.
pub fn deadband(u: &[f64], b: f64) -> Vec<f64> {
    let mut z = u.first().copied().unwrap_or(0.0);
    u.iter()
        .map(|&x| {
            if (x - z).abs() > b {
                z = x;
            }
            z
        })
        .collect()
}

/// Every column delayed by `d_s` seconds: `u(t - d)`, linear between samples, the first
/// sample's value before it.
pub fn delay(t_s: &[f64], cmd: &[[f64; 3]], d_s: f64) -> Vec<[f64; 3]> {
    let mut j = 0;
    t_s.iter()
        .map(|&t| {
            let tq = t - d_s;
            if tq <= t_s[0] {
                return cmd[0];
            }
            while j + 1 < t_s.len() && t_s[j + 1] <= tq {
                j += 1;
            }
            if j + 1 >= t_s.len() {
                return cmd[j];
            }
            let a = (tq - t_s[j]) / (t_s[j + 1] - t_s[j]);
            core::array::from_fn(|c| cmd[j][c] + a * (cmd[j + 1][c] - cmd[j][c]))
        })
        .collect()
}

/// Every column delayed by `d_s` seconds on servos that slew at `speed_deg_s`: each command
/// moved by how far a servo of that speed, reached by it `d_s` late, stands from one reached
/// on time, where the rig reads the tip (one period after sending, the period the row before
/// took: row `k` depends on rows up to `k` only, so a plant applies it step by step). A
/// servo moves toward its latest command at the speed, from the first command. At `d_s = 0`
/// the commands are unchanged; a whole period on servos that reach each command within it is
/// [`delay`]'s; below one period the servo catches up with a slow command within the period
/// and falls behind a fast one, as the rig does. A speed that is not positive and finite
/// gives the plain [`delay`].
pub fn slewed_delay(t_s: &[f64], cmd: &[[f64; 3]], d_s: f64, speed_deg_s: f64) -> Vec<[f64; 3]> {
    if !(speed_deg_s.is_finite() && speed_deg_s > 0.0) {
        return delay(t_s, cmd, d_s);
    }
    if t_s.is_empty() || d_s <= 0.0 {
        return cmd.to_vec();
    }
    let on_time = slewed_at(t_s, cmd, 0.0, speed_deg_s);
    let late = slewed_at(t_s, cmd, d_s, speed_deg_s);
    (0..t_s.len()).map(|k| core::array::from_fn(|c| cmd[k][c] + late[k][c] - on_time[k][c])).collect()
}

/// Where servos that slew at `speed_deg_s` toward commands `cmd` sent at `t_s` and arriving
/// `d_s` later stand when row `k`'s tip is read (`t_k` plus the period before it; the first
/// row's at its start, where every servo is at its command).
fn slewed_at(t_s: &[f64], cmd: &[[f64; 3]], d_s: f64, speed_deg_s: f64) -> Vec<[f64; 3]> {
    let (mut pos, mut target, mut now) = (cmd[0], cmd[0], t_s[0] + d_s);
    let mut next = 1;
    let advance = |pos: &mut [f64; 3], target: &[f64; 3], from: f64, to: f64| {
        let reach = speed_deg_s * (to - from).max(0.0);
        for c in 0..3 {
            pos[c] += (target[c] - pos[c]).clamp(-reach, reach);
        }
    };
    (0..t_s.len())
        .map(|k| {
            let read = if k == 0 { t_s[0] } else { t_s[k] + (t_s[k] - t_s[k - 1]) };
            // The commands up to row k that arrive before this read, each slewed toward in turn.
            while next <= k && t_s[next] + d_s < read {
                let at = t_s[next] + d_s;
                advance(&mut pos, &target, now, at);
                (now, target) = (at, cmd[next]);
                next += 1;
            }
            advance(&mut pos, &target, now, read);
            now = now.max(read);
            pos
        })
        .collect()
}

/// The quarter turn `J p = (-p_y, p_x)`.
pub fn quarter_turn(p: [f64; 2]) -> [f64; 2] {
    [-p[1], p[0]]
}

/// The regressors of a position operator at one sample: the operator's correction is
/// `sum_j theta_j f_j`, each `f_j` a 2-vector, for the predicted tip `p` (mm), session time
/// `t_s` and, for the distortion, a centre `c`.
pub fn features(kind: PositionKind, p: [f64; 2], t_s: f64, c: [f64; 2]) -> Vec<[f64; 2]> {
    const EX: [f64; 2] = [1.0, 0.0];
    const EY: [f64; 2] = [0.0, 1.0];
    match kind {
        PositionKind::Offset => vec![EX, EY],
        PositionKind::Scale => vec![p, EX, EY],
        PositionKind::Rotation => vec![quarter_turn(p), EX, EY],
        PositionKind::Distortion => {
            let d = [p[0] - c[0], p[1] - c[1]];
            let r2 = d[0] * d[0] + d[1] * d[1];
            vec![[d[0] * r2, d[1] * r2]]
        }
        PositionKind::Drift => {
            let h = t_s / 3600.0;
            vec![[h * p[0], 0.0], [h * p[1], 0.0], [0.0, h * p[0]], [0.0, h * p[1]], [h, 0.0], [0.0, h]]
        }
    }
}

/// The position operators of the library.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionKind {
    /// Camera offset.
    Offset,
    /// Camera scale about a centre.
    Scale,
    /// Camera rotation about a centre.
    Rotation,
    /// Radial lens distortion about a centre.
    Distortion,
    /// Linear drift with session time (hours in the regressors).
    Drift,
}

/// Which command operator.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandKind {
    /// Delay of every servo, s.
    Latency,
    /// Gear play of total width, deg.
    Backlash,
    /// Dead band half-width, deg.
    Deadband,
    /// Gain error, percent about mid-range.
    Gain,
    /// Offset, deg.
    Offset,
    /// A play of total width, deg, on Servo1's command, fed in Servo2's place: Servo2 follows
    /// Servo1, so its channel holds nothing of its own, and the grey-box surrogate
    /// ([`crate::surrogate::grey_box`]) gives the network Servo1 both as commanded and through
    /// the play.
    CoupledPlay,
}

/// A fitted operator: enough to predict any trial with it in place.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Operator {
    /// Nothing: the surrogate as it is.
    Identity,
    /// A command operator with its parameter (on `servo`, or every servo for latency).
    Command {
        /// Which operator.
        kind: CommandKind,
        /// Its servo (`None`: all, the latency).
        servo: Option<ServoId>,
        /// Its parameter (s, deg or percent, see [`CommandKind`]).
        theta: f64,
        /// The servo's mid-range (gain), deg.
        mid_deg: f64,
        /// The latency on servos known to slew at this speed, deg/s ([`slewed_delay`]);
        /// `None`: a plain delay of the commands ([`delay`]).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        speed_deg_s: Option<f64>,
    },
    /// Prandtl-Ishlinskii hysteresis on each servo's command: weights per threshold.
    Hysteresis {
        /// Play half-widths, deg.
        thresholds_deg: Vec<f64>,
        /// Weights for Servo1 and Servo3, one per threshold.
        weights: [Vec<f64>; 2],
    },
    /// A position operator: coefficients of [`features`] and its centre.
    Position {
        /// Which operator.
        kind: PositionKind,
        /// Coefficients.
        theta: Vec<f64>,
        /// Centre of the distortion, mm.
        centre_mm: [f64; 2],
    },
}

impl Operator {
    /// Commands `cmd` at times `t_s` with the operator in place (command operators only).
    pub fn commands(&self, t_s: &[f64], cmd: &[[f64; 3]]) -> Option<Vec<[f64; 3]>> {
        match self {
            Operator::Command { kind, servo, theta, mid_deg, speed_deg_s } => Some(match (kind, servo) {
                (CommandKind::CoupledPlay, _) => {
                    let z = play(&servo_sequence(cmd, ServoId::S1), *theta);
                    cmd.iter().zip(z).map(|(u, z)| [u[0], u[1] + z - u[0], u[2]]).collect()
                }
                (CommandKind::Latency, _) | (_, None) => match speed_deg_s {
                    Some(v) => slewed_delay(t_s, cmd, *theta, *v),
                    None => delay(t_s, cmd, *theta),
                },
                (k, Some(s)) => {
                    let u = servo_sequence(cmd, *s);
                    let z = command_change(*k, &u, *theta, *mid_deg);
                    with_sequence(cmd, *s, &z)
                }
            }),
            Operator::Hysteresis { thresholds_deg, weights } => {
                let mut c = cmd.to_vec();
                for (s, w) in [ServoId::S1, ServoId::S3].into_iter().zip(weights) {
                    let u = servo_sequence(&c, s);
                    let z = pi_sequence(&u, thresholds_deg, w);
                    c = with_sequence(&c, s, &z);
                }
                Some(c)
            }
            _ => None,
        }
    }
}

/// `p` with a position operator's correction added.
pub fn position_corrected(kind: PositionKind, theta: &[f64], c: [f64; 2], p: [f64; 2], t_s: f64) -> [f64; 2] {
    let f = features(kind, p, t_s, c);
    let mut q = p;
    for (th, fj) in theta.iter().zip(&f) {
        q[0] += th * fj[0];
        q[1] += th * fj[1];
    }
    q
}

/// Commands at times `t_s` through a chain of operators (a prior, or a
/// [`super::calibration::Calibration`]): each command operator in order.
pub fn chain_commands(chain: &[Operator], t_s: &[f64], cmd: &[[f64; 3]]) -> Vec<[f64; 3]> {
    chain.iter().fold(cmd.to_vec(), |c, op| op.commands(t_s, &c).unwrap_or(c))
}

/// A predicted tip through a chain's position operators, in reverse order (the chain's first
/// operator is the outermost).
pub fn chain_tip(chain: &[Operator], p: [f64; 2], t_s: f64) -> [f64; 2] {
    chain.iter().rev().fold(p, |q, op| match op {
        Operator::Position { kind, theta, centre_mm } => position_corrected(*kind, theta, *centre_mm, q, t_s),
        _ => q,
    })
}

/// A servo's sequence after a one-servo command operator.
pub fn command_change(kind: CommandKind, u: &[f64], theta: f64, mid_deg: f64) -> Vec<f64> {
    match kind {
        CommandKind::Backlash | CommandKind::CoupledPlay => play(u, theta),
        CommandKind::Deadband => deadband(u, theta),
        CommandKind::Gain => u.iter().map(|x| mid_deg + (1.0 + theta / 100.0) * (x - mid_deg)).collect(),
        CommandKind::Offset => u.iter().map(|x| x + theta).collect(),
        CommandKind::Latency => u.to_vec(),
    }
}

/// `u + sum_i w_i (play_{2 r_i}(u) - u)`.
fn pi_sequence(u: &[f64], thresholds: &[f64], w: &[f64]) -> Vec<f64> {
    let mut z = u.to_vec();
    for (r, wi) in thresholds.iter().zip(w) {
        for (zk, (pk, uk)) in z.iter_mut().zip(play(u, 2.0 * r).iter().zip(u)) {
            *zk += wi * (pk - uk);
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo2_moves_with_servo1_only_where_it_follows_it() {
        let coupled = [[0.0, 180.0, 5.0], [2.0, 182.0, 5.0], [4.0, 184.0, 5.0]];
        let one_actuator = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0]];
        let independent = [[0.0, 10.0, 0.0], [2.0, 11.0, 0.0], [4.0, 18.0, 0.0]];
        assert!(servo2_follows(&coupled) && !servo2_follows(&one_actuator) && !servo2_follows(&independent));
        assert!(servo2_follows(&[[1.0, 181.0, 0.0], [1.0, 181.0, 0.0]]), "both held: the paper's rig at rest");
        let z = [1.0, 3.0, 5.0];
        assert_eq!(with_sequence(&coupled, ServoId::S1, &z).iter().map(|u| u[1]).collect::<Vec<_>>(), vec![181.0, 183.0, 185.0]);
        assert_eq!(with_sequence(&one_actuator, ServoId::S1, &z).iter().map(|u| (u[0], u[1])).collect::<Vec<_>>(), vec![(1.0, 0.0), (3.0, 0.0), (5.0, 0.0)]);
    }

    #[test]
    fn play_lags_by_half_its_width_and_holds_on_reversal() {
        let u = [0.0, 2.0, 4.0, 3.0, 2.0, 0.0];
        assert_eq!(play(&u, 2.0), vec![0.0, 1.0, 3.0, 3.0, 3.0, 1.0]);
        assert_eq!(deadband(&[0.0, 0.5, 1.5, 1.0, 3.0], 1.0), vec![0.0, 0.0, 1.5, 1.5, 3.0]);
    }

    #[test]
    fn delay_interpolates_and_holds_the_first_value() {
        let t = [0.0, 0.1, 0.2, 0.3];
        let cmd: Vec<[f64; 3]> = (0..4).map(|k| [k as f64, 0.0, 10.0 * k as f64]).collect();
        let d = delay(&t, &cmd, 0.15);
        assert_eq!(d[0], cmd[0]);
        assert_eq!(d[1], cmd[0]);
        assert!((d[2][0] - 0.5).abs() < 1e-12 && (d[3][2] - 15.0).abs() < 1e-9);
    }

    #[test]
    fn a_slewed_delay_falls_behind_only_where_the_servo_cannot_catch_up() {
        let t: Vec<f64> = (0..6).map(|k| 0.1 * k as f64).collect();
        // A 2 deg step (reached in 5 ms at 400 deg/s) and a 30 deg one (75 ms) on Servo1.
        let cmd: Vec<[f64; 3]> = [0.0, 0.0, 2.0, 2.0, 32.0, 32.0].iter().map(|&u| [u, 180.0 + u, 10.0]).collect();
        assert_eq!(slewed_delay(&t, &cmd, 0.0, 400.0), cmd, "no delay, no change");
        let d = slewed_delay(&t, &cmd, 0.05, 400.0);
        // 50 ms late, the small step is still reached within the period; the large one is 50 %
        // short of where the on-time servo stands (30 deg at 0.1 s; the late one 20 deg).
        assert!((d[2][0] - 2.0).abs() < 1e-9, "{:?}", d[2]);
        assert!((d[4][0] - 22.0).abs() < 1e-9 && (d[4][1] - 202.0).abs() < 1e-9, "{:?}", d[4]);
        assert!((d[5][0] - 32.0).abs() < 1e-9 && d.iter().all(|c| c[2] == 10.0));
        // A whole period on servos that reach every command within it is the plain delay.
        let whole = slewed_delay(&t, &cmd, 0.1, 4000.0);
        let plain = delay(&t, &cmd, 0.1);
        assert!(whole.iter().zip(&plain).all(|(a, b)| (0..3).all(|c| (a[c] - b[c]).abs() < 1e-6)), "{whole:?} against {plain:?}");
    }

    #[test]
    fn servo1_moves_servo2_with_it() {
        let cmd = [[-45.0, 135.0, 40.0]];
        assert_eq!(with_sequence(&cmd, ServoId::S1, &[-40.0]), vec![[-40.0, 140.0, 40.0]]);
        assert_eq!(with_sequence(&cmd, ServoId::S3, &[42.0]), vec![[-45.0, 135.0, 42.0]]);
    }
}
