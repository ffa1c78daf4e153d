//! The paper's data-acquisition protocol (section II-B) as servo command sequences.
//!
//! Servo1 (Servo2 = Servo1 + 180 deg follows it) runs one of three profiles:
//! - linear sweeps over its full range [-175, 85] deg at 10-30 deg/s, bouncing at the ends,
//!   starting forward or reverse;
//! - sinusoids `theta1(t) = c + A sin(2 pi f t + phi)`, A 30-90 deg, f 0.1-1 Hz, phi random;
//!   the paper's form has `c = 0`; here `c` is drawn so that the whole sine stays inside the
//!   range, which covers the range's lower half too;
//! - steps of 10, 30 or 60 deg held for 1-3 s, in a random direction (reflected at the limits).
//!
//! Servo3 is discrete (held at one of 0, 8, ..., 88 deg) or continuous (10-50 deg/s, both
//! ways, bouncing at 0 and 88). Trials last 10-30 s (train) or 10-24 s (test), at 10 Hz.
//!
//! The profiles are the paper's, so they are faster than the 5 deg per step that bounds a
//! controller's actions (a 90 deg, 1 Hz sine turns 57 deg in one step, a step is a step): the
//! servos (400 deg/s) follow them, and the data excite the dynamics the surrogate must learn.

use crate::rig::{ServoCommand, PERIOD_S, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Which protocol set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ProtocolSet {
    /// The training set: 160 trials of 10-30 s (about 32,000 samples).
    Train,
    /// The test set: 50 trials of at most 240 steps (10-24 s).
    Test,
    /// The hard set's training part ([`hard`]): 10 trials of 20 s, full sweeps and minor loops
    /// in the middle of each servo's range, one session without resets, on [`hard::EFFECTS`].
    HardTrain,
    /// The hard set's test part: 5 trials of 20 s whose minor loops lie in the outer fifths of
    /// the ranges, where the training part made none.
    HardTest,
}

impl ProtocolSet {
    /// Default number of trials.
    pub fn default_trials(self) -> usize {
        match self {
            ProtocolSet::Train => 160,
            ProtocolSet::Test => 50,
            ProtocolSet::HardTrain => 10,
            ProtocolSet::HardTest => 5,
        }
    }
    /// Range of trial durations in steps.
    pub fn steps_range(self) -> (usize, usize) {
        match self {
            ProtocolSet::Train => (100, 300),
            ProtocolSet::Test => (100, 240),
            ProtocolSet::HardTrain | ProtocolSet::HardTest => (hard::STEPS, hard::STEPS),
        }
    }
    /// Mixed into seeds so that a train and a test set of the same seed share no trial.
    pub fn salt(self) -> u64 {
        match self {
            ProtocolSet::Train => 0x7472_6169_6e00_0000,
            ProtocolSet::Test => 0x7465_7374_0000_0000,
            ProtocolSet::HardTrain => 0x6861_7264_7472_0000,
            ProtocolSet::HardTest => 0x6861_7264_7465_0000,
        }
    }
    /// `train`, `test`, `hard-train` or `hard-test`.
    pub fn name(self) -> &'static str {
        match self {
            ProtocolSet::Train => "train",
            ProtocolSet::Test => "test",
            ProtocolSet::HardTrain => "hard-train",
            ProtocolSet::HardTest => "hard-test",
        }
    }
    /// Parse `train`, `test`, `hard-train` or `hard-test`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "train" => Ok(ProtocolSet::Train),
            "test" => Ok(ProtocolSet::Test),
            "hard-train" => Ok(ProtocolSet::HardTrain),
            "hard-test" => Ok(ProtocolSet::HardTest),
            _ => Err(format!("protocol must be 'train', 'test', 'hard-train' or 'hard-test', got '{s}'")),
        }
    }
    /// Whether the set is logged as one session without resets: each trial starts wherever
    /// the last one left the catheter, after an unlogged move to its first command
    /// ([`crate::rig::Twin::run_trial_in_session`]).
    pub fn in_session(self) -> bool {
        matches!(self, ProtocolSet::HardTrain | ProtocolSet::HardTest)
    }
    /// The effects the set is collected with unless others are given: the nominal lab, or
    /// [`hard::EFFECTS`] for the hard set.
    pub fn default_effects(self) -> crate::rig::effects::Effects {
        match self {
            ProtocolSet::Train | ProtocolSet::Test => crate::rig::effects::Effects::nominal(),
            ProtocolSet::HardTrain | ProtocolSet::HardTest => crate::rig::effects::Effects::parse(hard::EFFECTS).expect("the hard set's effects parse"),
        }
    }
}

