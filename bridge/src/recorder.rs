//! `--record DIR`: every recorded stretch of a session is one trial log in the paper's CSV
//! (`catheter_twin::log::HEADER`), so `catheter check` and `catheter diagnose` read it as it is.
//!
//! Row `k` holds what the paper's send-wait-read loop (and the twin's `run_trial`) holds: the
//! time period `k` began, the targets that reached the board in it, and the tip the tracker
//! saw at its end. A period begins with a command and ends at the controller's next command,
//! or after [`HOLD_PERIOD_S`] without one; while the rig holds, a period is a tick of the 10 Hz
//! state clock. Under the rate limit a command often writes nothing at once and the next step
//! goes out a few milliseconds later, on the safety clock's tick: the row holds that step
//! ([`Recorder::wrote`]), the last write of its period, and the board holds it until the next
//! period's first write. The tip is the latest tracker sample seen while the board held the
//! row's targets: one that arrived after the row's write and before the next period's (or by
//! its next command, if it writes nothing). A period without such a sample is left out rather
//! than paired with a tip from before its move, and no sample is used twice. Each row is
//! flushed as it is written, so a crash loses at most the periods in progress.

use catheter_twin::log::HEADER;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Without a next command for this long, a command's period ends, s.
pub const HOLD_PERIOD_S: f64 = 0.15;

/// While the rig holds (no commands), a period is one tick of the state clock, s (less a
/// margin for the clock's jitter).
pub const HELD_PERIOD_S: f64 = 0.095;

/// A held period younger than this, when a command comes, is not a period at all, s.
const SLIVER_S: f64 = 0.05;

/// A tracker sample as the recorder sees it: when it arrived (the bridge's clock, s) and the
/// tip, mm.
pub type Tip = (f64, [f64; 2]);

/// The open period of a [`Recorder`].
#[derive(Clone, Copy, Debug)]
struct Period {
    /// When it began, s.
    start_s: f64,
    /// The targets the board holds: those in force when it began, or its last write.
    targets_deg: [f64; 3],
    /// When they reached the board (its start, if nothing was written in it), s.
    written_s: f64,
    /// A command began it (or the rig is holding).
    by_command: bool,
    /// Something was written to the board in it.
    written: bool,
}

