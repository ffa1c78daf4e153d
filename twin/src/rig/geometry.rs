//! Another rig's geometry, from a JSON file (`--rig-params FILE` of `collect`, `eval` and the
//! bridge's virtual rig).
//!
//! Every field is optional and in the units its name says; an absent field keeps the paper's
//! rig ([`RigParams::default`]). The unmodelled effects stay apart (`--effects`), so one
//! geometry can be run with any of them:
//!
//! ```json
//! { "name": "long-soft",
//!   "catheter": { "length_mm": 120, "diameter_mm": 2.5, "youngs_kpa": 300 },
//!   "magnets": { "moment_am2": 5.2, "distance_mm": 230 },
//!   "camera": { "origin_mm": [20, 140], "focal_mm": 70 } }
//! ```

use super::RigParams;
use serde::{Deserialize, Serialize};

/// A rig's geometry: what differs from the paper's rig.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigGeometry {
    /// A name for reports.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The catheter.
    #[serde(default)]
    pub catheter: CatheterGeometry,
    /// The actuating magnet pair.
    #[serde(default)]
    pub magnets: MagnetGeometry,
    /// The slider that Servo3 drives.
    #[serde(default)]
    pub slider: SliderGeometry,
    /// The overhead camera.
    #[serde(default)]
    pub camera: CameraGeometry,
    /// The servos' speed.
    #[serde(default)]
    pub servos: ServoGeometry,
}

/// The catheter's length, section, material and tip magnets.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CatheterGeometry {
    /// Free length, mm (paper: 100).
    pub length_mm: Option<f64>,
    /// Outer diameter, mm (3).
    pub diameter_mm: Option<f64>,
    /// Young's modulus, kPa (200).
    pub youngs_kpa: Option<f64>,
    /// Density, kg/m^3 (1100).
    pub density_kg_m3: Option<f64>,
    /// Moment of the tip magnets, A m^2 (3.6e-3).
    pub tip_moment_am2: Option<f64>,
    /// Relaxation time of one joint, s (0.06).
    pub relax_time_s: Option<f64>,
}

/// The actuating magnets.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagnetGeometry {
    /// Moment of each magnet, A m^2 (a 15 mm N52 cube: 3.88).
    pub moment_am2: Option<f64>,
    /// Distance of the pair ahead of the clamp along the catheter's axis, mm (210).
    pub distance_mm: Option<f64>,
    /// Height of each magnet above (and below) the plate, mm (20).
    pub height_mm: Option<f64>,
    /// Direction of the moments at Servo1 = 0, deg (-45).
    pub mount_offset_deg: Option<f64>,
}

/// The rack and pinion of Servo3.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SliderGeometry {
    /// Rack travel per degree of Servo3, mm/deg (0.7).
    pub rack_mm_per_deg: Option<f64>,
}

/// The camera and tracker.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraGeometry {
    /// Image-frame coordinates of the clamp's rest position, mm ([15, 128]).
    pub origin_mm: Option<[f64; 2]>,
    /// The optical axis in the image frame, mm ([15, 0]).
    pub centre_mm: Option<[f64; 2]>,
    /// Focal length in plate millimetres (83).
    pub focal_mm: Option<f64>,
    /// Frame rate, Hz (30).
    pub fps: Option<f64>,
    /// The tracker's own noise per axis, mm (0.03).
    pub noise_mm: Option<f64>,
}

/// The servos' dynamics (both servos alike).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoGeometry {
    /// No-load speed, deg/s (400).
    pub speed_deg_s: Option<f64>,
    /// Time constant of the position loop, s (0.02).
    pub tau_s: Option<f64>,
}

/// Why a geometry file cannot be used; each names the file (and the line, or the field).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// The file cannot be read.
    #[error("{file}: {why}")]
    Read {
        /// The file.
        file: String,
        /// What the system said.
        why: String,
    },
    /// Not the JSON of a geometry (a syntax error, an unknown or mistyped field).
    #[error("{file}:{line}:{column}: {why}")]
    Json {
        /// The file.
        file: String,
        /// Where, 1-based.
        line: usize,
        /// Where, 1-based.
        column: usize,
        /// What is wrong, naming the field.
        why: String,
    },
    /// A value out of its physical range (the problem names the field).
    #[error("{file}: {problem}")]
    Value {
        /// The file.
        file: String,
        /// What is wrong, naming the field.
        problem: String,
    },
}

