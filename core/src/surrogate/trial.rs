//! The stateful surrogate (`--context trial`): the paper's network run over a whole trial with
//! its `(h, c)` carried from the trial's start, instead of restarted on every 10-step window.
//! The window model cannot hold memory beyond its 1 s window (plate friction, creep, the
//! branch of a snap-through); this one can, and a step costs one LSTM step instead of ten.
//!
//! A trial's starting state is unknown, as on a real rig (its history before the log starts
//! is not in the log). The protocol starts every trial the same way, though: the rig settles
//! at the first command before logging starts (the twin for `SETTLE_S` = 3 s). So a trial's
//! run starts from a zero state and holds the first logged command for [`WARMUP_STEPS`]
//! steps before the first sample; training runs the same warm-up (outside the loss), so the
//! model learns what that settling leaves behind.

use super::calibration::Calibration;
use super::fast::{FastLstm, FastState};
use super::weights::FileMeta;
use super::Scaling;
use crate::rig::ServoCommand;

/// What the model remembers (the model file's `context` metadata).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Context {
    /// The paper's: each prediction from the last 10 commands, zero padded.
    #[default]
    Window,
    /// The whole trial, from its start (this module).
    Trial,
}

impl std::str::FromStr for Context {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "window" => Ok(Context::Window),
            "trial" => Ok(Context::Trial),
            _ => Err(format!("unknown context '{s}' (expected window or trial)")),
        }
    }
}

impl std::fmt::Display for Context {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Context::Window => "window",
            Context::Trial => "trial",
        })
    }
}

/// The metadata key of the context in a model file.
pub const META_KEY: &str = "context";

/// Steps the first command is held from a zero state before a trial's first sample (3 s, the
/// protocol's settling).
pub const WARMUP_STEPS: usize = 30;

/// The context a model file declares (files without one are the paper's window models).
pub fn context_of(meta: &FileMeta) -> Result<Context, crate::model_file::ModelFileError> {
    meta.entries.get(META_KEY).map_or(Ok(Context::Window), |v| v.parse().map_err(|e: String| crate::model_file::ModelFileError::bad_meta(META_KEY, e)))
}

/// One trial in progress on the stateful model.
#[derive(Clone, Debug)]
pub struct TrialRun {
    state: FastState,
}

impl TrialRun {
    /// A trial starting at `first` (scaled): the warm-up from a zero state, then the first
    /// sample's prediction (scaled).
    pub fn start(lstm: &FastLstm, first: [f32; 3]) -> (TrialRun, [f32; 2]) {
        let mut state = lstm.zero_state();
        for _ in 0..WARMUP_STEPS {
            lstm.step(first, &mut state);
        }
        let y = lstm.step(first, &mut state);
        (TrialRun { state }, y)
    }

    /// The next sample's command (scaled) in, its prediction (scaled) out.
    pub fn step(&mut self, lstm: &FastLstm, x: [f32; 3]) -> [f32; 2] {
        lstm.step(x, &mut self.state)
    }
}

/// How a trial's unknown starting state is set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// The warm-up: the first command held for [`WARMUP_STEPS`] from a zero state.
    #[default]
    Warmup,
    /// A state fitted to the trial's logged positions over its first second ([`predict_deg`]):
    /// of several short histories (the servos coming to the first command from either side),
    /// the one whose predictions there lie nearest the logged ones.
    Estimate,
    /// [`Start::Estimate`]'s history, then the whole trial shifted by the mean of its misfit
    /// over that first second ([`anchor_offset_mm`]): for logs from sessions whose map moved
    /// (a catheter mounted again, a marker placed again, a tracker moved), a shift that no
    /// command tells. The diagnosis runs such a model from its history alone, so that an
    /// offset stays an effect it can name.
    Anchored,
}

impl Start {
    /// Whether each trial's history is estimated from its first logged second.
    pub fn estimates_history(self) -> bool {
        matches!(self, Start::Estimate | Start::Anchored)
    }
}

