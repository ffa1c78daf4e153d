//! TD3 (Fujimoto et al. 2018) as the paper configures it (section IV-D): a deterministic
//! tanh actor, twin critics whose minimum forms the target, target policy smoothing, delayed
//! actor and target updates. Actions are scaled to [-1, 1] inside the agent (`act_high` maps
//! them to the environment's units); noise scales are given in the environment's units.
//!
//! Optionally the actor is *anchored* (our addition, off in [`Td3Config::paper`]): with an
//! anchor map `m`, `μ(s) = tanh(f(s) - f(s*))` where `s*_i = s_{m_i}` is the state at its own
//! goal (for the catheter `[Xg, Yg, Xg, Yg]`, `m = [2, 3, 2, 3]`). The same network `f` runs
//! twice; the action at the goal is exactly zero, so the goal is a fixed point of the closed
//! loop by construction instead of up to the network's fitting error (the plain actor's
//! fixed points lie 0.15-0.6 mm from the goals).

use serde::{Deserialize, Serialize};

use super::mlp::{Adam, Cache, Mlp, OutAct};
use super::replay::{Batch, Replay};
use super::{episode_seed, AgentError, Episodes, Progress, RlEnv, Selection};
use crate::kernels::tanh;
use crate::linalg::{join_if, PARALLEL_WORK};
use crate::rng::Rng;

/// Every hyperparameter of a TD3 run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Td3Config {
    /// Actor hidden widths.
    pub actor_hidden: Vec<usize>,
    /// Critic hidden widths.
    pub critic_hidden: Vec<usize>,
    /// Replay capacity.
    pub buffer: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Discount.
    pub gamma: f32,
    /// Polyak factor of the target updates.
    pub tau: f32,
    /// Critic steps per actor (and target) step.
    pub policy_delay: usize,
    /// Actor's Adam learning rate.
    pub actor_lr: f32,
    /// Critics' Adam learning rate.
    pub critic_lr: f32,
    /// Exploration noise σ at the first episode, in action units (deg for the catheter).
    pub expl_noise: f32,
    /// Per-episode decay factor of the exploration noise.
    pub expl_decay: f32,
    /// Floor of the exploration noise, action units.
    pub expl_min: f32,
    /// Target policy smoothing σ, action units.
    pub target_noise: f32,
    /// Clip of the smoothing noise, action units.
    pub target_clip: f32,
    /// Env steps of uniformly random actions before learning starts.
    pub learning_starts: usize,
    /// Rewards are multiplied by this before they enter the replay.
    pub reward_scale: f32,
    /// Seed of the weights, noise, replay sampling and episodes.
    pub seed: u64,
    /// Anchor map of the actor (see the module's doc); `None` is the plain actor.
    #[serde(default)]
    pub anchor: Option<Vec<usize>>,
    /// The agent's last actions in its observation, newest first (our option, 0 in the paper):
    /// with a latency of `d` periods the tip shows a command `d` steps late, and the paper's
    /// `[X, Y, Xg, Yg]` alone no longer says what is already on its way (not Markov). The
    /// environment ([`super::CatheterRl::with_last_actions`]) appends them in [-1, 1].
    #[serde(default)]
    pub last_actions: usize,
    /// Critic steps after learning starts before the actor moves: fine-tuning from a trained
    /// actor lets fresh critics learn its values first (0 trains both from the start).
    #[serde(default)]
    pub actor_warmup: usize,
}

impl Td3Config {
    /// The paper's catheter TD3: actor 4-256-256-2 (tanh × 5 deg), critics 6-256-256-1, replay
    /// 200,000, policy delay 2, τ = 0.005, actor lr 1e-4, critic lr 1e-3, batch 256, γ = 0.99,
    /// exploration σ = 1 deg decaying per episode, smoothing σ = 0.25 deg. Our choices: decay
    /// 0.995 per episode to a floor of 0.1 deg, smoothing clipped at 0.5 deg, 2000 random
    /// steps first, rewards × 0.1.
    pub fn paper() -> Self {
        Td3Config {
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            buffer: 200_000,
            batch: 256,
            gamma: 0.99,
            tau: 0.005,
            policy_delay: 2,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            expl_noise: 1.0,
            expl_decay: 0.995,
            expl_min: 0.1,
            target_noise: 0.25,
            target_clip: 0.5,
            learning_starts: 2000,
            reward_scale: 0.1,
            seed: 1,
            anchor: None,
            last_actions: 0,
            actor_warmup: 0,
        }
    }

