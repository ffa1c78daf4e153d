//! Frames of the catheter rendered through a [`CameraModel`], with their truth: what the
//! virtual rig's camera sees and what the tracker is measured on.
//!
//! The plane is lit unevenly (vignetting and a linear gradient), the catheter's body is a
//! dark band along its shape and its tip a red disc; each pixel's coverage is sampled on a
//! grid inside it (anti-aliasing), the tip's over the exposure too (motion blur), and every
//! channel gets Gaussian noise from a seed (256 quantiles, a byte of randomness each).

use catheter_twin::rng::Rng;

use crate::camera::CameraModel;
use crate::frame::Frame;

/// How the scene looks.
#[derive(Clone, Debug, PartialEq)]
pub struct Look {
    /// The tip's diameter, mm.
    pub tip_diameter_mm: f64,
    /// The body's width, mm.
    pub body_width_mm: f64,
    /// The tip's colour under full light.
    pub tip_rgb: [f64; 3],
    /// The body's colour.
    pub body_rgb: [f64; 3],
    /// The plane's colour.
    pub background_rgb: [f64; 3],
    /// Light lost at the image's corners, as a fraction.
    pub vignetting: f64,
    /// Light gained across the image (u, v), as a fraction from one edge to the other.
    pub gradient: [f64; 2],
    /// Noise per channel, standard deviation, DN.
    pub noise_dn: f64,
    /// Sub-samples per pixel along each axis.
    pub samples: usize,
    /// Instants sampled over the exposure.
    pub exposure_samples: usize,
}

impl Default for Look {
    fn default() -> Self {
        Look {
            tip_diameter_mm: 2.0,
            body_width_mm: 1.2,
            tip_rgb: [205.0, 40.0, 35.0],
            body_rgb: [70.0, 70.0, 78.0],
            background_rgb: [210.0, 208.0, 200.0],
            vignetting: 0.2,
            gradient: [0.08, -0.05],
            noise_dn: 2.0,
            samples: 4,
            exposure_samples: 5,
        }
    }
}

/// What one frame shows.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The catheter's shape, base to tip, mm.
    pub shape_mm: Vec<[f64; 2]>,
    /// The tip's centre at the exposure's start and end, mm (equal for a still tip).
    pub tip_mm: [[f64; 2]; 2],
    /// Other objects of the tip's colour and size in view, mm (none on the rig).
    pub distractors_mm: Vec<[f64; 2]>,
}

impl Scene {
    /// The truth a tracker should report: the tip's mean position over the exposure, mm.
    pub fn truth_mm(&self) -> [f64; 2] {
        [(self.tip_mm[0][0] + self.tip_mm[1][0]) / 2.0, (self.tip_mm[0][1] + self.tip_mm[1][1]) / 2.0]
    }
}

/// Render one frame.
pub fn render(camera: &CameraModel, look: &Look, scene: &Scene, rng: &mut Rng) -> Frame {
    let (w, h) = (camera.width_px as usize, camera.height_px as usize);
    let mut body = vec![0f32; w * h];
    let mut tip = vec![0f32; w * h];
    let n = look.samples.max(1);
    // The body: each segment's pixels, coverage the fraction of sub-samples within half the
    // width of the polyline (the largest over the segments, so joints do not add up).
    let half = look.body_width_mm / 2.0;
    for seg in scene.shape_mm.windows(2) {
        let pad_mm = half + 0.5;
        let lo = [seg[0][0].min(seg[1][0]) - pad_mm, seg[0][1].min(seg[1][1]) - pad_mm];
        let hi = [seg[0][0].max(seg[1][0]) + pad_mm, seg[0][1].max(seg[1][1]) + pad_mm];
        // Two sub-samples a side: the body's edges are not measured.
        cover(camera, lo, hi, 2, &mut body, |p| segment_distance(p, seg[0], seg[1]) <= half);
    }
    // The tip: a disc at each instant of the exposure, averaged.
    let r = look.tip_diameter_mm / 2.0;
    let k = look.exposure_samples.max(1);
    let [a, b] = scene.tip_mm;
    let lo = [a[0].min(b[0]) - r - 0.5, a[1].min(b[1]) - r - 0.5];
    let hi = [a[0].max(b[0]) + r + 0.5, a[1].max(b[1]) + r + 0.5];
    let centres: Vec<[f64; 2]> = (0..k)
        .map(|i| {
            let s = if k == 1 { 0.5 } else { i as f64 / (k - 1) as f64 };
            [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]
        })
        .collect();
    let disc = |c: &[f64; 2], p: [f64; 2]| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) <= r * r;
    cover_weighted(camera, lo, hi, n, &mut tip, |p| centres.iter().filter(|c| disc(c, p)).count() as f64 / k as f64);
    for d in &scene.distractors_mm {
        cover(camera, [d[0] - r - 0.5, d[1] - r - 0.5], [d[0] + r + 0.5, d[1] + r + 0.5], n, &mut tip, |p| disc(d, p));
    }
    let mut rgb = vec![0u8; 3 * w * h];
    let mut noise = Noise::default();
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let corner2 = cx * cx + cy * cy;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let (du, dv) = (u as f64 - cx, v as f64 - cy);
            let light = (1.0 - look.vignetting * (du * du + dv * dv) / corner2) * (1.0 + look.gradient[0] * du / w as f64 + look.gradient[1] * dv / h as f64);
            let (cb, ct) = (body[i] as f64, tip[i] as f64);
            for ch in 0..3 {
                let c = (look.background_rgb[ch] * (1.0 - cb) + look.body_rgb[ch] * cb) * (1.0 - ct) + look.tip_rgb[ch] * ct;
                let x = c * light + look.noise_dn * noise.next(rng);
                rgb[3 * i + ch] = x.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Frame { width: camera.width_px, height: camera.height_px, rgb }
}

