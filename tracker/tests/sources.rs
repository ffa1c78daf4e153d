//! The sources: recorded sequences (frame directories, MJPEG files) replayed through the live
//! loop, a source that fails and is reopened, and the bad inputs each names.

use std::ops::ControlFlow;
use std::time::Duration;

use catheter_tracker::calibration::Calibration;
use catheter_tracker::frame::Frame;
use catheter_tracker::live::{self, Event};
use catheter_tracker::render::{render, Look};
use catheter_tracker::source::{Captured, FrameSource, Playback, Recorded, SourceError, SourceSpec};
use catheter_tracker::track::{Tracker, TrackerConfig};
use catheter_tracker::virtual_camera::{camera, twin_scenes};
use catheter_twin::rng::Rng;

fn tracker() -> Tracker {
    Tracker::new(Calibration::rendered(camera(), Look::default().tip_diameter_mm), TrackerConfig::default())
}

/// `n` rendered frames of the twin and their truth, mm.
fn rendered(n: usize) -> Vec<(Frame, [f64; 2])> {
    let (cam, look, mut rng) = (camera(), Look::default(), Rng::new(3));
    twin_scenes(2, n).iter().map(|s| (render(&cam, &look, s, &mut rng), s.truth_mm())).collect()
}

fn error_mm(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Every fix the live loop makes on `source`, and its last status.
fn fixes(source: Box<dyn FrameSource>) -> (Vec<catheter_tracker::track::Fix>, live::Status, usize) {
    let (mut out, mut ended, mut source) = (Vec::new(), 0, Some(source));
    let status = live::run(
        || source.take().ok_or_else(|| SourceError::Open { source_name: "test".into(), why: "opened twice".into() }),
        &mut tracker(),
        Duration::from_millis(1),
        |e, _| {
            match e {
                Event::Fix { fix, .. } => out.push(fix.clone()),
                Event::Ended => ended += 1,
                Event::Lost(e) | Event::Skipped(e) => panic!("{e}"),
            }
            ControlFlow::Continue(())
        },
    );
    (out, status, ended)
}

#[test]
fn an_mjpeg_file_replays_through_the_live_loop_twice_over() {
    let frames = rendered(6);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rec.mjpeg");
    std::fs::write(&file, frames.iter().flat_map(|(f, _)| f.to_jpeg(92)).collect::<Vec<u8>>()).unwrap();
    let source = Recorded::mjpeg(&file, Playback { fps: 10.0, paced: false, repeat: 2 }).unwrap();
    assert_eq!(source.len(), 6);
    let (fixes, status, ended) = fixes(Box::new(source));
    assert_eq!((fixes.len(), ended, status.found, status.frames), (12, 1, 12, 12));
    for (k, fix) in fixes.iter().enumerate() {
        // The second pass's times follow the first's.
        assert!((fix.t_s - k as f64 * 0.1).abs() < 1e-9, "frame {k}: t {}", fix.t_s);
        // JPEG at quality 92 moves the centroid by a few thousandths of a mm.
        let e = error_mm(fix.mm.unwrap(), frames[k % 6].1);
        assert!(e < 0.05, "frame {k}: {e:.4} mm off");
    }
    assert!(status.fps > 0.0 && status.latency_s > 0.0 && status.problem.is_none(), "{status:?}");
    assert_eq!(status.source, format!("mjpeg:{}", file.display()));
}

#[test]
fn a_frame_directory_takes_its_times_from_times_csv_and_paces_them() {
    let frames = rendered(4);
    let dir = tempfile::tempdir().unwrap();
    let mut times = String::from("frame,t_s\n");
    for (i, (f, _)) in frames.iter().enumerate() {
        let name = format!("f{i}.jpg");
        std::fs::write(dir.path().join(&name), f.to_jpeg(95)).unwrap();
        times += &format!("{name},{}\n", 5.0 + 0.05 * i as f64);
    }
    std::fs::write(dir.path().join("times.csv"), &times).unwrap();
    let t0 = std::time::Instant::now();
    let spec: SourceSpec = format!("frames:{}", dir.path().display()).parse().unwrap();
    let (fixes, ..) = fixes(spec.open([1280, 720], Playback { fps: 30.0, paced: true, repeat: 1 }).unwrap());
    // Paced: the last of four frames 0.05 s apart comes 0.15 s after the first.
    assert!(t0.elapsed() >= Duration::from_millis(150));
    assert_eq!(fixes.iter().map(|f| f.t_s).collect::<Vec<_>>(), vec![5.0, 5.05, 5.1, 5.15]);
    // A times.csv without a frame's row, or with a bad time, is refused by file and line.
    std::fs::write(dir.path().join("times.csv"), "frame,t_s\nf0.jpg,0\nf1.jpg,x\n").unwrap();
    let e = Recorded::frames(dir.path(), Playback::default()).err().unwrap().to_string();
    assert!(e.contains("times.csv:3") && e.contains("'x' is not a number"), "{e}");
    std::fs::write(dir.path().join("times.csv"), "frame,t_s\nf0.jpg,0\n").unwrap();
    let e = Recorded::frames(dir.path(), Playback::default()).err().unwrap().to_string();
    assert!(e.contains("times.csv") && e.contains("no row for f1.jpg"), "{e}");
}

#[test]
fn bad_recordings_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mjpeg");
    std::fs::write(&junk, b"not a video").unwrap();
    let e = Recorded::mjpeg(&junk, Playback::default()).err().unwrap().to_string();
    assert!(e.starts_with(&format!("{}: no JPEG images", junk.display())), "{e}");
    let e = Recorded::mjpeg(&dir.path().join("none.mjpeg"), Playback::default()).err().unwrap().to_string();
    assert!(e.contains("none.mjpeg"), "{e}");
    // A cut recording: the last image has no end.
    let jpeg = Frame::filled(64, 48, [10, 20, 30]).to_jpeg(80);
    let cut = dir.path().join("cut.mjpeg");
    std::fs::write(&cut, [jpeg.clone(), jpeg[..jpeg.len() / 2].to_vec()].concat()).unwrap();
    let e = Recorded::mjpeg(&cut, Playback::default()).err().unwrap().to_string();
    assert!(e.contains("cut.mjpeg") && e.contains("is cut short"), "{e}");
    // Frames of another size than the calibration's are skipped and named; the loop goes on.
    let small = dir.path().join("small.mjpeg");
    std::fs::write(&small, [jpeg.clone(), jpeg].concat()).unwrap();
    let mut source = Some(Box::new(Recorded::mjpeg(&small, Playback::default()).unwrap()) as Box<dyn FrameSource>);
    let mut skipped = Vec::new();
    live::run(
        || Ok(source.take().unwrap()),
        &mut tracker(),
        Duration::from_millis(1),
        |e, _| {
            if let Event::Skipped(e) = e {
                skipped.push(e.to_string());
            }
            ControlFlow::Continue(())
        },
    );
    assert_eq!(skipped.len(), 2);
    assert!(skipped[0].contains("small.mjpeg frame 1: the frame is 64x48 px, the calibration is for 1280x720 px"), "{}", skipped[0]);
}

