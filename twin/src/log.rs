//! Trial logs: the paper's CSV `timestamp,Servo1,Servo2,Servo3,X,Y`.
//!
//! Seconds, degrees and millimetres, one file per trial. The reader accepts a missing header
//! and `\r\n` line ends; every malformed input is an error naming the file, the line and the
//! column, never a panic and never a silently dropped row.

use core::fmt;

use crate::rig::{SERVO1_RANGE_DEG, SERVO2_RANGE_DEG, SERVO3_RANGE_DEG};

/// The header line.
pub const HEADER: &str = "timestamp,Servo1,Servo2,Servo3,X,Y";
/// Column names, in order.
pub const COLUMNS: [&str; 6] = ["timestamp", "Servo1", "Servo2", "Servo3", "X", "Y"];

/// One row of a trial log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t_s: f64,
    /// Servo1 command, deg.
    pub servo1_deg: f64,
    /// Servo2 command, deg (Servo1 + 180 on the paper's rig).
    pub servo2_deg: f64,
    /// Servo3 command, deg.
    pub servo3_deg: f64,
    /// Tip X, mm.
    pub x_mm: f64,
    /// Tip Y, mm.
    pub y_mm: f64,
}

impl Sample {
    fn fields(&self) -> [f64; 6] {
        [self.t_s, self.servo1_deg, self.servo2_deg, self.servo3_deg, self.x_mm, self.y_mm]
    }
}

impl Sample {
    /// The row of the paper's CSV ([`HEADER`]), without its newline: times to 1 ms, angles to
    /// 0.001 deg, the tip to 0.1 um.
    pub fn csv_row(&self) -> String {
        format!("{:.3},{:.3},{:.3},{:.3},{:.4},{:.4}", self.t_s, self.servo1_deg, self.servo2_deg, self.servo3_deg, self.x_mm, self.y_mm)
    }
}

/// Why `--servo-ranges` could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RangesError {
    /// Not three ranges.
    #[error("'{text}': expected three ranges LO:HI,LO:HI,LO:HI (Servo1, Servo2, Servo3, deg), found {found}")]
    Count {
        /// The text as given.
        text: String,
        /// How many comma-separated parts it has.
        found: usize,
    },
    /// One servo's range.
    #[error("Servo{servo}'s range '{range}': {why}")]
    Range {
        /// 1, 2 or 3.
        servo: usize,
        /// The range as written.
        range: String,
        /// What is wrong with it.
        why: RangeFault,
    },
}

/// What is wrong with one servo's `LO:HI`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RangeFault {
    /// No colon.
    #[error("expected LO:HI")]
    NotLoHi,
    /// An end that is not a finite number.
    #[error("'{value}' is not a finite number")]
    NotANumber {
        /// The end as written.
        value: String,
    },
    /// `LO >= HI`.
    #[error("the lower end must be below the upper")]
    Reversed,
}

/// The ranges a log's servo columns must lie in, deg: the paper's rig's by default, another
/// rig's when its logs are trained on (`catheter train lstm --servo-ranges`). A trained model
/// keeps them as its input scaling, so its logs are checked against the same ranges.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ServoRanges {
    /// Lower ends, Servo1, Servo2, Servo3, deg.
    pub min_deg: [f64; 3],
    /// Upper ends, deg.
    pub max_deg: [f64; 3],
}

impl ServoRanges {
    /// The paper's rig: Servo1 [-175, 85], Servo2 [5, 265], Servo3 [0, 88] deg.
    pub const RIG: ServoRanges = ServoRanges {
        min_deg: [SERVO1_RANGE_DEG.0, SERVO2_RANGE_DEG.0, SERVO3_RANGE_DEG.0],
        max_deg: [SERVO1_RANGE_DEG.1, SERVO2_RANGE_DEG.1, SERVO3_RANGE_DEG.1],
    };

    /// Whether these are the paper's rig's.
    pub fn is_rig(&self) -> bool {
        *self == ServoRanges::RIG
    }

