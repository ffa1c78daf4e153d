//! `catheter convert`: recordings made elsewhere (MAT v5 files, CSV with other column names)
//! into the paper's trial logs: checked, resampled to the bridge's rate as its rows are made,
//! cut into trials and written with the project's own writer, with `convert.json` beside them.

use anyhow::{bail, Context, Result};
use catheter_core::log::{median_interval_s, Sample, ServoRanges, TrialLog};
use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Convert recordings (MAT v5 `.mat`, or delimited text `.csv`, `.txt`, `.tsv` with a header of other column names) into
/// trial logs: one CSV per trial of the paper's columns (timestamp,Servo1,Servo2,Servo3,X,Y;
/// s, deg, mm) at --rate-hz, as `catheter check` and `catheter train lstm` read them.
///
/// Each --in file is one session. Its time, the variables feeding the servos (--input) and the
/// tip (--output) are read and checked: equal lengths, every value finite, the time strictly
/// increasing with a median step between 0.1 ms and 10 s. The session is then resampled as the
/// bridge makes its rows: periods of 1/R s from the session's first time, each row the mean of
/// the raw samples in its period (servos, X and Y alike), stamped at the period's start. A
/// period without a sample (a recording slower than R) is interpolated linearly, at the
/// period's middle, between the raw samples on either side, and counted; periods after the
/// last raw sample are not made. The rows are cut into trials of --trial-s s, each starting at
/// 0 s and named <stem>_000.csv, <stem>_001.csv, ...; a last piece under half a trial is dropped.
///
/// DIR also gets convert.json: the settings, each trial (file, session, start_s, rows), each
/// session's counts (raw samples, median interval, rows made, interpolated, dropped), and
/// `servo_ranges`, the range each servo's converted values span (a held servo v as v:v+1), to
/// pass to `catheter check --servo-ranges=...` and `catheter train lstm --servo-ranges=...`
/// (with `=`: the ranges may start with '-').
#[derive(clap::Args)]
#[command(after_long_help = EXAMPLES)]
pub struct Args {
    /// A recording to convert, one session: `.mat` (MAT v5, compressed or not; numeric arrays)
    /// or delimited text `.csv`, `.txt`, `.tsv` (a header of column names; tab, comma, semicolon or spaces between fields). Repeat for more sessions.
    #[arg(long = "in", value_name = "FILE", required = true)]
    files: Vec<PathBuf>,
    /// Folder to write the trial logs and convert.json into (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Overwrite trial logs already in DIR.
    #[arg(long)]
    force: bool,
    /// The time variable or column (NAME, or NAME:COL of a MAT matrix) [default: `Time`, else
    /// `timestamp`, else `t`, whichever the recording has].
    #[arg(long, value_name = "NAME", value_parser = Pick::parse)]
    time: Option<Pick>,
    /// Seconds per unit of the time variable: 1 for seconds, 0.001 for milliseconds.
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    time_scale: f64,
    /// A variable feeding a servo, deg: `NAME=ServoN` (a vector or CSV column), `NAME:COL=ServoN`
    /// (column COL, 0-based, of a MAT matrix) or `NAME[P]:COL=ServoN` (page P of a 3-D MAT
    /// variable). Repeat for more servos; at least one.
    #[arg(long = "input", value_name = "NAME[:COL]=ServoN", required = true, value_parser = InputMap::parse)]
    inputs: Vec<InputMap>,
    /// Hold a servo no --input feeds at a constant, deg: `ServoN=V` (repeatable) [default: 0].
    #[arg(long, value_name = "ServoN=V", value_parser = Hold::parse)]
    hold: Vec<Hold>,
    /// The tip's X and Y, mm: `NAME:C1,C2` (columns of a MAT matrix, 0-based), `NAME[P]:C1,C2`
    /// (page P of a 3-D MAT variable N x C x P, 0-based), or `NAME1,NAME2` (two CSV columns or
    /// two MAT vectors).
    #[arg(long, value_name = "SPEC", value_parser = OutputMap::parse)]
    output: OutputMap,
    /// Rows per second of the trial logs (the bridge's rate).
    #[arg(long, default_value_t = 10.0, value_name = "R")]
    rate_hz: f64,
    /// Seconds per trial; 0 keeps each session whole as one trial.
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    trial_s: f64,
    /// The rig's servo ranges, `LO:HI,LO:HI,LO:HI` (Servo1, Servo2, Servo3, deg): when given,
    /// every converted servo value must lie within, else the session is refused.
    #[arg(long, value_name = "RANGES", value_parser = ServoRanges::parse)]
    servo_ranges: Option<ServoRanges>,
    /// Also write convert.json's record to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

const EXAMPLES: &str = "Examples:\n  \
    catheter convert --in run1.mat --out data/lab2 --input Stroke=Servo1 --output tip:1,2\n  \
    catheter convert --in run1.mat --in run2.mat --out data/lab2 --input Stroke=Servo1 \\\n      \
    --hold Servo2=180 --output 'MarkerDataSynced[11]:1,2' --trial-s 30\n  \
    catheter convert --in run.csv --out data/lab3 --time time_ms --time-scale 0.001 \\\n      \
    --input tendon_mm=Servo1 --output tip_y_mm,tip_z_mm\n  \
    catheter check data/lab3 --servo-ranges=-20:40,0:1,0:1   (the ranges convert suggested)\n";

/// A sample within this fraction of a period of the period's start counts as in it (times
/// rounded in the recording, such as 0.1 stored as 0.09999999).
const BOUNDARY_SLACK: f64 = 1e-6;

/// The most rows one session may make (about 11 days at 10 Hz): more is a time gone wrong.
const MAX_ROWS: f64 = 1e7;

/// The time names tried without --time, in order.
const TIME_NAMES: [&str; 3] = ["Time", "timestamp", "t"];

/// One variable of a recording, or one column of one: `NAME`, `NAME:COL`, `NAME[P]:COL`.
#[derive(Clone, Debug, PartialEq)]
pub struct Pick {
    name: String,
    page: Option<usize>,
    col: Option<usize>,
}

impl Pick {
    /// `NAME`, `NAME:COL` or `NAME[P]:COL` (0-based).
    pub fn parse(s: &str) -> Result<Pick, String> {
        let (head, col) = match s.split_once(':') {
            Some((h, c)) => (h.trim(), Some(index(c, "column")?)),
            None => (s.trim(), None),
        };
        let (name, page) = match head.strip_suffix(']').and_then(|h| h.split_once('[')) {
            Some((n, p)) => (n.trim(), Some(index(p, "page")?)),
            None => (head, None),
        };
        if name.is_empty() || name.contains(['[', ']', '=', ',']) {
            return Err(format!("'{s}': expected NAME, NAME:COL or NAME[P]:COL"));
        }
        Ok(Pick { name: name.to_string(), page, col })
    }

