//! Dense linear algebra for the training passes (the agents' MLPs and the LSTM's
//! back-propagation through time): row-major sgemm through `matrixmultiply` and Adam.
//!
//! `matrixmultiply` picks its SIMD kernel at run time, so results are deterministic on one
//! machine but the last bits may differ between CPUs of different SIMD generations; the
//! inference passes that must agree everywhere use [`crate::kernels`] instead.

/// `c = a b (+ c if accumulate)` with `a` `[m, k]`, `b` `[k, n]`, `c` `[m, n]`, all row-major;
/// `ta`/`tb` read `a`/`b` transposed (then `a` is stored `[k, m]`, `b` `[n, k]`).
#[allow(clippy::too_many_arguments)]
pub fn gemm(m: usize, k: usize, n: usize, a: &[f32], ta: bool, b: &[f32], tb: bool, c: &mut [f32], accumulate: bool) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n, "gemm shapes");
    let (rsa, csa) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if tb { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: the assert above bounds every index sgemm reads or writes.
    unsafe {
        matrixmultiply::sgemm(
            m, k, n, 1.0, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb,
            if accumulate { 1.0 } else { 0.0 },
            c.as_mut_ptr(), n as isize, 1,
        );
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

    /// One step over all parameters.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        self.t += 1;
        let c1 = 1.0 - B1.powi(self.t);
        let c2 = 1.0 - B2.powi(self.t);
        let step = self.lr / c1;
        let c2s = c2.sqrt();
        let eps = self.eps;
        for ((p, g), (m, v)) in params.iter_mut().zip(grad).zip(self.m.iter_mut().zip(self.v.iter_mut())) {
            *m = flush(B1 * *m + (1.0 - B1) * g);
            *v = flush(B2 * *v + (1.0 - B2) * g * g);
            *p -= step * *m / (v.sqrt() / c2s + eps);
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