    /// Pendulum-v1 (torque ±2) as rl-baselines3-zoo trains it: [`Self::pendulum`] with its
    /// 400-300 networks and 10,000 random steps before learning (the work SB3's figure is for).
    pub fn pendulum_zoo() -> Self {
        Td3Config { actor_hidden: vec![400, 300], critic_hidden: vec![400, 300], learning_starts: 10_000, ..Self::pendulum() }
    }

    /// Pendulum-v1 (torque ±2): rl-baselines3-zoo's TD3 settings (γ = 0.98, lr 1e-3, noise
    /// σ = 0.1 of the range, smoothing 0.2/0.5 of the range) with smaller 64-64 networks and
    /// 1000 random steps instead of 10,000 (our choice, for speed at the same return).
    pub fn pendulum() -> Self {
        Td3Config {
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            buffer: 200_000,
            batch: 256,
            gamma: 0.98,
            tau: 0.005,
            policy_delay: 2,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            expl_noise: 0.2,
            expl_decay: 1.0,
            expl_min: 0.2,
            target_noise: 0.4,
            target_clip: 1.0,
            learning_starts: 1000,
            reward_scale: 1.0,
            seed: 1,
            anchor: None,
            last_actions: 0,
            actor_warmup: 0,
        }
    }
}

/// The catheter's anchor map: the state `[X, Y, Xg, Yg]` at its goal is `[Xg, Yg, Xg, Yg]`.
pub const GOAL_ANCHOR: [usize; 4] = [2, 3, 2, 3];

/// A trained actor.
#[derive(Clone, Debug, PartialEq)]
pub struct Td3Agent {
    /// `μ(s)` in [-1, 1] (tanh output); anchored, `f` with an identity output.
    pub actor: Mlp,
    /// Largest |action| per dimension, environment units.
    pub act_high: Vec<f32>,
    /// Anchor map (see the module's doc), `None` for the plain actor.
    pub anchor: Option<Vec<usize>>,
    /// How many of its last actions the actor reads after the environment's observation
    /// ([`Td3Config::last_actions`]); as a [`super::Controller`] it remembers them itself.
    pub last_actions: usize,
    /// Its last actions in [-1, 1], newest first (the controller's memory in an episode).
    pub recent: Vec<f32>,
}

/// Whether `m` can anchor `actor`: one index per input, each naming an input, on a network
/// with an identity output (tanh is applied to the difference).
pub fn check_anchor(m: &[usize], actor: &Mlp) -> Result<(), AgentError> {
    let inputs = actor.sizes[0];
    if m.len() != inputs || m.iter().any(|&j| j >= inputs) {
        return Err(AgentError::AnchorMap { map: m.to_vec(), inputs });
    }
    if actor.out != OutAct::Identity {
        return Err(AgentError::AnchorOutput);
    }
    Ok(())
}

/// `s*` of every row of `obs` (`[n, od]`) under the anchor map `m`.
fn anchored_rows<'a>(obs: &'a [f32], od: usize, m: &'a [usize]) -> impl Iterator<Item = f32> + 'a {
    obs.chunks_exact(od).flat_map(move |row| m.iter().map(move |&j| row[j]))
}

/// One observation's action in [-1, 1] (fixed-order kernels, the same bits everywhere).
fn act_unit(actor: &Mlp, anchor: Option<&[usize]>, obs: &[f32]) -> Vec<f32> {
    match anchor {
        None => actor.forward(obs),
        Some(m) => {
            let at_goal: Vec<f32> = anchored_rows(obs, obs.len(), m).collect();
            let (z, z0) = (actor.forward(obs), actor.forward(&at_goal));
            z.iter().zip(&z0).map(|(a, b)| tanh(a - b)).collect()
        }
    }
}

