//! The paper's evaluations (section V): point regulation over randomised initial states
//! (Table IV) and path following along the line and half-sine paths, with their metrics.

use serde::{Deserialize, Serialize};

use crate::agents::Controller;
use crate::env::{distance, random_command, CatheterEnv, Observation, Plant, StepResult};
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

/// One step of a task: the action the controller chose and what the environment did with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskStep {
    /// The controller's action, deg.
    pub action_deg: [f64; 2],
    /// The environment's outcome.
    pub result: StepResult,
    /// The tip's position after the step (before observation noise), mm.
    pub true_mm: [f64; 2],
}

impl TaskStep {
    /// `ctrl` acts on `o`, the environment steps; `o` becomes the new observation and the tip's
    /// position joins `trajectory_mm`.
    fn take<P: Plant>(env: &mut CatheterEnv<P>, ctrl: &mut dyn Controller, o: &mut Observation, trajectory_mm: &mut Vec<[f64; 2]>) -> TaskStep {
        let action_deg = ctrl.act(o);
        let result = env.step(action_deg);
        *o = result.obs;
        let true_mm = env.true_position_mm();
        trajectory_mm.push(true_mm);
        TaskStep { action_deg, result, true_mm }
    }
}

/// One regulation episode, stepped one step at a time (the page watches it; [`regulation`]
/// runs it to the end). It always takes at least one step, then ends when the tip is within ε
/// (success) or at Tmax.
#[derive(Clone, Debug)]
pub struct RegulationRun {
    start: ServoCommand,
    o: Observation,
    trajectory_mm: Vec<[f64; 2]>,
    steps: usize,
    success: Option<bool>,
}

impl RegulationRun {
    /// Reset `env` at rest at `start` with `goal_mm`; `seed` fixes the noise (and the twin).
    pub fn new<P: Plant>(env: &mut CatheterEnv<P>, start: ServoCommand, goal_mm: [f64; 2], seed: u64) -> Self {
        let o = env.reset_to(start, goal_mm, seed);
        // The start as given (the observation holds it clamped).
        RegulationRun { start, ..Self::from_reset(env, o) }
    }

    /// The episode of an environment just reset (by [`CatheterEnv::reset`] or
    /// [`CatheterEnv::reset_to`]) to the observation `o`.
    pub fn from_reset<P: Plant>(env: &CatheterEnv<P>, o: Observation) -> Self {
        RegulationRun { start: o.command, o, trajectory_mm: vec![env.true_position_mm()], steps: 0, success: None }
    }

    /// One step of `ctrl`, or `None` once the episode has ended.
    pub fn step<P: Plant>(&mut self, env: &mut CatheterEnv<P>, ctrl: &mut dyn Controller) -> Option<TaskStep> {
        if self.success.is_some() {
            return None;
        }
        let s = TaskStep::take(env, ctrl, &mut self.o, &mut self.trajectory_mm);
        self.steps += 1;
        if s.result.terminated || s.result.truncated {
            self.success = Some(s.result.terminated);
        }
        Some(s)
    }

    /// Move the goal mid-episode (a visitor dragging it): Tmax counts again from here.
    pub fn retarget<P: Plant>(&mut self, env: &mut CatheterEnv<P>, goal_mm: [f64; 2]) {
        if self.success.is_none() {
            self.o = env.set_goal(goal_mm);
        }
    }

    /// The episode has ended.
    pub fn finished(&self) -> bool {
        self.success.is_some()
    }

    /// What the controller observes before the next step.
    pub fn observation(&self) -> &Observation {
        &self.o
    }

    /// The episode has ended within ε of the goal.
    pub fn succeeded(&self) -> bool {
        self.success == Some(true)
    }

    /// The goal now (it moves when the episode is re-targeted), mm.
    pub fn goal_mm(&self) -> [f64; 2] {
        self.o.goal_mm
    }

