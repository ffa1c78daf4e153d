//! The paper's evaluations (section V): point regulation over randomised initial states
//! (Table IV) and path following along the line and half-sine paths, with their metrics.

use serde::{Deserialize, Serialize};

use crate::agents::Controller;
use crate::env::{distance, random_command, CatheterEnv, Observation, Plant};
use crate::rig::{ServoCommand, MAX_STEP_DEG};
use crate::rng::Rng;

/// The paper's regulation goal, mm.
pub const REGULATION_GOAL_MM: [f64; 2] = [20.0, -10.0];

/// Seed of the shared initial states.
pub const STARTS_SEED: u64 = 2025;

/// `n` random servo configurations from `seed`: the initial states every controller shares.
pub fn initial_states(n: usize, seed: u64) -> Vec<ServoCommand> {
    let mut rng = Rng::derive(seed, 0x57a7);
    (0..n).map(|_| random_command(&mut rng)).collect()
}

/// One regulation episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Where it started.
    pub start: ServoCommand,
    /// The goal was reached (distance < ε) before Tmax.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// The fewest steps of at most [`MAX_STEP_DEG`] per servo from `start` to the configuration
    /// the episode ended in: `ceil(max(|Δθ1|, |Δθ3|) / 5 deg)` (θ2 moves with θ1).
    pub min_steps: usize,
    /// `|ex|, |ey|` at the end, mm (the tip's position, before any observation noise).
    pub final_error_mm: [f64; 2],
    /// Tip positions (before observation noise), mm, from the reset on.
    pub trajectory_mm: Vec<[f64; 2]>,
}

/// Final errors over the successful episodes, mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FinalError {
    /// Mean `|ex|`.
    pub x: f64,
    /// Mean `|ey|`.
    pub y: f64,
    /// Mean `‖e‖`.
    pub norm: f64,
}

/// Table IV for one controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegulationSummary {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that reached the goal.
    pub success_rate: f64,
    /// Mean steps of the successful episodes.
    pub avg_steps_to_success: f64,
    /// Mean of their [`Episode::min_steps`]: the 5 deg/step limit's lower bound on the steps.
    pub avg_min_steps: f64,
    /// Over successes.
    pub final_error_mm: FinalError,
}

/// Run `ctrl` from the observation `o` until the episode terminates or is truncated; calls
/// `visit` with the tip's true position after each step. Returns whether it terminated (the
/// goal reached) and the last observation (its `t` is the steps taken).
fn run_episode<P: Plant>(
    env: &mut CatheterEnv<P>,
    ctrl: &mut dyn Controller,
    mut o: Observation,
    mut visit: impl FnMut([f64; 2]),
) -> (bool, Observation) {
    loop {
        let r = env.step(ctrl.act(&o));
        o = r.obs;
        visit(env.true_position_mm());
        if r.terminated || r.truncated {
            return (r.terminated, o);
        }
    }
}

/// Regulate from each of `starts` to `goal_mm`; episode `k` uses noise seed `seed + k`.
pub fn regulation<P: Plant>(
    env: &mut CatheterEnv<P>,
    ctrl: &mut dyn Controller,
    starts: &[ServoCommand],
    goal_mm: [f64; 2],
    seed: u64,
) -> (RegulationSummary, Vec<Episode>) {
    let mut episodes = Vec::with_capacity(starts.len());
    for (k, &start) in starts.iter().enumerate() {
        let o = env.reset_to(start, goal_mm, seed + k as u64);
        let mut traj = vec![env.true_position_mm()];
        let (success, o) = run_episode(env, ctrl, o, |p| traj.push(p));
        let p = env.true_position_mm();
        let e = [(p[0] - goal_mm[0]).abs(), (p[1] - goal_mm[1]).abs()];
        let min_steps = min_steps(start.clamped(), o.command);
        episodes.push(Episode { start, success, steps: o.t, min_steps, final_error_mm: e, trajectory_mm: traj });
    }
    (summarise(&episodes), episodes)
}

