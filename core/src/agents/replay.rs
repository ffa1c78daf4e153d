//! A fixed-capacity ring buffer of transitions `(s, a, r, s', terminated)`, sampled uniformly.

use crate::rng::Rng;

/// Transitions stored column-wise in flat vectors.
#[derive(Clone, Debug)]
pub struct Replay {
    cap: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next: Vec<f32>,
    done: Vec<f32>,
    len: usize,
    pos: usize,
}

/// A sampled mini-batch, row-major.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// `[n, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[n, act_dim]`.
    pub act: Vec<f32>,
    /// `[n]`.
    pub rew: Vec<f32>,
    /// `[n, obs_dim]`.
    pub next: Vec<f32>,
    /// `[n]`: 1 where the transition terminated the episode (no bootstrap), else 0.
    pub done: Vec<f32>,
}

impl Replay {
    /// An empty buffer of `cap` transitions.
    pub fn new(cap: usize, obs_dim: usize, act_dim: usize) -> Self {
        Replay {
            cap,
            obs_dim,
            act_dim,
            obs: vec![0.0; cap * obs_dim],
            act: vec![0.0; cap * act_dim],
            rew: vec![0.0; cap],
            next: vec![0.0; cap * obs_dim],
            done: vec![0.0; cap],
            len: 0,
            pos: 0,
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Store one transition, overwriting the oldest when full.
    pub fn push(&mut self, obs: &[f32], act: &[f32], rew: f32, next: &[f32], terminated: bool) {
        let (i, od, ad) = (self.pos, self.obs_dim, self.act_dim);
        self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
        self.act[i * ad..(i + 1) * ad].copy_from_slice(act);
        self.rew[i] = rew;
        self.next[i * od..(i + 1) * od].copy_from_slice(next);
        self.done[i] = if terminated { 1.0 } else { 0.0 };
        self.pos = (self.pos + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }

    /// `n` transitions drawn uniformly with replacement into `b`.
    pub fn sample(&self, n: usize, rng: &mut Rng, b: &mut Batch) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        b.obs.clear();
        b.act.clear();
        b.rew.clear();
        b.next.clear();
        b.done.clear();
        for _ in 0..n {
            let i = rng.below(self.len);
            b.obs.extend_from_slice(&self.obs[i * od..(i + 1) * od]);
            b.act.extend_from_slice(&self.act[i * ad..(i + 1) * ad]);
            b.rew.push(self.rew[i]);
            b.next.extend_from_slice(&self.next[i * od..(i + 1) * od]);
            b.done.push(self.done[i]);
        }
    }
}
