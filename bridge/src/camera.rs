//! The camera tracker run by the bridge itself (`--tracker camera:DEVICE`, `frames:DIR`,
//! `mjpeg:FILE`, with `--camera-calibration FILE`): the tracker's live loop on a thread of its
//! own, each fix stamped with its frame's capture time into the latest sample, its frame rate,
//! latency and confidence into the state stream, a vanished camera reopened every second, and
//! a view for people at `/camera.mjpeg`.

use std::ops::ControlFlow;
use std::sync::{Arc, Mutex, Weak};
use std::time::{Duration, Instant};

use catheter_tracker::calibration::Calibration;
use catheter_tracker::frame::Frame;
use catheter_tracker::live::{self, Event};
use catheter_tracker::source::{Playback, SourceSpec};
use catheter_tracker::track::{Tracker, TrackerConfig};

use crate::hub::TrackerEvent;
use crate::tracker::TipSample;

/// The view's period, s (5 frames a second).
pub const VIEW_PERIOD_S: f64 = 0.2;
/// The view is the frame shrunk by this (1280x720 to 640x360).
pub const VIEW_SHRINK: u32 = 2;
/// Its JPEG quality.
pub const VIEW_QUALITY: u8 = 75;

/// The latest view: a JPEG of the frame with the workspace's axes and the detection.
#[derive(Clone, Debug, Default)]
pub struct View {
    /// The JPEG; empty before the first.
    pub jpeg: Vec<u8>,
    /// Counts the views (0: none yet).
    pub seq: u64,
}

/// Where the view is kept for `/camera.mjpeg`.
pub type ViewSlot = Arc<Mutex<View>>;

/// Makes a view of every frame at most every [`VIEW_PERIOD_S`].
pub struct Viewer {
    slot: Weak<Mutex<View>>,
    last: Option<Instant>,
}

impl Viewer {
    /// A viewer into `slot`.
    pub fn new(slot: &ViewSlot) -> Viewer {
        Viewer { slot: Arc::downgrade(slot), last: None }
    }

    /// Offer a frame and its fix (px); a view is made when one is due. False once the bridge
    /// has gone.
    pub fn offer(&mut self, frame: &Frame, calibration: &Calibration, fix_px: Option<[f64; 2]>) -> bool {
        let Some(slot) = self.slot.upgrade() else { return false };
        if self.last.is_some_and(|t| t.elapsed().as_secs_f64() < VIEW_PERIOD_S) {
            return true;
        }
        self.last = Some(Instant::now());
        let jpeg = catheter_tracker::overlay::view(frame, calibration, fix_px, VIEW_SHRINK).to_jpeg(VIEW_QUALITY);
        let mut v = slot.lock().unwrap();
        v.jpeg = jpeg;
        v.seq += 1;
        true
    }
}

/// Run `spec` through the tracker on a thread until `to` returns false (the bridge has gone):
/// each fix's sample (its latency from the frame's capture) and the loop's figures; the views
/// go to `view`. A recording is played at its capture times, over and over.
pub fn spawn(
    spec: SourceSpec,
    calibration: Calibration,
    to: impl Fn(TrackerEvent) -> bool + Send + 'static,
    view: &ViewSlot,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let mut viewer = Viewer::new(view);
    std::thread::Builder::new().name("camera".into()).spawn(move || {
        let size = [calibration.camera.width_px, calibration.camera.height_px];
        let playback = Playback { fps: 30.0, paced: true, repeat: 0 };
        let mut tracker = Tracker::new(calibration.clone(), TrackerConfig::default());
        live::run(
            || spec.open(size, playback),
            &mut tracker,
            Duration::from_secs(1),
            |event, status| {
                if let Event::Fix { fix, frame, at } = event {
                    if let Some(p) = fix.mm {
                        let sample =
                            TipSample { t_s: fix.t_s, x_mm: p[0], y_mm: p[1], confidence: Some(fix.confidence), latency_s: Some(at.elapsed().as_secs_f64()) };
                        if !to(TrackerEvent::Sample(sample)) {
                            return ControlFlow::Break(());
                        }
                    }
                    if !viewer.offer(frame, &calibration, fix.px) {
                        return ControlFlow::Break(());
                    }
                }
                if to(TrackerEvent::Live(status.clone())) {
                    ControlFlow::Continue(())
                } else {
                    ControlFlow::Break(())
                }
            },
        );
    })
}
