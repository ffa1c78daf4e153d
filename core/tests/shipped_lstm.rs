//! The shipped LSTM (`models/lstm.safetensors`, made by `cargo xtask train-all`) against a
//! fresh test set of another seed than its training data and than the manifest's test set.
//!
//! The paper's bar is RMSE <= 0.42 mm and coverage within 1 mm >= 92.3 %. The model shipped now
//! does not reach it on the twin (0.470 mm and 88.7 % on this set; the manifest has the seed-2
//! figures): these tests guard what it measured, so a worse retrain fails, and
//! `PAPER_BAR_MET` turns the paper's bar on once a model meets it.

use catheter_core::protocol::{collect, ProtocolSet};
use catheter_core::rig::effects::Effects;
use catheter_core::surrogate::metrics::Accuracy;
use catheter_core::surrogate::{weights, Surrogate};

fn shipped() -> Surrogate {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm.safetensors");
    let bytes = std::fs::read(path).expect("models/lstm.safetensors is committed");
    weights::from_bytes(&bytes, None).expect("the shipped model decodes").0
}

/// Whether the shipped model is held to the paper's bar (see the module docs).
const PAPER_BAR_MET: bool = false;
/// RMSE and coverage-within-1-mm bars: the paper's, or the shipped model's measured figures
/// with a small margin.
const BARS: (f64, f64) = if PAPER_BAR_MET { (0.42, 0.923) } else { (0.48, 0.88) };

#[test]
fn shipped_lstm_holds_its_accuracy_on_a_fresh_test_set() {
    let model = shipped();
    // The test protocol with seed 3: neither the training set (seed 1) nor the test set the
    // manifest reports (seed 2).
    let logs = collect(ProtocolSet::Test, 50, 3, &Effects::nominal());
    let pred = model.predict_logs(&logs);
    let real: Vec<[f64; 2]> = logs.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let acc = Accuracy::of(&pred, &real);
    println!("{acc:?}");
    assert!(acc.samples > 7000);
    assert!(acc.rmse_mm.overall <= BARS.0, "RMSE {:.3} mm > {} mm", acc.rmse_mm.overall, BARS.0);
    assert!(acc.coverage.le_1mm >= BARS.1, "coverage within 1 mm {:.3} < {}", acc.coverage.le_1mm, BARS.1);
    assert!(acc.coverage.le_3mm >= 0.99, "coverage within 3 mm {:.3}", acc.coverage.le_3mm);
}

#[test]
fn shipped_lstm_orders_the_three_hysteresis_paths_like_the_twin() {
    let rows = catheter_core::surrogate::hysteresis_test(&shipped(), &Effects::nominal(), 1);
    for r in &rows {
        assert!(r.error_mm < 0.5, "{r:?}");
    }
    let real: Vec<[f64; 2]> = rows.iter().map(|r| r.real_mm).collect();
    let pred: Vec<[f64; 2]> = rows.iter().map(|r| r.pred_mm).collect();
    // Forward sweep ends furthest in X, the sinusoid least, on the twin and in the model. (The
    // model's spread is about half the twin's: 0.7 vs 1.4 mm between the sweeps.)
    assert!(real[0][0] > real[1][0] && real[1][0] > real[2][0], "{real:?}");
    assert!(pred[0][0] > pred[1][0] && pred[1][0] > pred[2][0], "{pred:?}");
}

#[test]
fn windowed_and_stateful_modes_agree_on_a_long_trial_within_a_bound() {
    // The model is trained on 10-step windows; run statefully it carries (h, c) over the whole
    // 30 s demo trial. This measures how far the two modes drift apart.
    let model = shipped();
    let spec = catheter_core::protocol::demo_trial();
    let w = model.predict_windows(&spec.commands);
    let s = model.predict_stateful(&spec.commands);
    let d: Vec<f64> = w.iter().zip(&s).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    let max = d.iter().cloned().fold(0.0, f64::max);
    println!("windowed vs stateful over {} steps: rms {rms:.3} mm, max {max:.3} mm", d.len());
    assert!(rms.is_finite() && max.is_finite());
    assert!(rms < STATEFUL_RMS_BOUND_MM, "rms {rms:.3} mm");
}

/// The shipped model measured 0.37 mm rms (3.2 mm at worst) between the two modes over the
/// 30 s demo trial; a retrained model that drifts further fails here.
const STATEFUL_RMS_BOUND_MM: f64 = 0.5;

/// The shipped stateful surrogate (`models/lstm_trial.safetensors`, `cargo xtask train-all
/// lstm-trial`), run over each trial from its start.
fn shipped_trial() -> Surrogate {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm_trial.safetensors");
    let bytes = std::fs::read(path).expect("models/lstm_trial.safetensors is committed");
    let (m, meta) = weights::from_bytes(&bytes, None).expect("the shipped model decodes");
    assert_eq!(catheter_core::surrogate::trial::context_of(&meta), Ok(catheter_core::surrogate::trial::Context::Trial));
    m
}

