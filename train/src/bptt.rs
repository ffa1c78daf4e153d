//! The paper's network trained in plain Rust: a batched forward pass over windows (or over
//! chunks of whole trials, each from the state the previous chunk ended in) that keeps every
//! gate, back-propagation through time (truncated at a chunk's start), and the exact gradient
//! of the masked MSE, with every matrix product through sgemm ([`catheter_core::linalg::gemm`]).
//!
//! Same equations as [`crate::net`] (PyTorch's cell, gate order i, f, g, o; inverted dropout
//! between the layers; dense layer at every step), same parameters in PyTorch's layout, so a
//! network moves between the two without change. The burn graph spends most of a batch in
//! per-op overhead (about 500 small ops per window batch); here a batch is 60 sgemm calls and
//! fused element-wise loops, split into [`SHARDS`] halves that run on their own threads.
//!
//! Layout: every activation buffer is time-major, `[T * N, width]`, so that step `s` of the
//! whole batch is one contiguous `[N, width]` block.
//!
//! Backward pass of one cell, with `a = [i f g o]` the activated gates, `c' = f c + i g`,
//! `h' = o tanh(c')`, `δh` the gradient reaching `h'` and `δc` the one reaching `c'`:
//! `δc += δh o (1 - tanh²c')`, `δi = δc g i (1 - i)`, `δf = δc c f (1 - f)`,
//! `δg = δc i (1 - g²)`, `δo = δh tanh(c') o (1 - o)`; the gradient to `c` is `δc f`, to `h`
//! `δa W_hh`, to the input `δa W_ih`; `dW_ih = Σ δaᵀ x`, `dW_hh = Σ δaᵀ h`, `db = Σ δa`.

use crate::net::LstmNet;
use catheter_core::kernels::{axpy, sigmoid, tanh};
use catheter_core::linalg::gemm;
use catheter_core::rng::Rng;
use catheter_core::surrogate::params::{LayerParams, NetParams};
use catheter_core::surrogate::WINDOW;

/// A batch is split into this many shards, each forward and backward on its own thread (run
/// one after the other where threads are unavailable): a fixed number, so the gradients, summed
/// in shard order, do not depend on the machine.
pub const SHARDS: usize = 2;

/// The network's widths; the parameter vector's layout follows from them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Inputs per step.
    pub inputs: usize,
    /// Units per LSTM layer.
    pub hidden: usize,
    /// Outputs per step.
    pub outputs: usize,
}

impl Shape {
    fn layer_len(&self, d: usize) -> usize {
        let g4 = 4 * self.hidden;
        g4 * d + g4 * self.hidden + 2 * g4
    }

    /// Offsets of layer 1 and of the dense layer, and the total length.
    fn offsets(&self) -> (usize, usize, usize) {
        let l1 = self.layer_len(self.inputs);
        let fc = l1 + self.layer_len(self.hidden);
        (l1, fc, fc + self.outputs * self.hidden + self.outputs)
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.offsets().2
    }

