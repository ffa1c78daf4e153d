//! The lookup tables a surrogate must beat: the mean tip position the training logs show for
//! each cell of a grid over the commands (Servo1, Servo3), memoryless or keyed also by each
//! servo's direction of motion. A surrogate that has only learned which way the servos last
//! moved scores no better than the table by direction; one that has learned hysteresis as a
//! mechanism (its minor loops) does. [`PlayLookup`] is the hysteresis operator alone: a play
//! on each servo before the memoryless table.

use crate::log::{ServoRanges, TrialLog};
use std::collections::BTreeMap;

/// The grid's cell on the paper's rig, deg: about the step of the paper's protocol's smallest
/// moves. Another rig's cells span the same share of its servos' ranges ([`cells_deg`]), so a
/// rig whose actuator moves 10 mm gets as fine a table as one whose servo turns 260 deg.
pub const CELL_DEG: f64 = 2.0;

/// The cells of a rig whose servos span `ranges` (Servo1, Servo3), deg: [`CELL_DEG`] scaled
/// by each servo's range over the paper's rig's.
pub fn cells_deg(ranges: &ServoRanges) -> [f64; 2] {
    let rig = ServoRanges::RIG;
    [0, 2].map(|i| CELL_DEG * (ranges.max_deg[i] - ranges.min_deg[i]) / (rig.max_deg[i] - rig.min_deg[i]))
}

/// How far from an empty cell a prediction looks for logged ones, cells.
const MAX_RING: i64 = 12;

/// Which way a servo last moved: -1, +1, or 0 before its first move in the trial.
type Direction = i8;

/// A cell of the grid (Servo1, Servo3) and the servos' directions of motion.
type Key = (i64, i64, Direction, Direction);

/// The sum of the positions logged in a cell, mm, and their count.
type Sum = ([f64; 2], usize);

/// The lookup tables fitted to training logs, memoryless and by direction (one pass fills
/// both).
#[derive(Clone, Debug)]
pub struct Lookup {
    /// (cell of Servo1, cell of Servo3, direction of each) -> (sum of X, sum of Y, count).
    cells: BTreeMap<Key, Sum>,
    /// The same over every direction.
    any: BTreeMap<(i64, i64), Sum>,
    mean_mm: [f64; 2],
    /// The cells (Servo1, Servo3), deg.
    cells_deg: [f64; 2],
}

fn cell(deg: f64, cell_deg: f64) -> i64 {
    libm::floor(deg / cell_deg) as i64
}

/// Each sample's commands and the servos' directions of motion so far in its trial.
fn keyed(log: &TrialLog, cells_deg: [f64; 2]) -> impl Iterator<Item = (usize, Key)> + '_ {
    let mut dir: [Direction; 2] = [0, 0];
    let mut last: Option<[f64; 2]> = None;
    log.samples.iter().enumerate().map(move |(k, s)| {
        let now = [s.servo1_deg, s.servo3_deg];
        if let Some(prev) = last {
            for i in 0..2 {
                if now[i] > prev[i] {
                    dir[i] = 1;
                } else if now[i] < prev[i] {
                    dir[i] = -1;
                }
            }
        }
        last = Some(now);
        (k, (cell(now[0], cells_deg[0]), cell(now[1], cells_deg[1]), dir[0], dir[1]))
    })
}

impl Lookup {
    /// The tables of `logs` of the paper's rig (samples without a finite position are left
    /// out).
    pub fn fit(logs: &[TrialLog]) -> Lookup {
        Lookup::fit_in(logs, &ServoRanges::RIG)
    }

    /// The tables of `logs` of a rig whose servos span `ranges` ([`cells_deg`]).
    pub fn fit_in(logs: &[TrialLog], ranges: &ServoRanges) -> Lookup {
        let cells_deg = cells_deg(ranges);
        let mut cells: BTreeMap<Key, Sum> = BTreeMap::new();
        let mut any: BTreeMap<(i64, i64), Sum> = BTreeMap::new();
        let (mut sum, mut n) = ([0.0; 2], 0usize);
        for log in logs {
            for (k, key) in keyed(log, cells_deg) {
                let s = &log.samples[k];
                if !(s.x_mm.is_finite() && s.y_mm.is_finite()) {
                    continue;
                }
                for e in [cells.entry(key).or_default(), any.entry((key.0, key.1)).or_default()] {
                    e.0[0] += s.x_mm;
                    e.0[1] += s.y_mm;
                    e.1 += 1;
                }
                sum = [sum[0] + s.x_mm, sum[1] + s.y_mm];
                n += 1;
            }
        }
        let mean_mm = if n > 0 { [sum[0] / n as f64, sum[1] / n as f64] } else { [0.0; 2] };
        Lookup { cells, any, mean_mm, cells_deg }
    }

