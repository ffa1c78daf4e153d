//! How a controller client paces a run on a live rig through the bridge: the page and the
//! command line alike, so that both run a controller on the rig the same way. No I/O: each
//! client feeds in the bridge's 10 Hz `state` messages ([`BridgeState`]) with its own clock,
//! and sends what comes out.
//!
//! 1. **To a start pose** ([`ToStart`]): the start command is sent with every state until the
//!    board holds it, the servos report it within [`AT_START_DEG`] and the tracker has seen the
//!    tip rest there for [`SETTLE_MS`]; the bridge's rate limit paces the move.
//! 2. **One step** ([`StepWait`]): a command goes out; the first state at least [`PERIOD_MS`]
//!    later in which the bridge has applied it (its `last_seq`) and whose tracker sample arrived
//!    after it was sent, and after the board's last write (the state's `written_t_s`: a
//!    rate-limited step goes out a few ms after its command), gives the tip. Until then the same command is sent again with each
//!    state (the rig holds it, the bridge's deadman stays quiet); after [`NO_TIP_MS`] without
//!    such a tip the step fails. A step is one period, as on the paper's rig.
//!
//! A state that says the bridge stopped following (an e-stop, the deadman, a stop, a first
//! move that waits, a board that is gone) ends the run with that reason ([`BridgeState::halt`]).

use crate::rig::ServoCommand;

/// The rig's control period (less a margin for the state clock's jitter), ms.
pub const PERIOD_MS: f64 = 95.0;
/// How long the tip must rest at a start pose before a run begins, ms.
pub const SETTLE_MS: f64 = 1000.0;
/// The servos are at a start pose when they report it within this, deg.
pub const AT_START_DEG: f64 = 1.0;
/// A step without a fresh tip for this long fails, ms.
pub const NO_TIP_MS: f64 = 2000.0;
/// A move to a start pose that has not settled after this long fails, ms (the longest move,
/// 260 deg at 5 deg per 100 ms, takes 5.2 s).
pub const TO_START_MS: f64 = 20_000.0;

/// Why a run on a live rig cannot go on: a step or a move to a start pose that failed, or a
/// state in which the bridge no longer follows the run ([`StateReading::halt`]). Its text is
/// what the page and the command line show.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum RigError {
    /// The bridge is e-stopped.
    #[error("e-stopped")]
    Estopped,
    /// The bridge has had a signal and is stopping.
    #[error("the bridge is stopping")]
    Stopping,
    /// The board has just powered up and waits for its first move, which a person confirms.
    #[error("the board has just powered up and waits for its first move (confirm it in the page, or run with --first-move)")]
    FirstMove,
    /// The bridge has lost the servo board.
    #[error("the servo board is disconnected")]
    BoardDisconnected,
    /// A step failed: the bridge's deadman took over (the client was late), or the bridge holds
    /// the safe pose.
    #[error("the bridge stopped following the run (safety: {})", .safety.as_str())]
    NotFollowing {
        /// The bridge's safety mode then.
        safety: Mode,
    },
    /// A move to a start pose failed: the servos or the tip did not settle there within
    /// [`TO_START_MS`].
    #[error(
        "the rig did not settle at Servo1 {servo1_deg:.1}, Servo3 {servo3_deg:.1} deg within {:.0} s (tracker: {})",
        TO_START_MS / 1000.0,
        .tracker.as_str()
    )]
    NotSettled {
        /// The start pose's Servo1, deg.
        servo1_deg: f64,
        /// The start pose's Servo3, deg.
        servo3_deg: f64,
        /// The tracker's health in the last state.
        tracker: TrackerHealth,
    },
    /// A step failed: the tracker gave no fresh tip in time.
    #[error("no fresh tip for {waited_s:.1} s (tracker: {})", .tracker.as_str())]
    NoTip {
        /// How long the step had waited, s.
        waited_s: f64,
        /// The tracker's health in the last state.
        tracker: TrackerHealth,
    },
}