    fn named(name: &str) -> Pick {
        Pick { name: name.to_string(), page: None, col: None }
    }
}

impl fmt::Display for Pick {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.name)?;
        if let Some(p) = self.page {
            write!(f, "[{p}]")?;
        }
        match self.col {
            Some(c) => write!(f, ":{c}"),
            None => Ok(()),
        }
    }
}

/// A 0-based index as written; `what` names it in the error.
fn index(s: &str, what: &str) -> Result<usize, String> {
    s.trim().parse().map_err(|_| format!("'{s}' is not a {what} number (0, 1, 2, ...)"))
}

/// `Servo1`, `Servo2` or `Servo3` (any case) as 0, 1, 2.
fn servo_of(s: &str) -> Result<usize, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "servo1" => Ok(0),
        "servo2" => Ok(1),
        "servo3" => Ok(2),
        _ => Err(format!("'{}' is not a servo: Servo1, Servo2 or Servo3", s.trim())),
    }
}

/// `--input NAME[:COL]=ServoN`.
#[derive(Clone, Debug)]
pub struct InputMap {
    pick: Pick,
    servo: usize,
}

impl InputMap {
    /// `NAME[:COL]=ServoN`.
    pub fn parse(s: &str) -> Result<InputMap, String> {
        let (pick, servo) = s.rsplit_once('=').ok_or_else(|| format!("'{s}': expected NAME[:COL]=ServoN"))?;
        Ok(InputMap { pick: Pick::parse(pick)?, servo: servo_of(servo)? })
    }
}

/// `--hold ServoN=V`.
#[derive(Clone, Debug)]
pub struct Hold {
    servo: usize,
    value: f64,
}

