//! The run loop, in one place: on every animation frame it steps the session for at most
//! [`BURST_MS`] (as many steps as the speed owes, or as many as fit at max speed), records the
//! timing, and asks the page to redraw. The main thread is never held for more than a burst
//! plus one render.

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::closure::Closure;
use wasm_bindgen::JsCast;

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

type FrameFn = Closure<dyn FnMut(f64)>;

/// The loop's handle: keeps the frame callback alive while the session plays.
#[derive(Default)]
pub struct RunLoop {
    frame: Rc<RefCell<Option<FrameFn>>>,
    last_frame_ms: Rc<RefCell<Option<f64>>>,
    last_redraw_ms: Rc<RefCell<f64>>,
    scheduled: Rc<RefCell<bool>>,
}

fn request(frame: &Rc<RefCell<Option<FrameFn>>>) -> bool {
    let (Some(w), Some(f)) = (web_sys::window(), frame.borrow().as_ref().map(|f| f.as_ref().unchecked_ref::<js_sys::Function>().clone())) else {
        return false;
    };
    w.request_animation_frame(&f).is_ok()
}

/// One frame's stepping, for at most `burst_ms`: returns whether to keep playing.
pub fn frame(s: &mut Session, gap_ms: Option<f64>, burst_ms: f64) -> bool {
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
                s.owed_steps -= 1.0;
            }
        }
        None => {
            // Env steps: a comparison steps two runs at a time.
            let mut n = 0u64;
            while now_ms() - t0 < burst_ms {
                let k = s.step() as u64;
                if k == 0 {
                    break;
                }
                n += k;
            }
            s.timing.max_speed_steps += n;
            s.timing.max_speed_ms += now_ms() - t0;
        }
    }
    s.timing.longest_burst_ms = s.timing.longest_burst_ms.max(now_ms() - t0);
    if s.idle() {
        s.playing = false;
    }
    s.playing
}

impl RunLoop {
    /// Make sure frames are coming while `session` plays; `redraw` runs after each frame.
    pub fn ensure(&self, session: Rc<RefCell<Session>>, redraw: Rc<dyn Fn()>) {
        if *self.scheduled.borrow() {
            return;
        }
        let (frame_slot, last, scheduled, last_redraw) = (self.frame.clone(), self.last_frame_ms.clone(), self.scheduled.clone(), self.last_redraw_ms.clone());
        *last.borrow_mut() = None;
        let f: FrameFn = Closure::new(move |_ts: f64| {
            let now = now_ms();
            let gap = last.borrow().map(|l| now - l);
            *last.borrow_mut() = Some(now);
            let max_speed = session.borrow().setup.speed == catheter_core::link::Speed::Max;
            let redraw_due = !max_speed || now - *last_redraw.borrow() >= MAX_SPEED_REDRAW_MS;
            // A frame that redraws steps briefly: the render has the rest of the frame.
            let more = frame(&mut session.borrow_mut(), gap, if redraw_due && max_speed { BURST_MS / 4.0 } else { BURST_MS });
            if !more || redraw_due {
                *last_redraw.borrow_mut() = now;
                redraw();
            }
            if more {
                request(&frame_slot);
            } else {
                *scheduled.borrow_mut() = false;
            }
        });
        *self.frame.borrow_mut() = Some(f);
        *self.scheduled.borrow_mut() = request(&self.frame);
    }
}