    /// `LO:HI,LO:HI,LO:HI` (Servo1, Servo2, Servo3, deg), each `LO < HI`.
    pub fn parse(s: &str) -> Result<ServoRanges, RangesError> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(RangesError::Count { text: s.into(), found: parts.len() });
        }
        let mut r = ServoRanges { min_deg: [0.0; 3], max_deg: [0.0; 3] };
        for (i, p) in parts.iter().enumerate() {
            let servo = i + 1;
            let bad = |why: RangeFault| RangesError::Range { servo, range: p.to_string(), why };
            let (lo, hi) = p.split_once(':').ok_or_else(|| bad(RangeFault::NotLoHi))?;
            let num = |v: &str| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(RangeFault::NotANumber { value: v.into() }));
            let (lo, hi) = (num(lo)?, num(hi)?);
            if lo >= hi {
                return Err(bad(RangeFault::Reversed));
            }
            r.min_deg[i] = lo;
            r.max_deg[i] = hi;
        }
        Ok(r)
    }
}

impl Default for ServoRanges {
    fn default() -> Self {
        ServoRanges::RIG
    }
}

impl fmt::Display for ServoRanges {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = |i: usize| format!("{}:{}", self.min_deg[i], self.max_deg[i]);
        write!(f, "{},{},{}", r(0), r(1), r(2))
    }
}

/// One trial: its samples in time order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrialLog {
    /// The rows.
    pub samples: Vec<Sample>,
}

/// A malformed log: where, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogError {
    /// File name as given to the reader.
    pub file: String,
    /// 1-based line number.
    pub line: usize,
    /// 1-based column number in the file, where one column is at fault.
    pub column: Option<usize>,
    /// The file's name for that column, where its header renames or reorders them.
    pub column_name: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.column {
            Some(c) => {
                let name = self.column_name.as_deref().unwrap_or(COLUMNS[(c - 1).min(5)]);
                write!(f, "{}:{}: column {} ({}): {}", self.file, self.line, c, name, self.message)
            }
            None => write!(f, "{}:{}: {}", self.file, self.line, self.message),
        }
    }
}

impl std::error::Error for LogError {}

