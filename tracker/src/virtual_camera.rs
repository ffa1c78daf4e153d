//! The virtual rig's camera: the twin's catheter rendered through a camera model with a
//! slight tilt and lens distortion, frame by frame along the paper's test protocol, with the
//! truth of every frame.

use catheter_twin::protocol::{generate, ProtocolSet};
use catheter_twin::rig::camera::CameraParams;
use catheter_twin::rig::{Twin, PERIOD_S};

use catheter_twin::rng::Rng;

use crate::board::{render_board, Board, Pose};
use crate::camera::{mul, CameraModel};
use crate::frame::Frame;
use crate::render::Scene;

/// The exposure, s (the paper's: at most 5 ms).
pub const EXPOSURE_S: f64 = 0.005;

/// The rendered camera: 1280 x 720 px, about 7.2 px/mm over the workspace, 300 mm above it,
/// tilted by about a degree, with a barrel lens.
pub fn camera() -> CameraModel {
    CameraModel::looking_down(1280, 720, 7.2, [15.0, 0.0], 300.0, [0.8, -0.5], 1.0).with_distortion([-0.08, 0.01], [0.0005, -0.0003])
}

/// The camera `cam` moved so that it carries the twin's camera effects (`p`: offset, scale,
/// rotation, lens distortion): a frame it takes, tracked with `cam`'s own calibration, puts
/// the tip where the twin's camera model (`CameraParams::project_mm`) does,
///
///   u_meas = c + (1 + s) R(rot) d (1 + k1 r^2 + k2 r^4) + offset,  d = u - c,  r = |d| / f.
///
/// Each is a physical change of the camera, so a calibration of it removes it: the offset
/// moves the camera by -offset; the scale brings it towards the plane point c by 1 / (1 + s);
/// the rotation turns it by rot about the vertical through c; these three are exact. The lens
/// gets the extra radial terms k1 (h/f)^2 and k2 (h/f)^4 (h its height: the same radius in its
/// normalised coordinates), about its principal point: the twin's to first order.
pub fn with_camera_effects(cam: CameraModel, p: &CameraParams) -> CameraModel {
    let mut cam = cam;
    let c = [p.centre_mm[0], p.centre_mm[1], 0.0];
    cam.centre_mm[0] -= p.offset_mm[0];
    cam.centre_mm[1] -= p.offset_mm[1];
    let g = 1.0 / (1.0 + p.scale);
    cam.centre_mm = [0, 1, 2].map(|i| c[i] + g * (cam.centre_mm[i] - c[i]));
    let (sn, cs) = p.rotation_rad.sin_cos();
    let rz = [[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]];
    cam.rotation = mul(&cam.rotation, &rz);
    let d = [cam.centre_mm[0] - c[0], cam.centre_mm[1] - c[1]];
    // Rz(-rot) (C - c).
    cam.centre_mm[0] = c[0] + cs * d[0] + sn * d[1];
    cam.centre_mm[1] = c[1] - sn * d[0] + cs * d[1];
    let q = (cam.centre_mm[2] / p.focal_mm).powi(2);
    cam.radial = [cam.radial[0] + p.k1 * q, cam.radial[1] + p.k2 * q * q];
    cam
}

/// `frames` scenes of the twin along the paper's test protocol from `seed` (five trials at a
/// time, as many as it takes), one per step (10 Hz): the shape at the step, the tip moving
/// over the exposure as it moves over the step.
pub fn twin_scenes(seed: u64, frames: usize) -> Vec<Scene> {
    let mut twin = Twin::nominal(seed);
    let mut out = Vec::new();
    for batch in 0u64.. {
        for spec in generate(ProtocolSet::Test, 5, seed.wrapping_add(batch)) {
            let Some(first) = spec.commands.first() else { continue };
            twin.reset(*first);
            let mut last = tip(&twin);
            for &cmd in &spec.commands {
                if out.len() == frames {
                    return out;
                }
                twin.step(cmd);
                let scene = step_scene(twin.shape_mm(), last);
                last = scene.tip_mm[1];
                out.push(scene);
            }
        }
    }
    out
}

/// The scene of one 10 Hz step of the twin: its shape now, the tip moving over the exposure
/// (which ends with the step) as it moved from `last_tip_mm` over the step.
pub fn step_scene(shape_mm: Vec<[f64; 2]>, last_tip_mm: [f64; 2]) -> Scene {
    let now = *shape_mm.last().expect("a chain has a tip");
    let f = EXPOSURE_S / PERIOD_S;
    let start = [now[0] - f * (now[0] - last_tip_mm[0]), now[1] - f * (now[1] - last_tip_mm[1])];
    Scene { shape_mm, tip_mm: [start, now], distractors_mm: Vec::new() }
}

