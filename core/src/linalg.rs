//! Dense linear algebra for the training passes (the agents' MLPs and the LSTM's
//! back-propagation through time): row-major sgemm through `matrixmultiply` and Adam; and the
//! 2 x 2 solve the controllers' Gauss-Newton steps share.
//!
//! `matrixmultiply` picks its SIMD kernel at run time, so results are deterministic on one
//! machine but the last bits may differ between CPUs of different SIMD generations; the
//! inference passes that must agree everywhere use [`crate::kernels`] instead.

use crate::kernels::simd_dispatch;

/// Solve the 2 x 2 system `m x = r` by Cramer's rule (plain f64, the same bits everywhere);
/// returns `x` and `det m` (`x` is not finite where `det m` is 0).
pub fn solve2(m: [[f64; 2]; 2], r: [f64; 2]) -> ([f64; 2], f64) {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    ([(m[1][1] * r[0] - m[0][1] * r[1]) / det, (m[0][0] * r[1] - m[1][0] * r[0]) / det], det)
}

/// Run two independent closures: when `parallel`, on two threads natively (rayon's pool; in
/// turn in wasm), else one after the other, because waking a pool thread costs some tens of
/// microseconds, more than a small product takes. Each computes exactly what it would alone, so
/// the results never depend on threads.
pub fn join_if<A, B, RA, RB>(parallel: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    #[cfg(not(target_arch = "wasm32"))]
    if parallel {
        return rayon::join(a, b);
    }
    #[cfg(target_arch = "wasm32")]
    let _ = parallel;
    (a(), b())
}

/// Multiply-adds from which two products are worth two threads ([`join_if`]). On this project's
/// 2-core machine TD3's critic passes (256 × 6-256-256-1, 17 M) take 14-16 % off a training run;
/// one DQN batch's passes (64-128 × 33-68 k) gained nothing, so only a whole burst's target
/// passes (128 × 64 × 67 k on CartPole) take two.
pub const PARALLEL_WORK: usize = 1 << 23;

/// `c = a b (+ c if accumulate)` with `a` `[m, k]`, `b` `[k, n]`, `c` `[m, n]`, all row-major;
/// `ta`/`tb` read `a`/`b` transposed (then `a` is stored `[k, m]`, `b` `[n, k]`).
#[allow(clippy::too_many_arguments)]
pub fn gemm(m: usize, k: usize, n: usize, a: &[f32], ta: bool, b: &[f32], tb: bool, c: &mut [f32], accumulate: bool) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n, "gemm shapes");
    let (rsa, csa) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if tb { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: the assert above bounds every index sgemm reads or writes.
    unsafe {
        matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb, if accumulate { 1.0 } else { 0.0 }, c.as_mut_ptr(), n as isize, 1);
    }
}

/// Adam (Kingma & Ba; β = (0.9, 0.999)), bias-corrected:
/// `p -= lr m̂ / (sqrt(v̂) + ε)` with `m̂ = m / (1 - β1^t)`, `v̂ = v / (1 - β2^t)`.
#[derive(Clone, Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f32,
    /// ε (PyTorch's default 1e-8; burn's 1e-5).
    pub eps: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: i32,
}

impl Adam {
    /// An optimiser for `n` parameters with PyTorch's ε = 1e-8.
    pub fn new(n: usize, lr: f32) -> Self {
        Adam { lr, eps: 1e-8, m: vec![0.0; n], v: vec![0.0; n], t: 0 }
    }

    /// The same with ε = `eps`.
    pub fn with_eps(n: usize, lr: f32, eps: f32) -> Self {
        Adam { eps, ..Adam::new(n, lr) }
    }

    /// One step over all parameters (compiled for AVX-512 or AVX2 when the CPU has them, picked
    /// at run time by `kernels::simd_dispatch!`: each parameter's update is the same IEEE
    /// operations at every width, so every build gives the same bits).
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        self.t += 1;
        let n = params.len();
        Coeffs::at(self.t, self.lr, self.eps).apply(params, grad, &mut self.m[..n], &mut self.v[..n]);
    }
}

/// One Adam step's scalar factors.
#[derive(Clone, Copy)]
struct Coeffs {
    step: f32,
    c2s: f32,
    eps: f32,
}

impl Coeffs {
    const B1: f32 = 0.9;
    const B2: f32 = 0.999;

    fn at(t: i32, lr: f32, eps: f32) -> Self {
        let c1 = 1.0 - Self::B1.powi(t);
        let c2 = 1.0 - Self::B2.powi(t);
        Coeffs { step: lr / c1, c2s: c2.sqrt(), eps }
    }

    simd_dispatch! {
        /// Update `params` and the moments in place.
        fn apply(self: Coeffs, params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) -> () => portable
    }

    #[inline(always)]
    fn portable(self, params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
        let Coeffs { step, c2s, eps } = self;
        let (b1, b2) = (Self::B1, Self::B2);
        let n = params.len();
        let (grad, m, v) = (&grad[..n], &mut m[..n], &mut v[..n]);
        for i in 0..n {
            let g = grad[i];
            let mi = flush(b1 * m[i] + (1.0 - b1) * g);
            let vi = flush(b2 * v[i] + (1.0 - b2) * g * g);
            m[i] = mi;
            v[i] = vi;
            params[i] -= step * mi / (vi.sqrt() / c2s + eps);
        }
    }
}

/// Moments below this are set to zero. A parameter whose gradient stays zero (a dead ReLU unit)
/// has moments that decay by 0.9 and 0.999 per step into the subnormal range, where x86 floating
/// point runs about a hundred times slower (Adam took 70 % of a CartPole DQN run); at 1e-30 a
/// moment moves its parameter by less than 1e-20 per step.
const TINY: f32 = 1e-30;

#[inline(always)]
fn flush(x: f32) -> f32 {
    if x.abs() < TINY {
        0.0
    } else {
        x
    }
}
