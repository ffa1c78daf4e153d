//! The controllers: DQN and TD3 (paper sections IV-C and IV-D), each readable top to bottom with
//! its hyperparameters in one struct, the classical baseline a control engineer tries first, and
//! gymnasium's CartPole and Pendulum to check the algorithms against published results.
//!
//! The algorithms train on any [`RlEnv`]; the catheter's environment is wrapped by
//! [`CatheterRl`]. Actions cross the [`RlEnv`] boundary in the environment's units (deg for
//! the catheter); the agents work internally in units scaled to [-1, 1] by `act_high`.

pub mod baseline;
pub mod dqn;
pub mod gym;
pub mod mlp;
pub mod planner;
pub mod policy;
pub mod replay;
pub mod td3;

use crate::env::{CatheterEnv, Plant};
use crate::rig::MAX_STEP_DEG;

/// What the training loops need of an environment (gymnasium's API).
pub trait RlEnv {
    /// Observation width.
    fn obs_dim(&self) -> usize;
    /// Action width (continuous).
    fn act_dim(&self) -> usize;
    /// Largest |action| per dimension, in the environment's units.
    fn act_high(&self) -> Vec<f32>;
    /// Start an episode; `seed` fixes it.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// One step: (observation, reward, terminated, truncated).
    fn step(&mut self, action: &[f32]) -> (Vec<f32>, f64, bool, bool);
}

/// The catheter environment as an [`RlEnv`]: action (dθ1, dθ3) deg, with an optional schedule
/// for the observation noise over the training steps.
pub struct CatheterRl<P: Plant> {
    /// The environment.
    pub env: CatheterEnv<P>,
    /// The noise schedule.
    pub noise: NoiseSchedule,
    steps: usize,
    /// The last actions the observation carries (see [`td3::Td3Config::last_actions`]), in
    /// [-1, 1], newest first.
    last: Vec<f32>,
}

/// σ of the observation noise over a training run: `sigma_mm` until step `ramp_from`, then
/// linearly down to 0 at step `ramp_to`, and 0 after (a noise-free finish in which the policy
/// learns the precision the noise hides). `ramp_from = usize::MAX` keeps σ constant.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoiseSchedule {
    /// σ at the start, mm.
    pub sigma_mm: f64,
    /// Step the ramp starts.
    pub ramp_from: usize,
    /// Step σ reaches 0.
    pub ramp_to: usize,
}

impl NoiseSchedule {
    /// Constant σ.
    pub fn constant(sigma_mm: f64) -> Self {
        NoiseSchedule { sigma_mm, ramp_from: usize::MAX, ramp_to: usize::MAX }
    }
    /// σ at `step`, mm.
    pub fn at(&self, step: usize) -> f64 {
        if step <= self.ramp_from {
            self.sigma_mm
        } else if step >= self.ramp_to {
            0.0
        } else {
            self.sigma_mm * (self.ramp_to - step) as f64 / (self.ramp_to - self.ramp_from) as f64
        }
    }
}

impl<P: Plant> CatheterRl<P> {
    /// The environment under a noise schedule.
    pub fn new(env: CatheterEnv<P>, noise: NoiseSchedule) -> Self {
        CatheterRl { env, noise, steps: 0, last: Vec::new() }
    }

    /// The observation `[X, Y, Xg, Yg]` followed by the agent's last `k` actions (dθ1, dθ3 as
    /// sent, over the 5 deg bound), newest first, zero at an episode's start.
    pub fn with_last_actions(mut self, k: usize) -> Self {
        self.last = vec![0.0; 2 * k];
        self
    }

    fn observation(&self, obs: [f32; 4]) -> Vec<f32> {
        obs.iter().chain(&self.last).copied().collect()
    }
}

