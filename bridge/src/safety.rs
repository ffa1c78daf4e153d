//! What the servos may do, decided in one place from plain numbers and a clock, so every rule
//! is tested without hardware:
//!
//! - a target is clamped to the servo ranges (`catheter_twin::rig`), and Servo2 is always
//!   written as Servo1 + 180 deg;
//! - the written targets move at most [`Limits::max_step_deg`] within any
//!   [`Limits::window_s`] (5 deg per 100 ms, the paper's largest action): a farther target is
//!   reached over the next periods, never at once;
//! - deadman: a controller silent for [`Limits::deadman_s`], or gone, makes the bridge hold
//!   where the servos are, then after [`Limits::hold_s`] move to the safe pose under the same
//!   rate limit;
//! - e-stop holds and latches until an explicit arm.
//!
//! - the first move: a board cannot limit the speed of the first target a channel gets after
//!   power-up (it does not know where the servo is), so while a channel is off nothing is
//!   written until a first move, to where the servo most likely rests (the last targets
//!   written, kept across runs in a state file, or the safe pose), is confirmed; a board whose
//!   channels are on is taken from the positions it reports, and its speed limit holds;
//! - stopping (a signal to the bridge): the safe pose under the rate limit, commands refused.

use catheter_twin::rig::{MAX_STEP_DEG, PERIOD_S, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use serde::Serialize;
use std::collections::VecDeque;

pub use catheter_wire::{Limits, Mode};

/// The paper's rig's limits: the servo ranges and the largest action of `catheter_twin::rig`,
/// a 0.5 s deadman, a 1 s hold, the safe pose at Servo1 -45 deg, Servo3 0 deg.
pub fn default_limits() -> Limits {
    Limits {
        servo1_deg: SERVO1_RANGE_DEG,
        servo3_deg: SERVO3_RANGE_DEG,
        servo2_offset_deg: 180.0,
        max_step_deg: MAX_STEP_DEG,
        window_s: PERIOD_S,
        collect_step_deg: MAX_STEP_DEG,
        deadman_s: 0.5,
        hold_s: 1.0,
        safe_pose_deg: [-45.0, 0.0],
    }
}

/// What a command did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Applied {
    /// The goal after clamping (Servo1, Servo3), deg.
    pub goal_deg: [f64; 2],
    /// What the board holds after this command (Servo1, Servo3), deg: the goal, or as far
    /// towards it as the rate allows now.
    pub now_deg: [f64; 2],
    /// This command wrote to the board at once (otherwise the rate limit writes the next step
    /// when its window opens, within [`Applied::next_step_in_s`] and one 10 ms tick).
    pub written: bool,
    /// The command was outside the ranges.
    pub clamped: bool,
    /// The rate limit holds part of the move for later periods.
    pub rate_limited: bool,
    /// When rate limited: how long until the rate limit lets the next step out, s.
    pub next_step_in_s: Option<f64>,
}

/// Why the safety logic refused a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Refusal {
    /// E-stopped: commands wait for `arm`.
    Estopped,
    /// The board has not yet reported what it holds since it (re)connected.
    NotReady,
    /// The board cannot limit its first move (a channel is off): the first move, to these
    /// targets (Servo1, Servo3, deg), must be confirmed first.
    FirstMove([f64; 2]),
    /// The bridge is stopping: it takes the rig to the safe pose and exits.
    Stopping,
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
    /// The board has reported what it holds since it (re)connected.
    ready: bool,
    /// The first move, waiting for its confirmation (Servo1, Servo3), deg.
    first_move: Option<[f64; 2]>,
    /// Stopping: heading for the safe pose, commands refused.
    parking: bool,
    /// Collecting data: the collection's rate limit applies while armed.
    collecting: bool,
    /// The last first move offered (Servo1, Servo3), deg, kept once made.
    offered: Option<[f64; 2]>,
}

impl Safety {
    /// Nothing written yet; the board has not reported.
    pub fn new(limits: Limits) -> Self {
        let goal = limits.safe_pose_deg;
        Safety {
            limits,
            mode: Mode::Idle,
            goal,
            written: None,
            history: Default::default(),
            last_command_s: 0.0,
            held_since_s: 0.0,
            controller: false,
            ready: false,
            first_move: None,
            parking: false,
            collecting: false,
            offered: None,
        }
    }

