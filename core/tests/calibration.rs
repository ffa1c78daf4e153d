//! A calibrated surrogate (`catheter calibrate`): the model file keeps its calibration, the
//! environment applies the chain step by step exactly as the diagnosis applies it to a whole
//! trial, and the batched environments agree with a lone one.
mod common;

use catheter_core::diagnose::data::Predictor;
use catheter_core::diagnose::fit::{chain_commands, chain_tip};
use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, Plant, SurrogatePlant, VecCatheterEnv};
use catheter_core::rig::{ServoCommand, PERIOD_S};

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
