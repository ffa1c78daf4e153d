//! The paper's training (section III-B), top to bottom: mini-batches of 128 windows, Adam at
//! lr 1e-3 on the masked MSE over all steps of each window (or, with [`LossSteps::Last`], over
//! the last step only, the one the environment and the tables read), ReduceLROnPlateau (factor 0.5,
//! patience 10) and early stopping (patience 30, at most 300 epochs) on the validation loss,
//! restoring the best weights. Validation windows come from whole trials held out of training.
//! Deterministic given the seed: the split, the initial weights, the batch order and dropout.

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorData;
use serde::{Deserialize, Serialize};

use super::net::{LstmNet, NetConfig};
use super::windows::WindowSet;
use super::{Scaling, Surrogate, WINDOW};
use crate::log::TrialLog;
use crate::rng::Rng;

/// Which steps of each window the loss (training and validation) is taken over.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LossSteps {
    /// Every real (unpadded) step: the paper's sequence-to-sequence loss.
    #[default]
    All,
    /// Only the window's last step: the prediction the environment and tables I-III use.
    Last,
}

impl std::str::FromStr for LossSteps {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "all" => Ok(LossSteps::All),
            "last" => Ok(LossSteps::Last),
            _ => Err(format!("unknown loss steps '{s}' (expected all or last)")),
        }
    }
}

/// Hyperparameters; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Windows per mini-batch.
    pub batch: usize,
    /// Adam's initial learning rate.
    pub lr: f64,
    /// ReduceLROnPlateau: factor.
    pub plateau_factor: f64,
    /// ReduceLROnPlateau: epochs without improvement before reducing.
    pub plateau_patience: usize,
    /// Smallest learning rate the plateau rule goes down to.
    pub min_lr: f64,
    /// Early stopping: epochs without improvement before stopping.
    pub early_stop_patience: usize,
    /// Most epochs.
    pub max_epochs: usize,
    /// Fraction of trials held out for validation.
    pub val_fraction: f64,
    /// Relative improvement of the validation loss that counts as better.
    pub min_rel_improvement: f64,
    /// Seed of the split, the initial weights, the batch order and dropout.
    pub seed: u64,
    /// Steps of each window the loss is taken over.
    #[serde(default)]
    pub loss: LossSteps,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            batch: 128,
            lr: 1e-3,
            plateau_factor: 0.5,
            plateau_patience: 10,
            min_lr: 1e-6,
            early_stop_patience: 30,
            max_epochs: 300,
            val_fraction: 0.15,
            min_rel_improvement: 1e-4,
            seed: 1,
            loss: LossSteps::All,
        }
    }
}

/// What one epoch did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochReport {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss (scaled units, MSE).
    pub train_loss: f64,
    /// Validation loss (scaled units, MSE).
    pub val_loss: f64,
    /// Validation RMSE in mm, both axes.
    pub val_rmse_mm: f64,
    /// Learning rate used in this epoch.
    pub lr: f64,
    /// Whether this epoch is the best so far.
    pub best: bool,
}

/// The result of a training run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// Its validation RMSE, mm.
    pub best_val_rmse_mm: f64,
    /// Training and validation trials and windows.
    pub train_trials: usize,
    /// Trials held out.
    pub val_trials: usize,
    /// Training windows per epoch.
    pub train_windows: usize,
    /// Validation windows.
    pub val_windows: usize,
    /// Why it stopped.
    pub stopped: String,
    /// Every epoch.
    pub history: Vec<EpochReport>,
}

/// Split trial indices into (train, validation) by trial, from the seed.
pub fn split_trials(n: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    Rng::derive(seed, 0x5911).shuffle(&mut idx);
    let n_val = ((n as f64 * val_fraction).round() as usize).clamp(usize::from(n > 1), n.saturating_sub(1));
    let val = idx[..n_val].to_vec();
    let train = idx[n_val..].to_vec();
    (train, val)
}

/// Masked MSE over all real steps of the windows: `sum(m (p - y)^2) / (2 sum(m))`.
fn masked_mse(pred: Tensor<3>, y: Tensor<3>, m: Tensor<3>) -> Tensor<1> {
    let d = (pred - y) * m.clone();
    (d.clone() * d).sum() / (m.sum() * 2.0)
}

fn batch_tensors(ws: &WindowSet, idx: &[usize], loss: LossSteps, device: &Device) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let n = idx.len();
    let (x, y, mut m) = ws.gather(idx);
    if loss == LossSteps::Last {
        // The last step of a window is always real; weigh it alone.
        for (k, w) in m.iter_mut().enumerate() {
            *w = if k % WINDOW == WINDOW - 1 { 1.0 } else { 0.0 };
        }
    }
    (
        Tensor::from_data(TensorData::new(x, [n, WINDOW, 3]), device),
        Tensor::from_data(TensorData::new(y, [n, WINDOW, 2]), device),
        Tensor::from_data(TensorData::new(m, [n, WINDOW, 1]), device),
    )
}