impl Hold {
    /// `ServoN=V`, V a finite number of degrees.
    pub fn parse(s: &str) -> Result<Hold, String> {
        let (servo, v) = s.split_once('=').ok_or_else(|| format!("'{s}': expected ServoN=V"))?;
        let value = v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("'{}' is not a finite number", v.trim()))?;
        Ok(Hold { servo: servo_of(servo)?, value })
    }
}

/// `--output`: where the tip's X and Y come from.
#[derive(Clone, Debug)]
pub struct OutputMap {
    x: Pick,
    y: Pick,
}

impl OutputMap {
    /// `NAME[P]:C1,C2` or `NAME1,NAME2`.
    pub fn parse(s: &str) -> Result<OutputMap, String> {
        let bad = || format!("'{s}': expected NAME:C1,C2, NAME[P]:C1,C2 or NAME1,NAME2");
        if let Some((head, cols)) = s.split_once(':') {
            let (c1, c2) = cols.split_once(',').ok_or_else(bad)?;
            let x = Pick::parse(&format!("{head}:{c1}"))?;
            let y = Pick::parse(&format!("{head}:{c2}"))?;
            return Ok(OutputMap { x, y });
        }
        let (a, b) = s.split_once(',').ok_or_else(bad)?;
        let (x, y) = (Pick::parse(a)?, Pick::parse(b)?);
        if x.page.is_some() || y.page.is_some() {
            return Err(bad());
        }
        Ok(OutputMap { x, y })
    }
}

/// Where a servo's values come from.
#[derive(Clone, Debug)]
enum Source {
    /// A variable of the recording.
    Var(Pick),
    /// A constant, deg; `true` if --hold gave it.
    Held(f64, bool),
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Var(p) => write!(f, "from '{p}'"),
            Source::Held(v, true) => write!(f, "held at {v} by --hold"),
            Source::Held(v, false) => write!(f, "held at {v} (no --input or --hold gives it)"),
        }
    }
}

/// Each servo's source, from --input and --hold: each servo at most once, at least one input.
fn servo_sources(a: &Args) -> Result<[Source; 3]> {
    let mut s: [Option<Source>; 3] = [None, None, None];
    let given = a.inputs.iter().map(|i| (i.servo, Source::Var(i.pick.clone()))).chain(a.hold.iter().map(|h| (h.servo, Source::Held(h.value, true))));
    for (servo, src) in given {
        if let Some(prev) = &s[servo] {
            bail!("Servo{} is given twice: {prev} and {src}", servo + 1);
        }
        s[servo] = Some(src);
    }
    Ok(s.map(|x| x.unwrap_or(Source::Held(0.0, false))))
}

/// The numeric settings, checked.
fn check_settings(a: &Args) -> Result<()> {
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        bail!("--time-scale must be a positive number of seconds per unit, not {}", a.time_scale);
    }
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0) {
        bail!("--rate-hz must be positive, not {}", a.rate_hz);
    }
    if !(a.trial_s.is_finite() && a.trial_s >= 0.0) {
        bail!("--trial-s must be 0 (whole sessions) or positive, not {}", a.trial_s);
    }
    if a.trial_s > 0.0 && (a.trial_s * a.rate_hz).round() < 1.0 {
        bail!("--trial-s {} at --rate-hz {} is under one row", a.trial_s, a.rate_hz);
    }
    Ok(())
}

/// A recording's variables: a MAT v5 file's numeric arrays, or a CSV's columns.
enum Recording {
    Mat(matfile::MatFile),
    Csv(CsvTable),
}