/// Standard normal draws a byte at a time: each byte of the RNG's 64 bits picks one of 256
/// equally likely quantiles of N(0, 1), so a frame's 2.8 million draws cost an eighth of the
/// RNG's calls and no transcendental.
#[derive(Default)]
pub(crate) struct Noise {
    bits: u64,
    left: u32,
}

impl Noise {
    pub(crate) fn next(&mut self, rng: &mut Rng) -> f64 {
        if self.left == 0 {
            self.bits = rng.next_u64();
            self.left = 8;
        }
        let b = (self.bits & 0xff) as usize;
        self.bits >>= 8;
        self.left -= 1;
        normal_quantiles()[b]
    }
}

/// N(0, 1) at (k + 0.5) / 256 for k = 0..256, by bisection on the error function.
fn normal_quantiles() -> &'static [f64; 256] {
    static Q: std::sync::OnceLock<[f64; 256]> = std::sync::OnceLock::new();
    Q.get_or_init(|| {
        std::array::from_fn(|k| {
            let p = (k as f64 + 0.5) / 256.0;
            let (mut lo, mut hi) = (-10.0f64, 10.0f64);
            for _ in 0..80 {
                let mid = (lo + hi) / 2.0;
                if 0.5 * (1.0 + libm::erf(mid / std::f64::consts::SQRT_2)) < p {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            (lo + hi) / 2.0
        })
    })
}

/// The pixels whose sub-samples see the plane's box [lo, hi] mm; `inside` decides each
/// sub-sample; a pixel keeps the larger of its coverage and what it had.
fn cover(camera: &CameraModel, lo: [f64; 2], hi: [f64; 2], n: usize, out: &mut [f32], inside: impl Fn([f64; 2]) -> bool) {
    cover_weighted(camera, lo, hi, n, out, |p| if inside(p) { 1.0 } else { 0.0 });
}

/// [`cover`] with a weight in 0..=1 per sub-sample.
fn cover_weighted(camera: &CameraModel, lo: [f64; 2], hi: [f64; 2], n: usize, out: &mut [f32], weight: impl Fn([f64; 2]) -> f64) {
    let corners = [[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]];
    let px: Vec<[f64; 2]> = corners.iter().filter_map(|&c| camera.project(c)).collect();
    if px.len() < 4 {
        return;
    }
    let (w, h) = (camera.width_px as i64, camera.height_px as i64);
    let u0 = (px.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min).floor() as i64 - 2).max(0);
    let u1 = (px.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max).ceil() as i64 + 2).min(w - 1);
    let v0 = (px.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min).floor() as i64 - 2).max(0);
    let v1 = (px.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max).ceil() as i64 + 2).min(h - 1);
    for v in v0..=v1 {
        for u in u0..=u1 {
            let mut sum = 0.0;
            for j in 0..n {
                for i in 0..n {
                    let s = [u as f64 - 0.5 + (i as f64 + 0.5) / n as f64, v as f64 - 0.5 + (j as f64 + 0.5) / n as f64];
                    if let Some(p) = camera.unproject(s) {
                        sum += weight(p);
                    }
                }
            }
            let c = (sum / (n * n) as f64) as f32;
            let slot = &mut out[(v * w + u) as usize];
            *slot = slot.max(c);
        }
    }
}

/// Distance from `p` to the segment a-b, mm.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}
