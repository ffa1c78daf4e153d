//! The paper's accuracy tables (I-III): RMSE and MAE overall and per axis, the fraction of
//! samples within 1, 2 and 3 mm (Euclidean), the largest error; and the hysteresis test.

use serde::{Deserialize, Serialize};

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

/// One approach of the hysteresis test: where the twin ended and where the model says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HysteresisRow {
    /// Path name (forward sweep, reverse sweep, sinusoid).
    pub path: String,
    /// The twin's end point, mm.
    pub real_mm: [f64; 2],
    /// The model's end point, mm.
    pub pred_mm: [f64; 2],
    /// Euclidean distance between them, mm.
    pub error_mm: f64,
}
