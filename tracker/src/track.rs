//! The tracker: the detector run on each frame in a region around the last position (the
//! whole frame when the tip is lost), its pixel mapped to the plane in mm through the
//! calibration.

use serde::{Deserialize, Serialize};

use crate::calibration::Calibration;
use crate::detect::{detect, detect_whole, Rect, TipModel, WhyNot};
use crate::frame::{Frame, FrameError};

/// One frame's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    /// The frame's capture time, s.
    pub t_s: f64,
    /// The tip in the paper's frame, mm; `None` when confidence is 0.
    pub mm: Option<[f64; 2]>,
    /// The tip in the image, px.
    pub px: Option<[f64; 2]>,
    /// 0 to 1.
    pub confidence: f64,
    /// Why there is no position (`no_tip`, `ambiguous`, `saturated`, `dark`).
    pub why_not: Option<String>,
    /// Whether the whole frame was searched (no region of interest).
    pub full_frame: bool,
}

/// The tracker's settings beside the calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackerConfig {
    /// The region of interest's half-width around the last position, in tip diameters.
    pub roi_diameters: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig { roi_diameters: 4.0 }
    }
}

/// A tracker over a sequence of frames.
pub struct Tracker {
    calibration: Calibration,
    model: TipModel,
    config: TrackerConfig,
    last_px: Option<[f64; 2]>,
}

impl Tracker {
    /// A tracker for frames of the calibration's camera.
    pub fn new(calibration: Calibration, config: TrackerConfig) -> Tracker {
        let model = calibration.tip_model();
        Tracker { calibration, model, config, last_px: None }
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// Forget the last position: the next frame is searched whole.
    pub fn lose(&mut self) {
        self.last_px = None;
    }

    /// Track one frame taken at `t_s`; a frame of another size than the calibration's is an
    /// error naming `source`.
    pub fn track(&mut self, frame: &Frame, t_s: f64, source: &str) -> Result<Fix, FrameError> {
        let cam = &self.calibration.camera;
        if (frame.width, frame.height) != (cam.width_px, cam.height_px) {
            return Err(FrameError::Size { file: source.into(), got_w: frame.width, got_h: frame.height, want_w: cam.width_px, want_h: cam.height_px });
        }
        let half = self.config.roi_diameters * self.model.diameter_px;
        let mut full_frame = self.last_px.is_none();
        let mut d = match self.last_px {
            Some(c) => detect(frame, Rect::around(frame, c, half), &self.model),
            None => detect_whole(frame, &self.model),
        };
        // Lost in the region (not for a frame that is too bright or dark): search it all.
        if d.px.is_none() && !full_frame && matches!(d.why_not, Some(WhyNot::NoTip) | Some(WhyNot::Ambiguous)) {
            d = detect_whole(frame, &self.model);
            full_frame = true;
        }
        self.last_px = d.px;
        let mm = d.px.and_then(|p| cam.unproject(p));
        Ok(Fix { t_s, mm, px: d.px, confidence: if mm.is_some() { d.confidence } else { 0.0 }, why_not: d.why_not.map(|w| w.as_str().into()), full_frame })
    }
}
