//! `catheter train lstm --select`: the model chosen on the lab's own logs by k-fold
//! cross-validation over a small grid, so that a lab need not know which flags suit its data.
//!
//! The folds are the logs' sessions where the folder's record names them (`convert.json` of
//! `catheter convert`): each session held out in turn, since a session's trials share its
//! map and a shift between sessions is what a model must survive. Without a record, the logs
//! in file order are cut into `k` consecutive blocks. Each fold is held out in turn, every
//! candidate trained on the others and scored on it. The score is the
//! RMSE (both axes, as `validate` prints it) after each held-out trial's first second: the
//! second an estimated or anchored start fits itself to, so every candidate is scored on the
//! same samples. The best mean over the folds wins and is then trained on every log.

use crate::lstm::{predict_logs_in, train_model, Keep, Plan};
use anyhow::{bail, Result};
use catheter_core::log::TrialLog;
use catheter_core::surrogate::grey_box::PlayWidths;
use catheter_core::surrogate::metrics::Accuracy;
use catheter_core::surrogate::trial::{self, Context, Start};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

/// The axes of the grid; every combination is a candidate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Grid {
    /// LSTM units per layer.
    pub hidden: Vec<usize>,
    /// Whether the grey box's plays are fitted (`fit`) or left out (`none`).
    pub play: Vec<bool>,
    /// The trial's start.
    pub start: Vec<Start>,
    /// Initial learning rates.
    pub lr: Vec<f64>,
    /// Most epochs (early stopping on the training logs' own validation split as usual).
    pub epochs: Vec<usize>,
    /// Which epoch's weights are kept: the last (`last`), or the best on the one or two trials
    /// a small set holds out (`best`).
    pub keep: Vec<Keep>,
}

impl Default for Grid {
    /// The documented grid: widths 16 and 64, no play or a fitted one, the estimated or the
    /// anchored start, the stateful model's learning rate and epochs, the last epoch's weights
    /// kept: 8 candidates.
    fn default() -> Self {
        let t = catheter_train::lstm::TrainConfig::trial();
        Grid {
            hidden: vec![16, 64],
            play: vec![false, true],
            start: vec![Start::Estimate, Start::Anchored],
            lr: vec![t.lr],
            epochs: vec![t.max_epochs],
            keep: vec![Keep::Last],
        }
    }
}

/// A list of `T` after `key=`, comma separated; the error names the axis and the value.
fn axis<T>(key: &str, list: &str, parse: impl Fn(&str) -> Option<T>) -> Result<Vec<T>, String> {
    let out: Vec<T> = list
        .split(',')
        .map(|v| parse(v.trim()).ok_or_else(|| format!("--select: {key}={list}: '{}' is not a value of {key}", v.trim())))
        .collect::<Result<_, _>>()?;
    if out.is_empty() {
        return Err(format!("--select: {key} has no value"));
    }
    Ok(out)
}

impl std::str::FromStr for Grid {
    type Err = String;
    /// `default`, or `key=v,v;key=v` over `hidden`, `play` (none|fit), `start`
    /// (warmup|estimate|anchored), `lr`, `epochs` and `keep` (best|last); axes not named keep
    /// the default's.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut g = Grid::default();
        if s.trim() == "default" {
            return Ok(g);
        }
        for part in s.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, list) = part.split_once('=').ok_or_else(|| format!("--select: '{part}' is not key=values (e.g. hidden=16,64)"))?;
            match key.trim() {
                "hidden" => g.hidden = axis(key, list, |v| v.parse().ok().filter(|&h: &usize| h > 0))?,
                "play" => g.play = axis(key, list, |v| matches!(v, "none" | "fit").then_some(v == "fit"))?,
                "start" => g.start = axis(key, list, |v| v.parse().ok())?,
                "lr" => g.lr = axis(key, list, |v| v.parse().ok().filter(|&x: &f64| x > 0.0 && x.is_finite()))?,
                "epochs" => g.epochs = axis(key, list, |v| v.parse().ok().filter(|&e: &usize| e > 0))?,
                "keep" => g.keep = axis(key, list, |v| <Keep as clap::ValueEnum>::from_str(v, false).ok())?,
                other => return Err(format!("--select: unknown axis '{other}' (hidden, play, start, lr, epochs, keep)")),
            }
        }
        Ok(g)
    }
}

/// One point of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Candidate {
    /// LSTM units per layer.
    pub hidden: usize,
    /// The grey box's plays fitted.
    pub play: bool,
    /// The trial's start.
    pub start: Start,
    /// Initial learning rate.
    pub lr: f64,
    /// Most epochs.
    pub epochs: usize,
    /// Which epoch's weights are kept.
    pub keep: Keep,
}

impl Candidate {
    /// `plan` with this candidate's settings (a stateful model).
    fn plan(&self, plan: &Plan) -> Plan {
        let mut p = plan.clone();
        p.cfg.context = Context::Trial;
        p.cfg.trial_start = self.start;
        p.cfg.lr = self.lr;
        p.cfg.max_epochs = self.epochs;
        p.cfg.keep_last = self.keep == Keep::Last;
        p.net_cfg.hidden = self.hidden;
        p.play = self.play.then_some(PlayWidths::Fit);
        p
    }

