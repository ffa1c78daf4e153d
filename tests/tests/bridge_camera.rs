//! The bridge running the camera tracker itself, end to end: a rendered sequence replayed
//! through `--tracker frames:DIR` with its calibration, the tip and the tracker's figures in the
//! state stream, the view at `/camera.mjpeg`; a camera that is missing and a calibration of
//! another size reported while the bridge runs on; the flags checked at start.

use bridge::{Config, RigSpec, TrackerSpec};
use catheter_core::rng::Rng;
use catheter_tracker::calibration::Calibration;
use catheter_tracker::camera::CameraModel;
use catheter_tracker::render::{render, Look};
use catheter_tracker::source::SourceSpec;
use catheter_tracker::virtual_camera::{camera, twin_scenes};
use serde_json::json;
use tests::rig::{config, Client, TOKEN};

fn rendered_calibration() -> Calibration {
    Calibration::rendered(camera(), Look::default().tip_diameter_mm)
}

/// Ten rendered frames 0.1 s apart in `dir` (PNG, with `times.csv`), and their truth, mm.
fn sequence(dir: &std::path::Path) -> Vec<[f64; 2]> {
    let (cam, look, mut rng) = (camera(), Look::default(), Rng::new(9));
    let mut times = String::from("frame,t_s\n");
    let mut truth = Vec::new();
    for (i, s) in twin_scenes(4, 10).iter().enumerate() {
        let name = format!("frame_{i:03}.png");
        render(&cam, &look, s, &mut rng).write_png(&dir.join(&name)).unwrap();
        times += &format!("{name},{}\n", 0.1 * i as f64);
        truth.push(s.truth_mm());
    }
    std::fs::write(dir.join("times.csv"), times).unwrap();
    truth
}

async fn start(tracker: TrackerSpec, calibration: Option<Calibration>) -> Result<bridge::Bridge, String> {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    bridge::start(Config { camera_calibration: calibration, ..config(RigSpec::Virtual, tracker) }, l).await
}

/// The head of a GET and the first `n` bytes of its body (the stream does not end).
async fn http_head(addr: &str, path: &str, until: impl Fn(&[u8]) -> bool) -> Vec<u8> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes()).await.unwrap();
    let mut out = Vec::new();
    let mut buf = [0u8; 8192];
    while !until(&out) {
        let n = tokio::time::timeout(std::time::Duration::from_secs(5), s.read(&mut buf)).await.expect("bytes within 5 s").unwrap();
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
    }
    out
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

#[tokio::test]
async fn the_bridge_tracks_a_replayed_sequence_itself_and_serves_its_view() {
    let dir = tempfile::tempdir().unwrap();
    let truth = sequence(dir.path());
    let spec = SourceSpec::Frames(dir.path().to_path_buf());
    let b = start(TrackerSpec::Camera(spec.clone()), Some(rendered_calibration())).await.unwrap();
    let addr = b.addr.to_string();
    let mut c = Client::authed(&addr, "observe").await;
    assert_eq!(c.hello["tracker"], spec.to_string());
    let s = c.state_until(10.0, |s| s["tracker"] == "ok" && s["tracker_status"]["view"] == true && s["tracker_status"]["fps"].as_f64() > Some(0.0)).await;
    // The sample's time is its frame's capture time (the recording's, pass after pass).
    let tip = &s["tip"];
    let t = tip["t_s"].as_f64().unwrap();
    let frame = ((t / 0.1).round() as usize) % truth.len();
    let (x, y) = (tip["x_mm"].as_f64().unwrap(), tip["y_mm"].as_f64().unwrap());
    let e = (x - truth[frame][0]).hypot(y - truth[frame][1]);
    assert!(e < 0.05, "frame {frame} at {t} s: {e:.4} mm from the truth ({s})");
    let status = &s["tracker_status"];
    assert!(status["latency_s"].as_f64().is_some_and(|l| l > 0.0 && l < 1.0), "{s}");
    assert!(status["confidence"].as_f64().is_some_and(|c| c > 0.5), "{s}");
    assert_eq!(status["problem"], serde_json::Value::Null, "{s}");
    // Frames 0.1 s apart: about 10 a second (loose: this machine may be busy).
    assert!(status["fps"].as_f64().is_some_and(|f| (3.0..30.0).contains(&f)), "{s}");
    // The view: an MJPEG stream whose first part is a JPEG of half the frame's size.
    let head = http_head(&addr, &format!("/camera.mjpeg?token={TOKEN}"), |b| find(b, &[0xFF, 0xD9]).is_some()).await;
    let text = String::from_utf8_lossy(&head);
    assert!(text.starts_with("HTTP/1.1 200") && text.contains("multipart/x-mixed-replace; boundary="), "{}", &text[..200.min(text.len())]);
    let (a, z) = (find(&head, &[0xFF, 0xD8]).unwrap(), find(&head, &[0xFF, 0xD9]).unwrap() + 2);
    let view = catheter_tracker::source::decode_jpeg(&head[a..z], "the view").unwrap();
    assert_eq!((view.width, view.height), (640, 360));
    let refused = http_head(&addr, "/camera.mjpeg?token=nope", |b| b.len() > 12).await;
    assert!(refused.starts_with(b"HTTP/1.1 401"));
}

