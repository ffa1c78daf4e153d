//! `cargo xtask train-all`: remake every shipped model from scratch with recorded seeds, and
//! write `models/manifest.json` with how each was made and what it measured.
//!
//! LSTM: collect the default train set (seed 1) and a test set (seed 2) on the nominal twin,
//! `catheter train lstm` on the first, `catheter validate lstm` on the second.
//! Policies: `catheter train dqn --double --steps 150000` (Double DQN) and
//! `catheter train td3 --anchor-goal` (the goal-anchored actor, README "Control") on the shipped
//! LSTM (seed 1), then
//! `catheter eval regulation` and `catheter eval path` (both paths) for baseline, DQN and TD3 on
//! the surrogate and on the twin, with and without the training noise.
//! The stateful LSTM (`lstm-trial`): `catheter train lstm --context trial` on the same train
//! set, validated on five test sets (seeds 2, 7, 4242, 99 and 1234).
//! `cargo xtask train-all transfer`: TD3 trained (as the shipped one) on the stateful
//! surrogate, and both TD3s evaluated on both surrogates and on the twin (the README's
//! transfer table, in the manifest's `transfer`).
//! `cargo xtask train-all lstm`, `lstm-trial` or `policies` remakes one part;
//! `cargo xtask train-all eval` reruns only the policies' evaluation, `lstm-validate` only the
//! window model's validation (on the same five test sets), `lstm-trial-validate` the stateful
//! model's (one run and the mean of ten runs of each set).

use super::{cargo, run, Result};
use catheter_wire::reports::{self, LstmTrainReport, PathReport, PolicyTrainReport, RegulationReport, TwinCollect};
use serde_json::{json, Value};

const WORK: &str = "out/train-all";
const TRAIN_SEED: u64 = 1;
const TEST_SEED: u64 = 2;
const LSTM_SEED: u64 = 1;

fn catheter(args: &[&str]) -> Result<()> {
    println!("xtask: catheter {}", args.join(" "));
    run(cargo().args(["run", "--release", "--quiet", "--package", "lab", "--bin", "catheter", "--"]).args(args))
}

/// A report of `catheter`, read into the type it was written from
/// ([`catheter_wire::reports`]); an error names the file and the field that does not fit.
fn read_report<T: reports::Report>(path: &str) -> Result<T> {
    reports::read(std::path::Path::new(path)).map_err(|e| e.to_string())
}

/// A JSON file read as it is: only for one the manifest embeds whole (`validate lstm --json`).
fn read_json(path: &str) -> Result<Value> {
    let t = std::fs::read_to_string(path).map_err(|e| format!("reading {path}: {e}"))?;
    serde_json::from_str(&t).map_err(|e| format!("{path}: {e}"))
}

/// The manifest's rows of an evaluation (the tables, not the trajectories): a regulation's
/// have no mean error, a path's no summary and no lattice (null, as the manifest has always
/// had them).
fn eval_rows(json: &str, regulation: bool, with_lattice: bool) -> Result<Value> {
    let rows: Vec<Value> = if regulation {
        let r: RegulationReport = read_report(json)?;
        r.results
            .into_iter()
            .map(|x| {
                let mut row = json!({"agent": x.agent, "summary": x.summary, "mean_error_mm": null});
                if with_lattice {
                    row["lattice_within_epsilon"] = json!(x.lattice.map(|l| l.within_epsilon));
                }
                row
            })
            .collect()
    } else {
        let r: PathReport = read_report(json)?;
        r.results
            .into_iter()
            .map(|x| {
                let mut row = json!({"agent": x.agent, "summary": null, "mean_error_mm": x.mean_error_mm});
                if with_lattice {
                    row["lattice_within_epsilon"] = Value::Null;
                }
                row
            })
            .collect()
    };
    Ok(Value::Array(rows))
}

const DQN_SEED: u64 = 1;
const TD3_SEED: u64 = 1;
/// Options beyond the defaults each shipped policy is trained with.
use catheter_wire::model_set::{SHIPPED_DQN_ARGS as DQN_ARGS, SHIPPED_TD3_ARGS as TD3_ARGS};

