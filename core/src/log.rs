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
    /// The paper's rig (DESIGN.md): Servo1 [-175, 85], Servo2 [5, 265], Servo3 [0, 88] deg.
    pub const RIG: ServoRanges = ServoRanges {
        min_deg: [SERVO1_RANGE_DEG.0, SERVO2_RANGE_DEG.0, SERVO3_RANGE_DEG.0],
        max_deg: [SERVO1_RANGE_DEG.1, SERVO2_RANGE_DEG.1, SERVO3_RANGE_DEG.1],
    };

    /// Whether these are the paper's rig's.
    pub fn is_rig(&self) -> bool {
        *self == ServoRanges::RIG
    }

    /// `LO:HI,LO:HI,LO:HI` (Servo1, Servo2, Servo3, deg), each `LO < HI`.
    pub fn parse(s: &str) -> Result<ServoRanges, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(format!("'{s}': expected three ranges LO:HI,LO:HI,LO:HI (Servo1, Servo2, Servo3, deg), found {}", parts.len()));
        }
        let mut r = ServoRanges { min_deg: [0.0; 3], max_deg: [0.0; 3] };
        for (i, p) in parts.iter().enumerate() {
            let servo = i + 1;
            let (lo, hi) = p.split_once(':').ok_or_else(|| format!("Servo{servo}'s range '{p}': expected LO:HI"))?;
            let num = |v: &str| {
                v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("Servo{servo}'s range '{p}': '{v}' is not a finite number"))
            };
            let (lo, hi) = (num(lo)?, num(hi)?);
            if lo >= hi {
                return Err(format!("Servo{servo}'s range '{p}': the lower end must be below the upper"));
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
    /// 1-based column number, where one column is at fault.
    pub column: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.column {
            Some(c) => write!(f, "{}:{}: column {} ({}): {}", self.file, self.line, c, COLUMNS[c - 1], self.message),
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
    /// leading UTF-8 byte-order mark (as spreadsheet exports write) is skipped.
    pub fn parse(file: &str, text: &str) -> Result<TrialLog, LogError> {
        TrialLog::parse_in(file, text, &ServoRanges::RIG)
    }

    /// [`TrialLog::parse`] for a rig whose servos span `ranges`.
    pub fn parse_in(file: &str, text: &str, ranges: &ServoRanges) -> Result<TrialLog, LogError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let err = |line: usize, column: Option<usize>, message: String| LogError { file: file.to_string(), line, column, message };
        if text.trim().is_empty() {
            return Err(err(1, None, "empty file: no header and no samples".into()));
        }
        let ends_with_newline = text.ends_with('\n');
        let lines: Vec<&str> = text.split('\n').collect();
        // A final "" after the last '\n' is not a line.
        let n_lines = if ends_with_newline { lines.len() - 1 } else { lines.len() };
        let mut samples: Vec<Sample> = Vec::new();
        for (idx, raw) in lines[..n_lines].iter().enumerate() {
            let line_no = idx + 1;
            let line = raw.strip_suffix('\r').unwrap_or(raw);
            let last = idx + 1 == n_lines;
            if line.trim().is_empty() {
                if last {
                    continue;
                }
                return Err(err(line_no, None, "blank line inside the log".into()));
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if idx == 0 && fields[0].parse::<f64>().is_err() {
                let is_header = fields.len() == 6 && fields.iter().zip(COLUMNS).all(|(a, b)| a.eq_ignore_ascii_case(b));
                if is_header {
                    continue;
                }
                if fields.len() == 6 && COLUMNS.iter().any(|c| fields.iter().any(|f| f.eq_ignore_ascii_case(c))) {
                    return Err(err(line_no, None, format!("unexpected header '{line}', expected '{HEADER}'")));
                }
            }
            if fields.len() != 6 {
                let msg = if last && !ends_with_newline && fields.len() < 6 {
                    format!("truncated last line: {} of 6 columns and no line end (was the file cut off?)", fields.len())
                } else {
                    format!("expected 6 columns ({HEADER}), found {}", fields.len())
                };
                return Err(err(line_no, None, msg));
            }
            let mut v = [0.0f64; 6];
            for (c, f) in fields.iter().enumerate() {
                let col = Some(c + 1);
                if f.is_empty() {
                    return Err(err(line_no, col, "empty field".into()));
                }
                let x: f64 = f.parse().map_err(|_| err(line_no, col, format!("'{f}' is not a number")))?;
                if x.is_nan() {
                    return Err(err(line_no, col, "NaN is not a valid value".into()));
                }
                if x.is_infinite() {
                    return Err(err(line_no, col, format!("'{f}' is infinite")));
                }
                v[c] = x;
            }
            let s = Sample { t_s: v[0], servo1_deg: v[1], servo2_deg: v[2], servo3_deg: v[3], x_mm: v[4], y_mm: v[5] };
            if let Some(prev) = samples.last() {
                if s.t_s <= prev.t_s {
                    let how = if s.t_s < prev.t_s { "goes backwards" } else { "repeats" };
                    let msg = format!("timestamp {} {how}: the previous row has {}", fields[0], prev.t_s);
                    return Err(err(line_no, Some(1), msg));
                }
            }
            for (c, val) in [s.servo1_deg, s.servo2_deg, s.servo3_deg].into_iter().enumerate() {
                let (lo, hi) = (ranges.min_deg[c], ranges.max_deg[c]);
                if val < lo || val > hi {
                    return Err(err(line_no, Some(c + 2), format!("{val} deg is outside the servo's range [{lo}, {hi}]")));
                }
            }
            samples.push(s);
        }
        if samples.is_empty() {
            return Err(err(n_lines.max(1), None, "no samples after the header".into()));
        }
        Ok(TrialLog { samples })
    }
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