impl TrialLog {
    /// The CSV text, header included: timestamps in ms, angles to 1e-3 deg, positions to 1e-4 mm.
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(48 * (self.samples.len() + 1));
        s.push_str(HEADER);
        s.push('\n');
        for r in &self.samples {
            s.push_str(&r.csv_row());
            s.push('\n');
        }
        s
    }

    /// Duration from the first to the last sample, s.
    pub fn duration_s(&self) -> f64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        }
    }

    /// A 64-bit FNV-1a fingerprint of every number's bits: equal iff the runs are identical.
    pub fn fingerprint(&self) -> u64 {
        let mut h = Fingerprint::new();
        for r in &self.samples {
            for v in r.fields() {
                h.add_f64(v);
            }
        }
        h.finish()
    }

    /// Parse the CSV text of one trial of the paper's rig. `file` names it in errors. A
    /// leading UTF-8 byte-order mark (as spreadsheet exports write) is skipped; a header may
    /// name the columns in another order or by another common name ([`column_of`]).
    pub fn parse(file: &str, text: &str) -> Result<TrialLog, LogError> {
        TrialLog::parse_in(file, text, &ServoRanges::RIG)
    }

    /// [`TrialLog::parse`] for a rig whose servos span `ranges`. Every row needs its
    /// position: a dropped frame is an error here (training needs every position), and read
    /// by [`TrialLog::parse_lenient`].
    pub fn parse_in(file: &str, text: &str, ranges: &ServoRanges) -> Result<TrialLog, LogError> {
        let (log, notes) = TrialLog::parse_lenient(file, text, ranges)?;
        if let Some(&(line, column)) = notes.dropped.first() {
            return Err(LogError {
                file: file.to_string(),
                line,
                column: Some(column),
                column_name: notes.columns.as_ref().map(|c| c[column - 1].clone()),
                message: "no position (a frame the tracker dropped): `catheter check` and `catheter diagnose` read such logs, training and validation need every position".into(),
            });
        }
        Ok(log)
    }

    /// [`TrialLog::parse_in`] that also reads rows without a position (X or Y empty or NaN:
    /// a frame the tracker dropped), as a real rig's tracker writes them: such a sample has
    /// NaN for X and Y, and the notes list where they were.
    pub fn parse_lenient(file: &str, text: &str, ranges: &ServoRanges) -> Result<(TrialLog, ReadNotes), LogError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut notes = ReadNotes::default();
        let err = |line: usize, column: Option<usize>, names: &Option<Vec<String>>, message: String| LogError {
            file: file.to_string(),
            line,
            column,
            column_name: column.and_then(|c| names.as_ref().map(|n| n[c - 1].clone())),
            message,
        };
        if text.trim().is_empty() {
            return Err(err(1, None, &None, "empty file: no header and no samples".into()));
        }
        let ends_with_newline = text.ends_with('\n');
        let lines: Vec<&str> = text.split('\n').collect();
        // A final "" after the last '\n' is not a line.
        let n_lines = if ends_with_newline { lines.len() - 1 } else { lines.len() };
        let mut samples: Vec<Sample> = Vec::new();
        // Where each of the paper's columns is in the file (its header may reorder them).
        let mut order: [usize; 6] = [0, 1, 2, 3, 4, 5];
        for (idx, raw) in lines[..n_lines].iter().enumerate() {
            let line_no = idx + 1;
            let line = raw.strip_suffix('\r').unwrap_or(raw);
            let last = idx + 1 == n_lines;
            if line.trim().is_empty() {
                if last {
                    continue;
                }
                return Err(err(line_no, None, &notes.columns, "blank line inside the log".into()));
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if idx == 0 && fields[0].parse::<f64>().is_err() {
                let names = Some(fields.iter().map(|f| f.to_string()).collect());
                order = header_order(&fields).map_err(|(c, m)| err(line_no, c, &names, m))?;
                if fields.iter().zip(COLUMNS).any(|(a, b)| !a.eq_ignore_ascii_case(b)) {
                    notes.columns = Some(fields.iter().map(|f| f.to_string()).collect());
                }
                continue;
            }
            if fields.len() != 6 {
                let msg = if last && !ends_with_newline && fields.len() < 6 {
                    format!("truncated last line: {} of 6 columns and no line end (was the file cut off?)", fields.len())
                } else {
                    format!("expected 6 columns ({HEADER}), found {}", fields.len())
                };
                return Err(err(line_no, None, &notes.columns, msg));
            }
            let mut v = [0.0f64; 6];
            let mut dropped = None;
            for (c, &at) in order.iter().enumerate() {
                let f = fields[at];
                let col = Some(at + 1);
                let position = c >= 4;
                if f.is_empty() || (position && f.eq_ignore_ascii_case("nan")) {
                    if position {
                        dropped = dropped.or(Some(at + 1));
                        v[c] = f64::NAN;
                        continue;
                    }
                    return Err(err(line_no, col, &notes.columns, "empty field".into()));
                }
                let x: f64 = f.parse().map_err(|_| err(line_no, col, &notes.columns, format!("'{f}' is not a number")))?;
                if x.is_nan() {
                    return Err(err(line_no, col, &notes.columns, "NaN is not a valid value".into()));
                }
                if x.is_infinite() {
                    return Err(err(line_no, col, &notes.columns, format!("'{f}' is infinite")));
                }
                v[c] = x;
            }
            if let Some(c) = dropped {
                v[4] = f64::NAN;
                v[5] = f64::NAN;
                notes.dropped.push((line_no, c));
            }
            let s = Sample { t_s: v[0], servo1_deg: v[1], servo2_deg: v[2], servo3_deg: v[3], x_mm: v[4], y_mm: v[5] };
            if let Some(prev) = samples.last() {
                if s.t_s <= prev.t_s {
                    let how = if s.t_s < prev.t_s { "goes backwards" } else { "repeats" };
                    let msg = format!("timestamp {} {how}: the previous row has {}", fields[order[0]], prev.t_s);
                    return Err(err(line_no, Some(order[0] + 1), &notes.columns, msg));
                }
            }
            for (c, val) in [s.servo1_deg, s.servo2_deg, s.servo3_deg].into_iter().enumerate() {
                let (lo, hi) = (ranges.min_deg[c], ranges.max_deg[c]);
                if val < lo || val > hi {
                    return Err(err(line_no, Some(order[c + 1] + 1), &notes.columns, format!("{val} deg is outside the servo's range [{lo}, {hi}]")));
                }
            }
            samples.push(s);
        }
        if samples.is_empty() {
            return Err(err(n_lines.max(1), None, &notes.columns, "no samples after the header".into()));
        }
        Ok((TrialLog { samples }, notes))
    }
}

