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

use crate::bptt::{FlatNet, Workspace, SHARDS};
use crate::net::{LstmNet, NetConfig};
use catheter_core::linalg::Adam;
use catheter_core::log::{ServoRanges, TrialLog};
use catheter_core::rng::Rng;
use catheter_core::surrogate::calibration::Calibration;
use catheter_core::surrogate::trial::{self, Context};
use catheter_core::surrogate::windows::WindowSet;
use catheter_core::surrogate::{Scaling, Surrogate, WINDOW};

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

/// Which implementation computes the gradients. Both run the same network, loss, Adam
/// (burn's ε = 1e-5), schedule and data order; `train/tests/bptt.rs` checks that their
/// gradients agree.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// burn's autodiff on the device given to [`train`].
    Burn,
    /// Plain-Rust back-propagation through time ([`super::bptt`]) on sgemm, on
    /// [`super::bptt::SHARDS`] threads.
    #[default]
    Fast,
}

impl Engine {
    fn burn() -> Self {
        Engine::Burn
    }
}

impl std::str::FromStr for Engine {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "burn" => Ok(Engine::Burn),
            "fast" => Ok(Engine::Fast),
            _ => Err(format!("unknown engine '{s}' (expected fast or burn)")),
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
    /// The implementation that computes the gradients (files written before it existed were
    /// trained by burn).
    #[serde(default = "Engine::burn")]
    pub engine: Engine,
    /// What the model remembers: the paper's windows, or whole trials ([`train_trials`]).
    #[serde(default)]
    pub context: Context,
    /// With [`Context::Trial`]: steps per chunk of truncated back-propagation through time
    /// (the state carries across chunks; the gradient stops at a chunk's start).
    #[serde(default = "default_chunk")]
    pub chunk: usize,
    /// The servo ranges the inputs are scaled over: the paper's rig's unless the logs come
    /// from another rig (written to files only when they differ).
    #[serde(default, skip_serializing_if = "ServoRanges::is_rig")]
    pub servo_ranges: ServoRanges,
    /// With [`Context::Trial`]: how each trial's unknown starting state is set (written to
    /// files only when it is not the warm-up). [`trial::Start::Estimate`]: each trial starts
    /// from the history ([`trial::Prefix::History`]) the network being trained predicts its
    /// first logged second best from, chosen again every [`REESTIMATE_EPOCHS`].
    #[serde(default, skip_serializing_if = "is_warmup")]
    pub trial_start: trial::Start,
    /// Keep the last epoch's weights rather than the best on the validation trials (for few
    /// trials, where one held-out trial is a noisy judge: the epochs are then chosen by
    /// cross-validation, `catheter train lstm --select`). Early stopping still watches them.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_last: bool,
}

fn is_warmup(s: &trial::Start) -> bool {
    *s == trial::Start::Warmup
}

/// Epochs between the choices of each trial's history when training with an estimated start.
pub const REESTIMATE_EPOCHS: usize = 10;

fn default_chunk() -> usize {
    100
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
            engine: Engine::Fast,
            context: Context::Window,
            chunk: default_chunk(),
            servo_ranges: ServoRanges::RIG,
            trial_start: trial::Start::Warmup,
            keep_last: false,
        }
    }
}

