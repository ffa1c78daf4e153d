//! The network's parameters as plain `f32` vectors in PyTorch's layout, with no tensor library:
//! what the model file holds ([`super::weights`]), what the fast pass runs ([`super::fast`]),
//! and what training (burn, in `catheter-train`) starts from and ends with. The page and the
//! bridge read and run models through this alone.

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// The network's shape and the seed of its initial weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    /// Inputs per step (Servo1, Servo2, Servo3).
    pub inputs: usize,
    /// LSTM units per layer.
    pub hidden: usize,
    /// Outputs per step (X, Y).
    pub outputs: usize,
    /// Dropout probability between the LSTM layers.
    pub dropout: f64,
    /// Seed of the initial weights.
    pub seed: u64,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig { inputs: 3, hidden: 64, outputs: 2, dropout: 0.2, seed: 1 }
    }
}

/// One LSTM layer, PyTorch layout (gate order i, f, g, o), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerParams {
    /// Inputs of the layer.
    pub inputs: usize,
    /// Units of the layer (H).
    pub hidden: usize,
    /// `[4H, in]`.
    pub weight_ih: Vec<f32>,
    /// `[4H, H]`.
    pub weight_hh: Vec<f32>,
    /// `[4H]`.
    pub bias_ih: Vec<f32>,
    /// `[4H]`.
    pub bias_hh: Vec<f32>,
}

/// The paper's network: two LSTM layers and a dense layer to X, Y.
#[derive(Clone, Debug, PartialEq)]
pub struct NetParams {
    /// The LSTM layers, input side first.
    pub layers: [LayerParams; 2],
    /// Dense layer, `[2, H]` (PyTorch `fc.weight`).
    pub fc_weight: Vec<f32>,
    /// `[2]`.
    pub fc_bias: Vec<f32>,
}

/// `n` values uniform in +-`bound`, as f32.
fn uniform(rng: &mut Rng, n: usize, bound: f64) -> Vec<f32> {
    (0..n).map(|_| rng.range(-bound, bound) as f32).collect()
}

impl LayerParams {
    /// PyTorch's initialisation: every weight and bias uniform in +-1/sqrt(H).
    fn init(inputs: usize, hidden: usize, rng: &mut Rng) -> Self {
        let b = 1.0 / (hidden as f64).sqrt();
        let h4 = 4 * hidden;
        LayerParams {
            inputs,
            hidden,
            weight_ih: uniform(rng, h4 * inputs, b),
            weight_hh: uniform(rng, h4 * hidden, b),
            bias_ih: uniform(rng, h4, b),
            bias_hh: uniform(rng, h4, b),
        }
    }
}

impl NetParams {
    /// Freshly initialised weights (PyTorch's default initialisation), drawn from `cfg.seed`:
    /// the layers in order, each's `weight_ih`, `weight_hh`, `bias_ih`, `bias_hh`, then the dense
    /// layer's weight and bias.
    pub fn init(cfg: &NetConfig) -> Self {
        let mut rng = Rng::derive(cfg.seed, 0x1575);
        let l0 = LayerParams::init(cfg.inputs, cfg.hidden, &mut rng);
        let l1 = LayerParams::init(cfg.hidden, cfg.hidden, &mut rng);
        let b = 1.0 / (cfg.hidden as f64).sqrt();
        let fc_weight = uniform(&mut rng, cfg.outputs * cfg.hidden, b);
        let fc_bias = uniform(&mut rng, cfg.outputs, b);
        NetParams { layers: [l0, l1], fc_weight, fc_bias }
    }

    /// Units per LSTM layer.
    pub fn hidden(&self) -> usize {
        self.layers[0].hidden
    }

    /// Every tensor under PyTorch's name with its shape (`lstm.weight_ih_l0`, ..., `fc.bias`),
    /// in a fixed order.
    pub fn named(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        for (k, l) in self.layers.iter().enumerate() {
            let h4 = 4 * l.hidden;
            out.push((format!("lstm.weight_ih_l{k}"), vec![h4, l.inputs], &l.weight_ih[..]));
            out.push((format!("lstm.weight_hh_l{k}"), vec![h4, l.hidden], &l.weight_hh[..]));
            out.push((format!("lstm.bias_ih_l{k}"), vec![h4], &l.bias_ih[..]));
            out.push((format!("lstm.bias_hh_l{k}"), vec![h4], &l.bias_hh[..]));
        }
        out.push(("fc.weight".into(), vec![self.fc_bias.len(), self.hidden()], &self.fc_weight[..]));
        out.push(("fc.bias".into(), vec![self.fc_bias.len()], &self.fc_bias[..]));
        out
    }
}