/// The fewest steps of at most [`MAX_STEP_DEG`] per servo from `a` to `b`.
pub fn min_steps(a: ServoCommand, b: ServoCommand) -> usize {
    let d = (a.servo1_deg - b.servo1_deg).abs().max((a.servo3_deg - b.servo3_deg).abs());
    // A hair below a whole step counts as that step (the servo sums carry rounding).
    libm::ceil(d / MAX_STEP_DEG - 1e-9).max(0.0) as usize
}

/// Validation episodes (for model selection during training, never the evaluation's):
/// `n` episodes from `env.reset(seed + k)` (random start and, with [`crate::env::GoalMode::Random`],
/// random goal). Returns (success rate, mean final distance to the goal in mm).
pub fn validation<P: Plant>(env: &mut CatheterEnv<P>, ctrl: &mut dyn Controller, n: usize, seed: u64) -> (f64, f64) {
    let (mut ok, mut dist) = (0usize, 0.0);
    for k in 0..n {
        let o = env.reset(seed + k as u64);
        let (success, o) = run_episode(env, ctrl, o, |_| {});
        ok += usize::from(success);
        dist += distance(env.true_position_mm(), o.goal_mm);
    }
    (ok as f64 / n.max(1) as f64, dist / n.max(1) as f64)
}

/// Table IV's figures from the episodes.
pub fn summarise(episodes: &[Episode]) -> RegulationSummary {
    let ok: Vec<&Episode> = episodes.iter().filter(|e| e.success).collect();
    let n = ok.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Episode) -> f64| if ok.is_empty() { f64::NAN } else { ok.iter().map(|e| f(e)).sum::<f64>() / n };
    RegulationSummary {
        episodes: episodes.len(),
        success_rate: ok.len() as f64 / episodes.len().max(1) as f64,
        avg_steps_to_success: mean(&|e| e.steps as f64),
        avg_min_steps: mean(&|e| e.min_steps as f64),
        final_error_mm: FinalError {
            x: mean(&|e| e.final_error_mm[0]),
            y: mean(&|e| e.final_error_mm[1]),
            norm: mean(&|e| libm::hypot(e.final_error_mm[0], e.final_error_mm[1])),
        },
    }
}

/// The paper's reference paths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathKind {
    /// (20, -10) to (30, -30) mm: `X = 20 + 10 t`, `Y = -10 - 20 t`.
    Line,
    /// `X = 20 + 8 sin(π t)`, `Y = -10 - 20 t`.
    HalfSine,
}

impl std::str::FromStr for PathKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "line" => Ok(PathKind::Line),
            "half-sine" => Ok(PathKind::HalfSine),
            _ => Err(format!("unknown path '{s}' (expected line or half-sine)")),
        }
    }
}

/// `n` waypoints at `t = i / (n - 1)`, mm (the paper: n = 60).
pub fn waypoints(kind: PathKind, n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let t = i as f64 / (n.max(2) - 1) as f64;
            match kind {
                PathKind::Line => [20.0 + 10.0 * t, -10.0 - 20.0 * t],
                PathKind::HalfSine => [20.0 + 8.0 * libm::sin(core::f64::consts::PI * t), -10.0 - 20.0 * t],
            }
        })
        .collect()
}

/// When a waypoint counts as reached and when the next one starts; the same for every
/// controller. The controller regulates to waypoint `i` until the tip is within `reach_mm` of it
/// (the tip's position, before observation noise) or it has used its step budget (`first_steps` for the first waypoint, approached from the
/// start configuration; `steps_per_waypoint` after); then waypoint `i + 1` becomes the goal.
/// The error recorded for waypoint `i` is the tip's distance to it at that moment.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathRule {
    /// Distance that counts as reached, mm.
    pub reach_mm: f64,
    /// Step budget per waypoint after the first.
    pub steps_per_waypoint: usize,
    /// Step budget for the first waypoint.
    pub first_steps: usize,
}