impl TrainConfig {
    /// The defaults for the stateful model: batches of 4 whole trials, chunks of 25 steps,
    /// Adam at 2e-3, and more patience (an epoch is a few dozen updates, not hundreds). Chosen
    /// on the twin's train set against test sets of seeds 2, 7 and 4242 (docs/lstm.md, "The
    /// stateful surrogate"): batch 8 and chunks of 50 steps gave 0.354 / 0.356 / 0.415 mm RMSE,
    /// these 0.301 / 0.308 / 0.367 mm.
    pub fn trial() -> Self {
        TrainConfig {
            batch: 4,
            lr: 2e-3,
            plateau_patience: 15,
            early_stop_patience: 40,
            max_epochs: 400,
            context: Context::Trial,
            chunk: 25,
            ..TrainConfig::default()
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

/// The windows at `idx` as (inputs, targets, mask), the mask keeping only the `loss` steps.
fn gather(ws: &WindowSet, idx: &[usize], loss: LossSteps) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (x, y, mut m) = ws.gather(idx);
    if loss == LossSteps::Last {
        // The last step of a window is always real; weigh it alone.
        for (k, w) in m.iter_mut().enumerate() {
            *w = if k % WINDOW == WINDOW - 1 { 1.0 } else { 0.0 };
        }
    }
    (x, y, m)
}

fn batch_tensors(ws: &WindowSet, idx: &[usize], loss: LossSteps, device: &Device) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let n = idx.len();
    let (x, y, m) = gather(ws, idx, loss);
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

/// One implementation of the training step, behind the schedule of [`train`].
trait Step {
    /// One epoch over `batches` at learning rate `lr`; the mean training loss.
    fn epoch(&mut self, batches: &mut dyn Iterator<Item = &[usize]>, lr: f64) -> f64;
    /// The validation loss of the current weights.
    fn val_loss(&mut self) -> f64;
    /// Remember the current weights as the best.
    fn keep(&mut self);
    /// The best weights, as a burn network on the inner (non-autodiff) device.
    fn best(self: Box<Self>) -> LstmNet;
}

/// burn's autodiff.
struct BurnStep<'a> {
    /// Always `Some` between steps (taken while the optimiser consumes it).
    net: Option<LstmNet>,
    optim: burn::optim::ModuleOptimizer,
    best: Option<LstmNet>,
    valid: Option<LstmNet>,
    train: &'a WindowSet,
    val: &'a WindowSet,
    loss: LossSteps,
    device: Device,
}

impl Step for BurnStep<'_> {
    fn epoch(&mut self, batches: &mut dyn Iterator<Item = &[usize]>, lr: f64) -> f64 {
        let (mut sum, mut count) = (0.0f64, 0usize);
        for idx in batches {
            let (x, y, m) = batch_tensors(self.train, idx, self.loss, &self.device);
            let net = self.net.take().expect("network");
            let loss = masked_mse(net.forward(x), y, m);
            sum += loss.clone().into_scalar::<f32>() as f64;
            count += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            self.net = Some(self.optim.step(lr, net, grads));
        }
        sum / count.max(1) as f64
    }
    fn val_loss(&mut self) -> f64 {
        let valid = self.net.as_ref().expect("network").valid();
        let inner = self.device.clone().inner();
        let l = eval_loss(&valid, self.val, self.loss, &inner);
        self.valid = Some(valid);
        l
    }
    fn keep(&mut self) {
        self.best = self.valid.take();
    }
    fn best(self: Box<Self>) -> LstmNet {
        self.best.expect("at least one epoch")
    }
}

/// What both plain-Rust steps hold: the flat network, Adam, the shards' buffers, the dropout
/// stream, the best weights so far and a network to write them into.
struct Flat {
    net: FlatNet,
    adam: Adam,
    shards: Box<[Workspace; SHARDS]>,
    dropout_rng: Rng,
    best: Option<Vec<f32>>,
    template: LstmNet,
}

impl Flat {
    /// From `init`'s weights, Adam at `cfg.lr` (burn's ε = 1e-5); the returned network is
    /// built on `device`'s inner (non-autodiff) device.
    fn new(net_cfg: &NetConfig, cfg: &TrainConfig, device: &Device, init: &LstmNet) -> Flat {
        let fresh = LstmNet::init(net_cfg, &device.clone().inner());
        let net = FlatNet::from_net(init, net_cfg.dropout);
        let n = net.params.len();
        Flat {
            net,
            adam: Adam::with_eps(n, cfg.lr as f32, 1e-5),
            shards: Box::default(),
            dropout_rng: Rng::derive(cfg.seed, 0xd209),
            best: None,
            template: fresh,
        }
    }

    fn keep(&mut self) {
        self.best = Some(self.net.params.clone());
    }

    fn best(self) -> LstmNet {
        let net = FlatNet { params: self.best.expect("at least one epoch"), ..self.net };
        net.to_net(self.template)
    }
}

/// Plain-Rust back-propagation through time.
struct FastStep<'a> {
    flat: Flat,
    train: &'a WindowSet,
    val: &'a WindowSet,
    loss: LossSteps,
}

