//! The second stage: the surrogate fine-tuned with the verdict's operator in place (grey box),
//! against the same fine-tuning without it (black box), both judged on the held-out trials.
//!
//! For a command operator the network learns the tracked tip from the operated commands; for
//! a position operator from the tracked tip with the operator undone to first order
//! (`y - (T(y) - y)`), and the operator is applied to its outputs. Native only (training).

use crate::lstm::{fine_tune, fine_tune_trials, Engine, TrainConfig};
use catheter_core::diagnose::data::{Predictor, Trial};
use catheter_core::diagnose::fit::{position_corrected, Operator};
use catheter_core::diagnose::{check_inputs, split, DiagnoseConfig, DiagnoseError, Diagnosis, GreyBox};
use catheter_core::log::{Sample, TrialLog};
use catheter_core::surrogate::trial::Context;
use catheter_core::surrogate::{NetConfig, Surrogate};

/// The chain of operators: commands through each command operator in turn, outputs through
/// each position operator.
struct Chain(Vec<Operator>);

impl Chain {
    fn commands(&self, t: &Trial) -> Vec<[f64; 3]> {
        let mut c = t.cmd_deg.clone();
        for op in &self.0 {
            if let Some(next) = op.commands(&t.t_s, &c) {
                c = next;
            }
        }
        c
    }
    fn forward(&self, p: [f64; 2], t_s: f64) -> [f64; 2] {
        self.0.iter().fold(p, |q, op| match op {
            Operator::Position { kind, theta, centre_mm } => position_corrected(*kind, theta, *centre_mm, q, t_s),
            _ => q,
        })
    }
    /// First-order inverse of [`Self::forward`].
    fn backward(&self, y: [f64; 2], t_s: f64) -> [f64; 2] {
        let f = self.forward(y, t_s);
        [2.0 * y[0] - f[0], 2.0 * y[1] - f[1]]
    }
}

fn as_log(t: &Trial, cmds: &[[f64; 3]], targets: &[[f64; 2]]) -> TrialLog {
    TrialLog {
        samples: (0..t.len())
            .map(|k| Sample { t_s: t.t_s[k], servo1_deg: cmds[k][0], servo2_deg: cmds[k][1], servo3_deg: cmds[k][2], x_mm: targets[k][0], y_mm: targets[k][1] })
            .collect(),
    }
}

/// The fine-tuning of `model`'s network on `logs` as `cfg.context` trains it: windows, or
/// whole trials from their start (no dropout); the network's shape is `model`'s.
fn tune(model: &Surrogate, logs: &[TrialLog], cfg: &TrainConfig) -> Result<Surrogate, DiagnoseError> {
    let device = crate::cpu_device().autodiff();
    let net =
        NetConfig { hidden: model.hidden(), dropout: if cfg.context == Context::Trial { 0.0 } else { NetConfig::default().dropout }, ..NetConfig::default() };
    let tuned = match cfg.context {
        Context::Window => fine_tune(logs, model, &net, cfg, &device, |_| {}),
        Context::Trial => fine_tune_trials(logs, model, &net, cfg, &device, |_| {}),
    };
    tuned.map(|(m, _)| m).map_err(|e| DiagnoseError(e.to_string()))
}

/// The fine-tuning settings of the grey-box stages: `epochs` at `lr`, patience 10, the fast
/// engine, on top of the context's own defaults.
fn tuning(context: Context, epochs: usize, lr: f64, seed: u64) -> TrainConfig {
    let base = if context == Context::Trial { TrainConfig::trial() } else { TrainConfig::default() };
    TrainConfig { max_epochs: epochs, lr, early_stop_patience: 10, engine: Engine::Fast, seed, ..base }
}

/// Fine-tune `model` on the fitting trials through `chain` and return its held-out RMSE.
fn tuned_rmse(model: &Surrogate, trials: &[Trial], fit: &[usize], held: &[usize], chain: &Chain, cfg: &TrainConfig) -> Result<f64, DiagnoseError> {
    let logs: Vec<TrialLog> = fit
        .iter()
        .map(|&i| {
            let t = &trials[i];
            let targets: Vec<[f64; 2]> = t.obs_mm.iter().zip(&t.t_s).map(|(y, &ts)| chain.backward(*y, ts)).collect();
            as_log(t, &chain.commands(t), &targets)
        })
        .collect();
    let tuned = tune(model, &logs, cfg)?;
    let p = Predictor::in_context(&tuned, cfg.context);
    let pred = p.predict(&held.iter().map(|&i| chain.commands(&trials[i])).collect::<Vec<_>>());
    let (mut s, mut n) = (0.0, 0usize);
    for (&i, pr) in held.iter().zip(&pred) {
        let t = &trials[i];
        for ((p, &ts), o) in pr.iter().zip(&t.t_s).zip(&t.obs_mm) {
            let q = chain.forward(*p, ts);
            s += (o[0] - q[0]).powi(2) + (o[1] - q[1]).powi(2);
            n += 2;
        }
    }
    Ok((s / n.max(1) as f64).sqrt())
}

