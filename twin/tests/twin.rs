//! The twin behaves as its physics says: hysteresis, the workspace, and each effect of the
//! catalogue changing the logs the way it should.

use catheter_twin::protocol::{hysteresis_test_paths, HYSTERESIS_TARGET};
use catheter_twin::rig::effects::Effects;
use catheter_twin::rig::{RigParams, ServoCommand, Twin};

fn twin(effects: &str, seed: u64) -> Twin {
    Twin::new(RigParams::with_effects(&Effects::parse(effects).unwrap()), seed)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::hypot(a[0] - b[0], a[1] - b[1])
}

/// Settle at `cmd` and average `n` readings.
fn settled(t: &mut Twin, cmd: ServoCommand, n: usize) -> [f64; 2] {
    t.reset(cmd);
    let mut s = [0.0; 2];
    for _ in 0..n {
        let p = t.step(cmd);
        s[0] += p[0] / n as f64;
        s[1] += p[1] / n as f64;
    }
    s
}

fn end_points(effects: &str) -> Vec<[f64; 2]> {
    let mut t = twin(effects, 11);
    hysteresis_test_paths()
        .iter()
        .map(|spec| {
            let last = *t.run_trial(spec).samples.last().unwrap();
            assert_eq!(last.servo1_deg, HYSTERESIS_TARGET.servo1_deg);
            assert_eq!(last.servo3_deg, HYSTERESIS_TARGET.servo3_deg);
            [last.x_mm, last.y_mm]
        })
        .collect()
}

#[test]
fn three_paths_to_the_same_configuration_end_1_to_3_mm_apart() {
    let p = end_points("nominal");
    let d = [dist(p[0], p[1]), dist(p[1], p[2]), dist(p[0], p[2])];
    let max = d.iter().cloned().fold(0.0, f64::max);
    let min = d.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!((1.0..=3.0).contains(&max), "largest separation {max:.2} mm: {p:?}");
    // Distinct: every pair far beyond the tracker's 0.03 mm noise.
    assert!(min > 0.5, "closest pair {min:.2} mm: {p:?}");
}

#[test]
fn without_hysteresis_the_three_paths_coincide_within_noise() {
    let p = end_points("none");
    for (i, j) in [(0, 1), (1, 2), (0, 2)] {
        assert!(dist(p[i], p[j]) < 0.2, "{i}-{j}: {:.3} mm: {p:?}", dist(p[i], p[j]));
    }
}

#[test]
fn workspace_holds_the_papers_regulation_and_path_points() {
    // Regulation start and goal, the line's end and the half-sine's widest point.
    let targets = [[-10.0, 20.0], [20.0, -10.0], [30.0, -30.0], [28.0, -20.0], [25.0, -20.0]];
    let mut best = [f64::INFINITY; 5];
    let mut t = twin("none", 1);
    for i in 0..=52 {
        for j in 0..=22 {
            let cmd = ServoCommand::new(-175.0 + 5.0 * i as f64, 4.0 * j as f64);
            t.reset(cmd);
            let p = t.tip_mm();
            for (b, g) in best.iter_mut().zip(targets) {
                *b = b.min(dist(p, g));
            }
        }
    }
    for (b, g) in best.iter().zip(targets) {
        assert!(*b < 1.5, "nearest grid configuration is {b:.2} mm from {g:?}");
    }
}

/// Servo1 random walk of +-5 deg per step around the middle of the range, Servo3 at 40.
fn walk(n: usize) -> Vec<ServoCommand> {
    let mut r = catheter_twin::rng::Rng::new(3);
    let mut a = -45.0;
    (0..n)
        .map(|_| {
            a = (a + r.range(-5.0, 5.0)).clamp(-120.0, 30.0);
            ServoCommand::new(a, 40.0)
        })
        .collect()
}

fn run(t: &mut Twin, cmds: &[ServoCommand]) -> Vec<[f64; 2]> {
    t.reset(cmds[0]);
    cmds.iter().map(|c| t.step(*c)).collect()
}