/// One trial to run: a name saying what it excites, and its commands at 10 Hz.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSpec {
    /// E.g. `sweep-18dps-rev_s3-cont-32dps`.
    pub name: String,
    /// One command per 100 ms step; the twin settles at the first before recording.
    pub commands: Vec<ServoCommand>,
}

/// A triangle wave between `lo` and `hi` stepping `step` per sample from `start`.
fn bounce(n: usize, lo: f64, hi: f64, start: f64, step: f64) -> Vec<f64> {
    let (mut x, mut d) = (start, step);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push(x);
        let next = x + d;
        if next > hi || next < lo {
            d = -d;
        }
        x = (x + d).clamp(lo, hi);
    }
    out
}

/// Generate `trials` trials of `set` from `seed` on the paper's rig's servo ranges. Trial `i`
/// depends only on `(seed, i)`.
pub fn generate(set: ProtocolSet, trials: usize, seed: u64) -> Vec<TrialSpec> {
    generate_within(set, trials, seed, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG)
}

/// [`generate`] on another rig's ranges of Servo1 and Servo3, deg (a rig behind the bridge
/// says its own in `hello`): the same profiles scaled to them; Servo3's discrete levels are
/// twelve evenly spaced over its range (0, 8, ..., 88 on the paper's rig).
pub fn generate_within(set: ProtocolSet, trials: usize, seed: u64, servo1_deg: (f64, f64), servo3_deg: (f64, f64)) -> Vec<TrialSpec> {
    (0..trials)
        .map(|i| match set {
            ProtocolSet::Train | ProtocolSet::Test => trial(set, seed, i, servo1_deg, servo3_deg),
            ProtocolSet::HardTrain | ProtocolSet::HardTest => hard::trial(set, seed, i, servo1_deg, servo3_deg),
        })
        .collect()
}

/// The largest move of either servo from one command of `spec` to the next, deg per period.
pub fn max_step_deg(spec: &TrialSpec) -> f64 {
    spec.commands.windows(2).map(|w| (w[1].servo1_deg - w[0].servo1_deg).abs().max((w[1].servo3_deg - w[0].servo3_deg).abs())).fold(0.0, f64::max)
}

/// `spec` with each command at most `step_deg` from the one before, per servo (the rate limit
/// applied in advance, for a rig that will not move faster): the same length and times, the
/// fast parts of its profiles rounded off (a step becomes a ramp, a fast sine a smaller one).
pub fn slowed(spec: &TrialSpec, step_deg: f64) -> TrialSpec {
    let mut out: Vec<ServoCommand> = Vec::with_capacity(spec.commands.len());
    for c in &spec.commands {
        let next = match out.last() {
            Some(p) => ServoCommand {
                servo1_deg: c.servo1_deg.clamp(p.servo1_deg - step_deg, p.servo1_deg + step_deg),
                servo3_deg: c.servo3_deg.clamp(p.servo3_deg - step_deg, p.servo3_deg + step_deg),
            },
            None => *c,
        };
        out.push(next);
    }
    TrialSpec { name: spec.name.clone(), commands: out }
}