impl std::str::FromStr for Start {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "warmup" => Ok(Start::Warmup),
            "estimate" => Ok(Start::Estimate),
            "anchored" => Ok(Start::Anchored),
            _ => Err(format!("unknown start '{s}' (expected warmup, estimate or anchored)")),
        }
    }
}

/// The metadata key of the start a model file was trained with (absent: the warm-up).
pub const START_KEY: &str = "trial_start";

/// The start a model file declares (files without one start from the warm-up).
pub fn start_of(meta: &FileMeta) -> Result<Start, crate::model_file::ModelFileError> {
    meta.entries.get(START_KEY).map_or(Ok(Start::Warmup), |v| v.parse().map_err(|e: String| crate::model_file::ModelFileError::bad_meta(START_KEY, e)))
}

/// The metadata entries that say how a model runs: its context, and its start where it is
/// not the warm-up.
pub fn meta_entries(context: Context, start: Start) -> Vec<(&'static str, String)> {
    let mut out = vec![(META_KEY, context.to_string())];
    if start != Start::Warmup {
        out.push((START_KEY, start.to_string()));
    }
    out
}

impl std::fmt::Display for Start {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Start::Warmup => "warmup",
            Start::Estimate => "estimate",
            Start::Anchored => "anchored",
        })
    }
}

/// The histories [`Start::Estimate`] tries: offsets of the scaled (Servo1 and Servo2, Servo3)
/// commands held for [`HISTORY_STEPS`] before the warm-up.
const HISTORY_OFFSETS: [[f32; 2]; HISTORIES] = {
    const D: [f32; 5] = [0.0, 0.1, -0.1, 0.3, -0.3];
    let mut out = [[0.0; 2]; HISTORIES];
    let mut k = 0;
    while k < HISTORIES {
        out[k] = [D[k / 5], D[k % 5]];
        k += 1;
    }
    out
};
/// How many histories [`Start::Estimate`] tries.
pub const HISTORIES: usize = 25;
const HISTORY_STEPS: usize = 20;
/// Steps at the first command after a history, before the first prediction: few, or the
/// warm-up's long hold would wash the history out again.
const ESTIMATE_SETTLE_STEPS: usize = 3;

/// Seconds of a trial's first logged positions [`Start::Estimate`] fits its history to.
pub const ESTIMATE_S: f64 = 1.0;

/// How one trial's run starts: what comes before its first sample, from a zero state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prefix {
    /// The first command held for [`WARMUP_STEPS`] (after the model's operators).
    Warmup,
    /// History `k` of [`HISTORIES`]: the servos held off the first command by
    /// `HISTORY_OFFSETS[k]` of their range for [`HISTORY_STEPS`], then at it for
    /// [`ESTIMATE_SETTLE_STEPS`]; these commands pass the model's operators with the trial's.
    History(usize),
}

/// The commands (deg) of history `k` before a trial whose first command is `first`; Servo2
/// comes with Servo1 where it `follows` it (the paper's rig), else it is held at its first
/// command (a rig with one actuator).
pub fn history_deg(scaling: &Scaling, first: [f64; 3], k: usize, follows: bool) -> Vec<[f64; 3]> {
    let x0 = scaling.input_raw(first);
    let off = HISTORY_OFFSETS[k];
    let off2 = if follows { off[0] } else { 0.0 };
    let deg =
        |x: [f32; 3]| -> [f64; 3] { core::array::from_fn(|i| scaling.input_min_deg[i] + x[i] as f64 * (scaling.input_max_deg[i] - scaling.input_min_deg[i])) };
    let before = deg([(x0[0] + off[0]).clamp(0.0, 1.0), (x0[1] + off2).clamp(0.0, 1.0), (x0[2] + off[1]).clamp(0.0, 1.0)]);
    std::iter::repeat_n(before, HISTORY_STEPS).chain(std::iter::repeat_n(first, ESTIMATE_SETTLE_STEPS)).collect()
}