/// What [`TrialLog::parse_lenient`] read that the paper's format does not have.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReadNotes {
    /// (line, column) of every row without a position: a frame the tracker dropped.
    pub dropped: Vec<(usize, usize)>,
    /// The header's names, in the file's order, where they differ from [`HEADER`].
    pub columns: Option<Vec<String>>,
}

/// Which of the paper's columns ([`COLUMNS`]) a header name means: case, spaces,
/// underscores and a unit (`_mm`, `[deg]`, `(s)`) aside, `timestamp`, `time` or `t`;
/// `servo1` or `s1` (and 2, 3); `x`, `tip_x`; `y`, `tip_y`.
pub fn column_of(name: &str) -> Option<usize> {
    let mut n: String = name.to_ascii_lowercase().chars().filter(|c| !matches!(c, ' ' | '_' | '-' | '"')).collect();
    for unit in ["[mm]", "(mm)", "[deg]", "(deg)", "[s]", "(s)", "mm", "deg"] {
        if let Some(stem) = n.strip_suffix(unit).filter(|s| !s.is_empty()) {
            n = stem.to_string();
            break;
        }
    }
    Some(match n.as_str() {
        "timestamp" | "time" | "t" | "ts" | "times" | "timestamps" => 0,
        "servo1" | "s1" => 1,
        "servo2" | "s2" => 2,
        "servo3" | "s3" => 3,
        "x" | "tipx" => 4,
        "y" | "tipy" => 5,
        _ => return None,
    })
}

/// The file column of each of the paper's columns, from a header line's `fields`; or the
/// (file column, message) of what is wrong with it.
fn header_order(fields: &[&str]) -> Result<[usize; 6], (Option<usize>, String)> {
    let mut order = [usize::MAX; 6];
    for (at, f) in fields.iter().enumerate() {
        let Some(c) = column_of(f) else {
            return Err((Some(at + 1), format!("unknown column '{f}' in the header (the log's columns: {HEADER}, in any order)")));
        };
        if order[c] != usize::MAX {
            return Err((Some(at + 1), format!("'{f}' names {} again (column {} is {})", COLUMNS[c], order[c] + 1, fields[order[c]])));
        }
        order[c] = at;
    }
    if let Some(c) = order.iter().position(|&o| o == usize::MAX) {
        return Err((None, format!("the header has no {} column (the log's columns: {HEADER}, in any order)", COLUMNS[c])));
    }
    Ok(order)
}

/// FNV-1a over 64-bit words: a portable fingerprint of a run.
#[derive(Clone, Copy, Debug)]
pub struct Fingerprint(u64);

impl Default for Fingerprint {
    fn default() -> Self {
        Fingerprint::new()
    }
}

impl Fingerprint {
    /// The empty fingerprint.
    pub fn new() -> Self {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }
    /// Mix in the bits of one number.
    pub fn add_f64(&mut self, v: f64) {
        for b in v.to_bits().to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    /// The value.
    pub fn finish(self) -> u64 {
        self.0
    }
}

/// Statistics of a set of trial logs, as `catheter check` prints them.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Number of trials.
    pub trials: usize,
    /// Number of samples.
    pub samples: usize,
    /// Sum of the trials' durations, s.
    pub total_duration_s: f64,
    /// Shortest and longest trial, s.
    pub trial_duration_s: (f64, f64),
    /// [min, max] of Servo1, Servo2, Servo3 (deg), X and Y (mm).
    pub ranges: [(f64, f64); 5],
    /// Sampling interval: mean, standard deviation, min, max (s).
    pub interval_s: (f64, f64, f64, f64),
    /// Largest change between two rows of Servo1, Servo2, Servo3 (deg).
    pub max_step_deg: [f64; 3],
    /// Rows where Servo2 differs from Servo1 + 180 by more than 0.5 deg.
    pub uncoupled_rows: usize,
    /// Rows without a position (X, Y NaN: frames the tracker dropped).
    pub dropped_frames: usize,
    /// Gaps: intervals over [`GAP_FACTOR`] times the median interval (rows absent).
    pub gaps: usize,
}

