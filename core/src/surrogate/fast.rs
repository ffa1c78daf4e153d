//! A plain-Rust forward pass of the trained network, for the hot loops (the RL environment
//! steps it thousands of times per second at batch 1) and for bit-identical results natively and
//! in wasm: fixed summation order (8 lanes), no fused multiply-add, and its own exp (Cody-Waite
//! range reduction and a degree-6 polynomial, about 2 ulp) built from +, *, / and bit casts,
//! which every target computes alike and which vectorises (libm's exp dominated the time).
//! The same equations as [`super::net`]; `core/tests/surrogate.rs` checks the two agree.

use super::net::LstmNet;
use super::WINDOW;
use crate::kernels::{axpy, dot, sigmoid, tanh};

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

/// (h, c) of both layers, and the gate buffer a step works in (so that a step allocates
/// nothing).
#[derive(Clone, Debug, PartialEq)]
pub struct FastState {
    h: [Vec<f32>; 2],
    c: [Vec<f32>; 2],
    gates: Vec<f32>,
}

impl FastState {
    /// Back to the zero state.
    pub fn clear(&mut self) {
        for v in self.h.iter_mut().chain(self.c.iter_mut()) {
            v.fill(0.0);
        }
    }
}

fn values<const D: usize>(t: burn::Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 weights")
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
        FastState { h: [vec![0.0; h], vec![0.0; h]], c: [vec![0.0; h], vec![0.0; h]], gates: vec![0.0; 4 * h] }
    }

    /// One step from `state` (scaled inputs in, scaled X, Y out).
    pub fn step(&self, x: [f32; 3], state: &mut FastState) -> [f32; 2] {
        let hd = self.layers[0].hidden;
        let FastState { h, c, gates } = state;
        let [h0, h1] = h;
        let [c0, c1] = c;
        self.layers[0].step(&x, h0, c0, gates);
        self.layers[1].step(h0, h1, c1, gates);
        [self.fc_b[0] + dot(&self.fc_w[..hd], h1), self.fc_b[1] + dot(&self.fc_w[hd..], h1)]
    }

    /// The windowed prediction: the last output after running the [`WINDOW`] scaled inputs
    /// from a zero state.
    pub fn window(&self, x: &[[f32; 3]; WINDOW]) -> [f32; 2] {
        self.window_in(x, &mut self.zero_state())
    }

    /// [`Self::window`] working in `scratch` (cleared first), allocating nothing.
    pub fn window_in(&self, x: &[[f32; 3]; WINDOW], scratch: &mut FastState) -> [f32; 2] {
        scratch.clear();
        let mut y = [0.0; 2];
        for xk in x {
            y = self.step(*xk, scratch);
        }
        y
    }
}
