//! What the servos may do, decided in one place from plain numbers and a clock, so every rule
//! is tested without hardware:
//!
//! - a target is clamped to the servo ranges (`catheter_core::rig`), and Servo2 is always
//!   written as Servo1 + 180 deg;
//! - the written targets move at most [`Limits::max_step_deg`] within any
//!   [`Limits::window_s`] (5 deg per 100 ms, the paper's largest action): a farther target is
//!   reached over the next periods, never at once;
//! - deadman: a controller silent for [`Limits::deadman_s`], or gone, makes the bridge hold
//!   where the servos are, then after [`Limits::hold_s`] move to the safe pose under the same
//!   rate limit;
//! - e-stop holds and latches until an explicit arm.
//!
//! Nothing is written before the first command or arm; the first write is the safe pose or
//! within one rate-limited step of it.

use catheter_core::rig::{MAX_STEP_DEG, PERIOD_S, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use serde::Serialize;
use std::collections::VecDeque;

/// The limits the bridge enforces (sent to clients in `hello`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Limits {
    /// Servo1's range, deg.
    pub servo1_deg: (f64, f64),
    /// Servo3's range, deg.
    pub servo3_deg: (f64, f64),
    /// Servo2 is written as Servo1 plus this, deg.
    pub servo2_offset_deg: f64,
    /// The most a target moves within `window_s`, deg.
    pub max_step_deg: f64,
    /// The window of the rate limit, s.
    pub window_s: f64,
    /// A controller silent this long trips the deadman, s.
    pub deadman_s: f64,
    /// How long the deadman holds before moving to the safe pose, s.
    pub hold_s: f64,
    /// The safe pose (Servo1, Servo3), deg.
    pub safe_pose_deg: [f64; 2],
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            servo1_deg: SERVO1_RANGE_DEG,
            servo3_deg: SERVO3_RANGE_DEG,
            servo2_offset_deg: 180.0,
            max_step_deg: MAX_STEP_DEG,
            window_s: PERIOD_S,
            deadman_s: 0.5,
            hold_s: 1.0,
            safe_pose_deg: [-45.0, 0.0],
        }
    }
}

impl Limits {
    /// `[t1, t3]` clamped to the ranges.
    pub fn clamp(&self, t: [f64; 2]) -> [f64; 2] {
        [t[0].clamp(self.servo1_deg.0, self.servo1_deg.1), t[1].clamp(self.servo3_deg.0, self.servo3_deg.1)]
    }

    /// The three board targets (Servo1, Servo2, Servo3) of `[t1, t3]`, deg.
    pub fn board_targets(&self, t: [f64; 2]) -> [f64; 3] {
        [t[0], t[0] + self.servo2_offset_deg, t[1]]
    }
}

/// Where the safety logic stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Nothing written yet.
    Idle,
    /// Following the controller's targets.
    Armed,
    /// The controller went silent or left: holding.
    DeadmanHold,
    /// Moving to (or at) the safe pose after a deadman hold.
    SafePose,
    /// E-stopped: holding, commands refused until arm.
    Estop,
}

/// What a command did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Applied {
    /// The goal after clamping (Servo1, Servo3), deg.
    pub goal_deg: [f64; 2],
    /// Written now (Servo1, Servo3), deg: the goal, or as far towards it as the rate allows.
    pub now_deg: [f64; 2],
    /// The command was outside the ranges.
    pub clamped: bool,
    /// The rate limit holds part of the move for later periods.
    pub rate_limited: bool,
}

/// The safety state (see the module doc). Times are seconds on any monotonic clock.
#[derive(Clone, Debug)]
pub struct Safety {
    /// The limits.
    pub limits: Limits,
    mode: Mode,
    goal: [f64; 2],
    written: Option<[f64; 2]>,
    /// Per servo, the values written with their times: the one in force a window ago, then
    /// every later one.
    history: [VecDeque<(f64, f64)>; 2],
    last_command_s: f64,
    held_since_s: f64,
    controller: bool,
}

