//! gymnasium's CartPole-v1 and Pendulum-v1 dynamics, to check the algorithms against published
//! results (`catheter bench rl-sanity`). Same constants, integrators, rewards, termination and
//! truncation as gymnasium 1.x; resets draw from our seeded RNG instead of NumPy's.

use super::RlEnv;
use crate::rng::Rng;

/// CartPole-v1: push the cart left or right (action `[0]` or `[1]`; > 0.5 pushes right) to keep
/// the pole up; +1 per step, terminated past 12 deg or 2.4 m, truncated at 500 steps.
#[derive(Clone, Debug, Default)]
pub struct CartPole {
    s: [f64; 4],
    t: usize,
}

impl CartPole {
    const GRAVITY: f64 = 9.8;
    const MASS_CART: f64 = 1.0;
    const MASS_POLE: f64 = 0.1;
    const HALF_LENGTH: f64 = 0.5;
    const FORCE: f64 = 10.0;
    const TAU: f64 = 0.02;
    const THETA_LIMIT: f64 = 12.0 * 2.0 * core::f64::consts::PI / 360.0;
    const X_LIMIT: f64 = 2.4;
    fn obs(&self) -> Vec<f32> {
        self.s.iter().map(|v| *v as f32).collect()
    }
}

impl RlEnv for CartPole {
    fn obs_dim(&self) -> usize {
        4
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn act_high(&self) -> Vec<f32> {
        vec![1.0]
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = Rng::derive(seed, 0xca27);
        self.s = core::array::from_fn(|_| rng.range(-0.05, 0.05));
        self.t = 0;
        self.obs()
    }
    fn step(&mut self, action: &[f32]) -> (Vec<f32>, f64, bool, bool) {
        let [x, x_dot, th, th_dot] = self.s;
        let force = if action[0] > 0.5 { Self::FORCE } else { -Self::FORCE };
        let (c, s) = (libm::cos(th), libm::sin(th));
        let total = Self::MASS_CART + Self::MASS_POLE;
        let pm_l = Self::MASS_POLE * Self::HALF_LENGTH;
        let temp = (force + pm_l * th_dot * th_dot * s) / total;
        let th_acc = (Self::GRAVITY * s - c * temp) / (Self::HALF_LENGTH * (4.0 / 3.0 - Self::MASS_POLE * c * c / total));
        let x_acc = temp - pm_l * th_acc * c / total;
        // Explicit Euler, as gymnasium's default.
        self.s = [x + Self::TAU * x_dot, x_dot + Self::TAU * x_acc, th + Self::TAU * th_dot, th_dot + Self::TAU * th_acc];
        self.t += 1;
        let terminated = self.s[0].abs() > Self::X_LIMIT || self.s[2].abs() > Self::THETA_LIMIT;
        (self.obs(), 1.0, terminated, !terminated && self.t >= 500)
    }
}

/// Pendulum-v1: swing a pendulum up with torque in [-2, 2]; observation
/// `[cos θ, sin θ, θ̇]`, reward `-(θ² + 0.1 θ̇² + 0.001 u²)`, truncated at 200 steps.
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    th: f64,
    th_dot: f64,
    t: usize,
}

impl Pendulum {
    fn obs(&self) -> Vec<f32> {
        vec![libm::cos(self.th) as f32, libm::sin(self.th) as f32, self.th_dot as f32]
    }
}

/// Angle wrapped to [-π, π).
fn angle_normalize(x: f64) -> f64 {
    use core::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl RlEnv for Pendulum {
    fn obs_dim(&self) -> usize {
        3
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn act_high(&self) -> Vec<f32> {
        vec![2.0]
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = Rng::derive(seed, 0x9e4d);
        self.th = rng.range(-core::f64::consts::PI, core::f64::consts::PI);
        self.th_dot = rng.range(-1.0, 1.0);
        self.t = 0;
        self.obs()
    }
    fn step(&mut self, action: &[f32]) -> (Vec<f32>, f64, bool, bool) {
        const G: f64 = 10.0;
        const M: f64 = 1.0;
        const L: f64 = 1.0;
        const DT: f64 = 0.05;
        let u = (action[0] as f64).clamp(-2.0, 2.0);
        let cost = angle_normalize(self.th).powi(2) + 0.1 * self.th_dot * self.th_dot + 0.001 * u * u;
        let th_dot = (self.th_dot + (3.0 * G / (2.0 * L) * libm::sin(self.th) + 3.0 / (M * L * L) * u) * DT).clamp(-8.0, 8.0);
        self.th += th_dot * DT;
        self.th_dot = th_dot;
        self.t += 1;
        (self.obs(), -cost, false, self.t >= 200)
    }
}

/// Mean return of `episodes` episodes of `act` on `env`, seeds `seed..seed + episodes`.
pub fn mean_return(env: &mut dyn RlEnv, episodes: usize, seed: u64, mut act: impl FnMut(&[f32]) -> Vec<f32>) -> f64 {
    let mut total = 0.0;
    for k in 0..episodes {
        let mut obs = env.reset(seed + k as u64);
        loop {
            let (o, r, term, trunc) = env.step(&act(&obs));
            total += r;
            obs = o;
            if term || trunc {
                break;
            }
        }
    }
    total / episodes as f64
}
