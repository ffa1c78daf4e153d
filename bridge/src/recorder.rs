//! `--record DIR`: every recorded stretch of a session is one trial log in the paper's CSV
//! (`catheter_core::log::HEADER`), so `catheter check` and `catheter diagnose` read it as it is.
//!
//! As in the paper's send-wait-read loop (and the twin's `run_trial`), row `k` holds the time
//! the targets of period `k` were in force from, those targets, and the tip the tracker saw at
//! the end of the period. A period whose tracker sample is stale is left out (the row would
//! pair the targets with an old tip). Each row is flushed as it is written, so a crash loses
//! at most the period in progress.

use catheter_core::log::HEADER;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// One open trial file.
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<File>,
    t0_s: f64,
    last_t_s: f64,
    pending: Option<(f64, [f64; 3])>,
    rows: u64,
}

impl Recorder {
    /// Start a trial file `DIR/<session>-<n>.csv` (the next free `n`).
    pub fn start(dir: &Path, session: &str) -> std::io::Result<Recorder> {
        std::fs::create_dir_all(dir)?;
        let mut n = 1;
        let path = loop {
            let p = dir.join(format!("{session}-{n:03}.csv"));
            if !p.exists() {
                break p;
            }
            n += 1;
        };
        let mut out = BufWriter::new(File::create(&path)?);
        writeln!(out, "{HEADER}")?;
        out.flush()?;
        Ok(Recorder { path, out, t0_s: f64::NAN, last_t_s: f64::NEG_INFINITY, pending: None, rows: 0 })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The end of a period at `now_s`: write the previous period's row with `tip_mm` (if
    /// fresh), then start the next period with the board targets in force, if any.
    pub fn period(&mut self, now_s: f64, targets_deg: Option<[f64; 3]>, tip_mm: Option<[f64; 2]>) -> std::io::Result<()> {
        if let (Some((t, c)), Some(p)) = (self.pending.take(), tip_mm) {
            if self.t0_s.is_nan() {
                self.t0_s = t;
            }
            let ts = t - self.t0_s;
            // Timestamps strictly increase at the precision written (1 ms).
            if (ts * 1000.0).round() > (self.last_t_s * 1000.0).round() {
                writeln!(self.out, "{:.3},{:.3},{:.3},{:.3},{:.4},{:.4}", ts, c[0], c[1], c[2], p[0], p[1])?;
                self.out.flush()?;
                self.last_t_s = ts;
                self.rows += 1;
            }
        }
        self.pending = targets_deg.map(|c| (now_s, c));
        Ok(())
    }
}