impl Td3Agent {
    /// An actor that reads the environment's observation alone.
    pub fn new(actor: Mlp, act_high: Vec<f32>, anchor: Option<Vec<usize>>) -> Self {
        Td3Agent { actor, act_high, anchor, last_actions: 0, recent: Vec::new() }
    }

    /// The same actor reading its last `k` actions after the observation.
    pub fn with_last_actions(mut self, k: usize) -> Self {
        self.last_actions = k;
        self.recent = vec![0.0; k * self.act_high.len()];
        self
    }

    /// As a controller: the action (environment units) for the environment's observation
    /// `obs`, with the actor's own last actions appended when it reads them; `new_episode`
    /// forgets them (an episode starts with none, as in training).
    pub fn act_remembering(&mut self, obs: &[f32], new_episode: bool) -> Vec<f32> {
        if self.last_actions == 0 {
            return self.act(obs);
        }
        let width = self.last_actions * self.act_high.len();
        if new_episode || self.recent.len() != width {
            self.recent = vec![0.0; width];
        }
        let full: Vec<f32> = obs.iter().chain(&self.recent).copied().collect();
        let a = self.act_unit(&full);
        self.recent.rotate_right(a.len());
        self.recent[..a.len()].copy_from_slice(&a);
        a.iter().zip(&self.act_high).map(|(a, h)| a * h).collect()
    }

    /// The actor with an input layer `inputs` wide: the new inputs (appended after the old
    /// ones) start with zero weights, so it acts as before until training moves them.
    pub fn widened(mut self, inputs: usize) -> Result<Self, AgentError> {
        let (nin, nout) = (self.actor.sizes[0], self.actor.sizes[1]);
        if inputs < nin {
            return Err(AgentError::TooManyInputs { actor: nin, env: inputs });
        }
        let tail = self.actor.params.split_off(nin * nout);
        self.actor.params.extend(std::iter::repeat_n(0.0, (inputs - nin) * nout));
        self.actor.params.extend(tail);
        self.actor.sizes[0] = inputs;
        if let Some(m) = &mut self.anchor {
            m.extend(nin..inputs);
        }
        Ok(self)
    }

    /// The deterministic action in [-1, 1].
    pub fn act_unit(&self, obs: &[f32]) -> Vec<f32> {
        act_unit(&self.actor, self.anchor.as_deref(), obs)
    }

    /// The deterministic action in the environment's units.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        self.act_unit(obs).iter().zip(&self.act_high).map(|(a, h)| a * h).collect()
    }
}

/// A batched actor pass kept for its backward pass: plain, `tanh f(s)` over `n` rows;
/// anchored, `f` over the `n` rows of `s` stacked on the `n` rows of `s*`.
#[derive(Default)]
struct ActorPass {
    cache: Cache,
    input: Vec<f32>,
    action: Vec<f32>,
    dy: Vec<f32>,
}

impl ActorPass {
    /// `μ(obs)` for the `n` rows of `obs`, `[n, ad]` in [-1, 1].
    fn forward(&mut self, actor: &Mlp, anchor: Option<&[usize]>, obs: &[f32], n: usize) -> &[f32] {
        match anchor {
            None => {
                actor.forward_batch(obs, n, &mut self.cache);
                self.action.clear();
                self.action.extend_from_slice(self.cache.output());
            }
            Some(m) => {
                self.input.clear();
                self.input.extend_from_slice(obs);
                self.input.extend(anchored_rows(obs, obs.len() / n, m));
                actor.forward_batch(&self.input, 2 * n, &mut self.cache);
                let (z, z0) = self.cache.output().split_at(self.cache.output().len() / 2);
                self.action.clear();
                self.action.extend(z.iter().zip(z0).map(|(a, b)| tanh(a - b)));
            }
        }
        &self.action
    }

