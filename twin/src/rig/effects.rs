//! The catalogue of unmodelled effects, shared by the twin (`--effects`) and the diagnosis.
//!
//! Each effect has a stable name, physical parameters and a realistic default
//! magnitude. A list is written `name[:key=value[:key=value...]]`, comma separated, e.g.
//! `hysteresis,latency:steps=2,backlash:servo=3:deg=1.5`; `none` is the empty list.

use core::fmt;
use serde::{Deserialize, Serialize};

/// Why an effects list could not be read. Its message names the effect and the parameter.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EffectError {
    /// A name not in the catalogue.
    #[error("unknown effect '{name}' (known: {})", EFFECT_NAMES.join(", "))]
    Unknown {
        /// The name as written.
        name: String,
    },
    /// A parameter of a known effect.
    #[error("{effect}: {error}")]
    Param {
        /// The effect's name.
        effect: String,
        /// What is wrong with its parameter.
        error: ParamError,
    },
}

/// What is wrong with one `key=value` of an effect.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// Not of the form `key=value`.
    #[error("expected key=value, got '{item}'")]
    NotKeyValue {
        /// The item as written.
        item: String,
    },
    /// `servo=` other than 1 (or 2, coupled to it) or 3.
    #[error("servo must be 1 or 3, got '{value}'")]
    Servo {
        /// The value as written.
        value: String,
    },
    /// `servo=` on an effect that does not act on one servo.
    #[error("has no parameter 'servo'")]
    NoServo,
    /// A value that is not a number.
    #[error("{key}={value} is not a number")]
    NotANumber {
        /// The parameter.
        key: String,
        /// The value as written.
        value: String,
    },
    /// An infinite or NaN value.
    #[error("{key}={value} is not finite")]
    NotFinite {
        /// The parameter.
        key: String,
        /// The value as written.
        value: String,
    },
    /// A key the effect does not have.
    #[error("unknown parameter '{key}' (parameters: {known})")]
    Unknown {
        /// The key as written.
        key: String,
        /// The effect's parameters, comma separated.
        known: String,
    },
    /// A value outside its range.
    #[error("{rule}")]
    OutOfRange {
        /// The rule broken, e.g. `deg must be in [0, 20]`.
        rule: &'static str,
    },
}

/// Which actuator an effect acts on: Servo1 (which drives both magnets; Servo2 is coupled
/// to it mechanically) or Servo3 (the insertion rack).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ServoId {
    /// Servo1 (and its mechanically coupled Servo2): the magnet rotation.
    S1,
    /// Servo3: the insertion rack.
    S3,
}

impl ServoId {
    fn parse(v: &str) -> Option<Self> {
        match v {
            "1" | "2" => Some(ServoId::S1),
            "3" => Some(ServoId::S3),
            _ => None,
        }
    }
    /// 1 or 3.
    pub fn number(self) -> u8 {
        match self {
            ServoId::S1 => 1,
            ServoId::S3 => 3,
        }
    }
}