    /// Whether the network has no parameters (never, for a real shape).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One LSTM layer's parameters (or gradients), PyTorch's shapes: `w_ih` `[4H, d]`, `w_hh`
/// `[4H, H]`, `b_ih` and `b_hh` `[4H]`.
struct Layer<T> {
    w_ih: T,
    w_hh: T,
    b_ih: T,
    b_hh: T,
}

fn split_layer(p: &[f32], d: usize, hd: usize) -> Layer<&[f32]> {
    let g4 = 4 * hd;
    let (w_ih, rest) = p.split_at(g4 * d);
    let (w_hh, rest) = rest.split_at(g4 * hd);
    let (b_ih, rest) = rest.split_at(g4);
    Layer { w_ih, w_hh, b_ih, b_hh: &rest[..g4] }
}

fn split_layer_mut(p: &mut [f32], d: usize, hd: usize) -> Layer<&mut [f32]> {
    let g4 = 4 * hd;
    let (w_ih, rest) = p.split_at_mut(g4 * d);
    let (w_hh, rest) = rest.split_at_mut(g4 * hd);
    let (b_ih, rest) = rest.split_at_mut(g4);
    Layer { w_ih, w_hh, b_ih, b_hh: &mut rest[..g4] }
}

/// What a layer's forward pass keeps for its backward pass, each `[T * N, ·]`.
#[derive(Clone, Debug, Default)]
struct LayerCache {
    /// Activated gates `[i f g o]`, `[T N, 4H]`.
    gates: Vec<f32>,
    /// Cell states.
    c: Vec<f32>,
    /// `tanh(c)`.
    tc: Vec<f32>,
    /// Outputs `h`.
    h: Vec<f32>,
}

/// Buffers of one shard, reused from batch to batch.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    n: usize,
    t: usize,
    init: Option<SeqState>,
    x: Vec<f32>,
    l0: LayerCache,
    mask: Vec<f32>,
    in1: Vec<f32>,
    l1: LayerCache,
    out: Vec<f32>,
    d_out: Vec<f32>,
    d_h: Vec<f32>,
    d_in: Vec<f32>,
    d_gates: Vec<f32>,
    d_h_next: Vec<f32>,
    d_c_next: Vec<f32>,
    /// Gradient of this shard's share of the loss, the parameters' layout.
    pub grad: Vec<f32>,
}

/// One layer's state `(h, c)` for each of `n` sequences, `[n, H]` each: where a chunk of a
/// trial starts (truncated back-propagation: no gradient flows into it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LayerState {
    /// Outputs `h`.
    pub h: Vec<f32>,
    /// Cell states `c`.
    pub c: Vec<f32>,
}

/// Both layers' states.
pub type SeqState = [LayerState; 2];

/// `inp` `[T N, d]` through one layer of `t` steps, from `init` or a zero state.
#[allow(clippy::too_many_arguments)]
fn layer_forward(n: usize, t: usize, d: usize, hd: usize, inp: &[f32], w: &Layer<&[f32]>, cache: &mut LayerCache, init: Option<&LayerState>) {
    let (g4, rows) = (4 * hd, t * n);
    cache.gates.clear();
    for _ in 0..rows {
        cache.gates.extend(w.b_ih.iter().zip(w.b_hh).map(|(a, b)| a + b));
    }
    // The input projections of all steps in one product.
    gemm(rows, d, g4, inp, false, w.w_ih, true, &mut cache.gates, true);
    for v in [&mut cache.c, &mut cache.tc, &mut cache.h] {
        v.clear();
        v.resize(rows * hd, 0.0);
    }
    for s in 0..t {
        if s > 0 {
            let (h_prev, gates) = (&cache.h[(s - 1) * n * hd..s * n * hd], &mut cache.gates[s * n * g4..(s + 1) * n * g4]);
            gemm(n, hd, g4, h_prev, false, w.w_hh, true, gates, true);
        } else if let Some(st) = init {
            gemm(n, hd, g4, &st.h, false, w.w_hh, true, &mut cache.gates[..n * g4], true);
        }
        for row in s * n..(s + 1) * n {
            // Activate in place (plain maps over slices, which vectorise), then the cell.
            let g = &mut cache.gates[row * g4..(row + 1) * g4];
            let (if_, rest) = g.split_at_mut(2 * hd);
            let (gg, go) = rest.split_at_mut(hd);
            if_.iter_mut().chain(go.iter_mut()).for_each(|v| *v = sigmoid(*v));
            gg.iter_mut().for_each(|v| *v = tanh(*v));
            let (gi, gf) = if_.split_at(hd);
            let (c_before, c_rest) = cache.c.split_at_mut(row * hd);
            let c = &mut c_rest[..hd];
            let c_prev: &[f32] = match (s, init) {
                (0, Some(st)) => &st.c[row * hd..(row + 1) * hd],
                (0, None) => &ZEROS[..hd],
                _ => &c_before[(row - n) * hd..(row - n + 1) * hd],
            };
            let tc = &mut cache.tc[row * hd..(row + 1) * hd];
            let h = &mut cache.h[row * hd..(row + 1) * hd];
            for (((((c, tc), h), cp), (i, f)), (gv, o)) in
                c.iter_mut().zip(tc.iter_mut()).zip(h.iter_mut()).zip(c_prev).zip(gi.iter().zip(gf)).zip(gg.iter().zip(go.iter()))
            {
                *c = f * cp + i * gv;
                *tc = tanh(*c);
                *h = o * *tc;
            }
        }
    }
}

