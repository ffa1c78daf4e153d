//! `catheter calibrate`: the surrogate with the diagnosis's verdicts in place, as a model file
//! every consumer loads (the environment, `eval`, `train`, the page, `diagnose`, `run --link`).

use anyhow::{anyhow, Context, Result};
use catheter_core::diagnose;
use catheter_core::surrogate::calibration::Calibration;
use catheter_core::surrogate::weights;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Calibrate a surrogate to a rig: diagnose it on the rig's logs and keep every effect the
/// diagnosis named (the verdict, the effects of later rounds, and with --sim what the
/// surrogate lacked on its own rig) in place around the network.
///
/// The commands pass through the named command operators (latency, backlash, dead band,
/// gain, offset, hysteresis) before the network, and its tip through the position operators
/// (camera offset, scale, rotation, lens distortion, drift) after it, with the parameters the
/// diagnosis fitted. The file keeps the weights and adds the chain (metadata `calibration`);
/// a calibrated file calibrated again keeps its chain innermost and adds what is still
/// missing. The held-out RMSE on the rig's logs is printed before and after.
///
/// Then the rig's logs are diagnosed again with the calibrated surrogate, and whatever is
/// named then is added too, round after round (up to --rounds), until nothing more is named:
/// an effect hidden behind a larger one shows once the larger one is in place. The later
/// rounds run without the reference logs (what the surrogate lacked on its own rig is in place
/// from the first) on the same split of the trials.
///
/// Example: catheter calibrate --real data/rig-test --sim data/test --out models/rig/lstm-cal.safetensors
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: crate::diagnose::Inputs,
    /// The calibrated model file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Grey box: then fine-tune the network for up to N epochs on the rig's fitting trials with
    /// the chain in place (what the operators cannot say goes into the weights); the held-out
    /// trials stay out of it and judge it. 0: the operators only.
    #[arg(long, default_value_t = 0, value_name = "N")]
    fine_tune_epochs: usize,
    /// Learning rate of the grey-box fine-tuning.
    #[arg(long, default_value_t = 1e-4, value_name = "LR")]
    fine_tune_lr: f64,
    /// Most diagnoses of the rig's logs: the first, then one more with each round's effects in
    /// place while the last named something.
    #[arg(long, default_value_t = 3, value_name = "N")]
    rounds: usize,
    /// Also write what was done as JSON (the diagnosis, the chain, the RMSE before and after).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let a = &args.inputs;
    let bytes = std::fs::read(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let (mut model, meta) = weights::from_bytes(&bytes, None).map_err(|e| anyhow!("{}: {e}", a.model.display()))?;
    // The held-out figures below are the diagnosis's own "before", with reference logs or not.
    let cfg = a.config().for_model(&meta).map_err(|e| anyhow!("{}: {e}", a.model.display()))?;
    let context = cfg.context;
    let d = crate::diagnose::run_diagnosis(&a.model, &a.real, a.sim.as_deref(), cfg.clone(), 0, false)?;
    let logs = crate::diagnose::named_logs(&a.real, &model.scaling.servo_ranges())?;
    let before_mm = diagnose::held_rmse_mm(&model, &logs, &cfg, Vec::new());
    let kept = model.calibration.names.len();
    let mut found = Calibration::of(&d);
    model.calibration = found.clone().around(&model.calibration);
    let mut rounds = vec![round(1, &d, &found, diagnose::held_rmse_mm(&model, &logs, &cfg, Vec::new()))];
    print_round(&rounds[0], before_mm);
    // Later rounds as the first was set: with reference logs, their correction is in place and
    // the surrogate's own error is no bar to clear; without, it stays one.
    let later = diagnose::DiagnoseConfig { own_rmse_mm: d.config.own_rmse_mm.filter(|_| a.sim.is_none()), ..d.config.clone() };
    while !rounds.last().is_some_and(|r| r.added.is_empty()) && rounds.len() < args.rounds.max(1) {
        let trials = diagnose::check_inputs(&model, &logs).map_err(|e| anyhow!("{}: {e}", a.real.display()))?;
        let again = crate::diagnose::diagnose_stages(&model, trials, None, later.clone(), false);
        let more = Calibration::of(&again);
        model.calibration = more.clone().around(&model.calibration);
        let previous_mm = rounds.last().map_or(before_mm, |r| r.held_rmse_mm);
        rounds.push(round(rounds.len() + 1, &again, &more, diagnose::held_rmse_mm(&model, &logs, &cfg, Vec::new())));
        print_round(rounds.last().expect("pushed"), previous_mm);
        found = more.around(&found);
    }
    let operators_mm = diagnose::held_rmse_mm(&model, &logs, &cfg, Vec::new());
    let mut tuned_mm = None;
    if args.fine_tune_epochs > 0 {
        eprintln!("grey box: fine-tuning the network with the chain in place (up to {} epochs) ...", args.fine_tune_epochs);
        let (fit, _) = diagnose::split(logs.len(), &cfg);
        let plain: Vec<_> = logs.iter().map(|(_, l)| l.clone()).collect();
        let tuned = catheter_train::grey_box::fine_tune_calibrated(&model, context, &plain, &fit, args.fine_tune_epochs, args.fine_tune_lr, a.seed)
            .map_err(|e| anyhow!("{e}"))?;
        let mm = diagnose::held_rmse_mm(&tuned, &logs, &cfg, Vec::new());
        tuned_mm = Some(mm);
        // The held-out trials judge it: a fine-tuning that does worse there is not kept.
        if mm < operators_mm {
            model = tuned;
        } else {
            println!("the fine-tuned network does worse on the held-out trials ({mm:.3} mm against {operators_mm:.3}): kept the operators only");
        }
    }
    let after_mm = diagnose::held_rmse_mm(&model, &logs, &cfg, Vec::new());
    let record = json!({
        "from": a.model.display().to_string(),
        "real": a.real.display().to_string(),
        "sim": a.sim.as_ref().map(|p| p.display().to_string()),
        "seed": a.seed,
        "verdict": d.verdict,
        "added": found.names,
        "rounds": rounds,
        "held_rmse_before_mm": before_mm,
        "held_rmse_operators_mm": operators_mm,
        "fine_tune_epochs": args.fine_tune_epochs,
        "fine_tune_lr": args.fine_tune_lr,
        "held_rmse_fine_tuned_mm": tuned_mm,
        "held_rmse_after_mm": after_mm,
    });
    let mut extra: Vec<(&str, String)> = meta
        .entries
        .iter()
        .filter(|(k, _)| !matches!(k.as_str(), "format" | "scaling" | "net" | "calibration" | "calibrated"))
        .map(|(k, v)| (k.as_str(), v.clone()))
        .collect();
    extra.push(("calibrated", record.to_string()));
    extra.sort();
    let net_cfg = meta.entries.get("net").map(|j| serde_json::from_str(j)).transpose().map_err(|e| anyhow!("{}: metadata 'net': {e}", a.model.display()))?;
    if let Some(dir) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&args.out, weights::to_bytes(&model, net_cfg.as_ref(), &extra)).with_context(|| format!("writing {}", args.out.display()))?;
    if found.is_empty() {
        println!("the diagnosis named nothing (verdict {}): nothing added", d.verdict);
    } else {
        println!("in place, outermost first:");
        for n in &found.names {
            println!("  {n}");
        }
    }
    if kept > 0 {
        println!("kept from {}: {}", a.model.display(), model.calibration.names[found.names.len()..].join("; "));
    }
    if let Some(t) = tuned_mm {
        println!("held-out RMSE on {}: {before_mm:.3} mm before, {operators_mm:.3} mm with the operators, {t:.3} mm fine-tuned", a.real.display());
    } else {
        println!("held-out RMSE on {}: {before_mm:.3} mm before, {after_mm:.3} mm calibrated", a.real.display());
    }
    println!("wrote {}", args.out.display());
    if let Some(p) = &args.json {
        let mut v = record;
        v["calibration"] = serde_json::to_value(&model.calibration)?;
        v["diagnosis"] = serde_json::to_value(&d)?;
        crate::write_json(p, &v)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// One diagnosis of the rig's logs and what it added.
#[derive(serde::Serialize)]
struct Round {
    round: usize,
    /// Its verdict (`none` ends the rounds).
    verdict: String,
    verdict_params: serde_json::Map<String, serde_json::Value>,
    /// The operators it added, outermost first.
    added: Vec<String>,
    /// The held-out RMSE on the rig's logs with them in place, mm.
    held_rmse_mm: f64,
}

fn round(n: usize, d: &diagnose::Diagnosis, added: &Calibration, held_rmse_mm: f64) -> Round {
    Round { round: n, verdict: d.verdict.clone(), verdict_params: d.verdict_params.clone(), added: added.names.clone(), held_rmse_mm }
}

fn print_round(r: &Round, before_mm: f64) {
    if r.added.is_empty() {
        println!("round {}: nothing more named (verdict {})", r.round, r.verdict);
    } else {
        println!("round {}: named {}; held-out RMSE {before_mm:.3} -> {:.3} mm", r.round, r.added.join("; "), r.held_rmse_mm);
    }
}
