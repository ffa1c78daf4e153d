//! The paper's accuracy tables (I-III): RMSE and MAE overall and per axis, the fraction of
//! samples within 1, 2 and 3 mm (Euclidean), the largest error; and the hysteresis test.

use serde::{Deserialize, Serialize};

use crate::log::TrialLog;

/// Per-axis and overall figures, mm.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Axes {
    /// Both axes together.
    pub overall: f64,
    /// X.
    pub x: f64,
    /// Y.
    pub y: f64,
}

/// Fractions of samples within a Euclidean error.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    /// Within 1 mm.
    pub le_1mm: f64,
    /// Within 2 mm.
    pub le_2mm: f64,
    /// Within 3 mm.
    pub le_3mm: f64,
}

/// Tables I-III.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    /// RMSE; overall = sqrt of the mean over both axes' squared errors.
    pub rmse_mm: Axes,
    /// MAE; overall = mean over both axes' absolute errors.
    pub mae_mm: Axes,
    /// Coverage.
    pub coverage: Coverage,
    /// Largest Euclidean error.
    pub max_abs_error_mm: f64,
    /// Samples compared.
    pub samples: usize,
}

impl Accuracy {
    /// Compare predictions with measurements (both mm, same order).
    pub fn of(pred: &[[f64; 2]], real: &[[f64; 2]]) -> Accuracy {
        assert_eq!(pred.len(), real.len(), "one prediction per sample");
        let n = pred.len().max(1) as f64;
        let (mut sx, mut sy, mut ax, mut ay, mut c1, mut c2, mut c3, mut mx) = (0.0, 0.0, 0.0, 0.0, 0, 0, 0, 0.0f64);
        for (p, r) in pred.iter().zip(real) {
            let (dx, dy) = (p[0] - r[0], p[1] - r[1]);
            sx += dx * dx;
            sy += dy * dy;
            ax += dx.abs();
            ay += dy.abs();
            let e = (dx * dx + dy * dy).sqrt();
            c1 += (e <= 1.0) as usize;
            c2 += (e <= 2.0) as usize;
            c3 += (e <= 3.0) as usize;
            mx = mx.max(e);
        }
        Accuracy {
            rmse_mm: Axes { overall: ((sx + sy) / (2.0 * n)).sqrt(), x: (sx / n).sqrt(), y: (sy / n).sqrt() },
            mae_mm: Axes { overall: (ax + ay) / (2.0 * n), x: ax / n, y: ay / n },
            coverage: Coverage { le_1mm: c1 as f64 / n, le_2mm: c2 as f64 / n, le_3mm: c3 as f64 / n },
            max_abs_error_mm: mx,
            samples: pred.len(),
        }
    }
}

/// Where the error lies: the samples whose whole window holds one command (a window model sees
/// the same input for all of them, so what history does to the tip beyond the window shows up
/// here as error no such model can remove) against the rest, and how concentrated the error is.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorSplit {
    /// Samples whose last [`super::WINDOW`] commands are all equal.
    pub held_samples: usize,
    /// Their RMSE (overall, as in [`Accuracy`]).
    pub held_rmse_mm: f64,
    /// The other samples.
    pub moving_samples: usize,
    /// Their RMSE.
    pub moving_rmse_mm: f64,
    /// Share of the summed squared error carried by the worst 1 % of samples.
    pub worst_1pct_share: f64,
}

impl ErrorSplit {
    /// Split the errors of `pred` (one prediction per sample of `logs`, in order); a window
    /// never reaches back across the start of a trial.
    pub fn of(pred: &[[f64; 2]], logs: &[TrialLog]) -> ErrorSplit {
        let samples = logs.iter().flat_map(|l| l.samples.iter().enumerate());
        assert_eq!(pred.len(), logs.iter().map(|l| l.samples.len()).sum::<usize>(), "one prediction per sample");
        let (mut held, mut moving) = ((0usize, 0.0f64), (0usize, 0.0f64));
        let mut sq = Vec::with_capacity(pred.len());
        // Consecutive samples of one command ending at this one, within its trial.
        let (mut run, mut last) = (0usize, [f64::NAN; 3]);
        for ((k, s), p) in samples.zip(pred) {
            let cmd = [s.servo1_deg, s.servo2_deg, s.servo3_deg];
            run = if k == 0 || cmd != last { 1 } else { run + 1 };
            last = cmd;
            let e2 = (p[0] - s.x_mm).powi(2) + (p[1] - s.y_mm).powi(2);
            let bin = if run >= super::WINDOW { &mut held } else { &mut moving };
            bin.0 += 1;
            bin.1 += e2;
            sq.push(e2);
        }
        let rmse = |(n, s): (usize, f64)| if n == 0 { 0.0 } else { (s / (2.0 * n as f64)).sqrt() };
        sq.sort_by(|a, b| b.total_cmp(a));
        let total: f64 = sq.iter().sum();
        let worst: f64 = sq[..sq.len() / 100].iter().sum();
        ErrorSplit {
            held_samples: held.0,
            held_rmse_mm: rmse(held),
            moving_samples: moving.0,
            moving_rmse_mm: rmse(moving),
            worst_1pct_share: if total > 0.0 { worst / total } else { 0.0 },
        }
    }
}

/// One approach of the hysteresis test: where the twin ended and where the model says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HysteresisRow {
    /// Path name (forward sweep, reverse sweep, sinusoid).
    pub path: String,
    /// The twin's end point, mm: the mean over [`super::HYSTERESIS_RUNS`] runs.
    pub real_mm: [f64; 2],
    /// The largest distance of one run's end point from that mean, mm.
    pub real_spread_mm: f64,
    /// The model's end point, mm.
    pub pred_mm: [f64; 2],
    /// Euclidean distance between them, mm.
    pub error_mm: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::Sample;

    /// A trial of `n` samples at one command, tip at the origin.
    fn held_trial(n: usize) -> TrialLog {
        let s = Sample { t_s: 0.0, servo1_deg: 1.0, servo2_deg: 2.0, servo3_deg: 3.0, x_mm: 0.0, y_mm: 0.0 };
        TrialLog { samples: vec![s; n] }
    }

    #[test]
    fn error_split_bins_held_windows_per_trial_and_finds_the_worst_percent() {
        // Two trials of 12 samples, one command each: samples 9, 10, 11 of each are held; a
        // new trial restarts the count even with the same command.
        let logs = [held_trial(12), held_trial(12)];
        // Held samples are 0.3 mm off in X, moving ones 0.1 mm, one moving sample 10 mm.
        let pred: Vec<[f64; 2]> = (0..24)
            .map(|k| {
                [
                    if k % 12 >= 9 {
                        0.3
                    } else if k == 4 {
                        10.0
                    } else {
                        0.1
                    },
                    0.0,
                ]
            })
            .collect();
        let s = ErrorSplit::of(&pred, &logs);
        assert_eq!((s.held_samples, s.moving_samples), (6, 18));
        assert!((s.held_rmse_mm - (0.09f64 / 2.0).sqrt()).abs() < 1e-12);
        let moving = ((17.0 * 0.01 + 100.0) / 36.0f64).sqrt();
        assert!((s.moving_rmse_mm - moving).abs() < 1e-12);
        // 1 % of 24 samples rounds down to none.
        assert_eq!(s.worst_1pct_share, 0.0);
        let p: Vec<[f64; 2]> = (0..200).map(|k| [if k < 2 { 3.0 } else { 1.0 }, 0.0]).collect();
        let s = ErrorSplit::of(&p, &[held_trial(200)]);
        assert!((s.worst_1pct_share - 18.0 / (18.0 + 198.0)).abs() < 1e-12);
    }
}