/// One effect with its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "effect", rename_all = "snake_case")]
pub enum Effect {
    /// The paper's sources of hysteresis: Coulomb friction of the catheter on its plate
    /// (rate independent) and the polymer's viscoelastic creep (rate dependent).
    Hysteresis {
        /// Friction coefficient against the catheter's wet weight (dimensionless).
        mu: f64,
        /// Stiffness of the creep (Maxwell) arm relative to the bending stiffness.
        creep: f64,
        /// Creep relaxation time, s.
        creep_s: f64,
    },
    /// The servo command reaches the servo `steps` control periods (100 ms each) late; a
    /// fraction of a period delays it within the period (resolved to the 2 ms sub-step).
    Latency {
        /// Delay in 100 ms steps (need not be whole).
        steps: f64,
    },
    /// Gear play between a servo and what it drives: a play operator of total width `deg`.
    Backlash {
        /// Servo whose gear train has play.
        servo: ServoId,
        /// Total play width in degrees.
        deg: f64,
    },
    /// The servo ignores a new command closer than `deg` to the one it holds.
    Deadband {
        /// Servo with a dead band.
        servo: ServoId,
        /// Dead band half-width in degrees.
        deg: f64,
    },
    /// The servo turns `pct` percent more than commanded about its mid-range.
    Gain {
        /// Servo with a gain error.
        servo: ServoId,
        /// Gain error in percent.
        pct: f64,
    },
    /// The servo sits `deg` degrees off its command.
    Offset {
        /// Servo with an offset.
        servo: ServoId,
        /// Offset in degrees.
        deg: f64,
    },
    /// The tracker's origin is off by (x_mm, y_mm).
    CameraOffset {
        /// Offset along X in mm.
        x_mm: f64,
        /// Offset along Y in mm.
        y_mm: f64,
    },
    /// The tracker's mm-per-pixel calibration is off by `pct` percent (about the image centre).
    CameraScale {
        /// Scale error in percent.
        pct: f64,
    },
    /// The camera is rotated by `deg` about its optical axis.
    CameraRotation {
        /// Rotation in degrees.
        deg: f64,
    },
    /// Uncorrected radial lens distortion (Brown–Conrady): r_d = r (1 + k1 r^2 + k2 r^4) in
    /// normalised image coordinates.
    LensDistortion {
        /// First radial coefficient.
        k1: f64,
        /// Second radial coefficient.
        k2: f64,
    },
    /// The actuating magnets warm by `kelvin` over `ramp_s` seconds of session time and lose
    /// `pct_per_k` percent of remanence per kelvin (NdFeB: -0.12 %/K).
    Drift {
        /// Temperature rise at the end of the ramp, K.
        kelvin: f64,
        /// Duration of the ramp, s.
        ramp_s: f64,
        /// Remanence change per kelvin, percent.
        pct_per_k: f64,
    },
    /// Extra tracking noise: zero-mean Gaussian of `sigma_mm` on each axis.
    Noise {
        /// Standard deviation in mm.
        sigma_mm: f64,
    },
}

/// The catalogue's names, in its fixed order.
pub const EFFECT_NAMES: [&str; 12] = [
    "hysteresis",
    "latency",
    "backlash",
    "deadband",
    "gain",
    "offset",
    "camera_offset",
    "camera_scale",
    "camera_rotation",
    "lens_distortion",
    "drift",
    "noise",
];

/// Default plate friction coefficient of the nominal twin (a hydrophilic-coated catheter on a
/// wet acrylic plate is a few hundredths; most of its weight is carried by the water).
pub const DEFAULT_PLATE_MU: f64 = 0.02;
/// Default creep-arm stiffness ratio.
pub const DEFAULT_CREEP: f64 = 1.5;
/// Default creep relaxation time, s.
pub const DEFAULT_CREEP_S: f64 = 0.5;

impl Effect {
    /// The effect `name` with its default parameters.
    pub fn default_of(name: &str) -> Option<Effect> {
        Some(match name {
            "hysteresis" => Effect::Hysteresis { mu: DEFAULT_PLATE_MU, creep: DEFAULT_CREEP, creep_s: DEFAULT_CREEP_S },
            "latency" => Effect::Latency { steps: 1.0 },
            "backlash" => Effect::Backlash { servo: ServoId::S1, deg: 2.0 },
            "deadband" => Effect::Deadband { servo: ServoId::S1, deg: 1.0 },
            "gain" => Effect::Gain { servo: ServoId::S1, pct: 5.0 },
            "offset" => Effect::Offset { servo: ServoId::S1, deg: 2.0 },
            "camera_offset" => Effect::CameraOffset { x_mm: 0.8, y_mm: -0.5 },
            "camera_scale" => Effect::CameraScale { pct: 1.5 },
            "camera_rotation" => Effect::CameraRotation { deg: 0.7 },
            "lens_distortion" => Effect::LensDistortion { k1: -0.1, k2: 0.0 },
            "drift" => Effect::Drift { kelvin: 10.0, ramp_s: 1800.0, pct_per_k: -0.12 },
            "noise" => Effect::Noise { sigma_mm: 0.1 },
            _ => return None,
        })
    }

