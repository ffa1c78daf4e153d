//! The surrogate's shadow in the page: the model set's surrogate fed the rows of the session
//! as they are recorded, its predicted tip beside the real one, and the gap between them
//! (`catheter_core::surrogate::shadow`). No DOM here: the store feeds it, the components draw
//! it.
//!
//! On the rig the rows are those of the trial files, as the files hold them: the bridge's
//! `rows` messages (the lines its recorder writes), read as `catheter validate` reads a file.
//! So the shadow of a session is `catheter validate` of its recording, and a diagnosis of its
//! rows is `catheter diagnose` of the same files. On the twin each step is a row: the command
//! held and the tip observed at the step's end.

use std::collections::BTreeMap;

use catheter_core::diagnose::MIN_TRIALS;
use catheter_core::log::{Sample, TrialLog, HEADER};
use catheter_core::runner::{Models, Runner};
use catheter_core::surrogate::calibration::Calibration;
use catheter_core::surrogate::shadow::Shadows;
use catheter_core::surrogate::WINDOW;
use catheter_wire::RecordedRows;

/// Where the shadow's rows come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fed {
    /// The bridge's recorder.
    Rig,
    /// The page's own run on the twin.
    Twin,
    /// A recording replayed in the page (`crate::replay`).
    Recording,
}

/// The session's shadow.
#[derive(Clone, Debug)]
pub struct Shadow {
    /// The shadows of each trial, by file name.
    pub shadows: Shadows,
    /// Rows of the bridge's that did not come (a gap in a file's `rows`).
    pub missed: u64,
    /// A line that could not be read, named.
    pub error: Option<String>,
    /// The trial last fed.
    pub current: Option<String>,
    /// Where its rows come from.
    pub fed: Option<Fed>,
    /// The shadow with a diagnosis's verdict in place, and the operators' names, fed the same
    /// rows from the start.
    pub calibrated: Option<(Shadows, Vec<String>)>,
    /// The gap's sums over the rows whose predictions are final: by cell of the workspace
    /// ([`GapCell`]), over all of them, and how many of each trial's rows they hold (kept as
    /// rows come, so that a redraw reads them without going over every row).
    cells: BTreeMap<(i64, i64), (f64, usize)>,
    sum_sq_mm2: f64,
    summed: usize,
    summed_of: BTreeMap<String, usize>,
    /// A twin run's trial: its number, and the steps of the run already fed.
    twin_trial: u32,
    twin_fed: usize,
}

/// One line of trial `file`, read as `catheter validate` reads the file.
fn read_line(file: &str, line: &str) -> Result<TrialLog, catheter_core::log::LogError> {
    TrialLog::parse(file, &format!("{HEADER}\n{line}\n"))
}

/// Trial `name`'s shadow in `s`.
fn trial_of<'a>(s: &'a Shadows, name: &str) -> Option<&'a catheter_core::surrogate::shadow::Shadow> {
    s.trials.iter().find(|(n, _)| n == name).map(|(_, t)| t)
}

/// The current trial (see [`Shadow::current`]).
pub struct Current<'a> {
    /// Its shadow.
    pub shadow: &'a catheter_core::surrogate::shadow::Shadow,
    /// Its shadow with a diagnosis's verdict in place.
    pub calibrated: Option<&'a catheter_core::surrogate::shadow::Shadow>,
}

impl Current<'_> {
    /// Row `k`'s time since the trial's first row, s.
    pub fn t_s(&self, k: usize) -> f64 {
        let t = self.shadow.t_s();
        t[k] - t[0]
    }
}

/// Rows a trial needs for the diagnosis (two of the model's windows).
pub const TRIAL_ROWS: usize = 2 * WINDOW;

impl Shadow {
    /// An empty shadow of `models`' surrogate.
    pub fn new(models: &Models) -> Shadow {
        Shadow {
            shadows: models.shadows(),
            missed: 0,
            error: None,
            current: None,
            fed: None,
            calibrated: None,
            cells: BTreeMap::new(),
            sum_sq_mm2: 0.0,
            summed: 0,
            summed_of: BTreeMap::new(),
            twin_trial: 0,
            twin_fed: 0,
        }
    }

    /// Put `c`'s operators around the surrogate in a second shadow, fed every row so far and
    /// each one after (an empty chain takes it away).
    pub fn calibrate(&mut self, models: &Models, c: &Calibration) {
        if c.is_empty() {
            self.calibrated = None;
            return;
        }
        let mut s = models.shadows_within(c);
        for (file, t) in &self.shadows.trials {
            for k in 0..t.len() {
                s.push(file, &t.row(k));
            }
        }
        self.calibrated = Some((s, c.names.clone()));
    }

    /// Rows over the session.
    pub fn rows(&self) -> usize {
        self.shadows.rows()
    }

    /// Trials over the session.
    pub fn trials(&self) -> usize {
        self.shadows.trials.len()
    }

    /// One row of trial `file`.
    fn push_sample(&mut self, file: &str, s: Sample) {
        self.shadows.push(file, &s);
        if let Some((c, _)) = &mut self.calibrated {
            c.push(file, &s);
        }
        if self.current.as_deref() != Some(file) {
            self.current = Some(file.to_string());
        }
        self.sum_settled(file);
    }