/// A trial's times and commands (deg) led by history `k` ([`history_deg`], one period apart
/// before its first sample), and the history's length.
pub fn with_history(scaling: &Scaling, t_s: &[f64], cmd_deg: &[[f64; 3]], k: usize) -> (Vec<f64>, Vec<[f64; 3]>, usize) {
    let follows = super::operators::servo2_follows(cmd_deg);
    let before = cmd_deg.first().map(|&first| history_deg(scaling, first, k, follows)).unwrap_or_default();
    let (n, t0) = (before.len(), t_s.first().copied().unwrap_or(0.0));
    let t = (0..n).map(|j| t0 - (n - j) as f64 * crate::rig::PERIOD_S).chain(t_s.iter().copied()).collect();
    (t, before.into_iter().chain(cmd_deg.iter().copied()).collect(), n)
}

/// The network's scaled inputs for a trial of commands `cmd_deg` at times `t_s` started as
/// `prefix` says, through `calibration`'s commands, and how many of them come before the
/// trial's first sample. Run from a zero state, the outputs after those are the trial's.
pub fn prefixed_inputs(scaling: &Scaling, calibration: &Calibration, t_s: &[f64], cmd_deg: &[[f64; 3]], prefix: Prefix) -> (Vec<[f32; 3]>, usize) {
    if cmd_deg.is_empty() || t_s.is_empty() {
        return (Vec::new(), 0);
    }
    match prefix {
        Prefix::Warmup => {
            let x: Vec<[f32; 3]> = calibration.commands(t_s, cmd_deg).into_iter().map(|c| scaling.input_raw(c)).collect();
            (std::iter::repeat_n(x[0], WARMUP_STEPS).chain(x).collect(), WARMUP_STEPS)
        }
        Prefix::History(k) => {
            let (t, c, n) = with_history(scaling, t_s, cmd_deg, k);
            (calibration.commands(&t, &c).into_iter().map(|c| scaling.input_raw(c)).collect(), n)
        }
    }
}

/// A trial predicted from its commands (deg, at times `t_s`) started as `prefix` says, through
/// the model's operators ([`Calibration`], the grey-box surrogate's plays among them): the
/// commands through the chain, the network from a zero state, the tip through the chain; mm.
pub fn predict_prefixed(lstm: &FastLstm, scaling: &Scaling, calibration: &Calibration, t_s: &[f64], cmd_deg: &[[f64; 3]], prefix: Prefix) -> Vec<[f64; 2]> {
    let (x, n) = prefixed_inputs(scaling, calibration, t_s, cmd_deg, prefix);
    let mut state = lstm.zero_state();
    let y: Vec<[f32; 2]> = x.iter().map(|x| lstm.step(*x, &mut state)).collect();
    y.get(n..).unwrap_or_default().iter().zip(t_s).map(|(y, &t)| calibration.tip(scaling.output_mm(y[0], y[1]), t)).collect()
}

/// How many of a trial's first samples (times `t_s`) lie in its first [`ESTIMATE_S`]
/// (at least one): those [`Start::Estimate`] fits the history to.
pub fn estimate_samples(t_s: &[f64]) -> usize {
    let t0 = t_s.first().copied().unwrap_or(0.0);
    t_s.iter().take_while(|&&t| t - t0 < ESTIMATE_S - 1e-9).count().max(1)
}

/// The squared distance of predictions `pred` from logged positions `logged_mm` over their
/// first `n` samples (unlogged ones skipped): what [`Start::Estimate`] minimises.
pub fn start_misfit(pred: &[[f64; 2]], logged_mm: &[[f64; 2]], n: usize) -> f64 {
    pred.iter().zip(logged_mm).take(n).filter(|(_, r)| r[0].is_finite() && r[1].is_finite()).map(|(p, r)| (p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)).sum()
}