impl Step for FastStep<'_> {
    fn epoch(&mut self, batches: &mut dyn Iterator<Item = &[usize]>, lr: f64) -> f64 {
        self.flat.adam.lr = lr as f32;
        let (mut sum, mut count) = (0.0f64, 0usize);
        for idx in batches {
            let (x, y, m) = gather(self.train, idx, self.loss);
            let seed = self.flat.dropout_rng.next_u64();
            sum += self.flat.net.loss_grad(&x, &y, &m, Some(seed), &mut self.flat.shards);
            count += 1;
            self.flat.adam.step(&mut self.flat.net.params, &self.flat.shards[0].grad);
        }
        sum / count.max(1) as f64
    }
    fn val_loss(&mut self) -> f64 {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        let all: Vec<usize> = (0..self.val.len()).collect();
        // Forward passes only (no dropout, no gradient).
        let ws = &mut self.flat.shards[0];
        for chunk in all.chunks(512) {
            let (x, y, m) = gather(self.val, chunk, self.loss);
            let m_total: f32 = m.iter().sum();
            self.flat.net.forward(&x, chunk.len(), None, ws);
            num += self.flat.net.output_error(&y, &m, m_total.max(1.0), ws);
            den += 2.0 * m_total as f64;
        }
        num / den.max(1.0)
    }
    fn keep(&mut self) {
        self.flat.keep();
    }
    fn best(self: Box<Self>) -> LstmNet {
        self.flat.best()
    }
}

/// The engine `cfg.engine` over freshly initialised weights.
fn make_step<'a>(
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    train_ws: &'a WindowSet,
    val_ws: &'a WindowSet,
    device: &Device,
    init: Option<&LstmNet>,
) -> Box<dyn Step + 'a> {
    let net = LstmNet::init(net_cfg, device);
    match cfg.engine {
        Engine::Burn => Box::new(BurnStep {
            net: Some(net),
            optim: AdamConfig::new().init(),
            best: None,
            valid: None,
            train: train_ws,
            val: val_ws,
            loss: cfg.loss,
            device: device.clone(),
        }),
        Engine::Fast => Box::new(FastStep { flat: Flat::new(net_cfg, cfg, device, init.unwrap_or(&net)), train: train_ws, val: val_ws, loss: cfg.loss }),
    }
}

/// Milliseconds per training batch (forward, backward, Adam) of `cfg.engine`, over the first
/// `batches` batches of `cfg.batch` windows of `logs` (for `catheter bench`; no validation).
pub fn batch_ms(logs: &[TrialLog], net_cfg: &NetConfig, cfg: &TrainConfig, device: &Device, batches: usize) -> f64 {
    device.seed(cfg.seed);
    let scaling = Scaling::fit_in(logs, &cfg.servo_ranges);
    let ws = WindowSet::build(&logs.iter().collect::<Vec<_>>(), &scaling);
    let mut step = make_step(net_cfg, cfg, &ws, &ws, device, None);
    let order: Vec<usize> = (0..ws.len()).collect();
    let batches = batches.min(ws.len() / cfg.batch).max(1);
    // One batch to warm up (allocations, thread start), then the timed ones.
    step.epoch(&mut order.chunks(cfg.batch).take(1), cfg.lr);
    let t = std::time::Instant::now();
    step.epoch(&mut order.chunks(cfg.batch).take(batches), cfg.lr);
    t.elapsed().as_secs_f64() * 1e3 / batches as f64
}

/// Why a training run could not start.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TrainError {
    /// Fewer than two trials: the split is by trial, so validation needs one of its own.
    #[error("need at least 2 trials to split by trial, got {trials}")]
    TooFewTrials {
        /// The trials given.
        trials: usize,
    },
    /// `fine_tune` with the burn engine.
    #[error("fine-tuning runs on the fast engine only")]
    FineTuneNeedsFast,
    /// A stateful run's chunk of zero steps.
    #[error("the chunk must be at least one step")]
    EmptyChunk,
}

