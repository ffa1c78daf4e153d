//! `catheter train lstm`, `validate lstm`, `export lstm`, `import lstm`: the surrogate's life
//! cycle over `catheter_core::surrogate`.

use anyhow::{anyhow, bail, Context, Result};
use catheter_core::log::{ServoRanges, TrialLog};
use catheter_core::rig::effects::Effects;
use catheter_core::surrogate::grey_box::{self, PlayWidths};
use catheter_core::surrogate::lookup::Lookup;
use catheter_core::surrogate::metrics::{Accuracy, ErrorSplit};
use catheter_core::surrogate::trial::{self, Context as ModelContext};
use catheter_core::surrogate::{weights, NetConfig, Scaling, Surrogate};
use catheter_train::cpu_device;
use catheter_train::lstm::{self as train, Engine, LossSteps, TrainConfig};
use catheter_wire::reports::LstmTrainReport;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The shipped model (the paper's window LSTM).
pub const DEFAULT_MODEL: &str = "models/lstm.safetensors";

/// The shipped stateful model (`--context trial`): the diagnosis's default surrogate, since it
/// finds smaller effects than the window model (`catheter diagnose-bench`).
pub const DEFAULT_TRIAL_MODEL: &str = "models/lstm_trial.safetensors";

/// Train the paper's LSTM (2 x 64, dropout 0.2, dense 2) on a folder of trial logs.
///
/// Two contexts:
/// - `--context window` (the paper's): each prediction from the last 10 commands. Defaults:
///   batch 128 windows, Adam at lr 1e-3, ReduceLROnPlateau (factor 0.5, patience 10), early
///   stopping (patience 30, at most 300 epochs).
/// - `--context trial`: the state carried over a whole trial from its start, trained by
///   truncated back-propagation through time over chunks of `--chunk` steps. Defaults: batch
///   4 trials, chunks of 25 steps, lr 2e-3, no dropout, patience 40, at most 400 epochs.
///
/// Both keep the best weights on the validation loss of whole trials held out (15 %), never
/// windows of a training trial. The same data and seed give the same weights.
///
/// The data: a folder of trial logs in the paper's CSV (`timestamp,Servo1,Servo2,Servo3,X,Y`,
/// one file per trial, 10 Hz, as `catheter collect` or `bridge --record` writes them), at
/// least 2 trials (more than 7 for a 15 % validation split to hold one). Each trial should
/// start with the rig at rest at its first command, as the protocol does (the trial model
/// starts every trial from there). Few, short trials (ten of 20 s) and a servo that never moves
/// train: the inputs are scaled over the servos' ranges, not over the data, so a held servo is
/// a constant input. Another rig's servos: give their ranges with `--servo-ranges`; every
/// logged angle is checked against them, and the model keeps them.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Folder of trial logs (e.g. from `catheter collect`).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// Model file to write (safetensors, PyTorch names).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// What the model remembers: `window` (the paper's 10 steps) or `trial` (the whole trial).
    #[arg(long, default_value = "window", value_name = "window|trial")]
    context: ModelContext,
    /// With `--context trial`: steps per chunk of truncated back-propagation through time
    /// [default: 25].
    #[arg(long)]
    chunk: Option<usize>,
    /// Most epochs [default: 300, or 400 with --context trial].
    #[arg(long)]
    epochs: Option<usize>,
    /// Seed of the split, initial weights, batch order and dropout.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Windows per batch, or trials with --context trial [default: 128, or 4].
    #[arg(long)]
    batch: Option<usize>,
    /// Initial learning rate [default: 1e-3, or 2e-3 with --context trial].
    #[arg(long)]
    lr: Option<f64>,
    /// Early-stopping patience, epochs [default: 30, or 40 with --context trial].
    #[arg(long)]
    patience: Option<usize>,
    /// LSTM units per layer (the paper: 64).
    #[arg(long, default_value_t = 64)]
    hidden: usize,
    /// Dropout between the two LSTM layers while training [default: 0.2, the paper's, or 0
    /// with --context trial].
    #[arg(long)]
    dropout: Option<f64>,
    /// Window steps the loss is taken over: `all` (the paper's sequence-to-sequence loss) or
    /// `last` (only the last step, the prediction the environment and the tables use).
    #[arg(long, default_value = "all", value_name = "all|last")]
    loss: LossSteps,
    /// What computes the gradients: `fast` (plain-Rust back-propagation through time on two
    /// threads) or `burn` (burn's autodiff on the flex backend). Same network, loss, optimiser
    /// and schedule; fast is several times quicker (`catheter bench`).
    #[arg(long, default_value = "fast", value_name = "fast|burn")]
    engine: Engine,
    /// The servo ranges of the rig the logs come from, `LO:HI,LO:HI,LO:HI` (Servo1, Servo2,
    /// Servo3, deg); the inputs are scaled over them [default: the paper's rig,
    /// -175:85,5:265,0:88].
    #[arg(long, value_name = "RANGES", value_parser = ServoRanges::parse)]
    servo_ranges: Option<ServoRanges>,
    /// The grey-box surrogate: a play (backlash) on Servo1's and Servo3's commands feeding the
    /// network, kept in the model file and run by every consumer. `fit` chooses the widths on
    /// the training logs (the play with the memoryless table, two-fold cross-validation over
    /// 0-12 deg), or give them: `6,4` (deg, Servo1,Servo3).
    #[arg(long, value_name = "fit|W1,W3")]
    play: Option<PlayWidths>,
    /// With `--context trial`: how each trial's unknown starting state is set while training,
    /// kept in the model file for `validate` and `diagnose`: `warmup` (the first command held
    /// for 30 steps from a zero state) or `estimate` (of 25 short histories before the first
    /// command, the one the network being trained predicts the trial's first logged second
    /// best from, chosen again every 10 epochs; for logs cut from a longer session).
    #[arg(long, default_value = "warmup", value_name = "warmup|estimate")]
    trial_start: trial::Start,
    /// Keep the last epoch's weights (`last`) rather than the best on the held-out trials
    /// (`best`, the paper's); with few trials one held-out trial is a noisy judge.
    #[arg(long, default_value = "best", value_name = "best|last")]
    keep: Keep,
    /// Choose the model on the logs themselves (`--select` alone: the default grid): k-fold
    /// cross-validation (`--folds`) over a small grid, the table printed, the best trained on all the logs and saved with the
    /// table in its provenance. `default` is the grid of the docs (a stateful model; width
    /// 16 or 64, no play or a fitted one, the estimated or the anchored start, the last
    /// epoch kept); or give the axes, e.g.
    /// `hidden=16,64;play=none,fit;start=estimate,anchored;lr=2e-3,5e-3;epochs=400;keep=last`.
    /// The candidates are stateful models (`--context trial` and its defaults); flags given
    /// beside it (e.g. --seed, --batch) hold for every candidate.
    #[arg(long, value_name = "default|GRID", num_args = 0..=1, default_missing_value = "default", require_equals = false)]
    select: Option<crate::select::Grid>,
    /// Folds of `--select`: `sessions` (one per session the folder's record names, as
    /// `catheter convert` writes it; without one, 3 blocks) or a number of consecutive blocks
    /// of the logs in file order, each held out in turn.
    #[arg(long, default_value = "sessions", value_name = "sessions|K")]
    folds: crate::select::Folds,
    /// Also write the training report (hyperparameters, history, wall time) as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// The trial logs of `dir` and their files, in the same order, their angles checked against the
/// servo ranges of the rig (`ranges`); the first malformed file is an error naming file, line
/// and column (run `catheter check DIR` to see them all).
pub(crate) fn load_named_logs_in(dir: &Path, ranges: &ServoRanges) -> Result<(Vec<PathBuf>, Vec<TrialLog>)> {
    let files = crate::check::csv_files(dir)?;
    if files.is_empty() {
        bail!("{} holds no .csv trial logs", dir.display());
    }
    let logs = files.iter().map(|f| crate::check::read_log_in(f, ranges).map_err(|e| anyhow!(e))).collect::<Result<_>>()?;
    Ok((files, logs))
}

/// Which epoch's weights a training run keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Keep {
    /// The best on the held-out trials.
    Best,
    /// The last.
    Last,
}

