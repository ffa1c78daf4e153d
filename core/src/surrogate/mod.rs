//! The LSTM surrogate of the rig (paper section III): servo commands in, tip position out.
//!
//! - [`params`]: the network's weights as plain vectors in PyTorch's layout (no burn).
//! - `catheter_train::net` (another crate): the network in burn, exactly the paper's: input `[N, 10, 3]` (Servo1, Servo2,
//!   Servo3 min-max scaled to [0, 1]), two stacked LSTM layers of 64 units with dropout 0.2
//!   between them, a dense layer to 2 outputs, output `[N, 10, 2]` (X, Y scaled). Its
//!   parameters use PyTorch's names and layout, so weights move to and from PyTorch as they are.
//! - [`scaling`]: the min-max scaling, saved with the weights.
//! - [`windows`]: sliding 10-step windows over trial logs, zero padded at a trial's start.
//! - [`weights`]: the model file (safetensors, PyTorch names, scaling and provenance as metadata).
//! - [`fast`]: the forward pass every consumer runs, in plain Rust: fast in hot loops and
//!   bit-identical in wasm.
//! - [`metrics`]: the paper's tables I-III and the hysteresis test.
//! - [`trial`]: the stateful surrogate, run over a whole trial from its start (`--context trial`).
//! - [`grey_box`]: the grey-box surrogate, a play on each servo's command feeding the network.
//! - [`lookup`]: the lookup tables and the play operator alone, the baselines a model must beat.
//!
//! Nothing here depends on burn: the page and the lab read model files and run them through
//! [`fast`] alone; training lives in `catheter-train` (the paper's loop: Adam,
//! ReduceLROnPlateau, early stopping).
//!
//! [`Surrogate`] ties the network and its scaling together and predicts in mm from commands in
//! deg, in the paper's windowed mode or in a stateful single-step mode.

pub mod calibration;
pub mod fast;
pub mod grey_box;
pub mod lookup;
pub mod metrics;
pub mod operators;
pub mod params;
pub mod scaling;
pub mod shadow;
pub mod trial;
pub mod weights;
pub mod windows;

use std::sync::Arc;

use crate::log::TrialLog;
use crate::rig::ServoCommand;
use calibration::Calibration;
use fast::{BatchState, FastLstm, FastState};
use metrics::HysteresisRow;
pub use params::{NetConfig, NetParams};
pub use scaling::Scaling;

/// Window length of the paper's model, steps (1 s at 10 Hz).
pub const WINDOW: usize = 10;

/// The surrogate: the network's weights, the fast pass over them and the scaling.
#[derive(Debug, Clone)]
pub struct Surrogate {
    params: NetParams,
    lstm: Arc<FastLstm>,
    /// Min-max scaling of inputs and outputs.
    pub scaling: Scaling,
    /// The operators in place around the network (`catheter calibrate`; empty: none).
    pub calibration: Calibration,
}

impl Surrogate {
    /// The surrogate of weights `params`, scaled by `scaling`, inside `calibration`'s operators.
    pub fn new(params: NetParams, scaling: Scaling, calibration: Calibration) -> Self {
        let lstm = Arc::new(FastLstm::new(&params));
        Surrogate { params, lstm, scaling, calibration }
    }

    /// The network's weights.
    pub fn params(&self) -> &NetParams {
        &self.params
    }

    /// The forward pass over the weights, shared by every clone of the surrogate.
    pub fn lstm(&self) -> &Arc<FastLstm> {
        &self.lstm
    }

    /// Units per LSTM layer.
    pub fn hidden(&self) -> usize {
        self.params.hidden()
    }

    /// Predict the tip position (mm) after each command of a trial, each from the window of the
    /// last [`WINDOW`] commands, zero padded before the first (the paper's environment).
    pub fn predict_windows(&self, commands: &[ServoCommand]) -> Vec<[f64; 2]> {
        self.predict_many(&[commands])
    }

    /// [`Self::predict_windows`] over many trials at once, batched; the results concatenated.
    /// A calibrated model takes the commands 100 ms apart.
    pub fn predict_many(&self, trials: &[&[ServoCommand]]) -> Vec<[f64; 2]> {
        if !self.calibration.is_empty() {
            let deg: Vec<(Vec<f64>, Vec<[f64; 3]>)> = trials
                .iter()
                .map(|c| {
                    ((0..c.len()).map(|k| k as f64 * crate::rig::PERIOD_S).collect(), c.iter().map(|c| [c.servo1_deg, c.servo2_deg(), c.servo3_deg]).collect())
                })
                .collect();
            return self.predict_calibrated(&deg);
        }
        let scaled: Vec<Vec<[f32; 3]>> = trials.iter().map(|c| c.iter().map(|c| self.scaling.input(c)).collect()).collect();
        self.predict_scaled(&scaled)
    }