impl RigGeometry {
    /// Parse a geometry file; errors name the file, the line and the field.
    pub fn parse(file: &str, text: &str) -> Result<RigGeometry, GeometryError> {
        let g: RigGeometry =
            serde_json::from_str(text).map_err(|e| GeometryError::Json { file: file.into(), line: e.line(), column: e.column(), why: e.to_string() })?;
        g.check().map_err(|problem| GeometryError::Value { file: file.into(), problem })?;
        Ok(g)
    }

    /// Read and parse a geometry file (the `--rig-params` of the CLI and the bridge).
    pub fn read(path: &std::path::Path) -> Result<RigGeometry, GeometryError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| GeometryError::Read { file: file.clone(), why: e.to_string() })?;
        RigGeometry::parse(&file, &text)
    }

    /// Every given number finite and in a physical range.
    pub fn check(&self) -> Result<(), String> {
        let c = &self.catheter;
        let m = &self.magnets;
        let cam = &self.camera;
        let s = &self.servos;
        let positive = [
            ("catheter.length_mm", c.length_mm),
            ("catheter.diameter_mm", c.diameter_mm),
            ("catheter.youngs_kpa", c.youngs_kpa),
            ("catheter.density_kg_m3", c.density_kg_m3),
            ("catheter.tip_moment_am2", c.tip_moment_am2),
            ("catheter.relax_time_s", c.relax_time_s),
            ("magnets.moment_am2", m.moment_am2),
            ("magnets.distance_mm", m.distance_mm),
            ("magnets.height_mm", m.height_mm),
            ("slider.rack_mm_per_deg", self.slider.rack_mm_per_deg),
            ("camera.focal_mm", cam.focal_mm),
            ("camera.fps", cam.fps),
            ("servos.speed_deg_s", s.speed_deg_s),
            ("servos.tau_s", s.tau_s),
        ];
        for (name, v) in positive {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!("{name} = {v}: must be a positive number"));
                }
            }
        }
        if let Some(n) = cam.noise_mm {
            if !(n.is_finite() && n >= 0.0) {
                return Err(format!("camera.noise_mm = {n}: must be zero or more"));
            }
        }
        let finite =
            [("magnets.mount_offset_deg", m.mount_offset_deg.map(|v| [v, 0.0])), ("camera.origin_mm", cam.origin_mm), ("camera.centre_mm", cam.centre_mm)];
        for (name, v) in finite {
            if v.is_some_and(|v| !v.iter().all(|x| x.is_finite())) {
                return Err(format!("{name}: must be finite"));
            }
        }
        let p = self.params();
        if let Some(t) = s.tau_s {
            if t < 2.0 * p.substep_s {
                return Err(format!("servos.tau_s = {t}: at least {} s (twice the twin's integration step)", 2.0 * p.substep_s));
            }
        }
        // The tip must stay short of the magnets over the slider's whole travel.
        let reach_m = p.catheter.length_m + p.rack_m_per_deg * super::SERVO3_RANGE_DEG.1;
        let gap_m = p.clamp0_m[1] - p.magnet_pos_m[1];
        if reach_m >= gap_m {
            return Err(format!(
                "the catheter reaches {:.0} mm ahead of the clamp (catheter.length_mm plus slider.rack_mm_per_deg x {} deg), past the magnets at magnets.distance_mm = {:.0}",
                1e3 * reach_m,
                super::SERVO3_RANGE_DEG.1,
                1e3 * gap_m
            ));
        }
        Ok(())
    }

    /// `base` with this geometry's fields in place (SI inside the twin).
    pub fn apply(&self, mut p: RigParams) -> RigParams {
        let c = &self.catheter;
        set(&mut p.catheter.length_m, c.length_mm.map(|v| v * 1e-3));
        set(&mut p.catheter.diameter_m, c.diameter_mm.map(|v| v * 1e-3));
        set(&mut p.catheter.youngs_pa, c.youngs_kpa.map(|v| v * 1e3));
        set(&mut p.catheter.density_kg_m3, c.density_kg_m3);
        set(&mut p.catheter.tip_moment_am2, c.tip_moment_am2);
        set(&mut p.catheter.relax_time_s, c.relax_time_s);
        let m = &self.magnets;
        set(&mut p.magnet_moment_am2, m.moment_am2);
        if let Some(d) = m.distance_mm {
            // The pair sits on the catheter's axis (-y from the clamp).
            p.magnet_pos_m = [p.clamp0_m[0], p.clamp0_m[1] - d * 1e-3];
        }
        set(&mut p.magnet_height_m, m.height_mm.map(|v| v * 1e-3));
        set(&mut p.mount_offset_deg, m.mount_offset_deg);
        set(&mut p.rack_m_per_deg, self.slider.rack_mm_per_deg.map(|v| v * 1e-3));
        let cam = &self.camera;
        set(&mut p.camera.origin_mm, cam.origin_mm);
        set(&mut p.camera.centre_mm, cam.centre_mm);
        set(&mut p.camera.focal_mm, cam.focal_mm);
        set(&mut p.camera.fps, cam.fps);
        set(&mut p.camera.noise_mm, cam.noise_mm);
        for servo in [&mut p.servo1, &mut p.servo3] {
            set(&mut servo.speed_deg_s, self.servos.speed_deg_s);
            set(&mut servo.tau_s, self.servos.tau_s);
        }
        p
    }

    /// The rig's parameters: the paper's rig with this geometry.
    pub fn params(&self) -> RigParams {
        self.apply(RigParams::default())
    }

    /// The geometry as JSON (what `collect.json` records).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("plain data")
    }
}

