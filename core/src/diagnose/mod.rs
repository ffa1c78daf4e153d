//! The sim-to-real gap diagnosis: where the surrogate's error on real logs lies, which
//! unmodelled effect causes it, and how far it shrinks once that effect is added.
//!
//! Inputs are a surrogate and trial logs, nothing else, so the candidates are generic
//! operators fitted to the data ([`operators`]), never the twin's code:
//! 1. **Where** ([`regions`]): the residual (logged minus predicted) broken down by Servo1
//!    angle, Servo3, direction and speed of Servo1, held against moving commands, time since
//!    the last reversal and since the trial's start, the workspace cell; its lag correlation
//!    with the commands' motion and its spectrum.
//! 2. **Which** ([`fit`]): one candidate per effect of the catalogue, fitted on a split of the
//!    trials and judged on the others by `n ln(MSE) + k ln(n)` (BIC: `k` the fitted
//!    parameters, `n` the held-out samples over the residual's integrated autocorrelation
//!    time, since neighbouring samples' errors are not independent). The verdict is the best
//!    candidate, or `none` when none beats the surrogate as it is by [`STRONG_EVIDENCE`]. With
//!    reference logs (the surrogate's own rig) the candidates are first fitted there, and the
//!    best one that passes (what the surrogate lacks on its own rig) stays in place while the
//!    real logs are diagnosed: a deficit of the surrogate is not a difference between rigs.
//! 3. **How far**: the held-out RMSE before and after, overall and per region; natively, a
//!    second stage fine-tunes the surrogate with the verdict's operator in place (grey box,
//!    `catheter_train::grey_box`).

pub mod data;
pub mod fit;
pub mod job;
pub mod randomize;
pub mod regions;
pub mod report;

use serde::Serialize;

use crate::log::TrialLog;
use crate::rig::effects::{ServoId, EFFECT_NAMES};
use crate::rng::Rng;
use crate::surrogate::trial::{Context as ModelContext, Start};
use crate::surrogate::{calibration, operators};
use crate::surrogate::{Surrogate, WINDOW};
use data::{Predictor, Trial};
use fit::{CommandKind, Context, Operator};
use operators::PositionKind;
pub use regions::Region;

/// Settings of a diagnosis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DiagnoseConfig {
    /// Seed of the split of trials into fitting and held-out ones.
    pub seed: u64,
    /// Share of the trials held out to judge the candidates.
    pub held_fraction: f64,
    /// Focal length of the camera in plate mm, to express the distortion as a normalised `k1`.
    pub focal_mm: f64,
    /// Play half-widths of the Prandtl-Ishlinskii hysteresis operator (on the servo where it
    /// fits best), deg.
    pub hysteresis_thresholds_deg: Vec<f64>,
    /// Most effects named: after each round the winner stays in place and the candidates are
    /// fitted again on what is left (forward selection), until none passes.
    pub rounds: usize,
    /// How the surrogate predicts a trial: the paper's window, or the stateful model from the
    /// trial's start (the model file's `context`; not written for a window model).
    #[serde(skip_serializing_if = "is_window")]
    pub context: ModelContext,
    /// How a trial model's run starts (the model file's `trial_start`): the warm-up, or a
    /// history fitted to each trial's first logged second, chosen once on the surrogate's own
    /// prediction and kept while the operators are fitted (not written for the warm-up).
    #[serde(skip_serializing_if = "is_warmup")]
    pub start: Start,
    /// The surrogate's own error on its own rig, mm (its file's validation RMSE): where nothing
    /// else vouches for an effect (no reference logs, or held-out trials too few for the sign
    /// test), one that removes less of the squared error than that could be the surrogate's
    /// own deficit, and the verdict says it cannot tell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub own_rmse_mm: Option<f64>,
    /// The rig's servo speed, deg/s, where it is given (`catheter diagnose
    /// --servo-speed-deg-s`: a speed, or the one its `collect.json` records): the latency is
    /// then fitted on servos that slew at that speed and is named below one period too;
    /// without it, a latency below one period is only reported ([`Diagnosis::sub_period_lag`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub servo_speed_deg_s: Option<f64>,
    /// The servo speed of the reference logs' rig, deg/s, where it is known: their latency
    /// (the surrogate's own lag, the correction) is then fitted on servos that slew at it.
    /// Known for the rig and not for its reference, the surrogate's own lag is left to the
    /// rig's latency to take up.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference_servo_speed_deg_s: Option<f64>,
}

fn is_window(c: &ModelContext) -> bool {
    *c == ModelContext::Window
}

fn is_warmup(s: &Start) -> bool {
    *s == Start::Warmup
}

impl Default for DiagnoseConfig {
    fn default() -> Self {
        DiagnoseConfig {
            seed: 1,
            held_fraction: 0.5,
            focal_mm: 83.0,
            hysteresis_thresholds_deg: vec![1.0, 2.0, 4.0, 8.0],
            rounds: 3,
            context: ModelContext::Window,
            start: Start::Warmup,
            own_rmse_mm: None,
            servo_speed_deg_s: None,
            reference_servo_speed_deg_s: None,
        }
    }
}

impl DiagnoseConfig {
    /// This configuration for the model file whose metadata is `meta`: its context and start
    /// as the file says, and the file's own validation RMSE (the bar an effect must clear to
    /// be told from the surrogate's own deficit where nothing else tells them apart) unless one
    /// is set.
    pub fn for_model(self, meta: &crate::surrogate::weights::FileMeta) -> Result<DiagnoseConfig, crate::model_file::ModelFileError> {
        let own_rmse_mm = self.own_rmse_mm.or(meta.own_rmse_mm());
        Ok(DiagnoseConfig { context: crate::surrogate::trial::context_of(meta)?, start: crate::surrogate::trial::start_of(meta)?, own_rmse_mm, ..self })
    }
}