fn tip(twin: &Twin) -> [f64; 2] {
    *twin.shape_mm().last().expect("a chain has a tip")
}

/// The board of the rendered calibration set: 9 x 6 inner corners, 8 mm squares.
pub const BOARD: Board = Board { cols: 9, rows: 6, square_mm: 8.0 };

/// Where the rendered set's last board lies on the plane: its first inner corner, mm.
pub const BOARD_ORIGIN_MM: [f64; 2] = [-10.0, 20.0];

/// The rendered calibration set's poses: six boards tilted by up to 28 deg every way across
/// the image, 290 mm from the camera, then one flat on the workspace plane.
pub fn board_poses(camera: &CameraModel) -> Vec<Pose> {
    let tilted = [
        ([0.0, 0.0], [20.0, 0.0], 0.0),
        ([-30.0, 12.0], [0.0, 25.0], 10.0),
        ([30.0, -12.0], [-20.0, 15.0], -15.0),
        ([-25.0, -12.0], [15.0, -20.0], 30.0),
        ([30.0, 12.0], [-25.0, -10.0], 5.0),
        ([5.0, 3.0], [28.0, 28.0], -8.0),
    ];
    let mut v: Vec<Pose> = tilted.iter().map(|&(o, t, s)| Pose::facing(&BOARD, 290.0, o, t, s)).collect();
    v.push(Pose::on_plane(camera, BOARD_ORIGIN_MM));
    v
}

/// The rendered calibration set through [`camera`], named in order (`board_00.png`, ...),
/// noise of 2 DN from `seed`.
pub fn board_images(seed: u64) -> Vec<(String, Frame)> {
    board_images_through(&camera(), seed)
}

/// The same set through another camera (e.g. [`with_camera_effects`]); the last board flat
/// on the plane at [`BOARD_ORIGIN_MM`].
pub fn board_images_through(cam: &CameraModel, seed: u64) -> Vec<(String, Frame)> {
    let mut rng = Rng::derive(seed, 11);
    board_poses(cam).iter().enumerate().map(|(k, pose)| (format!("board_{k:02}.png"), render_board(cam, &BOARD, pose, 2.0, &mut rng))).collect()
}

/// The rendered camera with the camera effects of `effects` (catheter effects syntax; the
/// others are ignored), on the paper's rig.
pub fn camera_for(effects: &catheter_twin::rig::effects::Effects) -> CameraModel {
    with_camera_effects(camera(), &catheter_twin::rig::RigParams::default().and_effects(effects).camera)
}

#[cfg(test)]
mod tests {
    use super::*;
    use catheter_twin::rig::effects::Effects;
    use catheter_twin::rig::RigParams;

    /// The largest distance over the workspace between the twin's camera model and the
    /// rendered camera with its effects, tracked through the nominal calibration, mm.
    fn largest_gap_mm(effects: &str) -> f64 {
        let mut p = RigParams::default().and_effects(&Effects::parse(effects).unwrap()).camera;
        if effects == "lens_distortion" {
            // A lens distorts about its optical axis, which the tilt puts a few mm from the
            // twin's centre: the twin's model about that point.
            p.centre_mm = camera().unproject(camera().principal_px).unwrap();
        }
        let (nominal, moved) = (camera(), with_camera_effects(camera(), &p));
        let mut worst = 0.0f64;
        for i in -6..=6 {
            for j in -5..=5 {
                let u = [15.0 + 6.0 * i as f64, 6.0 * j as f64];
                let seen = nominal.unproject(moved.project(u).unwrap()).unwrap();
                let plate = [(u[0] - p.origin_mm[0]) / 1000.0, (u[1] - p.origin_mm[1]) / 1000.0];
                let twin = p.project_mm(plate);
                worst = worst.max((seen[0] - twin[0]).hypot(seen[1] - twin[1]));
            }
        }
        worst
    }

    #[test]
    fn the_moved_camera_sees_what_the_twins_camera_effects_make() {
        for (effects, within_mm) in [
            ("camera_offset", 1e-9),
            ("camera_scale", 1e-9),
            ("camera_rotation", 1e-9),
            ("camera_offset,camera_scale,camera_rotation", 1e-9),
            ("lens_distortion", 0.02),
        ] {
            let gap = largest_gap_mm(effects);
            assert!(gap < within_mm, "{effects}: {gap:.2e} mm from the twin's");
        }
        // And without effects it is the camera itself.
        assert_eq!(with_camera_effects(camera(), &RigParams::default().camera), camera());
    }
}
