//! `catheter train set`: a whole model set from a lab's trial logs, as the shipped one is made
//! from the twin's: the surrogate, DQN and TD3 on it, their evaluation, and a manifest. Each
//! step is this binary's own command (`train lstm`, `validate lstm`, `train dqn|td3`, `eval`),
//! run as a child so that its progress bar and messages show as they would by hand, and the
//! manifest lists every command.

use anyhow::{Context, Result};
use catheter_core::log::ServoRanges;
use catheter_wire::reports::{CollectRecord, LstmTrainReport, PathReport, PolicyTrainReport, RegulationReport};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Make a model set (lstm, dqn and td3 safetensors, manifest.json) from a lab's trial logs.
///
/// The surrogate is trained on --data (its servo ranges are the collection's, from its
/// collect.json, or the paper's rig's); validated on --test, a set collected apart (catheter
/// collect --protocol test); DQN and TD3 are trained on that surrogate with the shipped
/// models' options and seeds, and evaluated on it (Table IV and both paths). Without --test
/// the manifest says there was no held-out test set and gives only the training's own
/// validation windows. The training takes minutes (the shipped set's times are in
/// models/manifest.json); --quick makes a tiny set in seconds, to check the pipeline, whose
/// models are not meant for use.
///
/// The set's hash (manifest.json's `set_hash`) names it in share links.
#[derive(clap::Args)]
pub struct Args {
    /// The training logs (a folder of the paper's CSVs, e.g. from catheter collect --bridge).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Logs collected apart to validate the surrogate on.
    #[arg(long, value_name = "DIR")]
    test: Option<PathBuf>,
    /// Folder to write the set into (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The seed of every model.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A tiny set: 2 epochs, 3000 steps per policy, 5 evaluation episodes.
    #[arg(long)]
    quick: bool,
}

/// The shipped policies' options (models/manifest.json), as `cargo xtask train-all` gives them.
use catheter_wire::model_set::{SHIPPED_DQN_ARGS as DQN_ARGS, SHIPPED_TD3_ARGS as TD3_ARGS};

fn catheter(args: &[String]) -> Result<()> {
    crate::subcommand::catheter(args, None).map(|_| ())
}

use crate::subcommand::{read_json, read_report, s};

/// The servo ranges of the logs in `dir`: `given` (`--servo-ranges`), else those the folder's
/// record gives ([`recorded_servo_ranges`], said on stdout), else the paper's rig's.
pub(crate) fn servo_ranges_for(dir: &Path, given: Option<ServoRanges>) -> Result<ServoRanges> {
    if let Some(r) = given {
        return Ok(r);
    }
    let recorded = recorded_servo_ranges(dir)?;
    if let Some(r) = recorded {
        println!("servo ranges {r} (from {}'s record; --servo-ranges overrides)", dir.display());
    }
    Ok(recorded.unwrap_or(ServoRanges::RIG))
}

/// The servo ranges a folder of logs records: `collect.json`'s (a rig's collection) or
/// `convert.json`'s (`catheter convert`), the first that has `servo_ranges`; an unreadable
/// record is an error naming it.
pub(crate) fn recorded_servo_ranges(dir: &Path) -> Result<Option<ServoRanges>> {
    let collect = dir.join("collect.json");
    let mut found = None;
    if collect.exists() {
        // The twin's collections have none: the paper's rig's.
        if let CollectRecord::Rig(r) = read_report::<CollectRecord>(&collect)? {
            found = Some((collect, r.servo_ranges));
        }
    }
    if found.is_none() {
        // convert.json is read untyped, here and in `recorded_sessions`: not a step's report but
        // a folder's record that a lab may write itself with only the fields these two read
        // (the one-actuator tests do), not all that `catheter convert` writes.
        let path = dir.join("convert.json");
        if let Ok(t) = std::fs::read_to_string(&path) {
            let v: Value = serde_json::from_str(&t).with_context(|| format!("{}: not JSON", path.display()))?;
            found = v["servo_ranges"].as_str().map(|r| (path, r.to_string()));
        }
    }
    let Some((path, r)) = found else { return Ok(None) };
    ServoRanges::parse(&r).map(Some).map_err(|e| anyhow::anyhow!("{}: servo_ranges: {e}", path.display()))
}