    /// The catalogue name of this effect.
    pub fn name(&self) -> &'static str {
        match self {
            Effect::Hysteresis { .. } => "hysteresis",
            Effect::Latency { .. } => "latency",
            Effect::Backlash { .. } => "backlash",
            Effect::Deadband { .. } => "deadband",
            Effect::Gain { .. } => "gain",
            Effect::Offset { .. } => "offset",
            Effect::CameraOffset { .. } => "camera_offset",
            Effect::CameraScale { .. } => "camera_scale",
            Effect::CameraRotation { .. } => "camera_rotation",
            Effect::LensDistortion { .. } => "lens_distortion",
            Effect::Drift { .. } => "drift",
            Effect::Noise { .. } => "noise",
        }
    }

    /// The effect with its magnitude multiplied by `m` (servos, time constants and ramps kept;
    /// a latency need not stay a whole number of steps).
    pub fn scaled(&self, m: f64) -> Effect {
        let mut e = self.clone();
        match &mut e {
            Effect::Hysteresis { mu, creep, .. } => {
                *mu *= m;
                *creep *= m;
            }
            Effect::Latency { steps } => *steps *= m,
            Effect::Backlash { deg, .. } | Effect::Deadband { deg, .. } | Effect::Offset { deg, .. } | Effect::CameraRotation { deg } => *deg *= m,
            Effect::Gain { pct, .. } | Effect::CameraScale { pct } => *pct *= m,
            Effect::CameraOffset { x_mm, y_mm } => {
                *x_mm *= m;
                *y_mm *= m;
            }
            Effect::LensDistortion { k1, k2 } => {
                *k1 *= m;
                *k2 *= m;
            }
            Effect::Drift { kelvin, .. } => *kelvin *= m,
            Effect::Noise { sigma_mm } => *sigma_mm *= m,
        }
        e
    }

    /// `(key, value)` pairs of this effect's parameters, in the order `parse` accepts them.
    pub fn params(&self) -> Vec<(&'static str, f64)> {
        match *self {
            Effect::Hysteresis { mu, creep, creep_s } => vec![("mu", mu), ("creep", creep), ("creep_s", creep_s)],
            Effect::Latency { steps } => vec![("steps", steps)],
            Effect::Backlash { servo, deg } | Effect::Deadband { servo, deg } | Effect::Offset { servo, deg } => {
                vec![("servo", servo.number() as f64), ("deg", deg)]
            }
            Effect::Gain { servo, pct } => vec![("servo", servo.number() as f64), ("pct", pct)],
            Effect::CameraOffset { x_mm, y_mm } => vec![("x_mm", x_mm), ("y_mm", y_mm)],
            Effect::CameraScale { pct } => vec![("pct", pct)],
            Effect::CameraRotation { deg } => vec![("deg", deg)],
            Effect::LensDistortion { k1, k2 } => vec![("k1", k1), ("k2", k2)],
            Effect::Drift { kelvin, ramp_s, pct_per_k } => {
                vec![("kelvin", kelvin), ("ramp_s", ramp_s), ("pct_per_k", pct_per_k)]
            }
            Effect::Noise { sigma_mm } => vec![("sigma_mm", sigma_mm)],
        }
    }

    /// Parse one `name[:key=value...]` item.
    pub fn parse(item: &str) -> Result<Effect, EffectError> {
        let mut parts = item.trim().split(':');
        let name = parts.next().unwrap_or("").trim();
        let mut e = Effect::default_of(name).ok_or_else(|| EffectError::Unknown { name: name.into() })?;
        let at = |error: ParamError| EffectError::Param { effect: name.into(), error };
        for kv in parts {
            let (k, v) = kv.split_once('=').ok_or_else(|| at(ParamError::NotKeyValue { item: kv.into() }))?;
            let (k, v) = (k.trim(), v.trim());
            if k == "servo" {
                let s = ServoId::parse(v).ok_or_else(|| at(ParamError::Servo { value: v.into() }))?;
                match &mut e {
                    Effect::Backlash { servo, .. } | Effect::Deadband { servo, .. } | Effect::Gain { servo, .. } | Effect::Offset { servo, .. } => *servo = s,
                    _ => return Err(at(ParamError::NoServo)),
                }
                continue;
            }
            let x: f64 = v.parse().map_err(|_| at(ParamError::NotANumber { key: k.into(), value: v.into() }))?;
            if !x.is_finite() {
                return Err(at(ParamError::NotFinite { key: k.into(), value: v.into() }));
            }
            let slot: &mut f64 = match (&mut e, k) {
                (Effect::Hysteresis { mu, .. }, "mu") => mu,
                (Effect::Hysteresis { creep, .. }, "creep") => creep,
                (Effect::Hysteresis { creep_s, .. }, "creep_s") => creep_s,
                (Effect::Latency { steps }, "steps") => steps,
                (Effect::Backlash { deg, .. }, "deg")
                | (Effect::Deadband { deg, .. }, "deg")
                | (Effect::Offset { deg, .. }, "deg")
                | (Effect::CameraRotation { deg }, "deg") => deg,
                (Effect::Gain { pct, .. }, "pct") | (Effect::CameraScale { pct }, "pct") => pct,
                (Effect::CameraOffset { x_mm, .. }, "x_mm") => x_mm,
                (Effect::CameraOffset { y_mm, .. }, "y_mm") => y_mm,
                (Effect::LensDistortion { k1, .. }, "k1") => k1,
                (Effect::LensDistortion { k2, .. }, "k2") => k2,
                (Effect::Drift { kelvin, .. }, "kelvin") => kelvin,
                (Effect::Drift { ramp_s, .. }, "ramp_s") => ramp_s,
                (Effect::Drift { pct_per_k, .. }, "pct_per_k") => pct_per_k,
                (Effect::Noise { sigma_mm }, "sigma_mm") => sigma_mm,
                _ => {
                    let known = e.params().iter().map(|p| p.0).collect::<Vec<_>>().join(", ");
                    return Err(at(ParamError::Unknown { key: k.into(), known }));
                }
            };
            *slot = x;
        }
        e.check().map_err(|rule| at(ParamError::OutOfRange { rule }))?;
        Ok(e)
    }

    /// The range rule a parameter breaks, if any.
    fn check(&self) -> Result<(), &'static str> {
        let bad = |c: bool, m: &'static str| if c { Err(m) } else { Ok(()) };
        match *self {
            Effect::Hysteresis { mu, creep, creep_s } => {
                bad(!(0.0..=2.0).contains(&mu), "mu must be in [0, 2]")?;
                bad(!(0.0..=10.0).contains(&creep), "creep must be in [0, 10]")?;
                bad(creep_s <= 0.0, "creep_s must be > 0")
            }
            Effect::Latency { steps } => bad(!(0.0..=50.0).contains(&steps), "steps must be in 0..=50"),
            Effect::Backlash { deg, .. } | Effect::Deadband { deg, .. } => bad(!(0.0..=20.0).contains(&deg), "deg must be in [0, 20]"),
            Effect::Gain { pct, .. } => bad(pct.abs() > 50.0, "pct must be within +-50"),
            Effect::CameraScale { pct } => bad(pct.abs() > 50.0, "pct must be within +-50"),
            Effect::Drift { ramp_s, .. } => bad(ramp_s <= 0.0, "ramp_s must be > 0"),
            Effect::Noise { sigma_mm } => bad(sigma_mm < 0.0, "sigma_mm must be >= 0"),
            _ => Ok(()),
        }
    }
}