/// The verdict when the best candidate may be the surrogate's own deficit (no reference logs),
/// or is a lag below one period.
pub const CANNOT_TELL: &str = "cannot_tell";

/// A latency fitted below this many sampling periods is reported as a lag below one period
/// rather than named ([`Diagnosis::cannot_tell`]); whole-period latencies are fitted within 25 %.
pub const SUB_PERIOD_STEPS: f64 = 0.75;

/// The share of the held-out error a lag below one period removes before it is reported when
/// the sign test does not pass it.
pub const SUB_PERIOD_SHRINK: f64 = 0.1;

/// Whether `e` is a latency below one period ([`SUB_PERIOD_STEPS`]) on servos of unknown speed
/// (with the speed known it is fitted on slewing servos and named).
fn sub_period(e: &EffectFit) -> bool {
    let slewed = matches!(e.operator, Operator::Command { speed_deg_s: Some(_), .. });
    e.name == "latency" && !slewed && e.params.get("steps").and_then(serde_json::Value::as_f64).is_some_and(|s| s < SUB_PERIOD_STEPS)
}

/// Fewest trials a diagnosis accepts: two to fit and two to judge.
pub const MIN_TRIALS: usize = 4;

/// One candidate effect, fitted and judged.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EffectFit {
    /// Catalogue name.
    pub name: String,
    /// Fitted parameters (units in the names).
    pub params: serde_json::Map<String, serde_json::Value>,
    /// Number of fitted parameters.
    pub k: usize,
    /// Held-out RMSE with the operator in place, mm.
    pub rmse_after_mm: f64,
    /// `1 - after / before` on the held-out trials.
    pub shrink: f64,
    /// The BIC-like score relative to the surrogate as it is (negative: better).
    pub score: f64,
    /// The t statistic of its per-trial improvement over the held-out trials.
    pub trial_t: f64,
    /// The share of the held-out trials it changes whose error it lowers.
    pub trials_improved: f64,
    /// The sign test's p-value of that share ([`SIGN_TEST_P`]).
    pub sign_p: f64,
    /// Whether it qualifies as the verdict: score below `-STRONG_EVIDENCE`, and enough of the
    /// held-out trials improved that the sign test passes at [`SIGN_TEST_P`].
    pub passes: bool,
    /// The fitted operator.
    #[serde(skip)]
    pub operator: Operator,
}

/// The diagnosis, serialised with stable JSON keys (`catheter diagnose --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnosis {
    /// RMSE of the surrogate on the held-out trials, mm.
    pub baseline_rmse_mm: f64,
    /// RMSE over every trial, mm.
    pub all_trials_rmse_mm: f64,
    /// With reference logs: the surrogate's held-out RMSE on them, mm.
    pub reference_rmse_mm: Option<f64>,
    /// With reference logs: what the surrogate lacks on its own rig (the best candidate that
    /// passes there), kept in place while the real logs are diagnosed; `None` if nothing passed.
    pub reference_correction: Option<EffectFit>,
    /// Regions, ranked by their share of the squared error (every trial).
    pub regions: Vec<Region>,
    /// The candidates, best first.
    pub effects: Vec<EffectFit>,
    /// The winner's name, `none`, or [`CANNOT_TELL`].
    pub verdict: String,
    /// Why the verdict is [`CANNOT_TELL`]: the best candidate, and why it may be the
    /// surrogate's own deficit rather than the rig's effect (or the lag below one period).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cannot_tell: Option<String>,
    /// A latency below one period ([`SUB_PERIOD_STEPS`]) where it is the best candidate: reported
    /// here and as the verdict's [`CANNOT_TELL`], not named nor put in place, and nothing else is
    /// named then (an effect that makes up part of the lag would be a wrong cause).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sub_period_lag: Option<String>,
    /// The winner's parameters (empty for `none`).
    pub verdict_params: serde_json::Map<String, serde_json::Value>,
    /// Effects named in later rounds, with the earlier ones in place (forward selection): a
    /// second cause, when the rig has more than one. Their figures are on the residual the
    /// earlier ones leave.
    pub further: Vec<EffectFit>,
    /// The residual's correlation with each servo's motion at lags, per axis.
    pub lag_correlation: Vec<regions::LagCorrelation>,
    /// Power of the residual per frequency band.
    pub spectrum: Vec<regions::Band>,
    /// Held-out regions before and after the verdict's operator.
    pub regions_after: Vec<regions::RegionChange>,
    /// Which trials fitted and which judged (file names).
    pub fit_trials: Vec<String>,
    /// Held-out trial names.
    pub held_trials: Vec<String>,
    /// Number of samples with a position (the figures' samples).
    pub samples: usize,
    /// What the logs held that the twin's do not: dropped frames, gaps, jitter, sessions.
    pub data: data::DataNotes,
    /// The residual's integrated autocorrelation time on the held-out trials, samples (the
    /// BIC counts held-out samples over it).
    pub correlation_samples: f64,
    /// The settings.
    pub config: DiagnoseConfig,
    /// Where the time went: (stage, seconds), filled by front ends that have a clock.
    pub timings_s: Vec<(String, f64)>,
    /// The grey-box stage, where a front end ran it (`catheter diagnose`; the page does not
    /// train).
    pub grey_box: Option<GreyBox>,
    /// A trace for the report: one held-out trial's time, commands, residual before and after.
    #[serde(skip)]
    pub trace: regions::Trace,
}

/// The grey-box stage's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GreyBox {
    /// The operators in place (the verdict, then the reference's correction).
    pub operators: Vec<String>,
    /// Most fine-tuning epochs (Adam at 1e-4, early stopping on 15 % of the fitting trials).
    pub epochs: usize,
    /// Held-out RMSE of the fine-tuned surrogate with the operators in place, mm.
    pub rmse_mm: f64,
    /// Held-out RMSE of the surrogate fine-tuned the same way without them, mm.
    pub black_box_rmse_mm: f64,
    /// Held-out RMSE of the operators on the surrogate as shipped (the diagnosis's "after"), mm.
    pub operators_only_rmse_mm: f64,
}