/// An interval over this many median intervals is a gap: rows the log does not have.
pub const GAP_FACTOR: f64 = 1.5;

/// The median of the sampling intervals of `times` (one slice per trial), s; `None` without
/// two samples in any trial.
pub fn median_interval_s<'a>(times: impl IntoIterator<Item = &'a [f64]>) -> Option<f64> {
    let mut dts: Vec<f64> = times.into_iter().flat_map(|t| t.windows(2).map(|w| w[1] - w[0])).collect();
    if dts.is_empty() {
        return None;
    }
    dts.sort_by(f64::total_cmp);
    Some(dts[dts.len() / 2])
}

impl Summary {
    /// Summarise `logs`.
    pub fn of(logs: &[TrialLog]) -> Summary {
        let mut s = Summary { trials: logs.len(), ..Default::default() };
        s.ranges = [(f64::INFINITY, f64::NEG_INFINITY); 5];
        s.trial_duration_s = (f64::INFINITY, 0.0);
        let (mut n_dt, mut sum_dt, mut sum_dt2) = (0usize, 0.0, 0.0);
        let (mut min_dt, mut max_dt) = (f64::INFINITY, 0.0f64);
        for log in logs {
            let d = log.duration_s();
            s.total_duration_s += d;
            s.trial_duration_s = (s.trial_duration_s.0.min(d), s.trial_duration_s.1.max(d));
            s.samples += log.samples.len();
            for (i, r) in log.samples.iter().enumerate() {
                let v = [r.servo1_deg, r.servo2_deg, r.servo3_deg, r.x_mm, r.y_mm];
                for (range, x) in s.ranges.iter_mut().zip(v) {
                    *range = (range.0.min(x), range.1.max(x));
                }
                if (r.servo2_deg - r.servo1_deg - 180.0).abs() > 0.5 {
                    s.uncoupled_rows += 1;
                }
                if r.x_mm.is_nan() || r.y_mm.is_nan() {
                    s.dropped_frames += 1;
                }
                if i > 0 {
                    let p = &log.samples[i - 1];
                    let dt = r.t_s - p.t_s;
                    n_dt += 1;
                    sum_dt += dt;
                    sum_dt2 += dt * dt;
                    min_dt = min_dt.min(dt);
                    max_dt = max_dt.max(dt);
                    let steps = [r.servo1_deg - p.servo1_deg, r.servo2_deg - p.servo2_deg, r.servo3_deg - p.servo3_deg];
                    for (m, d) in s.max_step_deg.iter_mut().zip(steps) {
                        *m = m.max(d.abs());
                    }
                }
            }
        }
        let times: Vec<Vec<f64>> = logs.iter().map(|l| l.samples.iter().map(|r| r.t_s).collect()).collect();
        if let Some(median) = median_interval_s(times.iter().map(Vec::as_slice)) {
            s.gaps = times.iter().flat_map(|t| t.windows(2)).filter(|w| w[1] - w[0] > GAP_FACTOR * median).count();
        }
        if n_dt > 0 {
            let mean = sum_dt / n_dt as f64;
            let var = (sum_dt2 / n_dt as f64 - mean * mean).max(0.0);
            s.interval_s = (mean, libm::sqrt(var), min_dt, max_dt);
        }
        if s.samples == 0 {
            s.ranges = [(0.0, 0.0); 5];
            s.trial_duration_s = (0.0, 0.0);
        }
        s
    }
}
