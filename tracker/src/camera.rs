//! The camera as a pinhole with Brown-Conrady lens distortion, looking at the workspace plane:
//! a point (x, y, 0) mm of the paper's frame maps to a pixel, and a pixel back to the plane.
//!
//! Pixel centres are at integer coordinates (OpenCV's convention): pixel (i, j) covers
//! [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5).

use serde::{Deserialize, Serialize};

/// Intrinsics, distortion and the pose of the workspace plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraModel {
    /// Image width, px.
    pub width_px: u32,
    /// Image height, px.
    pub height_px: u32,
    /// Focal lengths (fx, fy), px.
    pub focal_px: [f64; 2],
    /// Principal point (cx, cy), px.
    pub principal_px: [f64; 2],
    /// Radial distortion k1, k2 (of r^2 and r^4, r in normalised image coordinates).
    pub radial: [f64; 2],
    /// Tangential distortion p1, p2.
    pub tangential: [f64; 2],
    /// World-to-camera rotation, row major (camera z along the optical axis).
    pub rotation: [[f64; 3]; 3],
    /// The camera's centre in the paper's frame, mm (z above the plane).
    pub centre_mm: [f64; 3],
}

impl CameraModel {
    /// A camera `height_mm` above `centre_mm` looking straight down, image u along +X and v
    /// along -Y, then tilted by `tilt_deg` (about its x and y axes) and turned by `yaw_deg`
    /// about its axis; `px_per_mm` on the plane below it.
    pub fn looking_down(width_px: u32, height_px: u32, px_per_mm: f64, centre_mm: [f64; 2], height_mm: f64, tilt_deg: [f64; 2], yaw_deg: f64) -> Self {
        let base = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        let (ax, ay, az) = (tilt_deg[0].to_radians(), tilt_deg[1].to_radians(), yaw_deg.to_radians());
        let rx = [[1.0, 0.0, 0.0], [0.0, ax.cos(), -ax.sin()], [0.0, ax.sin(), ax.cos()]];
        let ry = [[ay.cos(), 0.0, ay.sin()], [0.0, 1.0, 0.0], [-ay.sin(), 0.0, ay.cos()]];
        let rz = [[az.cos(), -az.sin(), 0.0], [az.sin(), az.cos(), 0.0], [0.0, 0.0, 1.0]];
        let f = px_per_mm * height_mm;
        CameraModel {
            width_px,
            height_px,
            focal_px: [f, f],
            principal_px: [(width_px as f64 - 1.0) / 2.0, (height_px as f64 - 1.0) / 2.0],
            radial: [0.0, 0.0],
            tangential: [0.0, 0.0],
            rotation: mul(&rz, &mul(&ry, &mul(&rx, &base))),
            centre_mm: [centre_mm[0], centre_mm[1], height_mm],
        }
    }

    /// The same camera with lens distortion.
    pub fn with_distortion(mut self, radial: [f64; 2], tangential: [f64; 2]) -> Self {
        self.radial = radial;
        self.tangential = tangential;
        self
    }

    /// Normalised coordinates to distorted normalised coordinates (Brown-Conrady).
    fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2] = self.radial;
        let [p1, p2] = self.tangential;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)
    }

    /// Where a point of the plane (x, y, 0) mm lands in the image, px; `None` behind the camera.
    pub fn project(&self, p_mm: [f64; 2]) -> Option<[f64; 2]> {
        let d = [p_mm[0] - self.centre_mm[0], p_mm[1] - self.centre_mm[1], -self.centre_mm[2]];
        self.project_camera(apply(&self.rotation, d))
    }

    /// Where a point in the camera's frame (z along the optical axis) lands, px.
    pub fn project_camera(&self, c: [f64; 3]) -> Option<[f64; 2]> {
        if c[2] <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort(c[0] / c[2], c[1] / c[2]);
        Some([self.focal_px[0] * xd + self.principal_px[0], self.focal_px[1] * yd + self.principal_px[1]])
    }

    /// The undistorted normalised coordinates of a pixel (its ray in the camera's frame is
    /// (x, y, 1)): the distortion undone by fixed-point iteration.
    pub fn undistort(&self, px: [f64; 2]) -> [f64; 2] {
        let xd = (px[0] - self.principal_px[0]) / self.focal_px[0];
        let yd = (px[1] - self.principal_px[1]) / self.focal_px[1];
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        [x, y]
    }

    /// The point of the plane a pixel sees, mm: [`CameraModel::undistort`], then the ray from
    /// the camera's centre met with z = 0. `None` for a ray that misses it.
    pub fn unproject(&self, px: [f64; 2]) -> Option<[f64; 2]> {
        let [x, y] = self.undistort(px);
        // The ray in the world: R^T (x, y, 1).
        let r = &self.rotation;
        let w = [r[0][0] * x + r[1][0] * y + r[2][0], r[0][1] * x + r[1][1] * y + r[2][1], r[0][2] * x + r[1][2] * y + r[2][2]];
        if w[2] >= 0.0 {
            return None;
        }
        let s = -self.centre_mm[2] / w[2];
        Some([self.centre_mm[0] + s * w[0], self.centre_mm[1] + s * w[1]])
    }

    /// Pixels per mm on the plane at the image's centre (for sizes in the detector).
    pub fn px_per_mm(&self) -> f64 {
        let c = self.unproject(self.principal_px).unwrap_or([0.0, 0.0]);
        match (self.project(c), self.project([c[0] + 1.0, c[1]])) {
            (Some(a), Some(b)) => ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt(),
            _ => 1.0,
        }
    }
}

/// The product of two 3 x 3 matrices.
pub fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// A 3 x 3 matrix times a vector.
pub fn apply(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_projects_and_comes_back_through_tilt_and_distortion() {
        let cam = CameraModel::looking_down(1280, 720, 7.2, [15.0, 0.0], 300.0, [1.5, -1.0], 2.0).with_distortion([-0.12, 0.03], [0.001, -0.0005]);
        for p in [[15.0, 0.0], [-40.0, 30.0], [70.0, -45.0], [0.0, 0.0]] {
            let px = cam.project(p).unwrap();
            let back = cam.unproject(px).unwrap();
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9, "{p:?} -> {px:?} -> {back:?}");
        }
        // Straight down, u runs along +X and v along -Y, at the scale asked for.
        let cam = CameraModel::looking_down(1280, 720, 7.2, [15.0, 0.0], 300.0, [0.0, 0.0], 0.0);
        let (a, b, c) = (cam.project([15.0, 0.0]).unwrap(), cam.project([16.0, 0.0]).unwrap(), cam.project([15.0, 1.0]).unwrap());
        assert!((a[0] - 639.5).abs() < 1e-9 && (a[1] - 359.5).abs() < 1e-9);
        assert!((b[0] - a[0] - 7.2).abs() < 1e-9 && (c[1] - a[1] + 7.2).abs() < 1e-9);
        assert!((cam.px_per_mm() - 7.2).abs() < 1e-9);
    }
}
