//! The surrogate's shadow in the page: the model set's surrogate fed the rows of the session
//! as they are recorded, its predicted tip beside the real one, and the gap between them
//! (`catheter_core::surrogate::shadow`). No DOM here: the store feeds it, the components draw
//! it.
//!
//! The rows are those of the trial files, as the files hold them: on the rig, the bridge's
//! `rows` messages (the lines its recorder writes); on the twin, each step's command and
//! observed tip written as a file's line and read back. So the shadow of a session is
//! `catheter validate` of its recording, and a diagnosis of its rows is `catheter diagnose` of
//! the same files.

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
}

/// The session's shadow.
#[derive(Clone, Debug)]
pub struct Shadow {
    /// The shadows of each trial, by file name.
    pub shadows: Shadows,
    /// Each trial's lines, as its file holds them, by file name.
    pub lines: BTreeMap<String, Vec<String>>,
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
    /// A twin run's trial: its number, and the steps of the run already fed.
    twin_trial: u32,
    twin_fed: usize,
}

/// One line of trial `file`, read as `catheter validate` reads the file.
fn read_line(file: &str, line: &str) -> Result<TrialLog, catheter_core::log::LogError> {
    TrialLog::parse(file, &format!("{HEADER}\n{line}\n"))
}

/// A row as the charts draw it: (time since the trial's first row s, logged tip mm, predicted
/// tip mm).
pub type Row = (f64, [f64; 2], [f64; 2]);

/// Rows a trial needs for the diagnosis (two of the model's windows).
pub const TRIAL_ROWS: usize = 2 * WINDOW;

impl Shadow {
    /// An empty shadow of `models`' surrogate.
    pub fn new(models: &Models) -> Shadow {
        Shadow {
            shadows: models.shadows(),
            lines: BTreeMap::new(),
            missed: 0,
            error: None,
            current: None,
            fed: None,
            calibrated: None,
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
        for (file, lines) in &self.lines {
            for log in lines.iter().filter_map(|l| read_line(file, l).ok()) {
                for row in &log.samples {
                    s.push(file, row);
                }
            }
        }
        self.calibrated = Some((s, c.names.clone()));
    }

    /// Rows over the session.
    pub fn rows(&self) -> usize {
        self.shadows.rows()
    }

    /// One line of trial `file`, read as the file is read.
    fn push_line(&mut self, file: &str, line: String) {
        match read_line(file, &line) {
            Ok(log) => {
                for s in &log.samples {
                    self.shadows.push(file, s);
                    if let Some((c, _)) = &mut self.calibrated {
                        c.push(file, s);
                    }
                }
                self.lines.entry(file.to_string()).or_default().push(line);
                self.current = Some(file.to_string());
            }
            Err(e) => self.error = Some(format!("a row of {file} could not be read: {e}")),
        }
    }

    /// The bridge's rows of a trial file.
    pub fn on_rows(&mut self, r: RecordedRows) {
        if self.fed == Some(Fed::Twin) {
            return;
        }
        self.fed = Some(Fed::Rig);
        let have = self.lines.get(&r.file).map_or(0, Vec::len) as u64;
        if r.first > have {
            self.missed += r.first - have;
        }
        let skip = have.saturating_sub(r.first) as usize;
        for line in r.lines.into_iter().skip(skip) {
            self.push_line(&r.file.clone(), line);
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
        if self.fed == Some(Fed::Rig) {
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
            self.push_line(&file, s.csv_row());
        }
        self.twin_fed = n;
    }

    /// The current trial's rows: (time since its first row s, logged tip mm, predicted tip mm).
    pub fn current_rows(&self) -> Vec<Row> {
        self.rows_of(&self.shadows)
    }

    /// [`Shadow::current_rows`] of the calibrated shadow, if there is one.
    pub fn current_calibrated_rows(&self) -> Option<Vec<Row>> {
        self.calibrated.as_ref().map(|(c, _)| self.rows_of(c))
    }

    fn rows_of(&self, shadows: &Shadows) -> Vec<Row> {
        let Some(name) = &self.current else { return Vec::new() };
        let Some((_, s)) = shadows.trials.iter().find(|(n, _)| n == name) else { return Vec::new() };
        let lines = self.lines.get(name).map(Vec::as_slice).unwrap_or_default();
        let t: Vec<f64> = lines.iter().map(|l| l.split(',').next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN)).collect();
        let t0 = t.first().copied().unwrap_or(0.0);
        s.logged_mm().iter().zip(s.predicted_mm()).zip(t).map(|((r, p), t)| (t - t0, *r, *p)).collect()
    }

    /// Why the session cannot be diagnosed yet, or `None` once it can: at least
    /// [`MIN_TRIALS`] trials of [`TRIAL_ROWS`] rows (shorter ones are left out).
    pub fn not_ready(&self) -> Option<String> {
        let long = self.lines.values().filter(|l| l.len() >= TRIAL_ROWS).count();
        (long < MIN_TRIALS).then(|| {
            format!("{long} of the {MIN_TRIALS} trials of {TRIAL_ROWS} rows or more a diagnosis needs: run the controller again (each run is a trial)")
        })
    }

    /// The trials long enough for the diagnosis, as their files: (name, CSV text).
    pub fn trial_files(&self) -> Vec<(String, String)> {
        self.lines
            .iter()
            .filter(|(_, l)| l.len() >= TRIAL_ROWS)
            .map(|(n, l)| {
                let mut text = format!("{HEADER}\n");
                for line in l {
                    text.push_str(line);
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
        let mut cells: BTreeMap<(i64, i64), (f64, usize)> = BTreeMap::new();
        for (_, s) in &self.shadows.trials {
            for (k, r) in s.logged_mm().iter().enumerate() {
                let Some(g) = s.gap_mm(k) else { continue };
                let key = (libm::floor(r[0] / CELL_MM) as i64, libm::floor(r[1] / CELL_MM) as i64);
                let c = cells.entry(key).or_default();
                c.0 += g * g;
                c.1 += 1;
            }
        }
        cells
            .into_iter()
            .filter(|(_, (_, n))| *n >= CELL_ROWS)
            .map(|((i, j), (sum, n))| ([i as f64 * CELL_MM, j as f64 * CELL_MM], libm::sqrt(sum / n as f64), n))
            .collect()
    }
}
