//! `catheter diagnose-bench`: the diagnosis measured as a detector, on effects withheld from
//! the surrogate, over effect sizes and seeds.

use anyhow::{anyhow, bail, Context, Result};
use catheter_core::diagnose::{self, DiagnoseConfig, Diagnoser, Diagnosis, ReferenceFit};
use catheter_core::log::TrialLog;
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::{Effect, Effects, EFFECT_NAMES};
use catheter_core::surrogate::trial::{self, Context as ModelContext};
use catheter_core::surrogate::{weights, NetConfig, Surrogate};
use catheter_train::cpu_device;
use catheter_train::lstm::{self as train, Engine, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Measure the diagnosis as a detector of effects withheld from the surrogate.
///
/// Every case's magnitude is set by its effect size: the RMS displacement of the tracked tip
/// (per axis, as the RMSE is) that the effect causes over the bench's session of 50 test
/// trials, measured on the twin from the same commands with and without it. For every effect
/// of the catalogue, at each size of `--sizes-mm`, on `--seeds` seeds (other commands, protocol
/// test seeds 3, 4, ..., and another split of the trials, seeds 1, 2, ...): "real" logs from
/// the twin with the effect on, a surrogate that has not seen it (the shipped model; for
/// hysteresis one trained without it, made by the bench) and reference logs it is known to fit
/// (protocol test, seed 2, the effect off). Scored: is the effect the verdict (for the pairs:
/// both among the first three named), is its parameter within 25 %, how much of the gap (the
/// held-out MSE above the surrogate's own on the same commands without the effect) does it
/// remove. The false alarms: the null case (nothing withheld) on `--null-seeds` seeds, with the
/// shipped surrogate and with one trained from another seed. Run for the window surrogate and
/// the stateful one (`--surrogates`).
#[derive(clap::Args)]
pub struct Args {
    /// The window surrogate (trained on the nominal twin).
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_MODEL)]
    model: PathBuf,
    /// The stateful surrogate (`--context trial`, trained on the nominal twin).
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_TRIAL_MODEL)]
    trial_model: PathBuf,
    /// Which surrogates diagnose: window, trial, or both.
    #[arg(long, value_delimiter = ',', default_value = "window,trial")]
    surrogates: Vec<ModelContext>,
    /// Folder for the surrogates the bench trains (without hysteresis; another seed), made
    /// once and then reused.
    #[arg(long, value_name = "DIR", default_value = "out/diagnose-bench")]
    out: PathBuf,
    /// Effect sizes, mm RMS of the tip's displacement over the session.
    #[arg(long, value_delimiter = ',', default_value = "0.05,0.1,0.25,0.5,1.0")]
    sizes_mm: Vec<f64>,
    /// Seeds per effect and size.
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Seeds of the null cases.
    #[arg(long, default_value_t = 10)]
    null_seeds: usize,
    /// Latencies in whole sampling periods, each on every seed (the latency's sizes above fall
    /// below one period, where a lag is reported rather than a latency named).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    latency_periods: Vec<f64>,
    /// Give the diagnosis the rigs' servo speed (the twin's servos', as a rig's collect.json
    /// states it): a latency below one period is then fitted on slewing servos and must be
    /// named, its delay within 25 %; without it, reporting the lag is the right answer.
    #[arg(long)]
    known_servo_speed: bool,
    /// Size of each effect of the pairs, mm.
    #[arg(long, default_value_t = 0.5)]
    pair_size_mm: f64,
    /// Only these effects (default: the whole catalogue and the pairs).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Fine-tuning epochs of the hysteresis-free window surrogate.
    #[arg(long, default_value_t = 40)]
    epochs: usize,
    /// Write the cases, the curves and the confusion matrices as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write the detection curves as an SVG plot.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
}

/// The protocol test seed of the reference logs, and the first of the "real" logs.
const REFERENCE_SEED: u64 = 2;
const FIRST_REAL_SEED: u64 = 3;
/// The training seed of the null case's other surrogate.
const OTHER_TRAINING_SEED: u64 = 2;