pub fn train_all(part: Option<&str>) -> Result<bool> {
    match part {
        None => Ok(train_lstm()? && validate_lstm()? && train_lstm_trial()? && train_policies()?),
        Some("lstm") => train_lstm(),
        Some("lstm-trial") => train_lstm_trial(),
        Some("lstm-validate") => validate_lstm(),
        Some("lstm-trial-validate") => validate_lstm_trial(),
        Some("policies") => train_policies(),
        Some("eval") => evaluate_policies(),
        Some("transfer") => transfer(),
        Some(p) => Err(format!("unknown part '{p}' (expected lstm, lstm-validate, lstm-trial, lstm-trial-validate, policies, eval or transfer)")),
    }
}

/// `cargo xtask train-all --data DIR --out DIR [--test DIR] [--quick]`: a model set from a lab's
/// own logs, by `catheter train set` (release build); paths are taken from where xtask was run.
pub fn model_set(args: &[String], cwd: &std::path::Path) -> Result<bool> {
    let mut a: Vec<String> = vec!["train".into(), "set".into()];
    let mut it = args.iter();
    while let Some(x) = it.next() {
        a.push(x.clone());
        if matches!(x.as_str(), "--data" | "--test" | "--out") {
            let v = it.next().ok_or(format!("{x} needs a folder"))?;
            a.push(cwd.join(v).display().to_string());
        }
    }
    let refs: Vec<&str> = a.iter().map(String::as_str).collect();
    catheter(&refs)?;
    Ok(true)
}

fn load_manifest() -> Result<serde_json::Value> {
    match std::fs::read_to_string("models/manifest.json") {
        Ok(t) => serde_json::from_str(&t).map_err(|e| format!("models/manifest.json: {e}")),
        Err(_) => Ok(serde_json::json!({})),
    }
}

fn save_manifest(manifest: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(manifest).map_err(|e| e.to_string())?;
    std::fs::write("models/manifest.json", text + "\n").map_err(|e| format!("writing models/manifest.json: {e}"))
}

fn train_policies() -> Result<bool> {
    std::fs::create_dir_all(WORK).map_err(|e| format!("creating {WORK}: {e}"))?;
    let mut manifest = load_manifest()?;
    for (algo, seed, extra) in [("dqn", DQN_SEED, DQN_ARGS), ("td3", TD3_SEED, TD3_ARGS)] {
        let out = format!("models/{algo}.safetensors");
        let json = format!("{WORK}/{algo}-train.json");
        let seed = seed.to_string();
        let mut args = vec!["train", algo, "--out", &out, "--seed", &seed];
        args.extend(extra);
        let command = format!("catheter {}", args.join(" "));
        args.extend(["--json", &json]);
        catheter(&args)?;
        let tr: PolicyTrainReport = read_report(&json)?;
        let (p, last) = (&tr.provenance, tr.history.last());
        manifest[algo] = json!({
            "file": out,
            "made_by": "cargo xtask train-all",
            "command": command,
            "surrogate": "models/lstm.safetensors",
            "steps": p.steps,
            "seed": p.seed,
            "wall_s": p.wall_s,
            "env": p.env,
            "hyperparameters": tr.config,
            "noise_schedule": p.noise_schedule,
            "selection": p.selection,
            "episodes": last.map(|l| l.episodes),
            "last_20_episodes": {"mean_return": last.map(|l| l.mean_return), "success_rate": last.map(|l| l.success_rate)},
            "machine": machine(),
        });
    }
    save_manifest(&manifest)?;
    evaluate_policies()?;
    println!("xtask: wrote models/dqn.safetensors, models/td3.safetensors and models/manifest.json");
    Ok(true)
}

