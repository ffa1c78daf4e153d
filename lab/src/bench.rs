//! `catheter bench`: speed of the twin, of data collection, of the LSTM surrogate, of the RL
//! environment; `catheter bench rl-sanity`: the RL algorithms on gymnasium tasks.

use anyhow::Result;
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::{ServoCommand, Twin};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Measure how fast things run: the twin (one 10 Hz step of 50 sub-steps of 2 ms, and the
/// whole default train set without writing files), the paper's LSTM on burn's flex and ndarray
/// CPU backends (window inference at batch 1 and 256, a stateful step, training batches of 128
/// through burn's autodiff), the plain-Rust window, step and training batch (two threads), and
/// the RL environment's step. The full default training's wall time is read
/// from models/manifest.json (made by `cargo xtask train-all`), not re-run.
#[derive(clap::Args)]
pub struct Args {
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE", global = true)]
    json: Option<PathBuf>,
    /// Also time PyTorch on the same network, right after the plain-Rust figures: the Python
    /// interpreter of an environment with torch installed (it runs
    /// tools/pytorch_lstm_bench.py; see its docstring).
    #[arg(long, value_name = "PYTHON")]
    pytorch: Option<PathBuf>,
    #[command(subcommand)]
    what: Option<BenchCmd>,
}

#[derive(clap::Subcommand)]
enum BenchCmd {
    RlSanity(crate::sanity::Args),
    /// The hysteresis loops of the nominal lab and the hard set's effects: Servo1's loop width
    /// at three speeds, and the spread of the paper's three approaches to (-45, 135, 40) deg.
    Loops {
        /// Other effects to measure beside them (catheter effects syntax).
        #[arg(long, value_parser = catheter_core::rig::effects::Effects::parse)]
        effects: Vec<catheter_core::rig::effects::Effects>,
    },
}

pub fn run(a: Args) -> Result<ExitCode> {
    match a.what {
        Some(BenchCmd::RlSanity(s)) => return crate::sanity::run(s, a.json.as_deref()),
        Some(BenchCmd::Loops { effects }) => return loops(effects, a.json.as_deref()),
        None => {}
    }
    // One step of the nominal twin, over a sweep that bends the catheter both ways.
    let mut twin = Twin::nominal(1);
    let n = 20_000;
    let t = Instant::now();
    let mut sink = 0.0;
    for k in 0..n {
        let phase = (k % 520) as f64;
        let a1 = if phase < 260.0 { -175.0 + phase } else { 85.0 - (phase - 260.0) };
        sink += twin.step(ServoCommand::new(a1, 40.0))[0];
    }
    let step_us = t.elapsed().as_secs_f64() * 1e6 / n as f64;
    std::hint::black_box(sink);

    let specs = protocol::generate(ProtocolSet::Train, ProtocolSet::Train.default_trials(), 1);
    let t = Instant::now();
    let mut twin = Twin::nominal(1);
    let samples: usize = specs.iter().map(|s| twin.run_trial(s).samples.len()).sum();
    let collect_s = t.elapsed().as_secs_f64();

    // Trial logs the LSTM figures scale by and train on.
    let logs = bench_logs();
    let lstm = lstm_figures(&logs);
    println!("twin step (10 Hz, 50 sub-steps)   {step_us:8.1} us");
    println!("twin steps per second             {:8.0}", 1e6 / step_us);
    println!("default train set (160 trials)    {collect_s:8.2} s for {samples} samples (settling included)");
    for f in &lstm {
        println!("lstm {:<8} window, batch 1        {:8.1} us", f.backend, f.window_b1_us);
        println!("lstm {:<8} window, batch 256      {:8.1} us ({:.2} us per window)", f.backend, f.window_b256_us, f.window_b256_us / 256.0);
        println!("lstm {:<8} stateful step, batch 1 {:8.1} us", f.backend, f.step_b1_us);
        println!("lstm {:<8} training, batch 128    {:8.1} ms per batch ({:.0} windows/s)", f.backend, f.train_batch_ms, 128e3 / f.train_batch_ms);
    }
    let (fast_w, fast_s) = fast_figures();
    println!("lstm plain-Rust window, batch 1        {fast_w:8.1} us");
    println!("lstm plain-Rust stateful step, batch 1 {fast_s:8.1} us");
    let fast_train_ms = fast_training_ms(&logs);
    println!(
        "lstm plain-Rust training, batch 128    {fast_train_ms:8.1} ms per batch ({:.0} windows/s, {} threads)",
        128e3 / fast_train_ms,
        catheter_train::bptt::SHARDS
    );
    let torch = match &a.pytorch {
        Some(py) => {
            let t = pytorch_figures(py)?;
            println!("pytorch {} training, batch 128  {:8.1} ms per batch ({:.0} windows/s, {} threads)", t.version, t.train_ms, 128e3 / t.train_ms, t.threads);
            println!("pytorch {} window, batch 1      {:8.1} us", t.version, t.window_us);
            Some(t)
        }
        None => None,
    };
    let (env_sur_us, env_twin_us, env_vec_us, env_trial_us) = env_figures();
    println!("env step, surrogate plant (window)  {env_sur_us:8.1} us ({:.0} steps/s)", 1e6 / env_sur_us);
    println!("env step, surrogate plant (trial)   {env_trial_us:8.1} us ({:.0} steps/s)", 1e6 / env_trial_us);
    println!("env step, {VEC_ENVS} surrogate envs batched {env_vec_us:8.1} us per env ({:.0} steps/s)", 1e6 / env_vec_us);
    println!("env step, twin plant                {env_twin_us:8.1} us ({:.0} steps/s)", 1e6 / env_twin_us);
    let manifest = std::fs::read_to_string("models/manifest.json").ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let full = manifest.as_ref().and_then(|m| Some((m["lstm"]["wall_s"].as_f64()?, m["lstm"]["epochs"].as_u64()?)));
    match full {
        Some((s, e)) => println!("lstm full default training         {:8.0} s, {e} epochs (models/manifest.json)", s),
        None => println!("lstm full default training         not recorded (run cargo xtask train-all)"),
    }
    let full_trial = manifest.as_ref().and_then(|m| Some((m["lstm_trial"]["wall_s"].as_f64()?, m["lstm_trial"]["epochs"].as_u64()?)));
    match full_trial {
        Some((s, e)) => println!("lstm full default training (trial) {:8.0} s, {e} epochs (models/manifest.json)", s),
        None => println!("lstm full default training (trial) not recorded (run cargo xtask train-all lstm-trial)"),
    }
    let policy_s = |k: &str| manifest.as_ref().and_then(|m| Some((m[k]["wall_s"].as_f64()?, m[k]["steps"].as_u64()?)));
    for k in ["dqn", "td3"] {
        match policy_s(k) {
            Some((s, n)) => println!("{k} training on the surrogate        {s:8.0} s, {n} env steps (models/manifest.json)"),
            None => println!("{k} training on the surrogate        not recorded (run cargo xtask train-all policies)"),
        }
    }
    if let Some(p) = &a.json {
        crate::write_json(
            p,
            &serde_json::json!({
                "env_step_surrogate_us": env_sur_us,
                "env_step_surrogate_trial_us": env_trial_us,
                "env_step_twin_us": env_twin_us,
                "env_step_vectorised_us_per_env": env_vec_us,
                "vectorised_envs": VEC_ENVS,
                "lstm_trial_training_s": full_trial.map(|f| f.0),
                "dqn_training_s": policy_s("dqn").map(|f| f.0),
                "td3_training_s": policy_s("td3").map(|f| f.0),
                "twin_step_us": step_us,
                "twin_steps_per_s": 1e6 / step_us,
                "collect_train_s": collect_s,
                "collect_train_samples": samples,
                "lstm": lstm.iter().map(|f| serde_json::json!({
                    "backend": f.backend,
                    "window_batch1_us": f.window_b1_us,
                    "window_batch256_us": f.window_b256_us,
                    "stateful_step_batch1_us": f.step_b1_us,
                    "train_batch128_ms": f.train_batch_ms,
                    "train_windows_per_s": 128e3 / f.train_batch_ms,
                })).collect::<Vec<_>>(),
                "lstm_full_training_s": full.map(|f| f.0),
                "lstm_fast_window_batch1_us": fast_w,
                "lstm_fast_stateful_step_batch1_us": fast_s,
                "lstm_fast_train_batch128_ms": fast_train_ms,
                "lstm_fast_train_windows_per_s": 128e3 / fast_train_ms,
                "pytorch": torch.as_ref().map(|t| serde_json::json!({
                    "version": t.version,
                    "threads": t.threads,
                    "train_batch128_ms": t.train_ms,
                    "window_batch1_us": t.window_us,
                })),
            }),
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// PyTorch's figures for the same network, from tools/pytorch_lstm_bench.py.
struct TorchFigures {
    version: String,
    threads: u64,
    train_ms: f64,
    window_us: f64,
}

/// Run the PyTorch reference script with `python` and read the JSON line it ends with.
fn pytorch_figures(python: &std::path::Path) -> Result<TorchFigures> {
    use anyhow::Context;
    let v = crate::python_json(python, "pytorch_lstm_bench.py", &["--json"])?;
    let num = |k: &str| v[k].as_f64().with_context(|| format!("pytorch_lstm_bench.py: no number {k:?} in {v}"));
    Ok(TorchFigures {
        version: v["torch"].as_str().unwrap_or("?").split('+').next().unwrap_or("?").to_string(),
        threads: v["threads"].as_u64().unwrap_or(0),
        train_ms: num("train_batch128_ms")?,
        window_us: num("window_batch1_us")?,
    })
}

/// The LSTM's speed on one backend.
struct LstmFigures {
    backend: &'static str,
    window_b1_us: f64,
    window_b256_us: f64,
    step_b1_us: f64,
    train_batch_ms: f64,
}

/// Mean time of `f` over `n` runs after `warm` runs, in us.
fn time_us(warm: usize, n: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warm {
        f();
    }
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() * 1e6 / n as f64
}

#[allow(deprecated)]
fn lstm_figures(logs: &[catheter_core::log::TrialLog]) -> Vec<LstmFigures> {
    use burn::prelude::*;
    use burn::tensor::TensorData;
    use catheter_core::surrogate::{NetConfig, WINDOW};
    use catheter_train::lstm::{self as train, Engine, TrainConfig};
    use catheter_train::LstmNet;
    [("flex", Device::flex()), ("ndarray", Device::ndarray())]
        .into_iter()
        .map(|(backend, device)| {
            // burn's own forward pass (inference elsewhere runs `surrogate::fast`).
            let net = LstmNet::init(&NetConfig::default(), &device);
            let windows = |rows: usize| Tensor::<3>::from_data(TensorData::new(vec![0.5f32; rows * WINDOW * 3], [rows, WINDOW, 3]), &device);
            let last = |x: Tensor<3>| {
                let rows = x.dims()[0];
                net.forward(x).slice([0..rows, WINDOW - 1..WINDOW, 0..2]).into_data().try_to_vec::<f32>().expect("f32 output")
            };
            let window_b1_us = time_us(20, 300, || {
                std::hint::black_box(last(windows(1)));
            });
            let window_b256_us = time_us(3, 30, || {
                std::hint::black_box(last(windows(256)));
            });
            let mut state = None;
            let step_b1_us = time_us(20, 500, || {
                let x = Tensor::<2>::from_data(TensorData::new(vec![0.5f32; 3], [1, 3]), &device);
                let (y, s) = net.step(x, state.take());
                state = Some(s);
                std::hint::black_box(y.into_data().try_to_vec::<f32>().expect("f32 output"));
            });
            // Training throughput: batches of real windows through burn's autodiff.
            let cfg = TrainConfig { engine: Engine::Burn, ..TrainConfig::default() };
            let train_batch_ms = train::batch_ms(logs, &NetConfig::default(), &cfg, &device.clone().autodiff(), 10);
            LstmFigures { backend, window_b1_us, window_b256_us, step_b1_us, train_batch_ms }
        })
        .collect()
}

/// Trial logs to time training on: 12 trials of the test protocol (about 18 batches of 128).
fn bench_logs() -> Vec<catheter_core::log::TrialLog> {
    catheter_core::protocol::collect(ProtocolSet::Test, 12, 1, &catheter_core::rig::effects::Effects::nominal())
}

/// Milliseconds per training batch of 128 with the plain-Rust back-propagation through time.
fn fast_training_ms(logs: &[catheter_core::log::TrialLog]) -> f64 {
    use catheter_core::surrogate::NetConfig;
    use catheter_train::cpu_device;
    use catheter_train::lstm::{self as train, Engine, TrainConfig};
    let cfg = TrainConfig { engine: Engine::Fast, ..TrainConfig::default() };
    train::batch_ms(logs, &NetConfig::default(), &cfg, &cpu_device().autodiff(), 16)
}

/// The plain-Rust forward pass (`surrogate::fast`): a window and a stateful step, batch 1.
fn fast_figures() -> (f64, f64) {
    use catheter_core::surrogate::fast::FastLstm;
    use catheter_core::surrogate::{NetConfig, WINDOW};
    use catheter_train::{cpu_device, LstmNet};
    let fast = FastLstm::new(&LstmNet::init(&NetConfig::default(), &cpu_device()).params());
    let w = [[0.5f32; 3]; WINDOW];
    // As the environment runs it: in a scratch state kept from call to call.
    let mut scratch = fast.zero_state();
    let window_us = time_us(100, 5000, || {
        std::hint::black_box(fast.window_in(std::hint::black_box(&w), &mut scratch));
    });
    let mut s = fast.zero_state();
    let step_us = time_us(100, 20000, || {
        std::hint::black_box(fast.step(std::hint::black_box([0.5, 0.5, 0.5]), &mut s));
    });
    (window_us, step_us)
}

/// One `CatheterEnv` step on the surrogate plant (the plain-Rust window) and on the twin, and
/// one environment's share of a `VecCatheterEnv` step of 64 surrogate environments.
fn env_figures() -> (f64, f64, f64, f64) {
    use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, SurrogatePlant, TwinPlant};
    use catheter_core::surrogate::{NetConfig, Scaling, Surrogate};
    use catheter_train::{cpu_device, LstmNet};
    let logs = catheter_core::protocol::collect(ProtocolSet::Test, 2, 1, &catheter_core::rig::effects::Effects::nominal());
    let s = Surrogate::new(LstmNet::init(&NetConfig::default(), &cpu_device()).params(), Scaling::fit(&logs), Default::default());
    let mut k = 0usize;
    let mut act = move || {
        k += 1;
        if k % 40 < 20 {
            [2.0, 1.0]
        } else {
            [-2.0, -1.0]
        }
    };
    let mut env = CatheterEnv::new(SurrogatePlant::new(&s), &s, EnvConfig::default(), GoalMode::Random);
    env.reset(1);
    let sur = time_us(100, 20000, || {
        std::hint::black_box(env.step(act()));
    });
    let mut env = CatheterEnv::new(TwinPlant { twin: Twin::nominal(1) }, &s, EnvConfig::default(), GoalMode::Random);
    env.reset(1);
    let twin = time_us(100, 5000, || {
        std::hint::black_box(env.step(act()));
    });
    // 64 surrogate environments stepped as one batch; the figure is per environment step.
    let n = VEC_ENVS;
    let mut venv = catheter_core::env::VecCatheterEnv::new(n, &s, EnvConfig::default(), GoalMode::Random);
    for k in 0..n {
        venv.reset(k, k as u64);
    }
    let vec_us = time_us(5, 300, || {
        let a = act();
        std::hint::black_box(venv.step(&vec![a; n]));
    }) / n as f64;
    // The stateful surrogate as the plant: one LSTM step per env step.
    let mut env = CatheterEnv::new(catheter_core::env::SurrogateTrialPlant::new(&s), &s, EnvConfig::default(), GoalMode::Random);
    env.reset(1);
    let trial = time_us(100, 20000, || {
        std::hint::black_box(env.step(act()));
    });
    (sur, twin, vec_us, trial)
}

/// Environments in the vectorised figure.
const VEC_ENVS: usize = 64;

/// `catheter bench loops`.
fn loops(extra: Vec<catheter_core::rig::effects::Effects>, json: Option<&std::path::Path>) -> Result<ExitCode> {
    use catheter_core::rig::effects::Effects;
    use catheter_core::rig::RigParams;
    let speeds = [5.0, 20.0, 60.0];
    let mut sets = vec![("nominal".to_string(), Effects::nominal()), ("hard".to_string(), ProtocolSet::HardTrain.default_effects())];
    sets.extend(extra.into_iter().map(|e| (e.to_string(), e)));
    println!("Servo1's loop (a triangle over -120..30 deg, Servo3 at 40 deg): mean width in X, mm; the paper's three approaches to (-45, 135, 40) deg: their spread, mm");
    println!("{:<10} {:>10} {:>10} {:>10} {:>12}", "effects", "5 deg/s", "20 deg/s", "60 deg/s", "approaches");
    let mut rows = Vec::new();
    for (name, e) in &sets {
        let rig = RigParams::with_effects(e);
        let w: Vec<f64> = speeds.iter().map(|&v| protocol::hard::loop_width_mm(&rig, v, 1)).collect();
        let ends: Vec<[f64; 2]> = protocol::hysteresis_test_paths()
            .iter()
            .map(|p| {
                let mut twin = Twin::new(rig.clone(), 1);
                *twin.run_trial(p).samples.last().map(|s| [s.x_mm, s.y_mm]).as_ref().expect("a path has samples")
            })
            .collect();
        let spread =
            (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| (ends[i][0] - ends[j][0]).hypot(ends[i][1] - ends[j][1])).fold(0.0, f64::max);
        println!("{name:<10} {:>10.2} {:>10.2} {:>10.2} {spread:>12.2}", w[0], w[1], w[2]);
        rows.push(serde_json::json!({"effects": e.to_string(), "speeds_dps": speeds, "loop_width_mm": w, "approach_spread_mm": spread}));
    }
    println!("hard = {}", catheter_core::protocol::hard::EFFECTS);
    if let Some(p) = json {
        crate::write_json(p, &serde_json::json!({ "loops": rows }))?;
    }
    Ok(ExitCode::SUCCESS)
}