/// Train on `logs` (split by trial) with `cfg.engine`, calling `progress` after each epoch.
/// `device` is an autodiff device (the burn engine trains on it; the fast engine only builds the
/// returned network there). Returns the best model (on the inner device) and the report.
pub fn train(
    logs: &[TrialLog],
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    train_from(logs, net_cfg, cfg, device, None, progress)
}

/// [`train`] starting from `init`'s weights and keeping its scaling (fine-tuning, e.g. on a
/// rig with an effect on or off); the fast engine only.
pub fn fine_tune(
    logs: &[TrialLog],
    init: &Surrogate,
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    if cfg.engine != Engine::Fast {
        return Err(TrainError::FineTuneNeedsFast);
    }
    train_from(logs, net_cfg, cfg, device, Some(init), progress)
}

fn train_from(
    logs: &[TrialLog],
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    init: Option<&Surrogate>,
    mut progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    if logs.len() < 2 {
        return Err(TrainError::TooFewTrials { trials: logs.len() });
    }
    device.seed(cfg.seed);
    let scaling = init.map(|m| m.scaling.clone()).unwrap_or_else(|| Scaling::fit_in(logs, &cfg.servo_ranges));
    let (tr, va) = split_trials(logs.len(), cfg.val_fraction, cfg.seed);
    let train_ws = WindowSet::build(&tr.iter().map(|&i| &logs[i]).collect::<Vec<_>>(), &scaling);
    let val_ws = WindowSet::build(&va.iter().map(|&i| &logs[i]).collect::<Vec<_>>(), &scaling);
    let inner = device.clone().inner();
    let to_rmse_mm = rmse_mm(&scaling);

    let init = init.map(|m| LstmNet::from_params(m.params(), net_cfg.dropout, &inner));
    let mut step = make_step(net_cfg, cfg, &train_ws, &val_ws, device, init.as_ref());
    let fit = schedule(step.as_mut(), train_ws.len(), cfg, &to_rmse_mm, &mut progress);
    let net = step.best();
    let report = fit.report(&to_rmse_mm, tr.len(), va.len(), train_ws.len(), val_ws.len());
    Ok((Surrogate::new(net.params(), scaling, Default::default()), report))
}

/// The RMSE in mm of a scaled MSE (the mean over both axes of the scaled squared error): each
/// axis' scale undone with the mean of the two squared spans (exact when they are equal).
fn rmse_mm(scaling: &Scaling) -> impl Fn(f64) -> f64 {
    let span = [scaling.output_max_mm[0] - scaling.output_min_mm[0], scaling.output_max_mm[1] - scaling.output_min_mm[1]];
    move |mse: f64| (mse * (span[0] * span[0] + span[1] * span[1]) / 2.0).sqrt()
}

/// One trial as logged: its times (s), commands (deg) and tracked positions (mm).
type Logged = (Vec<f64>, Vec<[f64; 3]>, Vec<[f64; 2]>);

/// Whole trials as training sequences: each trial's start ([`trial::prefixed_inputs`]: the
/// warm-up, or a history) with targets and mask zero, then its samples (mask 1).
struct Sequences {
    trials: Vec<Logged>,
    /// Each trial's anchor ([`trial::Start::Anchored`]), scaled: subtracted from its targets.
    offsets: Vec<[f32; 2]>,
    x: Vec<Vec<[f32; 3]>>,
    y: Vec<Vec<[f32; 2]>>,
    m: Vec<Vec<f32>>,
}

impl Sequences {
    /// The trials of `logs` started as `start` says (an estimate starts from history 0, the
    /// first command held, until [`Self::estimate`] chooses), through `chain`'s commands.
    fn build(logs: &[&TrialLog], scaling: &Scaling, chain: &Calibration, start: trial::Start) -> Sequences {
        let trials = logs
            .iter()
            .map(|l| {
                let t = l.samples.iter().map(|r| r.t_s).collect();
                let c = l.samples.iter().map(|r| [r.servo1_deg, r.servo2_deg, r.servo3_deg]).collect();
                let y = l.samples.iter().map(|r| [r.x_mm, r.y_mm]).collect();
                (t, c, y)
            })
            .collect::<Vec<_>>();
        let prefix = match start {
            trial::Start::Warmup => trial::Prefix::Warmup,
            trial::Start::Estimate | trial::Start::Anchored => trial::Prefix::History(0),
        };
        let offsets = vec![[0.0; 2]; trials.len()];
        let mut s = Sequences { trials, offsets, x: Vec::new(), y: Vec::new(), m: Vec::new() };
        s.start_as(&vec![prefix; s.trials.len()], scaling, chain);
        s
    }