/// What one training run needs, set from the flags: the schedule, the network and the plays.
#[derive(Clone, Debug)]
pub(crate) struct Plan {
    pub cfg: TrainConfig,
    pub net_cfg: NetConfig,
    pub play: Option<PlayWidths>,
}

/// The plan the flags `a` give for logs of a rig whose servos span `servo_ranges`.
fn plan(a: &TrainArgs, servo_ranges: ServoRanges) -> Result<Plan> {
    let base = match a.context {
        ModelContext::Window => TrainConfig::default(),
        ModelContext::Trial => TrainConfig::trial(),
    };
    if a.context == ModelContext::Trial && a.engine != Engine::Fast {
        bail!("--context trial trains on the fast engine only");
    }
    if a.context == ModelContext::Window && a.trial_start != trial::Start::Warmup {
        bail!("--trial-start is for --context trial (a window model starts every window from zeros)");
    }
    let cfg = TrainConfig {
        batch: a.batch.unwrap_or(base.batch),
        lr: a.lr.unwrap_or(base.lr),
        early_stop_patience: a.patience.unwrap_or(base.early_stop_patience),
        max_epochs: a.epochs.unwrap_or(base.max_epochs),
        seed: a.seed,
        loss: a.loss,
        engine: a.engine,
        chunk: a.chunk.unwrap_or(base.chunk),
        servo_ranges,
        trial_start: a.trial_start,
        keep_last: a.keep == Keep::Last,
        ..base
    };
    let dropout = a.dropout.unwrap_or(if a.context == ModelContext::Trial { 0.0 } else { NetConfig::default().dropout });
    if !(0.0..1.0).contains(&dropout) {
        bail!("--dropout {dropout} must be in [0, 1)");
    }
    let net_cfg = NetConfig { hidden: a.hidden, dropout, seed: a.seed, ..NetConfig::default() };
    Ok(Plan { cfg, net_cfg, play: a.play })
}

