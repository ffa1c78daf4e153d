//! The overhead camera and its colour tracker.
//!
//! A plate point `p` (m) maps to the paper's image frame (mm) as `u = 1000 p + origin`.
//! Calibration errors act about the image centre `c`: with `d = u - c` and `r = |d| / f`
//! (normalised image radius, `f` the focal length in plate mm),
//!
//!   u_meas = c + (1 + s) R(rot) d (1 + k1 r^2 + k2 r^4) + offset + n,   n ~ N(0, sigma^2),
//!
//! i.e. Brown–Conrady radial distortion, then rotation, scale and offset errors, then the
//! tracker's noise (0.03 mm on the paper's rig, plus the `noise` effect).
//!
//! The camera runs at 30 Hz; the tracker reports the latest frame, which is up to one frame
//! period older than the sample time (the phase is drawn per trial).

use crate::rng::Rng;

/// Parameters of the camera and tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraParams {
    /// Image-frame coordinates of the plate origin, mm.
    pub origin_mm: [f64; 2],
    /// Image centre (optical axis) in image-frame coordinates, mm.
    pub centre_mm: [f64; 2],
    /// Focal length expressed in plate millimetres (a Pi camera ~62 deg wide, 100 mm field).
    pub focal_mm: f64,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Tracker noise per axis, mm.
    pub noise_mm: f64,
    /// Scale error as a fraction.
    pub scale: f64,
    /// Rotation error, rad.
    pub rotation_rad: f64,
    /// Offset error, mm.
    pub offset_mm: [f64; 2],
    /// Radial distortion k1.
    pub k1: f64,
    /// Radial distortion k2.
    pub k2: f64,
}

impl Default for CameraParams {
    fn default() -> Self {
        CameraParams {
            origin_mm: [0.0, 0.0],
            centre_mm: [0.0, 0.0],
            focal_mm: 83.0,
            fps: 30.0,
            noise_mm: 0.03,
            scale: 0.0,
            rotation_rad: 0.0,
            offset_mm: [0.0, 0.0],
            k1: 0.0,
            k2: 0.0,
        }
    }
}

impl CameraParams {
    /// The exact image-frame position (mm) of a plate point (m): no error, no noise.
    pub fn ideal_mm(&self, p_m: [f64; 2]) -> [f64; 2] {
        [1000.0 * p_m[0] + self.origin_mm[0], 1000.0 * p_m[1] + self.origin_mm[1]]
    }

    /// What the tracker reports for a plate point (m), calibration errors included, no noise.
    pub fn project_mm(&self, p_m: [f64; 2]) -> [f64; 2] {
        let u = self.ideal_mm(p_m);
        let d = [u[0] - self.centre_mm[0], u[1] - self.centre_mm[1]];
        let r2 = (d[0] * d[0] + d[1] * d[1]) / (self.focal_mm * self.focal_mm);
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        let (s, c) = (libm::sin(self.rotation_rad), libm::cos(self.rotation_rad));
        let g = (1.0 + self.scale) * radial;
        [self.centre_mm[0] + g * (c * d[0] - s * d[1]) + self.offset_mm[0], self.centre_mm[1] + g * (s * d[0] + c * d[1]) + self.offset_mm[1]]
    }

    /// A noisy tracker reading.
    pub fn measure_mm(&self, p_m: [f64; 2], rng: &mut Rng) -> [f64; 2] {
        let u = self.project_mm(p_m);
        [u[0] + self.noise_mm * rng.normal(), u[1] + self.noise_mm * rng.normal()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_act_about_the_centre() {
        let mut c = CameraParams { centre_mm: [10.0, -5.0], ..Default::default() };
        let centre_plate = [0.010, -0.005];
        c.scale = 0.015;
        c.rotation_rad = 0.0122;
        c.k1 = -0.1;
        let u = c.project_mm(centre_plate);
        assert!((u[0] - 10.0).abs() < 1e-12 && (u[1] + 5.0).abs() < 1e-12);
        c.rotation_rad = 0.0;
        c.k1 = 0.0;
        let u = c.project_mm([0.030, -0.005]);
        assert!((u[0] - (10.0 + 20.0 * 1.015)).abs() < 1e-9);
    }

    #[test]
    fn barrel_distortion_pulls_points_in_with_r_cubed() {
        let c = CameraParams { k1: -0.1, ..Default::default() };
        let u = c.project_mm([0.040, 0.0]);
        let r = 40.0 / 83.0;
        assert!((u[0] - 40.0 * (1.0 - 0.1 * r * r)).abs() < 1e-9);
    }
}