/// The lag (in steps) at which the command's increments best correlate with X's.
fn xcorr_peak(cmds: &[ServoCommand], pos: &[[f64; 2]]) -> usize {
    let dc: Vec<f64> = cmds.windows(2).map(|w| w[1].servo1_deg - w[0].servo1_deg).collect();
    let dx: Vec<f64> = pos.windows(2).map(|w| w[1][0] - w[0][0]).collect();
    (0..8)
        .map(|lag| {
            let c: f64 = (0..dc.len() - lag).map(|k| dc[k] * dx[k + lag]).sum();
            (lag, c.abs())
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap()
        .0
}

#[test]
fn latency_moves_the_cross_correlation_peak_by_its_delay() {
    let cmds = walk(400);
    let base = xcorr_peak(&cmds, &run(&mut twin("none", 2), &cmds));
    for steps in [1, 3] {
        let lagged = xcorr_peak(&cmds, &run(&mut twin(&format!("latency:steps={steps}"), 2), &cmds));
        assert_eq!(lagged, base + steps, "latency {steps}");
    }
}

/// A latency that is not a whole number of periods holds the old command for that part of
/// the period: after a 20 deg step of Servo1, 0.5 steps leaves the servo between where no
/// latency and a whole step leave it, and 0.3 steps nearer the former.
#[test]
fn a_fractional_latency_delays_the_command_within_the_period() {
    let moved = |steps: f64| {
        let mut t = twin(&format!("latency:steps={steps}"), 2);
        t.reset(ServoCommand::new(-60.0, 40.0));
        t.step(ServoCommand::new(-40.0, 40.0));
        t.servo_deg()[0] + 60.0
    };
    let (m0, m3, m5, m1) = (moved(0.0), moved(0.3), moved(0.5), moved(1.0));
    assert!(m1.abs() < 1e-9 && m0 > 15.0, "whole periods: {m0} {m1}");
    assert!(m0 > m3 && m3 > m5 && m5 > 0.5, "fractions: {m0} {m3} {m5}");
}

/// Slow triangle sweep of Servo1 over [-120, 30] at 0.5 deg/step (so the dynamic lag is
/// small); returns the loop's mean width in X (mm) between the up and the down leg at the
/// same command, and the mean |dX/dtheta1| (mm/deg).
fn loop_width(effects: &str) -> (f64, f64) {
    let leg: Vec<f64> = (0..=300).map(|k| -120.0 + 0.5 * k as f64).collect();
    let mut cmds: Vec<ServoCommand> = Vec::new();
    for _ in 0..2 {
        cmds.extend(leg.iter().map(|&a| ServoCommand::new(a, 40.0)));
        cmds.extend(leg.iter().rev().skip(1).map(|&a| ServoCommand::new(a, 40.0)));
    }
    let pos = run(&mut twin(effects, 4), &cmds);
    // Second cycle: the up leg starts at row 600, the down leg at row 900 (command 30).
    let up = &pos[600..=900];
    let down = &pos[900..=1200];
    let (mut width, mut slope) = (0.0, 0.0);
    let ks = 20..280;
    for k in ks.clone() {
        // up[k] and down[300 - k] share the command -120 + 0.5 k.
        width += (up[k][0] - down[300 - k][0]).abs();
        slope += (up[k + 4][0] - up[k - 4][0]).abs() / 4.0;
    }
    (width / ks.len() as f64, slope / ks.len() as f64)
}

#[test]
fn backlash_opens_a_loop_at_reversals_of_its_own_servo() {
    let (w0, slope) = loop_width("none");
    let (w1, _) = loop_width("backlash:servo=1:deg=4");
    let (w3, _) = loop_width("backlash:servo=3:deg=4");
    let predicted = 4.0 * slope;
    assert!(w0 < 0.5 * predicted, "no backlash, loop {w0:.3} mm (dynamic lag only)");
    assert!((w1 - w0 - predicted).abs() < 0.35 * predicted, "backlash loop {w1:.3} mm, predicted {predicted:.3} + {w0:.3}");
    assert!((w3 - w0).abs() < 0.1 * predicted, "Servo3's backlash must not open a Servo1 loop: {w3} vs {w0}");
}

#[test]
fn deadband_ignores_small_command_changes() {
    let start = ServoCommand::new(-60.0, 40.0);
    let nudged = ServoCommand::new(-57.5, 40.0);
    let moved = |effects: &str| {
        let mut t = twin(effects, 5);
        let a = settled(&mut t, start, 10);
        let mut b = [0.0; 2];
        for _ in 0..10 {
            let p = t.step(nudged);
            b = [b[0] + p[0] / 10.0, b[1] + p[1] / 10.0];
        }
        dist(a, b)
    };
    assert!(moved("none") > 0.3, "a 2.5 deg nudge moves the tip");
    assert!(moved("deadband:deg=3") < 0.05, "inside a 3 deg dead band it does not");
}

#[test]
fn gain_and_offset_act_as_a_different_servo_angle() {
    // Gain 5 % about Servo1's mid-range (-45): command 35 turns to -45 + 1.05 * 80 = 39.
    let g = settled(&mut twin("gain:pct=5", 6), ServoCommand::new(35.0, 40.0), 10);
    let ideal_39 = settled(&mut twin("none", 6), ServoCommand::new(39.0, 40.0), 10);
    let ideal_35 = settled(&mut twin("none", 6), ServoCommand::new(35.0, 40.0), 10);
    assert!(dist(g, ideal_39) < 0.05, "{g:?} vs {ideal_39:?}");
    assert!(dist(g, ideal_35) > 0.5);
    // Offset of 2 deg on Servo3 (the rack): the clamp sits 2 deg further in.
    let o = settled(&mut twin("offset:servo=3:deg=2", 6), ServoCommand::new(-80.0, 40.0), 10);
    let ideal_42 = settled(&mut twin("none", 6), ServoCommand::new(-80.0, 42.0), 10);
    let ideal_40 = settled(&mut twin("none", 6), ServoCommand::new(-80.0, 40.0), 10);
    assert!(dist(o, ideal_42) < 0.05, "{o:?} vs {ideal_42:?}");
    assert!(dist(o, ideal_40) > 0.5);
}

/// The same run on the ideal rig and with `effects`; same seed, so the same noise draws.
fn paired(effects: &str) -> (Vec<[f64; 2]>, Vec<[f64; 2]>, [f64; 2]) {
    let cmds = walk(200);
    let a = run(&mut twin("none", 8), &cmds);
    let t = twin(effects, 8);
    let centre = t.params().camera.centre_mm;
    let mut t = t;
    (a, run(&mut t, &cmds), centre)
}

#[test]
fn camera_offset_shifts_every_reading() {
    let (a, b, _) = paired("camera_offset:x_mm=0.8:y_mm=-0.5");
    for (p, q) in a.iter().zip(&b) {
        assert!((q[0] - p[0] - 0.8).abs() < 1e-9 && (q[1] - p[1] + 0.5).abs() < 1e-9);
    }
}

#[test]
fn camera_scale_scales_about_the_image_centre() {
    let (a, b, c) = paired("camera_scale:pct=1.5");
    for (p, q) in a.iter().zip(&b) {
        for i in 0..2 {
            assert!(((q[i] - c[i]) - 1.015 * (p[i] - c[i])).abs() < 0.002, "{p:?} {q:?}");
        }
    }
}

#[test]
fn camera_rotation_rotates_about_the_image_centre() {
    let (a, b, c) = paired("camera_rotation:deg=0.7");
    let (s, co) = (libm::sin(0.7f64.to_radians()), libm::cos(0.7f64.to_radians()));
    for (p, q) in a.iter().zip(&b) {
        let d = [p[0] - c[0], p[1] - c[1]];
        let want = [c[0] + co * d[0] - s * d[1], c[1] + s * d[0] + co * d[1]];
        assert!(dist(*q, want) < 0.002, "{q:?} vs {want:?}");
    }
}

#[test]
fn lens_distortion_is_radial_and_grows_with_r_cubed() {
    let (a, b, c) = paired("lens_distortion:k1=-0.1");
    let f = 83.0;
    for (p, q) in a.iter().zip(&b) {
        let d = [p[0] - c[0], p[1] - c[1]];
        let r2 = (d[0] * d[0] + d[1] * d[1]) / (f * f);
        let want = [c[0] + d[0] * (1.0 - 0.1 * r2), c[1] + d[1] * (1.0 - 0.1 * r2)];
        assert!(dist(*q, want) < 0.002, "{q:?} vs {want:?}");
    }
}

#[test]
fn drift_weakens_the_field_over_the_session() {
    // With the magnets 40 K warmer (-4.8 % remanence) the same command bends the tip less;
    // with Servo3 at 0 the tip is far from the magnets, where bending follows the field's
    // strength most.
    let cmd = ServoCommand::new(45.0, 0.0);
    let deflection = |effects: &str| {
        let mut t = twin(effects, 9);
        let axis_x = 15.0;
        let early = settled(&mut t, cmd, 10)[0] - axis_x;
        for _ in 0..700 {
            t.step(cmd);
        }
        let late = settled(&mut t, cmd, 10)[0] - axis_x;
        (early, late)
    };
    let (e0, l0) = deflection("none");
    assert!((e0 - l0).abs() < 0.03, "no drift: {e0} vs {l0}");
    let (e, l) = deflection("drift:kelvin=40:ramp_s=60");
    assert!((e - e0).abs() < 0.05, "at the start of the session nothing has drifted");
    assert!(l.abs() < e.abs() - 0.3, "after the ramp: {l:.2} vs {e:.2} mm");
}

#[test]
fn noise_adds_gaussian_tracking_noise() {
    let (a, b, _) = paired("noise:sigma_mm=0.2");
    let diffs: Vec<f64> = a.iter().zip(&b).flat_map(|(p, q)| [q[0] - p[0], q[1] - p[1]]).collect();
    let sd = libm::sqrt(diffs.iter().map(|d| d * d).sum::<f64>() / diffs.len() as f64);
    // The same draws scaled: sd of the difference is sigma_total - 0.03.
    let want = libm::hypot(0.03, 0.2) - 0.03;
    assert!((sd - want).abs() < 0.15 * want, "{sd} vs {want}");
}
