//! `cargo xtask train-all`: remake every shipped model from scratch with recorded seeds, and
//! write `models/manifest.json` with how each was made and what it measured.
//!
//! LSTM: collect the default train set (seed 1) and a test set (seed 2) on the nominal twin,
//! `catheter train lstm` on the first, `catheter validate lstm` on the second.

use super::{cargo, run, Result};
use std::path::Path;

const WORK: &str = "out/train-all";
const TRAIN_SEED: u64 = 1;
const TEST_SEED: u64 = 2;
const LSTM_SEED: u64 = 1;

fn catheter(args: &[&str]) -> Result<()> {
    println!("xtask: catheter {}", args.join(" "));
    run(cargo().args(["run", "--release", "--quiet", "--package", "lab", "--bin", "catheter", "--"]).args(args))
}

fn read_json(path: &str) -> Result<serde_json::Value> {
    let t = std::fs::read_to_string(path).map_err(|e| format!("reading {path}: {e}"))?;
    serde_json::from_str(&t).map_err(|e| format!("{path}: {e}"))
}

pub fn train_all() -> Result<bool> {
    let train_dir = format!("{WORK}/train");
    let test_dir = format!("{WORK}/test");
    let (s1, s2, s3) = (TRAIN_SEED.to_string(), TEST_SEED.to_string(), LSTM_SEED.to_string());
    catheter(&["collect", "--out", &train_dir, "--protocol", "train", "--seed", &s1, "--force"])?;
    catheter(&["collect", "--out", &test_dir, "--protocol", "test", "--seed", &s2, "--force"])?;
    let model = "models/lstm.safetensors";
    let train_json = format!("{WORK}/lstm-train.json");
    let val_json = format!("{WORK}/lstm-validate.json");
    catheter(&["train", "lstm", "--data", &train_dir, "--out", model, "--seed", &s3, "--json", &train_json])?;
    catheter(&["validate", "lstm", "--model", model, "--data", &test_dir, "--json", &val_json])?;

    let tr = read_json(&train_json)?;
    let collect_train = read_json(&format!("{train_dir}/collect.json"))?;
    let collect_test = read_json(&format!("{test_dir}/collect.json"))?;
    let summary = |c: &serde_json::Value| {
        serde_json::json!({
            "protocol": c["protocol"], "seed": c["seed"], "effects": c["effects"],
            "trials": c["trials"].as_array().map(|a| a.len()), "samples": c["samples"],
        })
    };
    let lstm = serde_json::json!({
        "file": model,
        "made_by": "cargo xtask train-all",
        "commands": [
            format!("catheter collect --out {train_dir} --protocol train --seed {s1}"),
            format!("catheter collect --out {test_dir} --protocol test --seed {s2}"),
            format!("catheter train lstm --data {train_dir} --out {model} --seed {s3}"),
            format!("catheter validate lstm --model {model} --data {test_dir}"),
        ],
        "train_data": summary(&collect_train),
        "test_data": summary(&collect_test),
        "hyperparameters": {"net": tr["net"], "train": tr["train"]},
        "epochs": tr["epochs"],
        "best_epoch": tr["best_epoch"],
        "stopped": tr["stopped"],
        "wall_s": tr["wall_s"],
        "train_windows": tr["train_windows"],
        "val_windows": tr["val_windows"],
        "best_val_rmse_mm": tr["best_val_rmse_mm"],
        "validation": read_json(&val_json)?,
        "machine": machine(),
    });
    let path = Path::new("models/manifest.json");
    let mut manifest = match std::fs::read_to_string(path) {
        Ok(t) => serde_json::from_str(&t).map_err(|e| format!("models/manifest.json: {e}"))?,
        Err(_) => serde_json::json!({}),
    };
    manifest["lstm"] = lstm;
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("writing {}: {e}", path.display()))?;
    println!("xtask: wrote {model} and models/manifest.json");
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
