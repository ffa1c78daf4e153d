//! Min-max scaling (the paper's `MinMaxScaler`): each input and output to [0, 1].

use serde::{Deserialize, Serialize};

use crate::log::{ServoRanges, TrialLog};
use crate::rig::ServoCommand;

/// The ranges the network's inputs and outputs are scaled from. Saved with the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scaling {
    /// Servo1, Servo2, Servo3 ranges, deg.
    pub input_min_deg: [f64; 3],
    /// Upper ends of the input ranges, deg.
    pub input_max_deg: [f64; 3],
    /// X, Y ranges, mm.
    pub output_min_mm: [f64; 2],
    /// Upper ends of the output ranges, mm.
    pub output_max_mm: [f64; 2],
}

impl Scaling {
    /// Every range finite, each servo's lower end below its upper, each output's not above it
    /// (what a model file must hold for the scaling to be invertible).
    pub fn check(&self) -> Result<(), String> {
        for (k, (lo, hi)) in self.input_min_deg.iter().zip(&self.input_max_deg).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!("Servo{}'s range [{lo}, {hi}] deg: the lower end must be below the upper, both finite", k + 1));
            }
        }
        for (name, (lo, hi)) in ["X", "Y"].iter().zip(self.output_min_mm.iter().zip(&self.output_max_mm)) {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!("{name}'s range [{lo}, {hi}] mm: the lower end must not be above the upper, both finite"));
            }
        }
        Ok(())
    }

    /// Inputs scaled over the paper's rig's full servo ranges (so every command the env can
    /// send is in [0, 1]); outputs over the positions seen in `logs`.
    pub fn fit(logs: &[TrialLog]) -> Scaling {
        Scaling::fit_in(logs, &ServoRanges::RIG)
    }

    /// [`Scaling::fit`] for a rig whose servos span `ranges`: a servo that never moves scales
    /// to a constant input (the inputs are scaled over the ranges, never over the data).
    pub fn fit_in(logs: &[TrialLog], ranges: &ServoRanges) -> Scaling {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for s in logs.iter().flat_map(|l| &l.samples) {
            lo = [lo[0].min(s.x_mm), lo[1].min(s.y_mm)];
            hi = [hi[0].max(s.x_mm), hi[1].max(s.y_mm)];
        }
        Scaling { input_min_deg: ranges.min_deg, input_max_deg: ranges.max_deg, output_min_mm: lo, output_max_mm: hi }
    }

    /// A command (Servo1, Servo2 = Servo1 + 180, Servo3) scaled to [0, 1].
    pub fn input(&self, c: &ServoCommand) -> [f32; 3] {
        self.input_raw([c.servo1_deg, c.servo2_deg(), c.servo3_deg])
    }

    /// Logged servo values (deg) scaled to [0, 1].
    pub fn input_raw(&self, deg: [f64; 3]) -> [f32; 3] {
        core::array::from_fn(|i| ((deg[i] - self.input_min_deg[i]) / (self.input_max_deg[i] - self.input_min_deg[i])) as f32)
    }

    /// The servo ranges the inputs are scaled over (the rig the model was trained for).
    pub fn servo_ranges(&self) -> ServoRanges {
        ServoRanges { min_deg: self.input_min_deg, max_deg: self.input_max_deg }
    }

    /// A position (mm) scaled to [0, 1].
    pub fn output(&self, x_mm: f64, y_mm: f64) -> [f32; 2] {
        let p = [x_mm, y_mm];
        core::array::from_fn(|i| ((p[i] - self.output_min_mm[i]) / (self.output_max_mm[i] - self.output_min_mm[i])) as f32)
    }

    /// A scaled output back to mm.
    pub fn output_mm(&self, x: f32, y: f32) -> [f64; 2] {
        let v = [x, y];
        core::array::from_fn(|i| self.output_min_mm[i] + v[i] as f64 * (self.output_max_mm[i] - self.output_min_mm[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_refuses_reversed_and_non_finite_ranges() {
        let ok = Scaling { input_min_deg: [-175.0, 0.0, 0.0], input_max_deg: [85.0, 180.0, 88.0], output_min_mm: [-20.0, -35.0], output_max_mm: [50.0, 35.0] };
        assert_eq!(ok.check(), Ok(()));
        let reversed = Scaling { input_min_deg: [-175.0, 180.0, 0.0], input_max_deg: [85.0, 0.0, 88.0], ..ok.clone() };
        assert_eq!(reversed.check(), Err("Servo2's range [180, 0] deg: the lower end must be below the upper, both finite".to_string()));
        let nan = Scaling { output_max_mm: [50.0, f64::NAN], ..ok };
        assert!(nan.check().unwrap_err().starts_with("Y's range"));
    }
}