    /// The mean of the nearest logged cells: the cell itself, else the closest ring of cells
    /// around it with any (by direction first when `by_direction`, then over every direction),
    /// else the mean of all.
    fn at(&self, key: Key, by_direction: bool) -> [f64; 2] {
        let ring = |r: i64, get: &dyn Fn(i64, i64) -> Option<Sum>| -> Option<[f64; 2]> {
            let (mut s, mut n) = ([0.0; 2], 0usize);
            for i in -r..=r {
                for j in -r..=r {
                    if i.abs().max(j.abs()) != r {
                        continue;
                    }
                    if let Some((v, c)) = get(key.0 + i, key.1 + j) {
                        s = [s[0] + v[0], s[1] + v[1]];
                        n += c;
                    }
                }
            }
            (n > 0).then(|| [s[0] / n as f64, s[1] / n as f64])
        };
        for r in 0..=MAX_RING {
            if by_direction {
                if let Some(p) = ring(r, &|a, b| self.cells.get(&(a, b, key.2, key.3)).copied()) {
                    return p;
                }
            }
            if let Some(p) = ring(r, &|a, b| self.any.get(&(a, b)).copied()) {
                return p;
            }
        }
        self.mean_mm
    }

    /// Every sample of `logs`, predicted in order by the memoryless table, or by the table keyed
    /// by the servos' directions of motion when `by_direction`.
    pub fn predict_logs(&self, logs: &[TrialLog], by_direction: bool) -> Vec<[f64; 2]> {
        logs.iter().flat_map(|log| keyed(log, self.cells_deg).map(|(_, key)| self.at(key, by_direction)).collect::<Vec<_>>()).collect()
    }
}

/// The hysteresis operator alone: a play operator (backlash) on each servo's command, then the
/// memoryless table over the operators' outputs. The play of width `w` follows its input once
/// the input is more than `w / 2` away (z = clamp(z, u - w/2, u + w/2)), starting at a trial's
/// first command; it makes minor loops wherever the commands turn back, not only where the
/// training logs did. The widths are chosen on the training logs by two-fold cross-validation
/// (alternate trials), over 0-[`PLAY_MAX_DEG`] steps of half a cell ([`cells_deg`]: 1 deg on the
/// paper's rig), then the table is fitted to them all.
#[derive(Clone, Debug)]
pub struct PlayLookup {
    /// The play widths (Servo1, Servo3), deg.
    pub widths_deg: [f64; 2],
    table: Lookup,
}

/// The widest play [`PlayLookup`] tries, in its steps of half a cell (deg on the paper's rig).
pub const PLAY_MAX_DEG: usize = 12;

/// `log` with each servo's command through a play of `widths_deg`
/// ([`super::operators::play`]).
fn played(log: &TrialLog, widths_deg: [f64; 2]) -> TrialLog {
    use super::operators::play;
    let z1 = play(&log.samples.iter().map(|s| s.servo1_deg).collect::<Vec<_>>(), widths_deg[0]);
    let z3 = play(&log.samples.iter().map(|s| s.servo3_deg).collect::<Vec<_>>(), widths_deg[1]);
    let samples = log
        .samples
        .iter()
        .zip(z1.into_iter().zip(z3))
        .map(|(s, (a, b))| crate::log::Sample { servo1_deg: a, servo2_deg: a + 180.0, servo3_deg: b, ..*s })
        .collect();
    TrialLog { samples }
}

impl PlayLookup {
    /// The operator fitted to `logs` of the paper's rig (at least two, for the
    /// cross-validation; with one the widths are 0).
    pub fn fit(logs: &[TrialLog]) -> PlayLookup {
        PlayLookup::fit_in(logs, &ServoRanges::RIG)
    }

    /// [`Self::fit`] for a rig whose servos span `ranges`: its cells and width steps scaled to
    /// them ([`cells_deg`]).
    pub fn fit_in(logs: &[TrialLog], ranges: &ServoRanges) -> PlayLookup {
        let step = cells_deg(ranges).map(|c| 0.5 * c);
        let score = |w: [f64; 2]| -> f64 {
            let folds: [Vec<TrialLog>; 2] = [0, 1].map(|f| logs.iter().enumerate().filter(|(i, _)| i % 2 == f).map(|(_, l)| played(l, w)).collect());
            let mut sq = 0.0;
            for f in 0..2 {
                let (fit, test) = (&folds[f], &folds[1 - f]);
                if fit.is_empty() || test.is_empty() {
                    return f64::INFINITY;
                }
                let pred = Lookup::fit_in(fit, ranges).predict_logs(test, false);
                let real = test.iter().flat_map(|l| l.samples.iter().map(|s| [s.x_mm, s.y_mm]));
                sq += pred
                    .iter()
                    .zip(real)
                    .filter(|(_, r)| r[0].is_finite() && r[1].is_finite())
                    .map(|(p, r)| (p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2))
                    .sum::<f64>();
            }
            sq
        };
        let mut best = ([0.0, 0.0], f64::INFINITY);
        for a in 0..=PLAY_MAX_DEG {
            for b in 0..=PLAY_MAX_DEG {
                let w = [a as f64 * step[0], b as f64 * step[1]];
                let e = score(w);
                if e < best.1 {
                    best = (w, e);
                }
            }
        }
        let widths_deg = best.0;
        let all: Vec<TrialLog> = logs.iter().map(|l| played(l, widths_deg)).collect();
        PlayLookup { widths_deg, table: Lookup::fit_in(&all, ranges) }
    }

