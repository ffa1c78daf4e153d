//! DQN (Mnih et al. 2015) as the paper configures it (section IV-C): an MLP Q-network over a
//! table of discrete actions, experience replay, a Polyak-averaged target network and
//! ε-greedy exploration decaying linearly. Loss: Huber (smooth L1) on the TD error
//! `Q(s, a) - (r + γ (1 - terminated) max_a' Q_target(s', a'))`; truncated episodes bootstrap.
//! With [`DqnConfig::double`] the target is Double DQN's, `Q_target(s', argmax_a' Q(s', a'))`.

use serde::{Deserialize, Serialize};

use super::mlp::{clip_grad_norm, Adam, Cache, Mlp, OutAct};
use super::replay::{Batch, Replay};
use super::{episode_seed, Episodes, Progress, RlEnv, Selection};
use crate::linalg::{join_if, PARALLEL_WORK};
use crate::rng::Rng;

/// Every hyperparameter of a DQN run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DqnConfig {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Replay capacity.
    pub buffer: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Discount.
    pub gamma: f32,
    /// Adam's learning rate.
    pub lr: f32,
    /// Polyak factor of the target update (1 = copy).
    pub tau: f32,
    /// Env steps between target updates.
    pub target_every: usize,
    /// ε at the start.
    pub eps_start: f64,
    /// ε at the end of the decay.
    pub eps_end: f64,
    /// Env steps over which ε decays linearly.
    pub eps_decay_steps: usize,
    /// Env steps of random actions before learning starts.
    pub learning_starts: usize,
    /// Env steps between training phases.
    pub train_every: usize,
    /// Gradient steps per training phase.
    pub gradient_steps: usize,
    /// Gradient-norm clip.
    pub max_grad_norm: f32,
    /// Rewards are multiplied by this before they enter the replay (Q-values stay O(10)).
    pub reward_scale: f32,
    /// Double DQN (van Hasselt et al. 2016): the online network picks the next action, the
    /// target network values it, instead of the target's own maximum.
    #[serde(default)]
    pub double: bool,
    /// Seed of the weights, exploration, replay sampling and episodes.
    pub seed: u64,
}

impl DqnConfig {
    /// The paper's catheter DQN: 4-128-128-121, replay 100,000, τ = 0.005, ε 1.0 → 0.05 over
    /// 6000 steps. Our choices: γ = 0.99, lr 1e-3, batch 128, one gradient step per env step
    /// after 1000 random steps, Huber loss, gradient norm ≤ 10, rewards × 0.1.
    pub fn paper() -> Self {
        DqnConfig {
            hidden: vec![128, 128],
            buffer: 100_000,
            batch: 128,
            gamma: 0.99,
            lr: 1e-3,
            tau: 0.005,
            target_every: 1,
            eps_start: 1.0,
            eps_end: 0.05,
            eps_decay_steps: 6000,
            learning_starts: 1000,
            train_every: 1,
            gradient_steps: 1,
            max_grad_norm: 10.0,
            reward_scale: 0.1,
            double: false,
            seed: 1,
        }
    }

    /// rl-baselines3-zoo's CartPole-v1 DQN (lr 2.3e-3, batch 64, 256-256, train every 256 steps
    /// with 128 gradient steps, hard target update every 10 steps, ε to 0.04 over 16 % of 50k).
    pub fn cartpole_zoo() -> Self {
        DqnConfig {
            hidden: vec![256, 256],
            buffer: 100_000,
            batch: 64,
            gamma: 0.99,
            lr: 2.3e-3,
            tau: 1.0,
            target_every: 10,
            eps_start: 1.0,
            eps_end: 0.04,
            eps_decay_steps: 8000,
            learning_starts: 1000,
            train_every: 256,
            gradient_steps: 128,
            max_grad_norm: 10.0,
            reward_scale: 1.0,
            double: false,
            seed: 1,
        }
    }
}

/// A trained Q-network and its action table.
#[derive(Clone, Debug, PartialEq)]
pub struct DqnAgent {
    /// `Q(s, ·)`.
    pub q: Mlp,
    /// Action `k` in the environment's units.
    pub actions: Vec<Vec<f32>>,
}

impl DqnAgent {
    /// The greedy action's index.
    pub fn greedy(&self, obs: &[f32]) -> usize {
        argmax(&self.q.forward(obs))
    }
    /// The greedy action.
    pub fn act(&self, obs: &[f32]) -> &[f32] {
        &self.actions[self.greedy(obs)]
    }
}

fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[best] {
            best = i;
        }
    }
    best
}