/// Why no diagnosis could be made.
#[derive(Clone, Debug, PartialEq)]
pub struct DiagnoseError(pub String);

impl core::fmt::Display for DiagnoseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for DiagnoseError {}

/// Parsed logs with their names, checked against the model: enough trials and positions that
/// the model's output scaling covers.
pub fn check_inputs(model: &Surrogate, logs: &[(String, TrialLog)]) -> Result<Vec<Trial>, DiagnoseError> {
    if logs.len() < MIN_TRIALS {
        return Err(DiagnoseError(format!(
            "{} trial log(s): a diagnosis needs at least {MIN_TRIALS}, to fit candidates on some trials and judge them on others",
            logs.len()
        )));
    }
    let s = &model.scaling;
    let span = [s.output_max_mm[0] - s.output_min_mm[0], s.output_max_mm[1] - s.output_min_mm[1]];
    for (name, log) in logs {
        if log.samples.len() < 2 * WINDOW {
            return Err(DiagnoseError(format!("{name}: {} samples; a trial needs at least {} (two windows of the model)", log.samples.len(), 2 * WINDOW)));
        }
        let outside: Vec<usize> = log
            .samples
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                [p.x_mm, p.y_mm].iter().enumerate().any(|(a, &v)| v < s.output_min_mm[a] - 0.25 * span[a] || v > s.output_max_mm[a] + 0.25 * span[a])
            })
            .map(|(k, _)| k)
            .collect();
        if outside.len() * 20 > log.samples.len() {
            let k = outside[0];
            let p = log.samples[k];
            return Err(DiagnoseError(format!(
                "{name}:{}: the tip ({:.1}, {:.1}) mm and {} more samples lie outside the positions the model was trained on \
                 (X {:.1}..{:.1}, Y {:.1}..{:.1} mm): logs of another rig or in other units?",
                k + 2,
                p.x_mm,
                p.y_mm,
                outside.len() - 1,
                s.output_min_mm[0],
                s.output_max_mm[0],
                s.output_min_mm[1],
                s.output_max_mm[1]
            )));
        }
    }
    let mut trials: Vec<Trial> = logs.iter().map(|(n, l)| Trial::of(n, l)).collect();
    data::prepare(&mut trials);
    if let Some(t) = trials.iter().find(|t| t.observed() < WINDOW) {
        return Err(DiagnoseError(format!(
            "{}: {} of {} samples have a position ({} dropped by the tracker, {} after gaps in the time stamps); a trial needs at least {WINDOW}",
            t.name,
            t.observed(),
            t.len(),
            t.dropped,
            t.masked
        )));
    }
    Ok(trials)
}

/// Split trial indices into (fitting, held-out) by a seeded shuffle.
pub fn split(n: usize, cfg: &DiagnoseConfig) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    Rng::derive(cfg.seed, 0xd1a9).shuffle(&mut idx);
    let held = ((n as f64 * cfg.held_fraction).round() as usize).clamp(2, n - 2);
    let mut h = idx[..held].to_vec();
    let mut f = idx[held..].to_vec();
    h.sort_unstable();
    f.sort_unstable();
    (f, h)
}

/// Stages per set of logs and round: the prediction with each servo's response, then one per
/// effect of the catalogue.
pub const STAGE_COUNT: usize = 1 + EFFECT_NAMES.len();

/// The name of stage `k` (0: predicting the trials; then the effects in the catalogue's order).
pub fn stage_name(k: usize) -> &'static str {
    if k == 0 {
        "surrogate and its response"
    } else {
        EFFECT_NAMES[k - 1]
    }
}

/// A diagnosis in progress: [`Diagnoser::step`] runs one stage ([`stage_name`]): on the
/// reference logs first if given, then on the real ones, round after round.
pub struct Diagnoser {
    cfg: DiagnoseConfig,
    predictor: Predictor,
    /// The model's calibration, in place on the real logs.
    calibration: Vec<Operator>,
    pending: Option<Vec<Trial>>,
    pending_reference: Option<Vec<Trial>>,
    /// The first real round's context (the diagnosis's figures come from it).
    ctx: Option<Context>,
    /// A later round's context.
    round_ctx: Option<Context>,
    reference: Option<Context>,
    /// Stage within the current set or round.
    stage: usize,
    /// `None`: on the reference logs; `Some(r)`: real round `r`.
    round: Option<usize>,
    done: bool,
    fits: Vec<Fitted>,
    first_fits: Vec<Fitted>,
    reference_fits: Vec<Fitted>,
    correction: Option<EffectFit>,
    winners: Vec<EffectFit>,
    reference_rmse_mm: Option<f64>,
    reference_noise_mm: f64,
    /// Whether the real logs are diagnosed against a reference (its noise is then subtracted).
    has_reference: bool,
}

/// What a diagnosis found on the reference logs ([`Diagnoser::reference_fit`]): the same
/// surrogate, reference logs and settings give the same, so a batch of diagnoses against one
/// reference can fit it once ([`Diagnoser::with_reference`]).
#[derive(Clone, Debug)]
pub struct ReferenceFit {
    correction: Option<EffectFit>,
    rmse_mm: f64,
    noise_mm: f64,
    cfg: DiagnoseConfig,
}

/// One stage's fit: name, parameters, parameter count, operator.
type Fitted = (String, serde_json::Map<String, serde_json::Value>, usize, Operator);

/// What a stage fits for an effect of the catalogue: the operator family that explains it.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Candidate {
    /// Every servo's command delayed.
    Latency,
    /// One servo's command through a backlash, dead band, gain or offset.
    Servo(CommandKind),
    /// A Prandtl-Ishlinskii operator on one servo's command.
    Hysteresis,
    /// The tracked position mapped (camera offset, scale, rotation, lens, drift).
    Position(PositionKind),
    /// White noise on the tracked position.
    Noise,
}