    /// Windowed prediction of trials given as (times, logged servo angles) through the
    /// calibration's chain; concatenated.
    fn predict_calibrated(&self, trials: &[(Vec<f64>, Vec<[f64; 3]>)]) -> Vec<[f64; 2]> {
        let scaled: Vec<Vec<[f32; 3]>> =
            trials.iter().map(|(t, c)| self.calibration.commands(t, c).into_iter().map(|c| self.scaling.input_raw(c)).collect()).collect();
        let times = trials.iter().flat_map(|(t, _)| t.iter().copied());
        self.predict_scaled(&scaled).into_iter().zip(times).map(|(p, t)| self.calibration.tip(p, t)).collect()
    }

    /// Predict every sample of the logs as a model of `context` runs: from the window ending
    /// at it, or from the trial's start ([`trial`]); Servo2 as logged; concatenated in order.
    pub fn predict_logs_in(&self, context: trial::Context, logs: &[TrialLog]) -> Vec<[f64; 2]> {
        self.predict_logs_from(context, trial::Start::Warmup, logs)
    }

    /// [`Self::predict_logs_in`], a trial model's starting state set as `start` says.
    pub fn predict_logs_from(&self, context: trial::Context, start: trial::Start, logs: &[TrialLog]) -> Vec<[f64; 2]> {
        match context {
            trial::Context::Window => self.predict_logs(logs),
            trial::Context::Trial if start == trial::Start::Warmup && self.calibration.is_empty() => {
                let lstm = &self.lstm;
                logs.iter()
                    .flat_map(|l| {
                        let x: Vec<[f32; 3]> = l.samples.iter().map(|s| self.scaling.input_raw([s.servo1_deg, s.servo2_deg, s.servo3_deg])).collect();
                        trial::predict_scaled(lstm, &x).into_iter().map(|y| self.scaling.output_mm(y[0], y[1]))
                    })
                    .collect()
            }
            trial::Context::Trial => logs
                .iter()
                .flat_map(|l| {
                    let t: Vec<f64> = l.samples.iter().map(|s| s.t_s).collect();
                    let c: Vec<[f64; 3]> = l.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect();
                    let y: Vec<[f64; 2]> = l.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect();
                    trial::predict_deg(&self.lstm, &self.scaling, &self.calibration, &t, &c, start, &y)
                })
                .collect(),
        }
    }

    /// Predict the tip after each command of a trial as a model of `context` runs.
    pub fn predict_in(&self, context: trial::Context, commands: &[ServoCommand]) -> Vec<[f64; 2]> {
        match context {
            trial::Context::Window => self.predict_windows(commands),
            trial::Context::Trial if !self.calibration.is_empty() => {
                let t: Vec<f64> = (0..commands.len()).map(|k| k as f64 * crate::rig::PERIOD_S).collect();
                let c: Vec<[f64; 3]> = commands.iter().map(|c| [c.servo1_deg, c.servo2_deg(), c.servo3_deg]).collect();
                trial::predict_deg(&self.lstm, &self.scaling, &self.calibration, &t, &c, trial::Start::Warmup, &[])
            }
            trial::Context::Trial => trial::predict_commands(&self.lstm, &self.scaling, &[commands]),
        }
    }

    /// Predict every sample of the logs from the window of logged servo values ending at it
    /// (Servo2 as logged); the results concatenated in log order.
    pub fn predict_logs(&self, logs: &[TrialLog]) -> Vec<[f64; 2]> {
        if !self.calibration.is_empty() {
            let deg: Vec<(Vec<f64>, Vec<[f64; 3]>)> = logs
                .iter()
                .map(|l| (l.samples.iter().map(|s| s.t_s).collect(), l.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect()))
                .collect();
            return self.predict_calibrated(&deg);
        }
        let scaled: Vec<Vec<[f32; 3]>> =
            logs.iter().map(|l| l.samples.iter().map(|s| self.scaling.input_raw([s.servo1_deg, s.servo2_deg, s.servo3_deg])).collect()).collect();
        self.predict_scaled(&scaled)
    }

    /// Windowed prediction over trials of already scaled inputs ([`predict_windowed`]).
    pub fn predict_scaled(&self, trials: &[Vec<[f32; 3]>]) -> Vec<[f64; 2]> {
        predict_windowed(&self.lstm, &self.scaling, trials)
    }

    /// A zero state of the stateful mode.
    pub fn zero_state(&self) -> FastState {
        self.lstm.zero_state()
    }

