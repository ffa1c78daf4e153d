//! The calibration file: the camera model that maps pixels to the paper's frame in mm, the
//! tip's look, and how well the model fits what it was made from.

use std::path::Path;

use serde::{Deserialize, Serialize};

#[cfg(feature = "calibrate")]
use crate::board::Board;
use crate::camera::CameraModel;
#[cfg(feature = "calibrate")]
use crate::corners::{find, CornerError};
use crate::detect::TipModel;
#[cfg(feature = "calibrate")]
use crate::frame::Frame;
#[cfg(feature = "calibrate")]
use crate::zhang::{calibrate, workspace_camera, FitError};

/// A camera's calibration, as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The camera model.
    pub camera: CameraModel,
    /// The tip's diameter on the plane, mm.
    pub tip_diameter_mm: f64,
    /// The tip's hue, deg (0 red).
    #[serde(default)]
    pub tip_hue_deg: f64,
    /// Where the model came from: `rendered` (the virtual rig's own camera, exact) or
    /// `checkerboard` (fitted to images of a board).
    pub source: String,
    /// RMS reprojection error of what it was fitted to, px (0 for `rendered`).
    pub reprojection_px: f64,
    /// The same on the plane, mm.
    pub reprojection_mm: f64,
}

/// A calibration file that could not be used, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// Unreadable.
    #[error("{file}: cannot read: {why}")]
    Read {
        /// The file.
        file: String,
        /// The reason.
        why: String,
    },
    /// Not a calibration.
    #[error("{file}: not a calibration file: {why}")]
    Json {
        /// The file.
        file: String,
        /// serde's reason, with line and column.
        why: String,
    },
    /// A value out of range.
    #[error("{file}: {field} must be {rule}")]
    Value {
        /// The file.
        file: String,
        /// The field.
        field: &'static str,
        /// What it must be.
        rule: &'static str,
    },
}

/// Why checkerboard images gave no calibration.
#[cfg(feature = "calibrate")]
#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    /// No image.
    #[error("no checkerboard images")]
    NoImages,
    /// The board was not found in an image.
    #[error("{file}: {error}")]
    Board {
        /// The image.
        file: String,
        /// Why.
        error: CornerError,
    },
    /// An image of another size than the first.
    #[error("{file}: {got_w}x{got_h} px, the first image is {want_w}x{want_h} px")]
    Size {
        /// The image.
        file: String,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The first's width.
        want_w: u32,
        /// The first's height.
        want_h: u32,
    },
    /// The fit.
    #[error(transparent)]
    Fit(#[from] FitError),
}

impl Calibration {
    /// Calibrate from checkerboard images: the camera from all of them (Zhang's method with
    /// radial and tangential distortion), the workspace plane from the last, in which the board
    /// lies flat with its first inner corner at `origin_mm` of the paper's frame, its rows along
    /// +X and its columns along -Y.
    #[cfg(feature = "calibrate")]
    pub fn from_boards(images: &[(String, Frame)], board: &Board, origin_mm: [f64; 2], tip_diameter_mm: f64) -> Result<Calibration, CalibrateError> {
        let (_, first) = images.first().ok_or(CalibrateError::NoImages)?;
        let size = (first.width, first.height);
        let mut views = Vec::new();
        for (file, frame) in images {
            if (frame.width, frame.height) != size {
                return Err(CalibrateError::Size { file: file.clone(), got_w: frame.width, got_h: frame.height, want_w: size.0, want_h: size.1 });
            }
            views.push(find(frame, board).map_err(|error| CalibrateError::Board { file: file.clone(), error })?);
        }
        let fit = calibrate(&board.points_mm(), &views, size)?;
        let camera = workspace_camera(&fit, size, origin_mm);
        let reprojection_mm = fit.rms_px / camera.px_per_mm();
        Ok(Calibration { camera, tip_diameter_mm, tip_hue_deg: 0.0, source: "checkerboard".into(), reprojection_px: fit.rms_px, reprojection_mm })
    }

    /// The exact calibration of a rendered camera.
    pub fn rendered(camera: CameraModel, tip_diameter_mm: f64) -> Calibration {
        Calibration { camera, tip_diameter_mm, tip_hue_deg: 0.0, source: "rendered".into(), reprojection_px: 0.0, reprojection_mm: 0.0 }
    }

    /// The detector's model of the tip: its hue, and its diameter in px from mm.
    pub fn tip_model(&self) -> TipModel {
        TipModel { hue_deg: self.tip_hue_deg, diameter_px: self.tip_diameter_mm * self.camera.px_per_mm(), ..TipModel::default() }
    }

    /// Read and check a calibration file.
    pub fn read(path: &Path) -> Result<Calibration, CalibrationError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Read { file: file.clone(), why: e.to_string() })?;
        let c: Calibration = serde_json::from_str(&text).map_err(|e| CalibrationError::Json { file: file.clone(), why: e.to_string() })?;
        let bad = |field, rule| Err(CalibrationError::Value { file: file.clone(), field, rule });
        let cam = &c.camera;
        if cam.width_px == 0 || cam.height_px == 0 {
            return bad("camera.width_px and height_px", "positive");
        }
        if !cam.focal_px.iter().all(|f| f.is_finite() && *f > 0.0) {
            return bad("camera.focal_px", "finite and positive");
        }
        if !(c.tip_diameter_mm.is_finite() && c.tip_diameter_mm > 0.0) {
            return bad("tip_diameter_mm", "finite and positive");
        }
        if cam.unproject(cam.principal_px).is_none() {
            return bad("camera.rotation and centre_mm", "a camera that sees the plane");
        }
        Ok(c)
    }

    /// Write it as pretty JSON.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, serde_json::to_string_pretty(self).expect("a calibration serialises") + "\n")
    }
}
