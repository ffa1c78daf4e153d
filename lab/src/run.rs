//! `catheter run --link URL`: replay a share link natively, through the same
//! `catheter_core::runner` the page runs, and print its fingerprint and metrics; with
//! `--bridge`, run the link's setup on a live rig, as the page does.

use anyhow::{anyhow, Context, Result};
use catheter_core::link::Setup;
use catheter_core::runner::{Models, Runner, Status};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Replay a share link of the playground natively: the same setup, the same steps, the same
/// fingerprint as the page shows in its `#fingerprint` element.
///
/// The link is the page's URL (or only its `key=value&...` pairs); keys it cannot apply are
/// listed as warnings and ignored, as the page does. The run uses the models in --models (the
/// shipped ones by default, which the page embeds). A link made with another model set names
/// it by hash (`models=HASH`, the set's manifest.json `set_hash`): --models must then hold that
/// set, and a link without the key runs only on the shipped set.
#[derive(clap::Args)]
pub struct Args {
    /// The share link, e.g. 'http://127.0.0.1:8080/#agent=td3&plant=twin&task=half-sine'.
    #[arg(long, value_name = "URL")]
    link: String,
    /// Folder holding lstm.safetensors, dqn.safetensors and td3.safetensors (and, for the plant
    /// surrogate-trial, lstm_trial.safetensors): the shipped set, or one made by catheter train
    /// set.
    #[arg(long, value_name = "DIR", default_value = "models")]
    models: PathBuf,
    /// Write the fingerprint and metrics as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Run the setup on the rig behind this bridge instead (to the start under the rate
    /// limit, then one step per 100 ms period; the comparison, if any, on its own plant).
    #[command(flatten)]
    bridge: crate::rig_client::BridgeArgs,
}

/// Read a model set from `dir`: the surrogate, DQN and TD3, and the stateful surrogate (the
/// plant `surrogate-trial`) where the set has one; with the set's hash
/// ([`catheter_core::link::model_set_hash_of`]).
pub fn load_models(dir: &Path) -> Result<(Models, String)> {
    let read = |n: &str| {
        let p = dir.join(n);
        std::fs::read(&p).with_context(|| format!("reading {}", p.display()))
    };
    let m = Models::decode(&read("lstm.safetensors")?, &read("dqn.safetensors")?, &read("td3.safetensors")?).map_err(|e| anyhow!("{}: {e}", dir.display()))?;
    let hash = m.set_hash.clone().expect("decoded from its files");
    let m = match std::fs::read(dir.join("lstm_trial.safetensors")) {
        Ok(b) => m.with_trial(&b).map_err(|e| anyhow!("{}: {e}", dir.display()))?,
        Err(_) => m,
    };
    Ok((m, hash))
}

/// Whether `dir` is a set made by `catheter train set` (its manifest names its hash), not the
/// shipped one.
fn is_lab_set(dir: &Path) -> bool {
    std::fs::read(dir.join("manifest.json")).ok().and_then(|b| catheter_wire::model_set::Manifest::parse(&b).ok()).is_some_and(|m| m.set_hash.is_some())
}

/// A run as JSON: its metrics' fields, with the fingerprint and what ran.
fn one(setup: &Setup, r: &Runner) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(r.metrics())?;
    v["agent"] = r.agent.as_str().into();
    v["plant"] = r.plant.as_str().into();
    v["task"] = setup.task.as_str().into();
    v["fingerprint"] = format!("{:016x}", r.fingerprint()).into();
    v["status"] = if r.status() == Status::Finished { "finished" } else { "out of actions" }.into();
    Ok(v)
}

fn print(r: &Runner) {
    let m = r.metrics();
    let what = format!("{} on the {}", r.agent, r.plant);
    if m.waypoints > 1 {
        println!(
            "{what:<24} fingerprint {:016x}  reached {}/{}  mean error {:.3} mm  max {:.3} mm  steps {}",
            r.fingerprint(),
            m.reached,
            m.waypoints,
            m.mean_error_mm,
            m.max_error_mm,
            m.steps
        );
    } else {
        println!(
            "{what:<24} fingerprint {:016x}  success {}  steps {}  final |ex| {:.3} |ey| {:.3} |e| {:.3} mm",
            r.fingerprint(),
            if m.success { "yes" } else { "no" },
            m.steps,
            m.final_abs_error_mm[0],
            m.final_abs_error_mm[1],
            m.final_error_mm
        );
    }
}

pub fn run(a: Args) -> Result<ExitCode> {
    let (setup, notices) = Setup::from_link(&a.link);
    for n in &notices {
        eprintln!("warning: link {n}");
    }
    let (models, hash) = load_models(&a.models)?;
    match &setup.models {
        Some(h) if *h != hash => {
            anyhow::bail!("the link ran the model set {h}, and {} holds the set {hash}: pass --models DIR with the set the link names", a.models.display())
        }
        None if is_lab_set(&a.models) => anyhow::bail!(
            "the link ran the shipped model set (it names no models=), and {} holds the set {hash}: run it with the shipped models, or add models={hash} to a link made with this set",
            a.models.display()
        ),
        _ => {}
    }
    let mut stopped = None;
    let mut runs = match a.bridge.bridge {
        Some(_) => {
            let (r, why) = on_rig(&setup, &models, &a.bridge)?;
            stopped = why;
            vec![r]
        }
        None => vec![Runner::primary(&setup, &models).map_err(|e| anyhow!(e))?],
    };
    if let Some(c) = Runner::comparison(&setup, &models) {
        runs.push(c.map_err(|e| anyhow!("the comparison: {e}"))?);
    }
    println!("{}", setup.to_pairs());
    for r in &mut runs {
        r.run_to_end();
        print(r);
    }
    if let Some(why) = &stopped {
        eprintln!("stopped on the rig after {} steps: {why}", runs[0].trace().steps());
    }
    if runs[0].agent == catheter_core::link::AgentKind::Manual && runs[0].status() != Status::Finished {
        println!("(the manual run ends where its {} actions end)", runs[0].actions().len());
    }
    if let Some(p) = &a.json {
        let mut v = one(&setup, &runs[0])?;
        v["link"] = serde_json::Value::String(setup.to_pairs());
        v["notices"] = notices.iter().map(|n| n.to_string()).collect::<Vec<_>>().into();
        if let Some(c) = runs.get(1) {
            v["compare"] = one(&setup, c)?;
        }
        v["stopped"] = stopped.clone().into();
        v["models"] = hash.clone().into();
        crate::write_json(p, &v)?;
    }
    Ok(if stopped.is_some() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

/// The setup's main run on the rig behind `bridge`, stepped as the page steps it
/// ([`Runner::prepare`], the rig holds the command a period, [`Runner::measured`],
/// [`Runner::step`]); why it stopped early, if it did (the steps before are kept).
fn on_rig(setup: &Setup, models: &Models, bridge: &crate::rig_client::BridgeArgs) -> Result<(Runner, Option<String>)> {
    let mut client = crate::rig_client::BridgeClient::connect(bridge)?;
    let start = catheter_core::rig::ServoCommand::new(setup.start_deg[0], setup.start_deg[1]);
    let tip = client.go_to(start)?;
    let mut r = Runner::on_rig(setup, models, tip).map_err(|e| anyhow!(e))?;
    let mut stopped = None;
    while let Some(c) = r.prepare() {
        match client.step(c) {
            Ok(tip) => {
                r.measured(tip);
                r.step();
            }
            Err(e) => {
                stopped = Some(e.to_string());
                break;
            }
        }
    }
    client.close();
    Ok((r, stopped))
}