    /// The flags that train it.
    fn flags(&self) -> String {
        let play = if self.play { " --play fit" } else { "" };
        let keep = if self.keep == Keep::Last { "last" } else { "best" };
        format!("--context trial --hidden {} --trial-start {} --lr {:e} --epochs {} --keep {keep}{play}", self.hidden, self.start, self.lr, self.epochs)
    }
}

/// A candidate's scores.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The candidate.
    pub candidate: Candidate,
    /// The flags that train it.
    pub flags: String,
    /// RMSE on each held-out fold after its trials' first second, mm.
    pub fold_rmse_mm: Vec<f64>,
    /// Their mean, mm.
    pub mean_rmse_mm: f64,
}

/// What `--select` did: the folds, the table and the winner.
#[derive(Clone, Debug, Serialize)]
pub struct Selection {
    /// The grid.
    pub grid: Grid,
    /// Each fold's trials (indices into the logs in file order).
    pub folds: Vec<Vec<usize>>,
    /// One row per candidate, in grid order.
    pub rows: Vec<Row>,
    /// The index of the best row (lowest mean; the first of equal ones).
    pub best: usize,
}

impl Selection {
    /// `plan` with the winner's settings.
    pub fn best_plan(&self, plan: &Plan) -> Plan {
        self.rows[self.best].candidate.plan(plan)
    }
}

/// The candidates of `grid`, in order (width outermost, then play, start, lr, epochs, keep).
pub fn candidates(grid: &Grid) -> Vec<Candidate> {
    let mut out = Vec::new();
    for &hidden in &grid.hidden {
        for &play in &grid.play {
            for &start in &grid.start {
                for &lr in &grid.lr {
                    for &epochs in &grid.epochs {
                        for &keep in &grid.keep {
                            out.push(Candidate { hidden, play, start, lr, epochs, keep });
                        }
                    }
                }
            }
        }
    }
    out
}

/// How the trials are cut into folds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Folds {
    /// One fold per session the folder's record names (else 3 blocks).
    Sessions,
    /// `k` consecutive blocks in file order.
    Blocks(usize),
}

impl std::str::FromStr for Folds {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sessions" => Ok(Folds::Sessions),
            _ => s.parse().map(Folds::Blocks).map_err(|_| format!("'{s}' is not 'sessions' or a number of folds")),
        }
    }
}

/// The trials grouped by `session` (in order of first appearance), one fold each.
pub fn session_folds(session: &[String]) -> Vec<Vec<usize>> {
    let mut names: Vec<&String> = Vec::new();
    let mut out: Vec<Vec<usize>> = Vec::new();
    for (i, s) in session.iter().enumerate() {
        match names.iter().position(|n| *n == s) {
            Some(f) => out[f].push(i),
            None => {
                names.push(s);
                out.push(vec![i]);
            }
        }
    }
    out
}

/// The folds `how` asks for over `n` trials whose sessions are `sessions` (if the record
/// names them): by session where there are at least two, else 3 blocks (or `k`); and whether
/// they are the sessions.
pub fn make_folds(how: Folds, n: usize, sessions: Option<&[String]>) -> (Vec<Vec<usize>>, bool) {
    match (how, sessions.map(session_folds)) {
        (Folds::Sessions, Some(f)) if f.len() >= 2 => (f, true),
        (Folds::Sessions, _) => (folds(n, 3.min(n)), false),
        (Folds::Blocks(k), _) => (folds(n, k), false),
    }
}

/// `n` trials cut into `k` consecutive blocks, as even as can be (the first ones one longer).
pub fn folds(n: usize, k: usize) -> Vec<Vec<usize>> {
    let (base, extra) = (n / k, n % k);
    let mut from = 0;
    (0..k)
        .map(|f| {
            let len = base + usize::from(f < extra);
            let block = (from..from + len).collect();
            from += len;
            block
        })
        .collect()
}

/// The RMSE of `model` on `logs` after each trial's first second, mm.
fn score(model: &catheter_core::surrogate::Surrogate, start: Start, logs: &[TrialLog]) -> f64 {
    let (pred, real) = predict_logs_in(model, Context::Trial, start, logs);
    let after: Vec<bool> = logs
        .iter()
        .flat_map(|l| {
            let t: Vec<f64> = l.samples.iter().map(|s| s.t_s).collect();
            let n = trial::estimate_samples(&t);
            (0..t.len()).map(move |k| k >= n)
        })
        .collect();
    let (p, r): (Vec<[f64; 2]>, Vec<[f64; 2]>) = pred.iter().zip(&real).zip(&after).filter(|(_, a)| **a).map(|((p, r), _)| (*p, *r)).unzip();
    Accuracy::of(&p, &r).rmse_mm.overall
}