/// The twin a data set is collected on: one session for the whole set, seeded from the set's
/// seed, so `catheter collect` and the tests produce the same logs.
pub fn collection_twin(set: ProtocolSet, seed: u64, effects: &crate::rig::effects::Effects) -> crate::rig::Twin {
    repeat_twin(set, seed, &crate::rig::RigParams::with_effects(effects), 0)
}

/// Collect a whole set in memory: the same logs `catheter collect` writes.
pub fn collect(set: ProtocolSet, trials: usize, seed: u64, effects: &crate::rig::effects::Effects) -> Vec<crate::log::TrialLog> {
    let mut twin = collection_twin(set, seed, effects);
    generate(set, trials, seed).iter().map(|s| run_in_set(set, &mut twin, s)).collect()
}

/// One trial of `set` on `twin`: reset and settled at its first command, or, for a set logged
/// in one session, continued from where the last trial left it.
pub fn run_in_set(set: ProtocolSet, twin: &mut crate::rig::Twin, spec: &TrialSpec) -> crate::log::TrialLog {
    if set.in_session() {
        twin.run_trial_in_session(spec, hard::TRANSIT_STEPS)
    } else {
        twin.run_trial(spec)
    }
}

/// The twin of run `r` of a repeated collection ([`mean_of_runs`]): run 0 is
/// [`collection_twin`] (on the rig `rig`, its effects in place), run `r` the same rig seeded
/// `r` further on.
pub fn repeat_twin(set: ProtocolSet, seed: u64, rig: &crate::rig::RigParams, r: u64) -> crate::rig::Twin {
    crate::rig::Twin::new(rig.clone(), (seed ^ set.salt()).wrapping_add(r))
}

/// Each sample the mean of the same trial's sample over `runs` (same commands and times; the
/// tracker's noise and frame phase differ from run to run): what a lab measures by repeating a
/// trial, and the part of the tip's position that the commands determine.
///
/// # Panics
/// If the runs differ in length or in a sample's time: they are not runs of one trial.
pub fn mean_of_runs(runs: &[crate::log::TrialLog]) -> crate::log::TrialLog {
    let Some(first) = runs.first() else { return crate::log::TrialLog::default() };
    for r in runs {
        assert!(
            r.samples.len() == first.samples.len() && r.samples.iter().zip(&first.samples).all(|(a, b)| a.t_s == b.t_s),
            "mean_of_runs: the runs are not of the same trial"
        );
    }
    let n = runs.len() as f64;
    let samples = first
        .samples
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let (x, y) = runs.iter().fold((0.0, 0.0), |(x, y), r| (x + r.samples[k].x_mm, y + r.samples[k].y_mm));
            crate::log::Sample { x_mm: x / n, y_mm: y / n, ..*s }
        })
        .collect();
    crate::log::TrialLog { samples }
}

/// The file `catheter collect` writes trial `i` of a set to: `trial_000_<its name>.csv`.
pub fn file_name(i: usize, spec: &TrialSpec) -> String {
    format!("trial_{i:03}_{}.csv", spec.name)
}

/// [`collect`], each log named as `catheter collect` writes it ([`file_name`]).
pub fn collect_as_files(set: ProtocolSet, trials: usize, seed: u64, effects: &crate::rig::effects::Effects) -> Vec<(String, crate::log::TrialLog)> {
    let specs = generate(set, trials, seed);
    collect(set, trials, seed, effects).into_iter().zip(&specs).enumerate().map(|(i, (l, s))| (file_name(i, s), l)).collect()
}

/// [`collect`], each log named `trial_000.csv`, `trial_001.csv`, ... (as the diagnosis's bench
/// and the page's example name them).
pub fn collect_named(set: ProtocolSet, trials: usize, seed: u64, effects: &crate::rig::effects::Effects) -> Vec<(String, crate::log::TrialLog)> {
    collect(set, trials, seed, effects).into_iter().enumerate().map(|(i, l)| (format!("trial_{i:03}.csv"), l)).collect()
}

