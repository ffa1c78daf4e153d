//! A plain-Rust forward pass of the trained network, for the hot loops (the RL environment
//! steps it thousands of times per second at batch 1) and for bit-identical results natively and
//! in wasm: fixed summation order (8 lanes), no fused multiply-add, and its own exp (Cody-Waite
//! range reduction and a degree-6 polynomial, about 2 ulp) built from +, *, / and bit casts,
//! which every target computes alike and which vectorises (libm's exp dominated the time).
//! The same equations as the network in burn (`catheter_train::net`);
//! `train/tests/forward.rs` checks the two agree.

use super::params::NetParams;
use super::WINDOW;
use crate::kernels::{dot, gemm_acc, gemv_acc, sigmoid, simd_dispatch, tanh};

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

/// Buffers of a batched window pass ([`FastLstm::window_batch`]), sized on first use.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchState {
    x: Vec<f32>,
    gates: Vec<f32>,
    h: [Vec<f32>; 2],
    c: [Vec<f32>; 2],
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
    /// A window's gates, `[WINDOW, 4H]`, and its first layer's outputs, `[WINDOW, H]`.
    seq_gates: Vec<f32>,
    seq_h: Vec<f32>,
}

impl FastState {
    /// Back to the zero state.
    pub fn clear(&mut self) {
        for v in self.h.iter_mut().chain(self.c.iter_mut()) {
            v.fill(0.0);
        }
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

impl Layer {
    /// One cell update (PyTorch's equations, gates i, f, g, o), in place.
    #[inline(always)]
    fn step(&self, x: &[f32], h: &mut [f32], c: &mut [f32], gates: &mut [f32]) {
        self.input_terms(x, gates);
        self.finish(h, c, gates);
    }

    /// The first part of a cell update: `gates` = the bias, then the input terms.
    #[inline(always)]
    fn input_terms(&self, x: &[f32], gates: &mut [f32]) {
        gates.copy_from_slice(&self.bias);
        gemv_acc(x, &self.w_ih_t, gates);
    }

    /// The rest of a cell update once `gates` holds the bias and the input terms: the recurrent
    /// terms, in the same order as [`Self::step`], then the activations.
    #[inline(always)]
    fn finish(&self, h: &mut [f32], c: &mut [f32], gates: &mut [f32]) {
        gemv_acc(h, &self.w_hh_t, gates);
        self.activate(h, c, gates);
    }

    /// The gates' activations and the cell update, once `gates` holds every term.
    #[inline(always)]
    fn activate(&self, h: &mut [f32], c: &mut [f32], gates: &[f32]) {
        let hd = self.hidden;
        // Every slice cut to `hd` first: the loop then runs without bounds checks, vectorised.
        let (gi, rest) = gates.split_at(hd);
        let (gf, rest) = rest.split_at(hd);
        let (gg, go) = rest.split_at(hd);
        let (go, c, h) = (&go[..hd], &mut c[..hd], &mut h[..hd]);
        for j in 0..hd {
            let (i, f, g, o) = (sigmoid(gi[j]), sigmoid(gf[j]), tanh(gg[j]), sigmoid(go[j]));
            c[j] = f * c[j] + i * g;
            h[j] = o * tanh(c[j]);
        }
    }

    /// The bias and input terms of every step of a window at once (`xs` `[WINDOW, in]` into
    /// `gates` `[WINDOW, 4H]`), each gate summing its terms in the order [`Self::step`] does.
    #[inline(always)]
    fn project(&self, xs: &[f32], gates: &mut [f32]) {
        let g4 = 4 * self.hidden;
        let d = xs.len() / WINDOW;
        for (g, x) in gates.chunks_exact_mut(g4).zip(xs.chunks_exact(d)) {
            self.input_terms(x, g);
        }
    }
}

impl FastLstm {
    /// The fast pass over `p`'s weights.
    pub fn new(p: &NetParams) -> Self {
        let layer = |l: &super::params::LayerParams| {
            let h4 = 4 * l.hidden;
            Layer {
                hidden: l.hidden,
                w_ih_t: transpose(&l.weight_ih, h4, l.inputs),
                w_hh_t: transpose(&l.weight_hh, h4, l.hidden),
                bias: l.bias_ih.iter().zip(&l.bias_hh).map(|(a, b)| a + b).collect(),
            }
        };
        FastLstm { layers: [layer(&p.layers[0]), layer(&p.layers[1])], fc_w: p.fc_weight.clone(), fc_b: [p.fc_bias[0], p.fc_bias[1]] }
    }

    /// A zero state.
    pub fn zero_state(&self) -> FastState {
        let h = self.layers[0].hidden;
        FastState {
            h: [vec![0.0; h], vec![0.0; h]],
            c: [vec![0.0; h], vec![0.0; h]],
            gates: vec![0.0; 4 * h],
            seq_gates: vec![0.0; WINDOW * 4 * h],
            seq_h: vec![0.0; WINDOW * h],
        }
    }

    simd_dispatch! {
        /// One step from `state` (scaled inputs in, scaled X, Y out).
        ///
        /// On x86-64 CPUs with AVX-512 or AVX2 the same code runs compiled for those vector widths
        /// (picked at run time): every lane does the same IEEE operations in the same order and no
        /// multiply-add is fused, so the bits are those of the baseline and of wasm.
        pub fn step(self: &FastLstm, x: [f32; 3], state: &mut FastState) -> [f32; 2] => step_portable
    }

    #[inline(always)]
    fn step_portable(&self, x: [f32; 3], state: &mut FastState) -> [f32; 2] {
        let hd = self.layers[0].hidden;
        let FastState { h, c, gates, .. } = state;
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

    simd_dispatch! {
        /// [`Self::window`] working in `scratch` (cleared first), allocating nothing. Layer by layer
        /// rather than step by step (the same sums in the same order, so the same bits as
        /// [`Self::step`] ten times); vector widths as in [`Self::step`].
        pub fn window_in(self: &FastLstm, x: &[[f32; 3]; WINDOW], scratch: &mut FastState) -> [f32; 2] => window_portable
    }

    #[inline(always)]
    fn window_portable(&self, x: &[[f32; 3]; WINDOW], scratch: &mut FastState) -> [f32; 2] {
        scratch.clear();
        let hd = self.layers[0].hidden;
        let FastState { h, c, seq_gates, seq_h, .. } = scratch;
        let flat: [f32; 3 * WINDOW] = core::array::from_fn(|k| x[k / 3][k % 3]);
        self.layers[0].project(&flat, seq_gates);
        for (g, out) in seq_gates.chunks_exact_mut(4 * hd).zip(seq_h.chunks_exact_mut(hd)) {
            self.layers[0].finish(&mut h[0], &mut c[0], g);
            out.copy_from_slice(&h[0]);
        }
        self.layers[1].project(seq_h, seq_gates);
        for g in seq_gates.chunks_exact_mut(4 * hd) {
            self.layers[1].finish(&mut h[1], &mut c[1], g);
        }
        let h1 = &h[1];
        [self.fc_b[0] + dot(&self.fc_w[..hd], h1), self.fc_b[1] + dot(&self.fc_w[hd..], h1)]
    }

    simd_dispatch! {
        /// The windowed prediction of many windows at once: `out[b]` is [`Self::window`] of
        /// `windows[b]`, bit for bit (each gate sums its terms in the same order), with every weight
        /// tile shared by four windows while it is in registers. Vector widths as in [`Self::step`].
        pub fn window_batch(self: &FastLstm, windows: &[[[f32; 3]; WINDOW]], state: &mut BatchState, out: &mut Vec<[f32; 2]>) -> () => window_batch_portable
    }

    #[inline(always)]
    fn window_batch_portable(&self, windows: &[[[f32; 3]; WINDOW]], state: &mut BatchState, out: &mut Vec<[f32; 2]>) {
        let (b, hd) = (windows.len(), self.layers[0].hidden);
        let g4 = 4 * hd;
        let BatchState { x, gates, h, c } = state;
        gates.resize(b * g4, 0.0);
        for v in h.iter_mut().chain(c.iter_mut()) {
            v.clear();
            v.resize(b * hd, 0.0);
        }
        for t in 0..WINDOW {
            x.clear();
            x.extend(windows.iter().flat_map(|w| w[t]));
            for (l, layer) in self.layers.iter().enumerate() {
                // bias, then the input terms, then the recurrent ones: the order of Layer::step.
                for g in gates.chunks_exact_mut(g4) {
                    g.copy_from_slice(&layer.bias);
                }
                let (input, d) = if l == 0 { (&x[..], 3) } else { (&h[0][..], hd) };
                gemm_acc(input, d, &layer.w_ih_t, gates);
                gemm_acc(&h[l], hd, &layer.w_hh_t, gates);
                let (hl, cl) = (&mut h[l], &mut c[l]);
                for ((g, hb), cb) in gates.chunks_exact(g4).zip(hl.chunks_exact_mut(hd)).zip(cl.chunks_exact_mut(hd)) {
                    layer.activate(hb, cb, g);
                }
            }
        }
        out.clear();
        out.extend(h[1].chunks_exact(hd).map(|h1| [self.fc_b[0] + dot(&self.fc_w[..hd], h1), self.fc_b[1] + dot(&self.fc_w[hd..], h1)]));
    }
}