/// The grey-box stage of diagnosis `d` of `logs` (the same logs, model and settings).
pub fn grey_box(model: &Surrogate, logs: &[(String, TrialLog)], d: &Diagnosis, cfg: &DiagnoseConfig, epochs: usize) -> Result<GreyBox, DiagnoseError> {
    let trials = check_inputs(model, logs)?;
    if let Some(t) = trials.iter().find(|t| t.observed() < t.len()) {
        return Err(DiagnoseError(format!(
            "{}: {} samples without a position (dropped frames, or after a gap): the grey-box stage trains on every sample's position; run it on logs without",
            t.name,
            t.len() - t.observed()
        )));
    }
    let (fit, held) = split(trials.len(), cfg);
    let mut ops = Vec::new();
    let mut names = Vec::new();
    if let Some(w) = d.effects.iter().find(|e| e.name == d.verdict) {
        ops.push(w.operator.clone());
        names.push(w.name.clone());
    }
    if let Some(c) = &d.reference_correction {
        ops.push(c.operator.clone());
        names.push(format!("{} (reference)", c.name));
    }
    // The model's own operators (a calibration, the grey-box surrogate's plays) stay innermost.
    let own = model.calibration.operators.clone();
    ops.extend(own.iter().cloned());
    let train = tuning(cfg.context, epochs, 1e-4, cfg.seed);
    let rmse_mm = tuned_rmse(model, &trials, &fit, &held, &Chain(ops.clone()), &train)?;
    let black_box_rmse_mm = tuned_rmse(model, &trials, &fit, &held, &Chain(own), &train)?;
    let operators_only_rmse_mm = d.effects.iter().find(|e| e.name == d.verdict).map(|e| e.rmse_after_mm).unwrap_or(d.baseline_rmse_mm);
    Ok(GreyBox { operators: names, epochs, rmse_mm, black_box_rmse_mm, operators_only_rmse_mm })
}

/// The network of a calibrated `model` fine-tuned on the trials `fit` of `logs` with its
/// calibration in place (`catheter calibrate --fine-tune-epochs`): it learns the tracked tip,
/// the chain's position operators undone to first order (`y - (T(y) - y)`), from the commands
/// through the chain's command operators. What the operators cannot say (a rig that holds
/// less friction than the surrogate's, another stiffness) goes into the weights; the chain
/// stays as it was.
pub fn fine_tune_calibrated(
    model: &Surrogate,
    context: Context,
    logs: &[TrialLog],
    fit: &[usize],
    epochs: usize,
    lr: f64,
    seed: u64,
) -> Result<Surrogate, DiagnoseError> {
    let c = &model.calibration;
    if let Some((i, k)) = fit.iter().find_map(|&i| logs[i].samples.iter().position(|s| s.x_mm.is_nan() || s.y_mm.is_nan()).map(|k| (i, k))) {
        return Err(DiagnoseError(format!(
            "fitting trial {} has no position at sample {}: fine-tuning trains on every sample's position; run it on logs without dropped frames",
            i + 1,
            k + 1
        )));
    }
    let through: Vec<TrialLog> = fit
        .iter()
        .map(|&i| {
            let t = Trial::of("", &logs[i]);
            let targets: Vec<[f64; 2]> = t
                .obs_mm
                .iter()
                .zip(&t.t_s)
                .map(|(y, &ts)| {
                    let f = c.tip(*y, ts);
                    [2.0 * y[0] - f[0], 2.0 * y[1] - f[1]]
                })
                .collect();
            as_log(&t, &c.commands(&t.t_s, &t.cmd_deg), &targets)
        })
        .collect();
    let mut tuned = tune(model, &through, &tuning(context, epochs, lr, seed))?;
    tuned.calibration = model.calibration.clone();
    Ok(tuned)
}