/// A camera that gives `fail_after` frames, then fails as an unplugged one does.
struct Flaky {
    frames: Vec<(Frame, [f64; 2])>,
    next: usize,
    fail_after: usize,
}

impl FrameSource for Flaky {
    fn next_frame(&mut self) -> Result<Option<Captured>, SourceError> {
        if self.next == self.fail_after {
            return Err(SourceError::Read { source_name: "/dev/video7".into(), why: "the camera stopped: No such device".into() });
        }
        let (frame, _) = self.frames[self.next % self.frames.len()].clone();
        self.next += 1;
        Ok(Some(Captured { frame, t_s: self.next as f64, at: std::time::Instant::now(), name: format!("frame {}", self.next) }))
    }
    fn describe(&self) -> String {
        "camera:/dev/video7".into()
    }
}

#[test]
fn a_camera_that_vanishes_is_reported_and_reopened() {
    let frames = rendered(3);
    let mut opens = 0;
    let (mut events, mut fixes) = (Vec::new(), 0);
    let status = live::run(
        || {
            opens += 1;
            match opens {
                // Plugged in, then gone for one try, then back.
                1 | 3 => Ok(Box::new(Flaky { frames: frames.clone(), next: 0, fail_after: 3 }) as Box<dyn FrameSource>),
                _ => Err(SourceError::Open { source_name: "/dev/video7".into(), why: "no such device".into() }),
            }
        },
        &mut tracker(),
        Duration::from_millis(1),
        |e, status| {
            match e {
                Event::Fix { fix, .. } => {
                    assert!(fix.mm.is_some() && status.problem.is_none());
                    fixes += 1;
                }
                Event::Lost(e) => events.push((e.to_string(), status.problem.clone().unwrap())),
                _ => {}
            }
            if fixes == 5 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    );
    assert_eq!(opens, 3);
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(events[0].1.contains("/dev/video7: the camera stopped") && events[0].1.contains("reopening"), "{events:?}");
    assert_eq!(events[1].0, "/dev/video7: no such device");
    // After the reopen the tracker searched the whole frame again.
    assert_eq!((status.frames, status.found), (5, 5));
}

#[test]
fn tracker_capture_saves_frames_every_so_often_with_their_times() {
    let frames = rendered(6);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("rec.mjpeg");
    std::fs::write(&file, frames.iter().flat_map(|(f, _)| f.to_jpeg(90)).collect::<Vec<u8>>()).unwrap();
    let out = dir.path().join("caught");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_tracker"))
        .args(["capture", "--mjpeg", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--count", "3", "--every", "0.2", "--fps", "10"])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // Frames at 0, 0.2 and 0.4 s of the six 0.1 s apart, replayable as a sequence.
    let times = std::fs::read_to_string(out.join("times.csv")).unwrap();
    assert_eq!(times, "frame,t_s\nframe_00000.png,0\nframe_00001.png,0.2\nframe_00002.png,0.4\n");
    let mut replay = Recorded::frames(&out, Playback::default()).unwrap();
    assert_eq!(replay.len(), 3);
    let third = replay.next_frame().unwrap().and(replay.next_frame().unwrap()).and(replay.next_frame().unwrap()).unwrap();
    assert_eq!((third.frame.width, third.frame.height, third.t_s), (1280, 720, 0.4));
    // A camera that is not there is named.
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_tracker"))
        .args(["capture", "--camera", "/dev/no-video9", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("/dev/no-video9: no such device"), "{}", String::from_utf8_lossy(&run.stderr));
}
