//! `catheter diagnose`: where a surrogate's error on real logs lies, which unmodelled effect
//! causes it, and how far it shrinks once that effect is added.

use anyhow::{anyhow, bail, Context, Result};
use catheter_core::diagnose::data::Trial;
use catheter_core::diagnose::{self, DiagnoseConfig, Diagnoser, Diagnosis};
use catheter_core::surrogate::Surrogate;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Diagnose the sim-to-real gap of a surrogate on trial logs from a rig.
///
/// The residual (logged minus predicted) is broken down by what it depends on; then one
/// candidate per effect of the catalogue (latency, backlash, deadband, gain, offset per servo,
/// hysteresis, camera offset, scale, rotation and lens distortion about their own centre,
/// drift, noise) is fitted on half of the trials and judged on the other half, ranked by
/// held-out error with a penalty per parameter (BIC). The verdict names the winner and its
/// parameters, or `none` when no candidate beats the surrogate as it is. Then the grey box:
/// the surrogate fine-tuned with the winner in place, against the same fine-tuning without it.
///
/// Example: catheter collect --out real --protocol test --seed 2 --effects hysteresis,latency
///          catheter diagnose --model models/lstm.safetensors --real real --report gap.html
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inputs: Inputs,
    /// Fine-tuning epochs of the grey-box stage (the surrogate fine-tuned on the fitting
    /// trials with the verdict's operator in place, against the same without it); 0 skips it.
    #[arg(long, default_value_t = 30)]
    grey_box_epochs: usize,
    /// Write the diagnosis as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write a self-contained HTML report (inline SVG figures).
    #[arg(long, value_name = "FILE.html")]
    report: Option<PathBuf>,
}

/// What a diagnosis reads: the surrogate, the rig's logs, optional reference logs, and its
/// settings (shared by `diagnose` and `calibrate`).
#[derive(clap::Args)]
pub struct Inputs {
    /// Surrogate model file: the shipped stateful surrogate by default, which finds smaller
    /// effects than the paper's window model (`models/lstm.safetensors`) and runs faster
    /// (`catheter diagnose-bench`); a file's context and start say how it runs.
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_TRIAL_MODEL)]
    pub model: PathBuf,
    /// Folder of trial logs from the rig (the paper's CSV, one file per trial; at least 4).
    #[arg(long, value_name = "DIR")]
    pub real: PathBuf,
    /// Reference logs: trials of the rig the surrogate is known to fit (its own validation
    /// logs). The candidates are fitted there first; the best one that passes is what the
    /// surrogate lacks on its own rig, and it stays in place while the real logs are
    /// diagnosed (a deficit of the surrogate is not a difference between the rigs). Without
    /// them such a deficit reads as an effect.
    #[arg(long, value_name = "DIR")]
    pub sim: Option<PathBuf>,
    /// Seed of the split into fitting and held-out trials.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Focal length of the camera in plate mm, to express lens distortion as a normalised k1.
    #[arg(long, default_value_t = 83.0)]
    pub focal_mm: f64,
    /// Fit the latency on servos that slew at the rig's speed, so that one below a sampling
    /// period is named too (without, it is reported as a lag the surrogate's own cannot be
    /// told from): a speed in deg/s, or `recorded`: the one the --real folder's collect.json
    /// records (the twin's servos; a rig's from its bridge), else servos.speed_deg_s of
    /// --rig-params. Only where the --sim logs' collect.json records theirs too (their own lag
    /// is taken out first), or without --sim. Not the default: it costs the hysteresis
    /// (docs/diagnosis.md, "Latency, in whole periods and below one").
    #[arg(long, value_name = "DEG_PER_S|recorded", value_parser = speed_arg)]
    pub servo_speed_deg_s: Option<SpeedArg>,
    /// The rig's geometry (as catheter collect --rig-params), for its servo speed
    /// (`--servo-speed-deg-s recorded`).
    #[arg(long, value_name = "FILE", value_parser = crate::parse_rig_geometry)]
    pub rig_params: Option<catheter_core::rig::geometry::RigGeometry>,
}

impl Inputs {
    /// The diagnosis's settings.
    pub fn config(&self) -> DiagnoseConfig {
        DiagnoseConfig {
            seed: self.seed,
            focal_mm: self.focal_mm,
            // The record's speed includes the board's speed limit, which the geometry's does not.
            servo_speed_deg_s: self.servo_speed_deg_s.and_then(|a| match a {
                SpeedArg::Given(v) => Some(v),
                SpeedArg::Recorded => recorded_speed(&self.real).or_else(|| self.rig_params.as_ref().and_then(|g| g.servos.speed_deg_s)),
            }),
            reference_servo_speed_deg_s: self.sim.as_deref().and_then(recorded_speed),
            ..Default::default()
        }
    }
}

/// `--servo-speed-deg-s`: a speed, or the one the logs record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpeedArg {
    /// This speed, deg/s.
    Given(f64),
    /// The logs' record's (or the geometry's).
    Recorded,
}