    /// The episode so far (its `success` is false until it has succeeded).
    pub fn episode(&self) -> Episode {
        let p = *self.trajectory_mm.last().expect("the reset position");
        let g = self.o.goal_mm;
        Episode {
            start: self.start,
            success: self.succeeded(),
            steps: self.steps,
            min_steps: min_steps(self.start.clamped(), self.o.command),
            final_error_mm: [(p[0] - g[0]).abs(), (p[1] - g[1]).abs()],
            trajectory_mm: self.trajectory_mm.clone(),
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
        let mut run = RegulationRun::new(env, start, goal_mm, seed + k as u64);
        while run.step(env, ctrl).is_some() {}
        episodes.push(run.episode());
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
        let mut run = RegulationRun::from_reset(env, o);
        while run.step(env, ctrl).is_some() {}
        ok += usize::from(run.succeeded());
        dist += distance(env.true_position_mm(), run.goal_mm());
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

/// A path run, stepped one step at a time under the waypoint rule ([`follow_path`] runs it to
/// the end).
#[derive(Clone, Debug)]
pub struct PathRun {
    wps: Vec<[f64; 2]>,
    rule: PathRule,
    i: usize,
    used: usize,
    o: Observation,
    errors: Vec<f64>,
    reached: usize,
    trajectory_mm: Vec<[f64; 2]>,
}

impl PathRun {
    /// Reset `env` at rest at `start` with the first waypoint as the goal; `seed` fixes the
    /// noise (and the twin). `wps` must not be empty.
    pub fn new<P: Plant>(env: &mut CatheterEnv<P>, wps: &[[f64; 2]], start: ServoCommand, rule: &PathRule, seed: u64) -> Self {
        assert!(!wps.is_empty(), "a path has at least one waypoint");
        env.reset_to(start, wps[0], seed);
        let o = env.set_goal(wps[0]);
        PathRun {
            wps: wps.to_vec(),
            rule: *rule,
            i: 0,
            used: 0,
            o,
            errors: Vec::with_capacity(wps.len()),
            reached: 0,
            trajectory_mm: vec![env.true_position_mm()],
        }
    }

    /// One step of `ctrl` towards the current waypoint (closing the waypoints it has reached or
    /// spent its budget on first), or `None` once the last waypoint is closed.
    pub fn step<P: Plant>(&mut self, env: &mut CatheterEnv<P>, ctrl: &mut dyn Controller) -> Option<TaskStep> {
        if !self.advance(env) {
            return None;
        }
        self.used += 1;
        Some(TaskStep::take(env, ctrl, &mut self.o, &mut self.trajectory_mm))
    }

    /// Close the waypoints the tip has reached or spent its budget on; whether a waypoint is
    /// left to step towards. Calling it again without a step changes nothing, so a live rig
    /// can ask for the next action ([`Self::observation`]) before the step that plays it.
    pub fn advance<P: Plant>(&mut self, env: &mut CatheterEnv<P>) -> bool {
        while self.i < self.wps.len() {
            let w = self.wps[self.i];
            let budget = if self.i == 0 { self.rule.first_steps } else { self.rule.steps_per_waypoint };
            if distance(env.true_position_mm(), w) >= self.rule.reach_mm && self.used < budget {
                return true;
            }
            let e = distance(env.true_position_mm(), w);
            self.reached += usize::from(e < self.rule.reach_mm);
            self.errors.push(e);
            self.i += 1;
            if self.i < self.wps.len() {
                self.o = env.set_goal(self.wps[self.i]);
                self.used = 0;
            }
        }
        false
    }

    /// What the controller observes before the next step.
    pub fn observation(&self) -> &Observation {
        &self.o
    }

    /// The waypoints, mm.
    pub fn waypoints_mm(&self) -> &[[f64; 2]] {
        &self.wps
    }

    /// `(ē, the largest error, waypoints reached)` over the waypoints closed so far, mm.
    pub fn errors(&self) -> (f64, f64, usize) {
        let n = self.errors.len().max(1) as f64;
        (self.errors.iter().sum::<f64>() / n, self.errors.iter().cloned().fold(0.0, f64::max), self.reached)
    }

    /// The run has closed its last waypoint.
    pub fn finished(&self) -> bool {
        self.i >= self.wps.len()
    }

    /// The run so far (over the waypoints closed).
    pub fn result(&self) -> PathResult {
        let (mean_error_mm, max_error_mm, reached) = self.errors();
        PathResult {
            mean_error_mm,
            max_error_mm,
            reached,
            errors_mm: self.errors.clone(),
            waypoints_mm: self.wps.clone(),
            steps: self.trajectory_mm.len() - 1,
            trajectory_mm: self.trajectory_mm.clone(),
        }
    }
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
    let mut run = PathRun::new(env, wps, start, rule, seed);
    while run.step(env, ctrl).is_some() {}
    run.result()
}

/// `n` waypoints equally spaced by arc length along the polyline `points` (a path drawn by
/// hand), each rounded to 0.01 mm so that a link holds them exactly; the first and last are the
/// polyline's ends. Fewer than two distinct points give the points as they are.
pub fn resample_path(points: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let round = |p: [f64; 2]| p.map(|v| libm::round(v * 100.0) / 100.0);
    let mut cum = vec![0.0];
    for w in points.windows(2) {
        cum.push(cum.last().unwrap() + distance(w[0], w[1]));
    }
    let total = *cum.last().unwrap_or(&0.0);
    if points.len() < 2 || total <= 0.0 || n < 2 {
        return points.iter().map(|&p| round(p)).collect();
    }
    let mut seg = 0;
    (0..n)
        .map(|k| {
            let s = total * k as f64 / (n - 1) as f64;
            while seg + 2 < cum.len() && cum[seg + 1] < s {
                seg += 1;
            }
            let len = cum[seg + 1] - cum[seg];
            let f = if len > 0.0 { ((s - cum[seg]) / len).clamp(0.0, 1.0) } else { 0.0 };
            let (a, b) = (points[seg], points[seg + 1]);
            round([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])])
        })
        .collect()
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