/// The candidate of each effect, in the catalogue's order ([`EFFECT_NAMES`]; a test holds
/// the two lists to the same names).
const CANDIDATES: [(&str, Candidate); 12] = [
    ("hysteresis", Candidate::Hysteresis),
    ("latency", Candidate::Latency),
    ("backlash", Candidate::Servo(CommandKind::Backlash)),
    ("deadband", Candidate::Servo(CommandKind::Deadband)),
    ("gain", Candidate::Servo(CommandKind::Gain)),
    ("offset", Candidate::Servo(CommandKind::Offset)),
    ("camera_offset", Candidate::Position(PositionKind::Offset)),
    ("camera_scale", Candidate::Position(PositionKind::Scale)),
    ("camera_rotation", Candidate::Position(PositionKind::Rotation)),
    ("lens_distortion", Candidate::Position(PositionKind::Distortion)),
    ("drift", Candidate::Position(PositionKind::Drift)),
    ("noise", Candidate::Noise),
];

fn params(pairs: &[(&str, f64)]) -> serde_json::Map<String, serde_json::Value> {
    pairs.iter().map(|(k, v)| (k.to_string(), serde_json::json!(round6(*v)))).collect()
}

/// `x * x` (not `powi`, whose result may differ between targets).
pub(crate) fn sq(x: f64) -> f64 {
    x * x
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

impl Diagnoser {
    /// Start a diagnosis of `trials` (from [`check_inputs`]). `reference`: logs of the rig
    /// the surrogate is known to fit (its own validation logs). With them the candidates are
    /// first fitted there; the best one that passes is what the surrogate lacks on its own
    /// rig, and it stays in place (after each candidate) while the real logs are diagnosed,
    /// so that a deficit of the surrogate is not called a difference between the rigs.
    ///
    /// A calibrated `model` ([`calibration`]) is diagnosed with its calibration in place on
    /// the real logs (innermost, next to the surrogate), not on the reference logs: what it
    /// names is what the calibration still misses.
    pub fn new(model: &Surrogate, trials: Vec<Trial>, reference: Option<Vec<Trial>>, cfg: DiagnoseConfig) -> Self {
        let round = if reference.is_some() { None } else { Some(0) };
        Diagnoser {
            has_reference: reference.is_some(),
            predictor: Predictor::in_context(model, cfg.context).starting(cfg.start),
            cfg,
            calibration: model.calibration.operators.clone(),
            pending: Some(trials),
            pending_reference: reference,
            ctx: None,
            round_ctx: None,
            reference: None,
            stage: 0,
            round,
            done: false,
            fits: Vec::new(),
            first_fits: Vec::new(),
            reference_fits: Vec::new(),
            correction: None,
            winners: Vec::new(),
            reference_rmse_mm: None,
            reference_noise_mm: 0.0,
        }
    }

    /// A diagnosis of `trials` against a reference already fitted ([`Self::reference_fit`] of
    /// a diagnosis with the same surrogate and settings): the same result as [`Self::new`]
    /// with those reference logs, without fitting them again.
    pub fn with_reference(model: &Surrogate, trials: Vec<Trial>, reference: &ReferenceFit) -> Self {
        let mut d = Diagnoser::new(model, trials, None, reference.cfg.clone());
        d.has_reference = true;
        d.correction = reference.correction.clone();
        d.reference_rmse_mm = Some(reference.rmse_mm);
        d.reference_noise_mm = reference.noise_mm;
        d
    }

    /// Once the reference stages have run (or for [`Self::with_reference`]): what they found.
    pub fn reference_fit(&self) -> Option<ReferenceFit> {
        let rmse_mm = self.reference_rmse_mm?;
        Some(ReferenceFit { correction: self.correction.clone(), rmse_mm, noise_mm: self.reference_noise_mm, cfg: self.cfg.clone() })
    }

    /// The most stages a diagnosis can take (rounds stop early once nothing passes).
    pub fn stages(&self) -> usize {
        STAGE_COUNT * (self.cfg.rounds.max(1) + usize::from(self.pending_reference.is_some() || self.reference.is_some()))
    }

    /// The stage the next [`Self::step`] runs, or `None` when done.
    pub fn next_stage(&self) -> Option<String> {
        if self.done {
            return None;
        }
        let name = stage_name(self.stage);
        Some(match self.round {
            None => format!("reference logs: {name}"),
            Some(0) => name.to_string(),
            Some(r) => format!("round {}: {name}", r + 1),
        })
    }

    /// Whether the latency is fitted on slewing servos: the rig's servo speed is known and,
    /// with reference logs, theirs too (with the rig's alone, the rig's latency took up the
    /// surrogate's own lag, which a plain delay on the reference logs leaves: 3 and 2 false
    /// alarms in 10 null cases of the bench).
    fn slewing(&self) -> bool {
        self.cfg.servo_speed_deg_s.is_some() && (!self.has_reference || self.cfg.reference_servo_speed_deg_s.is_some())
    }

    /// The prior operators of real round `r`: earlier winners, then the reference's correction,
    /// then the model's calibration.
    fn prior(&self) -> Vec<Operator> {
        let named = self.winners.iter().map(|w| w.operator.clone()).chain(self.correction.iter().map(|c| c.operator.clone()));
        named.chain(self.calibration.iter().cloned()).collect()
    }

    /// Run the next stage. Returns false once every stage has run.
    pub fn step(&mut self) -> bool {
        if self.done {
            return false;
        }
        if self.stage == 0 {
            let trials = match self.round {
                None => self.pending_reference.take().expect("the reference set starts once"),
                Some(0) => self.pending.take().expect("the first round starts once"),
                Some(_) => self.ctx.as_ref().expect("round 1 ran").trials.clone(),
            };
            let (f, h) = split(trials.len(), &self.cfg);
            let prior = if self.round.is_none() { Vec::new() } else { self.prior() };
            let mut ctx = Context::new(self.predictor.clone(), trials, f, h, prior);
            let speed = if self.round.is_none() { self.cfg.reference_servo_speed_deg_s } else { self.cfg.servo_speed_deg_s };
            ctx.servo_speed_deg_s = speed.filter(|_| self.slewing());
            match self.round {
                None => self.reference = Some(ctx),
                Some(0) => self.ctx = Some(ctx),
                Some(_) => self.round_ctx = Some(ctx),
            }
        } else {
            let ctx = match self.round {
                None => self.reference.as_ref(),
                Some(0) => self.ctx.as_ref(),
                Some(_) => self.round_ctx.as_ref(),
            }
            .expect("stage 0 ran");
            let fitted = self.fit_stage(ctx, CANDIDATES[self.stage - 1]);
            if self.round.is_none() {
                self.reference_fits.push(fitted);
            } else {
                self.fits.push(fitted);
            }
        }
        self.stage += 1;
        if self.stage == STAGE_COUNT {
            self.stage = 0;
            match self.round {
                None => {
                    self.choose_correction();
                    self.round = Some(0);
                }
                Some(r) => {
                    let ctx = if r == 0 { self.ctx.as_ref() } else { self.round_ctx.as_ref() }.expect("the round ran");
                    let fits = std::mem::take(&mut self.fits);
                    // A lag below one period is reported, never put in place ([`Diagnosis::sub_period_lag`]).
                    let winner = rank(ctx, &fits, true).0.into_iter().find(|e| e.passes && !sub_period(e) && !self.winners.iter().any(|w| w.name == e.name));
                    if r == 0 {
                        self.first_fits = fits;
                    }
                    match winner {
                        Some(w) if r + 1 < self.cfg.rounds && w.name != "noise" => {
                            self.winners.push(w);
                            self.round = Some(r + 1);
                        }
                        Some(w) => {
                            self.winners.push(w);
                            self.done = true;
                        }
                        None => self.done = true,
                    }
                }
            }
        }
        true
    }

    /// After the reference stages: the best passing candidate there becomes the prior.
    fn choose_correction(&mut self) {
        let r = self.reference.as_ref().expect("reference stages ran");
        let all: Vec<usize> = (0..r.trials.len()).collect();
        self.reference_noise_mm = white_noise_mm(r, &all);
        // On its own rig the surrogate's deficits are what the correction is for, consistent
        // from trial to trial or not: no sign test there.
        let judged = rank(r, &self.reference_fits, false);
        self.reference_rmse_mm = Some(judged.1.sqrt());
        self.correction = judged.0.into_iter().find(|e| e.passes && e.name != "noise");
    }

    fn fit_stage(&self, ctx: &Context, (name, candidate): (&str, Candidate)) -> Fitted {
        let best_servo = |kind: CommandKind| fit::fit_command(ctx, kind, &[Some(ServoId::S1), Some(ServoId::S3)]);
        let name = name.to_string();
        match candidate {
            Candidate::Latency => {
                let op = fit::fit_command(ctx, CommandKind::Latency, &[None]);
                let Operator::Command { theta, speed_deg_s, .. } = op else { unreachable!() };
                let mut p = params(&[("s", theta), ("steps", theta / median_interval_s(&ctx.trials))]);
                if let Some(v) = speed_deg_s {
                    // Known, not fitted: no parameter of the candidate's.
                    p.insert("servo_speed_deg_s".into(), serde_json::json!(round6(v)));
                }
                (name, p, 1, op)
            }
            Candidate::Servo(kind) => {
                let op = best_servo(kind);
                let Operator::Command { servo: Some(servo), theta, .. } = op else { unreachable!("fit_command on one servo gives a one-servo operator") };
                let key = if kind == CommandKind::Gain { "pct" } else { "deg" };
                (name, params(&[("servo", servo.number() as f64), (key, theta)]), 1, op)
            }
            Candidate::Hysteresis => {
                let op = fit::fit_hysteresis(ctx, &self.cfg.hysteresis_thresholds_deg);
                let Operator::Hysteresis { thresholds_deg, weights } = &op else { unreachable!() };
                // The loop a full reversal opens: sum_i w_i 2 r_i, per servo.
                let lw = |w: &[f64]| -> f64 { w.iter().zip(thresholds_deg).map(|(w, r)| 2.0 * w * r).sum() };
                let on3 = weights[0].iter().all(|w| *w == 0.0);
                let p = params(&[("servo", if on3 { 3.0 } else { 1.0 }), ("loop_deg", lw(&weights[usize::from(on3)]))]);
                let k = thresholds_deg.len();
                (name, p, k, op)
            }
            Candidate::Position(kind) => {
                let op = fit::fit_position(ctx, kind);
                let Operator::Position { theta, centre_mm, .. } = &op else { unreachable!() };
                let centre = |b: [f64; 2], s: f64| if s.abs() > 1e-9 { [-b[0] / s, -b[1] / s] } else { [0.0, 0.0] };
                let (p, k) = match kind {
                    PositionKind::Offset => (params(&[("x_mm", theta[0]), ("y_mm", theta[1])]), 2),
                    PositionKind::Scale => {
                        let c = centre([theta[1], theta[2]], theta[0]);
                        (params(&[("pct", 100.0 * theta[0]), ("centre_x_mm", c[0]), ("centre_y_mm", c[1])]), 3)
                    }
                    PositionKind::Rotation => {
                        let th = theta[0];
                        let c = if th.abs() > 1e-9 { operators::quarter_turn([theta[1] / th, theta[2] / th]) } else { [0.0, 0.0] };
                        (params(&[("deg", th.to_degrees()), ("centre_x_mm", c[0]), ("centre_y_mm", c[1])]), 3)
                    }
                    PositionKind::Distortion => {
                        let f2 = self.cfg.focal_mm * self.cfg.focal_mm;
                        (params(&[("k1", theta[0] * f2), ("centre_x_mm", centre_mm[0]), ("centre_y_mm", centre_mm[1])]), 3)
                    }
                    PositionKind::Drift => {
                        let pct = 50.0 * (theta[0] + theta[3]);
                        (params(&[("pct_per_h", pct), ("x_mm_per_h", theta[4]), ("y_mm_per_h", theta[5])]), 6)
                    }
                };
                (name, p, k, op)
            }
            Candidate::Noise => {
                // Beyond the tracker noise of the reference logs (which the surrogate was
                // trained with): independent noises add in variance.
                let s = white_noise_mm(ctx, &ctx.fit);
                let extra = if !self.has_reference { s } else { (sq(s) - sq(self.reference_noise_mm)).max(0.0).sqrt() };
                (name, params(&[("sigma_mm", extra)]), 1, Operator::Identity)
            }
        }
    }

    /// The diagnosis, once every stage has run.
    pub fn finish(self) -> Diagnosis {
        assert!(self.done, "every stage must run first");
        let ctx = self.ctx.as_ref().expect("the first round ran");
        let (effects, mse0) = rank(ctx, &self.first_fits, true);
        // The first round's winner: the best candidate, a lag below one period aside, if it
        // passes (the first effect the rounds put in place).
        let winner = effects.iter().find(|e| !sub_period(e)).filter(|e| e.passes).cloned();
        // Without reference logs the surrogate's own deficit reads as an effect; with them, so
        // it does on motion they do not hold (a session's few runs), where the held-out trials
        // are too few for the sign test to vouch for it. There, one that explains less of the
        // squared error than the surrogate's own error on its own rig cannot be told from it.
        let few = ctx.held.len() < SIGN_TEST_MIN_TRIALS;
        let why = if !self.has_reference {
            "without reference logs (--sim)".to_string()
        } else {
            format!("on {} held-out trials (the sign test needs {SIGN_TEST_MIN_TRIALS})", ctx.held.len())
        };
        let cannot_tell = match (&winner, self.cfg.own_rmse_mm) {
            (Some(w), Some(own)) if (!self.has_reference || few) && mse0 - sq(w.rmse_after_mm) < sq(own) => Some(format!(
                "{} {} removes {:.3} mm^2 of the squared error, less than the surrogate's own error on its own rig ({own:.3} mm, {:.3} mm^2): \
                 {why} that may be the surrogate's own deficit",
                w.name,
                report::params_text(&w.params),
                mse0 - sq(w.rmse_after_mm),
                sq(own)
            )),
            _ => None,
        };
        // A latency below one period shows in the sampled tip as a lag that grows with the
        // commands' speed (the servos slew part-way through the period), as the surrogate's own
        // lag does: from the tip alone it is not told from it, so it is reported, not named. It
        // is reported where it is the best candidate and passes, or where only the sign test
        // holds it back (it lowers the fast trials' error and raises the slow ones') while it
        // removes a tenth of the held-out error.
        let sub_period_lag =
            effects.first().filter(|e| sub_period(e) && (e.passes || (e.score < -STRONG_EVIDENCE && e.shrink >= SUB_PERIOD_SHRINK))).map(|w| {
                format!(
                    "a lag below one period ({} {}), not separated from the surrogate's own: a latency shorter than the sampling period \
                 shows as a lag that grows with the commands' speed, as the surrogate's own lag does",
                    w.name,
                    report::params_text(&w.params)
                )
            });
        // Then nothing is named: an effect that makes up part of the lag (a play, a friction)
        // would be a wrong cause. A lag in a later round is passed over (never put in place).
        let cannot_tell = cannot_tell.or_else(|| sub_period_lag.clone());
        let winner = winner.filter(|_| cannot_tell.is_none());
        let all: Vec<usize> = (0..ctx.trials.len()).collect();
        let (sse_all, n_all) = ctx.sse(&all, &ctx.base_of(&all));
        let regions = regions::regions(&ctx.trials, &ctx.base, &all);
        let after_op = winner.as_ref().map(|w| w.operator.clone()).unwrap_or(Operator::Identity);
        let after = after_op.predict(ctx, &ctx.held);
        let before = ctx.base_of(&ctx.held);
        let regions_after = regions::changes(&ctx.trials, &ctx.held, &before, &after);
        let worst = (0..ctx.held.len())
            .max_by(|&a, &b| ctx.sse(&[ctx.held[a]], &before[a..a + 1]).0.total_cmp(&ctx.sse(&[ctx.held[b]], &before[b..b + 1]).0))
            .expect("held-out trials");
        let trace = regions::Trace::of(&ctx.trials[ctx.held[worst]], &before[worst], &after[worst]);
        Diagnosis {
            baseline_rmse_mm: mse0.sqrt(),
            all_trials_rmse_mm: (sse_all / (2 * n_all) as f64).sqrt(),
            reference_rmse_mm: self.reference_rmse_mm,
            reference_correction: self.correction.clone(),
            regions,
            verdict: winner.as_ref().map(|w| w.name.clone()).unwrap_or_else(|| if cannot_tell.is_some() { CANNOT_TELL } else { "none" }.into()),
            cannot_tell,
            verdict_params: winner.as_ref().map(|w| w.params.clone()).unwrap_or_default(),
            further: if winner.is_some() { self.winners.iter().skip(1).cloned().collect() } else { Vec::new() },
            sub_period_lag,
            effects,
            lag_correlation: regions::lag_correlation(&ctx.trials, &ctx.base, &all),
            spectrum: regions::spectrum(&ctx.trials, &ctx.base, &all),
            regions_after,
            fit_trials: ctx.fit.iter().map(|&i| ctx.trials[i].name.clone()).collect(),
            held_trials: ctx.held.iter().map(|&i| ctx.trials[i].name.clone()).collect(),
            samples: n_all,
            data: data::notes_of(&ctx.trials),
            correlation_samples: ctx.correlation_samples,
            config: self.cfg.clone(),
            timings_s: Vec::new(),
            grey_box: None,
            trace,
        }
    }
}

/// Judge every fit on the held-out trials of `ctx`, best first; and the MSE before.
/// `sign_test`: whether passing also needs the sign test ([`SIGN_TEST_P`]; the real logs).
fn rank(ctx: &Context, fits: &[Fitted], sign_test: bool) -> (Vec<EffectFit>, f64) {
    let judged: Vec<Judged> = fits.iter().map(|f| judge(ctx, f)).collect();
    let mse0 = judged.first().map(|j| j.mse0).unwrap_or(0.0);
    let mut effects: Vec<EffectFit> = fits
        .iter()
        .zip(&judged)
        .map(|((name, p, k, op), j)| EffectFit {
            name: name.clone(),
            params: p.clone(),
            k: *k,
            rmse_after_mm: j.mse.sqrt(),
            shrink: 1.0 - (j.mse / mse0).sqrt(),
            score: j.score,
            trial_t: j.trial_t,
            trials_improved: j.trials_improved,
            sign_p: j.sign_p,
            passes: j.score < -STRONG_EVIDENCE && (!sign_test || consistent(ctx.held.len(), j)),
            operator: op.clone(),
        })
        .collect();
    effects.sort_by(|a, b| b.passes.cmp(&a.passes).then(a.score.total_cmp(&b.score)));
    (effects, mse0)
}

/// How consistently over the held-out trials a candidate must improve them to count: a
/// one-sided sign test on the trials whose error it lowers must reach this level (on 25
/// held-out trials: 20 of them). The BIC counts samples, which within a trial share their
/// commands: a deficit of the surrogate that one set of commands brings out and another does
/// not (a play it half learned, a latency of a few ms) is significant by samples but lowers
/// the error of some trials and raises it on others, where an effect of the rig lowers nearly
/// every trial's.
pub const SIGN_TEST_P: f64 = 0.005;

/// Fewest held-out trials the sign test needs to reach [`SIGN_TEST_P`] at all (all 8
/// improved: 0.004); with fewer, every held-out trial the candidate changes must improve.
pub const SIGN_TEST_MIN_TRIALS: usize = 8;

/// Whether a candidate improves the `held` held-out trials consistently enough to be named on
/// real logs: the sign test at [`SIGN_TEST_P`] where there are [`SIGN_TEST_MIN_TRIALS`] or
/// more; with fewer (a session of a few runs), the strictest the test can ask: every trial it
/// changes improved. A lag of 0.01 s on a nominal rig's five runs lowered one of three
/// held-out trials and passed the BIC alone.
fn consistent(held: usize, j: &Judged) -> bool {
    if held >= SIGN_TEST_MIN_TRIALS {
        j.sign_p < SIGN_TEST_P
    } else {
        j.trials_improved >= 1.0
    }
}

/// `P(X >= k)` for `X ~ Binomial(n, 1/2)`: the sign test's p-value of `k` of `n` trials improved.
pub fn sign_test_p(k: usize, n: usize) -> f64 {
    // Sum C(n, j) / 2^n for j >= k, the binomial coefficients built up in floating point.
    let mut c = 1.0f64;
    let mut tail = 0.0;
    for j in 0..=n {
        if j >= k {
            tail += c;
        }
        c = c * (n - j) as f64 / (j + 1) as f64;
    }
    tail / libm::pow(2.0, n as f64)
}

/// How much better than its rival a candidate must score to count, in BIC units: 6 is
/// "strong evidence" on Kass and Raftery's scale (a likelihood ratio of about 20).
pub const STRONG_EVIDENCE: f64 = 6.0;

/// A candidate judged on the held-out trials of one set.
struct Judged {
    /// MSE per axis before, mm^2.
    mse0: f64,
    /// After.
    mse: f64,
    /// BIC-like score against the surrogate as it is.
    score: f64,
    /// The t statistic of the per-trial reduction of the MSE.
    trial_t: f64,
    /// The share of held-out trials whose MSE it lowers.
    trials_improved: f64,
    /// The sign test's p-value of that share.
    sign_p: f64,
}

fn judge(ctx: &Context, (name, p, k, op): &Fitted) -> Judged {
    let before = ctx.base_of(&ctx.held);
    // The noise is not a correction of the prediction: it explains 2 sigma^2 per sample.
    let noise = (name == "noise").then(|| p["sigma_mm"].as_f64().unwrap_or(0.0));
    let after = if noise.is_some() { Vec::new() } else { op.predict(ctx, &ctx.held) };
    let (mut s0, mut s1, mut n) = (0.0, 0.0, 0usize);
    let mut gains = Vec::with_capacity(ctx.held.len());
    for (j, &i) in ctx.held.iter().enumerate() {
        let (a, m) = ctx.sse(&[i], &before[j..j + 1]);
        let b = match noise {
            Some(sigma) => (a - 2.0 * m as f64 * sigma * sigma).max(0.0),
            None => ctx.sse(&[i], &after[j..j + 1]).0,
        };
        s0 += a;
        s1 += b;
        n += m;
        if m > 0 {
            gains.push((a - b) / m as f64);
        }
    }
    let trial_t = t_statistic(&gains);
    // The sign test leaves out the trials the candidate does not change at all (a dead band
    // wider than every change of a trial leaves it exactly as it was), as a sign test drops
    // its ties.
    let changed = gains.iter().filter(|g| **g != 0.0).count();
    let improved = gains.iter().filter(|g| **g > 0.0).count();
    let trials_improved = improved as f64 / changed.max(1) as f64;
    let sign_p = sign_test_p(improved, changed);
    let (mse0, mse) = (s0 / (2 * n) as f64, s1 / (2 * n) as f64);
    let n_eff = (n as f64 / ctx.correlation_samples).max(1.0);
    let score = n_eff * libm::log(mse.max(1e-300) / mse0) + *k as f64 * libm::log(n_eff);
    Judged { mse0, mse, score, trial_t, trials_improved, sign_p }
}

/// Mean over standard error of `x` (infinite where every value is the same positive one).
fn t_statistic(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 2 {
        return 0.0;
    }
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| sq(v - mean)).sum::<f64>() / (n - 1.0);
    if var <= 0.0 {
        return if mean > 0.0 { f64::INFINITY } else { 0.0 };
    }
    mean / libm::sqrt(var / n)
}