/// The mean of logged minus predicted positions over the first `n` samples (unlogged ones
/// skipped; zero without any), mm: the shift [`Start::Anchored`] adds to a whole trial.
pub fn anchor_offset_mm(pred: &[[f64; 2]], logged_mm: &[[f64; 2]], n: usize) -> [f64; 2] {
    let (mut sum, mut count) = ([0.0; 2], 0usize);
    for (p, r) in pred.iter().zip(logged_mm).take(n).filter(|(_, r)| r[0].is_finite() && r[1].is_finite()) {
        sum = [sum[0] + r[0] - p[0], sum[1] + r[1] - p[1]];
        count += 1;
    }
    if count == 0 {
        return [0.0; 2];
    }
    [sum[0] / count as f64, sum[1] / count as f64]
}

/// `pred` shifted by its [`anchor_offset_mm`] over the first `n` samples.
pub fn anchored(pred: Vec<[f64; 2]>, logged_mm: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let o = anchor_offset_mm(&pred, logged_mm, n);
    pred.into_iter().map(|p| [p[0] + o[0], p[1] + o[1]]).collect()
}

/// [`start_misfit`] about the mean misfit ([`anchor_offset_mm`]): what [`Start::Anchored`]
/// minimises, since the anchor takes out the mean (a history is not chosen for a shift it
/// cannot make).
pub fn start_misfit_anchored(pred: &[[f64; 2]], logged_mm: &[[f64; 2]], n: usize) -> f64 {
    let o = anchor_offset_mm(pred, logged_mm, n);
    let shifted: Vec<[f64; 2]> = pred.iter().take(n).map(|p| [p[0] + o[0], p[1] + o[1]]).collect();
    start_misfit(&shifted, logged_mm, n)
}

/// The index and the prediction of the best of `candidates` (misfit, prediction), the first
/// of equal ones.
pub fn best_history<T>(candidates: impl IntoIterator<Item = (f64, T)>) -> (usize, T) {
    let mut best: Option<(usize, f64, T)> = None;
    for (k, (d, p)) in candidates.into_iter().enumerate() {
        if best.as_ref().is_none_or(|b| d < b.1) {
            best = Some((k, d, p));
        }
    }
    let (k, _, p) = best.expect("at least one history");
    (k, p)
}

/// [`Start::Estimate`]'s history for one trial, and the trial predicted from it: of the
/// [`HISTORIES`], the one whose predictions over the trial's first [`ESTIMATE_S`] lie nearest
/// the logged positions `logged_mm` (about their mean misfit where `anchored`, as
/// [`Start::Anchored`] chooses; the prediction is returned unshifted).
pub fn estimate_history(
    lstm: &FastLstm,
    scaling: &Scaling,
    calibration: &Calibration,
    t_s: &[f64],
    cmd_deg: &[[f64; 3]],
    logged_mm: &[[f64; 2]],
    anchored: bool,
) -> (usize, Vec<[f64; 2]>) {
    let n = estimate_samples(t_s);
    let misfit = if anchored { start_misfit_anchored } else { start_misfit };
    best_history((0..HISTORIES).map(|k| {
        let p = predict_prefixed(lstm, scaling, calibration, t_s, cmd_deg, Prefix::History(k));
        (misfit(&p, logged_mm, n), p)
    }))
}

/// A trial predicted from its commands (deg, at times `t_s`), the start set as `start` says,
/// through the model's operators if it has any ([`predict_prefixed`]); mm.
///
/// [`Start::Estimate`] fits the unknown starting state to the trial's logged positions
/// `logged_mm` over its first [`ESTIMATE_S`] ([`estimate_history`]): the histories are run
/// through the chain as well as the network, so one reaching the first command from above
/// leaves a play above it. That second is then no test of the model: `validate` reports it
/// apart. [`Start::Anchored`] then shifts the trial by its misfit there ([`anchored`]).
pub fn predict_deg(
    lstm: &FastLstm,
    scaling: &Scaling,
    calibration: &Calibration,
    t_s: &[f64],
    cmd_deg: &[[f64; 3]],
    start: Start,
    logged_mm: &[[f64; 2]],
) -> Vec<[f64; 2]> {
    match start {
        Start::Warmup => predict_prefixed(lstm, scaling, calibration, t_s, cmd_deg, Prefix::Warmup),
        Start::Estimate => estimate_history(lstm, scaling, calibration, t_s, cmd_deg, logged_mm, false).1,
        Start::Anchored => anchored(estimate_history(lstm, scaling, calibration, t_s, cmd_deg, logged_mm, true).1, logged_mm, estimate_samples(t_s)),
    }
}

