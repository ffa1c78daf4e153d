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

use super::fast::{FastLstm, FastState};
use super::weights::FileMeta;
use super::Scaling;
use crate::diagnose::calibration::Calibration;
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
}

impl std::str::FromStr for Start {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "warmup" => Ok(Start::Warmup),
            "estimate" => Ok(Start::Estimate),
            _ => Err(format!("unknown start '{s}' (expected warmup or estimate)")),
        }
    }
}

/// The histories [`Start::Estimate`] tries: offsets of the scaled (Servo1 and Servo2, Servo3)
/// commands held for [`HISTORY_STEPS`] before the warm-up.
const HISTORY_OFFSETS: [[f32; 2]; 25] = {
    const D: [f32; 5] = [0.0, 0.1, -0.1, 0.3, -0.3];
    let mut out = [[0.0; 2]; 25];
    let mut k = 0;
    while k < 25 {
        out[k] = [D[k / 5], D[k % 5]];
        k += 1;
    }
    out
};
const HISTORY_STEPS: usize = 20;
/// Steps at the first command after a history, before the first prediction: few, or the
/// warm-up's long hold would wash the history out again.
const ESTIMATE_SETTLE_STEPS: usize = 3;

/// Seconds of a trial's first logged positions [`Start::Estimate`] fits its history to.
pub const ESTIMATE_S: f64 = 1.0;

/// A trial predicted from its commands (deg, at times `t_s`), the start set as `start` says,
/// through the model's operators if it has any ([`Calibration`], the grey-box surrogate's plays
/// among them): the commands through the chain, the network, the tip through the chain; mm.
///
/// [`Start::Estimate`] fits the unknown starting state to the trial's logged positions
/// `logged_mm` over its first [`ESTIMATE_S`]: of the histories of [`HISTORY_OFFSETS`] (the
/// servos held off the first command for [`HISTORY_STEPS`], then at it for
/// [`ESTIMATE_SETTLE_STEPS`]), run through the chain as well as the network (so a history
/// reaching the first command from above leaves a play above it), the one whose predictions
/// over that second lie nearest the logged ones. That second is then no test of the model:
/// `validate` reports it apart.
pub fn predict_deg(
    lstm: &FastLstm,
    scaling: &Scaling,
    calibration: &Calibration,
    t_s: &[f64],
    cmd_deg: &[[f64; 3]],
    start: Start,
    logged_mm: &[[f64; 2]],
) -> Vec<[f64; 2]> {
    let (Some(&first), Some(&t0)) = (cmd_deg.first(), t_s.first()) else { return Vec::new() };
    let run = |prefix: &[[f64; 3]]| -> Vec<[f64; 2]> {
        let n = prefix.len();
        let t: Vec<f64> = (0..n).map(|k| t0 - (n - k) as f64 * crate::rig::PERIOD_S).chain(t_s.iter().copied()).collect();
        let c: Vec<[f64; 3]> = prefix.iter().chain(cmd_deg).copied().collect();
        let x: Vec<[f32; 3]> = calibration.commands(&t, &c).into_iter().map(|c| scaling.input_raw(c)).collect();
        let y = if n == 0 {
            predict_scaled(lstm, &x)
        } else {
            let mut state = lstm.zero_state();
            x.iter().map(|x| lstm.step(*x, &mut state)).collect()
        };
        y[n..].iter().zip(t_s).map(|(y, &t)| calibration.tip(scaling.output_mm(y[0], y[1]), t)).collect()
    };
    match start {
        Start::Warmup => run(&[]),
        Start::Estimate => {
            let fitted = t_s.iter().take_while(|&&t| t - t0 < ESTIMATE_S - 1e-9).count().max(1);
            let x0 = scaling.input_raw(first);
            let deg = |x: [f32; 3]| -> [f64; 3] {
                core::array::from_fn(|i| scaling.input_min_deg[i] + x[i] as f64 * (scaling.input_max_deg[i] - scaling.input_min_deg[i]))
            };
            let mut best: Option<(f64, Vec<[f64; 2]>)> = None;
            for off in HISTORY_OFFSETS {
                let before = deg([(x0[0] + off[0]).clamp(0.0, 1.0), (x0[1] + off[0]).clamp(0.0, 1.0), (x0[2] + off[1]).clamp(0.0, 1.0)]);
                let prefix: Vec<[f64; 3]> = std::iter::repeat_n(before, HISTORY_STEPS).chain(std::iter::repeat_n(first, ESTIMATE_SETTLE_STEPS)).collect();
                let out = run(&prefix);
                let d: f64 = out
                    .iter()
                    .zip(logged_mm)
                    .take(fitted)
                    .filter(|(_, r)| r[0].is_finite() && r[1].is_finite())
                    .map(|(p, r)| (p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2))
                    .sum();
                if best.as_ref().is_none_or(|b| d < b.0) {
                    best = Some((d, out));
                }
            }
            best.expect("at least one history").1
        }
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

/// The training sequence of one trial: the warm-up at its first command (targets and mask
/// zero), then its samples (mask 1). Inputs `[T, 3]`, targets `[T, 2]`, mask `[T]`.
pub fn sequence(inputs: &[[f32; 3]], targets: &[[f32; 2]]) -> (Vec<[f32; 3]>, Vec<[f32; 2]>, Vec<f32>) {
    let first = inputs.first().copied().unwrap_or_default();
    let mut x = vec![first; WARMUP_STEPS];
    x.extend_from_slice(inputs);
    let mut y = vec![[0.0; 2]; WARMUP_STEPS];
    y.extend_from_slice(targets);
    let mut m = vec![0.0; WARMUP_STEPS];
    m.extend(std::iter::repeat_n(1.0, inputs.len()));
    (x, y, m)
}