fn trial(set: ProtocolSet, seed: u64, i: usize, servo1_deg: (f64, f64), servo3_deg: (f64, f64)) -> TrialSpec {
    let mut r = Rng::derive(seed ^ set.salt(), i as u64);
    let (smin, smax) = set.steps_range();
    let n = smin + r.below(smax - smin + 1);
    let (lo1, hi1) = servo1_deg;
    let (lo3, hi3) = servo3_deg;
    let dt = PERIOD_S;
    // Servo1 profile: the kinds take turns so every set has all three.
    let (s1, name1): (Vec<f64>, String) = match i % 3 {
        0 => {
            let v = r.range(10.0, 30.0);
            let forward = r.coin();
            let start = if forward { lo1 } else { hi1 };
            let step = if forward { v * dt } else { -v * dt };
            (bounce(n, lo1, hi1, start, step), format!("sweep-{v:.0}dps-{}", if forward { "fwd" } else { "rev" }))
        }
        1 => {
            let a = r.range(30.0, 90.0);
            let f = r.range(0.1, 1.0);
            let phi = r.range(0.0, 2.0 * core::f64::consts::PI);
            // A narrower range than the sine's: it fills the range.
            let a = a.min((hi1 - lo1) / 2.0);
            let c = r.range(lo1 + a, hi1 - a);
            let v = (0..n).map(|k| c + a * libm::sin(2.0 * core::f64::consts::PI * f * k as f64 * dt + phi)).collect();
            (v, format!("sine-{a:.0}deg-{f:.2}hz"))
        }
        _ => {
            let sizes = [10.0, 30.0, 60.0];
            let mut x = r.range(lo1, hi1);
            let mut hold = 10 + r.below(21);
            let v = (0..n)
                .map(|_| {
                    if hold == 0 {
                        let s = sizes[r.below(3)];
                        let up = if x + s > hi1 {
                            false
                        } else if x - s < lo1 {
                            true
                        } else {
                            r.coin()
                        };
                        x = if up { x + s } else { x - s };
                        hold = 10 + r.below(21);
                    }
                    hold -= 1;
                    x
                })
                .collect();
            (v, "steps-10-30-60deg".to_string())
        }
    };
    // Servo3: discrete and continuous take turns within each Servo1 kind.
    let (s3, name3): (Vec<f64>, String) = if (i / 3).is_multiple_of(2) {
        let level = lo3 + (hi3 - lo3) / 11.0 * r.below(12) as f64;
        (vec![level; n], format!("s3-{level:.0}deg"))
    } else {
        let v = r.range(10.0, 50.0);
        let start = r.range(lo3, hi3);
        let step = if r.coin() { v * dt } else { -v * dt };
        (bounce(n, lo3, hi3, start, step), format!("s3-cont-{v:.0}dps"))
    };
    let commands = s1.iter().zip(&s3).map(|(&a, &b)| ServoCommand::new(a, b)).collect();
    TrialSpec { name: format!("{name1}_{name3}"), commands }
}

/// The configuration all three hysteresis-test paths end at: (-45, 135, 40) deg.
pub const HYSTERESIS_TARGET: ServoCommand = ServoCommand { servo1_deg: -45.0, servo3_deg: 40.0 };

