//! The grey-box surrogate (`catheter train lstm --play`): play operators (backlash, the
//! one-threshold Prandtl-Ishlinskii operator) on the commands feeding the network, which
//! learns the rest of the rig from them. A play holds hysteresis as a mechanism: wherever the
//! commands turn back it makes a minor loop of its width, also where the training logs made
//! none, and its state carries the history beyond the network's window.
//!
//! The network keeps its three inputs and loses nothing the commands say. Servo2's channel
//! carries Servo2 plus Servo1's lag behind its play ([`CommandKind::CoupledPlay`]) while
//! Servo1's carries Servo1 as commanded: on the paper's rig, where Servo2 follows Servo1 (the
//! coupled pair turning the magnets), that is Servo1 through its play; on a rig with one
//! actuator (Servo2 held) it is the held value plus the lag. A rig whose Servo2 moves on its
//! own has no channel to spare: there the play is on Servo1's own command ([`play_chain_for`]).
//! Servo3's channel carries Servo3 through its own play (none where its width is 0). The operators are kept in the
//! model file as its [`Calibration`], so every consumer that runs a calibrated model (the
//! environment, the page, `diagnose`, `validate`) runs the grey-box model the same way,
//! natively and in wasm.

use super::calibration::Calibration;
use super::operators::{CommandKind, Operator};
use crate::log::{ServoRanges, TrialLog};
use crate::rig::effects::ServoId;

use super::lookup::PlayLookup;

/// How the plays' widths are set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PlayWidths {
    /// Chosen on the training logs as [`PlayLookup`] chooses them (two-fold cross-validation
    /// of the play and the memoryless table, 0-12 deg in 1 deg steps).
    Fit,
    /// Given: Servo1's and Servo3's total widths, deg.
    Deg([f64; 2]),
}

impl std::str::FromStr for PlayWidths {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "fit" {
            return Ok(PlayWidths::Fit);
        }
        let parts: Vec<&str> = s.split(',').collect();
        let bad = || format!("'{s}' is not 'fit' or two widths in deg (Servo1,Servo3), e.g. 6,4");
        if parts.len() != 2 {
            return Err(bad());
        }
        let w: Vec<f64> = parts.iter().map(|p| p.trim().parse::<f64>().map_err(|_| bad())).collect::<Result<_, _>>()?;
        if w.iter().any(|w| !w.is_finite() || *w < 0.0) {
            return Err(format!("'{s}': a play's width is a finite number of deg, at least 0"));
        }
        Ok(PlayWidths::Deg([w[0], w[1]]))
    }
}

impl PlayWidths {
    /// The widths (Servo1, Servo3), deg, for training logs `logs` of a rig whose servos span
    /// `ranges`.
    pub fn resolve(self, logs: &[TrialLog], ranges: &ServoRanges) -> [f64; 2] {
        match self {
            PlayWidths::Fit => PlayLookup::fit_in(logs, ranges).widths_deg,
            PlayWidths::Deg(w) => w,
        }
    }
}

/// The chain of plays of `widths_deg` (Servo1's into Servo2's channel, Servo3's on its own);
/// a zero width is left out.
pub fn play_chain(widths_deg: [f64; 2]) -> Calibration {
    chain_of(widths_deg, true)
}

/// [`play_chain`] for a rig whose training logs are `logs`: where Servo2 follows Servo1 or is
/// held in every log, as [`play_chain`]; else Servo1's play on its own command.
pub fn play_chain_for(widths_deg: [f64; 2], logs: &[TrialLog]) -> Calibration {
    use super::operators::servo2_follows;
    let spare = logs.iter().all(|l| {
        let c: Vec<[f64; 3]> = l.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect();
        servo2_follows(&c) || c.iter().all(|u| u[1] == c[0][1])
    });
    chain_of(widths_deg, spare)
}

/// The plays of `widths_deg`, Servo1's in Servo2's channel where that channel is `spare`, else
/// on Servo1's own command.
fn chain_of(widths_deg: [f64; 2], spare: bool) -> Calibration {
    let mut c = Calibration::default();
    if widths_deg[0] > 0.0 {
        let (kind, name) = if spare {
            (CommandKind::CoupledPlay, format!("play servo=1 deg={} (in Servo2's channel)", widths_deg[0]))
        } else {
            (CommandKind::Backlash, format!("play servo=1 deg={}", widths_deg[0]))
        };
        c.operators.push(Operator::Command { kind, servo: Some(ServoId::S1), theta: widths_deg[0], mid_deg: 0.0, speed_deg_s: None });
        c.names.push(name);
    }
    if widths_deg[1] > 0.0 {
        c.operators.push(Operator::Command { kind: CommandKind::Backlash, servo: Some(ServoId::S3), theta: widths_deg[1], mid_deg: 0.0, speed_deg_s: None });
        c.names.push(format!("play servo=3 deg={}", widths_deg[1]));
    }
    c
}

/// `logs` with their commands through `chain` (what the network of a grey-box model trains on).
pub fn through(chain: &Calibration, logs: &[TrialLog]) -> Vec<TrialLog> {
    logs.iter()
        .map(|l| {
            let t: Vec<f64> = l.samples.iter().map(|s| s.t_s).collect();
            let c: Vec<[f64; 3]> = l.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect();
            let samples = chain
                .commands(&t, &c)
                .into_iter()
                .zip(&l.samples)
                .map(|(c, s)| crate::log::Sample { servo1_deg: c[0], servo2_deg: c[1], servo3_deg: c[2], ..*s })
                .collect();
            TrialLog { samples }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_parse_and_bad_ones_are_named() {
        assert_eq!("fit".parse::<PlayWidths>(), Ok(PlayWidths::Fit));
        assert_eq!("6, 4".parse::<PlayWidths>(), Ok(PlayWidths::Deg([6.0, 4.0])));
        assert!("6".parse::<PlayWidths>().unwrap_err().contains("two widths"));
        assert!("6,-1".parse::<PlayWidths>().unwrap_err().contains("at least 0"));
    }

    #[test]
    fn the_chain_keeps_servo1_and_plays_it_in_servo2s_channel() {
        let chain = play_chain([4.0, 2.0]);
        assert_eq!(chain.names.len(), 2);
        let log = TrialLog {
            samples: [0.0, 4.0, 8.0, 6.0, 2.0]
                .iter()
                .enumerate()
                .map(|(k, &a)| crate::log::Sample { t_s: 0.1 * k as f64, servo1_deg: a, servo2_deg: a + 180.0, servo3_deg: a, x_mm: 0.0, y_mm: 0.0 })
                .collect(),
        };
        let played = &through(&chain, std::slice::from_ref(&log))[0];
        let col = |f: fn(&crate::log::Sample) -> f64| played.samples.iter().map(f).collect::<Vec<f64>>();
        assert_eq!(col(|s| s.servo1_deg), vec![0.0, 4.0, 8.0, 6.0, 2.0], "Servo1 as commanded");
        assert_eq!(col(|s| s.servo2_deg), vec![180.0, 182.0, 186.0, 186.0, 184.0], "a play of 4 deg lags by 2 and holds on reversal");
        assert_eq!(col(|s| s.servo3_deg), vec![0.0, 3.0, 7.0, 7.0, 3.0], "Servo3 through its play of 2 deg");
        assert!(play_chain([0.0, 0.0]).is_empty());
    }
}