/// A CSV's header names and its data rows' fields (row `r` is line `r + 2`).
struct CsvTable {
    names: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Recording {
    /// Read `path` by its extension; `file` names it in errors.
    fn open(path: &Path, file: &str) -> Result<Recording> {
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        if !["mat", "csv", "txt", "tsv"].contains(&ext.as_str()) {
            bail!("{file}: unknown extension '{ext}': convert reads .mat (MAT v5) and delimited text (.csv, .txt, .tsv)");
        }
        let bytes = std::fs::read(path).with_context(|| format!("reading {file}"))?;
        if ext == "mat" {
            return read_mat(file, &bytes).map(Recording::Mat);
        }
        let text =
            String::from_utf8(bytes).map_err(|e| anyhow::anyhow!("{file}: not UTF-8 text (first bad byte at offset {})", e.utf8_error().valid_up_to()))?;
        read_csv(file, &text).map(Recording::Csv)
    }

    /// The names of its variables, in the file's order.
    fn names(&self) -> Vec<String> {
        match self {
            Recording::Mat(m) => m.arrays().iter().map(|a| a.name().to_string()).collect(),
            Recording::Csv(c) => c.names.clone(),
        }
    }

    /// The name it has for `wanted`: the same, else the only one equal to it but for case.
    fn resolve(&self, wanted: &str) -> Option<String> {
        let names = self.names();
        if names.iter().any(|n| n == wanted) {
            return Some(wanted.to_string());
        }
        let mut like = names.into_iter().filter(|n| n.eq_ignore_ascii_case(wanted));
        match (like.next(), like.next()) {
            (Some(n), None) => Some(n),
            _ => None,
        }
    }

    /// The values `pick` selects, one per sample; the error names the file and the variable.
    fn column(&self, file: &str, pick: &Pick) -> Result<Vec<f64>> {
        let Some(name) = self.resolve(&pick.name) else {
            let what = if matches!(self, Recording::Mat(_)) { "variable" } else { "column" };
            bail!("{file}: no {what} '{}' (the file has: {})", pick.name, self.names().join(", "));
        };
        match self {
            Recording::Mat(m) => mat_column(file, m, &name, pick),
            Recording::Csv(c) => c.column(file, &name, pick),
        }
    }

    /// Where sample `row` (0-based) is, for messages: `row 5`, or `row 5 (line 6)` in a CSV.
    fn place(&self, row: usize) -> String {
        match self {
            Recording::Mat(_) => format!("row {}", row + 1),
            Recording::Csv(_) => format!("row {} (line {})", row + 1, row + 2),
        }
    }
}

/// Parse a MAT file; a v7.3 (HDF5) file is named as such.
fn read_mat(file: &str, bytes: &[u8]) -> Result<matfile::MatFile> {
    if bytes.len() >= 128 && u16::from_le_bytes([bytes[124], bytes[125]]) == 0x0200 {
        bail!("{file}: a MAT v7.3 (HDF5) file: convert reads MAT v5; save it with save(..., '-v7')");
    }
    // The parser is a third party's: a panic on a malformed file becomes an error here.
    let parsed = std::panic::catch_unwind(|| matfile::MatFile::parse(bytes));
    match parsed {
        Ok(Ok(m)) => Ok(m),
        Ok(Err(e)) => bail!("{file}: not a MAT v5 file this reader can parse ({e})"),
        Err(_) => bail!("{file}: not a MAT v5 file this reader can parse (the parser failed)"),
    }
}

/// A MAT array's real part as f64; `None` if it is complex.
fn mat_values(data: &matfile::NumericData) -> Option<Vec<f64>> {
    use matfile::NumericData as D;
    fn real<T: Copy + Into<f64>>(r: &[T], i: &Option<Vec<T>>) -> Option<Vec<f64>> {
        i.is_none().then(|| r.iter().map(|&x| x.into()).collect())
    }
    match data {
        D::Int8 { real: r, imag: i } => real(r, i),
        D::UInt8 { real: r, imag: i } => real(r, i),
        D::Int16 { real: r, imag: i } => real(r, i),
        D::UInt16 { real: r, imag: i } => real(r, i),
        D::Int32 { real: r, imag: i } => real(r, i),
        D::UInt32 { real: r, imag: i } => real(r, i),
        D::Int64 { real: r, imag: i } => i.is_none().then(|| r.iter().map(|&x| x as f64).collect()),
        D::UInt64 { real: r, imag: i } => i.is_none().then(|| r.iter().map(|&x| x as f64).collect()),
        D::Single { real: r, imag: i } => real(r, i),
        D::Double { real: r, imag: i } => real(r, i),
    }
}

/// The column (and page) `pick` selects of MAT array `name`, column-major: rows are samples.
fn mat_column(file: &str, mat: &matfile::MatFile, name: &str, pick: &Pick) -> Result<Vec<f64>> {
    let array = mat.find_by_name(name).with_context(|| format!("{file}: no variable '{name}'"))?;
    let size = array.size();
    let shown = size.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(" x ");
    let Some(values) = mat_values(array.data()) else {
        bail!("{file}: variable '{name}' ({shown}) is complex: convert reads real values");
    };
    // A 1 x N row vector is N samples; otherwise rows x columns x pages.
    let (rows, cols, pages) = match size.as_slice() {
        [1, n] => (*n, 1, 1),
        [r, c] => (*r, *c, 1),
        [r, c, p] => (*r, *c, *p),
        _ => bail!("{file}: variable '{name}' is {shown}: convert reads vectors, matrices and 3-D arrays"),
    };
    let page = match (pick.page, size.len()) {
        (Some(p), 3) if p < pages => p,
        (Some(p), 3) => bail!("{file}: page {p} of '{name}' is out of range: '{name}' is {shown} (pages 0..{})", pages - 1),
        (Some(_), _) => bail!("{file}: '{pick}': '{name}' is {shown}, it has no pages"),
        (None, 3) => bail!("{file}: '{name}' is {shown}: pick a page and a column, {name}[P]:COL (0-based)"),
        (None, _) => 0,
    };
    let col = match pick.col {
        Some(c) if c < cols => c,
        Some(c) => bail!("{file}: column {c} of '{name}' is out of range: '{name}' is {shown} (columns 0..{})", cols - 1),
        None if cols == 1 => 0,
        None => bail!("{file}: '{name}' is {shown}: pick a column, {name}:COL (0-based)"),
    };
    let start = rows * (col + cols * page);
    Ok(values[start..start + rows].to_vec())
}

/// The fields of a delimited line: split at the header's delimiter (a tab, else a comma, else a
/// semicolon, else runs of spaces), each trimmed.
fn fields<'a>(line: &'a str, header: &str) -> Vec<&'a str> {
    match ['\t', ',', ';'].into_iter().find(|&d| header.contains(d)) {
        Some(d) => line.split(d).map(str::trim).collect(),
        None => line.split_whitespace().collect(),
    }
}