/// One open trial file.
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<File>,
    t0_s: f64,
    last_t_s: f64,
    /// The period in progress.
    pending: Option<Period>,
    /// The period before it, while the board still holds its targets: the one in progress
    /// has written nothing yet.
    ending: Option<Period>,
    /// When the last row's tip arrived, s.
    last_tip_s: f64,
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
        Ok(Recorder { path, out, t0_s: f64::NAN, last_t_s: f64::NEG_INFINITY, pending: None, ending: None, last_tip_s: f64::NEG_INFINITY, rows: 0 })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The time of the first row on the caller's clock, s (its rows' timestamps count from
    /// it); `None` before the first row.
    pub fn t0_s(&self) -> Option<f64> {
        (!self.t0_s.is_nan()).then_some(self.t0_s)
    }

    /// Write `period`'s row with `tip`, if the tip arrived after the period's targets reached
    /// the board and was not used by an earlier row.
    fn close(&mut self, period: Option<Period>, tip: Option<Tip>) -> std::io::Result<()> {
        let (Some(Period { start_s: t, targets_deg: c, written_s, .. }), Some((arrived, p))) = (period, tip) else { return Ok(()) };
        if arrived <= written_s || arrived <= self.last_tip_s {
            return Ok(());
        }
        if self.t0_s.is_nan() {
            self.t0_s = t;
        }
        let ts = t - self.t0_s;
        // Timestamps strictly increase at the precision written (1 ms).
        if (ts * 1000.0).round() > (self.last_t_s * 1000.0).round() {
            let row = catheter_twin::log::Sample { t_s: ts, servo1_deg: c[0], servo2_deg: c[1], servo3_deg: c[2], x_mm: p[0], y_mm: p[1] };
            writeln!(self.out, "{}", row.csv_row())?;
            self.out.flush()?;
            self.last_t_s = ts;
            self.last_tip_s = arrived;
            self.rows += 1;
        }
        Ok(())
    }

    /// The period before the one in progress ends with `tip`, if it has not yet.
    fn close_ending(&mut self, tip: Option<Tip>) -> std::io::Result<()> {
        let ending = self.ending.take();
        self.close(ending, tip)
    }

    /// The controller's command at `now_s`, with the board holding `targets_deg` and `tip` the
    /// latest tracker sample: a period begins. The one before it ends at once if it wrote
    /// nothing (or its tip came before its write); otherwise it ends when this one first writes,
    /// since the board holds its targets until then.
    pub fn command(&mut self, now_s: f64, targets_deg: [f64; 3], tip: Option<Tip>) -> std::io::Result<()> {
        self.close_ending(tip)?;
        match self.pending.take() {
            Some(Period { start_s, by_command: false, .. }) if now_s - start_s < SLIVER_S => {}
            Some(p) if p.written => self.ending = Some(p),
            p => self.close(p, tip)?,
        }
        self.pending = Some(Period { start_s: now_s, targets_deg, written_s: now_s, by_command: true, written: false });
        Ok(())
    }

    /// Close the open periods with `tip` (the recording ends).
    pub fn finish(&mut self, tip: Option<Tip>) -> std::io::Result<()> {
        self.close_ending(tip)?;
        let p = self.pending.take();
        self.close(p, tip)
    }

    /// Targets written to the board at `now_s`, `tip` the latest tracker sample before them:
    /// the period before this one ends with it, and the open period holds them from now.
    pub fn wrote(&mut self, now_s: f64, targets_deg: [f64; 3], tip: Option<Tip>) -> std::io::Result<()> {
        self.close_ending(tip)?;
        if let Some(p) = self.pending.as_mut() {
            p.targets_deg = targets_deg;
            p.written_s = now_s;
            p.written = true;
        }
        Ok(())
    }

    /// The state clock at `now_s`, with the targets the board holds: a period without a
    /// command for [`HOLD_PERIOD_S`] ends with `tip`, and the held targets start the next.
    pub fn tick(&mut self, now_s: f64, held_deg: Option<[f64; 3]>, tip: Option<Tip>) -> std::io::Result<()> {
        let ended = match self.pending {
            Some(Period { start_s, by_command: true, .. }) => now_s - start_s >= HOLD_PERIOD_S,
            Some(Period { start_s, by_command: false, .. }) => now_s - start_s >= HELD_PERIOD_S,
            None => true,
        };
        if ended {
            self.close_ending(tip)?;
            let p = self.pending.take();
            self.close(p, tip)?;
            self.pending = held_deg.map(|c| Period { start_s: now_s, targets_deg: c, written_s: now_s, by_command: false, written: false });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_pair_each_command_with_the_tip_seen_after_it() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::start(dir.path(), "s").unwrap();
        let c = |a: f64| [a, a + 180.0, 1.0];
        r.command(1.0, c(-40.0), None).unwrap();
        // The next command at 1.1 s closes the first with the tip that arrived at 1.08 s.
        r.command(1.1, c(-39.0), Some((1.08, [5.0, 6.0]))).unwrap();
        // A tip from before the command was sent does not close its period: no row.
        r.command(1.2, c(-38.0), Some((1.05, [7.0, 8.0]))).unwrap();
        // Holding: the state clock ends the period after 0.15 s, then one per period.
        r.tick(1.3, Some(c(-38.0)), Some((1.29, [9.0, 9.5]))).unwrap();
        r.tick(1.36, Some(c(-38.0)), Some((1.35, [9.0, 9.5]))).unwrap();
        r.tick(1.46, Some(c(-38.0)), Some((1.45, [9.1, 9.6]))).unwrap();
        let text = std::fs::read_to_string(r.path()).unwrap();
        assert_eq!(
            text,
            format!(
                "{HEADER}\n0.000,-40.000,140.000,1.000,5.0000,6.0000\n0.200,-38.000,142.000,1.000,9.0000,9.5000\n0.360,-38.000,142.000,1.000,9.1000,9.6000\n"
            )
        );
        assert_eq!(r.t0_s(), Some(1.0));
    }

    #[test]
    fn a_row_holds_the_step_the_rate_limit_wrote_after_its_command() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::start(dir.path(), "s").unwrap();
        let c = |a: f64| [a, a + 180.0, 1.0];
        // A command at 1.000 s writes nothing at once (the window is 5 ms from opening); the
        // tick writes the step at 1.006 s. The row is that step, with the tip after it, the
        // latest before the next step reached the board at 1.104 s.
        r.command(1.0, c(-40.0), None).unwrap();
        r.wrote(1.006, c(-35.0), None).unwrap();
        r.command(1.1, c(-35.0), Some((1.09, [5.0, 6.0]))).unwrap();
        r.wrote(1.104, c(-30.0), Some((1.102, [5.5, 6.5]))).unwrap();
        // A tip that arrived before the period's write is not its tip: no row.
        r.command(1.2, c(-30.0), Some((1.102, [7.0, 8.0]))).unwrap();
        r.wrote(1.205, c(-25.0), Some((1.102, [7.0, 8.0]))).unwrap();
        r.command(1.3, c(-25.0), Some((1.29, [9.0, 9.5]))).unwrap();
        r.wrote(1.302, c(-20.0), Some((1.29, [9.0, 9.5]))).unwrap();
        r.finish(Some((1.39, [9.5, 9.9]))).unwrap();
        let text = std::fs::read_to_string(r.path()).unwrap();
        assert_eq!(
            text,
            format!(
                "{HEADER}\n0.000,-35.000,145.000,1.000,5.5000,6.5000\n0.200,-25.000,155.000,1.000,9.0000,9.5000\n0.300,-20.000,160.000,1.000,9.5000,9.9000\n"
            )
        );
    }

    #[test]
    fn a_tip_just_before_the_next_step_is_written_belongs_to_the_row_before() {
        // The phase a 10 Hz controller and a 10 Hz tracker can settle into: each command comes
        // 5 ms before a tracker sample, and its rate-limited step goes out 1 ms after it. Every
        // sample then arrives after its period's command and before its write, so it shows the
        // previous period's targets, which the board still held: each row keeps its tip.
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::start(dir.path(), "s").unwrap();
        let c = |a: f64| [a, a + 180.0, 1.0];
        let mut tip = None;
        for k in 0..10 {
            let t = 1.095 + 0.1 * k as f64;
            r.command(t, c(-40.0 + k as f64), tip).unwrap();
            tip = Some((t + 0.005, [k as f64, 0.0]));
            r.wrote(t + 0.006, c(-39.0 + k as f64), tip).unwrap();
        }
        r.finish(Some((2.1, [10.0, 0.0]))).unwrap();
        let log = catheter_twin::log::TrialLog::parse("s.csv", &std::fs::read_to_string(r.path()).unwrap()).unwrap();
        assert_eq!(log.samples.len(), 10);
        for (k, s) in log.samples.iter().enumerate() {
            // Row k: the step written at k, with the sample that came just before step k + 1.
            assert_eq!(s.servo1_deg, -39.0 + k as f64);
            assert_eq!(s.x_mm, (k + 1) as f64);
        }
    }
}