/// Cross-validate every candidate of `grid` on `logs` (of `sessions`, where the record names
/// them) over the folds `how` asks for, print the table, and return it with the winner.
pub fn run(logs: &[TrialLog], sessions: Option<&[String]>, plan: &Plan, grid: &Grid, how: Folds) -> Result<Selection> {
    if let Folds::Blocks(k) = how {
        if k < 2 || k > logs.len() {
            bail!("--select needs 2 to {} folds for {} trials (--folds {k})", logs.len(), logs.len());
        }
    }
    let (blocks, by_session) = make_folds(how, logs.len(), sessions);
    let k = blocks.len();
    if k < 2 {
        bail!("--select needs at least 2 trials to cross-validate ({} here)", logs.len());
    }
    let by = if by_session { "sessions" } else { "blocks of trials" };
    // Each fold's training and held-out trials, split once for every candidate.
    let splits: Vec<(Vec<TrialLog>, Vec<TrialLog>)> = blocks
        .iter()
        .map(|held| {
            let train = (0..logs.len()).filter(|i| !held.contains(i)).map(|i| logs[i].clone()).collect();
            (train, held.iter().map(|&i| logs[i].clone()).collect())
        })
        .collect();
    if let Some(small) = blocks.iter().map(|b| logs.len() - b.len()).find(|&n| n < 2) {
        bail!("--select: a fold leaves {small} training trial(s); give fewer --folds or more trials");
    }
    let cands = candidates(grid);
    println!("--select: {} candidates x {k} folds ({by}), each trained on the other folds and scored after each held-out trial's first second", cands.len());
    let bar = ProgressBar::new((cands.len() * k) as u64)
        .with_style(ProgressStyle::with_template("select {pos}/{len} [{bar:25}] {msg} {elapsed} (about {eta} left)").expect("template").progress_chars("=> "));
    let mut rows = Vec::new();
    for c in &cands {
        let p = c.plan(plan);
        let mut fold_rmse_mm = Vec::new();
        for (train, test) in &splits {
            bar.set_message(c.flags());
            let (model, _, _) = train_model(train, &p, |_| {})?;
            fold_rmse_mm.push(score(&model, c.start, test));
            bar.inc(1);
        }
        let mean_rmse_mm = fold_rmse_mm.iter().sum::<f64>() / k as f64;
        if bar.is_hidden() {
            println!("  {mean_rmse_mm:.3} mm  {}", c.flags());
        }
        rows.push(Row { candidate: *c, flags: c.flags(), fold_rmse_mm, mean_rmse_mm });
    }
    bar.finish_and_clear();
    let best = (0..rows.len()).fold(0, |b, i| if rows[i].mean_rmse_mm < rows[b].mean_rmse_mm { i } else { b });
    print_table(&rows, best, k);
    Ok(Selection { grid: grid.clone(), folds: blocks, rows, best })
}

/// The table: one row per candidate, its folds and mean, the winner marked.
fn print_table(rows: &[Row], best: usize, k: usize) {
    let folds: String = (1..=k).map(|f| format!("  fold {f:<2}")).collect();
    println!("  mean [mm]{folds}   candidate");
    for (i, r) in rows.iter().enumerate() {
        let per: String = r.fold_rmse_mm.iter().map(|e| format!("  {e:7.3}")).collect();
        println!("{} {:7.3}{per}   {}", if i == best { "*" } else { " " }, r.mean_rmse_mm, r.flags);
    }
    println!("chosen: {} (then trained on every trial)", rows[best].flags);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_consecutive_blocks_covering_every_trial_once() {
        assert_eq!(folds(7, 3), vec![vec![0, 1, 2], vec![3, 4], vec![5, 6]]);
        assert_eq!(folds(4, 4), vec![vec![0], vec![1], vec![2], vec![3]]);
    }

    #[test]
    fn folds_follow_the_recorded_sessions_where_there_are_two_or_more() {
        let s: Vec<String> = ["a", "a", "b", "a", "c"].iter().map(|x| x.to_string()).collect();
        assert_eq!(make_folds(Folds::Sessions, 5, Some(&s)), (vec![vec![0, 1, 3], vec![2], vec![4]], true));
        let one: Vec<String> = vec!["a".into(); 4];
        assert_eq!(make_folds(Folds::Sessions, 4, Some(&one)), (folds(4, 3), false), "one session: blocks");
        assert_eq!(make_folds(Folds::Blocks(2), 5, Some(&s)), (folds(5, 2), false), "blocks when asked");
        assert_eq!("sessions".parse::<Folds>(), Ok(Folds::Sessions));
        assert_eq!("4".parse::<Folds>(), Ok(Folds::Blocks(4)));
    }

    #[test]
    fn the_grid_parses_its_axes_and_names_a_bad_value() {
        let g: Grid = "hidden=8,32; start=anchored; play=fit".parse().unwrap();
        assert_eq!((g.hidden, g.start, g.play), (vec![8, 32], vec![Start::Anchored], vec![true]));
        assert_eq!(candidates(&"default".parse().unwrap()).len(), 8);
        assert!("hidden=0".parse::<Grid>().unwrap_err().contains("'0' is not a value of hidden"));
        assert!("width=16".parse::<Grid>().unwrap_err().contains("unknown axis 'width'"));
        assert!("play=maybe".parse::<Grid>().unwrap_err().contains("'maybe'"));
    }
}