/// The paper's three approaches to (-45, 135, 40) deg (section III-B), Servo3 held at 40:
/// a forward sweep from -175 and a reverse sweep from 85 at 20 deg/s, and the sinusoid
/// 60 sin(2 pi 0.5 t) from t = 0, sampled at 10 Hz, until it passes -45 while decreasing
/// (t = 1.3 s), where the command is -45 itself. Each ends on the step that arrives at -45;
/// the end point is the sample of that step.
pub fn hysteresis_test_paths() -> [TrialSpec; 3] {
    let s3 = HYSTERESIS_TARGET.servo3_deg;
    let end = HYSTERESIS_TARGET.servo1_deg;
    let ramp = |from: f64| -> Vec<ServoCommand> {
        let n = ((end - from).abs() / 2.0).round() as usize;
        (0..=n).map(|k| ServoCommand::new(from + (end - from) * k as f64 / n as f64, s3)).collect()
    };
    let theta = |k: usize| 60.0 * libm::sin(2.0 * core::f64::consts::PI * 0.5 * k as f64 * PERIOD_S);
    let mut sine = vec![ServoCommand::new(theta(0), s3)];
    for k in 1..100 {
        if theta(k) < theta(k - 1) && theta(k) <= end {
            sine.push(ServoCommand::new(end, s3));
            break;
        }
        sine.push(ServoCommand::new(theta(k), s3));
    }
    [
        TrialSpec { name: "forward-sweep".into(), commands: ramp(SERVO1_RANGE_DEG.0) },
        TrialSpec { name: "reverse-sweep".into(), commands: ramp(SERVO1_RANGE_DEG.1) },
        TrialSpec { name: "sinusoid".into(), commands: sine },
    ]
}

/// The trial the page draws first: 30 s of Servo1 swinging 80 deg either side of mid-range
/// at 0.1 Hz while Servo3 advances from 0 to 88 deg and back, so the tip sweeps the workspace.
pub fn demo_trial() -> TrialSpec {
    let n = 300;
    let commands = (0..n)
        .map(|k| {
            let t = k as f64 * PERIOD_S;
            let s1 = -45.0 + 80.0 * libm::sin(2.0 * core::f64::consts::PI * 0.1 * t);
            let s3 = 88.0 * (1.0 - libm::cos(2.0 * core::f64::consts::PI * t / 30.0)) / 2.0;
            ServoCommand::new(s1, s3)
        })
        .collect();
    TrialSpec { name: "demo-sweep".into(), commands }
}

pub mod hard {
    //! The hard set: what makes a real catheter's first data set hard, on the twin. Strong,
    //! rate-dependent hysteresis ([`EFFECTS`]: plate friction and creep five times the nominal
    //! lab's, and backlash on both servos), one session without resets (a trial starts where
    //! the last left the catheter), minutes of data (10 training trials of 20 s), and minor
    //! loops the training part never made: in the training trials each servo sweeps its whole
    //! range and makes its minor loops in the middle third of it; in the test trials the minor
    //! loops lie in the outer fifth at either end.
    //!
    //! Each trial is a chain of waypoints for each servo, joined by ramps at the trial's own
    //! speed (so the loops come at several rates), held at the last one.

    use super::{ProtocolSet, TrialSpec};
    use crate::rig::{ServoCommand, PERIOD_S};
    use crate::rng::Rng;

    /// Steps per trial (20 s).
    pub const STEPS: usize = 200;
    /// Unlogged steps between trials: the move from where the last trial ended to the next
    /// one's first command (2 s).
    pub const TRANSIT_STEPS: usize = 20;
    /// The hard set's effects.
    pub const EFFECTS: &str = "hysteresis:mu=0.1:creep=3:creep_s=1,backlash:servo=1:deg=6,backlash:servo=3:deg=4";

    /// Trial `i` of a hard set.
    pub(super) fn trial(set: ProtocolSet, seed: u64, i: usize, servo1_deg: (f64, f64), servo3_deg: (f64, f64)) -> TrialSpec {
        let mut r = Rng::derive(seed ^ set.salt(), i as u64);
        let test = set == ProtocolSet::HardTest;
        let (s1, n1) = profile(&mut r, servo1_deg, test, (30.0, 80.0));
        let (s3, n3) = profile(&mut r, servo3_deg, test, (10.0, 30.0));
        let commands = s1.iter().zip(&s3).map(|(&a, &b)| ServoCommand::new(a, b)).collect();
        TrialSpec { name: format!("{}-s1-{n1}_s3-{n3}", set.name()), commands }
    }