/// Zero cell state before the first step (enough for any layer this crate trains).
static ZEROS: [f32; 1024] = [0.0; 1024];

/// Back-propagation through one layer: `d_h_out` `[T N, H]` is the gradient reaching its
/// outputs; adds the parameters' gradients to `g` and, when asked, writes the gradient of
/// its input to `d_inp` (`[T N, d]`).
#[allow(clippy::too_many_arguments)]
fn layer_backward(
    n: usize,
    t: usize,
    init: Option<&LayerState>,
    d: usize,
    hd: usize,
    inp: &[f32],
    w: &Layer<&[f32]>,
    cache: &LayerCache,
    d_h_out: &[f32],
    g: Layer<&mut [f32]>,
    d_inp: Option<&mut Vec<f32>>,
    d_gates: &mut Vec<f32>,
    d_h_next: &mut Vec<f32>,
    d_c_next: &mut Vec<f32>,
) {
    let (g4, rows) = (4 * hd, t * n);
    d_gates.clear();
    d_gates.resize(rows * g4, 0.0);
    for v in [&mut *d_h_next, &mut *d_c_next] {
        v.clear();
        v.resize(n * hd, 0.0);
    }
    for s in (0..t).rev() {
        for (r, row) in (s * n..(s + 1) * n).enumerate() {
            // Every slice cut to length `hd` first, so the loop runs without bounds checks.
            let a = &cache.gates[row * g4..(row + 1) * g4];
            let (ai, af, ag, ao) = (&a[..hd], &a[hd..2 * hd], &a[2 * hd..3 * hd], &a[3 * hd..4 * hd]);
            let da = &mut d_gates[row * g4..(row + 1) * g4];
            let (dai, rest) = da.split_at_mut(hd);
            let (daf, rest) = rest.split_at_mut(hd);
            let (dag, dao) = rest.split_at_mut(hd);
            let (dag, dao) = (&mut dag[..hd], &mut dao[..hd]);
            let tc = &cache.tc[row * hd..(row + 1) * hd];
            let c_prev = match (s, init) {
                (0, Some(st)) => &st.c[r * hd..(r + 1) * hd],
                (0, None) => &ZEROS[..hd],
                _ => &cache.c[(row - n) * hd..(row - n + 1) * hd],
            };
            let dho = &d_h_out[row * hd..(row + 1) * hd];
            let dhn = &d_h_next[r * hd..(r + 1) * hd];
            let dcn = &mut d_c_next[r * hd..(r + 1) * hd];
            for j in 0..hd {
                let (i, f, gg, o, t) = (ai[j], af[j], ag[j], ao[j], tc[j]);
                let dh = dho[j] + dhn[j];
                let dc = dcn[j] + dh * o * (1.0 - t * t);
                dai[j] = dc * gg * i * (1.0 - i);
                daf[j] = dc * c_prev[j] * f * (1.0 - f);
                dag[j] = dc * i * (1.0 - gg * gg);
                dao[j] = dh * t * o * (1.0 - o);
                dcn[j] = dc * f;
            }
        }
        if s > 0 {
            gemm(n, g4, hd, &d_gates[s * n * g4..(s + 1) * n * g4], false, w.w_hh, false, d_h_next, false);
        }
    }
    // h of step s - 1 feeds the gates of step s; step 0 starts from the initial h (zero
    // without one).
    gemm(g4, (t - 1) * n, hd, &d_gates[n * g4..], true, &cache.h[..(t - 1) * n * hd], false, g.w_hh, true);
    if let Some(st) = init {
        gemm(g4, n, hd, &d_gates[..n * g4], true, &st.h, false, g.w_hh, true);
    }
    gemm(g4, rows, d, d_gates, true, inp, false, g.w_ih, true);
    for row in d_gates.chunks_exact(g4) {
        axpy(1.0, row, g.b_ih);
    }
    for row in d_gates.chunks_exact(g4) {
        axpy(1.0, row, g.b_hh);
    }
    if let Some(d_inp) = d_inp {
        d_inp.clear();
        d_inp.resize(rows * d, 0.0);
        gemm(rows, g4, d, d_gates, false, w.w_ih, false, d_inp, false);
    }
}

