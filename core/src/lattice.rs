//! What a discrete action grid can reach: the settled-lattice bound on a DQN's regulation.
//!
//! A DQN's actions are whole multiples of a spacing `s` deg (the paper's 1 deg grid, `s = 1`),
//! so from a start `c0` its servos only ever hold the lattice `c0 + s (i, j)`, until a servo
//! is clamped at a limit of its range, which moves that servo onto the lattice through the
//! limit. Where the tip settles is a function of the held command (the surrogate's window
//! fills with it), so the closest a grid controller can settle to a goal is the smallest
//! distance over those lattices' points: [`lattice_gap_mm`]. A start whose gap is not below ε
//! can only succeed while the tip is still moving (the surrogate's memory lags a step by up to
//! its 10-step window), which is how a few do.

use crate::linalg::solve2;
use crate::rig::{ServoCommand, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};

/// The spacing (deg) of the grid that every sum of `actions` lies on: the largest `s` with
/// every component a whole multiple of `s` (to 1e-4 deg), tried as `m / k` for `k` up to
/// 1000 where `m` is the smallest nonzero component. `None` for no nonzero component or no
/// such spacing (continuous actions).
pub fn action_spacing_deg(actions: &[Vec<f32>]) -> Option<f64> {
    let comps: Vec<f64> = actions.iter().flatten().map(|&a| f64::from(a).abs()).filter(|&a| a > 1e-6).collect();
    let m = comps.iter().copied().fold(f64::INFINITY, f64::min);
    if !m.is_finite() {
        return None;
    }
    (1..=1000).map(|k| m / k as f64).find(|&s| comps.iter().all(|&a| (a / s - libm::round(a / s)).abs() * s < 1e-4))
}

/// The commands at which the tip settles exactly at `goal_mm` (to 1e-4 mm): Newton's method
/// on `settled` (finite differences, 0.01 deg) from every point of a 2 deg grid over the servo
/// ranges that settles within 2 mm of the goal; solutions closer than 0.5 deg are one.
pub fn settle_solutions(settled: &mut dyn FnMut(ServoCommand) -> [f64; 2], goal_mm: [f64; 2]) -> Vec<ServoCommand> {
    let (r1, r3) = (SERVO1_RANGE_DEG, SERVO3_RANGE_DEG);
    let mut seeds = Vec::new();
    for a in ((r1.0 as i32)..=(r1.1 as i32)).step_by(2) {
        for b in ((r3.0 as i32)..=(r3.1 as i32)).step_by(2) {
            let c = ServoCommand::new(f64::from(a), f64::from(b));
            if crate::env::distance(settled(c), goal_mm) < 2.0 {
                seeds.push(c);
            }
        }
    }
    settle_solutions_from(settled, &seeds, goal_mm)
}

/// [`settle_solutions`] by Newton's method from `seeds` alone (the solutions for a nearby goal,
/// as along a path); empty if none converges.
pub fn settle_solutions_from(settled: &mut dyn FnMut(ServoCommand) -> [f64; 2], seeds: &[ServoCommand], goal_mm: [f64; 2]) -> Vec<ServoCommand> {
    let mut found: Vec<ServoCommand> = Vec::new();
    for &c0 in seeds {
        if let Some(c) = newton(settled, c0, goal_mm) {
            if !found.iter().any(|f| (f.servo1_deg - c.servo1_deg).abs() < 0.5 && (f.servo3_deg - c.servo3_deg).abs() < 0.5) {
                found.push(c);
            }
        }
    }
    found
}

fn newton(settled: &mut dyn FnMut(ServoCommand) -> [f64; 2], mut c: ServoCommand, goal_mm: [f64; 2]) -> Option<ServoCommand> {
    const H_DEG: f64 = 0.01;
    for _ in 0..20 {
        let p = settled(c);
        let r = [goal_mm[0] - p[0], goal_mm[1] - p[1]];
        if libm::hypot(r[0], r[1]) < 1e-4 {
            return Some(c);
        }
        let p1 = settled(ServoCommand::new(c.servo1_deg + H_DEG, c.servo3_deg));
        let p3 = settled(ServoCommand::new(c.servo1_deg, c.servo3_deg + H_DEG));
        let j = [[(p1[0] - p[0]) / H_DEG, (p3[0] - p[0]) / H_DEG], [(p1[1] - p[1]) / H_DEG, (p3[1] - p[1]) / H_DEG]];
        let ([d1, d3], det) = solve2(j, r);
        if det.abs() < 1e-12 {
            return None;
        }
        // At most 2 deg a step, and inside the ranges: a solution outside them is no solution.
        let k = (2.0 / d1.abs().max(d3.abs())).min(1.0);
        let next = ServoCommand::new(c.servo1_deg + k * d1, c.servo3_deg + k * d3);
        if next.clamped() != next {
            return None;
        }
        c = next;
    }
    None
}

