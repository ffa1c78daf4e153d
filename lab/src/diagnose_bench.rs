//! `catheter diagnose-bench`: the diagnosis proven on effects withheld from the surrogate.

use anyhow::{anyhow, Context, Result};
use catheter_core::diagnose::{self, DiagnoseConfig, Diagnosis};
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::{Effect, Effects, EFFECT_NAMES};
use catheter_core::surrogate::train::{self, Engine, TrainConfig};
use catheter_core::surrogate::{cpu_device, weights, NetConfig, Surrogate};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Prove the diagnosis on effects withheld from the surrogate.
///
/// For every effect of the catalogue, at its default magnitude and at twice it: "real" test
/// logs from the twin with the effect on (protocol test, seed 3: other commands than the
/// reference's), a surrogate that has not seen it (the shipped model, trained on the nominal
/// twin; for hysteresis a copy fine-tuned on the twin without it), and the reference logs the
/// surrogate is known to fit (protocol test, seed 2, the effect off). Then the diagnosis and
/// its score: is the withheld effect the verdict, is its fitted parameter within 25 % of the
/// truth, how much of the gap (the held-out MSE above the surrogate's own on the same commands
/// without the effect) does it remove. Also the null case (nothing withheld: `none`) and
/// pairs (both among the first three effects named, round after round).
#[derive(clap::Args)]
pub struct Args {
    /// The surrogate (trained on the nominal twin).
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_MODEL)]
    model: PathBuf,
    /// Folder for the fine-tuned hysteresis-free surrogate (made once, then reused).
    #[arg(long, value_name = "DIR", default_value = "out/diagnose-bench")]
    out: PathBuf,
    /// Fine-tuning epochs of the hysteresis-free surrogate.
    #[arg(long, default_value_t = 40)]
    epochs: usize,
    /// Write the cases and the confusion matrices as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// The truth to compare a fitted parameter with: (key in the fit, value).
fn truth(e: &Effect) -> Vec<(&'static str, f64)> {
    match *e {
        Effect::Latency { steps } => vec![("steps", steps as f64)],
        Effect::Backlash { deg, .. } | Effect::Deadband { deg, .. } | Effect::Offset { deg, .. } | Effect::CameraRotation { deg } => {
            vec![("deg", deg)]
        }
        Effect::Gain { pct, .. } | Effect::CameraScale { pct } => vec![("pct", pct)],
        Effect::CameraOffset { x_mm, y_mm } => vec![("x_mm", x_mm), ("y_mm", y_mm)],
        Effect::LensDistortion { k1, .. } => vec![("k1", k1)],
        // The field's remanence change per hour of session; the fit's is the tip's scale.
        Effect::Drift { kelvin, ramp_s, pct_per_k } => vec![("pct_per_h", kelvin / ramp_s * 3600.0 * pct_per_k)],
        Effect::Noise { sigma_mm } => vec![("sigma_mm", sigma_mm)],
        Effect::Hysteresis { .. } => vec![],
    }
}