/// Run every stage: the whole diagnosis of `logs` (name, parsed log) with `model`, against
/// the `reference` logs if given (see [`Diagnoser::new`]).
pub fn diagnose(
    model: &Surrogate,
    logs: &[(String, TrialLog)],
    reference: Option<&[(String, TrialLog)]>,
    cfg: DiagnoseConfig,
) -> Result<Diagnosis, DiagnoseError> {
    let trials = check_inputs(model, logs)?;
    let reference = match reference {
        Some(r) => Some(check_inputs(model, r).map_err(|e| DiagnoseError(format!("reference logs: {e}")))?),
        None => None,
    };
    let mut d = Diagnoser::new(model, trials, reference, cfg);
    while d.step() {}
    Ok(d.finish())
}

/// The surrogate's RMSE (mm) on the trials [`split`] holds out of `logs`, with `prior` in
/// place (a diagnosis's reference correction), then the model's calibration: the "before" of a
/// diagnosis of such logs.
pub fn held_rmse_mm(model: &Surrogate, logs: &[(String, TrialLog)], cfg: &DiagnoseConfig, mut prior: Vec<Operator>) -> f64 {
    prior.extend(model.calibration.operators.iter().cloned());
    let (fit, held) = split(logs.len(), cfg);
    let mut trials: Vec<Trial> = logs.iter().map(|(n, l)| Trial::of(n, l)).collect();
    data::prepare(&mut trials);
    let ctx = Context::predicted(Predictor::in_context(model, cfg.context).starting(cfg.start), trials, fit, held, prior);
    let (s, n) = ctx.sse(&ctx.held, &ctx.base_of(&ctx.held));
    (s / (2 * n).max(1) as f64).sqrt()
}