    /// The last first move offered (Servo1, Servo3), deg, even once made.
    pub fn offered_first_move(&self) -> Option<[f64; 2]> {
        self.offered
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The targets written last (Servo1, Servo3), deg: what the board holds.
    pub fn written(&self) -> Option<[f64; 2]> {
        self.written
    }

    /// Where the servos are headed (Servo1, Servo3), deg.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }

    /// The first move waiting for its confirmation (Servo1, Servo3), deg.
    pub fn first_move(&self) -> Option<[f64; 2]> {
        self.first_move
    }

    /// Stopping ([`Safety::park`]).
    pub fn parking(&self) -> bool {
        self.parking
    }

    /// Parked: stopping, and the safe pose written.
    pub fn parked(&self) -> bool {
        self.parking && self.written == Some(self.limits.clamp(self.limits.safe_pose_deg))
    }

    /// Collecting data ([`Safety::set_collecting`]).
    pub fn collecting(&self) -> bool {
        self.collecting
    }

    /// The rate limit in force, deg per window: the collection's while collecting and armed,
    /// the controllers' otherwise.
    pub fn step_deg(&self) -> f64 {
        if self.collecting && self.mode == Mode::Armed {
            self.limits.collect_step_deg
        } else {
            self.limits.max_step_deg
        }
    }

    /// The rate limit in force as a speed, deg/s (a Maestro's own speed limit follows it).
    pub fn deg_per_s(&self) -> f64 {
        self.step_deg() / self.limits.window_s
    }

    /// Data collection on or off (the controller's `collect`): its rate limit then applies to
    /// the controller's commands until a hold or a stop ends it. The collection's step limit
    /// comes back.
    pub fn set_collecting(&mut self, on: bool) -> Result<f64, Refusal> {
        if on {
            if let Some(r) = self.refusal() {
                return Err(r);
            }
        }
        self.collecting = on;
        Ok(self.limits.collect_step_deg)
    }

    /// The range servo `i` may be written within at `now_s` under the rate limit.
    fn allowed(&mut self, i: usize, now_s: f64) -> (f64, f64) {
        let step = self.step_deg();
        let h = &mut self.history[i];
        let from = now_s - self.limits.window_s;
        // Keep the latest entry at or before the window's start (the value in force then).
        while h.len() >= 2 && h[1].0 <= from {
            h.pop_front();
        }
        let (lo, hi) = h.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, v)| (lo.min(v), hi.max(v)));
        (hi - step, lo + step)
    }

    /// How long until the rate limit lets a servo short of its goal move again, s (`None` at
    /// the goal): the moment the value before its last step leaves the window.
    fn next_step_in_s(&self, now_s: f64) -> Option<f64> {
        let w = self.written?;
        (0..2)
            .filter(|&i| w[i] != self.goal[i])
            .map(|i| self.history[i].get(1).map_or(0.0, |&(t, _)| (t + self.limits.window_s - now_s).max(0.0)))
            .reduce(f64::min)
    }

    /// Write as far towards the goal as the rate allows; the new targets if they changed.
    /// Nothing is written before the board holds something ([`Safety::board_ready`],
    /// [`Safety::confirm_first_move`]).
    fn advance(&mut self, now_s: f64) -> Option<[f64; 2]> {
        let w = self.written?;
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

    /// Start the rate limit's history afresh from what the board holds.
    fn restart_history(&mut self, now_s: f64) {
        for (i, h) in self.history.iter_mut().enumerate() {
            h.clear();
            if let Some(w) = self.written {
                h.push_back((now_s, w[i]));
            }
        }
    }

    /// A controller took control (or left, `false`: the deadman holds).
    pub fn set_controller(&mut self, present: bool, now_s: f64) {
        self.controller = present;
        self.collecting = false;
        if !present && self.mode == Mode::Armed {
            self.hold(Mode::DeadmanHold, now_s);
        }
        self.last_command_s = now_s;
    }

    fn hold(&mut self, mode: Mode, now_s: f64) {
        self.mode = mode;
        self.collecting = false;
        self.held_since_s = now_s;
        if let Some(w) = self.written {
            self.goal = w;
        }
    }

    /// Why a command (or a first move) cannot be taken now, if it cannot.
    fn refusal(&self) -> Option<Refusal> {
        if self.parking {
            Some(Refusal::Stopping)
        } else if self.mode == Mode::Estop {
            Some(Refusal::Estopped)
        } else if !self.ready {
            Some(Refusal::NotReady)
        } else {
            None
        }
    }

    /// The controller's targets `[t1, t3]`: the goal becomes them, clamped, and as much of
    /// the move as the rate allows is written now. The new board targets come back with the
    /// result when something is to be written.
    pub fn command(&mut self, t_deg: [f64; 2], now_s: f64) -> Result<(Applied, Option<[f64; 2]>), Refusal> {
        if let Some(r) = self.refusal() {
            return Err(r);
        }
        if let Some(f) = self.first_move {
            return Err(Refusal::FirstMove(f));
        }
        if self.written.is_none() {
            return Err(Refusal::NotReady);
        }
        let goal = self.limits.clamp(t_deg);
        let clamped = goal != t_deg;
        self.mode = Mode::Armed;
        self.goal = goal;
        self.last_command_s = now_s;
        let write = self.advance(now_s);
        let now_deg = self.written.expect("checked above");
        let rate_limited = now_deg != goal;
        let applied = Applied {
            goal_deg: goal,
            now_deg,
            written: write.is_some(),
            clamped,
            rate_limited,
            next_step_in_s: if rate_limited { self.next_step_in_s(now_s) } else { None },
        };
        Ok((applied, write))
    }

    /// Make the first move that [`Safety::board_ready`] left waiting: its targets, written at
    /// once (the board cannot limit this move), then held there, idle (nothing more moves until
    /// a command). `Ok(None)` when no first move is waiting.
    pub fn confirm_first_move(&mut self, now_s: f64) -> Result<Option<[f64; 2]>, Refusal> {
        if let Some(r) = self.refusal() {
            return Err(r);
        }
        let Some(t) = self.first_move.take() else { return Ok(None) };
        self.written = Some(t);
        self.restart_history(now_s);
        self.goal = t;
        self.mode = Mode::Idle;
        Ok(Some(t))
    }

    /// Hold and latch until [`Safety::arm`].
    pub fn estop(&mut self, now_s: f64) {
        self.hold(Mode::Estop, now_s);
    }

    /// Release an e-stop (or arm an idle rig): hold where the servos are until the next
    /// command. Writes nothing; refused while a first move waits for its confirmation.
    pub fn arm(&mut self, now_s: f64) -> Result<(), Refusal> {
        if self.parking {
            return Err(Refusal::Stopping);
        }
        match (self.mode, self.written, self.first_move) {
            // Released; the first move still waits (the state says so).
            (Mode::Estop, None, _) => self.mode = Mode::Idle,
            (Mode::Idle, None, Some(f)) => return Err(Refusal::FirstMove(f)),
            (Mode::Estop | Mode::Idle, Some(_), _) => {
                self.hold(Mode::Armed, now_s);
                self.last_command_s = now_s;
            }
            _ => {}
        }
        Ok(())
    }

    /// The board is gone: hold (an approach resumed later starts from what the board holds).
    pub fn board_lost(&mut self, now_s: f64) {
        self.ready = false;
        if matches!(self.mode, Mode::Armed | Mode::SafePose) {
            self.hold(Mode::DeadmanHold, now_s);
        }
    }

    /// The board (re)connected, or was found reset, and reported `pos`: the position each
    /// servo's channel is driving (Servo1, Servo2, Servo3), `None` for a channel that is off
    /// (after power-up, or a reset). `last` is where the servos were last sent (Servo1,
    /// Servo3), if known (this run, or an earlier one's state file).
    ///
    /// With every channel on, the board applies its speed limit from where it is: start from
    /// there, holding (as after the board was lost); the targets to write at once come back
    /// (the positions, so that the board stops a move it may still be making). With a channel
    /// off, the board would move that servo at full speed to whatever it is sent first: nothing
    /// is written until the first move, to where the servos most likely rest, is confirmed
    /// ([`Safety::confirm_first_move`]): a channel that is on stays where it is (Servo1 where
    /// its partner Servo2 is, if only that one is on), the others go to `last`, or to the safe
    /// pose.
    pub fn board_ready(&mut self, pos: [Option<f64>; 3], last: Option<[f64; 2]>, now_s: f64) -> Option<[f64; 2]> {
        self.ready = true;
        if let [Some(a), Some(_), Some(b)] = pos {
            // A reported pulse a quarter microsecond past a range's end is its end.
            let [a, b] = self.limits.clamp([a, b]);
            self.written = Some([a, b]);
            self.first_move = None;
            self.restart_history(now_s);
            match self.mode {
                Mode::Estop => self.hold(Mode::Estop, now_s),
                Mode::Idle => self.goal = [a, b],
                _ if self.parking => self.goal = self.limits.clamp(self.limits.safe_pose_deg),
                _ => self.hold(Mode::DeadmanHold, now_s),
            }
            return Some([a, b]);
        }
        let from = self.limits.clamp(last.unwrap_or(self.limits.safe_pose_deg));
        let servo1 = pos[0].or(pos[1].map(|s2| s2 - self.limits.servo2_offset_deg));
        let first = self.limits.clamp([servo1.unwrap_or(from[0]), pos[2].unwrap_or(from[1])]);
        self.written = None;
        self.restart_history(now_s);
        self.first_move = Some(first);
        self.offered = Some(first);
        self.goal = first;
        if self.mode != Mode::Estop {
            self.mode = Mode::Idle;
        }
        None
    }

    /// Stop: head for the safe pose under the rate limit and refuse commands from now on.
    /// `false` (nothing will move) in an e-stop, or when the board holds nothing.
    pub fn park(&mut self, now_s: f64) -> bool {
        self.parking = true;
        self.collecting = false;
        self.first_move = None;
        if self.mode == Mode::Estop || self.written.is_none() {
            return false;
        }
        self.mode = Mode::SafePose;
        self.held_since_s = now_s;
        self.goal = self.limits.clamp(self.limits.safe_pose_deg);
        true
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

    /// A board that reports its channels on at `p`, then a command to stay there.
    fn armed_at(p: [f64; 2]) -> Safety {
        let mut s = Safety::new(Limits { safe_pose_deg: p, ..default_limits() });
        s.board_ready([Some(p[0]), Some(p[0] + 180.0), Some(p[1])], None, 0.0);
        s.command(p, 0.0).unwrap();
        s
    }

    #[test]
    fn data_collection_raises_the_rate_limit_until_a_hold() {
        let mut s = armed_at([-45.0, 0.0]);
        s.limits.collect_step_deg = 60.0;
        // Off: the controllers' 5 deg.
        assert_eq!(s.command([5.0, 0.0], 1.0).unwrap().0.now_deg, [-40.0, 0.0]);
        s.set_collecting(true).unwrap();
        assert_eq!(s.deg_per_s(), 600.0);
        // On: a 60 deg step in one period.
        assert_eq!(s.command([20.0, 60.0], 2.0).unwrap().0.now_deg, [20.0, 60.0]);
        // The deadman's hold ends it: the way to the safe pose, and any command after, at 5 deg.
        s.tick(2.6);
        assert_eq!((s.mode(), s.collecting(), s.step_deg()), (Mode::DeadmanHold, false, 5.0));
        assert_eq!(s.command([80.0, 60.0], 3.0).unwrap().0.now_deg, [25.0, 60.0]);
        // An e-stop ends it too; so does a controller leaving.
        s.set_collecting(true).unwrap();
        s.estop(3.1);
        assert!(!s.collecting());
        assert_eq!(s.set_collecting(true), Err(Refusal::Estopped));
        s.arm(3.2).unwrap();
        s.set_collecting(true).unwrap();
        s.set_controller(false, 3.3);
        assert!(!s.collecting());
    }

    #[test]
    fn targets_are_clamped_and_servo2_follows_servo1() {
        let l = default_limits();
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
        assert_eq!(s.command([-44.0, 0.0], 2.1), Err(Refusal::Estopped));
        assert_eq!(s.tick(3.0), None);
        s.arm(3.1).unwrap();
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
        assert_eq!(s.command([0.0, 0.0], 0.2), Err(Refusal::NotReady));
        assert_eq!(s.board_ready([Some(-45.0), Some(135.0), Some(0.0)], Some([-40.0, 0.0]), 5.0), Some([-45.0, 0.0]), "the positions written back");
        assert_eq!((s.written(), s.goal(), s.mode()), (Some([-45.0, 0.0]), [-45.0, 0.0], Mode::DeadmanHold));
        let (a, w) = s.command([0.0, 0.0], 5.01).unwrap();
        assert_eq!((a.now_deg, w), ([-40.0, 0.0], Some([-40.0, 0.0])), "5 deg from what the board reports");
        // A board that comes back with its channels off (it was reset) waits for a first move.
        s.board_lost(5.05);
        assert_eq!(s.board_ready([None, None, None], Some([-40.0, 0.0]), 6.0), None);
        assert_eq!((s.written(), s.first_move(), s.mode()), (None, Some([-40.0, 0.0]), Mode::Idle));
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
        s.arm(2.0).unwrap();
        assert_eq!(s.tick(2.2), None);
    }

    #[test]
    fn nothing_moves_at_full_speed_until_the_first_move_is_confirmed() {
        // A board just powered up: every channel off. The last run left the servos at (-20, 30).
        let mut s = Safety::new(default_limits());
        assert_eq!(s.command([-44.0, 0.0], 0.0), Err(Refusal::NotReady), "before the board reports");
        s.board_ready([None, None, None], Some([-20.0, 30.0]), 0.1);
        assert_eq!(s.command([-44.0, 0.0], 0.2), Err(Refusal::FirstMove([-20.0, 30.0])));
        assert_eq!(s.arm(0.2), Err(Refusal::FirstMove([-20.0, 30.0])));
        for k in 0..50 {
            assert_eq!(s.tick(0.2 + 0.01 * k as f64), None, "nothing written before the first move");
        }
        // Confirmed: one write, to where the servos rest, then idle there; then the rate
        // limit from there.
        assert_eq!(s.confirm_first_move(1.0), Ok(Some([-20.0, 30.0])));
        assert_eq!(s.confirm_first_move(1.0), Ok(None), "only once");
        assert_eq!((s.mode(), s.tick(1.005)), (Mode::Idle, None));
        let (a, w) = s.command([-44.0, 0.0], 1.01).unwrap();
        assert_eq!((w, a.written, a.rate_limited), (Some([-25.0, 25.0]), true, true));
        assert!((a.next_step_in_s.unwrap() - 0.1).abs() < 1e-9, "{a:?}");
        assert_eq!(s.tick(1.05), None);
        assert_eq!(s.tick(1.11), Some([-30.0, 20.0]));
        // Without a state file the first move is the safe pose; a channel that is on keeps its
        // position.
        let mut s = Safety::new(default_limits());
        s.board_ready([Some(-30.0), Some(150.0), None], None, 0.0);
        assert_eq!(s.first_move(), Some([-30.0, 0.0]));
        // Servo2 on alone: Servo1 goes where its partner is.
        s.board_ready([None, Some(150.0), None], Some([-20.0, 30.0]), 0.0);
        assert_eq!(s.first_move(), Some([-30.0, 30.0]));
        // A last position outside the ranges is clamped.
        s.board_ready([None, None, None], Some([-500.0, 99.0]), 0.0);
        assert_eq!(s.first_move(), Some([-175.0, 88.0]));
        // An e-stop holds through it all: no first move until armed; arming releases it, and
        // the first move still waits.
        s.estop(0.1);
        assert_eq!(s.confirm_first_move(0.2), Err(Refusal::Estopped));
        assert_eq!(s.arm(0.3), Ok(()));
        assert_eq!((s.mode(), s.first_move()), (Mode::Idle, Some([-175.0, 88.0])));
    }

    #[test]
    fn stopping_goes_to_the_safe_pose_under_the_rate_limit_and_refuses_commands() {
        let mut s = armed_at([-45.0, 0.0]);
        for k in 1..=4 {
            s.command([-45.0 + 5.0 * k as f64, 5.0 * k as f64], 0.1 * k as f64 + 0.001).unwrap();
        }
        assert_eq!(s.written(), Some([-25.0, 20.0]));
        assert!(s.park(0.5));
        assert_eq!(s.command([0.0, 0.0], 0.51), Err(Refusal::Stopping));
        let mut t = 0.5;
        let mut last = s.written().unwrap();
        while !s.parked() {
            t += 0.01;
            if let Some(w) = s.tick(t) {
                assert!((w[0] - last[0]).abs() <= 5.0 && (w[1] - last[1]).abs() <= 5.0, "{last:?} -> {w:?}");
                last = w;
            }
            assert!(t < 2.0, "not parked by {t} s");
        }
        assert_eq!(s.written(), Some([-45.0, 0.0]));
        // In an e-stop, stopping moves nothing.
        let mut s = armed_at([-40.0, 0.0]);
        s.estop(0.1);
        assert!(!s.park(0.2));
        assert_eq!(s.tick(1.0), None);
    }
}