/// How close to the goal the tip can settle from `start` on the grid of spacing `spacing_deg`:
/// the smallest `‖settled(c) - goal‖` (mm) over the lattice points `c` within 3 spacings (per
/// servo) of each of `solutions` (from [`settle_solutions`]). Each servo's lattice passes
/// through its start or, once clamped there, through either limit of its range.
pub fn lattice_gap_mm(
    settled: &mut dyn FnMut(ServoCommand) -> [f64; 2],
    start: ServoCommand,
    spacing_deg: f64,
    solutions: &[ServoCommand],
    goal_mm: [f64; 2],
) -> f64 {
    let start = start.clamped();
    let (r1, r3) = (SERVO1_RANGE_DEG, SERVO3_RANGE_DEG);
    // Each servo's lattice offsets (mod the spacing), without repeats.
    let offsets = |xs: [f64; 3]| {
        let mut o: Vec<f64> = Vec::new();
        for x in xs {
            let r = x - libm::floor(x / spacing_deg) * spacing_deg;
            if !o.iter().any(|&p| (p - r).abs() < 1e-9 || (p - r).abs() > spacing_deg - 1e-9) {
                o.push(r);
            }
        }
        o
    };
    let mut best = f64::INFINITY;
    for &o1 in &offsets([start.servo1_deg, r1.0, r1.1]) {
        for &o3 in &offsets([start.servo3_deg, r3.0, r3.1]) {
            for sol in solutions {
                // The lattice point just below the solution, then 3 spacings either way.
                let base1 = o1 + libm::floor((sol.servo1_deg - o1) / spacing_deg) * spacing_deg;
                let base3 = o3 + libm::floor((sol.servo3_deg - o3) / spacing_deg) * spacing_deg;
                for i in -3..=4 {
                    for j in -3..=4 {
                        let c = ServoCommand::new(base1 + f64::from(i) * spacing_deg, base3 + f64::from(j) * spacing_deg);
                        if c.clamped() == c {
                            best = best.min(crate::env::distance(settled(c), goal_mm));
                        }
                    }
                }
            }
        }
    }
    best
}

/// The gap of every start for a controller with the discrete `actions`, on the surrogate's
/// settled map: `(spacing_deg, gaps_mm)`, or `None` if the actions lie on no grid.
/// `solutions` are the goal's [`settle_solutions`] on the same plant.
pub fn start_gaps_mm(
    plant: &mut crate::env::SurrogatePlant,
    actions: &[Vec<f32>],
    starts: &[ServoCommand],
    solutions: &[ServoCommand],
    goal_mm: [f64; 2],
) -> Option<(f64, Vec<f64>)> {
    let spacing = action_spacing_deg(actions)?;
    let mut settled = |c: ServoCommand| plant.settled_mm(c);
    Some((spacing, starts.iter().map(|&c| lattice_gap_mm(&mut settled, c, spacing, solutions, goal_mm)).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A skewed linear map (about the surrogate's gains near (20, -10) mm).
    fn linear(c: ServoCommand) -> [f64; 2] {
        [0.23 * c.servo1_deg + 0.05 * c.servo3_deg + 25.0, -0.1 * c.servo1_deg - 0.63 * c.servo3_deg + 12.0]
    }

    #[test]
    fn spacing_of_action_tables() {
        assert_eq!(action_spacing_deg(&crate::agents::catheter_actions()), Some(1.0));
        let fine = crate::agents::catheter_actions_with(&[0.05, 0.2, 1.0, 2.5, 5.0]);
        assert!((action_spacing_deg(&fine).unwrap() - 0.05).abs() < 1e-6);
        assert!((action_spacing_deg(&crate::agents::catheter_actions_with(&[1.5, 2.5])).unwrap() - 0.5).abs() < 1e-6);
        assert_eq!(action_spacing_deg(&[vec![0.0, 0.0]]), None);
    }

    #[test]
    fn linear_map_has_one_solution_and_the_brute_force_gap() {
        let goal = [20.0, -10.0];
        let sols = settle_solutions(&mut linear, goal);
        assert_eq!(sols.len(), 1);
        assert!(crate::env::distance(linear(sols[0]), goal) < 1e-4);
        for start in [ServoCommand::new(-60.3, 40.7), ServoCommand::new(10.55, 3.21), ServoCommand::new(-100.0, 80.0)] {
            let gap = lattice_gap_mm(&mut linear, start, 1.0, &sols, goal);
            // Brute force over the start's own lattice and the limits' (whole degrees here).
            let mut brute = f64::INFINITY;
            for (o1, o3) in [(start.servo1_deg, start.servo3_deg), (0.0, start.servo3_deg), (start.servo1_deg, 0.0), (0.0, 0.0)] {
                for i in -60..=60 {
                    for j in -60..=60 {
                        let c =
                            ServoCommand::new(o1.fract() + sols[0].servo1_deg.trunc() + f64::from(i), o3.fract() + sols[0].servo3_deg.trunc() + f64::from(j));
                        if c.clamped() == c {
                            brute = brute.min(crate::env::distance(linear(c), goal));
                        }
                    }
                }
            }
            assert!((gap - brute).abs() < 1e-9, "start {start:?}: gap {gap} brute {brute}");
            assert!(gap > 0.0 && gap < 0.4, "{gap}");
        }
        // A finer grid gets closer.
        let s = ServoCommand::new(-60.3, 40.7);
        assert!(lattice_gap_mm(&mut linear, s, 0.05, &sols, goal) < 0.02);
    }
}
