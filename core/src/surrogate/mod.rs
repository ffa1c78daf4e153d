//! The LSTM surrogate of the rig (paper section III): servo commands in, tip position out.
//!
//! - [`net`]: the network in burn, exactly the paper's: input `[N, 10, 3]` (Servo1, Servo2,
//!   Servo3 min-max scaled to [0, 1]), two stacked LSTM layers of 64 units with dropout 0.2
//!   between them, a dense layer to 2 outputs, output `[N, 10, 2]` (X, Y scaled). Its
//!   parameters use PyTorch's names and layout, so weights move to and from PyTorch as they are.
//! - [`scaling`]: the min-max scaling, saved with the weights.
//! - [`windows`]: sliding 10-step windows over trial logs, zero padded at a trial's start.
//! - [`weights`]: the model file (safetensors, PyTorch names, scaling and provenance as metadata).
//! - [`fast`]: the same forward pass in plain Rust, for hot loops and bit-identical wasm.
//! - [`metrics`]: the paper's tables I-III and the hysteresis test.
//! - `train` (feature `train`): the paper's training loop (Adam, ReduceLROnPlateau, early stopping).
//! - [`trial`]: the stateful surrogate, run over a whole trial from its start (`--context trial`).
//!
//! [`Surrogate`] ties the network and its scaling together and predicts in mm from commands in
//! deg, in the paper's windowed mode or in a stateful single-step mode.

#[cfg(feature = "train")]
pub mod bptt;
pub mod fast;
pub mod metrics;
pub mod net;
pub mod scaling;
#[cfg(feature = "train")]
pub mod train;
pub mod trial;
pub mod weights;
pub mod windows;

use burn::prelude::*;
use burn::tensor::TensorData;

use crate::diagnose::calibration::Calibration;
use crate::log::TrialLog;
use crate::rig::ServoCommand;
use metrics::HysteresisRow;
pub use net::{LstmNet, NetConfig, NetState};
pub use scaling::Scaling;

/// The CPU device the surrogate runs on by default: burn-ndarray in wasm (the page), flex
/// natively (the faster of the two in `catheter bench`).
#[allow(deprecated)]
pub fn cpu_device() -> Device {
    #[cfg(target_arch = "wasm32")]
    {
        Device::ndarray()
    }
    #[cfg(not(target_arch = "wasm32"))]
    {
        Device::flex()
    }
}

/// Window length of the paper's model, steps (1 s at 10 Hz).
pub const WINDOW: usize = 10;

/// The surrogate: the network, its scaling and the device it runs on.
#[derive(Debug, Clone)]
pub struct Surrogate {
    /// The network.
    pub net: LstmNet,
    /// Min-max scaling of inputs and outputs.
    pub scaling: Scaling,
    /// The device the network lives on.
    pub device: Device,
    /// The operators in place around the network (`catheter calibrate`; empty: none).
    pub calibration: Calibration,
}

impl Surrogate {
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
            trial::Context::Trial => {
                let lstm = fast::FastLstm::from_net(&self.net);
                logs.iter()
                    .flat_map(|l| {
                        let x: Vec<[f32; 3]> = l.samples.iter().map(|s| self.scaling.input_raw([s.servo1_deg, s.servo2_deg, s.servo3_deg])).collect();
                        let y0 = l.samples.first().map_or([0.0; 2], |s| self.scaling.output(s.x_mm, s.y_mm));
                        trial::predict_scaled_from(&lstm, &x, start, y0).into_iter().map(|y| self.scaling.output_mm(y[0], y[1]))
                    })
                    .collect()
            }
        }
    }

    /// Predict the tip after each command of a trial as a model of `context` runs.
    pub fn predict_in(&self, context: trial::Context, commands: &[ServoCommand]) -> Vec<[f64; 2]> {
        match context {
            trial::Context::Window => self.predict_windows(commands),
            trial::Context::Trial => trial::predict_commands(&fast::FastLstm::from_net(&self.net), &self.scaling, &[commands]),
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

    /// Windowed prediction over trials of already scaled inputs.
    pub fn predict_scaled(&self, trials: &[Vec<[f32; 3]>]) -> Vec<[f64; 2]> {
        const CHUNK: usize = 2048;
        let mut inputs: Vec<f32> = Vec::new();
        let mut out = Vec::new();
        let mut rows = 0;
        for scaled in trials {
            for end in 0..scaled.len() {
                windows::push_window(scaled, end, &mut inputs);
                rows += 1;
                if rows == CHUNK {
                    out.extend(self.run_last(&inputs, rows));
                    inputs.clear();
                    rows = 0;
                }
            }
        }
        if rows > 0 {
            out.extend(self.run_last(&inputs, rows));
        }
        out
    }

    /// Run `rows` scaled windows (`rows * WINDOW * 3` values) and return each window's last
    /// output, in mm.
    pub fn run_last(&self, inputs: &[f32], rows: usize) -> Vec<[f64; 2]> {
        let x = Tensor::<3>::from_data(TensorData::new(inputs.to_vec(), [rows, WINDOW, 3]), &self.device);
        let y = self.net.forward(x).slice([0..rows, WINDOW - 1..WINDOW, 0..2]);
        let v = y.into_data().try_to_vec::<f32>().expect("f32 output");
        v.chunks_exact(2).map(|p| self.scaling.output_mm(p[0], p[1])).collect()
    }

    /// Stateful mode: feed one command, carrying the LSTM's (h, c) from the previous call
    /// instead of re-reading a window. Start with `state = None`.
    pub fn step(&self, command: &ServoCommand, state: Option<NetState>) -> ([f64; 2], NetState) {
        self.step_scaled(self.scaling.input(command), state)
    }

    /// [`Self::step`] from already scaled inputs.
    pub fn step_scaled(&self, input: [f32; 3], state: Option<NetState>) -> ([f64; 2], NetState) {
        let x = Tensor::<2>::from_data(TensorData::new(input.to_vec(), [1, 3]), &self.device);
        let (y, state) = self.net.step(x, state);
        let v = y.into_data().try_to_vec::<f32>().expect("f32 output");
        (self.scaling.output_mm(v[0], v[1]), state)
    }

    /// The stateful mode over a whole trial, from a zero state.
    pub fn predict_stateful(&self, commands: &[ServoCommand]) -> Vec<[f64; 2]> {
        let mut state = None;
        commands
            .iter()
            .map(|c| {
                let (p, s) = self.step(c, state.take());
                state = Some(s);
                p
            })
            .collect()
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
