//! The checkerboard: its inner corners on the board's plane, and boards rendered through a
//! camera model at a pose (for the calibration's tests and `tracker render-boards`).
//!
//! Board coordinates: the first inner corner at the origin, x along a row of corners, y along
//! a column, z = x cross y, which points into the board from its printed face. The square
//! outside the first inner corner, [-s, 0] x [-s, 0], is black.

use catheter_twin::rng::Rng;

use crate::camera::{apply, mul, CameraModel};
use crate::frame::Frame;

/// Samples per pixel in [`render_board`].
const SAMPLES: usize = 16;

/// A board of `cols` x `rows` inner corners, `square_mm` apart.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Board {
    /// Inner corners along a row (along x).
    pub cols: usize,
    /// Inner corners along a column (along y).
    pub rows: usize,
    /// The squares' side, mm.
    pub square_mm: f64,
}

impl Board {
    /// The inner corners on the board's plane, mm, row by row: corner (i, j) at index
    /// `j * cols + i`, at (i s, j s).
    pub fn points_mm(&self) -> Vec<[f64; 2]> {
        (0..self.rows).flat_map(|j| (0..self.cols).map(move |i| [i as f64 * self.square_mm, j as f64 * self.square_mm])).collect()
    }

    /// Whether the board is black at (x, y) mm of its plane; `None` off the board (one square
    /// beyond the inner corners, then a white margin of half a square).
    fn black_at(&self, x: f64, y: f64) -> Option<bool> {
        let s = self.square_mm;
        let (qx, qy) = ((x / s).floor(), (y / s).floor());
        let inside = |q: f64, n: usize| q >= -1.0 && q <= n as f64 - 1.0;
        if inside(qx, self.cols) && inside(qy, self.rows) {
            return Some((qx as i64 + qy as i64).rem_euclid(2) == 0);
        }
        let margin = |v: f64, n: usize| v >= -1.5 * s && v <= (n as f64 + 0.5) * s;
        (margin(x, self.cols) && margin(y, self.rows)).then_some(false)
    }
}

/// A board's pose: board coordinates to the camera's frame, `p_c = rotation p_b + translation_mm`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation, row major.
    pub rotation: [[f64; 3]; 3],
    /// Translation, mm.
    pub translation_mm: [f64; 3],
}

impl Pose {
    /// The board's centre `distance_mm` ahead of the camera and `offset_mm` off its axis,
    /// tilted by `tilt_deg` about the camera's x and y axes and turned by `spin_deg` about the
    /// optical axis, its printed face towards the camera.
    pub fn facing(board: &Board, distance_mm: f64, offset_mm: [f64; 2], tilt_deg: [f64; 2], spin_deg: f64) -> Pose {
        let (ax, ay, az) = (tilt_deg[0].to_radians(), tilt_deg[1].to_radians(), spin_deg.to_radians());
        let rx = [[1.0, 0.0, 0.0], [0.0, ax.cos(), -ax.sin()], [0.0, ax.sin(), ax.cos()]];
        let ry = [[ay.cos(), 0.0, ay.sin()], [0.0, 1.0, 0.0], [-ay.sin(), 0.0, ay.cos()]];
        let rz = [[az.cos(), -az.sin(), 0.0], [az.sin(), az.cos(), 0.0], [0.0, 0.0, 1.0]];
        // Board z (into the board) along the camera's z: the face looks at the camera.
        let rotation = mul(&rx, &mul(&ry, &rz));
        let centre_b = [(board.cols as f64 - 1.0) * board.square_mm / 2.0, (board.rows as f64 - 1.0) * board.square_mm / 2.0, 0.0];
        let c = apply(&rotation, centre_b);
        Pose { rotation, translation_mm: [offset_mm[0] - c[0], offset_mm[1] - c[1], distance_mm - c[2]] }
    }

    /// The pose of a board lying on the workspace plane of `camera`, its first inner corner at
    /// `origin_mm` of the paper's frame, its rows along +X and its columns along -Y (its face
    /// up): the last image of a calibration set.
    pub fn on_plane(camera: &CameraModel, origin_mm: [f64; 2]) -> Pose {
        // Board to world: x -> +X, y -> -Y, z -> -Z; world to camera: R (p - C).
        let d = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        let rotation = mul(&camera.rotation, &d);
        let o = [origin_mm[0] - camera.centre_mm[0], origin_mm[1] - camera.centre_mm[1], -camera.centre_mm[2]];
        Pose { rotation, translation_mm: apply(&camera.rotation, o) }
    }
}

/// Render `board` at `pose` through `camera`: white and black squares on a grey plate, lit
/// unevenly, 16 samples per pixel, Gaussian noise of `noise_dn`.
pub fn render_board(camera: &CameraModel, board: &Board, pose: &Pose, noise_dn: f64, rng: &mut Rng) -> Frame {
    let (w, h) = (camera.width_px as usize, camera.height_px as usize);
    let r = &pose.rotation;
    let t = pose.translation_mm;
    let normal = [r[0][2], r[1][2], r[2][2]];
    let nt = normal[0] * t[0] + normal[1] * t[1] + normal[2] * t[2];
    let mut rgb = vec![0u8; 3 * w * h];
    let mut noise = crate::render::Noise::default();
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    for v in 0..h {
        for u in 0..w {
            // The undistortion is smooth over a pixel: linear about its centre.
            let c = camera.undistort([u as f64, v as f64]);
            let du = camera.undistort([u as f64 + 1.0, v as f64]);
            let dv = camera.undistort([u as f64, v as f64 + 1.0]);
            let mut sum = 0.0;
            // N-rooks samples: every sample on its own column and row of a 16 x 16 grid, so
            // an edge along the pixels' axes is resolved to 1/16 px as an oblique one is.
            for k in 0..SAMPLES {
                {
                    let (a, b) = ((k as f64 + 0.5) / SAMPLES as f64 - 0.5, ((k * 7 % SAMPLES) as f64 + 0.5) / SAMPLES as f64 - 0.5);
                    let (x, y) = (c[0] + a * (du[0] - c[0]) + b * (dv[0] - c[0]), c[1] + a * (du[1] - c[1]) + b * (dv[1] - c[1]));
                    let nd = normal[0] * x + normal[1] * y + normal[2];
                    let grey = if nd.abs() < 1e-12 {
                        90.0
                    } else {
                        // The ray s (x, y, 1) meets the board's plane; back to board coordinates.
                        let k = nt / nd;
                        let q = [k * x - t[0], k * y - t[1], k - t[2]];
                        let b = [r[0][0] * q[0] + r[1][0] * q[1] + r[2][0] * q[2], r[0][1] * q[0] + r[1][1] * q[1] + r[2][1] * q[2]];
                        match (k > 0.0).then(|| board.black_at(b[0], b[1])).flatten() {
                            Some(true) => 25.0,
                            Some(false) => 230.0,
                            None => 90.0,
                        }
                    };
                    sum += grey;
                }
            }
            let (du, dv) = (u as f64 - cx, v as f64 - cy);
            let light = 1.0 - 0.2 * (du * du + dv * dv) / (cx * cx + cy * cy);
            let g = sum / SAMPLES as f64 * light;
            for ch in 0..3 {
                rgb[3 * (v * w + u) + ch] = (g + noise_dn * noise.next(rng)).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Frame { width: camera.width_px, height: camera.height_px, rgb }
}