/// Validation loss (scaled MSE over the `loss` steps) of `net` on `ws`.
pub fn eval_loss(net: &LstmNet, ws: &WindowSet, loss: LossSteps, device: &Device) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    let all: Vec<usize> = (0..ws.len()).collect();
    for chunk in all.chunks(2048) {
        let (x, y, m) = batch_tensors(ws, chunk, loss, device);
        let d = (net.forward(x) - y) * m.clone();
        num += (d.clone() * d).sum().into_scalar::<f32>() as f64;
        den += 2.0 * m.sum().into_scalar::<f32>() as f64;
    }
    num / den.max(1.0)
}

/// Train on `logs` (split by trial) on `device` (an autodiff device), calling `progress`
/// after each epoch. Returns the best model (on the inner device) and the report.
pub fn train(
    logs: &[TrialLog],
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    mut progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), String> {
    if logs.len() < 2 {
        return Err(format!("need at least 2 trials to split by trial, got {}", logs.len()));
    }
    device.seed(cfg.seed);
    let scaling = Scaling::fit(logs);
    let (tr, va) = split_trials(logs.len(), cfg.val_fraction, cfg.seed);
    let train_ws = WindowSet::build(&tr.iter().map(|&i| &logs[i]).collect::<Vec<_>>(), &scaling);
    let val_ws = WindowSet::build(&va.iter().map(|&i| &logs[i]).collect::<Vec<_>>(), &scaling);
    let inner = device.clone().inner();
    // The mm scale of the MSE (both axes), to report an RMSE in mm.
    let span = [
        scaling.output_max_mm[0] - scaling.output_min_mm[0],
        scaling.output_max_mm[1] - scaling.output_min_mm[1],
    ];
    let to_rmse_mm = |mse: f64| -> f64 {
        // mse is the mean over both axes of the scaled squared error; undo each axis' scale
        // with the mean of the two squared spans (exact when they are equal).
        (mse * (span[0] * span[0] + span[1] * span[1]) / 2.0).sqrt()
    };

    let mut net = LstmNet::init(net_cfg, device);
    let mut optim = AdamConfig::new().init();
    let mut rng = Rng::derive(cfg.seed, 0xba7c);
    let mut order: Vec<usize> = (0..train_ws.len()).collect();
    let mut lr = cfg.lr;
    let mut best: Option<(LstmNet, f64, usize)> = None;
    let (mut since_best, mut since_plateau_best, mut plateau_best) = (0usize, 0usize, f64::INFINITY);
    let mut history = Vec::new();
    let mut stopped = format!("reached the epoch limit ({})", cfg.max_epochs);

    for epoch in 1..=cfg.max_epochs {
        rng.shuffle(&mut order);
        let (mut loss_sum, mut batches) = (0.0f64, 0usize);
        for idx in order.chunks(cfg.batch) {
            let (x, y, m) = batch_tensors(&train_ws, idx, cfg.loss, device);
            let loss = masked_mse(net.forward(x), y, m);
            loss_sum += loss.clone().into_scalar::<f32>() as f64;
            batches += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(lr, net, grads);
        }
        let valid = net.valid();
        let val_loss = eval_loss(&valid, &val_ws, cfg.loss, &inner);
        let improved = best.as_ref().is_none_or(|b| val_loss < b.1 * (1.0 - cfg.min_rel_improvement));
        let report = EpochReport {
            epoch,
            train_loss: loss_sum / batches.max(1) as f64,
            val_loss,
            val_rmse_mm: to_rmse_mm(val_loss),
            lr,
            best: improved,
        };
        progress(&report);
        history.push(report);
        if improved {
            best = Some((valid, val_loss, epoch));
            since_best = 0;
        } else {
            since_best += 1;
        }
        // ReduceLROnPlateau keeps its own best, as Keras and PyTorch do.
        if val_loss < plateau_best * (1.0 - cfg.min_rel_improvement) {
            plateau_best = val_loss;
            since_plateau_best = 0;
        } else {
            since_plateau_best += 1;
            if since_plateau_best >= cfg.plateau_patience {
                lr = (lr * cfg.plateau_factor).max(cfg.min_lr);
                since_plateau_best = 0;
            }
        }
        if since_best >= cfg.early_stop_patience {
            stopped = format!("no improvement for {} epochs", cfg.early_stop_patience);
            break;
        }
    }
    let (net, best_val_loss, best_epoch) = best.expect("at least one epoch");
    let report = TrainReport {
        epochs: history.len(),
        best_epoch,
        best_val_loss,
        best_val_rmse_mm: to_rmse_mm(best_val_loss),
        train_trials: tr.len(),
        val_trials: va.len(),
        train_windows: train_ws.len(),
        val_windows: val_ws.len(),
        stopped,
        history,
    };
    Ok((Surrogate { net, scaling, device: inner }, report))
}