impl RigError {
    /// Whether a run that failed so may simply be run again: the tracker lost the tip for a
    /// while, the start was not reached in time, or the deadman took over. An e-stop, a stop, a
    /// first move or a lost board are for a person to see to (and so is a bridge gone, which
    /// is not a `RigError`).
    pub fn retryable(&self) -> bool {
        matches!(self, RigError::NoTip { .. } | RigError::NotSettled { .. } | RigError::NotFollowing { .. })
    }
}

/// The bridge's `state` message (`bridge/PROTOCOL.md`), as a controller reads it.
pub use catheter_wire::State as BridgeState;
use catheter_wire::{BoardLink, Mode, TrackerHealth};

/// What a controller reads off a [`BridgeState`].
pub trait StateReading {
    /// The tip if the tracker is fresh and, with `within_ms`, its sample arrived at the bridge
    /// less than that long ago.
    fn fresh_tip(&self, within_ms: Option<f64>) -> Option<[f64; 2]>;
    /// The tip arrived after the board's last write (on the bridge's clock): it shows the
    /// targets the board holds. Always, from a bridge that does not say when it wrote.
    fn tip_after_write(&self) -> bool;
    /// The board holds `c` and the servos report it within [`AT_START_DEG`].
    fn holds(&self, c: ServoCommand) -> bool;
    /// Why a run cannot go on with this state, if it cannot: the bridge e-stopped, is
    /// stopping, waits for a first move, or has lost the board. `following`: the run has sent
    /// commands that the bridge should still be following (then a deadman hold ends it too).
    fn halt(&self, following: bool) -> Option<RigError>;
}

impl StateReading for BridgeState {
    fn fresh_tip(&self, within_ms: Option<f64>) -> Option<[f64; 2]> {
        let age_ms = self.tracker_age_s? * 1000.0;
        if self.tracker != TrackerHealth::Ok || within_ms.is_some_and(|w| age_ms >= w) {
            return None;
        }
        self.tip.map(|t| [t.x_mm, t.y_mm])
    }

    fn tip_after_write(&self) -> bool {
        match (self.written_t_s, self.tracker_age_s) {
            (Some(w), Some(age)) => self.t_s - age > w,
            _ => true,
        }
    }

    fn holds(&self, c: ServoCommand) -> bool {
        let near =
            |v: [Option<f64>; 3], tol: f64| v[0].is_some_and(|a| (a - c.servo1_deg).abs() <= tol) && v[2].is_some_and(|a| (a - c.servo3_deg).abs() <= tol);
        self.targets_deg.is_some_and(|t| near(t.map(Some), 1e-6)) && self.actual_deg.is_some_and(|a| near(a, AT_START_DEG))
    }

    fn halt(&self, following: bool) -> Option<RigError> {
        if self.safety == Mode::Estop {
            Some(RigError::Estopped)
        } else if self.stopping {
            Some(RigError::Stopping)
        } else if self.first_move.is_some() {
            Some(RigError::FirstMove)
        } else if self.board != BoardLink::Ok {
            Some(RigError::BoardDisconnected)
        } else if following && matches!(self.safety, Mode::DeadmanHold | Mode::SafePose) {
            Some(RigError::NotFollowing { safety: self.safety })
        } else {
            None
        }
    }
}

/// What a client does next with a run it paces.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// Send this command (again).
    Send(ServoCommand),
    /// Nothing to send with this state.
    Wait,
    /// Done: the tip, mm.
    Tip([f64; 2]),
    /// The run cannot go on, and why.
    Fail(RigError),
}

/// Bringing the rig to a start pose (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct ToStart {
    start: ServoCommand,
    began_ms: f64,
    resting_since_ms: Option<f64>,
}

impl ToStart {
    /// Head for `start` (clamped to the servo ranges) from `now_ms`.
    pub fn new(start: ServoCommand, now_ms: f64) -> ToStart {
        ToStart { start: start.clamped(), began_ms: now_ms, resting_since_ms: None }
    }

    /// The start pose.
    pub fn start(&self) -> ServoCommand {
        self.start
    }

