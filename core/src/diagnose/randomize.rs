//! Domain randomisation over the diagnosis's command operators: the comparison for a
//! calibration (`catheter train td3 --randomize SPEC`). Each training episode draws every
//! operator's parameter from its range and runs the surrogate with them in place, so that the
//! controller learns for any rig in the ranges instead of for the one the diagnosis measured.
//!
//! SPEC: comma-separated `NAME:KEY=LO..HI[:servo=1|3]`, with NAME and KEY among `latency:s`,
//! `backlash:deg`, `deadband:deg`, `gain:percent`, `offset:deg` (servo 1 by default; the
//! latency delays every servo), e.g. `latency:s=0..0.3,deadband:deg=0..2`.

use super::calibration::Calibration;
use super::fit::{CommandKind, Operator};
use crate::rig::effects::ServoId;
use crate::rng::Rng;

/// One operator's range.
#[derive(Clone, Debug, PartialEq)]
pub struct Range {
    /// Which operator.
    pub kind: CommandKind,
    /// Its servo (`None` for the latency).
    pub servo: Option<ServoId>,
    /// Lowest and highest parameter (s, deg or percent).
    pub lo: f64,
    /// Highest parameter.
    pub hi: f64,
}

/// The ranges of a randomisation.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Randomization {
    /// One per operator, outermost first.
    pub ranges: Vec<Range>,
}

impl Randomization {
    /// Parse a SPEC (see the module's doc); errors name the part at fault.
    pub fn parse(spec: &str) -> Result<Randomization, String> {
        let mut ranges = Vec::new();
        for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let mut fields = part.split(':');
            let name = fields.next().unwrap_or_default();
            let (kind, key) = match name {
                "latency" => (CommandKind::Latency, "s"),
                "backlash" => (CommandKind::Backlash, "deg"),
                "deadband" => (CommandKind::Deadband, "deg"),
                "gain" => (CommandKind::Gain, "percent"),
                "offset" => (CommandKind::Offset, "deg"),
                _ => return Err(format!("'{part}': unknown operator '{name}' (latency, backlash, deadband, gain, offset)")),
            };
            let (mut lo_hi, mut servo) = (None, (kind != CommandKind::Latency).then_some(ServoId::S1));
            for f in fields {
                let (k, v) = f.split_once('=').ok_or_else(|| format!("'{part}': '{f}' is not KEY=VALUE"))?;
                match k {
                    "servo" if kind != CommandKind::Latency => {
                        servo = Some(match v {
                            "1" => ServoId::S1,
                            "3" => ServoId::S3,
                            _ => return Err(format!("'{part}': servo is 1 or 3, not '{v}'")),
                        })
                    }
                    k if k == key => {
                        let (a, b) = v.split_once("..").ok_or_else(|| format!("'{part}': {key} takes a range LO..HI, not '{v}'"))?;
                        let num = |x: &str| x.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("'{part}': '{x}' is not a number"));
                        let (lo, hi) = (num(a)?, num(b)?);
                        if lo > hi || (kind != CommandKind::Gain && kind != CommandKind::Offset && lo < 0.0) {
                            return Err(format!("'{part}': the range {lo}..{hi} is empty or negative"));
                        }
                        lo_hi = Some((lo, hi));
                    }
                    _ => {
                        return Err(format!(
                            "'{part}': unknown key '{k}' (expected {key}=LO..HI{})",
                            if kind == CommandKind::Latency { "" } else { " and servo=1|3" }
                        ))
                    }
                }
            }
            let (lo, hi) = lo_hi.ok_or_else(|| format!("'{part}': no range ({key}=LO..HI)"))?;
            ranges.push(Range { kind, servo, lo, hi });
        }
        if ranges.is_empty() {
            return Err("an empty randomisation".into());
        }
        Ok(Randomization { ranges })
    }

    /// The operators of the episode `seed`: each parameter uniform in its range. `mid_deg`
    /// is each servo's mid-range (Servo1, Servo3), about which a gain acts.
    pub fn draw(&self, seed: u64, mid_deg: [f64; 2]) -> Calibration {
        let mut rng = Rng::derive(seed, 0xd0a);
        let operators: Vec<Operator> = self
            .ranges
            .iter()
            .map(|r| {
                let theta = r.lo + (r.hi - r.lo) * rng.uniform();
                let mid = match r.servo {
                    Some(ServoId::S3) => mid_deg[1],
                    _ => mid_deg[0],
                };
                Operator::Command { kind: r.kind, servo: r.servo, theta, mid_deg: mid, speed_deg_s: None }
            })
            .collect();
        let names = operators.iter().map(|o| format!("{o:?}")).collect();
        Calibration { operators, names }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_parses_and_its_faults_are_named() {
        let r = Randomization::parse("latency:s=0..0.3, deadband:deg=0..2:servo=3").unwrap();
        assert_eq!(r.ranges.len(), 2);
        assert_eq!((r.ranges[1].kind, r.ranges[1].servo, r.ranges[1].hi), (CommandKind::Deadband, Some(ServoId::S3), 2.0));
        for (bad, says) in [
            ("lag:s=0..1", "unknown operator"),
            ("latency:deg=0..1", "unknown key"),
            ("latency:s=0.3..0.1", "empty"),
            ("backlash:deg=1", "range"),
            ("backlash:deg=0..x", "not a number"),
            ("", "empty"),
        ] {
            let e = Randomization::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn draws_are_fixed_by_the_seed_and_lie_in_their_ranges() {
        let r = Randomization::parse("latency:s=0..0.3,backlash:deg=2..6").unwrap();
        let theta = |c: &Calibration| c.operators.iter().map(|o| if let Operator::Command { theta, .. } = o { *theta } else { f64::NAN }).collect::<Vec<_>>();
        let a = r.draw(7, [-45.0, 44.0]);
        assert_eq!(a, r.draw(7, [-45.0, 44.0]));
        assert_ne!(theta(&a), theta(&r.draw(8, [-45.0, 44.0])));
        for s in 0..200 {
            let t = theta(&r.draw(s, [-45.0, 44.0]));
            assert!((0.0..=0.3).contains(&t[0]) && (2.0..=6.0).contains(&t[1]), "{t:?}");
        }
    }
}