/// The session of each of `files` as the folder's `convert.json` records it (`catheter
/// convert`), or `None` without a record or where it does not name every file.
pub(crate) fn recorded_sessions(dir: &Path, files: &[std::path::PathBuf]) -> Result<Option<Vec<String>>> {
    let path = dir.join("convert.json");
    let Ok(t) = std::fs::read_to_string(&path) else { return Ok(None) };
    let v: Value = serde_json::from_str(&t).with_context(|| format!("{}: not JSON", path.display()))?;
    let of = |f: &std::path::PathBuf| -> Option<String> {
        let name = f.file_name()?.to_str()?;
        let trials = v["trials"].as_array()?;
        trials.iter().find(|t| t["file"] == name).and_then(|t| t["session"].as_str()).map(String::from)
    };
    Ok(files.iter().map(of).collect())
}

/// The set's content hash ([`catheter_core::link::model_set_hash_of`] of its three weight
/// files: what a share link's `models=` names).
pub fn set_hash(dir: &Path) -> Result<String> {
    let read = |f: &str| std::fs::read(dir.join(f)).with_context(|| format!("reading {}", dir.join(f).display()));
    Ok(catheter_core::link::model_set_hash_of(&read("lstm.safetensors")?, &read("dqn.safetensors")?, &read("td3.safetensors")?))
}