/// Read delimited text (a CSV, or a .txt/.tsv export: [`fields`]): a header of column names,
/// then rows that must each have the header's number of fields.
fn read_csv(file: &str, text: &str) -> Result<CsvTable> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let lines: Vec<&str> = text.lines().collect();
    let Some(header) = lines.first().filter(|h| !h.trim().is_empty()) else {
        bail!("{file}: empty file: no header of column names");
    };
    let names: Vec<String> = fields(header, header).into_iter().map(|n| n.trim_matches('"').trim().to_string()).collect();
    if names[0].parse::<f64>().is_ok() {
        bail!("{file}:1: expected a header of column names, found numbers");
    }
    let end = lines.iter().rposition(|l| !l.trim().is_empty()).unwrap_or(0) + 1;
    let mut rows = Vec::with_capacity(end.saturating_sub(1));
    for (i, line) in lines[1..end].iter().enumerate() {
        let fields: Vec<String> = fields(line, header).into_iter().map(str::to_string).collect();
        if fields.len() != names.len() {
            bail!("{file}:{}: {} fields, the header names {} columns ({})", i + 2, fields.len(), names.len(), names.join(","));
        }
        rows.push(fields);
    }
    Ok(CsvTable { names, rows })
}

impl CsvTable {
    /// Column `name`'s numbers; the error names the file, the line and the column.
    fn column(&self, file: &str, name: &str, pick: &Pick) -> Result<Vec<f64>> {
        if pick.page.is_some() || pick.col.is_some() {
            bail!("{file}: '{pick}': a CSV column has no columns or pages; name it alone ({name})");
        }
        let at = self.names.iter().position(|n| n == name).with_context(|| format!("{file}: no column '{name}'"))?;
        let mut out = Vec::with_capacity(self.rows.len());
        for (r, fields) in self.rows.iter().enumerate() {
            let f = &fields[at];
            let why = if f.is_empty() { "empty field".to_string() } else { format!("'{f}' is not a number") };
            out.push(f.parse::<f64>().map_err(|_| anyhow::anyhow!("{file}:{}: column {name}: {why}", r + 2))?);
        }
        Ok(out)
    }
}

/// The time variable: --time, else the first of [`TIME_NAMES`] the recording has.
fn time_pick(rec: &Recording, file: &str, given: Option<&Pick>) -> Result<Pick> {
    if let Some(p) = given {
        return Ok(p.clone());
    }
    match TIME_NAMES.iter().find(|n| rec.resolve(n).is_some()) {
        Some(n) => Ok(Pick::named(n)),
        None => bail!("{file}: no time variable: none of {} (the file has: {}); name it with --time", TIME_NAMES.join(", "), rec.names().join(", ")),
    }
}