    /// Start each trial `i` as `prefix[i]` says.
    fn start_as(&mut self, prefix: &[trial::Prefix], scaling: &Scaling, chain: &Calibration) {
        (self.x, self.y, self.m) = (Vec::new(), Vec::new(), Vec::new());
        for (((t, c, logged), &p), o) in self.trials.iter().zip(prefix).zip(&self.offsets) {
            let (x, n) = trial::prefixed_inputs(scaling, chain, t, c, p);
            let mut y = vec![[0.0; 2]; n];
            y.extend(logged.iter().map(|r| {
                let v = scaling.output(r[0], r[1]);
                [v[0] - o[0], v[1] - o[1]]
            }));
            let mut m = vec![0.0; n];
            m.extend(std::iter::repeat_n(1.0, logged.len()));
            self.x.push(x);
            self.y.push(y);
            self.m.push(m);
        }
    }

    /// Choose each trial's history as [`trial::estimate_history`] does, with the network `net`;
    /// with `anchor`, also each trial's anchor ([`trial::anchor_offset_mm`] of that history's
    /// prediction), less their mean over the trials when `centred` (the training trials: the
    /// network keeps the mean map, each trial its shift from it).
    fn estimate(&mut self, net: &FlatNet, scaling: &Scaling, chain: &Calibration, anchor: Option<bool>) {
        use rayon::prelude::*;
        let lstm = catheter_core::surrogate::fast::FastLstm::new(&net.net_params());
        let chosen: Vec<(usize, [f64; 2])> = self
            .trials
            .par_iter()
            .map(|(t, c, y)| {
                let (k, p) = trial::estimate_history(&lstm, scaling, chain, t, c, y, anchor.is_some());
                (k, trial::anchor_offset_mm(&p, y, trial::estimate_samples(t)))
            })
            .collect();
        if let Some(centred) = anchor {
            let span = |i: usize| (scaling.output_max_mm[i] - scaling.output_min_mm[i]).max(f64::MIN_POSITIVE);
            let mean = |i: usize| if centred { chosen.iter().map(|c| c.1[i]).sum::<f64>() / chosen.len().max(1) as f64 } else { 0.0 };
            let (m0, m1) = (mean(0), mean(1));
            self.offsets = chosen.iter().map(|(_, o)| [((o[0] - m0) / span(0)) as f32, ((o[1] - m1) / span(1)) as f32]).collect();
        }
        let prefix: Vec<trial::Prefix> = chosen.iter().map(|c| trial::Prefix::History(c.0)).collect();
        self.start_as(&prefix, scaling, chain);
    }

    fn len(&self) -> usize {
        self.x.len()
    }

    /// Steps `from..to` of the sequences `idx`, batch-major (`[n, to - from, ·]`); a
    /// sequence shorter than `to` is padded with its last input and mask 0.
    fn gather(&self, idx: &[usize], from: usize, to: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (mut x, mut y, mut m) = (Vec::new(), Vec::new(), Vec::new());
        for &i in idx {
            let last = *self.x[i].last().expect("a sequence is never empty");
            for k in from..to {
                x.extend_from_slice(self.x[i].get(k).unwrap_or(&last));
                y.extend_from_slice(self.y[i].get(k).unwrap_or(&[0.0; 2]));
                m.push(self.m[i].get(k).copied().unwrap_or(0.0));
            }
        }
        (x, y, m)
    }

    fn longest(&self, idx: &[usize]) -> usize {
        idx.iter().map(|&i| self.x[i].len()).max().unwrap_or(0)
    }
}