impl Default for PathRule {
    fn default() -> Self {
        PathRule { reach_mm: 0.1, steps_per_waypoint: 10, first_steps: 150 }
    }
}

/// The start configuration of the path runs (the twin's rest pose).
pub const PATH_START: ServoCommand = ServoCommand { servo1_deg: -45.0, servo3_deg: 0.0 };

/// A path run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathResult {
    /// The paper's `ē = (1/N) Σ ‖x_i - x_i*‖`, mm.
    pub mean_error_mm: f64,
    /// Largest per-waypoint error, mm.
    pub max_error_mm: f64,
    /// Waypoints reached within `reach_mm`.
    pub reached: usize,
    /// Per-waypoint errors, mm.
    pub errors_mm: Vec<f64>,
    /// The waypoints, mm.
    pub waypoints_mm: Vec<[f64; 2]>,
    /// Tip positions at every step, mm.
    pub trajectory_mm: Vec<[f64; 2]>,
    /// Steps taken in all.
    pub steps: usize,
}

/// Follow `wps` from rest at `start` under `rule`; `seed` fixes the noise.
pub fn follow_path<P: Plant>(
    env: &mut CatheterEnv<P>,
    ctrl: &mut dyn Controller,
    wps: &[[f64; 2]],
    start: ServoCommand,
    rule: &PathRule,
    seed: u64,
) -> PathResult {
    env.reset_to(start, wps[0], seed);
    let mut traj = vec![env.true_position_mm()];
    let mut errors = Vec::with_capacity(wps.len());
    let mut reached = 0;
    for (i, &w) in wps.iter().enumerate() {
        let mut o = env.set_goal(w);
        let budget = if i == 0 { rule.first_steps } else { rule.steps_per_waypoint };
        let mut used = 0;
        while distance(env.true_position_mm(), w) >= rule.reach_mm && used < budget {
            o = env.step(ctrl.act(&o)).obs;
            traj.push(env.true_position_mm());
            used += 1;
        }
        let e = distance(env.true_position_mm(), w);
        reached += usize::from(e < rule.reach_mm);
        errors.push(e);
    }
    let n = errors.len().max(1) as f64;
    PathResult {
        mean_error_mm: errors.iter().sum::<f64>() / n,
        max_error_mm: errors.iter().cloned().fold(0.0, f64::max),
        reached,
        errors_mm: errors,
        waypoints_mm: wps.to_vec(),
        steps: traj.len() - 1,
        trajectory_mm: traj,
    }
}

/// The evaluations over an environment of any plant, behind one object (so a front end can
/// pick the plant at run time).
pub trait Evaluate {
    /// Set ε, mm.
    fn set_epsilon(&mut self, epsilon_mm: f64);
    /// [`regulation`].
    fn regulation(&mut self, ctrl: &mut dyn Controller, starts: &[ServoCommand], goal_mm: [f64; 2], seed: u64) -> (RegulationSummary, Vec<Episode>);
    /// [`follow_path`].
    fn path(&mut self, ctrl: &mut dyn Controller, wps: &[[f64; 2]], start: ServoCommand, rule: &PathRule, seed: u64) -> PathResult;
}

impl<P: Plant> Evaluate for CatheterEnv<P> {
    fn set_epsilon(&mut self, epsilon_mm: f64) {
        self.cfg.epsilon_mm = epsilon_mm;
    }
    fn regulation(&mut self, ctrl: &mut dyn Controller, starts: &[ServoCommand], goal_mm: [f64; 2], seed: u64) -> (RegulationSummary, Vec<Episode>) {
        regulation(self, ctrl, starts, goal_mm, seed)
    }
    fn path(&mut self, ctrl: &mut dyn Controller, wps: &[[f64; 2]], start: ServoCommand, rule: &PathRule, seed: u64) -> PathResult {
        follow_path(self, ctrl, wps, start, rule, seed)
    }
}