/// `catheter eval regulation` and `eval path` of the shipped policies on both plants, with and
/// without the training noise, into the manifest's `policy_evaluation` (the tables, not the
/// trajectories). `cargo xtask train-all eval` reruns this alone.
fn evaluate_policies() -> Result<bool> {
    std::fs::create_dir_all(WORK).map_err(|e| format!("creating {WORK}: {e}"))?;
    let mut evaluation = serde_json::Map::new();
    for plant in ["surrogate", "twin"] {
        for noise in [false, true] {
            let tag = format!("{plant}{}", if noise { "_noise" } else { "" });
            let args = |task: &[&str], file: &str| -> Result<Value> {
                let json = format!("{WORK}/eval-{file}-{tag}.json");
                let mut a: Vec<&str> = vec!["eval"];
                a.extend(task);
                a.extend(["--plant", plant, "--json", &json]);
                if noise {
                    a.push("--noise");
                }
                catheter(&a)?;
                eval_rows(&json, task[0] == "regulation", true)
            };
            let reg = args(&["regulation"], "regulation")?;
            let reg_loose = args(&["regulation", "--epsilon", "0.2"], "regulation-eps0.2")?;
            // Where the shipped DQN has the paper's 98 % (README, below the regulation table).
            let reg_dqn98 = args(&["regulation", "--epsilon", "0.6"], "regulation-eps0.6")?;
            let line = args(&["path", "--path", "line"], "line")?;
            let sine = args(&["path", "--path", "half-sine"], "half-sine")?;
            evaluation.insert(tag, json!({"regulation": reg, "regulation_epsilon_0.2mm": reg_loose, "regulation_epsilon_0.6mm": reg_dqn98, "path_line": line, "path_half_sine": sine}));
        }
    }
    let mut manifest = load_manifest()?;
    manifest["policy_evaluation"] = Value::Object(evaluation);
    save_manifest(&manifest)?;
    println!("xtask: wrote the policies' evaluation to models/manifest.json");
    Ok(true)
}

fn train_lstm() -> Result<bool> {
    let train_dir = format!("{WORK}/train");
    let test_dir = format!("{WORK}/test");
    let (s1, s2, s3) = (TRAIN_SEED.to_string(), TEST_SEED.to_string(), LSTM_SEED.to_string());
    catheter(&["collect", "--out", &train_dir, "--protocol", "train", "--seed", &s1, "--force"])?;
    catheter(&["collect", "--out", &test_dir, "--protocol", "test", "--seed", &s2, "--force"])?;
    let model = "models/lstm.safetensors";
    let train_json = format!("{WORK}/lstm-train.json");
    let val_json = format!("{WORK}/lstm-validate.json");
    // The shipped model is burn's (the engine it was first trained with); `--engine fast` trains
    // the same network about six times faster (README, "Train and validate the LSTM").
    catheter(&["train", "lstm", "--data", &train_dir, "--out", model, "--seed", &s3, "--engine", "burn", "--json", &train_json])?;
    catheter(&["validate", "lstm", "--model", model, "--data", &test_dir, "--json", &val_json])?;

    let tr: LstmTrainReport = read_report(&train_json)?;
    // Collected on the twin, above.
    let collect_train: TwinCollect = read_report(&format!("{train_dir}/collect.json"))?;
    let collect_test: TwinCollect = read_report(&format!("{test_dir}/collect.json"))?;
    let summary = |c: &TwinCollect| json!({"protocol": c.protocol, "seed": c.seed, "effects": c.effects, "trials": c.trials.len(), "samples": c.samples});
    let lstm = json!({
        "file": model,
        "made_by": "cargo xtask train-all",
        "commands": [
            format!("catheter collect --out {train_dir} --protocol train --seed {s1}"),
            format!("catheter collect --out {test_dir} --protocol test --seed {s2}"),
            format!("catheter train lstm --data {train_dir} --out {model} --seed {s3} --engine burn"),
            format!("catheter validate lstm --model {model} --data {test_dir}"),
        ],
        "train_data": summary(&collect_train),
        "test_data": summary(&collect_test),
        "hyperparameters": {"net": tr.net, "train": tr.train},
        "epochs": tr.epochs,
        "best_epoch": tr.best_epoch,
        "stopped": tr.stopped,
        "wall_s": tr.wall_s,
        "train_windows": tr.train_windows,
        "val_windows": tr.val_windows,
        "best_val_rmse_mm": tr.best_val_rmse_mm,
        // Embedded whole.
        "validation": read_json(&val_json)?,
        "machine": machine(),
    });
    let mut manifest = load_manifest()?;
    manifest["lstm"] = lstm;
    save_manifest(&manifest)?;
    println!("xtask: wrote {model} and models/manifest.json");
    Ok(true)
}

