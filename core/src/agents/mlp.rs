//! A multilayer perceptron with ReLU hidden layers, its exact backward pass and Adam, in plain
//! Rust: small networks at batch 1 to 256 are dominated by per-op overhead in a tensor
//! framework, and the policies must give the same bits natively and in wasm.
//!
//! Single-sample inference ([`Mlp::forward`]) uses the fixed-order kernels of
//! [`crate::kernels`] (bit-identical everywhere). Batched training passes use `matrixmultiply`'s
//! sgemm (deterministic on one machine; its SIMD kernel is picked at run time, so the last bits
//! of a training run may differ between CPUs of different SIMD generations).

use crate::kernels::{axpy, gemv_acc, tanh};
pub use crate::linalg::Adam;
use crate::linalg::{gemm, join_if, PARALLEL_WORK};
use crate::rng::Rng;

/// The output layer's activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutAct {
    /// None (Q-values).
    Identity,
    /// tanh (a bounded action).
    Tanh,
}

/// Weights of all layers in one flat vector: for each layer `W` as `[in, out]` row-major,
/// then `b` `[out]` (so optimisers and target updates work on one slice).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// Layer widths, input first.
    pub sizes: Vec<usize>,
    /// Output activation.
    pub out: OutAct,
    /// All parameters.
    pub params: Vec<f32>,
}

/// Activations of a batched forward pass, kept for the backward pass.
#[derive(Clone, Debug, Default)]
pub struct Cache {
    n: usize,
    /// `acts[0]` is the input, `acts[l]` the output of layer `l` (after its activation).
    acts: Vec<Vec<f32>>,
    /// The backward pass's gradients of two successive layers, reused from call to call.
    delta: [Vec<f32>; 2],
}

impl Cache {
    /// The network's outputs, `[n, out]`.
    pub fn output(&self) -> &[f32] {
        self.acts.last().map(|v| v.as_slice()).unwrap_or(&[])
    }
}

impl Mlp {
    /// PyTorch's `nn.Linear` initialisation: `W` and `b` uniform in `±1/sqrt(in)`.
    pub fn new(sizes: &[usize], out: OutAct, rng: &mut Rng) -> Self {
        let mut params = Vec::new();
        for w in sizes.windows(2) {
            let bound = 1.0 / (w[0] as f64).sqrt();
            for _ in 0..w[0] * w[1] + w[1] {
                params.push(rng.range(-bound, bound) as f32);
            }
        }
        Mlp { sizes: sizes.to_vec(), out, params }
    }

    /// Number of layers.
    pub fn layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Offsets of layer `l`'s `W` and `b` in `params`.
    fn offsets(&self, l: usize) -> (usize, usize) {
        let mut o = 0;
        for w in self.sizes.windows(2).take(l) {
            o += w[0] * w[1] + w[1];
        }
        (o, o + self.sizes[l] * self.sizes[l + 1])
    }

