//! The hub's safety rules as a controller sees them, on the simulated clock (`bridge::sim`):
//! each rule's timing asserted exactly, with no clock read and no sleep. (Every session also
//! checks the invariants at every step: see `bridge::sim`.)

use bridge::safety::Mode;
use bridge::sim::{run, Fault, Report, SimConfig};

fn session(faults: Vec<(f64, Fault)>, walk_deg: f64) -> Report {
    let r = run(&SimConfig { faults, walk_deg, duration_s: 12.0, ..SimConfig::default() });
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    r
}

/// The first state at or after `t` in `mode`, s.
fn first(r: &Report, mode: Mode, t: f64) -> f64 {
    r.modes.iter().find(|(at, m)| *at >= t && *m == mode).map(|(at, _)| *at).unwrap_or_else(|| panic!("no {mode:?} after {t}"))
}

#[test]
fn nothing_reaches_the_board_before_the_first_move_and_that_is_the_safe_pose() {
    let r = session(Vec::new(), 8.0);
    let first_write = r.board_log.first().expect("a write");
    assert_eq!(first_write.1.map(|v| (v * 10.0).round() / 10.0), [-45.0, 135.0, 0.0]);
    assert!(r.commands_at.first().is_some_and(|c| *c > first_write.0), "no command is taken before the first move");
}

#[test]
fn a_silent_controller_holds_for_a_second_then_goes_to_the_safe_pose_under_the_rate_limit() {
    let r = session(vec![(5.02, Fault::ControllerSilent(6.0))], 8.0);
    let last = *r.commands_at.iter().rfind(|t| **t < 5.02).unwrap();
    let held = first(&r, Mode::DeadmanHold, last);
    // The deadman trips 0.5 s after the last command (a tick later at most); the state says so
    // within a state period.
    assert!(held >= last + 0.5 && held <= last + 0.5 + 0.01 + 0.1, "held at {held}, last command {last}");
    let moving = first(&r, Mode::SafePose, held);
    assert!(moving >= last + 1.5 && moving <= last + 1.5 + 0.02 + 0.1, "safe pose at {moving}, last command {last}");
    let during: Vec<_> = r.board_log.iter().filter(|(t, _)| *t > last + 0.52 && *t < last + 1.5).collect();
    assert!(during.is_empty(), "written while holding: {during:?}");
    let back: Vec<_> = r.board_log.iter().filter(|(t, _)| *t >= last + 1.5 && *t < 11.0).collect();
    assert!(back.len() >= 2, "{back:?}");
    for w in back.windows(2) {
        assert!((w[1].1[0] - w[0].1[0]).abs() <= 5.05 && (w[1].1[2] - w[0].1[2]).abs() <= 5.05, "{w:?}");
        assert!(w[1].0 - w[0].0 >= 0.1 - 1e-9, "steps 100 ms apart: {w:?}");
    }
    let end = back.last().unwrap().1;
    assert!((end[0] + 45.0).abs() < 0.05 && end[2].abs() < 0.05, "back at the safe pose: {end:?}");
}

#[test]
fn an_estop_writes_nothing_more_until_the_arm() {
    let r = session(vec![(5.03, Fault::Estop(2.0))], 8.0);
    let after: Vec<_> = r.board_log.iter().filter(|(t, _)| *t > 5.03 + 0.002 && *t < 7.03).collect();
    assert!(after.is_empty(), "written in the e-stop: {after:?}");
    assert_eq!(first(&r, Mode::Estop, 5.03), first(&r, Mode::Estop, 5.0), "the state says so at once");
    assert!(r.board_log.iter().any(|(t, _)| *t > 7.1), "commands move the rig again after the arm");
}

#[test]
fn large_commands_move_the_board_at_most_five_degrees_in_any_100_ms() {
    let r = session(Vec::new(), 60.0);
    for (i, (t, a)) in r.board_log.iter().enumerate() {
        for (u, b) in &r.board_log[i + 1..] {
            if u - t < 0.1 - 1e-9 {
                assert!((b[0] - a[0]).abs() <= 5.05 && (b[2] - a[2]).abs() <= 5.05, "{a:?} at {t}, {b:?} at {u}");
            }
        }
        assert!((a[1] - a[0] - 180.0).abs() < 0.05, "Servo2 follows Servo1: {a:?}");
    }
    let span = r.board_log.iter().map(|(_, v)| v[0]).fold(f64::INFINITY, f64::min);
    assert!(span < -60.0 || r.board_log.iter().any(|(_, v)| v[0] > -30.0), "the walk went somewhere");
}

#[test]
fn a_board_unplugged_and_back_is_taken_from_what_it_reports_and_one_reset_asks_for_a_first_move() {
    let r = session(vec![(4.0, Fault::Unplug(1.0)), (8.0, Fault::Reset)], 8.0);
    assert!(r.reopened >= 1);
    // Unplugged: no command is taken; back (its channels on): commands again, no first move.
    assert!(!r.commands_at.iter().any(|t| *t > 4.0 && *t < 5.0), "{:?}", r.commands_at);
    assert!(r.commands_at.iter().any(|t| *t > 5.2 && *t < 8.0));
    // Reset: the controller confirms a first move before its commands are taken again.
    let back = r.commands_at.iter().find(|t| **t > 8.0).expect("commands after the reset");
    let writes_between: Vec<_> = r.board_log.iter().filter(|(t, _)| *t > 8.0 && t < back).collect();
    assert!(!writes_between.is_empty() && writes_between.len() <= 3, "{writes_between:?}");
}

#[test]
fn a_state_every_tenth_of_a_second() {
    let r = session(Vec::new(), 8.0);
    assert!(r.modes.len() > 100);
    for w in r.modes.windows(2) {
        assert!((w[1].0 - w[0].0 - 0.1).abs() < 0.011, "{w:?}");
    }
}

#[test]
fn the_controller_hears_every_row_as_the_file_holds_it_while_it_is_connected() {
    let r = session(Vec::new(), 8.0);
    // The session's invariants compare the lines heard with those written; here, that there
    // are some: all but the rows decided after the controller left at the end.
    assert!(r.rows.len() > 50 && r.heard_rows + 10 >= r.rows.len() && r.heard_rows <= r.rows.len(), "{} heard of {}", r.heard_rows, r.rows.len());
}