/// One session's raw samples: times in s and the channels Servo1, Servo2, Servo3, X, Y.
struct Raw {
    t: Vec<f64>,
    ch: [Vec<f64>; 5],
}

/// Read and check one session: the variables, their lengths and values, the time.
fn read_session(path: &Path, a: &Args, servos: &[Source; 3]) -> Result<(Raw, String)> {
    let file = path.display().to_string();
    let rec = Recording::open(path, &file)?;
    let time = time_pick(&rec, &file, a.time.as_ref())?;
    let t_raw = rec.column(&file, &time)?;
    let n = t_raw.len();
    if n < 2 {
        bail!("{file}: time '{time}' has {n} samples: a session needs at least two");
    }
    check_finite(&rec, &file, &time, &t_raw)?;
    let read = |pick: &Pick| -> Result<Vec<f64>> {
        let v = rec.column(&file, pick)?;
        if v.len() != n {
            bail!("{file}: variables of different lengths: time '{time}' has {n} samples, '{pick}' has {}", v.len());
        }
        check_finite(&rec, &file, pick, &v)?;
        Ok(v)
    };
    let servo = |s: &Source| match s {
        Source::Var(p) => read(p),
        Source::Held(v, _) => Ok(vec![*v; n]),
    };
    let ch = [servo(&servos[0])?, servo(&servos[1])?, servo(&servos[2])?, read(&a.output.x)?, read(&a.output.y)?];
    check_times(&rec, &file, &time, &t_raw)?;
    let t = t_raw.iter().map(|x| x * a.time_scale).collect();
    Ok((Raw { t, ch }, time.to_string()))
}

/// Every value finite; the error names the file, the variable and the row.
fn check_finite(rec: &Recording, file: &str, pick: &Pick, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(r) => bail!("{file}: '{pick}' is {} at {}", if v[r].is_nan() { "NaN" } else { "infinite" }, rec.place(r)),
        None => Ok(()),
    }
}

/// The time strictly increasing; the error names the row and both times.
fn check_times(rec: &Recording, file: &str, pick: &Pick, t: &[f64]) -> Result<()> {
    match t.windows(2).position(|w| w[1] <= w[0]) {
        Some(r) => {
            let how = if t[r + 1] < t[r] { "runs backwards" } else { "repeats" };
            bail!("{file}: time '{pick}' {how} at {}: {} after {} at {}", rec.place(r + 1), t[r + 1], t[r], rec.place(r))
        }
        None => Ok(()),
    }
}

/// The median interval of `t` (s), refused outside 0.1 ms ..= 10 s.
fn check_step(file: &str, time: &str, t: &[f64], scale: f64) -> Result<f64> {
    let dt = median_interval_s([t]).unwrap_or(0.0);
    if !(1e-4..=10.0).contains(&dt) {
        bail!("{file}: time '{time}' has a median step of {dt} s with --time-scale {scale}: is --time-scale right? (1 for seconds, 0.001 for ms)");
    }
    Ok(dt)
}

/// Resample to `rate` Hz: periods of 1/rate s from the first time, up to the one holding the
/// last sample. A period holding raw samples gets their mean (every channel alike); an empty
/// one (a recording slower than `rate`) is interpolated linearly at the period's middle
/// between the raw samples on either side. The rows, and how many were interpolated.
fn resample(raw: &Raw, rate: f64) -> (Vec<[f64; 5]>, usize) {
    let t0 = raw.t[0];
    let period = |t: f64| ((t - t0) * rate + BOUNDARY_SLACK).floor() as usize;
    let periods = period(raw.t[raw.t.len() - 1]) + 1;
    let (mut rows, mut interpolated, mut j) = (Vec::with_capacity(periods), 0, 0);
    for k in 0..periods {
        let start = j;
        while j < raw.t.len() && period(raw.t[j]) <= k {
            j += 1;
        }
        if j > start {
            rows.push(raw.ch.each_ref().map(|c| c[start..j].iter().sum::<f64>() / (j - start) as f64));
        } else {
            // Period 0 holds the first sample and the last period the last: j - 1 and j exist.
            let f = (t0 + (k as f64 + 0.5) / rate - raw.t[j - 1]) / (raw.t[j] - raw.t[j - 1]);
            rows.push(raw.ch.each_ref().map(|c| c[j - 1] + (c[j] - c[j - 1]) * f));
            interpolated += 1;
        }
    }
    (rows, interpolated)
}