impl<P: Plant> RlEnv for CatheterRl<P> {
    fn obs_dim(&self) -> usize {
        4 + self.last.len()
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn act_high(&self) -> Vec<f32> {
        vec![MAX_STEP_DEG as f32; 2]
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.last.fill(0.0);
        let o = self.env.reset(seed).obs;
        self.observation(o)
    }
    fn step(&mut self, action: &[f32]) -> (Vec<f32>, f64, bool, bool) {
        self.env.cfg.noise_mm = self.noise.at(self.steps);
        self.steps += 1;
        let r = self.env.step([action[0] as f64, action[1] as f64]);
        if !self.last.is_empty() {
            self.last.rotate_right(2);
            for (k, a) in action.iter().take(2).enumerate() {
                self.last[k] = a / MAX_STEP_DEG as f32;
            }
        }
        (self.observation(r.obs.obs), r.reward, r.terminated, r.truncated)
    }
}

/// The paper's DQN step sizes, deg: 1..5 each way, so 11 levels per servo, 1 deg apart.
pub const PAPER_LEVELS_DEG: [f32; 5] = [1.0, 2.0, 3.0, 4.0, 5.0];

/// The DQN's discrete actions for the catheter: the paper's 11 levels per servo (-5..5 deg,
/// 1 deg apart) for dθ1 (outer) and dθ3 (inner): index `11 i + j` is `(i - 5, j - 5)` deg.
pub fn catheter_actions() -> Vec<Vec<f32>> {
    catheter_actions_with(&PAPER_LEVELS_DEG)
}

/// The DQN's discrete actions with the step sizes `levels_deg` (ascending, positive): per servo
/// the `2 n + 1` levels `-levels[n-1] .. -levels[0], 0, levels[0] .. levels[n-1]`, for dθ1
/// (outer) and dθ3 (inner). With [`PAPER_LEVELS_DEG`] it is [`catheter_actions`].
pub fn catheter_actions_with(levels_deg: &[f32]) -> Vec<Vec<f32>> {
    let per_servo: Vec<f32> = levels_deg.iter().rev().map(|l| -l).chain([0.0]).chain(levels_deg.iter().copied()).collect();
    per_servo.iter().flat_map(|&a| per_servo.iter().map(move |&b| vec![a, b])).collect()
}

/// Why a controller's settings or network do not fit.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AgentError {
    /// DQN without step sizes.
    #[error("no step sizes given")]
    NoLevels,
    /// A step size outside (0, [`MAX_STEP_DEG`]].
    #[error("step size {level_deg} deg (number {number}) is not in (0, {max}] deg", max = MAX_STEP_DEG)]
    LevelOutOfRange {
        /// The step size, deg.
        level_deg: f32,
        /// Its place in the list, from 1.
        number: usize,
    },
    /// Step sizes not strictly ascending.
    #[error("step sizes must ascend: {before_deg} deg then {level_deg} deg")]
    LevelsNotAscending {
        /// The one before, deg.
        before_deg: f32,
        /// The one that is not larger, deg.
        level_deg: f32,
    },
    /// An anchor map that does not map the actor's inputs.
    #[error("anchor map {map:?} is not a map of the network's {inputs} inputs")]
    AnchorMap {
        /// The map.
        map: Vec<usize>,
        /// The network's inputs.
        inputs: usize,
    },
    /// An anchored actor whose output is squashed.
    #[error("an anchored actor needs the network's output activation to be identity")]
    AnchorOutput,
    /// An actor wider than the environment's observation.
    #[error("the actor reads {actor} inputs, more than the {env} of this environment")]
    TooManyInputs {
        /// The actor's inputs.
        actor: usize,
        /// The environment's observation's width.
        env: usize,
    },
}

/// Check DQN step sizes: positive, strictly ascending and at most [`MAX_STEP_DEG`].
pub fn check_levels(levels_deg: &[f32]) -> Result<(), AgentError> {
    if levels_deg.is_empty() {
        return Err(AgentError::NoLevels);
    }
    for (k, &l) in levels_deg.iter().enumerate() {
        if !(l > 0.0 && l <= MAX_STEP_DEG as f32) {
            return Err(AgentError::LevelOutOfRange { level_deg: l, number: k + 1 });
        }
        if k > 0 && l <= levels_deg[k - 1] {
            return Err(AgentError::LevelsNotAscending { before_deg: levels_deg[k - 1], level_deg: l });
        }
    }
    Ok(())
}