    /// Add trial `file`'s rows whose predictions are now final to the gap's sums.
    fn sum_settled(&mut self, file: &str) {
        let Some((_, sh)) = self.shadows.trials.iter().find(|(n, _)| n == file) else { return };
        let done = self.summed_of.entry(file.to_string()).or_default();
        for k in *done..sh.settled() {
            let Some(g) = sh.gap_mm(k) else { continue };
            let r = sh.logged_mm()[k];
            let c = self.cells.entry((libm::floor(r[0] / CELL_MM) as i64, libm::floor(r[1] / CELL_MM) as i64)).or_default();
            c.0 += g * g;
            c.1 += 1;
            self.sum_sq_mm2 += g * g;
            self.summed += 1;
        }
        *done = sh.settled().max(*done);
    }

    /// The RMSE of the gap over the rows whose predictions are final, mm (`None` before one).
    pub fn rmse_mm(&self) -> Option<f64> {
        (self.summed > 0).then(|| libm::sqrt(self.sum_sq_mm2 / self.summed as f64))
    }

    /// A row of a recording's trial `file`, replayed.
    pub fn on_row(&mut self, file: &str, s: Sample) {
        self.fed = Some(Fed::Recording);
        self.push_sample(file, s);
    }

    /// The bridge's rows of a trial file.
    pub fn on_rows(&mut self, r: RecordedRows) {
        if matches!(self.fed, Some(Fed::Twin | Fed::Recording)) {
            return;
        }
        self.fed = Some(Fed::Rig);
        let have = trial_of(&self.shadows, &r.file).map_or(0, |t| t.len()) as u64;
        if r.first > have {
            self.missed += r.first - have;
        }
        let skip = have.saturating_sub(r.first) as usize;
        for line in r.lines.iter().skip(skip) {
            match read_line(&r.file, line) {
                Ok(log) => log.samples.into_iter().for_each(|s| self.push_sample(&r.file, s)),
                Err(e) => self.error = Some(format!("a row of {} could not be read: {e}", r.file)),
            }
        }
    }

    /// A new run on the twin: its steps are the next trial.
    pub fn next_twin_trial(&mut self) {
        if self.twin_fed > 0 {
            self.twin_trial += 1;
        }
        self.twin_fed = 0;
    }

    /// The steps of `run` (on the twin) not yet fed, each as a row: the command held and the
    /// tip observed at the step's end, 100 ms apart.
    pub fn sync_twin(&mut self, run: &Runner) {
        if matches!(self.fed, Some(Fed::Rig | Fed::Recording)) {
            return;
        }
        let t = run.trace();
        let n = t.observed_mm.len();
        if n <= self.twin_fed {
            return;
        }
        self.fed = Some(Fed::Twin);
        let file = format!("twin-{:03}.csv", self.twin_trial + 1);
        for k in self.twin_fed..n {
            let [s1, s3] = t.command_deg[k];
            let [x, y] = t.observed_mm[k];
            let s = Sample { t_s: k as f64 * catheter_core::rig::PERIOD_S, servo1_deg: s1, servo2_deg: s1 + 180.0, servo3_deg: s3, x_mm: x, y_mm: y };
            self.push_sample(&file, s);
        }
        self.twin_fed = n;
    }

    /// The current trial: its rows, and its shadow (and the calibrated shadow's, if any), to
    /// read by index (a redraw reads the points it draws, not every row).
    pub fn current(&self) -> Option<Current<'_>> {
        let name = self.current.as_ref()?;
        Some(Current { shadow: trial_of(&self.shadows, name)?, calibrated: self.calibrated.as_ref().and_then(|(c, _)| trial_of(c, name)) })
    }

    /// Why the session cannot be diagnosed yet, or `None` once it can: at least
    /// [`MIN_TRIALS`] trials of [`TRIAL_ROWS`] rows (shorter ones are left out).
    pub fn not_ready(&self) -> Option<String> {
        let long = self.shadows.trials.iter().filter(|(_, t)| t.len() >= TRIAL_ROWS).count();
        (long < MIN_TRIALS).then(|| {
            format!("{long} of the {MIN_TRIALS} trials of {TRIAL_ROWS} rows or more a diagnosis needs: run the controller again (each run is a trial)")
        })
    }

    /// The trials long enough for the diagnosis, as their files: (name, CSV text; a row read
    /// from a file's line writes back that line).
    pub fn trial_files(&self) -> Vec<(String, String)> {
        self.shadows
            .trials
            .iter()
            .filter(|(_, t)| t.len() >= TRIAL_ROWS)
            .map(|(n, t)| {
                let mut text = format!("{HEADER}\n");
                for k in 0..t.len() {
                    text.push_str(&t.row(k).csv_row());
                    text.push('\n');
                }
                (n.clone(), text)
            })
            .collect()
    }
}

/// A cell of the workspace and the gap there: its lower-left corner (mm), the RMSE of the gap
/// of the rows whose logged tip lies in it (mm), and how many.
pub type GapCell = ([f64; 2], f64, usize);

/// The side of a [`GapCell`], mm.
pub const CELL_MM: f64 = 5.0;

/// Rows a cell needs before its gap is shown.
const CELL_ROWS: usize = 5;

impl Shadow {
    /// The gap by cell of the workspace over every trial (cells of [`CELL_ROWS`] rows or more):
    /// where the surrogate misses most, as the diagnosis breaks the gap down by region.
    pub fn gap_cells(&self) -> Vec<GapCell> {
        self.cells
            .iter()
            .filter(|(_, (_, n))| *n >= CELL_ROWS)
            .map(|(&(i, j), &(sum, n))| ([i as f64 * CELL_MM, j as f64 * CELL_MM], libm::sqrt(sum / n as f64), n))
            .collect()
    }
}
