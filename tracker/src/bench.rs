//! `tracker bench`: the tracker on rendered frames of the twin with known truth: the camera
//! calibrated from the rendered checkerboards, the tip's error in mm through that calibration
//! (and through the camera's exact model), the static repeatability, and the time per frame
//! with and without the region of interest.

use std::time::Instant;

use catheter_twin::rng::Rng;
use serde::Serialize;

use crate::calibration::{CalibrateError, Calibration};
use crate::render::{render, Look, Scene};
use crate::track::{Tracker, TrackerConfig};
use crate::virtual_camera::{board_images, board_images_through, camera, camera_for, twin_scenes, BOARD, BOARD_ORIGIN_MM};

/// The twin's camera effects the bench puts into the rendered camera, at their default sizes.
pub const CAMERA_EFFECTS: &str = "camera_offset,camera_scale,camera_rotation,lens_distortion";

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Frames of the moving tip (along the test protocol at 10 Hz).
    pub moving: usize,
    /// Frames of a still tip (the first moving frame's scene, new noise each).
    pub still: usize,
    /// The seed of the commands and the noise.
    pub seed: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig { moving: 1000, still: 100, seed: 1 }
    }
}

/// The figures.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Checkerboard images the camera was calibrated from.
    pub board_images: usize,
    /// The calibration's RMS reprojection error, px.
    pub reprojection_px: f64,
    /// The same on the plane, mm.
    pub reprojection_mm: f64,
    /// RMS over the visible plane (a 5 mm grid) of the calibrated mapping against the true
    /// camera's, mm.
    pub plane_rms_mm: f64,
    /// Its largest, mm.
    pub plane_max_mm: f64,
    /// The tip's RMS error through the camera's exact model (the detector alone), mm.
    pub exact_rms_mm: f64,
    /// Frames tracked, moving and still.
    pub frames: usize,
    /// Frames with a position.
    pub found: usize,
    /// Frames with a position that came from the full-frame search.
    pub full_frame: usize,
    /// RMS of the tip's error through the calibration over every frame with a position, mm.
    pub rms_mm: f64,
    /// Its 99th percentile, mm.
    pub p99_mm: f64,
    /// Its largest, mm.
    pub max_mm: f64,
    /// Standard deviation of the still tip's position, mm.
    pub still_sd_mm: f64,
    /// Median time per frame in the region of interest, ms.
    pub roi_ms: f64,
    /// Median time per frame searched whole, ms.
    pub full_ms: f64,
    /// The frames' size, px.
    pub size_px: [u32; 2],
    /// The camera moved to carry the twin's camera effects ([`CAMERA_EFFECTS`]), over the
    /// first 200 moving frames: the tip's RMS error through a calibration from that camera's
    /// own boards, mm.
    pub effects_calibrated_rms_mm: f64,
    /// The same through the unmoved camera's calibration (the calibration skipped), mm.
    pub effects_skipped_rms_mm: f64,
    /// Median time to decode a frame as a camera's MJPEG gives it (JPEG, quality 90), ms.
    pub jpeg_decode_ms: f64,
    /// Median time from a JPEG frame's hand-over to its sample (decoding, then the tracker in
    /// its region of interest): the in-process tracker's latency, ms.
    pub frame_to_sample_ms: f64,
    /// Median time of a sample's UDP datagram over loopback, from send to receive (the
    /// external tracker's extra hop to the bridge), ms.
    pub udp_hop_ms: f64,
}