/// The stateful model's seed, and the test sets it is validated on (the bar holds on any
/// seed): 2, 7 and 4242 were looked at while its defaults were chosen; 99 and 1234 were not.
const LSTM_TRIAL_SEED: u64 = 1;
const TRIAL_TEST_SEEDS: [u64; 5] = [2, 7, 4242, 99, 1234];

/// Validate `model` on a test set of each of [`TRIAL_TEST_SEEDS`], each sample the mean of
/// `repeats` runs of the twin (1: the logged run itself); the commands are added to
/// `commands`, the figures returned by `seed_N`.
fn validate_on_seeds(model: &str, tag: &str, repeats: u64, commands: &mut Vec<String>) -> Result<serde_json::Map<String, Value>> {
    let mut validation = serde_json::Map::new();
    for seed in TRIAL_TEST_SEEDS {
        let (dir, json, more) = if repeats == 1 {
            (format!("{WORK}/test-seed{seed}"), format!("{WORK}/{tag}-validate-seed{seed}.json"), String::new())
        } else {
            (format!("{WORK}/test-seed{seed}-mean{repeats}"), format!("{WORK}/{tag}-validate-seed{seed}-mean{repeats}.json"), format!(" --repeats {repeats}"))
        };
        let (s, r) = (seed.to_string(), repeats.to_string());
        catheter(&["collect", "--out", &dir, "--protocol", "test", "--seed", &s, "--repeats", &r, "--force"])?;
        catheter(&["validate", "lstm", "--model", model, "--data", &dir, "--json", &json])?;
        commands.push(format!("catheter collect --out {dir} --protocol test --seed {seed}{more}"));
        commands.push(format!("catheter validate lstm --model {model} --data {dir}"));
        // Embedded whole.
        validation.insert(format!("seed_{seed}"), read_json(&json)?);
    }
    Ok(validation)
}

/// Runs of the twin the stateful model is also validated against the mean of (`catheter collect
/// --repeats`): one run's frame phase and tracker noise are not the commands' to predict.
const MEAN_OF_RUNS: u64 = 10;

/// Validate the shipped window model again (the manifest's `lstm.validation`, seed 2, and
/// `lstm.validation_seeds` on every test set the stateful model meets) without retraining it.
fn validate_lstm() -> Result<bool> {
    let model = "models/lstm.safetensors";
    let mut commands = Vec::new();
    let seeds = validate_on_seeds(model, "lstm", 1, &mut commands)?;
    // The default test set is one of them: the same collect command, the same logs.
    let default_set = seeds.get(&format!("seed_{TEST_SEED}")).cloned().ok_or("TRIAL_TEST_SEEDS holds the default test seed")?;
    let mut manifest = load_manifest()?;
    manifest["lstm"]["validation"] = default_set;
    manifest["lstm"]["validation_seeds"] = json!({"made_by": "cargo xtask train-all lstm-validate", "commands": commands, "sets": seeds});
    save_manifest(&manifest)?;
    println!("xtask: validated {model} again into models/manifest.json");
    Ok(true)
}

/// Validate the shipped stateful model again (the manifest's `lstm_trial.validation` on one
/// run of each test set, and `validation_mean_of_10_runs`, where issue 15's maximum is read)
/// without retraining it.
fn validate_lstm_trial() -> Result<bool> {
    let model = "models/lstm_trial.safetensors";
    let mut commands = Vec::new();
    let validation = validate_on_seeds(model, "lstm-trial", 1, &mut commands)?;
    let validation_mean = validate_on_seeds(model, "lstm-trial", MEAN_OF_RUNS, &mut commands)?;
    let mut manifest = load_manifest()?;
    let entry = manifest["lstm_trial"].as_object_mut().ok_or("models/manifest.json has no lstm_trial entry: run train-all lstm-trial")?;
    entry.insert("validation".into(), validation.into());
    entry.insert("validation_mean_of_10_runs".into(), validation_mean.into());
    entry.insert("validated_by".into(), json!({"made_by": "cargo xtask train-all lstm-trial-validate", "commands": commands}));
    save_manifest(&manifest)?;
    println!("xtask: validated {model} again into models/manifest.json");
    Ok(true)
}