    /// Add `dL/d params` for `da = dL/dμ` (`[n, ad]`) to `grad`.
    fn backward(&mut self, actor: &Mlp, anchor: Option<&[usize]>, da: &[f32], grad: &mut [f32]) {
        if anchor.is_none() {
            actor.backward(&mut self.cache, da, Some(grad), false);
            return;
        }
        // μ = tanh(z - z0): dL/dz = da (1 - μ²) and dL/dz0 = -dL/dz.
        self.dy.clear();
        self.dy.extend(da.iter().zip(&self.action).map(|(d, a)| d * (1.0 - a * a)));
        let n = self.dy.len();
        self.dy.extend_from_within(..n);
        self.dy[n..].iter_mut().for_each(|d| *d = -*d);
        actor.backward(&mut self.cache, &self.dy, Some(grad), false);
    }
}

/// Concatenate `[n, a]` and `[n, b]` row-wise into `[n, a + b]`.
fn concat(x: &[f32], a: usize, y: &[f32], b: usize, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * (a + b));
    for i in 0..n {
        out.extend_from_slice(&x[i * a..(i + 1) * a]);
        out.extend_from_slice(&y[i * b..(i + 1) * b]);
    }
    out
}

/// Train TD3 for `steps` env steps, calling `progress` after each episode; with a
/// `selection`, the agent is offered to it every `selection.every` steps.
pub fn train(env: &mut dyn RlEnv, cfg: &Td3Config, steps: usize, progress: impl FnMut(&Progress), selection: Option<&mut Selection<'_, Td3Agent>>) -> Td3Agent {
    train_from(env, cfg, steps, None, progress, selection)
}

