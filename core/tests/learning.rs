//! The training loops learn, and are fixed by their seed: short DQN and TD3 runs on gymnasium's
//! CartPole and Pendulum (the full-length runs are `catheter bench rl-sanity`).

use catheter_core::agents::dqn::{self, DqnConfig};
use catheter_core::agents::gym::{mean_return, CartPole, Pendulum};
use catheter_core::agents::td3::{self, Td3Config};
use catheter_core::agents::RlEnv;

fn cartpole_actions() -> Vec<Vec<f32>> {
    vec![vec![0.0], vec![1.0]]
}

#[test]
fn random_play_scores_low() {
    // The bars below are far above what acting at random scores.
    let mut rng = catheter_core::rng::Rng::new(1);
    let cart = mean_return(&mut CartPole::default(), 20, 1, |_| vec![rng.below(2) as f32]);
    let pend = mean_return(&mut Pendulum::default(), 10, 1, |_| vec![rng.range(-2.0, 2.0) as f32]);
    assert!(cart < 40.0, "random CartPole {cart}");
    assert!(pend < -900.0, "random Pendulum {pend}");
}

#[test]
fn dqn_learns_cartpole() {
    let cfg = DqnConfig { hidden: vec![64, 64], ..DqnConfig::cartpole_zoo() };
    let agent = dqn::train(&mut CartPole::default(), cartpole_actions(), &cfg, 20_000, |_| {}, None);
    let ret = mean_return(&mut CartPole::default(), 10, 10_000, |o| agent.act(o).to_vec());
    assert!(ret > 50.0, "mean return {ret} (random play: about 22)");
}

#[test]
fn td3_learns_pendulum_and_fine_tuning_keeps_what_it_learned() {
    let cfg = Td3Config::pendulum();
    let agent = td3::train(&mut Pendulum::default(), &cfg, 8_000, |_| {}, None);
    let ret = mean_return(&mut Pendulum::default(), 10, 10_000, |o| agent.act(o));
    assert!(ret > -700.0, "mean return {ret}");
    // 4000 more steps from it with fresh critics: the actor that waits 2000 of their steps
    // keeps the skill; the one that moves at once follows critics that know nothing yet.
    let tune = |actor_warmup| {
        let c = Td3Config { learning_starts: 500, actor_warmup, actor_lr: 1e-4, seed: 2, ..cfg.clone() };
        let tuned = td3::train_from(&mut Pendulum::default(), &c, 4000, Some(&agent), |_| {}, None);
        mean_return(&mut Pendulum::default(), 10, 10_000, |o| tuned.act(o))
    };
    let (waited, at_once) = (tune(2000), tune(0));
    assert!(waited > -400.0 && waited > at_once + 100.0, "fine-tuned {waited} with the wait, {at_once} without (from {ret})");
}

#[test]
fn training_is_fixed_by_the_seed() {
    let short = |seed| {
        let cfg = Td3Config { learning_starts: 300, seed, ..Td3Config::pendulum() };
        td3::train(&mut Pendulum::default(), &cfg, 800, |_| {}, None).actor.params
    };
    assert_eq!(short(3), short(3));
    assert_ne!(short(3), short(4));
    let short = |seed, double| {
        let cfg = DqnConfig { hidden: vec![16], learning_starts: 300, train_every: 4, gradient_steps: 1, seed, double, ..DqnConfig::cartpole_zoo() };
        dqn::train(&mut CartPole::default(), cartpole_actions(), &cfg, 1500, |_| {}, None).q.params
    };
    assert_eq!(short(3, false), short(3, false));
    assert_ne!(short(3, false), short(4, false));
    // Double DQN's targets are its own (the same seed, other weights), and as repeatable.
    assert_eq!(short(3, true), short(3, true));
    assert_ne!(short(3, true), short(3, false));
}

#[test]
fn the_gym_dynamics_match_gymnasium() {
    // CartPole: one push right from rest, by gymnasium's equations.
    let mut c = CartPole::default();
    c.reset(1);
    let (o0, _, _, _) = {
        let mut z = CartPole::default();
        let o = z.reset(1);
        (o, 0.0, false, false)
    };
    let (o1, r, term, trunc) = c.step(&[1.0]);
    let (x, xd, th, thd) = (o0[0] as f64, o0[1] as f64, o0[2] as f64, o0[3] as f64);
    let temp = (10.0 + 0.05 * thd * thd * th.sin()) / 1.1;
    let th_acc = (9.8 * th.sin() - th.cos() * temp) / (0.5 * (4.0 / 3.0 - 0.1 * th.cos() * th.cos() / 1.1));
    let x_acc = temp - 0.05 * th_acc * th.cos() / 1.1;
    let want = [x + 0.02 * xd, xd + 0.02 * x_acc, th + 0.02 * thd, thd + 0.02 * th_acc];
    for (a, b) in o1.iter().zip(want) {
        assert!((*a as f64 - b).abs() < 1e-6, "{o1:?} vs {want:?}");
    }
    assert_eq!((r, term, trunc), (1.0, false, false));
    // Pendulum: hanging still at the bottom with no torque costs π² per step and stays.
    let mut p = Pendulum::default();
    p.reset(1);
    let mut steps = 0;
    loop {
        let (_, _, _, trunc) = p.step(&[0.0]);
        steps += 1;
        if trunc {
            break;
        }
    }
    assert_eq!(steps, 200, "Pendulum-v1 truncates at 200 steps");
}
