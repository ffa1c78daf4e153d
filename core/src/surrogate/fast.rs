//! A plain-Rust forward pass of the trained network, for the hot loops (the RL environment
//! steps it thousands of times per second at batch 1) and for bit-identical results natively and
//! in wasm: fixed summation order (8 lanes), no fused multiply-add, and its own exp (Cody-Waite
//! range reduction and a degree-6 polynomial, about 2 ulp) built from +, *, / and bit casts,
//! which every target computes alike and which vectorises (libm's exp dominated the time).
//! The same equations as [`super::net`]; `core/tests/surrogate.rs` checks the two agree.

use super::net::LstmNet;
use super::WINDOW;

/// One LSTM layer's weights, transposed so that each input's column is contiguous.
#[derive(Clone, Debug)]
struct Layer {
    hidden: usize,
    /// `[in, 4H]` (PyTorch's `weight_ih` transposed).
    w_ih_t: Vec<f32>,
    /// `[H, 4H]`.
    w_hh_t: Vec<f32>,
    /// `b_ih + b_hh`, `[4H]`.
    bias: Vec<f32>,
}

/// The network's weights as plain vectors.
#[derive(Clone, Debug)]
pub struct FastLstm {
    layers: [Layer; 2],
    /// `[2, H]`.
    fc_w: Vec<f32>,
    fc_b: [f32; 2],
}

/// (h, c) of both layers.
#[derive(Clone, Debug, PartialEq)]
pub struct FastState {
    h: [Vec<f32>; 2],
    c: [Vec<f32>; 2],
}

fn values<const D: usize>(t: burn::Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 weights")
}

/// `y += a x`: every `y_r` accumulates in the same order on every target, and the loop
/// vectorises without reordering any sum.
#[inline(always)]
fn axpy(a: f32, x: &[f32], y: &mut [f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `[rows, cols]` row-major transposed to `[cols, rows]`.
fn transpose(v: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; v.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = v[r * cols + c];
        }
    }
    t
}

/// `sum_i a_i b_i` in a fixed order: 8 interleaved partial sums, then a fixed tree.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.len() / 8;
    for k in 0..chunks {
        let (x, y) = (&a[k * 8..k * 8 + 8], &b[k * 8..k * 8 + 8]);
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    for i in chunks * 8..a.len() {
        acc[0] += a[i] * b[i];
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// `e^x` for f32: `x = n ln 2 + r`, `|r| <= ln2 / 2`, `e^r` by its Taylor polynomial to r^6,
/// times `2^n` assembled in the exponent bits. Clamped to [-87, 88] (no inf, no denormals).
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding and subtracting it rounds to an integer
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x = 1 - 2 / (1 + e^{2x})`, which saturates cleanly at both ends.
#[inline(always)]
fn tanh(x: f32) -> f32 {
    1.0 - 2.0 / (1.0 + exp(2.0 * x))
}

impl Layer {
    /// One cell update (PyTorch's equations, gates i, f, g, o), in place.
    fn step(&self, x: &[f32], h: &mut [f32], c: &mut [f32], gates: &mut [f32]) {
        let hd = self.hidden;
        gates.copy_from_slice(&self.bias);
        for (xi, col) in x.iter().zip(self.w_ih_t.chunks_exact(4 * hd)) {
            axpy(*xi, col, gates);
        }
        for (hj, col) in h.iter().zip(self.w_hh_t.chunks_exact(4 * hd)) {
            axpy(*hj, col, gates);
        }
        let (gi, rest) = gates.split_at(hd);
        let (gf, rest) = rest.split_at(hd);
        let (gg, go) = rest.split_at(hd);
        for j in 0..hd {
            let (i, f, g, o) = (sigmoid(gi[j]), sigmoid(gf[j]), tanh(gg[j]), sigmoid(go[j]));
            c[j] = f * c[j] + i * g;
            h[j] = o * tanh(c[j]);
        }
    }
}

impl FastLstm {
    /// Copy the weights out of a burn network.
    pub fn from_net(net: &LstmNet) -> Self {
        let layer = |l: &super::net::LstmLayer| {
            let [h4, inputs] = l.weight_ih.dims();
            let b_ih = values(l.bias_ih.val());
            let b_hh = values(l.bias_hh.val());
            Layer {
                hidden: h4 / 4,
                w_ih_t: transpose(&values(l.weight_ih.val()), h4, inputs),
                w_hh_t: transpose(&values(l.weight_hh.val()), h4, h4 / 4),
                bias: b_ih.iter().zip(&b_hh).map(|(a, b)| a + b).collect(),
            }
        };
        let fb = values(net.fc_bias.val());
        FastLstm { layers: [layer(&net.l0), layer(&net.l1)], fc_w: values(net.fc_weight.val()), fc_b: [fb[0], fb[1]] }
    }

    /// A zero state.
    pub fn zero_state(&self) -> FastState {
        let h = self.layers[0].hidden;
        FastState { h: [vec![0.0; h], vec![0.0; h]], c: [vec![0.0; h], vec![0.0; h]] }
    }

    /// One step from `state` (scaled inputs in, scaled X, Y out).
    pub fn step(&self, x: [f32; 3], state: &mut FastState) -> [f32; 2] {
        let hd = self.layers[0].hidden;
        let mut gates = vec![0.0f32; 4 * hd];
        let FastState { h, c } = state;
        let [h0, h1] = h;
        let [c0, c1] = c;
        self.layers[0].step(&x, h0, c0, &mut gates);
        self.layers[1].step(h0, h1, c1, &mut gates);
        [self.fc_b[0] + dot(&self.fc_w[..hd], h1), self.fc_b[1] + dot(&self.fc_w[hd..], h1)]
    }

    /// The windowed prediction: the last output after running the [`WINDOW`] scaled inputs
    /// from a zero state.
    pub fn window(&self, x: &[[f32; 3]; WINDOW]) -> [f32; 2] {
        let mut s = self.zero_state();
        let mut y = [0.0; 2];
        for xk in x {
            y = self.step(*xk, &mut s);
        }
        y
    }
}