    /// One state at `now_ms`: the start command again, or the tip once it has rested there.
    pub fn on_state(&mut self, st: &BridgeState, now_ms: f64) -> Next {
        if let Some(why) = st.halt(false) {
            return Next::Fail(why);
        }
        let there = st.holds(self.start);
        match (there, st.fresh_tip(None), self.resting_since_ms) {
            (true, Some(tip), Some(t)) if now_ms - t >= SETTLE_MS => return Next::Tip(tip),
            (true, Some(_), None) => self.resting_since_ms = Some(now_ms),
            (true, Some(_), Some(_)) => {}
            _ => self.resting_since_ms = None,
        }
        if now_ms - self.began_ms > TO_START_MS {
            return Next::Fail(RigError::NotSettled { servo1_deg: self.start.servo1_deg, servo3_deg: self.start.servo3_deg, tracker: st.tracker });
        }
        Next::Send(self.start)
    }
}

/// One step of a run: the command `seq` sent at `sent_ms` (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepWait {
    /// The command.
    pub command: ServoCommand,
    /// Its sequence number.
    pub seq: u64,
    /// When it was sent, ms.
    pub sent_ms: f64,
}

impl StepWait {
    /// One state at `now_ms`: the tip once the rig has held the command for a period, the
    /// command again meanwhile.
    pub fn on_state(&self, st: &BridgeState, now_ms: f64) -> Next {
        if let Some(why) = st.halt(true) {
            return Next::Fail(why);
        }
        let waited = now_ms - self.sent_ms;
        if waited < PERIOD_MS {
            return Next::Wait;
        }
        // The rig holds the command until the bridge has applied it and the tracker has seen
        // the tip since.
        if st.last_seq == Some(self.seq) && st.tip_after_write() {
            if let Some(tip) = st.fresh_tip(Some(waited)) {
                return Next::Tip(tip);
            }
        }
        if waited > NO_TIP_MS {
            return Next::Fail(RigError::NoTip { waited_s: waited / 1000.0, tracker: st.tracker });
        }
        Next::Send(self.command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use catheter_wire::{FirstMove, FirstMoveFrom, ServerMsg, TipSample};

    fn state(seq: u64, age_s: f64, at: [f64; 2]) -> BridgeState {
        BridgeState {
            seq: 1,
            t_s: 0.0,
            safety: Mode::Armed,
            targets_deg: Some([at[0], at[0] + 180.0, at[1]]),
            goal_deg: Some(at),
            actual_deg: Some([Some(at[0]), Some(at[0] + 180.0), Some(at[1])]),
            tip: Some(TipSample { t_s: 0.0, x_mm: 1.0, y_mm: 2.0, confidence: None, latency_s: None }),
            tracker: TrackerHealth::Ok,
            tracker_age_s: Some(age_s),
            tracker_rejected: 0,
            tracker_status: Default::default(),
            board: BoardLink::Ok,
            board_problem: None,
            board_refusal: None,
            board_limit: None,
            first_move: None,
            stopping: false,
            collecting: false,
            step_limit_deg: 5.0,
            controller: true,
            observers: 0,
            last_seq: Some(seq),
            written_t_s: None,
            recording: None,
            record_error: None,
        }
    }

    #[test]
    fn a_step_takes_the_first_tip_seen_after_its_command_was_applied() {
        let w = StepWait { command: ServoCommand::new(-40.0, 5.0), seq: 7, sent_ms: 1000.0 };
        assert_eq!(w.on_state(&state(7, 0.01, [-40.0, 5.0]), 1050.0), Next::Wait, "within the period");
        assert_eq!(w.on_state(&state(6, 0.01, [-40.0, 5.0]), 1100.0), Next::Send(w.command), "not applied yet");
        assert_eq!(w.on_state(&state(7, 0.2, [-40.0, 5.0]), 1100.0), Next::Send(w.command), "the sample is from before the command");
        assert_eq!(w.on_state(&state(7, 0.05, [-40.0, 5.0]), 1100.0), Next::Tip([1.0, 2.0]));
        // A sample that arrived just before the board's write (on the bridge's clock) shows the
        // targets before it: not this step's tip.
        let before = BridgeState { t_s: 10.0, written_t_s: Some(9.96), ..state(7, 0.05, [-40.0, 5.0]) };
        assert_eq!(w.on_state(&before, 1100.0), Next::Send(w.command));
        let after = BridgeState { t_s: 10.0, written_t_s: Some(9.94), ..state(7, 0.05, [-40.0, 5.0]) };
        assert_eq!(w.on_state(&after, 1100.0), Next::Tip([1.0, 2.0]));
        assert!(matches!(w.on_state(&state(6, 0.01, [-40.0, 5.0]), 3100.0), Next::Fail(m @ RigError::NoTip { .. }) if m.retryable()));
        let mut e = state(7, 0.05, [-40.0, 5.0]);
        e.safety = Mode::DeadmanHold;
        assert_eq!(w.on_state(&e, 1100.0), Next::Fail(RigError::NotFollowing { safety: Mode::DeadmanHold }));
        e.safety = Mode::Estop;
        assert_eq!(w.on_state(&e, 1100.0), Next::Fail(RigError::Estopped));
        assert!(!RigError::Estopped.retryable());
    }

    #[test]
    fn the_start_is_reached_when_held_and_settled() {
        let mut t = ToStart::new(ServoCommand::new(-30.0, 10.0), 0.0);
        assert_eq!(t.on_state(&state(1, 0.01, [-35.0, 5.0]), 100.0), Next::Send(t.start()));
        assert_eq!(t.on_state(&state(1, 0.01, [-30.0, 10.0]), 200.0), Next::Send(t.start()), "resting from now");
        assert_eq!(t.on_state(&state(1, 0.01, [-30.0, 10.0]), 1100.0), Next::Send(t.start()));
        assert_eq!(t.on_state(&state(1, 0.01, [-30.0, 10.0]), 1200.0), Next::Tip([1.0, 2.0]));
        let mut idle = state(1, 0.01, [-45.0, 0.0]);
        idle.safety = Mode::Idle;
        idle.first_move = Some(FirstMove { targets_deg: [-45.0, 135.0, 0.0], from: FirstMoveFrom::SafePose });
        assert_eq!(t.on_state(&idle, 1300.0), Next::Fail(RigError::FirstMove));
        let s =
            BridgeState { actual_deg: Some([None, None, None]), tip: None, tracker: TrackerHealth::Missing, tracker_age_s: None, ..state(1, 0.0, [0.0, 0.0]) };
        let ServerMsg::State(s) = ServerMsg::from_json(&ServerMsg::State(s).to_json()).expect("a state") else { panic!("not a state") };
        assert_eq!((s.actual_deg, s.fresh_tip(None)), (Some([None, None, None]), None));
    }

    #[test]
    fn the_reasons_read_as_they_always_have() {
        let read = |e: RigError| (e.to_string(), e.retryable());
        assert_eq!(read(RigError::Estopped), ("e-stopped".into(), false));
        assert_eq!(read(RigError::Stopping), ("the bridge is stopping".into(), false));
        assert_eq!(
            read(RigError::FirstMove),
            ("the board has just powered up and waits for its first move (confirm it in the page, or run with --first-move)".into(), false)
        );
        assert_eq!(read(RigError::BoardDisconnected), ("the servo board is disconnected".into(), false));
        assert_eq!(read(RigError::NotFollowing { safety: Mode::DeadmanHold }), ("the bridge stopped following the run (safety: deadman-hold)".into(), true));
        assert_eq!(
            read(RigError::NotSettled { servo1_deg: -30.04, servo3_deg: 10.06, tracker: TrackerHealth::Stale }),
            ("the rig did not settle at Servo1 -30.0, Servo3 10.1 deg within 20 s (tracker: stale)".into(), true)
        );
        assert_eq!(read(RigError::NoTip { waited_s: 2.05, tracker: TrackerHealth::Missing }), ("no fresh tip for 2.0 s (tracker: missing)".into(), true));
    }
}
