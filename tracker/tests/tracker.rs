//! The tracker on rendered frames with known truth, on frames it must refuse, and from the
//! command line on a rendered sequence.

use catheter_tracker::calibration::{Calibration, CalibrationError};
use catheter_tracker::detect::{detect, Rect, TipModel};
use catheter_tracker::frame::{Frame, FrameError};
use catheter_tracker::render::{render, Look, Scene};
use catheter_tracker::track::{Tracker, TrackerConfig};
use catheter_tracker::virtual_camera::{camera, twin_scenes};
use catheter_twin::rng::Rng;

fn tracker() -> Tracker {
    Tracker::new(Calibration::rendered(camera(), Look::default().tip_diameter_mm), TrackerConfig::default())
}

fn error_mm(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[test]
fn the_twins_tip_is_found_in_every_rendered_frame_within_hundredths_of_a_mm() {
    let (cam, look) = (camera(), Look::default());
    let mut rng = Rng::new(5);
    let mut t = tracker();
    let scenes = twin_scenes(3, 40);
    let mut sq = 0.0;
    for (i, s) in scenes.iter().enumerate() {
        let fix = t.track(&render(&cam, &look, s, &mut rng), i as f64 / 10.0, "rendered").unwrap();
        let mm = fix.mm.unwrap_or_else(|| panic!("frame {i}: no tip ({:?})", fix.why_not));
        let e = error_mm(mm, s.truth_mm());
        assert!(e < 0.05, "frame {i}: {e:.4} mm off");
        assert!(fix.confidence > 0.5, "frame {i}: confidence {}", fix.confidence);
        sq += e * e;
        // Only the first frame is searched whole: the rest are found in the region around
        // the last position.
        assert_eq!(fix.full_frame, i == 0, "frame {i}");
    }
    let rms = (sq / scenes.len() as f64).sqrt();
    assert!(rms < 0.03, "RMS {rms:.4} mm");
}

#[test]
fn a_tip_that_leaves_the_region_is_found_by_the_whole_frame_search() {
    let (cam, look) = (camera(), Look::default());
    let mut rng = Rng::new(1);
    let mut t = tracker();
    let scene = |x: f64| Scene { shape_mm: vec![[x - 60.0, 0.0], [x, 0.0]], tip_mm: [[x, 5.0]; 2], distractors_mm: vec![] };
    let a = t.track(&render(&cam, &look, &scene(0.0), &mut rng), 0.0, "a").unwrap();
    let b = t.track(&render(&cam, &look, &scene(40.0), &mut rng), 0.1, "b").unwrap();
    assert!(error_mm(a.mm.unwrap(), [0.0, 5.0]) < 0.05 && error_mm(b.mm.unwrap(), [40.0, 5.0]) < 0.05);
    assert!(b.full_frame);
}

#[test]
fn no_tip_two_like_tips_a_saturated_or_a_black_frame_give_no_position() {
    let (cam, look) = (camera(), Look::default());
    let mut rng = Rng::new(2);
    let body = vec![[-40.0, 0.0], [10.0, 2.0]];
    // No tip: the catheter's body alone, without its red tip.
    let plain = Look { tip_rgb: look.body_rgb, ..look.clone() };
    let frame = render(&cam, &plain, &Scene { shape_mm: body.clone(), tip_mm: [[10.0, 2.0]; 2], distractors_mm: vec![] }, &mut rng);
    let fix = tracker().track(&frame, 0.0, "no tip").unwrap();
    assert_eq!((fix.mm, fix.confidence, fix.why_not.as_deref()), (None, 0.0, Some("no_tip")));
    // A second red disc like the tip: the tracker cannot tell which is the tip.
    let two = Scene { shape_mm: body, tip_mm: [[10.0, 2.0]; 2], distractors_mm: vec![[30.0, -20.0]] };
    let fix = tracker().track(&render(&cam, &look, &two, &mut rng), 0.0, "two").unwrap();
    assert_eq!((fix.mm, fix.confidence, fix.why_not.as_deref()), (None, 0.0, Some("ambiguous")));
    // A small red speck far off does not count as a second tip.
    let mut one = two.clone();
    one.distractors_mm.clear();
    let mut f = render(&cam, &look, &one, &mut rng);
    for (u, v) in [(100, 100), (101, 100), (100, 101)] {
        let i = 3 * (v * f.width as usize + u);
        f.rgb[i..i + 3].copy_from_slice(&[220, 20, 20]);
    }
    assert!(tracker().track(&f, 0.0, "speck").unwrap().mm.is_some());
    for (rgb, why) in [([255, 255, 255], "saturated"), ([3, 2, 4], "dark")] {
        let fix = tracker().track(&Frame::filled(1280, 720, rgb), 0.0, why).unwrap();
        assert_eq!((fix.mm, fix.confidence, fix.why_not.as_deref()), (None, 0.0, Some(why)));
    }
}

#[test]
fn the_detector_takes_another_colour() {
    let cam = camera();
    let green = Look { tip_rgb: [40.0, 190.0, 60.0], ..Look::default() };
    let s = Scene { shape_mm: vec![[-30.0, 0.0], [20.0, 10.0]], tip_mm: [[20.0, 10.0]; 2], distractors_mm: vec![] };
    let frame = render(&cam, &green, &s, &mut Rng::new(3));
    let red = TipModel { diameter_px: 2.0 * cam.px_per_mm(), ..TipModel::default() };
    assert!(detect(&frame, Rect::all(&frame), &red).px.is_none(), "a red model sees no green tip");
    let model = TipModel { hue_deg: 125.0, ..red };
    let px = detect(&frame, Rect::all(&frame), &model).px.expect("the green tip");
    assert!(error_mm(cam.unproject(px).unwrap(), [20.0, 10.0]) < 0.05);
}

#[test]
fn a_frame_of_another_size_or_a_bad_calibration_is_an_error_naming_the_file() {
    let e = tracker().track(&Frame::filled(640, 480, [200; 3]), 0.0, "cam0/frame_7.png").unwrap_err();
    assert!(matches!(e, FrameError::Size { got_w: 640, want_w: 1280, .. }));
    assert!(e.to_string().starts_with("cam0/frame_7.png: the frame is 640x480 px"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cal.json");
    std::fs::write(&p, "{\"camera\": 3}").unwrap();
    let e = Calibration::read(&p).unwrap_err();
    assert!(matches!(e, CalibrationError::Json { .. }) && e.to_string().contains("cal.json"), "{e}");
    let mut c = Calibration::rendered(camera(), 2.0);
    c.tip_diameter_mm = -1.0;
    c.write(&p).unwrap();
    assert!(matches!(Calibration::read(&p).unwrap_err(), CalibrationError::Value { field: "tip_diameter_mm", .. }));
    assert!(matches!(Calibration::read(&dir.path().join("none.json")).unwrap_err(), CalibrationError::Read { .. }));
}

#[test]
fn tracker_track_replays_a_rendered_sequence_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let bin = env!("CARGO_BIN_EXE_tracker");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        out
    };
    run(&["render", "--out", seq.to_str().unwrap(), "--frames", "8", "--seed", "4"]);
    let csv = dir.path().join("track.csv");
    run(&["track", "--frames", seq.to_str().unwrap(), "--calibration", seq.join("calibration.json").to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    let rows: Vec<Vec<String>> = std::fs::read_to_string(&csv).unwrap().lines().map(|l| l.split(',').map(String::from).collect()).collect();
    assert_eq!(rows[0], ["t_s", "x_mm", "y_mm", "confidence"]);
    let truth: Vec<Vec<f64>> =
        std::fs::read_to_string(seq.join("truth.csv")).unwrap().lines().skip(1).map(|l| l.split(',').skip(1).map(|x| x.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 1 + truth.len());
    for (row, t) in rows[1..].iter().zip(&truth) {
        let v: Vec<f64> = row.iter().map(|x| x.parse().unwrap()).collect();
        assert_eq!(v[0], t[0], "the capture time from times.csv");
        assert!(error_mm([v[1], v[2]], [t[1], t[2]]) < 0.05, "{row:?} against {t:?}");
    }
    // A directory without frames is refused by name.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = std::process::Command::new(bin)
        .args(["track", "--frames", empty.to_str().unwrap(), "--calibration", seq.join("calibration.json").to_str().unwrap(), "--out", csv.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("empty: no PNG or JPEG frames"));
}

#[test]
fn tracker_run_sends_the_bridge_one_sample_per_frame_at_the_frames_pace() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let bin = env!("CARGO_BIN_EXE_tracker");
    assert!(std::process::Command::new(bin).args(["render", "--out", seq.to_str().unwrap(), "--frames", "5"]).status().unwrap().success());
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    port.set_read_timeout(Some(std::time::Duration::from_secs(10))).unwrap();
    let address = port.local_addr().unwrap().to_string();
    let t0 = std::time::Instant::now();
    let out = std::process::Command::new(bin)
        .args(["run", "--frames", seq.to_str().unwrap(), "--calibration", seq.join("calibration.json").to_str().unwrap(), "--send", &address])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The five frames are 0.1 s apart: the last is sent no sooner than 0.4 s after the first.
    assert!(t0.elapsed().as_secs_f64() >= 0.4);
    let truth: Vec<Vec<f64>> =
        std::fs::read_to_string(seq.join("truth.csv")).unwrap().lines().skip(1).map(|l| l.split(',').skip(1).map(|x| x.parse().unwrap()).collect()).collect();
    let mut buf = [0u8; 512];
    for t in &truth {
        let n = port.recv(&mut buf).unwrap();
        // What the bridge reads (`catheter_wire::TipSample`), the time from the sequence's start.
        let s: catheter_wire::TipSample = serde_json::from_slice(&buf[..n]).unwrap();
        assert!((s.t_s - t[0]).abs() < 1e-9, "{s:?} against {t:?}");
        assert!(error_mm([s.x_mm, s.y_mm], [t[1], t[2]]) < 0.05 && s.confidence.unwrap() > 0.5, "{s:?} against {t:?}");
    }
}
