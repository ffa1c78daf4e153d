//! The grey-box stage: the surrogate fine-tuned with the diagnosis's operators in place.

#[path = "../../core/tests/common/mod.rs"]
mod common;

use catheter_core::diagnose::data::Predictor;
use catheter_core::diagnose::fit::{chain_commands, chain_tip};

/// `catheter calibrate --fine-tune-epochs`: the network learns the rig through the chain (the
/// logs of a stiffer catheter than the surrogate's twin, with the chain's latency, play and
/// camera scale), and the chain stays as it was.
#[test]
fn the_grey_box_fine_tuning_learns_the_rig_through_the_chain_and_keeps_the_chain() {
    use catheter_core::log::TrialLog;
    use catheter_core::protocol::{generate, ProtocolSet};
    use catheter_core::rig::effects::Effects;
    use catheter_core::rig::geometry::{CatheterGeometry, RigGeometry};
    use catheter_core::rig::Twin;
    use catheter_train::grey_box::fine_tune_calibrated;
    let s = common::calibrated_surrogate();
    let stiffer = RigGeometry { catheter: CatheterGeometry { youngs_kpa: Some(280.0), ..Default::default() }, ..Default::default() };
    let fx = Effects::parse("hysteresis,latency:steps=2,backlash:servo=1:deg=4,camera_scale:pct=3").unwrap();
    let mut twin = Twin::new(stiffer.params().and_effects(&fx), 3);
    let logs: Vec<TrialLog> = generate(ProtocolSet::Test, 4, 3).iter().map(|spec| twin.run_trial(spec)).collect();
    // The RMSE through the chain on these logs (the ones it trains on: this shows it learns).
    let rmse = |m: &catheter_core::surrogate::Surrogate| {
        let ops = &m.calibration.operators;
        let (mut sse, mut n) = (0.0, 0usize);
        for l in &logs {
            let t_s: Vec<f64> = l.samples.iter().map(|x| x.t_s).collect();
            let deg: Vec<[f64; 3]> = l.samples.iter().map(|x| [x.servo1_deg, x.servo2_deg, x.servo3_deg]).collect();
            let p = &Predictor::new(m).predict(&[chain_commands(ops, &t_s, &deg)])[0];
            for ((p, &t), x) in p.iter().zip(&t_s).zip(&l.samples) {
                let q = chain_tip(ops, *p, t);
                sse += (q[0] - x.x_mm).powi(2) + (q[1] - x.y_mm).powi(2);
                n += 2;
            }
        }
        (sse / n as f64).sqrt()
    };
    let tuned = fine_tune_calibrated(&s, catheter_core::surrogate::trial::Context::Window, &logs, &[0, 1, 2, 3], 4, 1e-4, 1).unwrap();
    assert_eq!(tuned.calibration, s.calibration);
    let (before, after) = (rmse(&s), rmse(&tuned));
    assert!(after < 0.9 * before, "RMSE through the chain {before:.3} mm before, {after:.3} mm after");
}

/// A stateful grey-box model (the shipped stateful network with plays on its commands) is
/// fine-tuned as whole trials from their start, its plays in place and kept: what the diagnosis's
/// grey-box stage and `catheter calibrate --fine-tune-epochs` do with a trial-context model.
#[test]
fn a_stateful_grey_box_model_fine_tunes_over_whole_trials_through_its_plays() {
    use catheter_core::protocol::{generate, ProtocolSet};
    use catheter_core::rig::effects::Effects;
    use catheter_core::rig::{RigParams, Twin};
    use catheter_core::surrogate::trial::Context;
    use catheter_core::surrogate::{grey_box, weights};
    use catheter_train::grey_box::fine_tune_calibrated;
    let mut s = weights::from_bytes(include_bytes!("../../models/lstm_trial.safetensors"), None).unwrap().0;
    s.calibration = grey_box::play_chain([6.0, 4.0]);
    let fx = Effects::parse("hysteresis:mu=0.1,backlash:servo=1:deg=6,backlash:servo=3:deg=4").unwrap();
    let mut twin = Twin::new(RigParams::with_effects(&fx), 4);
    let logs: Vec<_> = generate(ProtocolSet::Test, 4, 4).iter().map(|spec| twin.run_trial(spec)).collect();
    let rmse = |m: &catheter_core::surrogate::Surrogate| {
        let p = m.predict_logs_in(Context::Trial, &logs);
        let r = logs.iter().flat_map(|l| l.samples.iter().map(|x| [x.x_mm, x.y_mm]));
        let (sse, n) = p.iter().zip(r).fold((0.0, 0usize), |(s, n), (p, r)| (s + (p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2), n + 2));
        (sse / n as f64).sqrt()
    };
    let tuned = fine_tune_calibrated(&s, Context::Trial, &logs, &[0, 1, 2, 3], 5, 1e-3, 1).unwrap();
    assert_eq!(tuned.calibration, s.calibration, "the plays stay in place");
    let (before, after) = (rmse(&s), rmse(&tuned));
    assert!(after < 0.95 * before, "RMSE {before:.3} mm before, {after:.3} mm after");
}