    /// Stateful mode: feed one command, carrying the LSTM's (h, c) in `state` from the previous
    /// call instead of re-reading a window. Start from [`Self::zero_state`].
    pub fn step(&self, command: &ServoCommand, state: &mut FastState) -> [f64; 2] {
        self.step_scaled(self.scaling.input(command), state)
    }

    /// [`Self::step`] from already scaled inputs.
    pub fn step_scaled(&self, input: [f32; 3], state: &mut FastState) -> [f64; 2] {
        let y = self.lstm.step(input, state);
        self.scaling.output_mm(y[0], y[1])
    }

    /// The stateful mode over a whole trial, from a zero state.
    pub fn predict_stateful(&self, commands: &[ServoCommand]) -> Vec<[f64; 2]> {
        let mut state = self.zero_state();
        commands.iter().map(|c| self.step(c, &mut state)).collect()
    }
}

/// Windows per batch of the windowed forward pass.
const BATCH: usize = 128;

/// The paper's windowed prediction: the tip (mm) after every scaled command of every trial, each
/// from the window of the last [`WINDOW`] commands, zero padded before the trial's start;
/// concatenated in order. Batches of windows run on rayon's pool natively (in turn in wasm);
/// each window's output has the same bits whatever its batch ([`FastLstm::window_batch`]).
pub fn predict_windowed(lstm: &FastLstm, scaling: &Scaling, trials: &[Vec<[f32; 3]>]) -> Vec<[f64; 2]> {
    let mut windows: Vec<[[f32; 3]; WINDOW]> = Vec::with_capacity(trials.iter().map(Vec::len).sum());
    for scaled in trials {
        for end in 0..scaled.len() {
            windows.push(core::array::from_fn(|k| windows::window_sample(end, k).map_or([0.0; 3], |i| scaled[i])));
        }
    }
    let batch = |chunk: &[[[f32; 3]; WINDOW]]| {
        let (mut state, mut out) = (BatchState::default(), Vec::with_capacity(chunk.len()));
        lstm.window_batch(chunk, &mut state, &mut out);
        out.into_iter().map(|p| scaling.output_mm(p[0], p[1])).collect::<Vec<_>>()
    };
    #[cfg(not(target_arch = "wasm32"))]
    {
        use rayon::prelude::*;
        windows.par_chunks(BATCH).map(batch).collect::<Vec<_>>().concat()
    }
    #[cfg(target_arch = "wasm32")]
    {
        windows.chunks(BATCH).flat_map(batch).collect()
    }
}

/// Runs of the twin the hysteresis test averages: one reading differs from the next by the
/// tracker's noise and the frame's phase (0.05-0.1 mm at the end of a sweep), which no model
/// predicts, so the model is scored against the mean, as a lab repeats a measurement.
pub const HYSTERESIS_RUNS: u64 = 10;

/// The paper's hysteresis test: the three approaches to (-45, 135, 40) deg
/// ([`crate::protocol::hysteresis_test_paths`]) run on [`HYSTERESIS_RUNS`] fresh twins with
/// `effects` and seeds `seed`, `seed + 1`, ..., and predicted by `model` (windowed); the mean
/// end point, its spread over the runs, and the model's distance from it.
pub fn hysteresis_test(model: &Surrogate, effects: &crate::rig::effects::Effects, seed: u64) -> Vec<HysteresisRow> {
    hysteresis_test_in(model, trial::Context::Window, effects, seed)
}

/// [`hysteresis_test`] with the model run as `context` says (each path a trial).
pub fn hysteresis_test_in(model: &Surrogate, context: trial::Context, effects: &crate::rig::effects::Effects, seed: u64) -> Vec<HysteresisRow> {
    use crate::rig::{RigParams, Twin};
    crate::protocol::hysteresis_test_paths()
        .iter()
        .map(|spec| {
            let runs: Vec<TrialLog> = (0..HYSTERESIS_RUNS).map(|k| Twin::new(RigParams::with_effects(effects), seed.wrapping_add(k)).run_trial(spec)).collect();
            let end = |log: &TrialLog| log.samples.last().map(|s| [s.x_mm, s.y_mm]).expect("paths are not empty");
            let real = end(&crate::protocol::mean_of_runs(&runs));
            let spread = runs
                .iter()
                .map(|log| {
                    let e = end(log);
                    libm::hypot(e[0] - real[0], e[1] - real[1])
                })
                .fold(0.0, f64::max);
            let pred = *model.predict_in(context, &spec.commands).last().expect("one per command");
            HysteresisRow {
                path: spec.name.clone(),
                real_mm: real,
                real_spread_mm: spread,
                pred_mm: pred,
                error_mm: libm::hypot(pred[0] - real[0], pred[1] - real[1]),
            }
        })
        .collect()
}