/// Fine-tune the shipped surrogate on the twin without hysteresis (cached in `out`).
fn hysteresis_free(a: &Args, base: &Surrogate) -> Result<Surrogate> {
    let path = a.out.join("lstm_no_hysteresis.safetensors");
    if path.exists() {
        println!("reusing {}", path.display());
        return crate::lstm::load_model(&path);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let logs = protocol::collect(ProtocolSet::Train, ProtocolSet::Train.default_trials(), 1, &Effects::none());
    let cfg = TrainConfig { max_epochs: a.epochs, engine: Engine::Fast, seed: 1, ..TrainConfig::default() };
    let net_cfg = NetConfig::default();
    let bar = ProgressBar::new(a.epochs as u64)
        .with_style(ProgressStyle::with_template("fine-tune without hysteresis [{bar:25}] {pos}/{len} epochs {msg} {elapsed}").expect("template"));
    let start = Instant::now();
    let (m, report) = train::fine_tune(&logs, base, &net_cfg, &cfg, &cpu_device().autodiff(), |e| {
        bar.set_message(format!("val {:.3} mm", e.val_rmse_mm));
        bar.inc(1);
    })
    .map_err(|e| anyhow!(e))?;
    bar.finish_and_clear();
    let provenance = json!({
        "made_by": "catheter diagnose-bench",
        "fine_tuned_from": a.model.display().to_string(),
        "data": "catheter collect --protocol train --seed 1 --effects none (in memory)",
        "train": cfg,
        "epochs": report.epochs,
        "best_epoch": report.best_epoch,
        "best_val_rmse_mm": report.best_val_rmse_mm,
        "wall_s": start.elapsed().as_secs_f64(),
    });
    std::fs::write(&path, weights::to_bytes(&m, Some(&net_cfg), &[("provenance", provenance.to_string())]))
        .with_context(|| format!("writing {}", path.display()))?;
    println!("fine-tuned {} in {:.0} s: validation RMSE {:.3} mm", path.display(), start.elapsed().as_secs_f64(), report.best_val_rmse_mm);
    Ok(m)
}

/// One case of the bench.
struct Case {
    withheld: Vec<Effect>,
    magnitude: f64,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let start = Instant::now();
    let shipped = crate::lstm::load_model(&a.model)?;
    let free = hysteresis_free(&a, &shipped)?;
    let n = ProtocolSet::Test.default_trials();
    let default = |name: &str| Effect::default_of(name).expect("catalogue");
    let mut cases = vec![Case { withheld: vec![], magnitude: 1.0 }];
    for m in [1.0, 2.0] {
        for name in EFFECT_NAMES {
            cases.push(Case { withheld: vec![default(name).scaled(m)], magnitude: m });
        }
    }
    for (x, y) in [("latency", "camera_offset"), ("backlash", "camera_scale"), ("gain", "noise")] {
        cases.push(Case { withheld: vec![default(x).scaled(2.0), default(y).scaled(2.0)], magnitude: 2.0 });
    }
    let cfg = DiagnoseConfig::default();
    let nominal_ref = protocol::collect_named(ProtocolSet::Test, n, 2, &Effects::nominal());
    let free_ref = protocol::collect_named(ProtocolSet::Test, n, 2, &Effects::none());
    let bar = ProgressBar::new(cases.len() as u64)
        .with_style(ProgressStyle::with_template("diagnose-bench [{bar:30}] {pos}/{len} {msg} {elapsed} (eta {eta})").expect("template"));
    let mut rows = Vec::new();
    let mut table = String::new();
    let mut diag_s = Vec::new();
    for c in &cases {
        let label = if c.withheld.is_empty() { "none".to_string() } else { c.withheld.iter().map(|e| e.name()).collect::<Vec<_>>().join("+") };
        bar.set_message(format!("{label} x{}", c.magnitude));
        let hyst = c.withheld.iter().any(|e| e.name() == "hysteresis");
        let (model, reference, base) = if hyst { (&free, &free_ref, Effects::none()) } else { (&shipped, &nominal_ref, Effects::nominal()) };
        let mut real_effects = base.clone();
        real_effects.0.extend(c.withheld.iter().cloned());
        let real = protocol::collect_named(ProtocolSet::Test, n, 3, &real_effects);
        let floor = protocol::collect_named(ProtocolSet::Test, n, 3, &base);
        let t = Instant::now();
        let d: Diagnosis = diagnose::diagnose(model, &real, Some(reference), cfg.clone()).map_err(|e| anyhow!(e))?;
        diag_s.push(t.elapsed().as_secs_f64());
        let prior: Vec<_> = d.reference_correction.iter().map(|c| c.operator.clone()).collect();
        let floor_rmse = diagnose::held_rmse_mm(model, &floor, &cfg, prior);
        let named_all: Vec<&str> = std::iter::once(d.verdict.as_str()).chain(d.further.iter().map(|e| e.name.as_str())).collect();
        let mut per_effect = Vec::new();
        for w in &c.withheld {
            // Its fit in the round that named it, else in the first round.
            let fit =
                d.further.iter().find(|e| e.name == w.name()).or_else(|| d.effects.iter().find(|e| e.name == w.name())).expect("every effect has a candidate");
            let rank = d.effects.iter().position(|e| e.name == w.name()).expect("ranked");
            let gap = fit.params.clone();
            let checks: Vec<(String, f64, f64)> =
                truth(w).into_iter().map(|(k, v)| (k.to_string(), gap.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN), v)).collect();
            let param_ok = if checks.is_empty() { None } else { Some(checks.iter().all(|(_, f, t)| (f - t).abs() <= 0.25 * t.abs())) };
            let before2 = d.baseline_rmse_mm.powi(2);
            let after2 = fit.rmse_after_mm.powi(2);
            let floor2 = floor_rmse.powi(2);
            let gap_shrink = if before2 > floor2 { 1.0 - (after2 - floor2) / (before2 - floor2) } else { f64::NAN };
            per_effect.push(json!({
                "effect": w.to_string(),
                "rank": rank + 1,
                "passes": fit.passes,
                "params": gap,
                "truth": checks.iter().map(|(k, _, t)| (k.clone(), json!(t))).collect::<serde_json::Map<_, _>>(),
                "param_ok": param_ok,
                "shrink": fit.shrink,
                "gap_shrink": gap_shrink,
            }));
        }
        let named_ok = match c.withheld.len() {
            0 => d.verdict == "none",
            1 => d.verdict == c.withheld[0].name(),
            // Both among the first three effects named, round after round.
            _ => c.withheld.iter().all(|w| named_all.iter().take(3).any(|n| *n == w.name())),
        };
        let first = per_effect.first();
        let fmt_opt = |v: Option<&serde_json::Value>, k: &str| v.and_then(|p| p[k].as_f64()).map(|x| format!("{:.0} %", 100.0 * x)).unwrap_or("-".into());
        let params_txt = first.map(|p| p["params"].to_string()).unwrap_or_default();
        table.push_str(&format!(
            "| {label} | {}x | {} | {} | {} | {} | {} | {:.3} -> {:.3} (floor {:.3}) |\n",
            c.magnitude,
            named_all.join(", then "),
            if named_ok { "yes" } else { "no" },
            first.and_then(|p| p["param_ok"].as_bool()).map(|b| if b { "yes" } else { "no" }).unwrap_or("-"),
            fmt_opt(first, "gap_shrink"),
            params_txt,
            d.baseline_rmse_mm,
            first.map(|p| d.baseline_rmse_mm * (1.0 - p["shrink"].as_f64().unwrap_or(0.0))).unwrap_or(d.baseline_rmse_mm),
            floor_rmse
        ));
        rows.push(json!({
            "withheld": label,
            "magnitude": c.magnitude,
            "effects": c.withheld.iter().map(|e| e.to_string()).collect::<Vec<_>>(),
            "verdict": d.verdict,
            "named_in_rounds": named_all,
            "params": d.verdict_params,
            "shrink": d.effects.first().map(|e| e.shrink),
            "named": named_ok,
            "withheld_fits": per_effect,
            "baseline_rmse_mm": d.baseline_rmse_mm,
            "floor_rmse_mm": floor_rmse,
            "diagnose_s": t.elapsed().as_secs_f64(),
        }));
        bar.inc(1);
    }
    bar.finish_and_clear();
    // Confusion matrices over the single-effect cases and the null case, per magnitude.
    let mut names: Vec<&str> = vec!["none"];
    names.extend(EFFECT_NAMES);
    let mut matrices = serde_json::Map::new();
    let mut text = String::new();
    for m in [1.0, 2.0] {
        let mut mat = vec![vec![0usize; names.len()]; names.len()];
        for r in &rows {
            let w = r["withheld"].as_str().unwrap_or("");
            if w.contains('+') || (w != "none" && r["magnitude"].as_f64() != Some(m)) {
                continue;
            }
            let (Some(i), Some(j)) = (names.iter().position(|n| *n == w), names.iter().position(|n| Some(*n) == r["verdict"].as_str())) else {
                continue;
            };
            mat[i][j] += 1;
        }
        let short = |n: &str| {
            match n {
                "hysteresis" => "hyst",
                "latency" => "lat",
                "backlash" => "back",
                "deadband" => "dead",
                "camera_offset" => "c.off",
                "camera_scale" => "c.scale",
                "camera_rotation" => "c.rot",
                "lens_distortion" => "lens",
                other => other,
            }
            .to_string()
        };
        text.push_str(&format!("\nconfusion at {m}x the default magnitude (rows: withheld; columns: verdict; `none` row: the null case)\n\n"));
        text.push_str(&format!("| withheld | {} |\n|---|{}\n", names.iter().map(|n| short(n)).collect::<Vec<_>>().join(" | "), "---|".repeat(names.len())));
        for (i, row) in mat.iter().enumerate() {
            let cells: Vec<String> = row
                .iter()
                .enumerate()
                .map(|(j, c)| {
                    if *c == 0 {
                        ".".into()
                    } else if i == j {
                        format!("**{c}**")
                    } else {
                        c.to_string()
                    }
                })
                .collect();
            text.push_str(&format!("| {} | {} |\n", names[i], cells.join(" | ")));
        }
        matrices.insert(format!("{m}x"), json!({"labels": names, "counts": mat}));
    }
    let hits = |m: f64| {
        rows.iter()
            .filter(|r| {
                r["magnitude"].as_f64() == Some(m) && !r["withheld"].as_str().unwrap_or("").contains('+') && r["withheld"] != "none" && r["named"] == true
            })
            .count()
    };
    println!("| withheld | magnitude | verdict | named | parameter within 25 % | gap removed | fitted | held-out RMSE before -> after, mm |");
    println!("|---|---|---|---|---|---|---|---|");
    print!("{table}");
    print!("{text}");
    let total_s = start.elapsed().as_secs_f64();
    let mean_diag = diag_s.iter().sum::<f64>() / diag_s.len().max(1) as f64;
    println!(
        "\nnamed: {}/12 at 1x, {}/12 at 2x; null case: {}; {} cases in {total_s:.0} s ({mean_diag:.1} s per diagnosis of 50 + 50 reference trials)",
        hits(1.0),
        hits(2.0),
        rows[0]["verdict"],
        rows.len()
    );
    if let Some(p) = &a.json {
        crate::write_json(p, &json!({"cases": rows, "matrix": matrices, "total_s": total_s, "mean_diagnose_s": mean_diag}))?;
    }
    Ok(ExitCode::SUCCESS)
}
