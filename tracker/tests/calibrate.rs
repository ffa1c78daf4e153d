//! Calibration on rendered checkerboards: the corners where the camera put them, the camera
//! fitted back, and the workspace plane from the last view.

use catheter_tracker::board::render_board;
use catheter_tracker::calibration::{CalibrateError, Calibration};
use catheter_tracker::camera::CameraModel;
use catheter_tracker::corners::{find, CornerError};
use catheter_tracker::frame::Frame;
use catheter_tracker::virtual_camera::{board_images, board_poses, camera, BOARD, BOARD_ORIGIN_MM};
use catheter_tracker::zhang::{calibrate, reproject, workspace_camera};
use catheter_twin::rng::Rng;

fn intrinsic(cam: &CameraModel) -> CameraModel {
    CameraModel { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], centre_mm: [0.0; 3], ..cam.clone() }
}

#[test]
fn corners_are_found_in_order_within_hundredths_of_a_pixel_and_the_camera_is_fitted_back() {
    let cam = camera();
    let origin = BOARD_ORIGIN_MM;
    let mut rng = Rng::new(11);
    let truth_cam = intrinsic(&cam);
    let board_mm = BOARD.points_mm();
    let mut views = Vec::new();
    let mut worst = 0.0f64;
    let mut sq = 0.0;
    for (k, pose) in board_poses(&cam).iter().enumerate() {
        let frame = render_board(&cam, &BOARD, pose, 2.0, &mut rng);
        let found = find(&frame, &BOARD).unwrap_or_else(|e| panic!("view {k}: {e}"));
        for (b, f) in board_mm.iter().zip(&found) {
            let t = reproject(&truth_cam, pose, *b);
            worst = worst.max((t[0] - f[0]).hypot(t[1] - f[1]));
            sq += (t[0] - f[0]).powi(2) + (t[1] - f[1]).powi(2);
        }
        views.push(found);
    }
    let rms = (sq / (board_mm.len() * views.len()) as f64).sqrt();
    assert!(rms < 0.06 && worst < 0.15, "corners {rms:.3} px RMS from where the camera put them, {worst:.3} px at worst");
    let fit = calibrate(&board_mm, &views, (1280, 720)).unwrap();
    assert!(fit.rms_px < 0.2, "reprojection {:.3} px", fit.rms_px);
    let k = fit.intrinsics;
    assert!((k.focal_px[0] / cam.focal_px[0] - 1.0).abs() < 0.005, "{k:?}");
    // On the plane: a pixel seen by the true camera, mapped by the fitted one.
    let fitted = workspace_camera(&fit, (1280, 720), origin);
    let mut worst_mm = 0.0f64;
    for x in (-50..=80).step_by(10) {
        for y in (-40..=40).step_by(10) {
            let p = [x as f64, y as f64];
            let q = fitted.unproject(cam.project(p).unwrap()).unwrap();
            worst_mm = worst_mm.max((q[0] - p[0]).hypot(q[1] - p[1]));
        }
    }
    assert!(worst_mm < 0.05, "the fitted camera maps the plane {worst_mm:.4} mm off at worst");
}

