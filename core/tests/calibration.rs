//! A calibrated surrogate (`catheter calibrate`): the model file keeps its calibration, the
//! environment applies the chain step by step exactly as the diagnosis applies it to a whole
//! trial, and the batched environments agree with a lone one.
mod common;

use catheter_core::diagnose::data::Predictor;
use catheter_core::diagnose::fit::{chain_commands, chain_tip};
use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, Plant, SurrogatePlant, VecCatheterEnv};
use catheter_core::log::{Sample, TrialLog};
use catheter_core::rig::{ServoCommand, PERIOD_S};
use catheter_core::surrogate::trial::Start;

fn commands() -> Vec<ServoCommand> {
    (0..60).map(|k| ServoCommand { servo1_deg: -45.0 + 30.0 * (0.15 * k as f64).sin(), servo3_deg: 20.0 + 0.5 * k as f64 }).collect()
}

#[test]
fn the_model_file_keeps_the_calibration() {
    let s = common::calibrated_surrogate();
    assert_eq!(s.calibration, common::calibration());
    // A file without one has none.
    let plain = catheter_core::surrogate::weights::from_bytes(include_bytes!("../../models/lstm.safetensors"), None).unwrap().0;
    assert!(plain.calibration.is_empty());
}

#[test]
fn the_plant_steps_through_the_chain_as_the_diagnosis_predicts_a_whole_trial() {
    let s = common::calibrated_surrogate();
    let cmds = commands();
    let mut plant = SurrogatePlant::new(&s);
    let mut stepped = vec![plant.reset(cmds[0])];
    stepped.extend(cmds[1..].iter().map(|c| plant.step(*c)));
    // The diagnosis's way: the whole sequence through the chain, the windows, the chain's tip.
    let t_s: Vec<f64> = (0..cmds.len()).map(|k| k as f64 * PERIOD_S).collect();
    let deg: Vec<[f64; 3]> = cmds.iter().map(|c| [c.servo1_deg, c.servo2_deg(), c.servo3_deg]).collect();
    let ops = &s.calibration.operators;
    let through = chain_commands(ops, &t_s, &deg);
    let whole: Vec<[f64; 2]> = Predictor::new(&s).predict(&[through])[0].iter().zip(&t_s).map(|(p, &t)| chain_tip(ops, *p, t)).collect();
    assert_eq!(stepped, whole, "bit for bit");
    // The calibration matters: without it the tips differ, most where the delay and the play act.
    let mut plain = s.clone();
    plain.calibration = Default::default();
    let mut p0 = SurrogatePlant::new(&plain);
    let mut other = vec![p0.reset(cmds[0])];
    other.extend(cmds[1..].iter().map(|c| p0.step(*c)));
    let gap = stepped.iter().zip(&other).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).fold(0.0, f64::max);
    assert!(gap > 1.0, "the chain moves the tip by up to {gap} mm");
}

#[test]
fn batched_calibrated_environments_step_as_lone_ones() {
    let s = common::calibrated_surrogate();
    let mut batch = VecCatheterEnv::new(3, &s, EnvConfig::default(), GoalMode::Random);
    let mut lone: Vec<_> = (0..3).map(|_| CatheterEnv::new(SurrogatePlant::new(&s), &s, EnvConfig::default(), GoalMode::Random)).collect();
    for (k, env) in lone.iter_mut().enumerate() {
        assert_eq!(batch.reset(k, 10 + k as u64).position_mm, env.reset(10 + k as u64).position_mm);
    }
    for step in 0..30 {
        let actions: Vec<[f64; 2]> = (0..3).map(|k| [((step * 7 + k) % 11) as f64 - 5.0, ((step * 3 + k) % 7) as f64 - 3.0]).collect();
        let b = batch.step(&actions);
        for k in 0..3 {
            let l = lone[k].step(actions[k]);
            assert_eq!(b[k].obs.position_mm, l.obs.position_mm, "env {k}, step {step}");
        }
    }
}

#[test]
fn a_randomized_plant_draws_its_operators_per_episode_from_the_seed() {
    use catheter_core::diagnose::randomize::Randomization;
    use catheter_core::env::RandomizedPlant;
    let s = common::calibrated_surrogate();
    let spec = Randomization::parse("latency:s=0..0.3,deadband:deg=0..2").unwrap();
    let mut a = CatheterEnv::new(RandomizedPlant::new(&s, spec.clone()), &s, EnvConfig::default(), GoalMode::Random);
    let mut b = CatheterEnv::new(RandomizedPlant::new(&s, spec), &s, EnvConfig::default(), GoalMode::Random);
    a.reset(3);
    let first = a.plant.drawn().unwrap().clone();
    // The draws come first, the surrogate's own calibration stays innermost.
    assert_eq!(first.operators.len(), 2 + s.calibration.operators.len());
    assert_eq!(first.operators[2..], s.calibration.operators[..]);
    a.reset(4);
    assert_ne!(a.plant.drawn().unwrap(), &first, "another episode, other parameters");
    // The same seed, the same episode, whatever ran before.
    a.reset(3);
    b.reset(3);
    assert_eq!(a.plant.drawn(), b.plant.drawn());
    for k in 0..20 {
        let act = [(k % 5) as f64 - 2.0, 1.0];
        assert_eq!(a.step(act).obs.position_mm, b.step(act).obs.position_mm);
    }
}

