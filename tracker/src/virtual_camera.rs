//! The virtual rig's camera: the twin's catheter rendered through a camera model with a
//! slight tilt and lens distortion, frame by frame along the paper's test protocol, with the
//! truth of every frame.

use catheter_twin::protocol::{generate, ProtocolSet};
use catheter_twin::rig::{Twin, PERIOD_S};

use catheter_twin::rng::Rng;

use crate::board::{render_board, Board, Pose};
use crate::camera::CameraModel;
use crate::frame::Frame;
use crate::render::Scene;

/// The exposure, s (the paper's: at most 5 ms).
pub const EXPOSURE_S: f64 = 0.005;

/// The rendered camera: 1280 x 720 px, about 7.2 px/mm over the workspace, 300 mm above it,
/// tilted by about a degree, with a barrel lens.
pub fn camera() -> CameraModel {
    CameraModel::looking_down(1280, 720, 7.2, [15.0, 0.0], 300.0, [0.8, -0.5], 1.0).with_distortion([-0.08, 0.01], [0.0005, -0.0003])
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
    let cam = camera();
    let mut rng = Rng::derive(seed, 11);
    board_poses(&cam).iter().enumerate().map(|(k, pose)| (format!("board_{k:02}.png"), render_board(&cam, &BOARD, pose, 2.0, &mut rng))).collect()
}
