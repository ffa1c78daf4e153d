//! `catheter bench rl-sanity`: are the algorithms right? DQN on CartPole-v1 and TD3 on
//! Pendulum-v1 (gymnasium's dynamics, `catheter_core::agents::gym`), trained from a seed and
//! scored by the mean return of deterministic episodes, beside the wall time. The levels to
//! reach are rl-baselines3-zoo's: CartPole ≥ 475 within 50k steps, Pendulum ≥ -200 within 20k.

use anyhow::Result;
use catheter_core::agents::gym::{mean_return, CartPole, Pendulum};
use catheter_core::agents::{dqn, td3, Selection};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// Train DQN on CartPole-v1 and TD3 on Pendulum-v1, then score each over 20 episodes.
#[derive(clap::Args)]
pub struct Args {
    /// Seed of both runs.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// CartPole environment steps.
    #[arg(long, default_value_t = 50_000)]
    cartpole_steps: usize,
    /// Pendulum environment steps.
    #[arg(long, default_value_t = 20_000)]
    pendulum_steps: usize,
    /// Hidden widths of the CartPole Q-network (the zoo: 256,256).
    #[arg(long, value_delimiter = ',', default_value = "256,256")]
    dqn_hidden: Vec<usize>,
    /// Only run these (cartpole, pendulum).
    #[arg(long, value_delimiter = ',', default_value = "cartpole,pendulum")]
    only: Vec<String>,
}

pub fn run(a: Args, json: Option<&Path>) -> Result<ExitCode> {
    let mut out = serde_json::Map::new();
    if a.only.iter().any(|o| o == "cartpole") {
        let t = Instant::now();
        let cfg = dqn::DqnConfig { seed: a.seed, hidden: a.dqn_hidden.clone(), ..dqn::DqnConfig::cartpole_zoo() };
        // As rl-baselines3-zoo's evaluation callback: every 5000 steps, 5 deterministic episodes
        // (their own seeds); the best policy is the one scored below on 20 other episodes.
        let mut sel = Selection::new(5000, |ag: &dqn::DqnAgent| mean_return(&mut CartPole::default(), 5, 50_000, |o| ag.act(o).to_vec()));
        let last = dqn::train(&mut CartPole::default(), vec![vec![0.0], vec![1.0]], &cfg, a.cartpole_steps, |_| {}, Some(&mut sel));
        sel.consider(a.cartpole_steps, last);
        let (_, kept, agent) = sel.best().expect("scored");
        let wall_s = t.elapsed().as_secs_f64();
        let ret = mean_return(&mut CartPole::default(), 20, 10_000, |o| agent.act(o).to_vec());
        println!(
            "DQN on CartPole-v1:  {:>6} steps in {wall_s:6.1} s, mean return {ret:7.1} over 20 episodes (policy of step {kept}; zoo level >= 475; SB3 2.9: 48 s, 500)",
            a.cartpole_steps
        );
        out.insert(
            "cartpole_dqn".into(),
            serde_json::json!({"steps": a.cartpole_steps, "wall_s": wall_s, "mean_return": ret, "level": 475.0, "reached": ret >= 475.0, "kept_step": kept, "config": cfg}),
        );
    }
    if a.only.iter().any(|o| o == "pendulum") {
        let t = Instant::now();
        let cfg = td3::Td3Config { seed: a.seed, ..td3::Td3Config::pendulum() };
        let agent = td3::train(&mut Pendulum::default(), &cfg, a.pendulum_steps, |_| {}, None);
        let wall_s = t.elapsed().as_secs_f64();
        let ret = mean_return(&mut Pendulum::default(), 20, 10_000, |o| agent.act(o));
        println!(
            "TD3 on Pendulum-v1:  {:>6} steps in {wall_s:6.1} s, mean return {ret:7.1} over 20 episodes (zoo level >= -200; SB3 2.9: 72 s, -185)",
            a.pendulum_steps
        );
        out.insert(
            "pendulum_td3".into(),
            serde_json::json!({"steps": a.pendulum_steps, "wall_s": wall_s, "mean_return": ret, "level": -200.0, "reached": ret >= -200.0, "config": cfg}),
        );
    }
    if let Some(p) = json {
        crate::write_json(p, &serde_json::Value::Object(out))?;
    }
    Ok(ExitCode::SUCCESS)
}