/// One model trained on `logs` as `plan` says (the grey box's plays chosen on `logs` first):
/// the model with its plays in place, the report, and the plays' widths (Servo1, Servo3).
pub(crate) fn train_model(
    logs: &[TrialLog],
    plan: &Plan,
    on_epoch: impl FnMut(&train::EpochReport),
) -> Result<(Surrogate, train::TrainReport, Option<[f64; 2]>)> {
    let play_deg = plan.play.map(|p| p.resolve(logs, &plan.cfg.servo_ranges));
    let chain = play_deg.map(|w| grey_box::play_chain_for(w, logs)).unwrap_or_default();
    let device = cpu_device().autodiff();
    let (mut model, report) = match plan.cfg.context {
        ModelContext::Window => train::train(&grey_box::through(&chain, logs), &plan.net_cfg, &plan.cfg, &device, on_epoch),
        ModelContext::Trial => train::train_trials_in(logs, &chain, &plan.net_cfg, &plan.cfg, &device, on_epoch),
    }
    .map_err(|e| anyhow!(e))?;
    model.calibration = chain;
    Ok((model, report, play_deg))
}

pub fn run_train(mut a: TrainArgs) -> Result<ExitCode> {
    if a.select.is_some() {
        // The grid's candidates are stateful models: their other settings from its defaults.
        a.context = ModelContext::Trial;
    }
    let servo_ranges = crate::model_set::servo_ranges_for(&a.data, a.servo_ranges)?;
    let (files, logs) = load_named_logs_in(&a.data, &servo_ranges)?;
    let samples: usize = logs.iter().map(|l| l.samples.len()).sum();
    let mut plan = plan(&a, servo_ranges)?;
    println!("training on {} trials, {samples} samples from {}", logs.len(), a.data.display());
    let selection = match &a.select {
        Some(grid) => {
            let sessions = crate::model_set::recorded_sessions(&a.data, &files)?;
            let sel = crate::select::run(&logs, sessions.as_deref(), &plan, grid, a.folds)?;
            plan = sel.best_plan(&plan);
            Some(sel)
        }
        None => None,
    };
    let bar = ProgressBar::new(plan.cfg.max_epochs as u64)
        .with_style(ProgressStyle::with_template("epoch {pos}/{len} [{bar:25}] {msg} {elapsed} (at most {eta} left)").expect("template").progress_chars("=> "));
    let start = Instant::now();
    // Without a terminal (CI logs, pipes) the bar is hidden: print every 10th epoch instead.
    let plain = bar.is_hidden();
    let on_epoch = |e: &train::EpochReport| {
        let msg = format!("train {:.2e} val {:.2e} ({:.3} mm) lr {:.1e}{}", e.train_loss, e.val_loss, e.val_rmse_mm, e.lr, if e.best { " *" } else { "" });
        if plain && (e.epoch == 1 || e.epoch.is_multiple_of(10)) {
            println!("epoch {:>3}: {msg}, {:.0} s", e.epoch, start.elapsed().as_secs_f64());
        }
        bar.set_message(msg);
        bar.inc(1);
    };
    let (model, report, play_deg) = train_model(&logs, &plan, on_epoch)?;
    if let Some(w) = play_deg {
        println!("grey box: plays of {} deg on Servo1 and {} deg on Servo3 before the network", w[0], w[1]);
    }
    bar.finish_and_clear();
    let wall_s = start.elapsed().as_secs_f64();
    let (cfg, net_cfg) = (&plan.cfg, &plan.net_cfg);
    let record = LstmTrainReport {
        data: a.data.display().to_string(),
        trials: logs.len(),
        samples,
        train: serde_json::to_value(cfg)?,
        net: serde_json::to_value(net_cfg)?,
        play_deg,
        epochs: report.epochs,
        best_epoch: report.best_epoch,
        best_val_rmse_mm: report.best_val_rmse_mm,
        stopped: report.stopped.clone(),
        wall_s,
        select: serde_json::to_value(&selection)?,
        history: serde_json::to_value(&report.history)?,
        train_windows: report.train_windows,
        val_windows: report.val_windows,
    };
    let provenance = record.provenance();
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut meta = vec![("provenance", provenance.to_string())];
    meta.extend(trial::meta_entries(cfg.context, cfg.trial_start));
    let bytes = weights::to_bytes(&model, Some(net_cfg), &meta);
    std::fs::write(&a.out, bytes).with_context(|| format!("writing {}", a.out.display()))?;
    let kept = if cfg.keep_last {
        format!("kept the last epoch; the best on validation, epoch {}", report.best_epoch)
    } else {
        format!("kept epoch {}", report.best_epoch)
    };
    println!(
        "{} epochs ({}) in {wall_s:.0} s; {kept}: validation RMSE {:.3} mm on {} held-out trials",
        report.epochs, report.stopped, report.best_val_rmse_mm, report.val_trials
    );
    println!("wrote {}", a.out.display());
    if let Some(p) = &a.json {
        crate::write_json(p, &serde_json::to_value(&record)?)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Read a model file and the context it declares.
pub fn load_model_in(path: &Path) -> Result<(Surrogate, ModelContext)> {
    let (m, context, _) = load_model_with_meta(path)?;
    Ok((m, context))
}

/// [`load_model_in`] with the file's metadata (its provenance, for one).
pub fn load_model_with_meta(path: &Path) -> Result<(Surrogate, ModelContext, weights::FileMeta)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (m, meta) = weights::from_bytes(&bytes, None).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let context = trial::context_of(&meta).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok((m, context, meta))
}

/// Validate a model on trial logs: the paper's tables I-III in mm, and the hysteresis test.
///
/// Each sample is predicted as the model's context says (the file records it): a window model
/// from the last 10 commands ending at it (zero padded at a trial's start), as the paper's
/// environment runs it; a trial model sample by sample from the trial's start, and its first
/// second (where its state is still settling) is also reported apart. The hysteresis test runs
/// the paper's three approaches to (-45, 135, 40) deg on the model and on ten runs of the twin
/// (scored against their mean: tracker noise and frame phase are not the model's to predict). Give it
/// logs the model was not trained on (e.g. `catheter collect --protocol test --seed 2`).
#[derive(clap::Args)]
pub struct ValidateArgs {
    /// Model file.
    #[arg(long, value_name = "FILE", default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// Folder of trial logs to validate on.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// The twin's effects for the hysteresis test (as `catheter collect --effects`).
    #[arg(long, default_value = "nominal", value_parser = Effects::parse)]
    effects: Effects,
    /// Seed of the first of the hysteresis test's twins (the next runs take the next seeds).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also write every sample's prediction as CSV (trial file, time, commands, measured and
    /// predicted position, Euclidean error), to plot where the error lies.
    #[arg(long, value_name = "FILE")]
    residuals: Option<PathBuf>,
    /// A trial model's unknown starting state: `warmup` (the first command held for 30 steps
    /// from a zero state) or `estimate` (a short history before it fitted to each trial's logged
    /// positions over its first second, which is then reported apart) [default: the one the
    /// model file was trained with, `trial_start`, else warmup].
    #[arg(long, value_name = "warmup|estimate")]
    trial_start: Option<trial::Start>,
    /// The training logs the lookup baselines are built from (the mean tip seen at each 2 deg
    /// cell of the commands, memoryless and by the servos' directions of motion), printed
    /// beside the model on the same samples. By default the logs the model file says it was
    /// trained on, when they are there.
    #[arg(long, value_name = "DIR")]
    train_data: Option<PathBuf>,
}

/// The baselines on `logs`, from the training logs in `dir`.
struct Baselines {
    plain: Accuracy,
    by_direction: Accuracy,
    /// The play operator's, and its widths (Servo1, Servo3), deg.
    play: (Accuracy, [f64; 2]),
    /// With an anchored model: the table by direction, each trial shifted by its misfit over
    /// its first second as the model is ([`trial::anchored`]).
    by_direction_anchored: Option<Accuracy>,
}

/// The lookup baselines on `logs`, from the training logs in `dir`: memoryless, by direction,
/// and through a play operator per servo.
fn baselines(dir: &Path, model: &Surrogate, logs: &[TrialLog], real: &[[f64; 2]], start: trial::Start) -> Result<Baselines> {
    let ranges = model.scaling.servo_ranges();
    let (_, train) = load_named_logs_in(dir, &ranges)?;
    let table = Lookup::fit_in(&train, &ranges);
    let of = |by_direction: bool| Accuracy::of(&table.predict_logs(logs, by_direction), real);
    let play = catheter_core::surrogate::lookup::PlayLookup::fit_in(&train, &ranges);
    let by_direction_anchored = (start == trial::Start::Anchored).then(|| {
        let shifted: Vec<[f64; 2]> = logs
            .iter()
            .flat_map(|l| {
                let y: Vec<[f64; 2]> = l.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect();
                let t: Vec<f64> = l.samples.iter().map(|s| s.t_s).collect();
                trial::anchored(table.predict_logs(std::slice::from_ref(l), true), &y, trial::estimate_samples(&t))
            })
            .collect();
        Accuracy::of(&shifted, real)
    });
    Ok(Baselines { plain: of(false), by_direction: of(true), play: (Accuracy::of(&play.predict_logs(logs), real), play.widths_deg), by_direction_anchored })
}

/// Predict every sample of `logs` as `context` runs the model (a trial model's start as
/// `start` sets it); (predictions, measurements).
pub fn predict_logs_in(model: &Surrogate, context: ModelContext, start: trial::Start, logs: &[TrialLog]) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let real = logs.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm])).collect();
    (model.predict_logs_from(context, start, logs), real)
}