impl Safety {
    /// Nothing written yet.
    pub fn new(limits: Limits) -> Self {
        let goal = limits.safe_pose_deg;
        Safety { limits, mode: Mode::Idle, goal, written: None, history: Default::default(), last_command_s: 0.0, held_since_s: 0.0, controller: false }
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The targets written last (Servo1, Servo3), deg.
    pub fn written(&self) -> Option<[f64; 2]> {
        self.written
    }

    /// Where the servos are headed (Servo1, Servo3), deg.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// The range servo `i` may be written within at `now_s` under the rate limit.
    fn allowed(&mut self, i: usize, now_s: f64) -> (f64, f64) {
        let h = &mut self.history[i];
        let from = now_s - self.limits.window_s;
        // Keep the latest entry at or before the window's start (the value in force then).
        while h.len() >= 2 && h[1].0 <= from {
            h.pop_front();
        }
        let (lo, hi) = h.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, v)| (lo.min(v), hi.max(v)));
        (hi - self.limits.max_step_deg, lo + self.limits.max_step_deg)
    }

    /// Write as far towards the goal as the rate allows; the new targets if they changed.
    fn advance(&mut self, now_s: f64) -> Option<[f64; 2]> {
        let Some(w) = self.written else {
            // The first write: the safe pose (the servos' position is unknown before it).
            let p = self.limits.clamp(self.limits.safe_pose_deg);
            self.written = Some(p);
            for (h, v) in self.history.iter_mut().zip(p) {
                h.push_back((now_s, v));
            }
            return Some(p);
        };
        let mut next = w;
        for (i, n) in next.iter_mut().enumerate() {
            let (lo, hi) = self.allowed(i, now_s);
            *n = self.goal[i].clamp(lo.min(w[i]), hi.max(w[i]));
        }
        if next == w {
            return None;
        }
        for i in 0..2 {
            if next[i] != w[i] {
                self.history[i].push_back((now_s, next[i]));
            }
        }
        self.written = Some(next);
        Some(next)
    }

    /// A controller took control (or left, `false`: the deadman holds).
    pub fn set_controller(&mut self, present: bool, now_s: f64) {
        self.controller = present;
        if !present && self.mode == Mode::Armed {
            self.hold(Mode::DeadmanHold, now_s);
        }
        self.last_command_s = now_s;
    }

    fn hold(&mut self, mode: Mode, now_s: f64) {
        self.mode = mode;
        self.held_since_s = now_s;
        if let Some(w) = self.written {
            self.goal = w;
        }
    }

    /// The controller's targets `[t1, t3]`: the goal becomes them, clamped, and as much of
    /// the move as the rate allows is written now. `Err` in an e-stop. The new board targets
    /// come back with the result when something is to be written.
    pub fn command(&mut self, t_deg: [f64; 2], now_s: f64) -> Result<(Applied, Option<[f64; 2]>), &'static str> {
        if self.mode == Mode::Estop {
            return Err("estopped");
        }
        let goal = self.limits.clamp(t_deg);
        let clamped = goal != t_deg;
        self.mode = Mode::Armed;
        self.goal = goal;
        self.last_command_s = now_s;
        let first = self.written.is_none();
        let mut write = self.advance(now_s);
        if first {
            // The first step starts from the safe pose (the servos' position is unknown).
            write = self.advance(now_s).or(write);
        }
        let now_deg = self.written.expect("written above");
        Ok((Applied { goal_deg: goal, now_deg, clamped, rate_limited: now_deg != goal }, write))
    }

    /// Hold and latch until [`Safety::arm`].
    pub fn estop(&mut self, now_s: f64) {
        self.hold(Mode::Estop, now_s);
    }

    /// Release an e-stop: hold where the servos are until the next command.
    pub fn arm(&mut self, now_s: f64) -> Option<[f64; 2]> {
        if matches!(self.mode, Mode::Estop | Mode::Idle) {
            self.hold(Mode::Armed, now_s);
            self.last_command_s = now_s;
            return if self.written.is_none() { self.advance(now_s) } else { None };
        }
        None
    }

    /// The board is gone: hold (an approach resumed later starts from what the board holds).
    pub fn board_lost(&mut self, now_s: f64) {
        if matches!(self.mode, Mode::Armed | Mode::SafePose) {
            self.hold(Mode::DeadmanHold, now_s);
        }
    }

    /// The board is back, holding `sent` (Servo1, Servo3; `None` if nothing was ever written
    /// to it): start again from there, holding (a command resumes; without one, the deadman
    /// goes on to the safe pose under the rate limit).
    pub fn board_back(&mut self, sent: Option<[f64; 2]>, now_s: f64) {
        self.written = sent;
        for (h, v) in self.history.iter_mut().zip(sent.unwrap_or_default()) {
            h.clear();
            if sent.is_some() {
                h.push_back((now_s, v));
            }
        }
        match sent {
            None => {
                if self.mode != Mode::Estop {
                    self.mode = Mode::Idle;
                }
                self.goal = self.limits.safe_pose_deg;
            }
            Some(_) if self.mode == Mode::Estop => self.hold(Mode::Estop, now_s),
            Some(_) if self.mode == Mode::Idle => self.goal = sent.expect("some"),
            Some(_) => self.hold(Mode::DeadmanHold, now_s),
        }
    }

    /// Run the clock: the deadman, the hold, and the rate-limited approach to the goal. The
    /// new targets if something is to be written.
    pub fn tick(&mut self, now_s: f64) -> Option<[f64; 2]> {
        match self.mode {
            Mode::Idle | Mode::Estop => return None,
            Mode::Armed if now_s - self.last_command_s >= self.limits.deadman_s => self.hold(Mode::DeadmanHold, now_s),
            Mode::DeadmanHold if now_s - self.held_since_s >= self.limits.hold_s => {
                self.mode = Mode::SafePose;
                self.goal = self.limits.clamp(self.limits.safe_pose_deg);
            }
            _ => {}
        }
        self.advance(now_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn armed_at(p: [f64; 2]) -> Safety {
        let mut s = Safety::new(Limits { safe_pose_deg: p, ..Limits::default() });
        s.command(p, 0.0).unwrap();
        s
    }

    #[test]
    fn targets_are_clamped_and_servo2_follows_servo1() {
        let l = Limits::default();
        assert_eq!(l.clamp([-500.0, 100.0]), [-175.0, 88.0]);
        assert_eq!(l.board_targets([-40.0, 10.0]), [-40.0, 140.0, 10.0]);
        let mut s = armed_at([80.0, 85.0]);
        let (a, _) = s.command([90.0, 86.0], 1.0).unwrap();
        assert!(a.clamped);
        assert_eq!(a.now_deg, [85.0, 86.0]);
    }

    #[test]
    fn no_window_sees_more_than_five_degrees() {
        let mut s = armed_at([0.0, 0.0]);
        let (a, w) = s.command([20.0, -0.0], 1.0).unwrap();
        assert!(a.rate_limited);
        assert_eq!(w, Some([5.0, 0.0]));
        // Within the same window nothing more moves.
        assert_eq!(s.tick(1.05), None);
        // Every 100 ms another 5 deg, until the goal.
        let mut t = 1.0;
        let mut last = 5.0;
        while s.written().unwrap()[0] < 20.0 {
            t += 0.01;
            if let Some(w) = s.tick(t) {
                assert!(w[0] - last <= 5.0 + 1e-12);
                last = w[0];
            }
        }
        assert!(t > 1.29 && t < 1.32, "{t}");
        // A command 95 ms after a full step waits for the window.
        let mut s = armed_at([0.0, 0.0]);
        s.command([5.0, 0.0], 1.0).unwrap();
        let (a, _) = s.command([10.0, 0.0], 1.095).unwrap();
        assert_eq!(a.now_deg, [5.0, 0.0]);
        assert_eq!(s.tick(1.1), Some([10.0, 0.0]));
    }

    #[test]
    fn deadman_holds_then_goes_to_the_safe_pose_and_estop_latches() {
        let mut s = armed_at([-45.0, 0.0]);
        s.command([-40.0, 5.0], 0.1).unwrap();
        s.command([-30.0, 10.0], 0.2).unwrap();
        assert_eq!(s.written(), Some([-35.0, 10.0]));
        // Silent: after 0.5 s it holds where it is (the 5 deg still owed are not written).
        assert_eq!(s.tick(0.71), None);
        assert_eq!(s.mode(), Mode::DeadmanHold);
        assert_eq!(s.goal(), [-35.0, 10.0]);
        // 1 s later it heads to the safe pose, 5 deg per 100 ms.
        assert_eq!(s.tick(1.72), Some([-40.0, 5.0]));
        assert_eq!(s.mode(), Mode::SafePose);
        assert_eq!(s.tick(1.83), Some([-45.0, 0.0]));
        // E-stop latches: commands refused until arm.
        s.estop(2.0);
        assert_eq!(s.command([-44.0, 0.0], 2.1), Err("estopped"));
        assert_eq!(s.tick(3.0), None);
        s.arm(3.1);
        assert!(s.command([-44.0, 0.0], 3.2).is_ok());
    }

    #[test]
    fn a_board_that_comes_back_starts_from_what_it_holds() {
        let mut s = armed_at([-45.0, 0.0]);
        s.command([0.0, 0.0], 0.1).unwrap();
        assert_eq!(s.written(), Some([-40.0, 0.0]));
        s.board_lost(0.15);
        assert_eq!(s.mode(), Mode::DeadmanHold);
        // It had received only the first step; what was decided after is forgotten.
        s.board_back(Some([-45.0, 0.0]), 5.0);
        assert_eq!((s.written(), s.goal(), s.mode()), (Some([-45.0, 0.0]), [-45.0, 0.0], Mode::DeadmanHold));
        let (a, w) = s.command([0.0, 0.0], 5.01).unwrap();
        assert_eq!((a.now_deg, w), ([-40.0, 0.0], Some([-40.0, 0.0])), "5 deg from what the board holds");
        // A board that never got a target comes back idle.
        let mut s = Safety::new(Limits::default());
        s.board_back(None, 1.0);
        assert_eq!(s.mode(), Mode::Idle);
    }

    #[test]
    fn an_estop_mid_approach_stops_the_approach() {
        let mut s = armed_at([-45.0, 0.0]);
        s.command([40.0, 80.0], 0.1).unwrap();
        assert_eq!(s.tick(0.21), Some([-35.0, 10.0]));
        s.estop(0.25);
        for k in 0..100 {
            assert_eq!(s.tick(0.3 + 0.01 * k as f64), None, "nothing written in an e-stop");
        }
        assert_eq!(s.written(), Some([-35.0, 10.0]));
        // Arming does not resume the old goal.
        s.arm(2.0);
        assert_eq!(s.tick(2.2), None);
    }
}