/// Progress of a training run, reported after each episode.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Progress {
    /// Environment steps so far.
    pub step: usize,
    /// Total steps of the run.
    pub total_steps: usize,
    /// Episodes finished.
    pub episodes: usize,
    /// Return of the last episode (unscaled rewards).
    pub last_return: f64,
    /// Mean return of the last 20 episodes.
    pub mean_return: f64,
    /// Fraction of the last 20 episodes that terminated (reached the goal).
    pub success_rate: f64,
}

/// Rolling episode statistics shared by the training loops.
#[derive(Clone, Debug, Default)]
struct Episodes {
    ret: f64,
    recent: std::collections::VecDeque<(f64, bool)>,
    count: usize,
}

impl Episodes {
    fn add(&mut self, r: f64) {
        self.ret += r;
    }
    /// Close the episode; returns the progress to report.
    fn finish(&mut self, terminated: bool, step: usize, total_steps: usize) -> Progress {
        self.recent.push_back((self.ret, terminated));
        if self.recent.len() > 20 {
            self.recent.pop_front();
        }
        self.count += 1;
        let n = self.recent.len() as f64;
        let p = Progress {
            step,
            total_steps,
            episodes: self.count,
            last_return: self.ret,
            mean_return: self.recent.iter().map(|e| e.0).sum::<f64>() / n,
            success_rate: self.recent.iter().filter(|e| e.1).count() as f64 / n,
        };
        self.ret = 0.0;
        p
    }
}

/// Model selection during training: every `every` env steps the current agent is scored by
/// `score` (higher is better, e.g. on validation episodes that are not the evaluation's), and
/// the best-scoring agent is what training returns (the last one without a selection).
pub struct Selection<'a, A> {
    /// Env steps between scorings.
    pub every: usize,
    /// The score of an agent.
    pub score: Box<dyn FnMut(&A) -> f64 + 'a>,
    best: Option<(f64, usize, A)>,
}

impl<'a, A: Clone> Selection<'a, A> {
    /// Score every `every` steps with `score`.
    pub fn new(every: usize, score: impl FnMut(&A) -> f64 + 'a) -> Self {
        Selection { every, score: Box::new(score), best: None }
    }
    /// Score `agent` at `step` if it is time; keep it if it is the best so far.
    pub fn offer(&mut self, step: usize, agent: impl FnOnce() -> A) {
        if self.every == 0 || !step.is_multiple_of(self.every) {
            return;
        }
        self.consider(step, agent());
    }
    /// Score `agent` now; keep it if it is the best so far.
    pub fn consider(&mut self, step: usize, agent: A) {
        let s = (self.score)(&agent);
        if self.best.as_ref().is_none_or(|b| s > b.0) {
            self.best = Some((s, step, agent));
        }
    }
    /// The best (score, step, agent), if any was scored.
    pub fn best(self) -> Option<(f64, usize, A)> {
        self.best
    }
}

/// Seed of training episode `k` of a run seeded `seed`.
fn episode_seed(seed: u64, k: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(k as u64)
}

/// A controller of the catheter: from what it observes to `(dθ1, dθ3)` deg. The RL policies
/// read only the paper's state `obs`; classical controllers may read the plain quantities.
pub trait Controller {
    /// Name for tables.
    fn name(&self) -> &str;
    /// The next action, deg.
    fn act(&mut self, o: &crate::env::Observation) -> [f64; 2];
    /// The actions it chooses among, deg, if it has a discrete set (the DQN's grid).
    fn action_table(&self) -> Option<&[Vec<f32>]> {
        None
    }
}

impl Controller for dqn::DqnAgent {
    fn name(&self) -> &str {
        "dqn"
    }
    fn act(&mut self, o: &crate::env::Observation) -> [f64; 2] {
        let a = dqn::DqnAgent::act(self, &o.obs);
        [a[0] as f64, a[1] as f64]
    }
    fn action_table(&self) -> Option<&[Vec<f32>]> {
        Some(&self.actions)
    }
}

impl Controller for td3::Td3Agent {
    fn name(&self) -> &str {
        "td3"
    }
    fn act(&mut self, o: &crate::env::Observation) -> [f64; 2] {
        let a = self.act_remembering(&o.obs, o.t == 0);
        [a[0] as f64, a[1] as f64]
    }
}