/// The network as one flat parameter vector (PyTorch's tensors in the order `weight_ih_l0,
/// weight_hh_l0, bias_ih_l0, bias_hh_l0, …_l1, fc.weight, fc.bias`).
#[derive(Clone, Debug, PartialEq)]
pub struct FlatNet {
    /// Widths.
    pub shape: Shape,
    /// Dropout probability between the layers while training.
    pub dropout: f32,
    /// All parameters.
    pub params: Vec<f32>,
}

impl FlatNet {
    /// Copy the parameters out of a burn network.
    pub fn from_net(net: &LstmNet, dropout: f64) -> Self {
        let v = |t: burn::Tensor<2>| t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 weights");
        let v1 = |t: burn::Tensor<1>| t.into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 weights");
        let [h4, inputs] = net.l0.weight_ih.dims();
        let outputs = net.fc_weight.dims()[0];
        let mut params = Vec::new();
        for l in [&net.l0, &net.l1] {
            params.extend(v(l.weight_ih.val()));
            params.extend(v(l.weight_hh.val()));
            params.extend(v1(l.bias_ih.val()));
            params.extend(v1(l.bias_hh.val()));
        }
        params.extend(v(net.fc_weight.val()));
        params.extend(v1(net.fc_bias.val()));
        let shape = Shape { inputs, hidden: h4 / 4, outputs };
        assert_eq!(params.len(), shape.len());
        FlatNet { shape, dropout: dropout as f32, params }
    }

    /// The parameters as [`NetParams`] (what the fast forward pass and model files take).
    pub fn net_params(&self) -> NetParams {
        let Shape { inputs, hidden: hd, outputs } = self.shape;
        let (l1, fc, _) = self.shape.offsets();
        let layer = |p: &[f32], d: usize| {
            let w = split_layer(p, d, hd);
            LayerParams { inputs: d, hidden: hd, weight_ih: w.w_ih.to_vec(), weight_hh: w.w_hh.to_vec(), bias_ih: w.b_ih.to_vec(), bias_hh: w.b_hh.to_vec() }
        };
        NetParams {
            layers: [layer(&self.params[..l1], inputs), layer(&self.params[l1..fc], hd)],
            fc_weight: self.params[fc..fc + outputs * hd].to_vec(),
            fc_bias: self.params[fc + outputs * hd..].to_vec(),
        }
    }

