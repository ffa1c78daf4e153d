//! A calibration: the operators a diagnosis found, kept in place around the surrogate so that
//! it predicts the rig it was diagnosed on (`catheter calibrate`). Saved in the model file's
//! metadata (`calibration`), so every consumer that loads the file (the environment, the
//! page, `diagnose`, `run --link`) runs the calibrated model.
//!
//! The chain is read as a diagnosis's prior: the commands pass through each command operator
//! in order, then the surrogate, then the tip through each position operator in reverse order
//! (the first operator is the outermost). Every operator is causal, so a plant that keeps an
//! episode's commands can apply the chain step by step and get what the whole sequence gives.

use serde::{Deserialize, Serialize};

use super::operators::{chain_commands, chain_tip, Operator};

/// The operators around the surrogate, outermost first.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The chain (no [`Operator::Identity`]).
    pub operators: Vec<Operator>,
    /// What each operator is, for people (`latency s=0.2`), in the same order.
    pub names: Vec<String>,
}

impl Calibration {
    /// This chain around `inner` (which stays innermost, next to the network).
    pub fn around(mut self, inner: &Calibration) -> Calibration {
        self.operators.extend(inner.operators.iter().cloned());
        self.names.extend(inner.names.iter().cloned());
        self
    }

    /// Whether there is nothing in place.
    pub fn is_empty(&self) -> bool {
        self.operators.is_empty()
    }

    /// The commands at times `t_s` as the surrogate sees them through the chain.
    pub fn commands(&self, t_s: &[f64], cmd: &[[f64; 3]]) -> Vec<[f64; 3]> {
        chain_commands(&self.operators, t_s, cmd)
    }

    /// The surrogate's predicted tip `p` (mm) at session time `t_s` through the chain.
    pub fn tip(&self, p: [f64; 2], t_s: f64) -> [f64; 2] {
        chain_tip(&self.operators, p, t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::effects::ServoId;
    use crate::surrogate::operators::{CommandKind, PositionKind};

    fn chain() -> Calibration {
        Calibration {
            operators: vec![
                Operator::Command { kind: CommandKind::Latency, servo: None, theta: 0.2, mid_deg: 0.0, speed_deg_s: None },
                Operator::Command { kind: CommandKind::Backlash, servo: Some(ServoId::S1), theta: 4.0, mid_deg: -45.0, speed_deg_s: None },
                Operator::Position { kind: PositionKind::Offset, theta: vec![0.5, -0.25], centre_mm: [0.0, 0.0] },
            ],
            names: vec!["latency".into(), "backlash".into(), "camera_offset".into()],
        }
    }

    #[test]
    fn the_chain_is_causal_so_a_plant_can_apply_it_step_by_step() {
        let c = chain();
        let t: Vec<f64> = (0..40).map(|k| 0.1 * k as f64).collect();
        let cmd: Vec<[f64; 3]> = (0..40).map(|k| [-45.0 + 10.0 * (0.3 * k as f64).sin(), 135.0 + 10.0 * (0.3 * k as f64).sin(), 20.0 + k as f64]).collect();
        let whole = c.commands(&t, &cmd);
        for n in 1..=40 {
            assert_eq!(c.commands(&t[..n], &cmd[..n])[n - 1], whole[n - 1], "a prefix gives the same last command");
        }
        // So does a latency below one period on slewing servos, on a log's uneven times.
        let slewed = Calibration {
            operators: vec![Operator::Command { kind: CommandKind::Latency, servo: None, theta: 0.06, mid_deg: 0.0, speed_deg_s: Some(150.0) }],
            names: vec!["latency".into()],
        };
        let jittered: Vec<f64> = (0..40).map(|k| 0.1 * k as f64 + 0.013 * (1.7 * k as f64).sin()).collect();
        let big: Vec<[f64; 3]> = cmd.iter().map(|c| [c[0] * 3.0, c[1] * 3.0, c[2]]).collect();
        let all = slewed.commands(&jittered, &big);
        assert_ne!(all, big, "a step of 30 deg is not reached in the period's last 40 ms");
        for n in 1..=40 {
            assert_eq!(slewed.commands(&jittered[..n], &big[..n])[n - 1], all[n - 1], "a prefix gives the same last command");
        }
        // Two steps of delay, then the play of 4 deg on Servo1 (Servo2 follows it).
        assert_eq!(whole[0], cmd[0]);
        assert!((whole[10][2] - cmd[8][2]).abs() < 1e-9);
        assert!((whole[10][1] - whole[10][0] - 180.0).abs() < 1e-9);
        assert_eq!(c.tip([1.0, 2.0], 3.0), [1.5, 1.75]);
    }

    #[test]
    fn a_calibration_round_trips_through_json() {
        let c = chain();
        let back: Calibration = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
