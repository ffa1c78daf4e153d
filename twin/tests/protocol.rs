//! The acquisition protocol has the paper's shape: counts, durations, ranges, both directions.

use catheter_twin::protocol::{generate, hysteresis_test_paths, ProtocolSet};
use catheter_twin::rig::{SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};

#[test]
fn train_set_has_160_trials_of_10_to_30_s_and_about_30000_samples() {
    let t = generate(ProtocolSet::Train, ProtocolSet::Train.default_trials(), 1);
    assert_eq!(t.len(), 160);
    let samples: usize = t.iter().map(|s| s.commands.len()).sum();
    assert!((28_000..=34_000).contains(&samples), "{samples}");
    assert!(t.iter().all(|s| (100..=300).contains(&s.commands.len())));
}

#[test]
fn test_set_has_50_trials_of_at_most_240_steps() {
    let t = generate(ProtocolSet::Test, ProtocolSet::Test.default_trials(), 2);
    assert_eq!(t.len(), 50);
    assert!(t.iter().all(|s| (100..=240).contains(&s.commands.len())));
}

#[test]
fn covers_the_servo_ranges_with_every_profile_in_both_directions() {
    let t = generate(ProtocolSet::Train, 160, 1);
    let all: Vec<_> = t.iter().flat_map(|s| s.commands.iter()).collect();
    let (lo1, hi1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.servo1_deg), b.max(c.servo1_deg)));
    let (lo3, hi3) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.servo3_deg), b.max(c.servo3_deg)));
    assert_eq!((lo1, hi1), SERVO1_RANGE_DEG);
    assert_eq!((lo3, hi3), SERVO3_RANGE_DEG);
    let count = |p: &str| t.iter().filter(|s| s.name.contains(p)).count();
    for kind in ["sweep-", "sine-", "steps-", "-fwd", "-rev", "_s3-cont-"] {
        assert!(count(kind) >= 10, "{kind}: {}", count(kind));
    }
    // Discrete Servo3 levels are multiples of 8 deg, held for the whole trial.
    for s in t.iter().filter(|s| !s.name.contains("s3-cont")) {
        let l = s.commands[0].servo3_deg;
        assert!(l % 8.0 == 0.0 && s.commands.iter().all(|c| c.servo3_deg == l), "{}", s.name);
    }
    // Servo1 moves both ways within the sweeps and sines, and Servo3 within continuous trials.
    let both_ways = |xs: Vec<f64>| {
        let d: Vec<f64> = xs.windows(2).map(|w| w[1] - w[0]).collect();
        d.iter().any(|&x| x > 0.0) && d.iter().any(|&x| x < 0.0)
    };
    let sines: Vec<_> = t.iter().filter(|s| s.name.starts_with("sine")).collect();
    assert!(sines.iter().all(|s| both_ways(s.commands.iter().map(|c| c.servo1_deg).collect())));
    let cont: Vec<_> = t.iter().filter(|s| s.name.contains("s3-cont")).collect();
    let cont_both = cont.iter().filter(|s| both_ways(s.commands.iter().map(|c| c.servo3_deg).collect())).count();
    assert!(cont_both * 2 >= cont.len(), "{cont_both} of {}", cont.len());
    // Continuous Servo3 runs at 10-50 deg/s, i.e. at most 5 deg per step.
    for s in &cont {
        assert!(s.commands.windows(2).all(|w| (w[1].servo3_deg - w[0].servo3_deg).abs() <= 5.0 + 1e-9));
    }
}

#[test]
fn steps_are_10_30_or_60_deg() {
    for s in generate(ProtocolSet::Train, 160, 1).iter().filter(|s| s.name.starts_with("steps")) {
        for w in s.commands.windows(2) {
            let d = (w[1].servo1_deg - w[0].servo1_deg).abs();
            assert!([0.0, 10.0, 30.0, 60.0].iter().any(|x| (d - x).abs() < 1e-9), "{d}");
        }
    }
}

#[test]
fn seeds_and_sets_give_different_trials_and_the_same_seed_the_same() {
    let a = generate(ProtocolSet::Train, 5, 1);
    assert_eq!(a, generate(ProtocolSet::Train, 5, 1));
    assert_ne!(a, generate(ProtocolSet::Train, 5, 2));
    let test = generate(ProtocolSet::Test, 5, 1);
    assert!(a.iter().zip(&test).all(|(x, y)| x.commands != y.commands));
}

#[test]
fn hysteresis_paths_approach_from_three_histories() {
    let [fwd, rev, sine] = hysteresis_test_paths();
    let s1 = |s: &catheter_twin::protocol::TrialSpec| s.commands.iter().map(|c| c.servo1_deg).collect::<Vec<_>>();
    assert_eq!(s1(&fwd)[0], -175.0);
    assert_eq!(s1(&rev)[0], 85.0);
    assert!(s1(&fwd).windows(2).all(|w| w[1] > w[0]));
    assert!(s1(&rev).windows(2).all(|w| w[1] < w[0]));
    let s = s1(&sine);
    assert_eq!(*s.last().unwrap(), -45.0);
    assert!(s[s.len() - 2] > -45.0, "reaches -45 while decreasing");
    assert!(s.iter().cloned().fold(f64::MIN, f64::max) > 55.0, "passes the sine's crest first");
    for p in [&fwd, &rev, &sine] {
        assert!(p.commands.iter().all(|c| c.servo3_deg == 40.0));
    }
}

/// A repeated collection: run 0 is the plain one; the mean keeps run 0's times and commands,
/// and its positions are the runs' means, which differ from any one run by the tracker's noise
/// and the frame's phase only.
#[test]
fn repeated_runs_average_the_same_commands() {
    use catheter_twin::protocol::{collect, generate, mean_of_runs, repeat_twin, ProtocolSet};
    use catheter_twin::rig::effects::Effects;
    let fx = Effects::nominal();
    let specs = generate(ProtocolSet::Test, 2, 5);
    let runs: Vec<Vec<_>> = (0..4)
        .map(|r| {
            let mut t = repeat_twin(ProtocolSet::Test, 5, &catheter_twin::rig::RigParams::with_effects(&fx), r);
            specs.iter().map(|s| t.run_trial(s)).collect()
        })
        .collect();
    assert_eq!(runs[0], collect(ProtocolSet::Test, 2, 5, &fx));
    assert_ne!(runs[1][0], runs[0][0], "another seed, another noise and phase");
    let mean = mean_of_runs(&runs.iter().map(|r| r[1].clone()).collect::<Vec<_>>());
    assert_eq!(mean.samples.len(), runs[0][1].samples.len());
    for (k, s) in mean.samples.iter().enumerate() {
        for r in &runs {
            let one = &r[1].samples[k];
            assert_eq!(
                (s.t_s, s.servo1_deg, s.servo2_deg, s.servo3_deg),
                (one.t_s, one.servo1_deg, one.servo2_deg, one.servo3_deg),
                "every run has the same times and commands"
            );
        }
        let x = runs.iter().map(|r| r[1].samples[k].x_mm).sum::<f64>() / 4.0;
        let y = runs.iter().map(|r| r[1].samples[k].y_mm).sum::<f64>() / 4.0;
        assert!((s.x_mm - x).abs() < 1e-12 && (s.y_mm - y).abs() < 1e-12, "sample {k}");
    }
}