/// A value as the log's writer prints it and `check` reads it back (0.001 deg).
fn as_written(v: f64) -> f64 {
    format!("{v:.3}").parse().unwrap_or(v)
}

/// Each servo's (lowest, highest) value as written over `rows`.
fn servo_spans(rows: &[[f64; 5]]) -> [(f64, f64); 3] {
    let mut s = [(f64::INFINITY, f64::NEG_INFINITY); 3];
    for r in rows {
        for (span, &v) in s.iter_mut().zip(&r[..3]) {
            let v = as_written(v);
            *span = (span.0.min(v), span.1.max(v));
        }
    }
    s
}

/// Every converted servo value within `ranges`; the error names the file, the servo's source
/// and the range found.
fn check_ranges(file: &str, rows: &[[f64; 5]], servos: &[Source; 3], ranges: &ServoRanges) -> Result<()> {
    for (i, (lo, hi)) in servo_spans(rows).into_iter().enumerate() {
        let (min, max) = (ranges.min_deg[i], ranges.max_deg[i]);
        if lo < min || hi > max {
            bail!("{file}: Servo{} {} spans {lo}..{hi} deg, outside --servo-ranges' {min}:{max}", i + 1, servos[i]);
        }
    }
    Ok(())
}

/// One trial to write.
struct Trial {
    name: String,
    start_s: f64,
    log: TrialLog,
}

/// One converted session.
struct Session {
    file: PathBuf,
    time: String,
    raw_samples: usize,
    median_s: f64,
    rows: usize,
    interpolated: usize,
    dropped: usize,
    trials: Vec<Trial>,
    spans: [(f64, f64); 3],
}

/// Cut `rows` into trials of `per_trial` rows (all of them if 0), timestamps from 0 at `rate`
/// Hz; a last piece under half a trial is dropped. The trials, and the rows dropped.
fn cut(stem: &str, rows: &[[f64; 5]], per_trial: usize, rate: f64) -> (Vec<Trial>, usize) {
    let per_trial = if per_trial == 0 { rows.len() } else { per_trial };
    let mut trials = Vec::new();
    let mut dropped = 0;
    for (k, piece) in rows.chunks(per_trial).enumerate() {
        if 2 * piece.len() < per_trial {
            dropped += piece.len();
            continue;
        }
        let samples = piece
            .iter()
            .enumerate()
            .map(|(j, r)| Sample { t_s: j as f64 / rate, servo1_deg: r[0], servo2_deg: r[1], servo3_deg: r[2], x_mm: r[3], y_mm: r[4] })
            .collect();
        trials.push(Trial { name: format!("{stem}_{k:03}.csv"), start_s: (k * per_trial) as f64 / rate, log: TrialLog { samples } });
    }
    (trials, dropped)
}

/// Read, check, resample and cut one session.
fn convert_session(path: &Path, a: &Args, servos: &[Source; 3]) -> Result<Session> {
    let file = path.display().to_string();
    let (raw, time) = read_session(path, a, servos)?;
    let median_s = check_step(&file, &time, &raw.t, a.time_scale)?;
    let span_s = raw.t[raw.t.len() - 1] - raw.t[0];
    if span_s * a.rate_hz > MAX_ROWS {
        bail!("{file}: time '{time}' spans {span_s} s, over {MAX_ROWS} rows at {} Hz: is --time-scale right?", a.rate_hz);
    }
    let (rows, interpolated) = resample(&raw, a.rate_hz);
    if let Some(r) = &a.servo_ranges {
        check_ranges(&file, &rows, servos, r)?;
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "session".into());
    let per_trial = (a.trial_s * a.rate_hz).round() as usize;
    let (trials, dropped) = cut(&stem, &rows, per_trial, a.rate_hz);
    let kept = rows.len() - dropped;
    let spans = servo_spans(&rows[..kept]);
    Ok(Session { file: path.to_path_buf(), time, raw_samples: raw.t.len(), median_s, rows: rows.len(), interpolated, dropped, trials, spans })
}