impl fmt::Display for Effect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.name())?;
        for (k, v) in self.params() {
            write!(f, ":{k}={v}")?;
        }
        Ok(())
    }
}

/// A list of effects. The nominal twin ("the lab") has `hysteresis` only; servo dynamics and
/// the camera's own 0.03 mm noise are part of the rig, not effects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Effects(pub Vec<Effect>);

impl Effects {
    /// The list in its shortest form, as share links and the bridge's `hello` write it: `none`,
    /// `nominal`, or each effect by name alone where it has its default parameters.
    pub fn compact(&self) -> String {
        if *self == Effects::nominal() {
            return "nominal".into();
        }
        if self.0.is_empty() {
            return "none".into();
        }
        self.iter().map(|x| if Effect::default_of(x.name()).as_ref() == Some(x) { x.name().to_string() } else { x.to_string() }).collect::<Vec<_>>().join(",")
    }

    /// No effect at all: the ideal rig (still with servo dynamics and camera noise).
    pub fn none() -> Self {
        Effects(Vec::new())
    }

    /// The nominal lab: plate friction (hysteresis) at its default magnitude.
    pub fn nominal() -> Self {
        Effects(vec![Effect::default_of("hysteresis").expect("catalogue")])
    }

    /// Parse `none`, `nominal`, or a comma-separated list of `name[:key=value...]`.
    pub fn parse(list: &str) -> Result<Self, EffectError> {
        let t = list.trim();
        if t == "none" || t.is_empty() {
            return Ok(Effects::none());
        }
        if t == "nominal" {
            return Ok(Effects::nominal());
        }
        t.split(',').map(Effect::parse).collect::<Result<Vec<_>, _>>().map(Effects)
    }