/// One CSV row per sample: `trial,t_s,Servo1,Servo2,Servo3,X,Y,pred_X,pred_Y,error_mm`.
fn write_residuals(path: &Path, files: &[PathBuf], logs: &[TrialLog], pred: &[[f64; 2]]) -> Result<()> {
    use std::fmt::Write as _;
    let mut out = String::from("trial,t_s,Servo1,Servo2,Servo3,X,Y,pred_X,pred_Y,error_mm\n");
    let rows = logs.iter().zip(files).flat_map(|(l, f)| l.samples.iter().map(move |s| (f, s)));
    for ((f, s), p) in rows.zip(pred) {
        let name = f.file_name().map(|n| n.to_string_lossy()).unwrap_or_default();
        let e = (s.x_mm - p[0]).hypot(s.y_mm - p[1]);
        writeln!(
            out,
            "{name},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.4}",
            s.t_s, s.servo1_deg, s.servo2_deg, s.servo3_deg, s.x_mm, s.y_mm, p[0], p[1], e
        )?;
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

pub fn run_validate(a: ValidateArgs) -> Result<ExitCode> {
    let (model, context, meta) = load_model_with_meta(&a.model)?;
    // Logged angles are checked against the ranges of the rig the model was trained for.
    let (files, logs) = load_named_logs_in(&a.data, &model.scaling.servo_ranges())?;
    let trial_start = match a.trial_start {
        Some(s) => s,
        None => trial::start_of(&meta).map_err(|e| anyhow!("{}: {e}", a.model.display()))?,
    };
    let (pred, real) = predict_logs_in(&model, context, trial_start, &logs);
    let acc = Accuracy::of(&pred, &real);
    // The first second of each trial apart (a trial model's state is still settling there).
    let first_s: Vec<bool> = logs.iter().flat_map(|l| (0..l.samples.len()).map(|k| k < 10)).collect();
    let pick = |first: bool| -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        pred.iter().zip(&real).zip(&first_s).filter(|(_, f)| **f == first).map(|((p, r), _)| (*p, *r)).unzip()
    };
    let (acc_first, acc_rest) = {
        let (p1, r1) = pick(true);
        let (p2, r2) = pick(false);
        (Accuracy::of(&p1, &r1), Accuracy::of(&p2, &r2))
    };
    let split = ErrorSplit::of(&pred, &logs);
    let recorded =
        meta.entries.get("provenance").and_then(|p| serde_json::from_str::<serde_json::Value>(p).ok()).and_then(|p| p["data"].as_str().map(PathBuf::from));
    let train_dir = a.train_data.clone().or(recorded.filter(|d| d.is_dir()));
    let lookups = train_dir.as_deref().map(|d| baselines(d, &model, &logs, &real, trial_start).map(|b| (d.to_path_buf(), b))).transpose()?;
    if let Some(p) = &a.residuals {
        write_residuals(p, &files, &logs, &pred)?;
    }
    // The hysteresis test compares the model with runs of the paper's rig's twin: it applies to
    // a model of that rig validated on the twin's logs, not to a rig's.
    let not_twin = not_the_twins(&a.data, &model);
    let own_rig = not_twin.is_none();
    let hyst = if own_rig { catheter_core::surrogate::hysteresis_test_in(&model, context, &a.effects, a.seed) } else { Vec::new() };
    let started = if context == ModelContext::Trial { format!(", {trial_start} start") } else { String::new() };
    println!("{} ({context} context{started}) on {} trials, {} samples of {}", a.model.display(), logs.len(), acc.samples, a.data.display());
    if !model.calibration.is_empty() {
        println!("operators in place around the network: {}", model.calibration.names.join(", "));
    }
    // The page's shadow of the same rows shows the same fingerprint.
    let pred_fingerprint = format!("{:016x}", catheter_core::surrogate::shadow::fingerprint(&pred));
    println!("prediction fingerprint {pred_fingerprint} (every sample's predicted X and Y, trial by trial in file-name order)");
    println!();
    println!("Table I: prediction error after inverse scaling      overall      X        Y   (paper: overall/X/Y)");
    println!(
        "  RMSE [mm]                                          {:7.3}  {:7.3}  {:7.3}   (0.42 / 0.38 / 0.45)",
        acc.rmse_mm.overall, acc.rmse_mm.x, acc.rmse_mm.y
    );
    println!(
        "  MAE  [mm]                                          {:7.3}  {:7.3}  {:7.3}   (0.31 / 0.28 / 0.33)",
        acc.mae_mm.overall, acc.mae_mm.x, acc.mae_mm.y
    );
    println!();
    println!("Table II: coverage within Euclidean error bands                (paper)");
    println!("  <= 1 mm                                           {:7.1} %       (92.3 %)", 100.0 * acc.coverage.le_1mm);
    println!("  <= 2 mm                                           {:7.1} %       (98.7 %)", 100.0 * acc.coverage.le_2mm);
    println!("  <= 3 mm                                           {:7.1} %       (99.8 %)", 100.0 * acc.coverage.le_3mm);
    // The bar's maximum is read on a set whose samples are each the mean of repeated runs
    // (`collect --repeats`): one run's frame phase and tracker noise are in no command.
    let repeats = collect_repeats(&a.data);
    let of_what =
        if repeats > 1 { format!("  each sample the mean of {repeats} runs") } else { "  one run (the bar reads it on `collect --repeats 10`)".to_string() };
    println!("  max |error| [mm]                                  {:7.2}         (3.84){of_what}", acc.max_abs_error_mm);
    println!();
    match &lookups {
        Some((dir, b)) => {
            let (plain, by_dir, (play, w)) = (&b.plain, &b.by_direction, &b.play);
            println!("Against lookup tables of {} (the same samples)     RMSE [mm]   <= 1 mm", dir.display());
            println!("  this model                                         {:7.3}     {:6.1} %", acc.rmse_mm.overall, 100.0 * acc.coverage.le_1mm);
            println!("  lookup, memoryless                                 {:7.3}     {:6.1} %", plain.rmse_mm.overall, 100.0 * plain.coverage.le_1mm);
            println!("  lookup by direction of motion                      {:7.3}     {:6.1} %", by_dir.rmse_mm.overall, 100.0 * by_dir.coverage.le_1mm);
            println!(
                "  lookup through a play per servo ({:.0}, {:.0} deg)       {:7.3}     {:6.1} %",
                w[0],
                w[1],
                play.rmse_mm.overall,
                100.0 * play.coverage.le_1mm
            );
            if let Some(an) = &b.by_direction_anchored {
                println!("  lookup by direction, anchored as the model is      {:7.3}     {:6.1} %", an.rmse_mm.overall, 100.0 * an.coverage.le_1mm);
            }
        }
        None => println!("Lookup baselines: skipped (the model's training logs are not here: give --train-data DIR)"),
    }
    println!();
    println!("Where the error lies                                 samples     RMSE [mm]");
    println!("  window of 10 equal commands (held)                 {:7}     {:7.3}", split.held_samples, split.held_rmse_mm);
    println!("  other samples (moving)                             {:7}     {:7.3}", split.moving_samples, split.moving_rmse_mm);
    println!("  worst 1 % of samples: {:.1} % of the squared error", 100.0 * split.worst_1pct_share);
    println!("  first second of each trial                         {:7}     {:7.3}", acc_first.samples, acc_first.rmse_mm.overall);
    println!("  after it                                           {:7}     {:7.3}", acc_rest.samples, acc_rest.rmse_mm.overall);
    println!();
    println!("Table III: real vs predicted, first 5 steps of {}", a.data.display());
    println!("  t [s]   real X   real Y   pred X   pred Y");
    if let Some(first) = logs.first() {
        for (k, s) in first.samples.iter().take(5).enumerate() {
            println!("  {:5.1}  {:7.2}  {:7.2}  {:7.2}  {:7.2}", s.t_s - first.samples[0].t_s, s.x_mm, s.y_mm, pred[k][0], pred[k][1]);
        }
    }
    println!();
    if own_rig {
        println!(
            "Hysteresis test: (-45, 135, 40) deg by three paths, twin ({}, mean of {} runs from seed {}) vs model",
            a.effects,
            catheter_core::surrogate::HYSTERESIS_RUNS,
            a.seed
        );
        println!("  path              real X   real Y  (runs within)  pred X   pred Y   error [mm]");
        for h in &hyst {
            println!(
                "  {:<16} {:7.2}  {:7.2}   ({:5.3} mm)    {:7.2}  {:7.2}   {:7.3}",
                h.path, h.real_mm[0], h.real_mm[1], h.real_spread_mm, h.pred_mm[0], h.pred_mm[1], h.error_mm
            );
        }
    } else if let Some(why) = &not_twin {
        println!("Hysteresis test: does not apply: {why}; it compares the model with the paper's rig's twin");
    }
    if let Some(p) = &a.json {
        let mut v = serde_json::to_value(&acc)?;
        v["hysteresis"] = serde_json::to_value(&hyst)?;
        v["error_split"] = serde_json::to_value(&split)?;
        v["context"] = context.to_string().into();
        v["trial_start"] = serde_json::to_value(trial_start)?;
        v["operators"] = serde_json::to_value(&model.calibration.names)?;
        v["first_second"] = serde_json::to_value(&acc_first)?;
        v["after_first_second"] = serde_json::to_value(&acc_rest)?;
        v["model"] = a.model.display().to_string().into();
        v["prediction_fingerprint"] = pred_fingerprint.into();
        v["data"] = a.data.display().to_string().into();
        v["repeats"] = repeats.into();
        if let Some((dir, b)) = &lookups {
            v["baselines"] = serde_json::json!({
                "train_data": dir.display().to_string(),
                "lookup": b.plain,
                "lookup_by_direction": b.by_direction,
                "play_lookup": b.play.0,
                "play_widths_deg": b.play.1,
                "lookup_by_direction_anchored": b.by_direction_anchored,
            });
        }
        crate::write_json(p, &v)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Why the hysteresis test does not apply to `model` on the logs in `dir`, or `None` where it
/// does: a model of the paper's rig on logs `catheter collect` made on the twin (its
/// `collect.json` names no other plant).
fn not_the_twins(dir: &Path, model: &Surrogate) -> Option<String> {
    if !model.scaling.servo_ranges().is_rig() {
        return Some(format!("the model is for another rig's servo ranges ({})", model.scaling.servo_ranges()));
    }
    match collect_record(dir) {
        None => Some(format!("{} holds no collect.json of the twin's (a rig's or another lab's logs)", dir.display())),
        Some(r) if r.get("plant").is_some_and(|p| p != "twin") => Some(format!("{}'s logs come from a rig ({})", dir.display(), r["plant"])),
        Some(_) => None,
    }
}

/// How many runs of the twin each sample of the logs in `dir` is the mean of, as the folder's
/// `collect.json` records (`catheter collect --repeats`); 1 without that record.
fn collect_repeats(dir: &Path) -> u64 {
    collect_record(dir).and_then(|r| r["repeats"].as_u64()).unwrap_or(1).max(1)
}

/// The folder's `collect.json`, where it has a readable one.
fn collect_record(dir: &Path) -> Option<serde_json::Value> {
    crate::subcommand::read_json(&dir.join("collect.json")).ok()
}

/// Write a model's weights for PyTorch: `nn.LSTM(3, 64, num_layers=2, batch_first=True)`
/// then `nn.Linear(64, 2)`, names `lstm.weight_ih_l0` ... `fc.bias`, gate order i, f, g, o,
/// with the scaling (`scaling`, JSON) and the context (`context`: `window` runs it on 10-step
/// windows from a zero state, `trial` over a whole trial from its start, after holding the
/// first command for 30 steps) as metadata. In PyTorch:
/// `sd = safetensors.torch.load_file(FILE); lstm.load_state_dict({k[5:]: v for k, v in sd.items() if k.startswith("lstm.")})`.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// Model file.
    #[arg(long, value_name = "FILE", default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// safetensors file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

pub fn run_export(a: ExportArgs) -> Result<ExitCode> {
    let (model, context, meta) = load_model_with_meta(&a.model)?;
    let start = trial::start_of(&meta).map_err(|e| anyhow!("{}: {e}", a.model.display()))?;
    std::fs::write(&a.out, weights::to_bytes(&model, None, &trial::meta_entries(context, start))).with_context(|| format!("writing {}", a.out.display()))?;
    println!("wrote {} (PyTorch names, gate order i,f,g,o; scaling and context ({context}) in metadata)", a.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Read a PyTorch-made safetensors file (names as `catheter export lstm` writes them) into a
/// model file the CLI and the page use. The scaling comes from its metadata or from --scaling;
/// the context from its metadata (`context`, `window` if absent) or from --context.
#[derive(clap::Args)]
pub struct ImportArgs {
    /// safetensors file with `lstm.*` and `fc.*` tensors.
    #[arg(long = "in", value_name = "FILE")]
    input: PathBuf,
    /// JSON with input_min_deg, input_max_deg, output_min_mm, output_max_mm (if the file's
    /// metadata has no `scaling`).
    #[arg(long, value_name = "FILE")]
    scaling: Option<PathBuf>,
    /// Model file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// How the model is run, if the file does not say: `window` or `trial`.
    #[arg(long, value_name = "window|trial")]
    context: Option<ModelContext>,
}

pub fn run_import(a: ImportArgs) -> Result<ExitCode> {
    let bytes = std::fs::read(&a.input).with_context(|| format!("reading {}", a.input.display()))?;
    let scaling: Option<Scaling> = match &a.scaling {
        Some(p) => {
            let t = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(serde_json::from_str(&t).with_context(|| format!("{}: not a scaling JSON", p.display()))?)
        }
        None => None,
    };
    let (model, meta) = weights::from_bytes(&bytes, scaling).map_err(|e| anyhow!("{}: {e}", a.input.display()))?;
    let context = match a.context {
        Some(c) => c,
        None => trial::context_of(&meta).map_err(|e| anyhow!("{}: {e}", a.input.display()))?,
    };
    let start = trial::start_of(&meta).map_err(|e| anyhow!("{}: {e}", a.input.display()))?;
    let src = serde_json::json!({"imported_from": a.input.display().to_string()}).to_string();
    let mut entries = vec![("provenance", src)];
    entries.extend(trial::meta_entries(context, start));
    std::fs::write(&a.out, weights::to_bytes(&model, None, &entries)).with_context(|| format!("writing {}", a.out.display()))?;
    println!("imported {} ({} units per layer) into {}", a.input.display(), model.hidden(), a.out.display());
    Ok(ExitCode::SUCCESS)
}