/// Issue 15's bar on the default test set (seed 2, 50 trials): RMSE <= 0.42 mm, >= 92.3 %
/// within 1 mm, max |error| <= 3.84 mm, the hysteresis test under 0.16 mm (against the mean of
/// ten twin runs). The shipped model meets all four on seed 2 (0.301 mm, 97.3 %, 3.73 mm,
/// 0.144 mm). Guarded here: the maximum and the hysteresis test at the bar, the RMSE and the
/// coverage at the shipped figures with a small margin (tighter than the bar), so a worse
/// retrain fails.
const TRIAL_BARS: (f64, f64, f64, f64) = (0.32, 0.965, 3.84, 0.16);

/// The bar's RMSE and coverage hold on any seed: the four other test sets of the manifest
/// (`lstm_trial.validation`; 0.308-0.367 mm, 95.6-97.1 %). Their maximum (3.93-4.57 mm) does
/// not meet the bar's 3.84 mm (docs/status.md, issue 15).
const OTHER_TEST_SEEDS: [u64; 4] = [7, 4242, 99, 1234];

#[test]
fn shipped_trial_lstm_meets_the_bars_rmse_and_coverage_on_other_test_sets() {
    use catheter_core::surrogate::trial::Context;
    let model = shipped_trial();
    for seed in OTHER_TEST_SEEDS {
        let logs = collect(ProtocolSet::Test, 50, seed, &Effects::nominal());
        let real: Vec<[f64; 2]> = logs.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
        let acc = Accuracy::of(&model.predict_logs_in(Context::Trial, &logs), &real);
        assert!(
            acc.rmse_mm.overall <= 0.42 && acc.coverage.le_1mm >= 0.923,
            "seed {seed}: RMSE {:.3} mm, {:.3} within 1 mm",
            acc.rmse_mm.overall,
            acc.coverage.le_1mm
        );
    }
}

#[test]
fn shipped_trial_lstm_holds_its_accuracy_on_the_default_test_set() {
    use catheter_core::surrogate::trial::Context;
    let model = shipped_trial();
    let logs = collect(ProtocolSet::Test, 50, 2, &Effects::nominal());
    let pred = model.predict_logs_in(Context::Trial, &logs);
    let real: Vec<[f64; 2]> = logs.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    let acc = Accuracy::of(&pred, &real);
    println!("{acc:?}");
    let (rmse, within_1mm, max, hyst) = TRIAL_BARS;
    assert!(acc.rmse_mm.overall <= rmse, "RMSE {:.3} mm > {rmse} mm", acc.rmse_mm.overall);
    assert!(acc.coverage.le_1mm >= within_1mm, "within 1 mm {:.3} < {within_1mm}", acc.coverage.le_1mm);
    assert!(acc.max_abs_error_mm <= max, "max |error| {:.2} mm > {max} mm", acc.max_abs_error_mm);
    // Better than the window model on the same set, sample by sample in the RMSE.
    let window = Accuracy::of(&shipped().predict_logs(&logs), &real);
    assert!(acc.rmse_mm.overall < window.rmse_mm.overall, "trial {:.3} vs window {:.3}", acc.rmse_mm.overall, window.rmse_mm.overall);
    for r in catheter_core::surrogate::hysteresis_test_in(&model, Context::Trial, &Effects::nominal(), 1) {
        assert!(r.error_mm < hyst, "{r:?}");
    }
}

/// Issue 15's decision: the stateful model's maximum is read on the mean of ten runs of each
/// test set (`catheter collect --repeats 10`; one run's frame phase is in no command), with the
/// bar at 3.84 mm on each of the five sets. Measured by `cargo xtask train-all
/// lstm-trial-validate` (the manifest's `lstm_trial.validation_mean_of_10_runs`); the sets
/// listed here meet it, the others do not (docs/lstm.md).
const MEAN_MAX_MET_ON: [u64; 3] = [2, 7, 1234];

#[test]
fn shipped_trial_lstm_meets_the_max_bar_on_the_mean_of_ten_runs() {
    use catheter_core::protocol::{generate, mean_of_runs, repeat_twin};
    use catheter_core::rig::RigParams;
    use catheter_core::surrogate::trial::Context;
    let model = shipped_trial();
    let rig = RigParams::with_effects(&Effects::nominal());
    for seed in MEAN_MAX_MET_ON {
        let mut twins: Vec<_> = (0..10).map(|r| repeat_twin(ProtocolSet::Test, seed, &rig, r)).collect();
        let logs: Vec<_> =
            generate(ProtocolSet::Test, 50, seed).iter().map(|s| mean_of_runs(&twins.iter_mut().map(|t| t.run_trial(s)).collect::<Vec<_>>())).collect();
        let real: Vec<[f64; 2]> = logs.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
        let acc = Accuracy::of(&model.predict_logs_in(Context::Trial, &logs), &real);
        assert!(acc.max_abs_error_mm <= 3.84, "seed {seed}: max |error| {:.3} mm on the mean of ten runs", acc.max_abs_error_mm);
        assert!(acc.rmse_mm.overall <= 0.42 && acc.coverage.le_1mm >= 0.923, "seed {seed}: {acc:?}");
    }
}