/// The ranges the sessions' written servo values span; a servo that never changes, v, gets
/// v:v+1 so the range stays valid.
fn suggested_ranges(sessions: &[Session]) -> ServoRanges {
    let mut r = ServoRanges { min_deg: [f64::INFINITY; 3], max_deg: [f64::NEG_INFINITY; 3] };
    for s in sessions.iter().filter(|s| !s.trials.is_empty()) {
        for (i, (lo, hi)) in s.spans.into_iter().enumerate() {
            r.min_deg[i] = r.min_deg[i].min(lo);
            r.max_deg[i] = r.max_deg[i].max(hi);
        }
    }
    for i in 0..3 {
        if r.max_deg[i] <= r.min_deg[i] {
            r.max_deg[i] = r.min_deg[i] + 1.0;
        }
    }
    r
}

/// Create `dir`, refusing to overwrite trial logs there unless `force`; no two sessions may
/// write the same file.
fn prepare_out(dir: &Path, force: bool, sessions: &[Session]) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for s in sessions {
        for t in &s.trials {
            if let Some(other) = seen.insert(t.name.clone(), &s.file) {
                bail!("{} and {} would both write {}: give the sessions different file names", other.display(), s.file.display(), t.name);
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    if !force {
        let existing = crate::check::csv_files(dir)?.len();
        if existing > 0 {
            bail!("{} already holds {existing} .csv files; pass --force to overwrite them", dir.display());
        }
    }
    Ok(())
}

/// convert.json's record: the settings, the trials, the sessions and the suggested ranges.
fn record(a: &Args, servos: &[Source; 3], sessions: &[Session], ranges: &ServoRanges) -> serde_json::Value {
    use serde_json::json;
    let trials: Vec<_> = sessions
        .iter()
        .flat_map(|s| s.trials.iter().map(move |t| json!({"file": t.name, "session": s.file, "start_s": t.start_s, "rows": t.log.samples.len()})))
        .collect();
    let per_session: Vec<_> = sessions
        .iter()
        .map(|s| json!({"file": s.file, "time": s.time, "raw_samples": s.raw_samples, "raw_median_interval_s": s.median_s, "rows": s.rows, "rows_interpolated": s.interpolated, "rows_dropped": s.dropped, "trials": s.trials.len()}))
        .collect();
    let settings = json!({
        "in": a.files, "out": a.out, "force": a.force,
        "time": a.time.as_ref().map(|p| p.to_string()), "time_scale": a.time_scale,
        "servos": servos.iter().enumerate().map(|(i, s)| match s {
            Source::Var(p) => json!({"servo": format!("Servo{}", i + 1), "from": p.to_string()}),
            Source::Held(v, _) => json!({"servo": format!("Servo{}", i + 1), "held_deg": v}),
        }).collect::<Vec<_>>(),
        "output": {"x": a.output.x.to_string(), "y": a.output.y.to_string()},
        "rate_hz": a.rate_hz, "trial_s": a.trial_s,
        "servo_ranges": a.servo_ranges.map(|r| r.to_string()),
    });
    json!({"settings": settings, "trials": trials, "sessions": per_session, "servo_ranges": ranges.to_string()})
}

pub fn run(a: Args) -> Result<ExitCode> {
    check_settings(&a)?;
    let servos = servo_sources(&a)?;
    let sessions = a.files.iter().map(|f| convert_session(f, &a, &servos)).collect::<Result<Vec<_>>>()?;
    let n_trials: usize = sessions.iter().map(|s| s.trials.len()).sum();
    if n_trials == 0 {
        bail!("no trials: every session is shorter than half of --trial-s {} s", a.trial_s);
    }
    prepare_out(&a.out, a.force, &sessions)?;
    for t in sessions.iter().flat_map(|s| &s.trials) {
        let path = a.out.join(&t.name);
        std::fs::write(&path, t.log.to_csv()).with_context(|| format!("writing {}", path.display()))?;
    }
    let ranges = suggested_ranges(&sessions);
    let rec = record(&a, &servos, &sessions, &ranges);
    crate::write_json(&a.out.join("convert.json"), &rec)?;
    if let Some(p) = &a.json {
        crate::write_json(p, &rec)?;
    }
    for s in &sessions {
        println!(
            "{}: {} samples ({:.1} ms median), {} rows at {} Hz ({} interpolated), {} trials, {} rows dropped at the end",
            s.file.display(),
            s.raw_samples,
            s.median_s * 1e3,
            s.rows,
            a.rate_hz,
            s.interpolated,
            s.trials.len(),
            s.dropped
        );
    }
    println!("wrote {n_trials} trials to {}; suggested --servo-ranges={ranges}", a.out.display());
    Ok(ExitCode::SUCCESS)
}
