//! The paper's network in burn: LSTM(3 -> 64) -> dropout 0.2 -> LSTM(64 -> 64) -> dense(64 -> 2),
//! applied at every step of the window.
//!
//! Each LSTM layer is PyTorch's cell (gate order i, f, g, o):
//! `[i f g o] = x W_ih^T + b_ih + h W_hh^T + b_hh`,
//! `c' = sigmoid(f) * c + sigmoid(i) * tanh(g)`, `h' = sigmoid(o) * tanh(c')`.
//! Parameters are stored in PyTorch's layout (`weight_ih: [4H, in]`, `weight_hh: [4H, H]`), and
//! the input projection of all steps is one matmul before the recurrence.
//! Dropout sits between the layers, as in `nn.LSTM(3, 64, num_layers=2, dropout=0.2)`.

use burn::module::Param;
use burn::nn::{Dropout, DropoutConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use burn::tensor::TensorData;
pub use catheter_core::surrogate::params::NetConfig;
use catheter_core::surrogate::params::{LayerParams, NetParams};

/// (h, c) of both layers, each `[N, H]`.
pub type NetState = [(Tensor<2>, Tensor<2>); 2];

/// One LSTM layer, PyTorch layout.
#[derive(Module, Debug)]
pub struct LstmLayer {
    /// `[4H, in]`.
    pub weight_ih: Param<Tensor<2>>,
    /// `[4H, H]`.
    pub weight_hh: Param<Tensor<2>>,
    /// `[4H]`.
    pub bias_ih: Param<Tensor<1>>,
    /// `[4H]`.
    pub bias_hh: Param<Tensor<1>>,
}

/// The paper's network.
#[derive(Module, Debug)]
pub struct LstmNet {
    /// First LSTM layer.
    pub l0: LstmLayer,
    /// Second LSTM layer.
    pub l1: LstmLayer,
    /// Dropout between the layers (active only while training).
    pub dropout: Dropout,
    /// Dense layer, `[2, H]` (PyTorch `fc.weight`).
    pub fc_weight: Param<Tensor<2>>,
    /// `[2]`.
    pub fc_bias: Param<Tensor<1>>,
}

fn values<const D: usize>(p: &Param<Tensor<D>>) -> Vec<f32> {
    p.val().into_data().convert::<f32>().try_to_vec::<f32>().expect("f32 weights")
}

fn param<const D: usize>(v: &[f32], shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    Param::from_tensor(Tensor::from_data(TensorData::new(v.to_vec(), shape), device))
}

impl LstmLayer {
    fn hidden(&self) -> usize {
        self.weight_hh.dims()[1]
    }

    fn params(&self) -> LayerParams {
        LayerParams {
            inputs: self.weight_ih.dims()[1],
            hidden: self.hidden(),
            weight_ih: values(&self.weight_ih),
            weight_hh: values(&self.weight_hh),
            bias_ih: values(&self.bias_ih),
            bias_hh: values(&self.bias_hh),
        }
    }

    fn from_params(p: &LayerParams, device: &Device) -> Self {
        let h4 = 4 * p.hidden;
        LstmLayer {
            weight_ih: param(&p.weight_ih, [h4, p.inputs], device),
            weight_hh: param(&p.weight_hh, [h4, p.hidden], device),
            bias_ih: param(&p.bias_ih, [h4], device),
            bias_hh: param(&p.bias_hh, [h4], device),
        }
    }

    /// The gates' pre-activations from the input alone, for all steps: `[N, T, 4H]`.
    fn project(&self, x: Tensor<3>) -> Tensor<3> {
        let [n, t, d] = x.dims();
        let bias = (self.bias_ih.val() + self.bias_hh.val()).unsqueeze_dim::<2>(0);
        x.reshape([n * t, d]).matmul(self.weight_ih.val().transpose()).add(bias).reshape([n, t, 4 * self.hidden()])
    }

    /// One cell update from the gates' input part `gx: [N, 4H]`.
    fn cell(&self, gx: Tensor<2>, whh_t: Tensor<2>, h: Tensor<2>, c: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        let g = gx + h.matmul(whh_t);
        let mut gates = g.chunk(4, 1).into_iter();
        let (i, f, gg, o) = (gates.next().unwrap(), gates.next().unwrap(), gates.next().unwrap(), gates.next().unwrap());
        let c = sigmoid(f) * c + sigmoid(i) * gg.tanh();
        let h = sigmoid(o) * c.clone().tanh();
        (h, c)
    }

    /// The layer over a sequence `[N, T, in]` -> `[N, T, H]`, from `state` or zeros.
    pub fn forward(&self, x: Tensor<3>, state: Option<(Tensor<2>, Tensor<2>)>) -> (Tensor<3>, (Tensor<2>, Tensor<2>)) {
        let [n, t, _] = x.dims();
        let hd = self.hidden();
        let device = x.device();
        let gx = self.project(x);
        let whh_t = self.weight_hh.val().transpose();
        let (mut h, mut c) = state.unwrap_or_else(|| (Tensor::zeros([n, hd], &device), Tensor::zeros([n, hd], &device)));
        let mut outs = Vec::with_capacity(t);
        for k in 0..t {
            let gk = gx.clone().slice([0..n, k..k + 1, 0..4 * hd]).reshape([n, 4 * hd]);
            (h, c) = self.cell(gk, whh_t.clone(), h, c);
            outs.push(h.clone());
        }
        (Tensor::stack(outs, 1), (h, c))
    }
}

impl LstmNet {
    /// A freshly initialised network ([`NetParams::init`], from `cfg.seed`) on `device`.
    pub fn init(cfg: &NetConfig, device: &Device) -> Self {
        Self::from_params(&NetParams::init(cfg), cfg.dropout, device)
    }

    /// Units per LSTM layer.
    pub fn hidden(&self) -> usize {
        self.l0.hidden()
    }

    /// The weights, copied out as plain vectors.
    pub fn params(&self) -> NetParams {
        NetParams { layers: [self.l0.params(), self.l1.params()], fc_weight: values(&self.fc_weight), fc_bias: values(&self.fc_bias) }
    }

    /// The network with `p`'s weights on `device`, dropout `dropout` between the layers.
    pub fn from_params(p: &NetParams, dropout: f64, device: &Device) -> Self {
        let h = p.hidden();
        LstmNet {
            l0: LstmLayer::from_params(&p.layers[0], device),
            l1: LstmLayer::from_params(&p.layers[1], device),
            dropout: DropoutConfig::new(dropout).init(),
            fc_weight: param(&p.fc_weight, [p.fc_bias.len(), h], device),
            fc_bias: param(&p.fc_bias, [p.fc_bias.len()], device),
        }
    }

    fn dense<const D: usize>(&self, h: Tensor<D>) -> Tensor<D> {
        let w = self.fc_weight.val().transpose().unsqueeze::<D>();
        let b = self.fc_bias.val().unsqueeze::<D>();
        h.matmul(w) + b
    }

    /// The windowed forward pass: `[N, T, 3]` scaled commands -> `[N, T, 2]` scaled positions.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let (h0, _) = self.l0.forward(x, None);
        let (h1, _) = self.l1.forward(self.dropout.forward(h0), None);
        self.dense(h1)
    }

    /// One step `[N, 3]` -> `[N, 2]`, carrying both layers' (h, c).
    pub fn step(&self, x: Tensor<2>, state: Option<NetState>) -> (Tensor<2>, NetState) {
        let [n, _] = x.dims();
        let (s0, s1) = match state {
            Some([s0, s1]) => (Some(s0), Some(s1)),
            None => (None, None),
        };
        let (h0, s0) = self.l0.forward(x.unsqueeze_dim::<3>(1), s0);
        let (h1, s1) = self.l1.forward(h0, s1);
        let y = self.dense(h1).reshape([n, 2]);
        (y, [s0, s1])
    }
}