/// Predict every sample of a trial of scaled inputs from its start (warm-up included).
pub fn predict_scaled(lstm: &FastLstm, inputs: &[[f32; 3]]) -> Vec<[f32; 2]> {
    let Some(first) = inputs.first() else { return Vec::new() };
    let (mut run, y0) = TrialRun::start(lstm, *first);
    let mut out = Vec::with_capacity(inputs.len());
    out.push(y0);
    out.extend(inputs[1..].iter().map(|x| run.step(lstm, *x)));
    out
}

/// Predict every sample of each trial of commands (deg), in mm; the results concatenated.
pub fn predict_commands(lstm: &FastLstm, scaling: &Scaling, trials: &[&[ServoCommand]]) -> Vec<[f64; 2]> {
    trials
        .iter()
        .flat_map(|t| {
            let x: Vec<[f32; 3]> = t.iter().map(|c| scaling.input(c)).collect();
            predict_scaled(lstm, &x).into_iter().map(|y| scaling.output_mm(y[0], y[1]))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_anchor_is_the_mean_misfit_over_the_first_samples_and_shifts_the_whole_trial() {
        let pred = vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        let logged = [[1.0, -1.0], [f64::NAN, 0.0], [3.0, 1.0], [9.0, 9.0]];
        // Samples 0 and 2 (1 is unlogged; 3 lies past n = 3): misfits (1, -1) and (1, -1).
        assert_eq!(anchor_offset_mm(&pred, &logged, 3), [1.0, -1.0]);
        assert_eq!(anchored(pred.clone(), &logged, 3), vec![[1.0, -1.0], [2.0, 0.0], [3.0, 1.0], [4.0, 2.0]]);
        assert_eq!(anchor_offset_mm(&pred, &[[f64::NAN, 0.0]; 4], 4), [0.0, 0.0], "nothing logged: no shift");
        assert_eq!("anchored".parse::<Start>(), Ok(Start::Anchored));
        assert!(Start::Anchored.estimates_history() && Start::Estimate.estimates_history() && !Start::Warmup.estimates_history());
    }

    #[test]
    fn a_history_moves_servo2_with_servo1_only_where_it_follows() {
        let scaling = Scaling { input_min_deg: [0.0, 0.0, 0.0], input_max_deg: [10.0, 1.0, 1.0], output_min_mm: [0.0; 2], output_max_mm: [1.0; 2] };
        // History 5: Servo1 off by +0.1 of its range.
        let followed = history_deg(&scaling, [5.0, 0.5, 0.0], 5, true);
        let held = history_deg(&scaling, [5.0, 0.5, 0.0], 5, false);
        assert!((followed[0][0] - 6.0).abs() < 1e-6 && (held[0][0] - 6.0).abs() < 1e-6);
        assert!((followed[0][1] - 0.6).abs() < 1e-6, "{:?}", followed[0]);
        assert_eq!(held[0][1], 0.5, "a held Servo2 stays at its command");
        // with_history reads it from the trial: a one-actuator trial holds Servo2.
        let (_, c, n) = with_history(&scaling, &[0.0, 0.1], &[[5.0, 0.0, 0.0], [6.0, 0.0, 0.0]], 5);
        assert!(c[..n].iter().all(|u| u[1] == 0.0));
    }
}