fn speed_arg(s: &str) -> Result<SpeedArg, String> {
    match s.parse::<f64>() {
        _ if s == "recorded" => Ok(SpeedArg::Recorded),
        Ok(v) if v.is_finite() && v > 0.0 => Ok(SpeedArg::Given(v)),
        _ => Err(format!("{s}: a speed in deg/s (a positive number) or `recorded`")),
    }
}

/// The servo speed the `collect.json` of the logs in `dir` records, deg/s, if it does.
pub(crate) fn recorded_speed(dir: &Path) -> Option<f64> {
    let v = crate::subcommand::read_report::<catheter_wire::reports::CollectRecord>(&dir.join("collect.json")).ok()?.servo_speed_deg_s()?;
    (v.is_finite() && v > 0.0).then_some(v)
}

/// Read every trial log of `dir` with its file name, its angles checked against `ranges` (the
/// servo ranges of the rig the surrogate was trained for).
pub fn named_logs(dir: &Path, ranges: &catheter_core::log::ServoRanges) -> Result<Vec<(String, catheter_core::log::TrialLog)>> {
    let files = crate::check::csv_files(dir)?;
    if files.is_empty() {
        bail!("{} holds no .csv trial logs", dir.display());
    }
    files
        .iter()
        .map(|f| {
            let (log, _) = crate::check::read_log_lenient(f, ranges).map_err(|e| anyhow!(e))?;
            Ok((f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), log))
        })
        .collect()
}

/// Run a diagnosis with a progress bar, timing each stage.
/// A trial-context model (its file's `context`) is run from each trial's start, as its file's
/// `trial_start` says.
pub fn run_diagnosis(model_path: &Path, real: &Path, sim: Option<&Path>, cfg: DiagnoseConfig, grey_box_epochs: usize, quiet: bool) -> Result<Diagnosis> {
    let start = Instant::now();
    let (model, _, meta) = crate::lstm::load_model_with_meta(model_path)?;
    let cfg = cfg.for_model(&meta).map_err(|e| anyhow!("{}: {e}", model_path.display()))?;
    let ranges = model.scaling.servo_ranges();
    let logs = named_logs(real, &ranges)?;
    let trials = diagnose::check_inputs(&model, &logs).map_err(|e| anyhow!("{}: {e}", real.display()))?;
    let reference = match sim {
        Some(dir) => Some(diagnose::check_inputs(&model, &named_logs(dir, &ranges)?).map_err(|e| anyhow!("{}: {e}", dir.display()))?),
        None => None,
    };
    let read_s = start.elapsed().as_secs_f64();
    let mut out = diagnose_stages(&model, trials, reference, cfg.clone(), quiet);
    out.timings_s.insert(0, ("read model and logs".to_string(), read_s));
    let mut timings = std::mem::take(&mut out.timings_s);
    if grey_box_epochs > 0 {
        if !quiet {
            eprintln!("grey box: fine-tuning with and without the operator ...");
        }
        let t = Instant::now();
        out.grey_box = Some(catheter_train::grey_box::grey_box(&model, &logs, &out, &cfg, grey_box_epochs).map_err(|e| anyhow!(e))?);
        timings.push(("grey box (two fine-tunings)".to_string(), t.elapsed().as_secs_f64()));
    }
    timings.push(("total".to_string(), start.elapsed().as_secs_f64()));
    out.timings_s = timings;
    Ok(out)
}

/// The diagnosis's stages on `model` as it is (its calibration in place), with a progress
/// bar unless `quiet`; the stages' times in `timings_s`.
pub fn diagnose_stages(model: &Surrogate, trials: Vec<Trial>, reference: Option<Vec<Trial>>, cfg: DiagnoseConfig, quiet: bool) -> Diagnosis {
    let mut d = Diagnoser::new(model, trials, reference, cfg);
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(d.stages() as u64) };
    bar.set_style(ProgressStyle::with_template("diagnose [{bar:30}] {pos}/{len} {msg} {elapsed}").expect("template").progress_chars("=> "));
    let mut timings = Vec::new();
    while let Some(stage) = d.next_stage() {
        bar.set_message(stage.clone());
        let t = Instant::now();
        d.step();
        timings.push((stage, t.elapsed().as_secs_f64()));
        bar.inc(1);
    }
    let t = Instant::now();
    let mut out = d.finish();
    bar.finish_and_clear();
    timings.push(("judge on held-out trials, regions".to_string(), t.elapsed().as_secs_f64()));
    out.timings_s = timings;
    out
}

pub fn run(a: Args) -> Result<ExitCode> {
    let i = &a.inputs;
    let d = run_diagnosis(&i.model, &i.real, i.sim.as_deref(), i.config(), a.grey_box_epochs, false)?;
    print!("{}", diagnose::report::text(&d));
    if let Some(p) = &a.json {
        crate::write_json(p, &serde_json::to_value(&d)?)?;
    }
    if let Some(p) = &a.report {
        std::fs::write(p, diagnose::report::html(&d)).with_context(|| format!("writing {}", p.display()))?;
        println!("report: {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}
