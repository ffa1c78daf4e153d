//! The run loop, in one place: on every animation frame the session steps for at most
//! [`BURST_MS`] ([`frame`]: as many steps as the speed owes, or as many as fit at max speed) and
//! records the timing; the page redraws after it (at max speed at most every
//! [`MAX_SPEED_REDRAW_MS`]). The main thread is never held for more than a burst plus one
//! render. [`RunLoop`] is only the clock: the store (`crate::store`) turns each frame into an
//! action.

use std::cell::RefCell;
use std::rc::Rc;

use gloo::render::{request_animation_frame, AnimationFrame};

use crate::session::{steps_per_second, Session};

/// The longest a frame's stepping may run, ms (a 60 Hz frame is 16.7 ms; the rest is the
/// render's).
pub const BURST_MS: f64 = 8.0;

/// A frame longer than this missed the 60 Hz deadline, ms.
pub const SLOW_FRAME_MS: f64 = 17.0;

/// At max speed the page redraws at most this often, ms (the frames between only step).
pub const MAX_SPEED_REDRAW_MS: f64 = 100.0;

/// Milliseconds since the page started loading (`performance.now()`).
pub fn now_ms() -> f64 {
    web_sys::window().and_then(|w| w.performance()).map(|p| p.now()).unwrap_or(0.0)
}

/// What a frame calls: (now, gap since the frame before), ms.
type OnFrame = Rc<dyn Fn(f64, Option<f64>)>;

/// The animation-frame clock: asked for a frame, it calls its `on_frame` once on the next one
/// with the time and the gap since the frame before (`None` for the first of a run of
/// frames). The page's store dispatches that as an action (`crate::store::Action::Frame`).
#[derive(Default)]
pub struct RunLoop {
    on_frame: RefCell<Option<OnFrame>>,
    state: Rc<RefCell<Clock>>,
}

#[derive(Default)]
struct Clock {
    last_frame_ms: Option<f64>,
    /// The frame asked for (dropping it cancels it if it has not come).
    pending: Option<AnimationFrame>,
    scheduled: bool,
    in_frame: bool,
}

/// One frame's stepping, for at most `burst_ms`, `after` called after each step (within the
/// burst's time): returns whether to keep playing.
pub fn frame(s: &mut Session, gap_ms: Option<f64>, burst_ms: f64, after: &mut dyn FnMut(&Session)) -> bool {
    if !s.playing {
        return false;
    }
    if let Some(g) = gap_ms {
        s.timing.longest_frame_ms = s.timing.longest_frame_ms.max(g);
        s.timing.frames += 1;
        s.timing.slow_frames += u64::from(g > SLOW_FRAME_MS);
    }
    if s.timing.first_frame_ms.is_none() && s.runs.first().is_some_and(|r| r.trace().steps() > 0) {
        // The previous frame's steps have been drawn by now.
        s.timing.first_frame_ms = Some(now_ms());
    }
    let t0 = now_ms();
    match steps_per_second(s.setup.speed) {
        Some(rate) => {
            // At most 100 ms of owed time per frame (a hidden tab comes back without a burst).
            s.owed_steps += rate * gap_ms.unwrap_or(1000.0 / 60.0).min(100.0) / 1000.0;
            while s.owed_steps >= 1.0 && now_ms() - t0 < burst_ms {
                if s.step() == 0 {
                    break;
                }
                after(s);
                s.owed_steps -= 1.0;
            }
        }
        None => {
            // Env steps: a comparison steps two runs at a time. The steps' speed leaves out
            // the time of `after` (the shadow's), which the burst includes.
            let (mut n, mut after_ms) = (0u64, 0.0);
            while now_ms() - t0 < burst_ms {
                let k = s.step() as u64;
                if k == 0 {
                    break;
                }
                let ta = now_ms();
                after(s);
                after_ms += now_ms() - ta;
                n += k;
            }
            s.timing.max_speed_steps += n;
            s.timing.max_speed_ms += now_ms() - t0 - after_ms;
        }
    }
    s.timing.longest_burst_ms = s.timing.longest_burst_ms.max(now_ms() - t0);
    if s.idle() {
        s.playing = false;
    }
    s.playing
}

impl RunLoop {
    /// Set what each frame calls with (now, gap), ms.
    pub fn set_on_frame(&self, on_frame: OnFrame) {
        *self.on_frame.borrow_mut() = Some(on_frame);
    }

    /// Ask for the next animation frame (once, however often asked before it comes). Asked
    /// from outside a frame, the frames start afresh (the first has no gap).
    pub fn request(&self) {
        let Some(on_frame) = self.on_frame.borrow().clone() else { return };
        let mut c = self.state.borrow_mut();
        if c.scheduled {
            return;
        }
        if !c.in_frame {
            c.last_frame_ms = None;
        }
        let state = self.state.clone();
        c.scheduled = true;
        c.pending = Some(request_animation_frame(move |_ts| {
            let now = now_ms();
            let gap = {
                let mut c = state.borrow_mut();
                let gap = c.last_frame_ms.map(|l| now - l);
                c.last_frame_ms = Some(now);
                c.scheduled = false;
                c.in_frame = true;
                gap
            };
            on_frame(now, gap);
            state.borrow_mut().in_frame = false;
        }));
    }

    /// No more frames (the page is going): the frame asked for is cancelled.
    pub fn stop(&self) {
        let mut c = self.state.borrow_mut();
        c.pending = None;
        c.scheduled = false;
        self.on_frame.borrow_mut().take();
    }
}
