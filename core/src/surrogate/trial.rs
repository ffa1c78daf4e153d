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
    /// A state estimated from the trial's first logged position: of several short histories
    /// before the warm-up (the servos coming to the first command from either side), the one
    /// whose first prediction lies nearest the first logged position.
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
const HISTORY_OFFSETS: [[f32; 2]; 9] =
    [[0.0, 0.0], [0.15, 0.0], [-0.15, 0.0], [0.0, 0.15], [0.0, -0.15], [0.15, 0.15], [-0.15, -0.15], [0.15, -0.15], [-0.15, 0.15]];
const HISTORY_STEPS: usize = 20;
/// Steps at the first command after a history, before the first prediction: few, or the
/// warm-up's long hold would wash the history out again.
const ESTIMATE_SETTLE_STEPS: usize = 3;

impl TrialRun {
    /// [`TrialRun::start`] after the history of [`HISTORY_OFFSETS`] whose first prediction
    /// is nearest `first_y` (the first logged position, scaled).
    pub fn start_estimated(lstm: &FastLstm, first: [f32; 3], first_y: [f32; 2]) -> (TrialRun, [f32; 2]) {
        let mut best: Option<(f32, TrialRun, [f32; 2])> = None;
        for off in HISTORY_OFFSETS {
            let mut state = lstm.zero_state();
            let before = [(first[0] + off[0]).clamp(0.0, 1.0), (first[1] + off[0]).clamp(0.0, 1.0), (first[2] + off[1]).clamp(0.0, 1.0)];
            for _ in 0..HISTORY_STEPS {
                lstm.step(before, &mut state);
            }
            for _ in 0..ESTIMATE_SETTLE_STEPS {
                lstm.step(first, &mut state);
            }
            let y = lstm.step(first, &mut state);
            let d = (y[0] - first_y[0]) * (y[0] - first_y[0]) + (y[1] - first_y[1]) * (y[1] - first_y[1]);
            if best.as_ref().is_none_or(|b| d < b.0) {
                best = Some((d, TrialRun { state }, y));
            }
        }
        let (_, run, y) = best.expect("at least one history");
        (run, y)
    }
}

/// Predict every sample of a trial of scaled inputs from its start as `start` sets it
/// (`first_y`, the first logged position scaled, for [`Start::Estimate`]).
pub fn predict_scaled_from(lstm: &FastLstm, inputs: &[[f32; 3]], start: Start, first_y: [f32; 2]) -> Vec<[f32; 2]> {
    let Some(first) = inputs.first() else { return Vec::new() };
    let (mut run, y0) = match start {
        Start::Warmup => TrialRun::start(lstm, *first),
        Start::Estimate => TrialRun::start_estimated(lstm, *first, first_y),
    };
    let mut out = Vec::with_capacity(inputs.len());
    out.push(y0);
    out.extend(inputs[1..].iter().map(|x| run.step(lstm, *x)));
    out
}

/// Predict every sample of a trial of scaled inputs from its start (warm-up included).
pub fn predict_scaled(lstm: &FastLstm, inputs: &[[f32; 3]]) -> Vec<[f32; 2]> {
    predict_scaled_from(lstm, inputs, Start::Warmup, [0.0; 2])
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