/// Train a DQN for `steps` env steps, calling `progress` after each episode; with a
/// `selection`, return the best-scoring agent of its scorings (and the final one if better).
pub fn train(
    env: &mut dyn RlEnv,
    actions: Vec<Vec<f32>>,
    cfg: &DqnConfig,
    steps: usize,
    mut progress: impl FnMut(&Progress),
    mut selection: Option<&mut Selection<'_, DqnAgent>>,
) -> DqnAgent {
    let n_act = actions.len();
    let obs_dim = env.obs_dim();
    let mut rng = Rng::derive(cfg.seed, 0xd9);
    let mut sizes = vec![obs_dim];
    sizes.extend(&cfg.hidden);
    sizes.push(n_act);
    let mut q = Mlp::new(&sizes, OutAct::Identity, &mut rng);
    let mut target = q.clone();
    let mut opt = Adam::new(q.params.len(), cfg.lr);
    let mut replay = Replay::new(cfg.buffer, obs_dim, 1);
    let (mut batch, mut cache, mut tcache) = (Batch::default(), Cache::default(), [Cache::default(), Cache::default()]);
    let mut ncache = Cache::default();
    let mut grad = vec![0.0f32; q.params.len()];
    let mut stats = Episodes::default();
    let mut obs = env.reset(episode_seed(cfg.seed, 0));
    let (n, burst) = (cfg.batch, cfg.gradient_steps);
    // Whether a burst's target passes are worth two threads.
    let big = n * burst * q.macs() >= PARALLEL_WORK;

    for step in 0..steps {
        // ε-greedy, ε decaying linearly.
        let frac = (step as f64 / cfg.eps_decay_steps.max(1) as f64).min(1.0);
        let eps = cfg.eps_start + frac * (cfg.eps_end - cfg.eps_start);
        let a = if step < cfg.learning_starts || rng.uniform() < eps { rng.below(n_act) } else { argmax(&q.forward(&obs)) };
        let (next, r, terminated, truncated) = env.step(&actions[a]);
        stats.add(r);
        replay.push(&obs, &[a as f32], r as f32 * cfg.reward_scale, &next, terminated);
        obs = next;
        if terminated || truncated {
            progress(&stats.finish(terminated, step + 1, steps));
            obs = env.reset(episode_seed(cfg.seed, stats.count));
        }

        if step >= cfg.learning_starts && step % cfg.train_every == 0 {
            // The target network is fixed within a burst of gradient steps, so its passes over
            // all the burst's batches run at once (two halves on two threads when large): the
            // same draws and outputs as batch by batch.
            replay.sample(n * burst, &mut rng, &mut batch);
            let half = if big { burst.div_ceil(2) * n } else { n * burst };
            let (next0, next1) = batch.next.split_at(half * obs_dim);
            let [t0, t1] = &mut tcache;
            if big {
                join_if(true, || target.forward_batch(next0, half, t0), || target.forward_batch(next1, n * burst - half, t1));
            } else {
                target.forward_batch(next0, half, t0);
            }
            for j in 0..burst {
                let rows = j * n..(j + 1) * n;
                if cfg.double {
                    q.forward_batch(&batch.next[rows.start * obs_dim..rows.end * obs_dim], n, &mut ncache);
                }
                q.forward_batch(&batch.obs[rows.start * obs_dim..rows.end * obs_dim], n, &mut cache);
                // dL/dQ: only the taken action's output gets a (Huber) gradient, mean over batch.
                let mut dq = vec![0.0f32; n * n_act];
                let qs = cache.output();
                for (i, b) in rows.enumerate() {
                    let qt = if b < half { &t0.output()[b * n_act..] } else { &t1.output()[(b - half) * n_act..] };
                    let next_value = if cfg.double {
                        qt[argmax(&ncache.output()[i * n_act..(i + 1) * n_act])]
                    } else {
                        qt[..n_act].iter().cloned().fold(f32::NEG_INFINITY, f32::max)
                    };
                    let y = batch.rew[b] + cfg.gamma * (1.0 - batch.done[b]) * next_value;
                    let k = i * n_act + batch.act[b] as usize;
                    let e = qs[k] - y;
                    dq[k] = e.clamp(-1.0, 1.0) / n as f32;
                }
                grad.fill(0.0);
                q.backward(&mut cache, &dq, Some(&mut grad), false);
                clip_grad_norm(&mut grad, cfg.max_grad_norm);
                opt.step(&mut q.params, &grad);
            }
        }
        if step >= cfg.learning_starts && step % cfg.target_every == 0 {
            target.soft_update(&q, cfg.tau);
        }
        if let Some(sel) = selection.as_deref_mut() {
            sel.offer(step + 1, || DqnAgent { q: q.clone(), actions: actions.clone() });
        }
    }
    DqnAgent { q, actions }
}