/// The shipped stateful model with plays on its commands: the grey-box surrogate's form.
fn grey_box_trial_model() -> catheter_core::surrogate::Surrogate {
    let mut s = catheter_core::surrogate::weights::from_bytes(include_bytes!("../../models/lstm_trial.safetensors"), None).unwrap().0;
    s.calibration = catheter_core::surrogate::grey_box::play_chain([6.0, 4.0]);
    s
}

#[test]
fn the_stateful_plant_steps_a_grey_box_model_as_a_whole_trial_predicts_it() {
    use catheter_core::env::SurrogateTrialPlant;
    use catheter_core::surrogate::trial::Context;
    let s = grey_box_trial_model();
    let cmds = commands();
    let mut plant = SurrogateTrialPlant::new(&s);
    let mut stepped = vec![plant.reset(cmds[0])];
    stepped.extend(cmds[1..].iter().map(|c| plant.step(*c)));
    assert_eq!(stepped, s.predict_in(Context::Trial, &cmds), "bit for bit");
    // The plays matter: without them the model turns back at once.
    let mut plain = s.clone();
    plain.calibration = Default::default();
    let other = plain.predict_in(Context::Trial, &cmds);
    let gap = stepped.iter().zip(&other).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).fold(0.0, f64::max);
    assert!(gap > 0.5, "the plays move the tip by up to {gap} mm");
}

/// A trial that starts with the servos coming to its first command from `from_deg` (Servo1,
/// Servo3; the plays' outputs left on that side), at session time `t0_s`, logged by the model
/// `s` itself from that history.
fn mid_session_log(s: &catheter_core::surrogate::Surrogate, from_deg: [f64; 2], t0_s: f64) -> TrialLog {
    use catheter_core::surrogate::trial::Context;
    let before: Vec<ServoCommand> = (0..30).map(|_| ServoCommand::new(from_deg[0], from_deg[1])).collect();
    let trial: Vec<ServoCommand> = (0..40).map(|k| ServoCommand::new(-45.0 + 10.0 * (0.1 * k as f64).sin(), 40.0)).collect();
    let whole: Vec<ServoCommand> = before.iter().chain(&trial).copied().collect();
    let truth = &s.predict_in(Context::Trial, &whole)[before.len()..];
    TrialLog {
        samples: trial
            .iter()
            .zip(truth)
            .enumerate()
            .map(|(k, (c, p))| Sample {
                t_s: t0_s + 0.1 * k as f64,
                servo1_deg: c.servo1_deg,
                servo2_deg: c.servo2_deg(),
                servo3_deg: c.servo3_deg,
                x_mm: p[0],
                y_mm: p[1],
            })
            .collect(),
    }
}

#[test]
fn an_estimated_start_fits_the_plays_state_to_the_first_second() {
    use catheter_core::surrogate::trial::Context;
    // A trial that starts with Servo1 coming down to its first command (the plays' output
    // left above it), logged by the grey-box model itself from that history.
    let s = grey_box_trial_model();
    let log = mid_session_log(&s, [-10.0, 60.0], 10.0);
    let truth: Vec<[f64; 2]> = log.samples.iter().map(|r| [r.x_mm, r.y_mm]).collect();
    let rms = |start: Start| {
        let p = s.predict_logs_from(Context::Trial, start, std::slice::from_ref(&log));
        (p.iter().zip(&truth).skip(10).map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sum::<f64>() / (p.len() - 10) as f64).sqrt()
    };
    let (warm, est) = (rms(Start::Warmup), rms(Start::Estimate));
    assert!(est < 0.5 * warm, "after the first second: estimated start {est:.3} mm, warm-up {warm:.3} mm");
}

/// The diagnosis of a model that estimates its start (`trial_start`: estimate) chooses each
/// trial's history once, on the surrogate's own prediction, and that prediction is exactly
/// the one `validate` makes: the same history, the same bits.
#[test]
fn the_diagnosis_starts_each_trial_from_the_history_validate_estimates() {
    use catheter_core::diagnose::data::{prepare, Trial};
    use catheter_core::diagnose::fit::Context as FitContext;
    use catheter_core::surrogate::trial::Context;
    let s = grey_box_trial_model();
    let logs = [mid_session_log(&s, [-10.0, 60.0], 10.0), mid_session_log(&s, [-80.0, 20.0], 20.0), mid_session_log(&s, [-45.0, 40.0], 30.0)];
    let mut trials: Vec<Trial> = logs.iter().enumerate().map(|(k, l)| Trial::of(&format!("trial_{k}.csv"), l)).collect();
    prepare(&mut trials);
    let predictor = Predictor::in_context(&s, Context::Trial).starting(Start::Estimate);
    let ctx = FitContext::predicted(predictor, trials, vec![0, 1], vec![2], s.calibration.operators.clone());
    let histories = ctx.histories.clone().expect("an estimated start keeps its histories");
    for (k, log) in logs.iter().enumerate() {
        assert_eq!(ctx.base[k], s.predict_logs_from(Context::Trial, Start::Estimate, std::slice::from_ref(log)), "trial {k}: as validate predicts it");
    }
    assert_ne!(histories[0], histories[1], "trials that came from either side start from other histories: {histories:?}");
    // The warm-up predictor keeps none.
    let warm = FitContext::predicted(Predictor::in_context(&s, Context::Trial), ctx.trials.clone(), vec![0, 1], vec![2], s.calibration.operators.clone());
    assert!(warm.histories.is_none());
}
