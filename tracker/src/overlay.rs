//! What a person sees of the tracker: the frame scaled down, the workspace's axes drawn
//! through the calibration (X and Y through the origin, a tick every 10 mm, a longer one every
//! 50 mm) and the detection (a ring of the tip's size and a cross at its centroid).

use crate::calibration::Calibration;
use crate::frame::Frame;

/// The axes' colour.
pub const AXES_RGB: [u8; 3] = [255, 210, 0];
/// The detection's colour.
pub const FIX_RGB: [u8; 3] = [0, 255, 90];

/// The view of `frame`: shrunk by `shrink` (each output pixel the mean of a `shrink` x
/// `shrink` block), with the axes and, where there is one, the tip found at `fix_px`.
pub fn view(frame: &Frame, calibration: &Calibration, fix_px: Option<[f64; 2]>, shrink: u32) -> Frame {
    let k = shrink.max(1);
    let mut out = downscale(frame, k);
    let to_view = |p: [f64; 2]| [(p[0] + 0.5) / k as f64 - 0.5, (p[1] + 0.5) / k as f64 - 0.5];
    let cam = &calibration.camera;
    // The axes: 1 mm segments over +-500 mm, kept where both ends project into the frame.
    for axis in 0..2 {
        let point = |t: f64| if axis == 0 { [t, 0.0] } else { [0.0, t] };
        for i in -500..500 {
            let (a, b) = (i as f64, i as f64 + 1.0);
            if let (Some(pa), Some(pb)) = (cam.project(point(a)), cam.project(point(b))) {
                line(&mut out, to_view(pa), to_view(pb), AXES_RGB);
            }
            if i % 10 == 0 {
                let len = if i % 50 == 0 { 3.0 } else { 1.5 };
                let across = |s: f64| if axis == 0 { [a, s] } else { [s, a] };
                if let (Some(p), Some(q)) = (cam.project(across(-len)), cam.project(across(len))) {
                    line(&mut out, to_view(p), to_view(q), AXES_RGB);
                }
            }
        }
    }
    if let Some(c) = fix_px {
        let c = to_view(c);
        let r = 0.5 * calibration.tip_diameter_mm * cam.px_per_mm() / k as f64 + 2.0;
        for s in 0..48 {
            let (a, b) = (s as f64 / 48.0 * std::f64::consts::TAU, (s + 1) as f64 / 48.0 * std::f64::consts::TAU);
            line(&mut out, [c[0] + r * a.cos(), c[1] + r * a.sin()], [c[0] + r * b.cos(), c[1] + r * b.sin()], FIX_RGB);
        }
        let arm = r + 4.0;
        line(&mut out, [c[0] - arm, c[1]], [c[0] - r, c[1]], FIX_RGB);
        line(&mut out, [c[0] + r, c[1]], [c[0] + arm, c[1]], FIX_RGB);
        line(&mut out, [c[0], c[1] - arm], [c[0], c[1] - r], FIX_RGB);
        line(&mut out, [c[0], c[1] + r], [c[0], c[1] + arm], FIX_RGB);
    }
    out
}

/// Each output pixel the mean of a `k` x `k` block (the edge's partial blocks dropped).
fn downscale(frame: &Frame, k: u32) -> Frame {
    if k == 1 {
        return frame.clone();
    }
    let (w, h) = ((frame.width / k).max(1), (frame.height / k).max(1));
    let mut rgb = Vec::with_capacity((3 * w * h) as usize);
    let n = k * k;
    for v in 0..h {
        for u in 0..w {
            let mut sum = [0u32; 3];
            for dv in 0..k {
                for du in 0..k {
                    let p = frame.at((u * k + du).min(frame.width - 1), (v * k + dv).min(frame.height - 1));
                    (0..3).for_each(|c| sum[c] += p[c] as u32);
                }
            }
            rgb.extend(sum.map(|s| ((s + n / 2) / n) as u8));
        }
    }
    Frame { width: w, height: h, rgb }
}

/// A one-pixel line from `a` to `b` (pixel centres at integers), clipped to the frame.
fn line(f: &mut Frame, a: [f64; 2], b: [f64; 2], rgb: [u8; 3]) {
    let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil().clamp(1.0, 4096.0) as usize;
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (u, v) = ((a[0] + t * (b[0] - a[0])).round(), (a[1] + t * (b[1] - a[1])).round());
        if u >= 0.0 && v >= 0.0 && (u as u32) < f.width && (v as u32) < f.height {
            let i = 3 * (v as usize * f.width as usize + u as usize);
            f.rgb[i..i + 3].copy_from_slice(&rgb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraModel;

    #[test]
    fn the_axes_and_the_ring_land_where_the_calibration_puts_them() {
        // 4 px/mm, the origin at the frame's centre, X to the right and Y up.
        let cam = CameraModel::looking_down(400, 200, 4.0, [0.0, 0.0], 300.0, [0.0, 0.0], 0.0);
        let cal = Calibration::rendered(cam.clone(), 2.0);
        let frame = Frame::filled(400, 200, [40, 40, 40]);
        let v = view(&frame, &cal, Some(cam.project([20.0, 10.0]).unwrap()), 2);
        assert_eq!((v.width, v.height), (200, 100));
        // The X axis is the middle row; 10 mm along it (20 view px from the centre) a tick.
        let o = cam.project([0.0, 0.0]).unwrap().map(|p| ((p + 0.5) / 2.0 - 0.5).round() as u32);
        assert_eq!(v.at(o[0] + 7, o[1]), AXES_RGB);
        assert_eq!(v.at(o[0] + 20, o[1] - 2), AXES_RGB);
        assert_eq!(v.at(o[0] + 15, o[1] - 2), [40, 40, 40]);
        // The ring around (20, 10) mm: radius 1 mm (2 view px) and 2 px more.
        let c = [o[0] + 40, o[1] - 20];
        assert_eq!(v.at(c[0] + 4, c[1]), FIX_RGB);
        assert_eq!(v.at(c[0], c[1]), [40, 40, 40]);
    }
}