pub fn run(a: Args) -> Result<ExitCode> {
    let work = a.out.join("work");
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let ranges = servo_ranges_for(&a.data, None)?;
    let seed = a.seed.to_string();
    let lstm = a.out.join("lstm.safetensors");
    let mut commands: Vec<String> = Vec::new();
    let mut step = |args: Vec<String>| -> Result<()> {
        // The manifest lists each command without its --json report.
        let shown: Vec<&String> = args.iter().take_while(|x| *x != "--json").collect();
        commands.push(format!("catheter {}", shown.iter().map(|x| x.as_str()).collect::<Vec<_>>().join(" ")));
        catheter(&args)
    };
    let v = |x: &[&str]| x.iter().map(|s| s.to_string()).collect::<Vec<String>>();

    // The surrogate.
    let mut args = v(&["train", "lstm", "--data", &s(&a.data), "--out", &s(&lstm), "--seed", &seed, "--engine", "fast"]);
    if !ranges.is_rig() {
        args.extend(v(&["--servo-ranges", &ranges.to_string()]));
    }
    if a.quick {
        args.extend(v(&["--epochs", "2"]));
    }
    let lstm_json = work.join("lstm-train.json");
    args.extend(v(&["--json", &s(&lstm_json)]));
    step(args)?;
    let validation = match &a.test {
        Some(t) => {
            let j = work.join("lstm-validate.json");
            step(v(&["validate", "lstm", "--model", &s(&lstm), "--data", &s(t), "--json", &s(&j)]))?;
            // Embedded in the manifest whole: read as it is.
            read_json(&j)?
        }
        None => json!({"note": "no --test set: best_val_rmse_mm is on the training logs' held-out windows only"}),
    };

    // The policies on it.
    let mut policies = serde_json::Map::new();
    for (algo, extra) in [("dqn", DQN_ARGS), ("td3", TD3_ARGS)] {
        let out = a.out.join(format!("{algo}.safetensors"));
        let j = work.join(format!("{algo}-train.json"));
        let mut args = v(&["train", algo, "--surrogate", &s(&lstm), "--out", &s(&out), "--seed", &seed]);
        let extra: Vec<&str> =
            if a.quick { extra.iter().copied().filter(|x| *x != "--steps" && *x != "150000").chain(["--steps", "3000"]).collect() } else { extra.to_vec() };
        args.extend(v(&extra));
        args.extend(v(&["--json", &s(&j)]));
        step(args)?;
        let tr: PolicyTrainReport = read_report(&j)?;
        let p = &tr.provenance;
        policies.insert(
            algo.into(),
            json!({"file": format!("{algo}.safetensors"), "steps": p.steps, "seed": p.seed, "wall_s": p.wall_s, "hyperparameters": tr.config, "selection": p.selection}),
        );
    }

    // Their evaluation on the surrogate.
    let agents = format!("baseline,{},{}", s(&a.out.join("dqn.safetensors")), s(&a.out.join("td3.safetensors")));
    let mut evaluation = serde_json::Map::new();
    for (tag, task) in
        [("regulation", &["regulation"][..]), ("path_line", &["path", "--path", "line"][..]), ("path_half_sine", &["path", "--path", "half-sine"][..])]
    {
        let j = work.join(format!("eval-{tag}.json"));
        let mut args = v(&["eval"]);
        args.extend(v(task));
        args.extend(v(&["--agent", &agents, "--plant", "surrogate", "--surrogate", &s(&lstm)]));
        if a.quick && tag == "regulation" {
            args.extend(v(&["--episodes", "5"]));
        }
        args.extend(v(&["--json", &s(&j)]));
        step(args)?;
        // The tables, not the trajectories: a regulation's rows have no mean error, a path's
        // no summary (null, as the manifest has always had them).
        let rows: Vec<Value> = if tag == "regulation" {
            let r: RegulationReport = read_report(&j)?;
            r.results.into_iter().map(|x| json!({"agent": x.agent, "summary": x.summary, "mean_error_mm": null})).collect()
        } else {
            let r: PathReport = read_report(&j)?;
            r.results.into_iter().map(|x| json!({"agent": x.agent, "summary": null, "mean_error_mm": x.mean_error_mm})).collect()
        };
        evaluation.insert(tag.into(), Value::Array(rows));
    }

    let tr: LstmTrainReport = read_report(&lstm_json)?;
    let hash = set_hash(&a.out)?;
    // The logs' own record, if they have one (a converted lab's have none): what the
    // manifest says of them, null where the record has no such field (the twin's no plant or
    // bridge).
    let collect = a.data.join("collect.json");
    let mut data = match collect.exists().then(|| read_report::<CollectRecord>(&collect)).transpose()? {
        Some(CollectRecord::Twin(t)) => {
            json!({"plant": null, "protocol": t.protocol, "seed": t.seed, "trials": t.trials.len(), "samples": t.samples, "bridge": null})
        }
        Some(CollectRecord::Rig(r)) => {
            json!({"plant": r.plant, "protocol": r.protocol, "seed": r.seed, "trials": r.trials.len(), "samples": r.samples, "bridge": r.bridge})
        }
        None => json!({"plant": null, "protocol": null, "seed": null, "trials": null, "samples": null, "bridge": null}),
    };
    data["dir"] = s(&a.data).into();
    let manifest = json!({
        "made_by": format!("catheter train set --data {} --out {}{}{}", s(&a.data), s(&a.out), a.test.as_ref().map(|t| format!(" --test {}", s(t))).unwrap_or_default(), if a.quick { " --quick" } else { "" }),
        "set_hash": hash,
        "quick": a.quick,
        "servo_ranges": ranges.to_string(),
        "data": data,
        "commands": commands,
        "lstm": {"file": "lstm.safetensors", "hyperparameters": {"net": tr.net, "train": tr.train}, "epochs": tr.epochs, "best_epoch": tr.best_epoch, "wall_s": tr.wall_s, "best_val_rmse_mm": tr.best_val_rmse_mm, "validation": validation},
        "dqn": policies["dqn"],
        "td3": policies["td3"],
        "policy_evaluation": {"surrogate": evaluation},
    });
    crate::write_json(&a.out.join("manifest.json"), &manifest)?;
    println!("wrote the model set {hash} to {} (lstm, dqn and td3 safetensors, manifest.json)", a.out.display());
    Ok(ExitCode::SUCCESS)
}