#[test]
fn calibrate_writes_a_calibration_that_maps_the_plane_and_refuses_an_image_without_the_board() {
    let mut images = board_images(3);
    let cal = Calibration::from_boards(&images, &BOARD, BOARD_ORIGIN_MM, 2.0).unwrap();
    assert_eq!(cal.source, "checkerboard");
    assert!(cal.reprojection_px < 0.2 && cal.reprojection_mm < 0.03, "{} px, {} mm", cal.reprojection_px, cal.reprojection_mm);
    let cam = camera();
    let p = [25.0, -10.0];
    let q = cal.camera.unproject(cam.project(p).unwrap()).unwrap();
    assert!((q[0] - p[0]).hypot(q[1] - p[1]) < 0.03, "{q:?}");
    // Through a file and back.
    let dir = tempfile::tempdir().unwrap();
    cal.write(&dir.path().join("cal.json")).unwrap();
    assert_eq!(Calibration::read(&dir.path().join("cal.json")).unwrap(), cal);
    // A blank image among them is named.
    images[2] = ("blank.png".into(), Frame::filled(1280, 720, [120; 3]));
    let e = Calibration::from_boards(&images, &BOARD, BOARD_ORIGIN_MM, 2.0).unwrap_err();
    assert!(matches!(&e, CalibrateError::Board { file, error: CornerError::TooFew { .. } } if file == "blank.png"), "{e}");
    assert!(e.to_string().starts_with("blank.png: no checkerboard"), "{e}");
    // Another board's size is not this one.
    let other = catheter_tracker::board::Board { cols: 7, rows: 5, square_mm: 8.0 };
    assert!(matches!(find(&board_images(3)[0].1, &other), Err(CornerError::Grid { .. })));
}

#[test]
fn tracker_calibrate_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let (boards, cal) = (dir.path().join("boards"), dir.path().join("cal.json"));
    let bin = env!("CARGO_BIN_EXE_tracker");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    assert!(run(&["render-boards", "--out", boards.to_str().unwrap()]).status.success());
    let args =
        ["calibrate", "--images", boards.to_str().unwrap(), "--board", "9x6", "--square-mm", "8", "--origin-mm", "-10,20", "--out", cal.to_str().unwrap()];
    let out = run(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("calibrated from 7 images"));
    let c = Calibration::read(&cal).unwrap();
    assert!(c.reprojection_px < 0.2);
    // A board size that is not the board's, and one that is not a size.
    let mut wrong = args;
    wrong[4] = "8x6";
    let out = run(&wrong);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("board_00.png: no 8x6 checkerboard"), "{}", String::from_utf8_lossy(&out.stderr));
    wrong[4] = "nine";
    assert!(String::from_utf8_lossy(&run(&wrong).stderr).contains("expected COLSxROWS"));
}

#[test]
fn the_twins_camera_effects_in_the_rendered_camera_are_removed_by_its_calibration() {
    use catheter_tracker::render::{render, Look};
    use catheter_tracker::track::{Tracker, TrackerConfig};
    use catheter_tracker::virtual_camera::{board_images_through, camera_for, twin_scenes};
    let effects = catheter_twin::rig::effects::Effects::parse(catheter_tracker::bench::CAMERA_EFFECTS).unwrap();
    let moved = camera_for(&effects);
    let look = Look::default();
    let cal = Calibration::from_boards(&board_images_through(&moved, 5), &BOARD, BOARD_ORIGIN_MM, look.tip_diameter_mm).unwrap();
    let mut calibrated = Tracker::new(cal, TrackerConfig::default());
    let mut skipped = Tracker::new(Calibration::rendered(camera(), look.tip_diameter_mm), TrackerConfig::default());
    let mut rng = Rng::new(6);
    let (mut worst_calibrated, mut least_skipped) = (0.0f64, f64::INFINITY);
    for (i, s) in twin_scenes(8, 30).iter().enumerate() {
        let frame = render(&moved, &look, s, &mut rng);
        let t = s.truth_mm();
        let off = |mm: [f64; 2]| (mm[0] - t[0]).hypot(mm[1] - t[1]);
        worst_calibrated = worst_calibrated.max(off(calibrated.track(&frame, i as f64, "moved").unwrap().mm.unwrap()));
        least_skipped = least_skipped.min(off(skipped.track(&frame, i as f64, "moved").unwrap().mm.unwrap()));
    }
    // Calibrated, the tip is where it is; with the calibration skipped, the effects move it
    // (the offset alone by 0.94 mm).
    assert!(worst_calibrated < 0.05, "calibrated: {worst_calibrated:.4} mm at worst");
    assert!(least_skipped > 0.3, "skipped: {least_skipped:.3} mm at least");
}
