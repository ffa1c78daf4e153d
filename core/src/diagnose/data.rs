//! The logs as the diagnosis reads them, and the surrogate's prediction of them.
//!
//! A [`Trial`] holds one log's commands, timestamps and tracked positions. The [`Predictor`]
//! runs the surrogate's windowed forward pass ([`crate::surrogate::fast`]) over any command
//! sequence, so that an operator on the commands (a latency, a gear play) can be tried by
//! predicting the trials again with the operated commands. Natively the windows run on all
//! cores (each window alone, so the bits do not depend on the split); in wasm in turn.

use crate::log::TrialLog;
use crate::surrogate::fast::{BatchState, FastLstm};
use crate::surrogate::windows::window_sample;
use crate::surrogate::{Scaling, Surrogate, WINDOW};

/// One trial log: per sample the time (s), the three servo values as logged (deg) and the
/// tracked tip (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// The file it came from (for messages and the report).
    pub name: String,
    /// Timestamps, s (session time: they may run on across trials).
    pub t_s: Vec<f64>,
    /// Servo1, Servo2, Servo3 per sample, deg.
    pub cmd_deg: Vec<[f64; 3]>,
    /// Tracked X, Y per sample, mm.
    pub obs_mm: Vec<[f64; 2]>,
}

impl Trial {
    /// The trial of a parsed log.
    pub fn of(name: &str, log: &TrialLog) -> Trial {
        Trial {
            name: name.to_string(),
            t_s: log.samples.iter().map(|s| s.t_s).collect(),
            cmd_deg: log.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect(),
            obs_mm: log.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect(),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when the trial has no sample.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Per sample, how many consecutive samples up to it hold its command (1 where it changed).
    pub fn held_runs(&self) -> Vec<usize> {
        let mut run = 0;
        (0..self.len())
            .map(|k| {
                run = if k > 0 && self.cmd_deg[k] == self.cmd_deg[k - 1] { run + 1 } else { 1 };
                run
            })
            .collect()
    }
}

/// The surrogate's windowed prediction, ready to be run many times.
#[derive(Clone, Debug)]
pub struct Predictor {
    fast: FastLstm,
    /// The model's min-max scaling (its input ranges say which commands it was trained on).
    pub scaling: Scaling,
}

/// Windows per batch of the forward pass.
const BATCH: usize = 128;

impl Predictor {
    /// The predictor of a loaded surrogate.
    pub fn new(model: &Surrogate) -> Predictor {
        Predictor { fast: FastLstm::from_net(&model.net), scaling: model.scaling.clone() }
    }

    /// The tip (mm) after every command of every trial, each from the window of the last
    /// [`WINDOW`] commands, zero padded before the trial's start: the paper's windowed model.
    pub fn predict(&self, trials: &[Vec<[f64; 3]>]) -> Vec<Vec<[f64; 2]>> {
        let mut windows: Vec<[[f32; 3]; WINDOW]> = Vec::with_capacity(trials.iter().map(Vec::len).sum());
        for cmds in trials {
            let scaled: Vec<[f32; 3]> = cmds.iter().map(|c| self.scaling.input_raw(*c)).collect();
            for end in 0..scaled.len() {
                windows.push(core::array::from_fn(|k| window_sample(end, k).map_or([0.0; 3], |i| scaled[i])));
            }
        }
        let flat = self.run(&windows);
        let mut out = Vec::with_capacity(trials.len());
        let mut at = 0;
        for cmds in trials {
            out.push(flat[at..at + cmds.len()].to_vec());
            at += cmds.len();
        }
        out
    }

    fn run(&self, windows: &[[[f32; 3]; WINDOW]]) -> Vec<[f64; 2]> {
        let batch = |chunk: &[[[f32; 3]; WINDOW]]| {
            let (mut state, mut out) = (BatchState::default(), Vec::with_capacity(chunk.len()));
            self.fast.window_batch(chunk, &mut state, &mut out);
            out.into_iter().map(|p| self.scaling.output_mm(p[0], p[1])).collect::<Vec<_>>()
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
}