/// Truncated back-propagation through time over whole trials: each batch of trials runs
/// chunk by chunk from a zero state, the state carried from chunk to chunk, an Adam step
/// after each chunk.
///
/// With an estimated start, every [`REESTIMATE_EPOCHS`] each trial's history is chosen again
/// with the network as it stands (the validation trials' too: their first second picks it).
struct TrialStep<'a> {
    flat: Flat,
    train: Sequences,
    val: Sequences,
    chunk: usize,
    estimate: Option<(&'a Scaling, &'a Calibration)>,
    /// With [`trial::Start::Anchored`]: each trial's targets shifted by its anchor, chosen
    /// with its history.
    anchored: bool,
    epochs: usize,
}

impl Step for TrialStep<'_> {
    fn epoch(&mut self, batches: &mut dyn Iterator<Item = &[usize]>, lr: f64) -> f64 {
        if let Some((scaling, chain)) = self.estimate.filter(|_| self.epochs > 0 && self.epochs.is_multiple_of(REESTIMATE_EPOCHS)) {
            self.train.estimate(&self.flat.net, scaling, chain, self.anchored.then_some(true));
            self.val.estimate(&self.flat.net, scaling, chain, self.anchored.then_some(false));
        }
        self.epochs += 1;
        self.flat.adam.lr = lr as f32;
        let (mut sum, mut count) = (0.0f64, 0usize);
        for idx in batches {
            let steps = self.train.longest(idx);
            let mut state = None;
            for from in (0..steps).step_by(self.chunk) {
                let to = (from + self.chunk).min(steps);
                let (x, y, m) = self.train.gather(idx, from, to);
                let seed = self.flat.dropout_rng.next_u64();
                let (loss, end) = self.flat.net.loss_grad_seq(&x, &y, &m, to - from, state.as_ref(), Some(seed), &mut self.flat.shards);
                state = Some(end);
                // A chunk of warm-up only has nothing to learn from.
                if m.iter().any(|&v| v > 0.0) {
                    self.flat.adam.step(&mut self.flat.net.params, &self.flat.shards[0].grad);
                    sum += loss;
                    count += 1;
                }
            }
        }
        sum / count.max(1) as f64
    }
    fn val_loss(&mut self) -> f64 {
        let all: Vec<usize> = (0..self.val.len()).collect();
        let steps = self.val.longest(&all);
        let (x, y, m) = self.val.gather(&all, 0, steps);
        let m_total: f32 = m.iter().sum();
        let ws = &mut self.flat.shards[0];
        self.flat.net.forward_seq(&x, all.len(), steps, None, None, ws);
        self.flat.net.output_error(&y, &m, m_total.max(1.0), ws) / (2.0 * m_total.max(1.0) as f64)
    }
    fn keep(&mut self) {
        self.flat.keep();
    }
    fn best(self: Box<Self>) -> LstmNet {
        self.flat.best()
    }
}

/// Train the stateful surrogate ([`trial`]) on `logs`, split by trial, with the fast engine:
/// the paper's network, loss on every sample of a trial run from its start, `cfg.batch`
/// trials per batch, chunks of `cfg.chunk` steps. Returns the best model and the report
/// (its `*_windows` count samples).
pub fn train_trials(
    logs: &[TrialLog],
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    train_trials_from(logs, &Calibration::default(), net_cfg, cfg, device, None, progress)
}

/// [`train_trials`] with `chain`'s operators on the commands before the network (the grey-box
/// surrogate's plays): each trial's start, a history too, passes them with its commands.
pub fn train_trials_in(
    logs: &[TrialLog],
    chain: &Calibration,
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    train_trials_from(logs, chain, net_cfg, cfg, device, None, progress)
}

/// [`train_trials`] starting from `init`'s weights and keeping its scaling (fine-tuning a
/// stateful model, e.g. in the diagnosis's grey-box stage or `catheter calibrate`).
pub fn fine_tune_trials(
    logs: &[TrialLog],
    init: &Surrogate,
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    train_trials_from(logs, &Calibration::default(), net_cfg, cfg, device, Some(init), progress)
}

