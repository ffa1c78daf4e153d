//! The hub on the simulated clock (`bridge::sim`): the phase sweep, random streams of inputs
//! and faults (proptest), and a day of rig time with a fault every few minutes. Each session's
//! invariants are checked at every step (see `bridge::sim`); no test here reads a clock.

use bridge::sim::{run, soak_faults, sweep, Fault, SimConfig};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// A fixed seed: the same cases every run (`PROPTEST_CASES` and `PROPTEST_RNG_SEED` ask for
/// more, or others).
fn cases(n: u32) -> Config {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse().ok()).unwrap_or(n);
    let seed = std::env::var("PROPTEST_RNG_SEED").ok().and_then(|c| c.parse().ok()).unwrap_or(40);
    Config { cases, rng_seed: RngSeed::Fixed(seed), failure_persistence: None, ..Config::default() }
}

/// The sweep the docs quote, over every phase in 1 ms steps: no invariant breaks anywhere, and
/// no timing loses most of the rows (a controller and a tracker at the same rate once locked
/// into a phase that dropped every row).
#[test]
fn every_phase_rate_link_delay_and_jitter_keeps_the_invariants() {
    let base = SimConfig { duration_s: 6.0, tracker_latency_s: 0.03, ..SimConfig::default() };
    let cells = sweep(&base, &[10.0, 15.0, 30.0, 60.0], &[0.0, 0.01, 0.02, 0.03], &[0.0, 0.02]);
    for c in &cells {
        assert_eq!(c.violations, 0, "{} Hz, {} s, jitter {} s: {:?}", c.tracker_hz, c.board_latency_s, c.jitter_s, c.first_violation);
        // The conservative bound on a write's arrival (the longest poll round trip) costs rows
        // at 10 Hz over a slow link; a 30 Hz tracker keeps nearly all of them.
        let floor = if c.tracker_hz >= 30.0 && c.board_latency_s <= 0.02 { 90.0 } else { 15.0 };
        assert!(c.kept_pct() > floor, "{} Hz, {} s, jitter {} s: {:.1} % kept ({:?})", c.tracker_hz, c.board_latency_s, c.jitter_s, c.kept_pct(), c.dropped);
    }
}

/// A day of rig time (8 h), a fault every three minutes (unplugged, reset, a tracker gap, a
/// client that stops reading, a silent board, stale bytes, a silent controller, an e-stop):
/// nothing breaks, every command is answered, every row decided reaches the file, and the stop
/// at the end parks the rig.
#[test]
fn a_day_of_faults_loses_nothing() {
    let r = run(&SimConfig { faults: soak_faults(8.0, 180.0), duration_s: 8.0 * 3600.0, stop_at_end: true, ..SimConfig::default() });
    assert!(r.violations.is_empty(), "{:?}", &r.violations[..r.violations.len().min(5)]);
    assert_eq!(r.commands, r.command_replies);
    let in_files: usize = r.files.iter().map(|f| f.lines().count() - 1).sum();
    assert_eq!(in_files, r.rows.len(), "rows decided and rows in the files");
    assert!(r.rows.len() > 250_000, "{} rows of ~288000 periods ({:?})", r.rows.len(), r.dropped);
    assert!(r.reopened >= 20, "the unplugs and silences reopened the port {} times", r.reopened);
    assert!(r.stopped.as_deref().is_some_and(|s| s.starts_with("parked")), "{:?}", r.stopped);
}

/// A message from the controller, valid or not (e-stops and arms are faults of their own).
fn message() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<bool>().prop_map(|on| format!(r#"{{"op":"record","on":{on}}}"#)),
        any::<bool>().prop_map(|on| format!(r#"{{"op":"collect","on":{on}}}"#)),
        Just(r#"{"op":"first_move"}"#.to_string()),
        Just(r#"{"op":"stats"}"#.to_string()),
        (-1e3f64..1e3).prop_map(|t| format!(r#"{{"op":"ping","t":{t}}}"#)),
        (-400f64..400.0, -200f64..200.0).prop_map(|(a, b)| format!(r#"{{"op":"command","seq":7,"servo1":{a},"servo3":{b}}}"#)),
        "[ -~]{0,60}",
    ]
}

/// A fault, for proptest.
fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        message().prop_map(Fault::Message),
        (0.05f64..3.0).prop_map(Fault::Unplug),
        Just(Fault::Reset),
        (0.05f64..1.0).prop_map(Fault::Silence),
        (1usize..40).prop_map(Fault::StaleBytes),
        (0.05f64..2.0).prop_map(Fault::TrackerGap),
        (0.05f64..2.0).prop_map(Fault::ControllerSilent),
        (0.05f64..5.0).prop_map(Fault::StopsReading),
        (0.05f64..2.0).prop_map(Fault::Estop),
    ]
}

proptest! {
    #![proptest_config(cases(96))]

    /// Random timings (tracker rate, phase, latency, jitter, lost and repeated samples, the
    /// link's delay, the controller's phase and steps), random faults and random messages
    /// from the controller at random times:
    /// every invariant holds at every step, and the recording parses.
    #[test]
    fn random_timings_and_faults_keep_the_invariants(
        seed in 0u64..1000,
        tracker_hz in 5.0f64..90.0,
        tracker_phase_s in 0.0f64..0.2,
        tracker_latency_s in 0.0f64..0.08,
        tracker_jitter_s in 0.0f64..0.05,
        sample_loss in 0.0f64..0.3,
        sample_duplicate in 0.0f64..0.3,
        board_latency_s in 0.0f64..0.03,
        command_phase_s in 0.0f64..0.1,
        walk_deg in 0.0f64..20.0,
        first_move_auto in any::<bool>(),
        faults in proptest::collection::vec((0.5f64..14.0, fault()), 0..12),
    ) {
        let cfg = SimConfig {
            seed, duration_s: 15.0, tracker_hz, tracker_phase_s, tracker_latency_s, tracker_jitter_s, sample_loss, sample_duplicate,
            board_latency_s, command_phase_s, walk_deg, first_move_auto, faults, stop_at_end: true, ..SimConfig::default()
        };
        let r = run(&cfg);
        prop_assert!(r.violations.is_empty(), "{:?}", r.violations);
        prop_assert!(r.stopped.is_some());
    }
}