    /// Every sample of `logs`, predicted in order.
    pub fn predict_logs(&self, logs: &[TrialLog]) -> Vec<[f64; 2]> {
        let played: Vec<TrialLog> = logs.iter().map(|l| played(l, self.widths_deg)).collect();
        self.table.predict_logs(&played, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::Sample;

    fn log(rows: &[(f64, f64, f64, f64)]) -> TrialLog {
        TrialLog {
            samples: rows
                .iter()
                .enumerate()
                .map(|(k, &(a, b, x, y))| Sample { t_s: k as f64 * 0.1, servo1_deg: a, servo2_deg: a + 180.0, servo3_deg: b, x_mm: x, y_mm: y })
                .collect(),
        }
    }

    #[test]
    fn the_table_by_direction_tells_loading_from_unloading_and_the_memoryless_one_does_not() {
        // The same command, reached from below (tip at 10) and from above (tip at 12).
        let train = log(&[(0.0, 0.0, 0.0, 0.0), (20.0, 0.0, 10.0, 0.0), (40.0, 0.0, 20.0, 0.0), (20.0, 0.0, 12.0, 0.0), (0.0, 0.0, 1.0, 0.0)]);
        let test = log(&[(0.0, 0.0, 0.0, 0.0), (20.0, 0.0, 10.0, 0.0), (40.0, 0.0, 20.0, 0.0), (20.0, 0.0, 12.0, 0.0)]);
        let table = Lookup::fit(std::slice::from_ref(&train));
        let plain = table.predict_logs(std::slice::from_ref(&test), false);
        let by_dir = table.predict_logs(std::slice::from_ref(&test), true);
        assert_eq!(plain[1], [11.0, 0.0]);
        assert_eq!(plain[3], [11.0, 0.0]);
        assert_eq!((by_dir[1], by_dir[3]), ([10.0, 0.0], [12.0, 0.0]));
        // A cell never logged takes the nearest logged ones.
        let far = Lookup::fit(&[train]).predict_logs(&[log(&[(3.0, 0.0, 0.0, 0.0)])], false);
        assert_eq!(far[0], [0.5, 0.0], "the cell of 0 deg, two samples");
    }

    #[test]
    fn the_play_operator_finds_a_backlash_and_predicts_minor_loops_where_none_were_logged() {
        // A rig whose tip follows Servo1 through a backlash of 6 deg: x = z, the play's output.
        let rig = |cmds: &[f64]| {
            let mut z = cmds[0];
            let rows: Vec<(f64, f64, f64, f64)> = cmds
                .iter()
                .map(|&u| {
                    z = z.clamp(u - 3.0, u + 3.0);
                    (u, 0.0, z, 0.0)
                })
                .collect();
            log(&rows)
        };
        let sweep = |from: f64, to: f64| (0..=40).map(|k| from + (to - from) * k as f64 / 40.0).collect::<Vec<_>>();
        // Training: full sweeps both ways, four trials.
        let train: Vec<TrialLog> = (0..4)
            .map(|i| if i % 2 == 0 { rig(&[sweep(0.0, 80.0), sweep(80.0, 0.0)].concat()) } else { rig(&[sweep(80.0, 0.0), sweep(0.0, 80.0)].concat()) })
            .collect();
        let op = PlayLookup::fit(&train);
        // Within a degree of it (the commands move 2 deg a step, the table's cells are 2 deg).
        assert!((op.widths_deg[0] - 6.0).abs() <= 1.0, "{:?}", op.widths_deg);
        // Testing: a minor loop of 10 deg about 70 deg, never made in training.
        let test = rig(&[sweep(0.0, 75.0), sweep(75.0, 65.0), sweep(65.0, 75.0)].concat());
        let real: Vec<f64> = test.samples.iter().map(|s| s.x_mm).collect();
        let by_play = op.predict_logs(std::slice::from_ref(&test));
        let by_dir = Lookup::fit(&train).predict_logs(std::slice::from_ref(&test), true);
        let rms = |p: &[[f64; 2]]| (p.iter().zip(&real).map(|(p, r)| (p[0] - r).powi(2)).sum::<f64>() / real.len() as f64).sqrt();
        assert!(rms(&by_play) < 0.5 * rms(&by_dir), "play {:.2} mm, by direction {:.2} mm", rms(&by_play), rms(&by_dir));
    }
}