fn train_trials_from(
    logs: &[TrialLog],
    chain: &Calibration,
    net_cfg: &NetConfig,
    cfg: &TrainConfig,
    device: &Device,
    init: Option<&Surrogate>,
    mut progress: impl FnMut(&EpochReport),
) -> Result<(Surrogate, TrainReport), TrainError> {
    if logs.len() < 2 {
        return Err(TrainError::TooFewTrials { trials: logs.len() });
    }
    if cfg.chunk < 1 {
        return Err(TrainError::EmptyChunk);
    }
    device.seed(cfg.seed);
    let scaling = init.map(|m| m.scaling.clone()).unwrap_or_else(|| Scaling::fit_in(logs, &cfg.servo_ranges));
    let (tr, va) = split_trials(logs.len(), cfg.val_fraction, cfg.seed);
    let pick = |idx: &[usize]| idx.iter().map(|&i| &logs[i]).collect::<Vec<_>>();
    let (train, val) = (Sequences::build(&pick(&tr), &scaling, chain, cfg.trial_start), Sequences::build(&pick(&va), &scaling, chain, cfg.trial_start));
    let samples = |idx: &[usize]| idx.iter().map(|&i| logs[i].samples.len()).sum::<usize>();
    let start = match init {
        Some(m) => LstmNet::from_params(m.params(), net_cfg.dropout, &device.clone().inner()),
        None => LstmNet::init(net_cfg, device),
    };
    let estimate = cfg.trial_start.estimates_history().then_some((&scaling, chain));
    let anchored = cfg.trial_start == trial::Start::Anchored;
    let mut step = Box::new(TrialStep { flat: Flat::new(net_cfg, cfg, device, &start), train, val, chunk: cfg.chunk, estimate, anchored, epochs: 0 });
    let to_rmse_mm = rmse_mm(&scaling);
    let fit = schedule(step.as_mut(), tr.len(), cfg, &to_rmse_mm, &mut progress);
    let net = step.best();
    let report = fit.report(&to_rmse_mm, tr.len(), va.len(), samples(&tr), samples(&va));
    Ok((Surrogate::new(net.params(), scaling, chain.clone()), report))
}

/// What the schedule did.
struct Fit {
    best_val_loss: f64,
    best_epoch: usize,
    history: Vec<EpochReport>,
    stopped: String,
}

impl Fit {
    fn report(self, to_rmse_mm: &dyn Fn(f64) -> f64, train_trials: usize, val_trials: usize, train_windows: usize, val_windows: usize) -> TrainReport {
        TrainReport {
            epochs: self.history.len(),
            best_epoch: self.best_epoch,
            best_val_loss: self.best_val_loss,
            best_val_rmse_mm: to_rmse_mm(self.best_val_loss),
            train_trials,
            val_trials,
            train_windows,
            val_windows,
            stopped: self.stopped,
            history: self.history,
        }
    }
}

/// The paper's schedule over `items` training items (windows or trials): shuffled batches,
/// ReduceLROnPlateau and early stopping on the validation loss, the best weights kept.
fn schedule(step: &mut dyn Step, items: usize, cfg: &TrainConfig, to_rmse_mm: &dyn Fn(f64) -> f64, progress: &mut dyn FnMut(&EpochReport)) -> Fit {
    let mut rng = Rng::derive(cfg.seed, 0xba7c);
    let mut order: Vec<usize> = (0..items).collect();
    let mut lr = cfg.lr;
    let mut best: Option<(f64, usize)> = None;
    let (mut since_best, mut since_plateau_best, mut plateau_best) = (0usize, 0usize, f64::INFINITY);
    let mut history = Vec::new();
    let mut stopped = format!("reached the epoch limit ({})", cfg.max_epochs);

    for epoch in 1..=cfg.max_epochs {
        rng.shuffle(&mut order);
        let train_loss = step.epoch(&mut order.chunks(cfg.batch), lr);
        let val_loss = step.val_loss();
        let improved = best.is_none_or(|b| val_loss < b.0 * (1.0 - cfg.min_rel_improvement));
        let report = EpochReport { epoch, train_loss, val_loss, val_rmse_mm: to_rmse_mm(val_loss), lr, best: improved };
        progress(&report);
        history.push(report);
        if cfg.keep_last {
            step.keep();
        }
        if improved {
            if !cfg.keep_last {
                step.keep();
            }
            best = Some((val_loss, epoch));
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
    let (best_val_loss, best_epoch) = best.expect("at least one epoch");
    Fit { best_val_loss, best_epoch, history, stopped }
}
