//! The live loop: frames from a source through the tracker, with the frame rate, the
//! frame-to-fix latency and the confidence; a source that fails (a camera unplugged) is
//! reported and reopened, as the bridge does with a board. `tracker run` and the bridge's
//! in-process tracker are both this loop.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::source::{FrameSource, SourceError};
use crate::track::{Fix, Tracker};

/// The loop's figures, after each frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// The source (`camera:/dev/video0`, `frames:DIR`).
    pub source: String,
    /// Frames per second over the last [`RATE_WINDOW`] frames (0 before two).
    pub fps: f64,
    /// The last frame's latency from its hand-over to its fix (decoding and tracking), s.
    pub latency_s: f64,
    /// The last frame's confidence (0 where it found no tip).
    pub confidence: f64,
    /// Why the last frame has no position (`no_tip`, `ambiguous`, `saturated`, `dark`).
    pub why_not: Option<String>,
    /// Frames tracked since start.
    pub frames: u64,
    /// Of them, with a position.
    pub found: u64,
    /// The source's failure, while it lasts (cleared by the next frame).
    pub problem: Option<String>,
}

/// Frames in the frame rate's window.
pub const RATE_WINDOW: usize = 30;

/// What the loop reports.
#[derive(Debug)]
pub enum Event<'a> {
    /// A frame tracked (with or without a position).
    Fix {
        /// The answer.
        fix: &'a Fix,
        /// The frame (for a view of it).
        frame: &'a crate::frame::Frame,
        /// When the source handed the frame over.
        at: Instant,
    },
    /// The source failed or could not be opened: it is opened again after the pause.
    Lost(&'a SourceError),
    /// A frame was unusable (undecodable, of another size): it is skipped.
    Skipped(&'a SourceError),
    /// The recording has ended.
    Ended,
}

/// Run frames from `open()`'s source through `tracker` until the recording ends or `on` says
/// stop, reopening a failed source every `reopen` (the tracker then searches the whole frame).
pub fn run(
    mut open: impl FnMut() -> Result<Box<dyn FrameSource>, SourceError>,
    tracker: &mut Tracker,
    reopen: Duration,
    mut on: impl FnMut(Event<'_>, &Status) -> ControlFlow<()>,
) -> Status {
    let mut status = Status::default();
    let mut source: Option<Box<dyn FrameSource>> = None;
    let mut handed: VecDeque<Instant> = VecDeque::with_capacity(RATE_WINDOW);
    loop {
        let src = match &mut source {
            Some(s) => s,
            None => match open() {
                Ok(s) => {
                    status.source = s.describe();
                    source.insert(s)
                }
                Err(e) => {
                    status.problem = Some(e.to_string());
                    if on(Event::Lost(&e), &status).is_break() {
                        return status;
                    }
                    std::thread::sleep(reopen);
                    continue;
                }
            },
        };
        let captured = match src.next_frame() {
            Ok(Some(c)) => c,
            Ok(None) => {
                let _ = on(Event::Ended, &status);
                return status;
            }
            Err(e @ SourceError::Frame(_)) => {
                status.problem = Some(e.to_string());
                if on(Event::Skipped(&e), &status).is_break() {
                    return status;
                }
                continue;
            }
            Err(e) => {
                status.problem = Some(format!("{e}; reopening every {:.0} s", reopen.as_secs_f64()));
                source = None;
                handed.clear();
                tracker.lose();
                if on(Event::Lost(&e), &status).is_break() {
                    return status;
                }
                std::thread::sleep(reopen);
                continue;
            }
        };
        let fix = match tracker.track(&captured.frame, captured.t_s, &captured.name) {
            Ok(f) => f,
            Err(e) => {
                let e = SourceError::Frame(e);
                status.problem = Some(e.to_string());
                if on(Event::Skipped(&e), &status).is_break() {
                    return status;
                }
                continue;
            }
        };
        if handed.len() == RATE_WINDOW {
            handed.pop_front();
        }
        handed.push_back(captured.at);
        status.fps = match (handed.front(), handed.back()) {
            (Some(a), Some(b)) if handed.len() > 1 && b > a => (handed.len() - 1) as f64 / b.duration_since(*a).as_secs_f64(),
            _ => 0.0,
        };
        status.latency_s = captured.at.elapsed().as_secs_f64();
        status.confidence = fix.confidence;
        status.why_not = fix.why_not.clone();
        status.frames += 1;
        status.found += u64::from(fix.mm.is_some());
        status.problem = None;
        if on(Event::Fix { fix: &fix, frame: &captured.frame, at: captured.at }, &status).is_break() {
            return status;
        }
    }
}
