//! The hard set: strong loops, one session without resets, and minor loops the training part
//! never made.

use catheter_twin::protocol::{self, generate, hard, ProtocolSet};
use catheter_twin::rig::{RigParams, Twin, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};

/// The commands where a servo turns back, apart from its range's two ends, as fractions of
/// the range.
fn turns(values: &[f64], (lo, hi): (f64, f64)) -> Vec<f64> {
    let span = hi - lo;
    let mut out = Vec::new();
    let mut dir = 0.0;
    for w in values.windows(2) {
        let d = (w[1] - w[0]).signum();
        if d != 0.0 {
            if dir != 0.0 && d != dir && (w[0] - lo).abs() > 1e-9 && (hi - w[0]).abs() > 1e-9 {
                out.push((w[0] - lo) / span);
            }
            dir = d;
        }
    }
    out
}

#[test]
fn training_loops_lie_in_the_middle_and_test_loops_near_the_ends() {
    for (set, n) in [(ProtocolSet::HardTrain, 10), (ProtocolSet::HardTest, 5)] {
        let specs = generate(set, set.default_trials(), 3);
        assert_eq!(specs.len(), n);
        for s in &specs {
            assert_eq!(s.commands.len(), hard::STEPS, "{}", s.name);
            for (values, range) in [
                (s.commands.iter().map(|c| c.servo1_deg).collect::<Vec<_>>(), SERVO1_RANGE_DEG),
                (s.commands.iter().map(|c| c.servo3_deg).collect(), SERVO3_RANGE_DEG),
            ] {
                let t = turns(&values, range);
                assert!(t.len() >= 3, "{}: {t:?}", s.name);
                for f in t {
                    let middle = (1.0 / 3.0 - 1e-9..=2.0 / 3.0 + 1e-9).contains(&f);
                    let ends = !(0.2 + 1e-9..0.8 - 1e-9).contains(&f);
                    assert!(if set == ProtocolSet::HardTrain { middle } else { ends }, "{}: a turn at {f:.2} of the range", s.name);
                }
            }
        }
    }
    // The nominal sets are as they were: the hard set draws from its own salt.
    assert_ne!(generate(ProtocolSet::HardTrain, 1, 1)[0], generate(ProtocolSet::HardTest, 1, 1)[0]);
}

#[test]
fn a_session_carries_the_catheters_state_from_one_trial_to_the_next() {
    let set = ProtocolSet::HardTrain;
    let specs = generate(set, 2, 1);
    let rig = RigParams::with_effects(&set.default_effects());
    let mut session = Twin::new(rig.clone(), 4);
    let first = protocol::run_in_set(set, &mut session, &specs[0]);
    let second = protocol::run_in_set(set, &mut session, &specs[1]);
    // Its time runs on over the unlogged move to the second trial's start.
    let gap = second.samples[0].t_s - first.samples.last().unwrap().t_s;
    assert!((gap - 0.1 * (hard::TRANSIT_STEPS + 1) as f64).abs() < 1e-9, "{gap}");
    // The same trial from a reset and settled twin starts elsewhere: the friction's state is
    // not the settled one.
    let fresh = Twin::new(rig, 4).run_trial(&specs[1]);
    let (a, b) = (second.samples[0], fresh.samples[0]);
    assert_eq!((a.servo1_deg, a.servo3_deg), (b.servo1_deg, b.servo3_deg));
    assert!((a.x_mm - b.x_mm).hypot(a.y_mm - b.y_mm) > 0.5, "{a:?} against {b:?}");
    assert!(set.in_session() && !ProtocolSet::Train.in_session());
}

#[test]
fn the_hard_sets_loops_are_several_mm_and_the_nominal_labs_mild() {
    let hard = RigParams::with_effects(&ProtocolSet::HardTrain.default_effects());
    let nominal = RigParams::with_effects(&ProtocolSet::Train.default_effects());
    for v in [5.0, 20.0, 60.0] {
        let (h, n) = (hard::loop_width_mm(&hard, v, 1), hard::loop_width_mm(&nominal, v, 1));
        assert!(h > 4.0 && h > 2.5 * n, "at {v} deg/s: hard {h:.2} mm, nominal {n:.2} mm");
    }
}