/// [`train`], the actor starting from `init` (fine-tuning; [`Td3Agent::widened`] to the
/// environment's observation): the steps before learning starts act with it and the
/// exploration noise rather than at random, and the actor waits `cfg.actor_warmup` critic
/// steps. The critics start afresh (a policy file holds the actor only).
pub fn train_from(
    env: &mut dyn RlEnv,
    cfg: &Td3Config,
    steps: usize,
    init: Option<&Td3Agent>,
    mut progress: impl FnMut(&Progress),
    mut selection: Option<&mut Selection<'_, Td3Agent>>,
) -> Td3Agent {
    let (od, ad) = (env.obs_dim(), env.act_dim());
    let high = env.act_high();
    let mut rng = Rng::derive(cfg.seed, 0x7d3);
    let sizes = |inp: usize, hidden: &[usize], out: usize| {
        let mut s = vec![inp];
        s.extend(hidden);
        s.push(out);
        s
    };
    let anchor = cfg.anchor.as_deref();
    // Anchored, the network is f and tanh is applied to f(s) - f(s*).
    let out_act = if anchor.is_some() { OutAct::Identity } else { OutAct::Tanh };
    let mut actor = Mlp::new(&sizes(od, &cfg.actor_hidden, ad), out_act, &mut rng);
    if let Some(init) = init {
        assert_eq!(init.anchor.is_some(), anchor.is_some(), "an anchored actor fine-tunes anchored, a plain one plain");
        let init = init.clone().widened(od).unwrap_or_else(|e| panic!("the initial actor: {e}"));
        assert_eq!(init.actor.out, out_act, "the initial actor's output activation");
        actor = init.actor;
    }
    if let Some(m) = anchor {
        check_anchor(m, &actor).unwrap_or_else(|e| panic!("Td3Config::anchor: {e}"));
    }
    let mut critics = [
        Mlp::new(&sizes(od + ad, &cfg.critic_hidden, 1), OutAct::Identity, &mut rng),
        Mlp::new(&sizes(od + ad, &cfg.critic_hidden, 1), OutAct::Identity, &mut rng),
    ];
    let mut actor_t = actor.clone();
    let mut critics_t = critics.clone();
    let mut actor_opt = Adam::new(actor.params.len(), cfg.actor_lr);
    let mut critic_opt = [Adam::new(critics[0].params.len(), cfg.critic_lr), Adam::new(critics[1].params.len(), cfg.critic_lr)];
    let mut replay = Replay::new(cfg.buffer, od, ad);
    let mut batch = Batch::default();
    let (mut pa, mut cq, mut pt) = (ActorPass::default(), [Cache::default(), Cache::default()], ActorPass::default());
    let mut grad_c = [vec![0.0f32; critics[0].params.len()], vec![0.0f32; critics[1].params.len()]];
    let mut grad_a = vec![0.0f32; actor.params.len()];
    // Noise scales in the agent's [-1, 1] units (per dimension).
    let unit = |v: f32| -> Vec<f32> { high.iter().map(|h| v / h).collect() };
    let (t_noise, t_clip) = (unit(cfg.target_noise), unit(cfg.target_clip));
    let agent = |actor: &Mlp| Td3Agent::new(actor.clone(), high.clone(), cfg.anchor.clone()).with_last_actions(cfg.last_actions);
    let mut stats = Episodes::default();
    let mut obs = env.reset(episode_seed(cfg.seed, 0));
    let n = cfg.batch;
    let mut updates = 0usize;
    // Whether a batch's critic passes are worth two threads.
    let big = n * critics[0].macs() >= PARALLEL_WORK;

    for step in 0..steps {
        let sigma = (cfg.expl_noise * cfg.expl_decay.powi(stats.count as i32)).max(cfg.expl_min);
        let a_unit: Vec<f32> = if step < cfg.learning_starts && init.is_none() {
            (0..ad).map(|_| rng.range(-1.0, 1.0) as f32).collect()
        } else {
            let mu = act_unit(&actor, anchor, &obs);
            mu.iter().enumerate().map(|(i, m)| (m + sigma / high[i] * rng.normal() as f32).clamp(-1.0, 1.0)).collect()
        };
        let a_env: Vec<f32> = a_unit.iter().zip(&high).map(|(a, h)| a * h).collect();
        let (next, r, terminated, truncated) = env.step(&a_env);
        stats.add(r);
        replay.push(&obs, &a_unit, r as f32 * cfg.reward_scale, &next, terminated);
        obs = next;
        if terminated || truncated {
            progress(&stats.finish(terminated, step + 1, steps));
            obs = env.reset(episode_seed(cfg.seed, stats.count));
        }
        if let Some(sel) = selection.as_deref_mut() {
            sel.offer(step + 1, || agent(&actor));
        }
        if step < cfg.learning_starts {
            continue;
        }

        // Critics: y = r + γ (1 - d) min_i Q_i'(s', clip(μ'(s') + clip(ε)))
        replay.sample(n, &mut rng, &mut batch);
        let mut next_a = pt.forward(&actor_t, anchor, &batch.next, n).to_vec();
        for (k, a) in next_a.iter_mut().enumerate() {
            let d = k % ad;
            let eps = (t_noise[d] * rng.normal() as f32).clamp(-t_clip[d], t_clip[d]);
            *a = (*a + eps).clamp(-1.0, 1.0);
        }
        let next_sa = concat(&batch.next, od, &next_a, ad, n);
        // The two critics never read each other: each pair of passes runs on two threads.
        let [cq0, cq1] = &mut cq;
        join_if(big, || critics_t[0].forward_batch(&next_sa, n, cq0), || critics_t[1].forward_batch(&next_sa, n, cq1));
        let y: Vec<f32> = (0..n).map(|i| batch.rew[i] + cfg.gamma * (1.0 - batch.done[i]) * cq0.output()[i].min(cq1.output()[i])).collect();
        let sa = concat(&batch.obs, od, &batch.act, ad, n);
        let update = |critic: &mut Mlp, opt: &mut Adam, cache: &mut Cache, grad: &mut Vec<f32>| {
            critic.forward_batch(&sa, n, cache);
            // MSE: dL/dQ = 2 (Q - y) / n.
            let dq: Vec<f32> = cache.output().iter().zip(&y).map(|(q, y)| 2.0 * (q - y) / n as f32).collect();
            grad.fill(0.0);
            critic.backward(cache, &dq, Some(grad), false);
            opt.step(&mut critic.params, grad);
        };
        let ([c0, c1], [o0, o1], [g0, g1]) = (&mut critics, &mut critic_opt, &mut grad_c);
        join_if(big, || update(c0, o0, cq0, g0), || update(c1, o1, cq1, g1));
        updates += 1;

        // Delayed actor: maximise Q_1(s, μ(s)); then move the targets.
        if updates.is_multiple_of(cfg.policy_delay) {
            // (While the actor waits, the critics' targets still move.)
            if updates > cfg.actor_warmup {
                let sa_pi = concat(&batch.obs, od, pa.forward(&actor, anchor, &batch.obs, n), ad, n);
                critics[0].forward_batch(&sa_pi, n, &mut cq[0]);
                let dq = vec![-1.0 / n as f32; n];
                let dsa = critics[0].backward(&mut cq[0], &dq, None, true).expect("input gradient");
                let da: Vec<f32> = dsa.chunks_exact(od + ad).flat_map(|row| row[od..].to_vec()).collect();
                grad_a.fill(0.0);
                pa.backward(&actor, anchor, &da, &mut grad_a);
                actor_opt.step(&mut actor.params, &grad_a);
                actor_t.soft_update(&actor, cfg.tau);
            }
            for c in 0..2 {
                critics_t[c].soft_update(&critics[c], cfg.tau);
            }
        }
    }
    agent(&actor)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn anchored(seed: u64) -> Td3Agent {
        let mut rng = Rng::new(seed);
        Td3Agent::new(Mlp::new(&[4, 16, 16, 2], OutAct::Identity, &mut rng), vec![5.0, 5.0], Some(GOAL_ANCHOR.to_vec()))
    }

    #[test]
    fn an_anchored_actor_is_still_at_the_goal_and_only_there() {
        let a = anchored(1);
        let mut rng = Rng::new(2);
        for _ in 0..20 {
            let g = [rng.uniform() as f32, rng.uniform() as f32];
            assert_eq!(a.act(&[g[0], g[1], g[0], g[1]]), vec![0.0, 0.0]);
            let off = a.act(&[g[0] + 0.05, g[1] - 0.05, g[0], g[1]]);
            assert!(off.iter().any(|v| v.abs() > 1e-4), "{off:?}");
        }
    }

    #[test]
    fn the_anchored_batch_pass_is_the_single_one_and_its_gradient_is_exact() {
        let a = anchored(3);
        let mut rng = Rng::new(4);
        let n = 5;
        let obs: Vec<f32> = (0..n * 4).map(|_| rng.uniform() as f32).collect();
        let c: Vec<f32> = (0..n * 2).map(|_| rng.range(-1.0, 1.0) as f32).collect();
        let mut pass = ActorPass::default();
        let mu = pass.forward(&a.actor, a.anchor.as_deref(), &obs, n).to_vec();
        for (i, row) in obs.chunks_exact(4).enumerate() {
            for (x, y) in a.act_unit(row).iter().zip(&mu[2 * i..2 * i + 2]) {
                assert!((x - y).abs() < 1e-5, "row {i}: {x} vs {y}");
            }
        }
        // L = Σ c ⊙ μ(obs): the analytic gradient against central differences.
        let mut grad = vec![0.0f32; a.actor.params.len()];
        pass.backward(&a.actor, a.anchor.as_deref(), &c, &mut grad);
        let loss = |net: &Mlp| -> f64 {
            let mut p = ActorPass::default();
            p.forward(net, a.anchor.as_deref(), &obs, n).iter().zip(&c).map(|(m, c)| (*m as f64) * (*c as f64)).sum()
        };
        // Along random directions, with a step too small to cross a ReLU kink at these weights.
        for _ in 0..8 {
            let v: Vec<f32> = (0..grad.len()).map(|_| rng.normal() as f32).collect();
            let shifted = |h: f32| {
                let mut net = a.actor.clone();
                net.params.iter_mut().zip(&v).for_each(|(p, v)| *p += h * v);
                loss(&net)
            };
            let h = 1e-4f32;
            let fd = (shifted(h) - shifted(-h)) / (2.0 * h as f64);
            let exact: f64 = grad.iter().zip(&v).map(|(g, v)| (*g as f64) * (*v as f64)).sum();
            assert!((fd - exact).abs() < 1e-2 * exact.abs().max(1.0), "along a direction: {fd} vs {exact}");
        }
    }
}
