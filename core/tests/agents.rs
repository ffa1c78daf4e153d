//! The agents' building blocks: the MLP's backward pass against finite differences, Adam,
//! the replay buffer, the policy file, and the environment's contract.

use catheter_core::agents::mlp::{Adam, Cache, Mlp, OutAct};
use catheter_core::agents::policy::{self, Policy};
use catheter_core::agents::replay::{Batch, Replay};
use catheter_core::agents::{
    catheter_actions, catheter_actions_with, check_levels,
    dqn::DqnAgent,
    td3::{Td3Agent, GOAL_ANCHOR},
    PAPER_LEVELS_DEG,
};
use catheter_core::env::ObsRange;
use catheter_core::rng::Rng;

/// Loss `L = Σ c ⊙ f(x)` for fixed random `c`, in f64 from the f32 network.
fn loss(net: &Mlp, x: &[f32], n: usize, c: &[f32]) -> f64 {
    let mut cache = Cache::default();
    net.forward_batch(x, n, &mut cache);
    cache.output().iter().zip(c).map(|(y, c)| (*y as f64) * (*c as f64)).sum()
}

fn check_gradients(out: OutAct) {
    let mut rng = Rng::new(7);
    let net = Mlp::new(&[3, 5, 4, 2], out, &mut rng);
    let n = 4;
    let x: Vec<f32> = (0..n * 3).map(|_| rng.range(-1.0, 1.0) as f32).collect();
    let c: Vec<f32> = (0..n * 2).map(|_| rng.range(-1.0, 1.0) as f32).collect();
    let mut cache = Cache::default();
    net.forward_batch(&x, n, &mut cache);
    let mut grad = vec![0.0f32; net.params.len()];
    let dx = net.backward(&mut cache, &c, Some(&mut grad), true).unwrap().to_vec();
    let h = 1e-2f32;
    let mut worst = 0.0f64;
    for (k, g) in grad.iter().enumerate() {
        let (mut p, mut m) = (net.clone(), net.clone());
        p.params[k] += h;
        m.params[k] -= h;
        let fd = (loss(&p, &x, n, &c) - loss(&m, &x, n, &c)) / (2.0 * h as f64);
        worst = worst.max((fd - *g as f64).abs());
    }
    for k in 0..x.len() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let fd = (loss(&net, &xp, n, &c) - loss(&net, &xm, n, &c)) / (2.0 * h as f64);
        worst = worst.max((fd - dx[k] as f64).abs());
    }
    assert!(worst < 2e-3, "{out:?}: largest |analytic - finite difference| = {worst}");
}

#[test]
fn mlp_gradients_match_finite_differences() {
    check_gradients(OutAct::Identity);
    check_gradients(OutAct::Tanh);
}

#[test]
fn batched_and_single_forward_agree() {
    let mut rng = Rng::new(3);
    let net = Mlp::new(&[4, 32, 32, 3], OutAct::Tanh, &mut rng);
    let x: Vec<f32> = (0..8 * 4).map(|_| rng.uniform() as f32).collect();
    let mut cache = Cache::default();
    net.forward_batch(&x, 8, &mut cache);
    for i in 0..8 {
        let y = net.forward(&x[i * 4..(i + 1) * 4]);
        for (a, b) in y.iter().zip(&cache.output()[i * 3..(i + 1) * 3]) {
            assert!((a - b).abs() < 1e-5, "row {i}: {a} vs {b}");
        }
    }
}

#[test]
fn adam_minimises_a_quadratic() {
    // f(p) = Σ (p - t)², gradient 2 (p - t).
    let t = [1.5f32, -2.0, 0.25];
    let mut p = vec![0.0f32; 3];
    let mut opt = Adam::new(3, 0.05);
    for _ in 0..2000 {
        let g: Vec<f32> = p.iter().zip(&t).map(|(p, t)| 2.0 * (p - t)).collect();
        opt.step(&mut p, &g);
    }
    for (p, t) in p.iter().zip(&t) {
        assert!((p - t).abs() < 1e-2, "{p} vs {t}");
    }
}