#[tokio::test]
async fn a_missing_camera_or_a_calibration_of_another_size_is_shown_and_the_bridge_runs_on() {
    let b = start(TrackerSpec::Camera(SourceSpec::Camera("/dev/no-camera-here".into())), Some(rendered_calibration())).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    let s = c.state_until(5.0, |s| s["tracker_status"]["problem"].is_string()).await;
    assert!(s["tracker_status"]["problem"].as_str().unwrap().starts_with("/dev/no-camera-here: no such device"), "{s}");
    assert_eq!(s["tracker"], "missing");
    assert_eq!(c.ask(json!({"op": "ping", "t": 1.0})).await["op"], "pong");
    // Frames of 1280x720 against a calibration for 640x480: each named, none tracked.
    let dir = tempfile::tempdir().unwrap();
    sequence(dir.path());
    let small = Calibration::rendered(CameraModel::looking_down(640, 480, 4.0, [50.0, 60.0], 400.0, [0.0, 0.0], 0.0), 2.0);
    let b = start(TrackerSpec::Camera(SourceSpec::Frames(dir.path().to_path_buf())), Some(small)).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "observe").await;
    let s = c.state_until(5.0, |s| s["tracker_status"]["problem"].is_string()).await;
    let why = s["tracker_status"]["problem"].as_str().unwrap();
    assert!(why.contains("frame_0") && why.contains("the frame is 1280x720 px, the calibration is for 640x480 px"), "{s}");
    assert_eq!(s["tip"], serde_json::Value::Null);
}

#[tokio::test]
async fn the_camera_flags_are_checked_at_start() {
    let e = start(TrackerSpec::Camera(SourceSpec::Camera("/dev/video0".into())), None).await.err().unwrap();
    assert!(e.contains("--tracker camera:/dev/video0 needs --camera-calibration FILE"), "{e}");
    let e = start(TrackerSpec::Virtual, Some(rendered_calibration())).await.err().unwrap();
    assert!(e.contains("--camera-calibration is for --tracker camera:DEVICE"), "{e}");
}

/// The virtual rig seen through its rendered camera: the state says a view is served (the page
/// shows it only then), and the tip comes from the tracked frames.
#[tokio::test]
async fn the_virtual_camera_serves_its_view() {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(config(RigSpec::Virtual, TrackerSpec::VirtualCamera), l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "observe").await;
    let s = c.state_until(10.0, |s| s["tracker"] == "ok" && s["tracker_status"]["view"] == true).await;
    assert!(s["tip"]["x_mm"].as_f64().is_some(), "{s}");
}