fn set<T>(field: &mut T, v: Option<T>) {
    if let Some(v) = v {
        *field = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_file_is_the_papers_rig() {
        assert_eq!(RigGeometry::parse("g.json", "{}").unwrap().params(), RigParams::default());
    }

    #[test]
    fn fields_land_in_si() {
        let g = RigGeometry::parse("g.json", r#"{"catheter": {"length_mm": 120, "youngs_kpa": 300}, "magnets": {"distance_mm": 230}}"#).unwrap();
        let p = g.params();
        assert_eq!(p.catheter.length_m, 0.12);
        assert_eq!(p.catheter.youngs_pa, 300e3);
        assert!((p.magnet_pos_m[1] + 0.230).abs() < 1e-15);
        assert_eq!(p.catheter.diameter_m, RigParams::default().catheter.diameter_m);
    }

    #[test]
    fn errors_name_the_file_line_and_field() {
        let e = RigGeometry::parse("rig.json", "{\n  \"catheter\": {\"lenght_mm\": 120}\n}").unwrap_err();
        assert!(matches!(&e, GeometryError::Json { line: 2, why, .. } if why.contains("lenght_mm")), "{e}");
        assert!(e.to_string().starts_with("rig.json:2:"), "{e}");
        let problem = |e: GeometryError| match e {
            GeometryError::Value { file, problem } if file == "rig.json" => problem,
            other => panic!("not a value's error: {other}"),
        };
        let e = problem(RigGeometry::parse("rig.json", r#"{"camera": {"fps": 0}}"#).unwrap_err());
        assert!(e.contains("camera.fps"), "{e}");
        let e = problem(RigGeometry::parse("rig.json", r#"{"catheter": {"length_mm": 200}}"#).unwrap_err());
        assert!(e.contains("past the magnets"), "{e}");
        let e = RigGeometry::read(std::path::Path::new("/nonexistent/rig.json")).unwrap_err();
        assert!(matches!(&e, GeometryError::Read { file, .. } if file == "/nonexistent/rig.json"), "{e}");
    }
}