#[test]
fn replay_keeps_the_newest_transitions() {
    let mut r = Replay::new(3, 1, 1);
    for k in 0..5 {
        r.push(&[k as f32], &[0.0], k as f32, &[k as f32 + 1.0], k == 4);
    }
    assert_eq!(r.len(), 3);
    let mut b = Batch::default();
    r.sample(200, &mut Rng::new(1), &mut b);
    assert!(b.rew.iter().all(|&v| v >= 2.0), "only transitions 2, 3, 4 remain");
    for i in 0..200 {
        assert_eq!(b.next[i], b.obs[i] + 1.0, "a transition's parts stay together");
        assert_eq!(b.done[i], if b.rew[i] == 4.0 { 1.0 } else { 0.0 });
    }
}

#[test]
fn policy_files_round_trip_and_name_their_faults() {
    let mut rng = Rng::new(5);
    let range = ObsRange { min_mm: [-20.0, -30.0], max_mm: [50.0, 33.0] };
    let dqn = Policy::Dqn(DqnAgent { q: Mlp::new(&[4, 8, 121], OutAct::Identity, &mut rng), actions: catheter_actions() });
    let td3 = Policy::Td3(Td3Agent::new(Mlp::new(&[4, 8, 2], OutAct::Tanh, &mut rng), vec![5.0, 5.0], None));
    let anchored = Policy::Td3(Td3Agent::new(Mlp::new(&[4, 8, 2], OutAct::Identity, &mut rng), vec![5.0, 5.0], Some(GOAL_ANCHOR.to_vec())));
    // An actor that reads its last two actions keeps that in its file.
    let remembering = Policy::Td3(Td3Agent::new(Mlp::new(&[8, 8, 2], OutAct::Tanh, &mut rng), vec![5.0, 5.0], None).with_last_actions(2));
    for p in [dqn, td3, anchored.clone(), remembering] {
        let bytes = policy::to_bytes(&p, &range, &[("provenance", "test".into())]);
        let back = policy::from_bytes(&bytes).unwrap();
        assert_eq!(back.policy, p);
        assert_eq!(back.obs_range, range);
        assert_eq!(back.meta["provenance"], "test");
    }
    // An anchor that is not a map of the inputs, or on a tanh network, is refused by name.
    let Policy::Td3(mut bad) = anchored else { unreachable!() };
    bad.anchor = Some(vec![2, 3, 2, 4]);
    use catheter_core::model_file::ModelFileError;
    let key_of = |e: &ModelFileError| match e {
        ModelFileError::BadMeta { key, .. } | ModelFileError::MissingMeta { key, .. } => key.clone(),
        other => panic!("not a metadata error: {other}"),
    };
    let err = policy::from_bytes(&policy::to_bytes(&Policy::Td3(bad.clone()), &range, &[])).unwrap_err();
    assert!(key_of(&err) == "anchor" && err.to_string().contains("'anchor'") && err.to_string().contains("4 inputs"), "{err}");
    bad.anchor = Some(GOAL_ANCHOR.to_vec());
    bad.actor.out = OutAct::Tanh;
    let err = policy::from_bytes(&policy::to_bytes(&Policy::Td3(bad), &range, &[])).unwrap_err();
    assert!(key_of(&err) == "anchor" && err.to_string().contains("identity"), "{err}");
    let err = policy::from_bytes(b"not a file").unwrap_err();
    assert!(matches!(err, ModelFileError::NotSafetensors(_)), "{err}");
    let lstm = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm.safetensors")).unwrap();
    let err = policy::from_bytes(&lstm).unwrap_err();
    assert_eq!(key_of(&err), "format", "{err}");
}