/// Median sampling interval, s (0.1 without two samples).
fn median_interval_s(trials: &[Trial]) -> f64 {
    crate::log::median_interval_s(trials.iter().map(|t| t.t_s.as_slice())).unwrap_or(0.1)
}

/// The tracker's white noise (mm per axis) from the logs alone: over pairs of consecutive
/// samples whose windows hold one command throughout (so the surrogate predicts the same tip
/// for both), half the mean squared change of the tracked tip.
pub fn white_noise_mm(ctx: &Context, idx: &[usize]) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for &i in idx {
        let t = &ctx.trials[i];
        for (k, run) in t.held_runs().into_iter().enumerate() {
            if run > WINDOW {
                let (a, b) = (t.obs_mm[k], t.obs_mm[k - 1]);
                if !(data::is_observed(&a) && data::is_observed(&b)) {
                    continue;
                }
                s += sq(a[0] - b[0]) + sq(a[1] - b[1]);
                n += 2;
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        (s / n as f64 / 2.0).sqrt()
    }
}

/// A calibration from a diagnosis (the chain lives with the surrogate, whose part it is).
impl calibration::Calibration {
    /// The chain in which the diagnosis judged its last named effect: that effect, the ones
    /// named before it (in place while it was fitted), then the reference logs' correction (what
    /// the surrogate lacked on its own rig). Empty when the verdict is `none`.
    pub fn of(d: &Diagnosis) -> Self {
        let mut named: Vec<&EffectFit> = Vec::new();
        if let Some(w) = d.effects.iter().find(|e| e.passes && e.name == d.verdict) {
            named.push(w);
            named.extend(d.further.iter());
        }
        let mut chain: Vec<&EffectFit> = Vec::new();
        if let Some(last) = named.last() {
            chain.push(last);
            chain.extend(named[..named.len() - 1].iter());
        }
        chain.extend(d.reference_correction.iter());
        let chain: Vec<&EffectFit> = chain.into_iter().filter(|e| e.operator != Operator::Identity).collect();
        let describe = |e: &EffectFit| {
            let params: Vec<String> = e.params.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("{} {}", e.name, params.join(" ")).trim().to_string()
        };
        Self { operators: chain.iter().map(|e| e.operator.clone()).collect(), names: chain.iter().map(|e| describe(e)).collect() }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_effect_of_the_catalogue_has_its_candidate_in_order() {
        let names: Vec<&str> = super::CANDIDATES.iter().map(|c| c.0).collect();
        assert_eq!(names, super::EFFECT_NAMES);
    }

    #[test]
    fn a_diagnosis_runs_a_model_as_its_file_says() {
        use crate::surrogate::trial::{Context, Start};
        let meta =
            |entries: &[(&str, &str)]| crate::surrogate::weights::FileMeta { entries: entries.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect() };
        let file = meta(&[("context", "trial"), ("trial_start", "estimate"), ("provenance", r#"{"best_val_rmse_mm": 0.3}"#)]);
        let cfg = super::DiagnoseConfig::default().for_model(&file).unwrap();
        assert_eq!((cfg.context, cfg.start, cfg.own_rmse_mm), (Context::Trial, Start::Estimate, Some(0.3)));
        let set = super::DiagnoseConfig { own_rmse_mm: Some(0.5), ..Default::default() };
        assert_eq!(set.for_model(&file).unwrap().own_rmse_mm, Some(0.5), "a bar that is set is kept");
        let plain = super::DiagnoseConfig::default().for_model(&meta(&[])).unwrap();
        assert_eq!((plain.context, plain.start, plain.own_rmse_mm), (Context::Window, Start::Warmup, None));
        let bad = super::DiagnoseConfig::default().for_model(&meta(&[("trial_start", "sometime")])).unwrap_err();
        assert!(bad.to_string().contains("trial_start"), "{bad}");
    }
}