/// Run it; `progress(done, total)` after each frame.
pub fn run(cfg: &BenchConfig, mut progress: impl FnMut(usize, usize)) -> Result<BenchReport, CalibrateError> {
    let cam = camera();
    let look = Look::default();
    let boards = board_images(cfg.seed);
    let calibration = Calibration::from_boards(&boards, &BOARD, BOARD_ORIGIN_MM, look.tip_diameter_mm)?;
    let mut plane = Vec::new();
    for x in (-60..=90).step_by(5) {
        for y in (-45..=45).step_by(5) {
            let p = [x as f64, y as f64];
            let Some(px) = cam.project(p).filter(|q| q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= cam.width_px as f64 - 1.0 && q[1] <= cam.height_px as f64 - 1.0)
            else {
                continue;
            };
            if let Some(q) = calibration.camera.unproject(px) {
                plane.push((q[0] - p[0]).hypot(q[1] - p[1]));
            }
        }
    }
    let mut scenes = twin_scenes(cfg.seed, cfg.moving);
    let still: Vec<Scene> = scenes.first().map(|s| Scene { tip_mm: [s.tip_mm[1]; 2], ..s.clone() }).into_iter().cycle().take(cfg.still).collect();
    let moving = scenes.len();
    scenes.extend(still);
    let total = scenes.len();
    let mut rng = Rng::derive(cfg.seed, 7);
    let mut tracker = Tracker::new(calibration.clone(), TrackerConfig::default());
    let mut exact = Tracker::new(Calibration::rendered(cam.clone(), look.tip_diameter_mm), TrackerConfig::default());
    let mut whole = Tracker::new(calibration.clone(), TrackerConfig::default());
    let (mut errors, mut exact_errors, mut still_fixes, mut roi_ms, mut full_ms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut full_frame = 0;
    let off = |mm: [f64; 2], truth: [f64; 2]| (mm[0] - truth[0]).hypot(mm[1] - truth[1]);
    for (i, scene) in scenes.iter().enumerate() {
        let frame = render(&cam, &look, scene, &mut rng);
        let t = Instant::now();
        let fix = tracker.track(&frame, i as f64 / 30.0, "rendered").expect("rendered frames have the camera's size");
        roi_ms.push(t.elapsed().as_secs_f64() * 1e3);
        whole.lose();
        let t = Instant::now();
        whole.track(&frame, 0.0, "rendered").expect("same size");
        full_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(mm) = exact.track(&frame, 0.0, "rendered").expect("same size").mm {
            exact_errors.push(off(mm, scene.truth_mm()));
        }
        if let Some(mm) = fix.mm {
            errors.push(off(mm, scene.truth_mm()));
            full_frame += usize::from(fix.full_frame);
            if i >= moving {
                still_fixes.push(mm);
            }
        }
        progress(i + 1, total);
    }
    let rms = |e: &[f64]| (e.iter().map(|e| e * e).sum::<f64>() / e.len().max(1) as f64).sqrt();
    let (calibrated, skipped) = camera_effects(cfg, &look, &scenes[..moving.min(200)])?;
    let (jpeg_decode_ms, frame_to_sample_ms) = jpeg_latency(&cam, &look, &calibration, &scenes[..moving.min(100)], cfg.seed);
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |p: f64| sorted.get(((sorted.len() as f64 * p).ceil() as usize).saturating_sub(1)).copied().unwrap_or(f64::NAN);
    let n = still_fixes.len().max(1) as f64;
    let mean = [still_fixes.iter().map(|p| p[0]).sum::<f64>() / n, still_fixes.iter().map(|p| p[1]).sum::<f64>() / n];
    let still_sd_mm = (still_fixes.iter().map(|p| (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2)).sum::<f64>() / n).sqrt();
    Ok(BenchReport {
        board_images: boards.len(),
        reprojection_px: calibration.reprojection_px,
        reprojection_mm: calibration.reprojection_mm,
        plane_rms_mm: rms(&plane),
        plane_max_mm: plane.iter().copied().fold(0.0, f64::max),
        exact_rms_mm: rms(&exact_errors),
        frames: total,
        found: errors.len(),
        full_frame,
        rms_mm: rms(&errors),
        p99_mm: pct(0.99),
        max_mm: sorted.last().copied().unwrap_or(f64::NAN),
        still_sd_mm,
        roi_ms: median(&mut roi_ms),
        full_ms: median(&mut full_ms),
        size_px: [cam.width_px, cam.height_px],
        effects_calibrated_rms_mm: rms(&calibrated),
        effects_skipped_rms_mm: rms(&skipped),
        jpeg_decode_ms,
        frame_to_sample_ms,
        udp_hop_ms: udp_hop_ms(200),
    })
}

/// The tip's errors, mm, on `scenes` rendered through the camera with the twin's camera
/// effects: through a calibration of that camera, and through the unmoved camera's.
fn camera_effects(cfg: &BenchConfig, look: &Look, scenes: &[Scene]) -> Result<(Vec<f64>, Vec<f64>), CalibrateError> {
    let effects = catheter_twin::rig::effects::Effects::parse(CAMERA_EFFECTS).expect("the catalogue's names");
    let moved = camera_for(&effects);
    let cal = Calibration::from_boards(&board_images_through(&moved, cfg.seed), &BOARD, BOARD_ORIGIN_MM, look.tip_diameter_mm)?;
    let mut calibrated = Tracker::new(cal, TrackerConfig::default());
    let mut skipped = Tracker::new(Calibration::rendered(camera(), look.tip_diameter_mm), TrackerConfig::default());
    let mut rng = Rng::derive(cfg.seed, 13);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for (i, s) in scenes.iter().enumerate() {
        let frame = render(&moved, look, s, &mut rng);
        let t = s.truth_mm();
        let off = |mm: [f64; 2]| (mm[0] - t[0]).hypot(mm[1] - t[1]);
        a.extend(calibrated.track(&frame, i as f64, "moved").expect("same size").mm.map(off));
        b.extend(skipped.track(&frame, i as f64, "moved").expect("same size").mm.map(off));
    }
    Ok((a, b))
}

/// Median JPEG decoding and decoding-plus-tracking times, ms, on `scenes` encoded at quality 90.
fn jpeg_latency(cam: &crate::camera::CameraModel, look: &Look, cal: &Calibration, scenes: &[Scene], seed: u64) -> (f64, f64) {
    let mut rng = Rng::derive(seed, 17);
    let jpegs: Vec<Vec<u8>> = scenes.iter().map(|s| render(cam, look, s, &mut rng).to_jpeg(90)).collect();
    let mut tracker = Tracker::new(cal.clone(), TrackerConfig::default());
    let (mut decode, mut total) = (Vec::new(), Vec::new());
    for (i, j) in jpegs.iter().enumerate() {
        let at = Instant::now();
        let Ok(frame) = crate::source::decode_jpeg(j, "bench") else { return (f64::NAN, f64::NAN) };
        decode.push(at.elapsed().as_secs_f64() * 1e3);
        let _ = tracker.track(&frame, i as f64, "bench");
        total.push(at.elapsed().as_secs_f64() * 1e3);
    }
    (median(&mut decode), median(&mut total))
}

/// Median loopback UDP time of a sample-sized datagram, ms, over `n` of them.
fn udp_hop_ms(n: usize) -> f64 {
    let (Ok(rx), Ok(tx)) = (std::net::UdpSocket::bind("127.0.0.1:0"), std::net::UdpSocket::bind("127.0.0.1:0")) else { return f64::NAN };
    let Ok(to) = rx.local_addr() else { return f64::NAN };
    let sample = br#"{"t_s":12.345678,"x_mm":101.2345,"y_mm":54.0123,"confidence":0.931,"latency_s":0.0123}"#;
    let mut buf = [0u8; 256];
    let mut times = Vec::new();
    for _ in 0..n {
        let at = Instant::now();
        if tx.send_to(sample, to).is_err() || rx.recv(&mut buf).is_err() {
            return f64::NAN;
        }
        times.push(at.elapsed().as_secs_f64() * 1e3);
    }
    median(&mut times)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}