    /// Effects of one kind.
    pub fn iter(&self) -> impl Iterator<Item = &Effect> {
        self.0.iter()
    }
}

impl fmt::Display for Effects {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return write!(f, "none");
        }
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, ",")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_has_a_default_and_round_trips() {
        for name in EFFECT_NAMES {
            let e = Effect::default_of(name).unwrap();
            assert_eq!(e.name(), name);
            let back = Effect::parse(&e.to_string()).unwrap();
            assert_eq!(back, e, "{name}");
        }
    }

    #[test]
    fn parses_parameters_and_servos() {
        let l = Effects::parse("latency:steps=3, backlash:servo=3:deg=1.5,gain:pct=-4").unwrap();
        assert_eq!(
            l.0,
            vec![Effect::Latency { steps: 3.0 }, Effect::Backlash { servo: ServoId::S3, deg: 1.5 }, Effect::Gain { servo: ServoId::S1, pct: -4.0 }]
        );
        assert_eq!(Effects::parse("none").unwrap(), Effects::none());
        assert_eq!(Effects::parse("nominal").unwrap(), Effects::nominal());
    }

    #[test]
    fn bad_lists_say_what_is_wrong() {
        let cases = [
            ("wobble", "unknown effect 'wobble'"),
            ("latency:steps=-1.5", "steps must be in 0..=50"),
            ("latency:ms=100", "unknown parameter 'ms'"),
            ("backlash:servo=2.5", "servo must be 1 or 3"),
            ("camera_scale:servo=1", "has no parameter 'servo'"),
            ("noise:sigma_mm=abc", "is not a number"),
            ("noise:sigma_mm=-1", "sigma_mm must be >= 0"),
            ("gain:pct", "expected key=value"),
        ];
        for (input, want) in cases {
            let err = Effects::parse(input).unwrap_err();
            assert!(err.to_string().contains(want), "{input}: {err}");
            // The error names the effect it is about (all but the unknown name are parameters).
            match err {
                EffectError::Unknown { name } => assert_eq!(name, "wobble"),
                EffectError::Param { effect, .. } => assert_eq!(effect, input.split(':').next().unwrap()),
            }
        }
        assert_eq!(
            Effects::parse("latency,backlash:deg=30").unwrap_err(),
            EffectError::Param { effect: "backlash".into(), error: ParamError::OutOfRange { rule: "deg must be in [0, 20]" } }
        );
    }
}