#[test]
fn the_action_table_is_the_papers() {
    let a = catheter_actions();
    assert_eq!(a.len(), 121);
    assert_eq!(a[0], vec![-5.0, -5.0]);
    assert_eq!(a[60], vec![0.0, 0.0]);
    assert_eq!(a[11 * 3 + 7], vec![-2.0, 2.0]);
    // Other step sizes keep the layout: 0 in the middle, dθ1 outer, dθ3 inner.
    let f = catheter_actions_with(&[0.05, 1.0]);
    assert_eq!(f.len(), 25);
    assert_eq!(f[12], vec![0.0, 0.0]);
    assert_eq!(f[5 + 3], vec![-0.05, 0.05]);
    assert!(check_levels(&PAPER_LEVELS_DEG).is_ok() && check_levels(&[0.05, 0.2, 1.0, 2.5, 5.0]).is_ok());
    for bad in [&[][..], &[0.0, 1.0], &[2.0, 1.0], &[1.0, 6.0], &[f32::NAN]] {
        assert!(check_levels(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn an_actor_widened_for_its_last_actions_acts_as_before_and_then_remembers_them() {
    use catheter_core::agents::Controller;
    use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, SurrogatePlant};
    let shipped = policy::from_bytes(include_bytes!("../../models/td3.safetensors")).unwrap();
    let Policy::Td3(plain) = shipped.policy else { panic!("td3") };
    let mut wide = plain.clone().widened(8).unwrap().with_last_actions(2);
    assert_eq!(wide.actor.sizes[0], 8);
    assert_eq!(wide.anchor.as_deref(), plain.anchor.as_ref().map(|m| [m.as_slice(), &[4, 5, 6, 7]].concat()).as_deref());
    let s = catheter_core::surrogate::weights::from_bytes(include_bytes!("../../models/lstm.safetensors"), None).unwrap().0;
    let mut env = CatheterEnv::new(SurrogatePlant::new(&s), &s, EnvConfig::default(), GoalMode::Random);
    let mut plain = plain;
    let mut o = env.reset(4);
    for step in 0..20 {
        let (a, b) = (Controller::act(&mut plain, &o), Controller::act(&mut wide, &o));
        assert_eq!(a, b, "zero weights on the new inputs: the same action (step {step})");
        // The controller's memory holds what it sent, newest first, over the 5 deg bound.
        assert!((0..2).all(|k| (wide.recent[k] as f64 - a[k] / 5.0).abs() < 1e-6), "{:?} for {a:?}", wide.recent);
        o = env.step(a).obs;
    }
    // A new episode starts with no memory.
    let before = wide.recent.clone();
    let o = env.reset(5);
    Controller::act(&mut wide, &o);
    assert_ne!(wide.recent[2..], before[..2], "forgot the last episode");
    assert_eq!(wide.recent[2..], [0.0, 0.0]);
    assert!(plain.clone().widened(3).is_err());
}

#[test]
fn the_environment_with_last_actions_shows_what_was_sent() {
    use catheter_core::agents::{CatheterRl, NoiseSchedule, RlEnv};
    use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, SurrogatePlant};
    let s = catheter_core::surrogate::weights::from_bytes(include_bytes!("../../models/lstm.safetensors"), None).unwrap().0;
    let mut rl = CatheterRl::new(CatheterEnv::new(SurrogatePlant::new(&s), &s, EnvConfig::default(), GoalMode::Random), NoiseSchedule::constant(0.0))
        .with_last_actions(2);
    assert_eq!(rl.obs_dim(), 8);
    let o = rl.reset(1);
    assert_eq!(o[4..], [0.0; 4]);
    let (o, ..) = rl.step(&[2.5, -5.0]);
    assert_eq!(o[4..], [0.5, -1.0, 0.0, 0.0]);
    let (o, ..) = rl.step(&[1.0, 0.0]);
    assert_eq!(o[4..], [0.2, 0.0, 0.5, -1.0]);
    assert_eq!(rl.reset(2)[4..], [0.0; 4]);
}
