//! `catheter check`: read every trial log in a folder, summarise, and report every error.

use anyhow::{bail, Context, Result};
use catheter_core::log::{ReadNotes, ServoRanges, Summary, TrialLog};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Read every *.csv in DIR as a trial log, print a summary (trials, samples, duration, servo
/// and position ranges, sampling-interval jitter) and every error with file, line and
/// column. Exits non-zero if any file has an error. Run it on a rig's logs before training.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of trial logs (CSV: timestamp,Servo1,Servo2,Servo3,X,Y).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// The servo ranges of the rig the logs come from, `LO:HI,LO:HI,LO:HI` (Servo1, Servo2,
    /// Servo3, deg), as `catheter train lstm --servo-ranges` takes them [default: those the
    /// folder's convert.json or collect.json records, else the paper's rig, -175:85,5:265,0:88].
    #[arg(long, value_name = "RANGES", value_parser = ServoRanges::parse)]
    servo_ranges: Option<ServoRanges>,
    /// Also write the summary and errors as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// The CSV files of `dir`, sorted by name.
pub fn csv_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv")))
        .collect();
    files.sort();
    Ok(files)
}

/// Read one trial log of a rig whose servos span `ranges`; the error names the file, line and
/// column.
pub fn read_log_in(path: &Path, ranges: &ServoRanges) -> std::result::Result<TrialLog, String> {
    let (name, text) = read_text(path)?;
    TrialLog::parse_in(&name, &text, ranges).map_err(|e| e.to_string())
}

/// A log file's name (for messages) and its text; the error names the file.
fn read_text(path: &Path) -> std::result::Result<(String, String), String> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| format!("{name}: {e}"))?;
    let text = text_of(&name, bytes)?;
    Ok((name, text))
}

/// A file's bytes as text; the error names the file and the first bad byte.
fn text_of(name: &str, bytes: Vec<u8>) -> std::result::Result<String, String> {
    String::from_utf8(bytes).map_err(|e| format!("{name}: not UTF-8 text (first bad byte at offset {})", e.utf8_error().valid_up_to()))
}

/// [`read_log_in`] that also reads rows without a position (frames the tracker dropped: X or
/// Y empty or NaN), as `check` and `diagnose` do; the notes say where they were.
pub fn read_log_lenient(path: &Path, ranges: &ServoRanges) -> std::result::Result<(TrialLog, ReadNotes), String> {
    let (name, text) = read_text(path)?;
    TrialLog::parse_lenient(&name, &text, ranges).map_err(|e| e.to_string())
}

/// [`read_log_lenient`] of a file's bytes, already read (`name` as errors give it).
fn log_of_bytes(name: &str, bytes: Vec<u8>, ranges: &ServoRanges) -> std::result::Result<(TrialLog, ReadNotes), String> {
    TrialLog::parse_lenient(name, &text_of(name, bytes)?, ranges).map_err(|e| e.to_string())
}

pub fn run(a: Args) -> Result<ExitCode> {
    let files = csv_files(&a.dir)?;
    if files.is_empty() {
        bail!("{} holds no .csv trial logs", a.dir.display());
    }
    let mut logs = Vec::new();
    let mut errors = Vec::new();
    let mut notes = Vec::new();
    // The folder's record (`convert.json`, a rig's `collect.json`) names its rig's ranges.
    let ranges = crate::model_set::servo_ranges_for(&a.dir, a.servo_ranges)?;
    // Each file read once: its bytes for the recording's hash, its text for the log.
    let mut named: Vec<(String, Vec<u8>)> = Vec::with_capacity(files.len());
    for f in &files {
        let name = f.display().to_string();
        let read = std::fs::read(f).map_err(|e| format!("{name}: {e}")).and_then(|bytes| {
            named.push((f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(), bytes.clone()));
            log_of_bytes(&name, bytes, &ranges)
        });
        match read {
            Ok((l, n)) => {
                logs.push(l);
                if n != ReadNotes::default() {
                    notes.push(serde_json::json!({"file": f.display().to_string(), "dropped_frames": n.dropped.len(), "first_dropped_line": n.dropped.first().map(|d| d.0), "columns": n.columns}));
                }
            }
            Err(e) => errors.push(e),
        }
    }
    let s = Summary::of(&logs);
    println!("{}: {} files, {} read, {} with errors", a.dir.display(), files.len(), logs.len(), errors.len());
    // The page's link names a recording by this hash (`recording=HASH`).
    let hash = catheter_core::link::recording_hash(&named);
    println!("  recording hash  {hash} (the page replays it with the link's recording={hash})");
    if !logs.is_empty() {
        print_summary(&s);
    }
    for n in &notes {
        let file = n["file"].as_str().unwrap_or("");
        if let Some(d) = n["first_dropped_line"].as_u64() {
            println!(
                "note: {file}: {} rows without a position (first at line {d}): `diagnose` leaves them out, `train` and `validate` refuse them",
                n["dropped_frames"]
            );
        }
        if let Some(c) = n["columns"].as_array() {
            let names: Vec<&str> = c.iter().filter_map(|v| v.as_str()).collect();
            println!("note: {file}: header '{}' read as the paper's columns by name", names.join(","));
        }
    }
    for e in &errors {
        println!("error: {e}");
    }
    if let Some(p) = &a.json {
        crate::write_json(p, &serde_json::json!({"files": files.len(), "recording_hash": hash, "summary": s, "notes": notes, "errors": errors}))?;
    }
    Ok(if errors.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

fn print_summary(s: &Summary) {
    let (mean, sd, lo, hi) = s.interval_s;
    println!("  trials          {}", s.trials);
    println!("  samples         {}", s.samples);
    println!("  duration        {:.1} s in all, trials {:.1}-{:.1} s", s.total_duration_s, s.trial_duration_s.0, s.trial_duration_s.1);
    let names = ["Servo1 [deg]", "Servo2 [deg]", "Servo3 [deg]", "X [mm]", "Y [mm]"];
    for (n, (lo, hi)) in names.iter().zip(s.ranges) {
        println!("  {n:<15} {lo:9.2} .. {hi:9.2}");
    }
    println!("  interval        mean {:.1} ms, jitter (sd) {:.2} ms, min {:.1} ms, max {:.1} ms", mean * 1e3, sd * 1e3, lo * 1e3, hi * 1e3);
    println!("  largest step    Servo1 {:.1}, Servo2 {:.1}, Servo3 {:.1} deg per sample", s.max_step_deg[0], s.max_step_deg[1], s.max_step_deg[2]);
    if s.dropped_frames > 0 {
        println!("  dropped frames  {} rows without a position", s.dropped_frames);
    }
    if s.gaps > 0 {
        println!("  gaps            {} intervals over {} median intervals (rows absent)", s.gaps, catheter_core::log::GAP_FACTOR);
    }
    if s.uncoupled_rows > 0 {
        println!("  warning: {} rows have Servo2 != Servo1 + 180 (+-0.5 deg)", s.uncoupled_rows);
    }
}