    /// Write the parameters into a burn network of the same shape (its dropout unchanged).
    pub fn to_net(&self, net: LstmNet) -> LstmNet {
        use burn::module::Param;
        use burn::tensor::TensorData;
        let Shape { inputs, hidden: hd, outputs } = self.shape;
        let device = net.fc_bias.val().device();
        let (l1, fc, _) = self.shape.offsets();
        let t2 = |p: &[f32], r: usize, c: usize| Param::from_tensor(burn::Tensor::<2>::from_data(TensorData::new(p.to_vec(), [r, c]), &device));
        let t1 = |p: &[f32]| Param::from_tensor(burn::Tensor::<1>::from_data(TensorData::new(p.to_vec(), [p.len()]), &device));
        let layer = |p: &[f32], d: usize| {
            let w = split_layer(p, d, hd);
            crate::net::LstmLayer { weight_ih: t2(w.w_ih, 4 * hd, d), weight_hh: t2(w.w_hh, 4 * hd, hd), bias_ih: t1(w.b_ih), bias_hh: t1(w.b_hh) }
        };
        LstmNet {
            l0: layer(&self.params[..l1], inputs),
            l1: layer(&self.params[l1..fc], hd),
            dropout: net.dropout,
            fc_weight: t2(&self.params[fc..fc + outputs * hd], outputs, hd),
            fc_bias: t1(&self.params[fc + outputs * hd..]),
        }
    }

