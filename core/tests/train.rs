//! A tiny training run learns, splits by trial, and is deterministic from its seed.
#![cfg(feature = "train")]

use catheter_core::log::TrialLog;
use catheter_core::protocol::{generate, ProtocolSet};
use catheter_core::rig::Twin;
use catheter_core::surrogate::metrics::Accuracy;
use catheter_core::surrogate::train::{split_trials, train, Engine, TrainConfig};
use catheter_core::surrogate::{cpu_device, NetConfig};

fn logs(n: usize, seed: u64) -> Vec<TrialLog> {
    let mut twin = Twin::nominal(seed);
    generate(ProtocolSet::Test, n, seed).iter().map(|s| twin.run_trial(s)).collect()
}

fn tiny() -> (NetConfig, TrainConfig) {
    (
        NetConfig { hidden: 16, seed: 4, ..NetConfig::default() },
        TrainConfig { batch: 64, lr: 5e-3, max_epochs: 12, early_stop_patience: 100, val_fraction: 0.25, seed: 4, ..TrainConfig::default() },
    )
}

#[test]
fn the_split_is_by_trial_and_covers_every_trial_once() {
    let (tr, va) = split_trials(20, 0.15, 1);
    assert_eq!(va.len(), 3);
    let mut all: Vec<usize> = tr.iter().chain(&va).copied().collect();
    all.sort();
    assert_eq!(all, (0..20).collect::<Vec<_>>());
    assert_ne!(split_trials(20, 0.15, 2).1, va, "another seed, another split");
}

/// burn draws dropout from one RNG per device, shared by every thread: tests that train with
/// burn hold this lock so that concurrent tests do not draw from each other's sequence.
static BURN_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A tiny run with `engine` learns: the training loss falls, the best epoch is kept, and on
/// trials it never saw the model beats predicting the mean position by a wide margin.
fn a_tiny_run_learns(engine: Engine) {
    let data = logs(12, 3);
    let held_out = logs(4, 11);
    let (net, cfg) = tiny();
    let cfg = TrainConfig { engine, ..cfg };
    let device = cpu_device().autodiff();
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (model, report) = train(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert_eq!(report.epochs, 12);
    assert_eq!(report.train_trials + report.val_trials, 12);
    assert!(report.history[0].train_loss > 2.0 * report.history.last().unwrap().train_loss, "{engine:?}: {:?}", report.history);
    let best = report.history.iter().map(|e| e.val_loss).fold(f64::INFINITY, f64::min);
    assert_eq!(report.best_val_loss, best, "the best epoch is kept");
    let pred = model.predict_logs(&held_out);
    let real: Vec<[f64; 2]> = held_out.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let n = real.len() as f64;
    let mean = [real.iter().map(|p| p[0]).sum::<f64>() / n, real.iter().map(|p| p[1]).sum::<f64>() / n];
    let acc = Accuracy::of(&pred, &real);
    let base = Accuracy::of(&vec![mean; real.len()], &real);
    assert!(acc.rmse_mm.overall < 0.5 * base.rmse_mm.overall, "{engine:?}: model {:.2} mm vs mean {:.2} mm", acc.rmse_mm.overall, base.rmse_mm.overall);
    // The kept weights are the best epoch's: its validation loss is what they score.
    let kept = catheter_core::surrogate::train::eval_loss(
        &model.net,
        &catheter_core::surrogate::windows::WindowSet::build(
            &split_trials(12, cfg.val_fraction, cfg.seed).1.iter().map(|&i| &data[i]).collect::<Vec<_>>(),
            &model.scaling,
        ),
        cfg.loss,
        &model.device,
    );
    assert!((kept - report.best_val_loss).abs() <= 1e-3 * report.best_val_loss, "{engine:?}: kept {kept} vs best {}", report.best_val_loss);
}

#[test]
fn a_tiny_training_run_learns_with_the_plain_rust_engine() {
    a_tiny_run_learns(Engine::Fast);
}

#[test]
fn a_tiny_training_run_learns_with_burn_autodiff() {
    a_tiny_run_learns(Engine::Burn);
}

#[test]
fn training_repeats_exactly_from_its_seed_on_both_engines() {
    let data = logs(12, 3);
    let held_out = logs(4, 11);
    let (net, cfg) = tiny();
    let device = cpu_device().autodiff();
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
    for engine in [Engine::Fast, Engine::Burn] {
        // Same data, same seed: the same weights, bit for bit (the fast engine's two threads
        // included).
        let cfg2 = TrainConfig { max_epochs: 2, engine, ..cfg.clone() };
        let (a, _) = train(&data, &net, &cfg2, &device, |_| {}).unwrap();
        let (b, _) = train(&data, &net, &cfg2, &device, |_| {}).unwrap();
        assert_eq!(a.predict_logs(&held_out), b.predict_logs(&held_out), "{engine:?}");
    }
}

/// The stateful model (`--context trial`): a tiny run over whole trials learns, its report
/// counts trials, it repeats bit for bit from its seed, and the plant the environment steps
/// predicts what the model predicts over the same trial.
#[test]
fn a_tiny_trial_context_run_learns_and_repeats() {
    use catheter_core::env::{Plant, SurrogateTrialPlant};
    use catheter_core::rig::ServoCommand;
    use catheter_core::surrogate::train::train_trials;
    use catheter_core::surrogate::trial::Context;
    let data = logs(12, 3);
    let held_out = logs(4, 11);
    let net = NetConfig { hidden: 16, seed: 4, ..NetConfig::default() };
    let cfg = TrainConfig { batch: 4, lr: 5e-3, max_epochs: 25, early_stop_patience: 100, val_fraction: 0.25, seed: 4, chunk: 60, ..TrainConfig::trial() };
    let device = cpu_device().autodiff();
    let (model, report) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert_eq!((report.epochs, report.train_trials + report.val_trials), (25, 12));
    assert!(report.history[0].train_loss > 3.0 * report.history.last().unwrap().train_loss, "{:?}", report.history);
    let pred = model.predict_logs_in(Context::Trial, &held_out);
    let real: Vec<[f64; 2]> = held_out.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let n = real.len() as f64;
    let mean = [real.iter().map(|p| p[0]).sum::<f64>() / n, real.iter().map(|p| p[1]).sum::<f64>() / n];
    let (acc, base) = (Accuracy::of(&pred, &real), Accuracy::of(&vec![mean; real.len()], &real));
    assert!(acc.rmse_mm.overall < 0.5 * base.rmse_mm.overall, "model {:.2} mm vs mean {:.2} mm", acc.rmse_mm.overall, base.rmse_mm.overall);
    let (again, _) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert_eq!(again.predict_logs_in(Context::Trial, &held_out), pred, "the same seed, the same model");
    // The environment's plant: reset at the first command, then one step per command.
    let cmds: Vec<ServoCommand> = held_out[0].samples.iter().map(|s| ServoCommand::new(s.servo1_deg, s.servo3_deg)).collect();
    let mut plant = SurrogateTrialPlant::new(&model);
    let mut stepped = vec![plant.reset(cmds[0])];
    stepped.extend(cmds[1..].iter().map(|c| plant.step(*c)));
    assert_eq!(stepped, model.predict_in(Context::Trial, &cmds));
}