    /// One sample through the network, fixed order (bit-identical on every target).
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        assert_eq!(x.len(), self.sizes[0], "input width");
        let mut a = x.to_vec();
        for l in 0..self.layers() {
            let (wo, bo) = self.offsets(l);
            let (nin, nout) = (self.sizes[l], self.sizes[l + 1]);
            let mut y = self.params[bo..bo + nout].to_vec();
            debug_assert_eq!(a.len(), nin);
            gemv_acc(&a, &self.params[wo..bo], &mut y);
            self.activate(l, &mut y);
            a = y;
        }
        a
    }

    fn activate(&self, l: usize, y: &mut [f32]) {
        if l + 1 < self.layers() {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        } else if self.out == OutAct::Tanh {
            y.iter_mut().for_each(|v| *v = tanh(*v));
        }
    }

    /// A batch `x` (`[n, in]`) through the network, keeping the activations in `cache`.
    pub fn forward_batch(&self, x: &[f32], n: usize, cache: &mut Cache) {
        assert_eq!(x.len(), n * self.sizes[0], "input shape");
        cache.n = n;
        cache.acts.resize(self.layers() + 1, Vec::new());
        cache.acts[0].clear();
        cache.acts[0].extend_from_slice(x);
        for l in 0..self.layers() {
            let (wo, bo) = self.offsets(l);
            let (nin, nout) = (self.sizes[l], self.sizes[l + 1]);
            let (prev, rest) = cache.acts.split_at_mut(l + 1);
            let y = &mut rest[0];
            y.clear();
            for _ in 0..n {
                y.extend_from_slice(&self.params[bo..bo + nout]);
            }
            gemm(n, nin, nout, &prev[l], false, &self.params[wo..bo], false, y, true);
            self.activate(l, y);
        }
    }

    /// Back-propagate `dy` (`dL/d output`, `[n, out]`) through the pass in `cache`: adds
    /// `dL/d params` to `grad` (when given) and returns `dL/d input` (`[n, in]`) when `want_dx`.
    pub fn backward<'c>(&self, cache: &'c mut Cache, dy: &[f32], mut grad: Option<&mut [f32]>, want_dx: bool) -> Option<&'c [f32]> {
        let Cache { n, acts, delta: [cur, next] } = cache;
        let n = *n;
        cur.clear();
        cur.extend_from_slice(dy);
        if self.out == OutAct::Tanh {
            for (d, y) in cur.iter_mut().zip(acts.last().expect("a forward pass")) {
                *d *= 1.0 - y * y;
            }
        }
        for l in (0..self.layers()).rev() {
            let (wo, bo) = self.offsets(l);
            let (nin, nout) = (self.sizes[l], self.sizes[l + 1]);
            let a = &acts[l];
            let w = &self.params[wo..bo];
            let delta = &*cur;
            // dW = aᵀ δ and db = Σ_rows δ; δ_prev = δ Wᵀ: independent, so on two threads.
            let param_grad = |g: &mut [f32]| {
                gemm(nin, n, nout, a, true, delta, false, &mut g[wo..bo], true);
                for row in delta.chunks_exact(nout) {
                    axpy(1.0, row, &mut g[bo..bo + nout]);
                }
            };
            if l == 0 && !want_dx {
                if let Some(g) = grad.as_deref_mut() {
                    param_grad(g);
                }
                return None;
            }
            let input_grad = |prev: &mut Vec<f32>| {
                // Every element is written: the product does not read `prev` (β = 0).
                prev.resize(n * nin, 0.0);
                gemm(n, nout, nin, delta, false, w, true, prev, false);
                // Through the ReLU of layer l - 1 (none for the input).
                if l > 0 {
                    // A select, not a branch, so that it vectorises.
                    for (d, v) in prev.iter_mut().zip(a) {
                        *d = if *v <= 0.0 { 0.0 } else { *d };
                    }
                }
            };
            match grad.as_deref_mut() {
                Some(g) => {
                    join_if(n * nin * nout >= PARALLEL_WORK, || param_grad(g), || input_grad(next));
                }
                None => input_grad(next),
            }
            std::mem::swap(cur, next);
        }
        Some(&cache.delta[0])
    }

    /// Multiply-adds of one sample's forward pass.
    pub fn macs(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1]).sum()
    }

    /// Polyak update of a target network: `self = τ src + (1 - τ) self`.
    pub fn soft_update(&mut self, src: &Mlp, tau: f32) {
        for (t, s) in self.params.iter_mut().zip(&src.params) {
            *t = tau * s + (1.0 - tau) * *t;
        }
    }
}

/// Scale `grad` so that its L2 norm is at most `max_norm` (PyTorch's `clip_grad_norm_`).
pub fn clip_grad_norm(grad: &mut [f32], max_norm: f32) {
    // The squares summed in f64 over eight interleaved lanes (one sequential sum is a chain of
    // dependent adds, 8 % of a CartPole run); the norm is rounded to f32 before it is used.
    let mut lanes = [0.0f64; 8];
    let chunks = grad.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|g| (g * g) as f64).sum();
    for c in chunks {
        for (l, g) in lanes.iter_mut().zip(c) {
            *l += (g * g) as f64;
        }
    }
    let norm = (lanes.iter().sum::<f64>() + tail).sqrt() as f32;
    if norm > max_norm {
        let s = max_norm / (norm + 1e-6);
        grad.iter_mut().for_each(|g| *g *= s);
    }
}