fn train_lstm_trial() -> Result<bool> {
    let train_dir = format!("{WORK}/train");
    let (s1, s3) = (TRAIN_SEED.to_string(), LSTM_TRIAL_SEED.to_string());
    catheter(&["collect", "--out", &train_dir, "--protocol", "train", "--seed", &s1, "--force"])?;
    let model = "models/lstm_trial.safetensors";
    let train_json = format!("{WORK}/lstm-trial-train.json");
    catheter(&["train", "lstm", "--context", "trial", "--data", &train_dir, "--out", model, "--seed", &s3, "--json", &train_json])?;
    let mut commands = vec![
        format!("catheter collect --out {train_dir} --protocol train --seed {s1}"),
        format!("catheter train lstm --context trial --data {train_dir} --out {model} --seed {s3}"),
    ];
    let validation = validate_on_seeds(model, "lstm-trial", 1, &mut commands)?;
    let validation_mean = validate_on_seeds(model, "lstm-trial", MEAN_OF_RUNS, &mut commands)?;
    let tr: LstmTrainReport = read_report(&train_json)?;
    let entry = json!({
        "file": model,
        "context": "trial",
        "made_by": "cargo xtask train-all lstm-trial",
        "commands": commands,
        "hyperparameters": {"net": tr.net, "train": tr.train},
        "epochs": tr.epochs,
        "best_epoch": tr.best_epoch,
        "stopped": tr.stopped,
        "wall_s": tr.wall_s,
        "best_val_rmse_mm": tr.best_val_rmse_mm,
        "validation": validation,
        "validation_mean_of_10_runs": validation_mean,
        "machine": machine(),
    });
    let mut manifest = load_manifest()?;
    manifest["lstm_trial"] = entry;
    save_manifest(&manifest)?;
    println!("xtask: wrote {model} and models/manifest.json");
    Ok(true)
}

/// The transfer table: the shipped TD3 (trained on the window surrogate) and a TD3 trained the
/// same way on the stateful surrogate, each evaluated on both surrogates and on the twin:
/// Table IV at the paper's ε = 0.02 mm and the two paths.
fn transfer() -> Result<bool> {
    std::fs::create_dir_all(WORK).map_err(|e| format!("creating {WORK}: {e}"))?;
    let trial_model = "models/lstm_trial.safetensors";
    let td3_trial = format!("{WORK}/td3_trial.safetensors");
    let json = format!("{WORK}/td3_trial-train.json");
    let seed = TD3_SEED.to_string();
    let mut args = vec!["train", "td3", "--surrogate", trial_model, "--out", &td3_trial, "--seed", &seed];
    args.extend(TD3_ARGS);
    let command = format!("catheter {}", args.join(" "));
    args.extend(["--json", &json]);
    catheter(&args)?;
    let tr: PolicyTrainReport = read_report(&json)?;
    let agents = format!("models/td3.safetensors,{td3_trial}");
    let mut table = serde_json::Map::new();
    for (plant, surrogate) in [("surrogate", "models/lstm.safetensors"), ("surrogate-trial", trial_model), ("twin", "models/lstm.safetensors")] {
        let run = |task: &[&str], file: &str| -> Result<Value> {
            let out = format!("{WORK}/transfer-{file}-{plant}.json");
            let mut a: Vec<&str> = vec!["eval"];
            a.extend(task);
            a.extend(["--agent", &agents, "--plant", plant, "--surrogate", surrogate, "--json", &out]);
            catheter(&a)?;
            eval_rows(&out, task[0] == "regulation", false)
        };
        let reg = run(&["regulation"], "regulation")?;
        let line = run(&["path", "--path", "line"], "line")?;
        let sine = run(&["path", "--path", "half-sine"], "half-sine")?;
        table.insert(plant.to_string(), json!({"regulation": reg, "path_line": line, "path_half_sine": sine}));
    }
    let mut manifest = load_manifest()?;
    manifest["transfer"] = json!({
        "made_by": "cargo xtask train-all transfer",
        "td3_trial": {"file": td3_trial, "command": command, "wall_s": tr.provenance.wall_s, "steps": tr.provenance.steps, "selection": tr.provenance.selection},
        "evaluation": table,
        "machine": machine(),
    });
    save_manifest(&manifest)?;
    println!("xtask: wrote the transfer table to models/manifest.json");
    Ok(true)
}

fn machine() -> String {
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpus} CPUs, {model}")
}
