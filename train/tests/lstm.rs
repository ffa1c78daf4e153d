//! A tiny training run learns, splits by trial, and is deterministic from its seed.
use catheter_core::log::TrialLog;
use catheter_core::protocol::{generate, ProtocolSet};
use catheter_core::rig::Twin;
use catheter_core::surrogate::metrics::Accuracy;
use catheter_core::surrogate::NetConfig;
use catheter_train::cpu_device;
use catheter_train::lstm::{split_trials, train, Engine, TrainConfig};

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
/// burn, or seed that RNG (every training run does), hold this lock so that concurrent tests do
/// not draw from each other's sequence.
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
    let kept = catheter_train::lstm::eval_loss(
        &catheter_train::LstmNet::from_params(model.params(), 0.0, &cpu_device()),
        &catheter_core::surrogate::windows::WindowSet::build(
            &split_trials(12, cfg.val_fraction, cfg.seed).1.iter().map(|&i| &data[i]).collect::<Vec<_>>(),
            &model.scaling,
        ),
        cfg.loss,
        &cpu_device(),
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
    use catheter_core::surrogate::trial::Context;
    use catheter_train::lstm::train_trials;
    let data = logs(12, 3);
    let held_out = logs(4, 11);
    let net = NetConfig { hidden: 16, seed: 4, ..NetConfig::default() };
    let cfg = TrainConfig { batch: 4, lr: 5e-3, max_epochs: 25, early_stop_patience: 100, val_fraction: 0.25, seed: 4, chunk: 60, ..TrainConfig::trial() };
    let device = cpu_device().autodiff();
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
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

/// Training from estimated starts (`--trial-start estimate`): every few epochs each trial's
/// history is chosen again with the network as it stands; the run still learns, repeats bit for
/// bit from its seed, and the model it returns predicts held-out trials from estimated starts
/// at least as well as from the warm-up it was not trained with.
#[test]
fn a_tiny_run_from_estimated_starts_learns_and_repeats() {
    use catheter_core::surrogate::trial::{Context, Start};
    use catheter_train::lstm::{train_trials, REESTIMATE_EPOCHS};
    let data = logs(12, 3);
    let held_out = logs(4, 11);
    let net = NetConfig { hidden: 16, seed: 4, ..NetConfig::default() };
    let cfg = TrainConfig {
        batch: 4,
        lr: 5e-3,
        max_epochs: 3 * REESTIMATE_EPOCHS,
        early_stop_patience: 100,
        val_fraction: 0.25,
        seed: 4,
        chunk: 60,
        trial_start: Start::Estimate,
        ..TrainConfig::trial()
    };
    let device = cpu_device().autodiff();
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (model, report) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert!(report.history[0].train_loss > 3.0 * report.history.last().unwrap().train_loss, "{:?}", report.history);
    let real: Vec<[f64; 2]> = held_out.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let pred = model.predict_logs_from(Context::Trial, Start::Estimate, &held_out);
    let warm = model.predict_logs_from(Context::Trial, Start::Warmup, &held_out);
    let (est, warm) = (Accuracy::of(&pred, &real).rmse_mm.overall, Accuracy::of(&warm, &real).rmse_mm.overall);
    assert!(est <= warm, "estimated start {est:.3} mm, warm-up {warm:.3} mm");
    let (again, _) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert_eq!(again.predict_logs_from(Context::Trial, Start::Estimate, &held_out), pred, "the same seed, the same model");
    // The histories were used: the same run from the warm-up trains other weights.
    let (from_warmup, _) = train_trials(&data, &net, &TrainConfig { trial_start: Start::Warmup, ..cfg }, &device, |_| {}).unwrap();
    assert_ne!(from_warmup.predict_logs_from(Context::Trial, Start::Estimate, &held_out), pred);
}

/// Trials whose whole map is shifted by up to 12 mm (a catheter mounted again for each): the
/// anchored start
/// takes each trial's shift from its first logged second, in training and in prediction, so it
/// predicts held-out shifted trials better than the estimated start trained the same way, and
/// repeats from its seed.
#[test]
fn a_tiny_run_from_anchored_starts_learns_under_each_trials_shift() {
    use catheter_core::surrogate::trial::{estimate_samples, Context, Start};
    use catheter_train::lstm::{train_trials, REESTIMATE_EPOCHS};
    let shifted = |logs: Vec<TrialLog>| -> Vec<TrialLog> {
        logs.into_iter()
            .enumerate()
            .map(|(i, mut l)| {
                let d = [12.0 * ((i as f64) * 1.3).sin(), 9.0 * ((i as f64) * 0.7).cos()];
                l.samples.iter_mut().for_each(|s| (s.x_mm, s.y_mm) = (s.x_mm + d[0], s.y_mm + d[1]));
                l
            })
            .collect()
    };
    let (data, held_out) = (shifted(logs(12, 3)), shifted(logs(4, 11)));
    let net = NetConfig { hidden: 16, seed: 4, ..NetConfig::default() };
    let cfg = TrainConfig {
        batch: 4,
        lr: 5e-3,
        max_epochs: 10 * REESTIMATE_EPOCHS,
        early_stop_patience: 100,
        val_fraction: 0.25,
        seed: 4,
        chunk: 60,
        trial_start: Start::Anchored,
        keep_last: true,
        ..TrainConfig::trial()
    };
    let device = cpu_device().autodiff();
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
    // Scored after each trial's first second, which the starts fit themselves to.
    let after: Vec<bool> = held_out
        .iter()
        .flat_map(|l| {
            let first = estimate_samples(&l.samples.iter().map(|s| s.t_s).collect::<Vec<_>>());
            (0..l.samples.len()).map(move |k| k >= first)
        })
        .collect();
    let real: Vec<[f64; 2]> = held_out.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let score = |pred: &[[f64; 2]]| {
        let (p, r): (Vec<[f64; 2]>, Vec<[f64; 2]>) = pred.iter().zip(&real).zip(&after).filter(|(_, a)| **a).map(|((p, r), _)| (*p, *r)).unzip();
        Accuracy::of(&p, &r).rmse_mm.overall
    };
    let (anchored, _) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    let pred = anchored.predict_logs_from(Context::Trial, Start::Anchored, &held_out);
    let (estimated, _) = train_trials(&data, &net, &TrainConfig { trial_start: Start::Estimate, ..cfg.clone() }, &device, |_| {}).unwrap();
    let (a, e) = (score(&pred), score(&estimated.predict_logs_from(Context::Trial, Start::Estimate, &held_out)));
    assert!(a < 0.8 * e, "anchored {a:.3} mm, estimated {e:.3} mm");
    let (again, _) = train_trials(&data, &net, &cfg, &device, |_| {}).unwrap();
    assert_eq!(again.predict_logs_from(Context::Trial, Start::Anchored, &held_out), pred, "the same seed, the same model");
}

/// Another lab's rig, as the issue describes its data: ten trials of 20 s or less, one
/// actuator moving slowly (Servo1), the others held, and servo angles on other ranges. The
/// logs come from the twin with Servo1 re-zeroed (+175 deg) and Servo2 held at 90 deg, so the
/// paper's rig's ranges refuse them; declared ranges read them, the stateful model trains on
/// them, keeps the ranges, and predicts held-out trials of the same kind better than a lookup
/// table that knows the direction of motion (the bar the issue sets the window model against).
#[test]
fn a_stateful_model_trains_on_few_short_one_actuator_trials_of_another_rig() {
    use catheter_core::log::ServoRanges;
    use catheter_core::protocol::TrialSpec;
    use catheter_core::rig::ServoCommand;
    use catheter_core::surrogate::trial::Context;
    use catheter_train::lstm::train_trials;
    let other = ServoRanges::parse("0:260,0:180,0:120").unwrap();
    let trials = |n: usize, seed: u64| -> Vec<TrialLog> {
        let mut twin = Twin::nominal(seed);
        (0..n)
            .map(|i| {
                let (f_hz, amp_deg, phase) = (0.05 + 0.015 * i as f64, 60.0 + 4.0 * i as f64, 0.7 * (seed + i as u64) as f64);
                let steps = 120 + 8 * i;
                let commands =
                    (0..steps).map(|k| ServoCommand::new(-45.0 + amp_deg * (2.0 * std::f64::consts::PI * f_hz * k as f64 * 0.1 + phase).sin(), 40.0)).collect();
                let log = twin.run_trial(&TrialSpec { name: format!("slow-{i}"), commands });
                let original = log.to_csv();
                let csv = original.lines().enumerate().map(|(k, l)| {
                    if k == 0 {
                        return l.to_string();
                    }
                    let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
                    format!("{},{},90,{},{},{}", f[0], f[1] + 175.0, f[3], f[4], f[5])
                });
                let text = csv.collect::<Vec<_>>().join("\n") + "\n";
                let err = TrialLog::parse("other.csv", &text).unwrap_err().to_string();
                assert!(err.contains("column 2 (Servo1)") && err.contains("outside the servo's range"), "{err}");
                TrialLog::parse_in("other.csv", &text, &other).unwrap()
            })
            .collect()
    };
    let (data, held_out) = (trials(10, 1), trials(3, 9));
    let samples: usize = data.iter().map(|l| l.samples.len()).sum();
    assert!((1500..=1800).contains(&samples), "{samples} samples");
    let net = NetConfig { hidden: 16, seed: 4, dropout: 0.0, ..NetConfig::default() };
    let cfg = TrainConfig { max_epochs: 200, seed: 4, servo_ranges: other, ..TrainConfig::trial() };
    // train_trials seeds the device's RNG, which a concurrent burn run draws from.
    let _burn = BURN_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let (model, report) = train_trials(&data, &net, &cfg, &cpu_device().autodiff(), |_| {}).unwrap();
    assert_eq!(model.scaling.servo_ranges(), other);
    assert!(report.history.iter().all(|e| e.train_loss.is_finite() && e.val_loss.is_finite()));
    let pred = model.predict_logs_in(Context::Trial, &held_out);
    let real: Vec<[f64; 2]> = held_out.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let n = real.len() as f64;
    let mean = [real.iter().map(|p| p[0]).sum::<f64>() / n, real.iter().map(|p| p[1]).sum::<f64>() / n];
    let (acc, base) = (Accuracy::of(&pred, &real), Accuracy::of(&vec![mean; real.len()], &real));
    // The lookup table that knows the direction of motion: the mean position of the training
    // samples in each 5 deg bin of Servo1 and each direction it last moved in.
    let key = |log: &TrialLog| -> Vec<(i64, bool)> {
        let mut up = true;
        log.samples
            .iter()
            .enumerate()
            .map(|(k, s)| {
                if k > 0 && s.servo1_deg != log.samples[k - 1].servo1_deg {
                    up = s.servo1_deg > log.samples[k - 1].servo1_deg;
                }
                ((s.servo1_deg / 5.0).floor() as i64, up)
            })
            .collect()
    };
    let mut table: std::collections::BTreeMap<(i64, bool), ([f64; 2], f64)> = Default::default();
    for log in &data {
        for (k, s) in key(log).into_iter().zip(&log.samples) {
            let e = table.entry(k).or_insert(([0.0; 2], 0.0));
            e.0[0] += s.x_mm;
            e.0[1] += s.y_mm;
            e.1 += 1.0;
        }
    }
    let lookup: Vec<[f64; 2]> = held_out.iter().flat_map(key).map(|k| table.get(&k).map_or(mean, |(sum, n)| [sum[0] / n, sum[1] / n])).collect();
    let table_acc = Accuracy::of(&lookup, &real);
    eprintln!("other rig: model {:.3} mm, lookup {:.3} mm, mean {:.3} mm", acc.rmse_mm.overall, table_acc.rmse_mm.overall, base.rmse_mm.overall);
    assert!(acc.rmse_mm.overall < 0.8 * table_acc.rmse_mm.overall, "model {:.2} mm vs lookup table {:.2} mm", acc.rmse_mm.overall, table_acc.rmse_mm.overall);
}