/// The truth to compare a fitted parameter with: (key in the fit, value).
fn truth(e: &Effect) -> Vec<(&'static str, f64)> {
    match *e {
        Effect::Latency { steps } => vec![("steps", steps)],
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

/// The RMS displacement (mm per axis) between two runs of the same commands.
fn displacement_mm(with: &[(String, TrialLog)], without: &[(String, TrialLog)]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for ((_, a), (_, b)) in with.iter().zip(without) {
        for (p, q) in a.samples.iter().zip(&b.samples) {
            s += (p.x_mm - q.x_mm).powi(2) + (p.y_mm - q.y_mm).powi(2);
            n += 2;
        }
    }
    (s / n.max(1) as f64).sqrt()
}

/// One surrogate's set of models: the shipped one, one without hysteresis, one of another seed.
struct Models {
    context: ModelContext,
    shipped: Surrogate,
    free: Surrogate,
    other_seed: Surrogate,
}

fn save(path: &Path, m: &Surrogate, net_cfg: &NetConfig, context: ModelContext, provenance: Value) -> Result<()> {
    let bytes = weights::to_bytes(m, Some(net_cfg), &[("provenance", provenance.to_string()), (trial::META_KEY, context.to_string())]);
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Train (or reuse from `out`) a surrogate of `context` on the twin's train set with `effects`:
/// from `init` (fine-tuning, window models) or from scratch with `seed`.
fn bench_model(a: &Args, context: ModelContext, what: &str, effects: &Effects, seed: u64, init: Option<&Surrogate>) -> Result<Surrogate> {
    let path = a.out.join(format!("lstm_{context}_{what}.safetensors"));
    if path.exists() {
        println!("reusing {}", path.display());
        return Ok(crate::lstm::load_model_in(&path)?.0);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let logs = protocol::collect(ProtocolSet::Train, ProtocolSet::Train.default_trials(), 1, effects);
    let base = if context == ModelContext::Trial { TrainConfig::trial() } else { TrainConfig::default() };
    let max_epochs = if init.is_some() { a.epochs } else { base.max_epochs };
    let cfg = TrainConfig { max_epochs, engine: Engine::Fast, seed, ..base };
    let dropout = if context == ModelContext::Trial { 0.0 } else { NetConfig::default().dropout };
    let net_cfg = NetConfig { dropout, seed, ..NetConfig::default() };
    let bar = ProgressBar::new(max_epochs as u64).with_style(
        ProgressStyle::with_template(&format!("{context} surrogate, {what} [{{bar:25}}] {{pos}}/{{len}} epochs {{msg}} {{elapsed}}")).expect("template"),
    );
    let start = Instant::now();
    let on_epoch = |e: &train::EpochReport| {
        bar.set_message(format!("val {:.3} mm", e.val_rmse_mm));
        bar.inc(1);
    };
    let device = cpu_device().autodiff();
    let (m, report) = match (context, init) {
        (ModelContext::Window, Some(init)) => train::fine_tune(&logs, init, &net_cfg, &cfg, &device, on_epoch),
        (ModelContext::Window, None) => train::train(&logs, &net_cfg, &cfg, &device, on_epoch),
        (ModelContext::Trial, _) => train::train_trials(&logs, &net_cfg, &cfg, &device, on_epoch),
    }
    .map_err(|e| anyhow!(e))?;
    bar.finish_and_clear();
    let provenance = json!({
        "made_by": "catheter diagnose-bench",
        "fine_tuned_from": init.map(|_| if context == ModelContext::Trial { a.trial_model.display().to_string() } else { a.model.display().to_string() }),
        "data": format!("catheter collect --protocol train --seed 1 --effects {effects} (in memory)"),
        "train": cfg,
        "epochs": report.epochs,
        "best_epoch": report.best_epoch,
        "best_val_rmse_mm": report.best_val_rmse_mm,
        "wall_s": start.elapsed().as_secs_f64(),
    });
    save(&path, &m, &net_cfg, context, provenance)?;
    println!("trained {} in {:.0} s: validation RMSE {:.3} mm", path.display(), start.elapsed().as_secs_f64(), report.best_val_rmse_mm);
    Ok(m)
}

fn models(a: &Args, context: ModelContext) -> Result<Models> {
    let path = if context == ModelContext::Trial { &a.trial_model } else { &a.model };
    let (shipped, c) = crate::lstm::load_model_in(path)?;
    if c != context {
        bail!("{}: a {c} model, given as the {context} surrogate", path.display());
    }
    let init = (context == ModelContext::Window).then_some(&shipped);
    let free = bench_model(a, context, "no_hysteresis", &Effects::none(), 1, init)?;
    let other_seed = bench_model(a, context, &format!("seed{OTHER_TRAINING_SEED}"), &Effects::nominal(), OTHER_TRAINING_SEED, None)?;
    Ok(Models { context, shipped, free, other_seed })
}

/// The twin's logs the bench reads, collected once: the floors (the base effects on seed
/// `s`) and the reference logs.
#[derive(Default)]
struct Logs(BTreeMap<(String, u64), Vec<(String, TrialLog)>>);

impl Logs {
    fn get(&mut self, effects: &Effects, seed: u64) -> &[(String, TrialLog)] {
        self.0
            .entry((effects.to_string(), seed))
            .or_insert_with(|| protocol::collect_named(ProtocolSet::Test, ProtocolSet::Test.default_trials(), seed, effects))
    }
}

/// The base the withheld effects go on: the nominal twin, or none for hysteresis itself.
fn base_of(withheld: &[Effect]) -> Effects {
    if withheld.iter().any(|e| e.name() == "hysteresis") {
        Effects::none()
    } else {
        Effects::nominal()
    }
}

fn with(base: &Effects, withheld: &[Effect]) -> Effects {
    let mut e = base.clone();
    e.0.extend(withheld.iter().cloned());
    e
}

/// The magnitude of `name` that moves the tip by `target_mm` over the first seed's session: a
/// secant search on log magnitude against log size, from the default magnitude.
fn magnitude_for(name: &str, target_mm: f64, logs: &mut Logs) -> (Effect, f64) {
    let e0 = Effect::default_of(name).expect("catalogue");
    let base = base_of(std::slice::from_ref(&e0));
    let floor = logs.get(&base, FIRST_REAL_SEED).to_vec();
    let size = |m: f64| {
        let e = e0.scaled(m);
        let real = protocol::collect_named(ProtocolSet::Test, ProtocolSet::Test.default_trials(), FIRST_REAL_SEED, &with(&base, std::slice::from_ref(&e)));
        displacement_mm(&real, &floor)
    };
    let (mut m, mut s) = (1.0, size(1.0));
    let mut prev: Option<(f64, f64)> = None;
    for _ in 0..6 {
        if s > 0.0 && (s / target_mm - 1.0).abs() < 0.05 {
            break;
        }
        let p = match prev {
            Some((m0, s0)) if s0 > 0.0 && s > 0.0 && (m / m0).ln().abs() > 1e-9 => ((s / s0).ln() / (m / m0).ln()).clamp(0.3, 3.0),
            _ => 1.0,
        };
        let next = if s > 0.0 { m * (target_mm / s).powf(1.0 / p) } else { m * 4.0 };
        prev = Some((m, s));
        m = next;
        s = size(m);
    }
    (e0.scaled(m), s)
}

/// One case of the bench.
struct Case {
    withheld: Vec<Effect>,
    /// The effect size the magnitude was set for (mm), or `None` for the null cases.
    target_mm: Option<f64>,
    /// The index of the seed: real commands `FIRST_REAL_SEED + i`, split seed `1 + i`.
    seed: u64,
    /// The null case of the surrogate of another training seed.
    other_seed_model: bool,
    /// A latency case set in whole sampling periods rather than by size.
    periods: Option<f64>,
}

impl Case {
    fn label(&self) -> String {
        if self.withheld.is_empty() {
            if self.other_seed_model {
                "none (other training seed)".into()
            } else {
                "none".into()
            }
        } else {
            let l = self.withheld.iter().map(|e| e.name()).collect::<Vec<_>>().join("+");
            if self.periods.is_some() {
                format!("{l} (whole periods)")
            } else {
                l
            }
        }
    }
}

/// What one case found.
fn score(c: &Case, d: &Diagnosis, floor_rmse: f64, size_mm: f64) -> Value {
    let named_all: Vec<&str> = std::iter::once(d.verdict.as_str()).chain(d.further.iter().map(|e| e.name.as_str())).collect();
    let mut per_effect = Vec::new();
    for w in &c.withheld {
        // Its fit in the round that named it, else in the first round.
        let fit =
            d.further.iter().find(|e| e.name == w.name()).or_else(|| d.effects.iter().find(|e| e.name == w.name())).expect("every effect has a candidate");
        let rank = d.effects.iter().position(|e| e.name == w.name()).expect("ranked");
        let checks: Vec<(String, f64, f64)> =
            truth(w).into_iter().map(|(k, v)| (k.to_string(), fit.params.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN), v)).collect();
        // The largest relative error over the parameter's components.
        let param_err = checks
            .iter()
            .map(|(_, f, t)| ((f - t) / t).abs())
            .fold(None, |a: Option<f64>, e| Some(a.map_or(e, |a| a.max(if e.is_nan() { f64::INFINITY } else { e }))));
        let (before2, after2, floor2) = (d.baseline_rmse_mm.powi(2), fit.rmse_after_mm.powi(2), floor_rmse.powi(2));
        let gap_shrink = if before2 > floor2 { 1.0 - (after2 - floor2) / (before2 - floor2) } else { f64::NAN };
        per_effect.push(json!({
            "effect": w.to_string(),
            "rank": rank + 1,
            "passes": fit.passes,
            "params": fit.params,
            "truth": checks.iter().map(|(k, _, t)| (k.clone(), json!(t))).collect::<serde_json::Map<_, _>>(),
            "param_rel_error": param_err.filter(|e| e.is_finite()),
            "param_ok": param_err.map(|e| e <= 0.25),
            "shrink": fit.shrink,
            "trial_t": fit.trial_t,
            "trials_improved": fit.trials_improved,
            "gap_shrink": if gap_shrink.is_finite() { json!(gap_shrink) } else { Value::Null },
        }));
    }
    // Without the servo speed, a latency below one period is reported as a lag, not named:
    // that report is its right answer. With it, the latency is named as any effect.
    let sub_period_lag = d.sub_period_lag.is_some();
    let lag_reported = d.config.servo_speed_deg_s.is_none();
    // Found: a latency below one period reported as such (with no other cause named), any
    // other effect named.
    let found = |w: &Effect, among: &[&str]| match w {
        Effect::Latency { steps } if *steps < 1.0 && lag_reported => sub_period_lag,
        _ => among.contains(&w.name()),
    };
    let named = match c.withheld.as_slice() {
        [] => d.verdict == "none",
        [w @ Effect::Latency { steps }] if *steps < 1.0 && lag_reported => found(w, &[]) && d.verdict == diagnose::CANNOT_TELL,
        [w] => d.verdict == w.name(),
        // Both among the first three effects named, round after round.
        _ => c.withheld.iter().all(|w| found(w, &named_all[..named_all.len().min(3)])),
    };
    json!({
        "withheld": c.label(),
        "effects": c.withheld.iter().map(|e| e.to_string()).collect::<Vec<_>>(),
        "target_size_mm": c.target_mm,
        "size_mm": size_mm,
        "seed": c.seed,
        "real_seed": FIRST_REAL_SEED + c.seed,
        "split_seed": 1 + c.seed,
        "verdict": d.verdict,
        "sub_period_lag": sub_period_lag,
        "periods": c.periods,
        "verdict_trial_t": d.effects.iter().find(|e| e.name == d.verdict).map(|e| e.trial_t),
        "best": d.effects.first().map(|e| json!({"name": e.name, "score": e.score, "trial_t": e.trial_t, "trials_improved": e.trials_improved, "sign_p": e.sign_p})),
        "named_in_rounds": named_all,
        "params": d.verdict_params,
        "named": named,
        "withheld_fits": per_effect,
        "baseline_rmse_mm": d.baseline_rmse_mm,
        "floor_rmse_mm": floor_rmse,
    })
}

fn cases(a: &Args, magnitudes: &BTreeMap<(String, u64), Effect>) -> Vec<Case> {
    let mut out: Vec<Case> = Vec::new();
    for s in 0..a.null_seeds as u64 {
        out.push(Case { withheld: vec![], target_mm: None, seed: s, other_seed_model: false, periods: None });
        out.push(Case { withheld: vec![], target_mm: None, seed: s, other_seed_model: true, periods: None });
    }
    for ((name, size_um), e) in magnitudes {
        let _ = name;
        for s in 0..a.seeds as u64 {
            out.push(Case { withheld: vec![e.clone()], target_mm: Some(*size_um as f64 / 1000.0), seed: s, other_seed_model: false, periods: None });
        }
    }
    out
}

/// The effects this run covers.
fn effect_names(a: &Args) -> Result<Vec<&'static str>> {
    for n in &a.only {
        if !EFFECT_NAMES.contains(&n.as_str()) {
            bail!("--only: unknown effect '{n}' (known: {})", EFFECT_NAMES.join(", "));
        }
    }
    Ok(EFFECT_NAMES.iter().copied().filter(|n| a.only.is_empty() || a.only.iter().any(|o| o == n)).collect())
}

const PAIRS: [(&str, &str); 3] = [("latency", "camera_offset"), ("backlash", "camera_scale"), ("gain", "noise")];

pub fn run(a: Args) -> Result<ExitCode> {
    let start = Instant::now();
    if a.seeds == 0 || a.sizes_mm.is_empty() || a.sizes_mm.iter().any(|s| s.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)) {
        bail!("--seeds must be at least 1 and every --sizes-mm positive");
    }
    if a.latency_periods.iter().any(|p| !(*p >= 1.0 && p.fract() == 0.0)) {
        bail!("--latency-periods: whole periods of at least 1, got {:?}", a.latency_periods);
    }
    let names = effect_names(&a)?;
    let mut logs = Logs::default();
    // The magnitudes, keyed by (effect, size in um), from the first seed's session.
    let bar = ProgressBar::new((names.len() * a.sizes_mm.len()) as u64)
        .with_style(ProgressStyle::with_template("effect sizes [{bar:30}] {pos}/{len} {msg} {elapsed}").expect("template"));
    let mut magnitudes = BTreeMap::new();
    let mut size_table = String::new();
    for name in &names {
        let mut row = Vec::new();
        for &target in &a.sizes_mm {
            bar.set_message(format!("{name} at {target} mm"));
            let (e, got) = magnitude_for(name, target, &mut logs);
            row.push(format!("{e} ({got:.3} mm)"));
            magnitudes.insert((name.to_string(), (target * 1000.0).round() as u64), e);
            bar.inc(1);
        }
        size_table.push_str(&format!("| {name} | {} |\n", row.join(" | ")));
    }
    let mut pairs = Vec::new();
    if a.only.is_empty() {
        for (x, y) in PAIRS {
            let (ex, _) = magnitude_for(x, a.pair_size_mm, &mut logs);
            let (ey, _) = magnitude_for(y, a.pair_size_mm, &mut logs);
            pairs.push(vec![ex, ey]);
        }
    }
    bar.finish_and_clear();
    println!("magnitudes by effect size (the size measured on the first seed's session):\n");
    println!("| effect | {} |", a.sizes_mm.iter().map(|s| format!("{s} mm")).collect::<Vec<_>>().join(" | "));
    println!("|---|{}", "---|".repeat(a.sizes_mm.len()));
    print!("{size_table}");

    let mut all_cases = cases(&a, &magnitudes);
    for p in &pairs {
        for s in 0..a.seeds as u64 {
            all_cases.push(Case { withheld: p.clone(), target_mm: Some(a.pair_size_mm), seed: s, other_seed_model: false, periods: None });
        }
    }
    // The latency in whole periods too: named, with its delay within 25 %, is the goal there;
    // below one period (the sizes above) the report of a lag is.
    if names.contains(&"latency") {
        for &steps in &a.latency_periods {
            for s in 0..a.seeds as u64 {
                all_cases.push(Case { withheld: vec![Effect::Latency { steps }], target_mm: None, seed: s, other_seed_model: false, periods: Some(steps) });
            }
        }
    }
    let mut report = serde_json::Map::new();
    let mut summary = Vec::new();
    for &context in &a.surrogates {
        let m = models(&a, context)?;
        let speed = a.known_servo_speed.then(|| catheter_core::rig::RigParams::default().servo_speed_deg_s());
        let (rows, diag_s) = run_cases(&m, &all_cases, &mut logs, speed)?;
        let r = crate::diagnose_bench_report::summarise(&a.sizes_mm, &names, context, &rows);
        print!("{}", r.text);
        print!("{}", crate::diagnose_bench_report::whole_periods(&a.latency_periods, &rows));
        summary.push(format!("{context}: {}", r.headline));
        report.insert(
            context.to_string(),
            json!({"cases": rows, "curves": r.curves, "matrices": r.matrices, "false_alarms": r.false_alarms,
                   "own_rmse_mm": r.own_rmse_mm, "mean_diagnose_s": diag_s}),
        );
    }
    let total_s = start.elapsed().as_secs_f64();
    println!();
    for s in &summary {
        println!("{s}");
    }
    println!("{} cases per surrogate in {total_s:.0} s", all_cases.len());
    if let Some(p) = &a.plot {
        std::fs::write(p, crate::diagnose_bench_report::plot_svg(&a.sizes_mm, &report)).with_context(|| format!("writing {}", p.display()))?;
        println!("plot: {}", p.display());
    }
    if let Some(p) = &a.json {
        report.insert("sizes_mm".into(), json!(a.sizes_mm));
        report.insert("total_s".into(), json!(total_s));
        crate::write_json(p, &Value::Object(report))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Diagnose every case with one surrogate's models; the rows and the mean seconds per diagnosis.
fn run_cases(m: &Models, cases: &[Case], logs: &mut Logs, servo_speed_deg_s: Option<f64>) -> Result<(Vec<Value>, f64)> {
    let bar = ProgressBar::new(cases.len() as u64).with_style(
        ProgressStyle::with_template(&format!("{} surrogate [{{bar:30}}] {{pos}}/{{len}} {{msg}} {{elapsed}} (eta {{eta}})", m.context)).expect("template"),
    );
    // The reference fits, by (which model, split seed): each is fitted once.
    let mut references: BTreeMap<(&str, u64), ReferenceFit> = BTreeMap::new();
    let (mut rows, mut diag_s) = (Vec::new(), Vec::new());
    for c in cases {
        bar.set_message(format!("{} {}", c.label(), c.target_mm.map(|s| format!("{s} mm")).unwrap_or_default()));
        let base = base_of(&c.withheld);
        let (key, model) = if c.other_seed_model {
            ("other_seed", &m.other_seed)
        } else if base == Effects::none() {
            ("free", &m.free)
        } else {
            ("shipped", &m.shipped)
        };
        let cfg = DiagnoseConfig {
            seed: 1 + c.seed,
            context: m.context,
            servo_speed_deg_s,
            reference_servo_speed_deg_s: servo_speed_deg_s,
            ..DiagnoseConfig::default()
        };
        let real_seed = FIRST_REAL_SEED + c.seed;
        let real = protocol::collect_named(ProtocolSet::Test, ProtocolSet::Test.default_trials(), real_seed, &with(&base, &c.withheld));
        let floor = logs.get(&base, real_seed).to_vec();
        let size_mm = displacement_mm(&real, &floor);
        let t = Instant::now();
        let trials = diagnose::check_inputs(model, &real).map_err(|e| anyhow!(e))?;
        let mut d = match references.get(&(key, c.seed)) {
            Some(r) => Diagnoser::with_reference(model, trials, r),
            None => {
                let reference = diagnose::check_inputs(model, logs.get(&base, REFERENCE_SEED)).map_err(|e| anyhow!(e))?;
                Diagnoser::new(model, trials, Some(reference), cfg.clone())
            }
        };
        while d.step() {}
        if let Some(r) = d.reference_fit() {
            references.entry((key, c.seed)).or_insert(r);
        }
        let d = d.finish();
        diag_s.push(t.elapsed().as_secs_f64());
        let prior: Vec<_> = d.reference_correction.iter().map(|c| c.operator.clone()).collect();
        let floor_rmse = diagnose::held_rmse_mm(model, &floor, &cfg, prior);
        let mut row = score(c, &d, floor_rmse, size_mm);
        row["diagnose_s"] = json!(t.elapsed().as_secs_f64());
        rows.push(row);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((rows, diag_s.iter().sum::<f64>() / diag_s.len().max(1) as f64))
}
