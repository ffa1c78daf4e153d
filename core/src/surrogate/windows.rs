//! Sliding windows over trial logs: the window ending at sample `k` holds the scaled commands
//! of samples `k-9..=k`, zero padded before the trial's first sample, as the paper's
//! environment feeds the model. Targets are the positions at the same steps; padded steps are
//! masked out of the loss.

use super::{Scaling, WINDOW};
use crate::log::TrialLog;

/// The sample at step `k` (0-based) of the window ending at sample `end`, or `None` where the
/// window reaches before the trial's first sample (padding).
pub fn window_sample(end: usize, k: usize) -> Option<usize> {
    (end + k + 1).checked_sub(WINDOW)
}

/// Append the window ending at `end` (zero padded before index 0) to `out`.
pub fn push_window(scaled: &[[f32; 3]], end: usize, out: &mut Vec<f32>) {
    for k in 0..WINDOW {
        match window_sample(end, k) {
            Some(i) => out.extend_from_slice(&scaled[i]),
            None => out.extend_from_slice(&[0.0; 3]),
        }
    }
}

/// Every window of a set of trials, flattened: `inputs` is `[n, WINDOW, 3]`, `targets`
/// `[n, WINDOW, 2]`, `mask` `[n, WINDOW]` (1 where the step is a real sample).
#[derive(Clone, Debug, Default)]
pub struct WindowSet {
    /// Scaled commands.
    pub inputs: Vec<f32>,
    /// Scaled positions.
    pub targets: Vec<f32>,
    /// 1 for real steps, 0 for padding.
    pub mask: Vec<f32>,
}

impl WindowSet {
    /// One window per sample of every trial.
    pub fn build(logs: &[&TrialLog], scaling: &Scaling) -> WindowSet {
        let mut w = WindowSet::default();
        for log in logs {
            let x: Vec<[f32; 3]> = log.samples.iter().map(|s| scaling.input_raw([s.servo1_deg, s.servo2_deg, s.servo3_deg])).collect();
            let y: Vec<[f32; 2]> = log.samples.iter().map(|s| scaling.output(s.x_mm, s.y_mm)).collect();
            for end in 0..x.len() {
                push_window(&x, end, &mut w.inputs);
                for k in 0..WINDOW {
                    match window_sample(end, k) {
                        Some(i) => {
                            w.targets.extend_from_slice(&y[i]);
                            w.mask.push(1.0);
                        }
                        None => {
                            w.targets.extend_from_slice(&[0.0; 2]);
                            w.mask.push(0.0);
                        }
                    }
                }
            }
        }
        w
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.mask.len() / WINDOW
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.mask.is_empty()
    }

    /// The windows at `idx`, gathered into (inputs, targets, mask) buffers.
    pub fn gather(&self, idx: &[usize]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (mut x, mut y, mut m) =
            (Vec::with_capacity(idx.len() * WINDOW * 3), Vec::with_capacity(idx.len() * WINDOW * 2), Vec::with_capacity(idx.len() * WINDOW));
        for &i in idx {
            x.extend_from_slice(&self.inputs[i * WINDOW * 3..(i + 1) * WINDOW * 3]);
            y.extend_from_slice(&self.targets[i * WINDOW * 2..(i + 1) * WINDOW * 2]);
            m.extend_from_slice(&self.mask[i * WINDOW..(i + 1) * WINDOW]);
        }
        (x, y, m)
    }
}
