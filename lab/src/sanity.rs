//! `catheter bench rl-sanity`: are the algorithms right? DQN on CartPole-v1 and TD3 on
//! Pendulum-v1 (gymnasium's dynamics, `catheter_core::agents::gym`), trained from a seed and
//! scored by the mean return of deterministic episodes, beside the wall time. The levels to
//! reach are rl-baselines3-zoo's: CartPole ≥ 475 within 50k steps, Pendulum ≥ -200 within 20k.
//! By default both run the zoo's configurations (the work SB3's figures are for); with
//! `--sb3 PYTHON` SB3 runs the same two right after (`tools/sb3_rl_sanity.py`) and the ratios
//! are printed from the one run.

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
    /// Hidden widths of TD3's actor and critics on Pendulum (the zoo: 400,300; 64,64 is this
    /// project's faster setting at the same return).
    #[arg(long, value_delimiter = ',', default_value = "400,300")]
    td3_hidden: Vec<usize>,
    /// Random steps before TD3 learns (the zoo: 10000).
    #[arg(long, default_value_t = 10_000)]
    td3_learning_starts: usize,
    /// Only run these (cartpole, pendulum).
    #[arg(long, value_delimiter = ',', default_value = "cartpole,pendulum")]
    only: Vec<String>,
    /// A Python with stable-baselines3 2.x and gymnasium: run SB3 on the same tasks with the
    /// zoo's hyperparameters right after, and print the ratios.
    #[arg(long, value_name = "PYTHON")]
    sb3: Option<std::path::PathBuf>,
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
            "DQN on CartPole-v1:  {:>6} steps in {wall_s:6.1} s, mean return {ret:7.1} over 20 episodes (policy of step {kept}; zoo level >= 475; SB3 2.x measured outside the project: 65.5 s, 500)",
            a.cartpole_steps
        );
        out.insert(
            "cartpole_dqn".into(),
            serde_json::json!({"steps": a.cartpole_steps, "wall_s": wall_s, "mean_return": ret, "level": 475.0, "reached": ret >= 475.0, "kept_step": kept, "config": cfg}),
        );
    }
    if a.only.iter().any(|o| o == "pendulum") {
        let t = Instant::now();
        let cfg = td3::Td3Config {
            seed: a.seed,
            actor_hidden: a.td3_hidden.clone(),
            critic_hidden: a.td3_hidden.clone(),
            learning_starts: a.td3_learning_starts,
            ..td3::Td3Config::pendulum_zoo()
        };
        let agent = td3::train(&mut Pendulum::default(), &cfg, a.pendulum_steps, |_| {}, None);
        let wall_s = t.elapsed().as_secs_f64();
        let ret = mean_return(&mut Pendulum::default(), 20, 10_000, |o| agent.act(o));
        println!(
            "TD3 on Pendulum-v1:  {:>6} steps in {wall_s:6.1} s, mean return {ret:7.1} over 20 episodes (zoo level >= -200; SB3 2.x measured outside the project: 103.9 s, -184.6; --sb3 gives a ratio from this run)",
            a.pendulum_steps
        );
        out.insert(
            "pendulum_td3".into(),
            serde_json::json!({"steps": a.pendulum_steps, "wall_s": wall_s, "mean_return": ret, "level": -200.0, "reached": ret >= -200.0, "config": cfg}),
        );
    }
    if let Some(py) = &a.sb3 {
        let sb3 = sb3_figures(py, a.seed, &a.only)?;
        for (key, name) in [("cartpole_dqn", "DQN on CartPole-v1"), ("pendulum_td3", "TD3 on Pendulum-v1")] {
            let (ours, theirs) = (&out.get(key).cloned().unwrap_or_default(), &sb3[key]);
            if let (Some(a_s), Some(b_s)) = (ours["wall_s"].as_f64(), theirs["wall_s"].as_f64()) {
                println!(
                    "{name}: SB3 {} {:6.1} s, mean return {:7.1}; this project {a_s:6.1} s, {:7.1}: {:.1}x",
                    sb3["sb3"].as_str().unwrap_or("?"),
                    b_s,
                    theirs["mean_return"].as_f64().unwrap_or(f64::NAN),
                    ours["mean_return"].as_f64().unwrap_or(f64::NAN),
                    b_s / a_s
                );
            }
        }
        out.insert("sb3".into(), sb3);
    }
    if let Some(p) = json {
        crate::write_json(p, &serde_json::Value::Object(out))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// SB3 on the same tasks (`tools/sb3_rl_sanity.py`): its last line of JSON.
fn sb3_figures(python: &Path, seed: u64, only: &[String]) -> Result<serde_json::Value> {
    crate::python_json(python, "sb3_rl_sanity.py", &["--seed", &seed.to_string(), "--only", &only.join(",")])
}
