//! TD3 (Fujimoto et al. 2018) as the paper configures it (section IV-D): a deterministic
//! tanh actor, twin critics whose minimum forms the target, target policy smoothing, delayed
//! actor and target updates. Actions are scaled to [-1, 1] inside the agent (`act_high` maps
//! them to the environment's units); noise scales are given in the environment's units.

use serde::{Deserialize, Serialize};

use super::mlp::{Adam, Cache, Mlp, OutAct};
use super::replay::{Batch, Replay};
use super::{episode_seed, Episodes, Progress, RlEnv, Selection};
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
        }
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
        }
    }
}

/// A trained actor.
#[derive(Clone, Debug, PartialEq)]
pub struct Td3Agent {
    /// `μ(s)` in [-1, 1].
    pub actor: Mlp,
    /// Largest |action| per dimension, environment units.
    pub act_high: Vec<f32>,
}

impl Td3Agent {
    /// The deterministic action in the environment's units.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        self.actor.forward(obs).iter().zip(&self.act_high).map(|(a, h)| a * h).collect()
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
pub fn train(
    env: &mut dyn RlEnv,
    cfg: &Td3Config,
    steps: usize,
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
    let mut actor = Mlp::new(&sizes(od, &cfg.actor_hidden, ad), OutAct::Tanh, &mut rng);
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
    let (mut ca, mut cq, mut ct) = (Cache::default(), [Cache::default(), Cache::default()], Cache::default());
    let mut grad_c = [vec![0.0f32; critics[0].params.len()], vec![0.0f32; critics[1].params.len()]];
    let mut grad_a = vec![0.0f32; actor.params.len()];
    // Noise scales in the agent's [-1, 1] units (per dimension).
    let unit = |v: f32| -> Vec<f32> { high.iter().map(|h| v / h).collect() };
    let (t_noise, t_clip) = (unit(cfg.target_noise), unit(cfg.target_clip));
    let mut stats = Episodes::default();
    let mut obs = env.reset(episode_seed(cfg.seed, 0));
    let n = cfg.batch;
    let mut updates = 0usize;
    // Whether a batch's critic passes are worth two threads.
    let big = n * critics[0].macs() >= PARALLEL_WORK;

    for step in 0..steps {
        let sigma = (cfg.expl_noise * cfg.expl_decay.powi(stats.count as i32)).max(cfg.expl_min);
        let a_unit: Vec<f32> = if step < cfg.learning_starts {
            (0..ad).map(|_| rng.range(-1.0, 1.0) as f32).collect()
        } else {
            let mu = actor.forward(&obs);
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
            sel.offer(step + 1, || Td3Agent { actor: actor.clone(), act_high: high.clone() });
        }
        if step < cfg.learning_starts {
            continue;
        }

        // Critics: y = r + γ (1 - d) min_i Q_i'(s', clip(μ'(s') + clip(ε)))
        replay.sample(n, &mut rng, &mut batch);
        actor_t.forward_batch(&batch.next, n, &mut ct);
        let mut next_a = ct.output().to_vec();
        for (k, a) in next_a.iter_mut().enumerate() {
            let d = k % ad;
            let eps = (t_noise[d] * rng.normal() as f32).clamp(-t_clip[d], t_clip[d]);
            *a = (*a + eps).clamp(-1.0, 1.0);
        }
        let next_sa = concat(&batch.next, od, &next_a, ad, n);
        // The two critics never read each other: each pair of passes runs on two threads.
        let [cq0, cq1] = &mut cq;
        join_if(big, || critics_t[0].forward_batch(&next_sa, n, cq0), || critics_t[1].forward_batch(&next_sa, n, cq1));
        let y: Vec<f32> = (0..n)
            .map(|i| batch.rew[i] + cfg.gamma * (1.0 - batch.done[i]) * cq0.output()[i].min(cq1.output()[i]))
            .collect();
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
            actor.forward_batch(&batch.obs, n, &mut ca);
            let sa_pi = concat(&batch.obs, od, ca.output(), ad, n);
            critics[0].forward_batch(&sa_pi, n, &mut cq[0]);
            let dq = vec![-1.0 / n as f32; n];
            let dsa = critics[0].backward(&mut cq[0], &dq, None, true).expect("input gradient");
            let da: Vec<f32> = dsa.chunks_exact(od + ad).flat_map(|row| row[od..].to_vec()).collect();
            grad_a.fill(0.0);
            actor.backward(&mut ca, &da, Some(&mut grad_a), false);
            actor_opt.step(&mut actor.params, &grad_a);
            actor_t.soft_update(&actor, cfg.tau);
            for c in 0..2 {
                critics_t[c].soft_update(&critics[c], cfg.tau);
            }
        }
    }
    Td3Agent { actor, act_high: high }
}