    /// The forward pass of `n` windows (`x` batch-major `[n, T, inputs]`) into `ws`; with
    /// `dropout_rng`, dropout is drawn from it (training), otherwise off. Returns the outputs
    /// time-major, `[T n, outputs]`.
    pub fn forward<'w>(&self, x: &[f32], n: usize, dropout_rng: Option<&mut Rng>, ws: &'w mut Workspace) -> &'w [f32] {
        self.forward_seq(x, n, WINDOW, None, dropout_rng, ws)
    }

    /// The forward pass of `n` sequences of `t` steps (`x` batch-major `[n, t, inputs]`), each
    /// from its row of `init` (both layers' `(h, c)`, `[n, H]`) or from zeros. Returns the
    /// outputs time-major, `[t n, outputs]`; [`Self::final_state`] gives where they end.
    pub fn forward_seq<'w>(&self, x: &[f32], n: usize, t: usize, init: Option<&SeqState>, dropout_rng: Option<&mut Rng>, ws: &'w mut Workspace) -> &'w [f32] {
        let Shape { inputs, hidden: hd, outputs } = self.shape;
        let (l1, fc, _) = self.shape.offsets();
        assert_eq!(x.len(), n * t * inputs, "input shape");
        assert!(hd <= ZEROS.len(), "at most {} units per layer", ZEROS.len());
        assert!(t >= 1, "at least one step");
        if let Some(st) = init {
            assert!(st.iter().all(|l| l.h.len() == n * hd && l.c.len() == n * hd), "one initial state per sequence");
        }
        ws.n = n;
        ws.t = t;
        ws.init = init.cloned();
        // Batch-major to time-major.
        ws.x.clear();
        ws.x.resize(t * n * inputs, 0.0);
        for r in 0..n {
            for s in 0..t {
                let (src, dst) = ((r * t + s) * inputs, (s * n + r) * inputs);
                ws.x[dst..dst + inputs].copy_from_slice(&x[src..src + inputs]);
            }
        }
        let w0 = split_layer(&self.params[..l1], inputs, hd);
        layer_forward(n, t, inputs, hd, &ws.x, &w0, &mut ws.l0, init.map(|s| &s[0]));
        ws.mask.clear();
        match dropout_rng {
            Some(rng) if self.dropout > 0.0 => {
                let keep = 1.0 / (1.0 - self.dropout);
                let p = self.dropout as f64;
                ws.mask.extend((0..t * n * hd).map(|_| if rng.uniform() < p { 0.0 } else { keep }));
                ws.in1.clear();
                ws.in1.extend(ws.l0.h.iter().zip(&ws.mask).map(|(h, m)| h * m));
            }
            _ => {
                ws.in1.clear();
                ws.in1.extend_from_slice(&ws.l0.h);
            }
        }
        let w1 = split_layer(&self.params[l1..fc], hd, hd);
        layer_forward(n, t, hd, hd, &ws.in1, &w1, &mut ws.l1, init.map(|s| &s[1]));
        let (fc_w, fc_b) = self.params[fc..].split_at(outputs * hd);
        ws.out.clear();
        for _ in 0..t * n {
            ws.out.extend_from_slice(fc_b);
        }
        gemm(t * n, hd, outputs, &ws.l1.h, false, fc_w, true, &mut ws.out, true);
        &ws.out
    }

    /// After [`Self::forward_seq`]: both layers' `(h, c)` after the last step, `[n, H]` each.
    pub fn final_state(&self, ws: &Workspace) -> SeqState {
        let (n, t, hd) = (ws.n, ws.t, self.shape.hidden);
        let last = |v: &[f32]| v[(t - 1) * n * hd..t * n * hd].to_vec();
        [LayerState { h: last(&ws.l0.h), c: last(&ws.l0.c) }, LayerState { h: last(&ws.l1.h), c: last(&ws.l1.c) }]
    }

    /// After [`Self::forward`]: the masked squared error `Σ m (p - y)²` of the outputs (`y`
    /// `[n, T, outputs]` and `m` `[n, T]` batch-major), and its gradient's share
    /// `m (p - y) / m_total` in `ws.d_out`.
    pub fn output_error(&self, y: &[f32], m: &[f32], m_total: f32, ws: &mut Workspace) -> f64 {
        let (n, t, outputs) = (ws.n, ws.t, self.shape.outputs);
        ws.d_out.clear();
        ws.d_out.resize(t * n * outputs, 0.0);
        let mut sum = 0.0f64;
        for r in 0..n {
            for s in 0..t {
                let mk = m[r * t + s];
                for k in 0..outputs {
                    let e = ws.out[(s * n + r) * outputs + k] - y[(r * t + s) * outputs + k];
                    sum += (mk * e * e) as f64;
                    ws.d_out[(s * n + r) * outputs + k] = mk * e / m_total;
                }
            }
        }
        sum
    }

    /// Loss and gradient of one shard after [`Self::forward`]: `Σ m (p - y)² / (2 m_total)` with
    /// `y` `[n, T, outputs]` and `m` `[n, T]` batch-major, `m_total` the mask's sum over the
    /// whole batch (so the shards' gradients add up to the batch's). The gradient goes to
    /// `ws.grad`; returns the shard's share of the loss. The initial states get no gradient
    /// (truncated back-propagation through time).
    pub fn backward(&self, y: &[f32], m: &[f32], m_total: f32, ws: &mut Workspace) -> f64 {
        let Shape { inputs, hidden: hd, outputs } = self.shape;
        let (l1, fc, len) = self.shape.offsets();
        let (n, t) = (ws.n, ws.t);
        ws.grad.clear();
        ws.grad.resize(len, 0.0);
        let loss = self.output_error(y, m, m_total, ws);
        let (g_layers, g_fc) = ws.grad.split_at_mut(fc);
        let (g0, g1) = g_layers.split_at_mut(l1);
        let (fc_w, _) = self.params[fc..].split_at(outputs * hd);
        let (g_fc_w, g_fc_b) = g_fc.split_at_mut(outputs * hd);
        gemm(outputs, t * n, hd, &ws.d_out, true, &ws.l1.h, false, g_fc_w, true);
        for row in ws.d_out.chunks_exact(outputs) {
            axpy(1.0, row, g_fc_b);
        }
        ws.d_h.clear();
        ws.d_h.resize(t * n * hd, 0.0);
        gemm(t * n, outputs, hd, &ws.d_out, false, fc_w, false, &mut ws.d_h, false);

        let w1 = split_layer(&self.params[l1..fc], hd, hd);
        let Workspace { l0, l1: c1, in1, mask, d_h, d_in, d_gates, d_h_next, d_c_next, x, init, .. } = ws;
        let (i0, i1) = (init.as_ref().map(|s| &s[0]), init.as_ref().map(|s| &s[1]));
        layer_backward(n, t, i1, hd, hd, in1, &w1, c1, d_h, split_layer_mut(g1, hd, hd), Some(d_in), d_gates, d_h_next, d_c_next);
        if !mask.is_empty() {
            d_in.iter_mut().zip(mask.iter()).for_each(|(d, m)| *d *= m);
        }
        let w0 = split_layer(&self.params[..l1], inputs, hd);
        layer_backward(n, t, i0, inputs, hd, x, &w0, l0, d_in, split_layer_mut(g0, inputs, hd), None, d_gates, d_h_next, d_c_next);
        loss / (2.0 * m_total as f64)
    }

    /// Loss and gradient of a batch of windows (`x` `[n, T, inputs]`, `y` `[n, T, outputs]`,
    /// `m` `[n, T]`, batch-major), split into [`SHARDS`] shards on their own threads; the
    /// gradient lands in `shards[0].grad`. `seed` draws the dropout masks (shard `k` from
    /// stream `k`).
    pub fn loss_grad(&self, x: &[f32], y: &[f32], m: &[f32], seed: Option<u64>, shards: &mut [Workspace; SHARDS]) -> f64 {
        self.loss_grad_seq(x, y, m, WINDOW, None, seed, shards).0
    }

    /// [`Self::loss_grad`] over sequences of `t` steps, each from its row of `init` (or zeros);
    /// also returns where each sequence ends (the next chunk's `init`).
    #[allow(clippy::too_many_arguments)]
    pub fn loss_grad_seq(
        &self,
        x: &[f32],
        y: &[f32],
        m: &[f32],
        t: usize,
        init: Option<&SeqState>,
        seed: Option<u64>,
        shards: &mut [Workspace; SHARDS],
    ) -> (f64, SeqState) {
        let (inputs, outputs, hd) = (self.shape.inputs, self.shape.outputs, self.shape.hidden);
        let n = m.len() / t;
        let m_total: f32 = m.iter().sum::<f32>().max(1.0);
        let per = n.div_ceil(SHARDS);
        let rows = |st: &LayerState, lo: usize, hi: usize| LayerState { h: st.h[lo * hd..hi * hd].to_vec(), c: st.c[lo * hd..hi * hd].to_vec() };
        let run = |k: usize, ws: &mut Workspace| -> (f64, Option<SeqState>) {
            let (lo, hi) = ((k * per).min(n), ((k + 1) * per).min(n));
            if lo == hi {
                ws.grad.clear();
                ws.grad.resize(self.shape.len(), 0.0);
                return (0.0, None);
            }
            let mut rng = seed.map(|s| Rng::derive(s, k as u64));
            let part = init.map(|st| [rows(&st[0], lo, hi), rows(&st[1], lo, hi)]);
            self.forward_seq(&x[lo * t * inputs..hi * t * inputs], hi - lo, t, part.as_ref(), rng.as_mut(), ws);
            let loss = self.backward(&y[lo * t * outputs..hi * t * outputs], &m[lo * t..hi * t], m_total, ws);
            (loss, Some(self.final_state(ws)))
        };
        let results: Vec<(f64, Option<SeqState>)> = if cfg!(target_arch = "wasm32") {
            shards.iter_mut().enumerate().map(|(k, ws)| run(k, ws)).collect()
        } else {
            std::thread::scope(|scope| {
                let run = &run;
                let (first, rest) = shards.split_at_mut(1);
                let others: Vec<_> = rest.iter_mut().enumerate().map(|(k, ws)| scope.spawn(move || run(k + 1, ws))).collect();
                let mut results = vec![run(0, &mut first[0])];
                results.extend(others.into_iter().map(|h| h.join().expect("shard thread")));
                results
            })
        };
        let (first, rest) = shards.split_at_mut(1);
        for ws in rest.iter() {
            axpy(1.0, &ws.grad, &mut first[0].grad);
        }
        let mut end: SeqState = Default::default();
        for (_, st) in results.iter() {
            if let Some(st) = st {
                for (e, l) in end.iter_mut().zip(st) {
                    e.h.extend_from_slice(&l.h);
                    e.c.extend_from_slice(&l.c);
                }
            }
        }
        (results.iter().map(|r| r.0).sum(), end)
    }
}