    /// One servo's [`STEPS`] commands over `range` and a name: for training, minor loops about
    /// a centre in the middle third, then a sweep to one end and the other; for testing,
    /// minor loops about a centre in the outer fifth of one end, a crossing, and loops at the
    /// other end. Loops of 8-16 % of the range, three to five of them; speeds from `speed`
    /// (deg/s), one per trial.
    fn profile(r: &mut Rng, range: (f64, f64), test: bool, speed: (f64, f64)) -> (Vec<f64>, String) {
        let (lo, hi) = range;
        let span = hi - lo;
        let v = r.range(speed.0, speed.1);
        let amp = span * r.range(0.04, 0.08);
        let loops = 3 + r.below(3);
        let mut way = Vec::new();
        // Each loop lies whole in the middle third, or in the outer fifth at one end.
        let centre = |r: &mut Rng, end: Option<bool>| match end {
            None => r.range(lo + span / 3.0 + amp, lo + 2.0 * span / 3.0 - amp),
            Some(false) => r.range(lo + amp, lo + span / 5.0 - amp),
            Some(true) => r.range(hi - span / 5.0 + amp, hi - amp),
        };
        let minor = |way: &mut Vec<f64>, c: f64| {
            for _ in 0..loops {
                way.push(c + amp);
                way.push(c - amp);
            }
            way.push(c);
        };
        let name = if test {
            let first_high = r.coin();
            way.push(if first_high { hi } else { lo });
            let c = centre(r, Some(first_high));
            minor(&mut way, c);
            let c = centre(r, Some(!first_high));
            minor(&mut way, c);
            format!("ends-{v:.0}dps-{:.0}deg", 2.0 * amp)
        } else {
            let c = centre(r, None);
            way.push(c);
            minor(&mut way, c);
            let up = r.coin();
            way.extend(if up { [lo, hi] } else { [hi, lo] });
            format!("middle-{v:.0}dps-{:.0}deg", 2.0 * amp)
        };
        (ramps(&way, v * PERIOD_S), name)
    }

    /// The width of the loop Servo1 makes on `rig`: a triangle over [-120, 30] deg at
    /// `speed_dps` with Servo3 at 40 deg, twice; the mean distance in X between the second
    /// cycle's up and down legs at the same commands (the middle 90 % of the range), mm.
    pub fn loop_width_mm(rig: &crate::rig::RigParams, speed_dps: f64, seed: u64) -> f64 {
        let step = speed_dps * PERIOD_S;
        let n = (150.0 / step).round().max(2.0) as usize;
        let leg: Vec<f64> = (0..=n).map(|k| -120.0 + 150.0 * k as f64 / n as f64).collect();
        let mut twin = crate::rig::Twin::new(rig.clone(), seed);
        twin.reset(ServoCommand::new(leg[0], 40.0));
        let mut run = |cmds: &mut dyn Iterator<Item = f64>| cmds.map(|a| twin.step(ServoCommand::new(a, 40.0))[0]).collect::<Vec<f64>>();
        for _ in 0..2 {
            run(&mut leg.iter().copied());
            run(&mut leg.iter().rev().copied());
        }
        let up = run(&mut leg.iter().copied());
        let down = run(&mut leg.iter().rev().copied());
        let ks = n / 20..n - n / 20;
        ks.clone().map(|k| (up[k] - down[n - k]).abs()).sum::<f64>() / ks.len() as f64
    }

    /// [`STEPS`] commands along `way` at `step` per command, held at the last waypoint.
    fn ramps(way: &[f64], step: f64) -> Vec<f64> {
        let mut out = vec![way[0]];
        for w in way.windows(2) {
            let n = ((w[1] - w[0]).abs() / step).ceil().max(1.0) as usize;
            out.extend((1..=n).map(|k| w[0] + (w[1] - w[0]) * k as f64 / n as f64));
        }
        let last = *out.last().expect("a waypoint");
        out.resize(STEPS.max(out.len()), last);
        out.truncate(STEPS);
        out
    }
}
