//! `--record DIR`: every recorded stretch of a session is one trial log in the paper's CSV
//! (`catheter_twin::log::HEADER`), so `catheter check` and `catheter diagnose` read it as it is.
//!
//! [`Rows`] decides the rows (no clock, no file); [`RecordFile`] writes them, one flushed line
//! each, so a crash loses at most the periods in progress.
//!
//! Row `k` holds what the paper's send-wait-read loop (and the twin's `run_trial`) holds: the
//! time period `k` began, the targets the board held in it, and the tip the tracker saw at its
//! end. A period begins with a command and ends at the controller's next command, or after
//! [`HOLD_PERIOD_S`] without one; while the rig holds, a period is a tick of the 10 Hz state
//! clock. Under the rate limit a command often writes nothing at once and the next step goes
//! out a few milliseconds later, on the safety clock's tick: the row holds that step
//! ([`Rows::wrote`]), the last write of its period, and the board holds it until the next
//! period's first write reaches it.
//!
//! Times are the hub's estimates on the bridge's clock: a write's time is when its bytes
//! *reached the board* (written plus the serial link's delay), a tip's is when the tracker *saw*
//! it (its arrival less its stated latency and its lateness, see `crate::tracker`). The tip is
//! the latest sample seen while the board held the row's targets. A period without such a
//! sample is left out (and counted, [`Dropped`]) rather than paired with a tip from before its
//! move, and no sample is used twice.

use catheter_twin::log::{Sample, HEADER};
use serde::Serialize;
use std::collections::VecDeque;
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

/// A sample seen within this of a write's arrival is taken as seen neither before nor after
/// it, s (the clocks' resolution).
pub const SAME_TIME_S: f64 = 0.001;

/// An ended period waits at most this long for a tip seen after its end, s.
pub const TIP_WAIT_S: f64 = 0.3;

/// A tracker sample as the recorder sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tip {
    /// When the tracker saw it, at the latest (the bridge's clock), s.
    pub seen_s: f64,
    /// It may have been seen up to this much earlier, s (the tracker's jitter).
    pub margin_s: f64,
    /// The tip, mm.
    pub mm: [f64; 2],
}

/// The periods left out, by why.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Dropped {
    /// No sample seen while the board held the period's targets.
    pub no_tip: u64,
    /// The latest sample may have been seen before the period's targets reached the board
    /// (within its margin, the tracker's jitter).
    pub tip_before_targets: u64,
    /// The latest sample was already another row's.
    pub tip_used: u64,
    /// The row would repeat the last row's timestamp (at the 1 ms written).
    pub same_ms: u64,
    /// The board went away, or was reset, before the period ended: what it held is unknown.
    pub board_gone: u64,
}

impl Dropped {
    /// Both counts together.
    pub fn add(&mut self, d: Dropped) {
        self.no_tip += d.no_tip;
        self.tip_before_targets += d.tip_before_targets;
        self.tip_used += d.tip_used;
        self.same_ms += d.same_ms;
        self.board_gone += d.board_gone;
    }

    /// All periods left out.
    pub fn total(&self) -> u64 {
        self.no_tip + self.tip_before_targets + self.tip_used + self.same_ms + self.board_gone
    }
}

/// A period of a [`Rows`].
#[derive(Clone, Copy, Debug)]
struct Period {
    /// When it began, s.
    start_s: f64,
    /// The targets the board holds: those in force when it began, or its last write.
    targets_deg: [f64; 3],
    /// When they reached the board, s.
    written_s: f64,
    /// A command began it (or the rig is holding).
    by_command: bool,
    /// Something was written to the board in it.
    written: bool,
    /// When the board stopped holding its targets (its end, or the next write's arrival), s;
    /// `None` until the next write.
    until_s: Option<f64>,
}

/// The rows of one recording, decided from the hub's events (see the module doc).
#[derive(Clone, Debug)]
pub struct Rows {
    t0_s: f64,
    last_t_s: f64,
    /// The period in progress.
    pending: Option<Period>,
    /// Ended periods waiting for their tips, oldest first.
    waiting: VecDeque<Period>,
    /// Recent samples, in the order seen.
    tips: VecDeque<Tip>,
    /// When the last write reached the board, s.
    last_reached_s: f64,
    /// When the last row's tip was seen, s.
    last_tip_s: f64,
    /// The board was found holding its targets by an answer asked for at this time, s.
    confirmed_s: f64,
    rows: u64,
    dropped: Dropped,
    /// Rows decided and not yet taken ([`Rows::take`]).
    out: Vec<Sample>,
}

impl Default for Rows {
    fn default() -> Self {
        Rows {
            t0_s: f64::NAN,
            last_t_s: f64::NEG_INFINITY,
            pending: None,
            waiting: VecDeque::new(),
            tips: VecDeque::new(),
            last_reached_s: f64::NEG_INFINITY,
            last_tip_s: f64::NEG_INFINITY,
            confirmed_s: f64::NEG_INFINITY,
            rows: 0,
            dropped: Dropped::default(),
            out: Vec::new(),
        }
    }
}

impl Rows {
    /// Rows decided.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// The periods left out.
    pub fn dropped(&self) -> Dropped {
        self.dropped
    }

    /// The rows decided since the last call, in order (their `t_s` counts from the first row).
    pub fn take(&mut self) -> Vec<Sample> {
        std::mem::take(&mut self.out)
    }

    /// The time of the first row on the caller's clock, s (its rows' timestamps count from
    /// it); `None` before the first row.
    pub fn t0_s(&self) -> Option<f64> {
        (!self.t0_s.is_nan()).then_some(self.t0_s)
    }

    /// The tip of `p`: the latest sample seen while the board held its targets (not within
    /// [`SAME_TIME_S`] of their end).
    fn tip_of(&self, p: &Period) -> Option<Tip> {
        let until = p.until_s.unwrap_or(f64::INFINITY) - SAME_TIME_S;
        self.tips.iter().rev().find(|t| t.seen_s < until).copied()
    }

    /// Decide `p`'s row.
    fn close(&mut self, p: Period) {
        let Some(tip) = self.tip_of(&p) else {
            self.dropped.no_tip += 1;
            return;
        };
        if tip.seen_s >= self.confirmed_s && tip.seen_s > p.written_s {
            // No answer since says the board still held the targets (it may have been reset).
            self.dropped.board_gone += 1;
            return;
        }
        if tip.seen_s <= p.written_s {
            self.dropped.no_tip += 1;
            return;
        }
        if tip.seen_s - tip.margin_s <= p.written_s + SAME_TIME_S {
            self.dropped.tip_before_targets += 1;
            return;
        }
        if tip.seen_s <= self.last_tip_s {
            self.dropped.tip_used += 1;
            return;
        }
        if self.t0_s.is_nan() {
            self.t0_s = p.start_s;
        }
        let ts = p.start_s - self.t0_s;
        // Timestamps strictly increase at the precision written (1 ms).
        if (ts * 1000.0).round() > (self.last_t_s * 1000.0).round() {
            let c = p.targets_deg;
            self.out.push(Sample { t_s: ts, servo1_deg: c[0], servo2_deg: c[1], servo3_deg: c[2], x_mm: tip.mm[0], y_mm: tip.mm[1] });
            self.last_t_s = ts;
            self.last_tip_s = tip.seen_s;
            self.rows += 1;
        } else {
            self.dropped.same_ms += 1;
        }
    }

    /// Close the waiting periods whose tips are all in (a sample seen after the period's end
    /// has arrived, as samples come in the order seen, or it has waited [`TIP_WAIT_S`]) and
    /// whose board is confirmed: an answer asked for after the tip found it as it was left (a
    /// reset would have been seen).
    fn settle(&mut self, now_s: f64) {
        let newest = self.tips.back().map_or(f64::NEG_INFINITY, |t| t.seen_s);
        while let Some(p) = self.waiting.front() {
            let Some(until) = p.until_s else { break };
            if newest < until && now_s - until < TIP_WAIT_S {
                break;
            }
            if self.tip_of(p).is_some_and(|t| t.seen_s >= self.confirmed_s) {
                break;
            }
            let p = self.waiting.pop_front().expect("a front");
            self.close(p);
        }
        // Keep the samples a waiting period may still want.
        let oldest = self.waiting.front().map_or(now_s, |p| p.written_s.min(now_s)) - 1.0;
        while self.tips.len() > 1 && self.tips.front().is_some_and(|t| t.seen_s < oldest) {
            self.tips.pop_front();
        }
    }

    /// The open period ends at `end_s`; it waits for its tip.
    fn end(&mut self, end_s: Option<f64>) {
        if let Some(mut p) = self.pending.take() {
            p.until_s = end_s;
            self.waiting.push_back(p);
        }
    }

    /// The board answered at `now_s` a question asked at `asked_s`, holding what it was sent.
    pub fn confirmed(&mut self, now_s: f64, asked_s: f64) {
        self.confirmed_s = self.confirmed_s.max(asked_s);
        self.settle(now_s);
    }

    /// A tracker sample arrived at `now_s`.
    pub fn sample(&mut self, now_s: f64, tip: Tip) {
        if self.tips.back().is_none_or(|t| tip.seen_s > t.seen_s) {
            self.tips.push_back(tip);
        }
        self.settle(now_s);
    }

    /// The controller's command at `now_s`, with the board holding `targets_deg`: a period
    /// begins. The one before it waits for its tip; it holds until the next write reaches
    /// the board if it wrote, else until now.
    pub fn command(&mut self, now_s: f64, targets_deg: [f64; 3]) {
        match self.pending {
            Some(Period { start_s, by_command: false, .. }) if now_s - start_s < SLIVER_S => self.pending = None,
            Some(p) if p.written => self.end(None),
            Some(_) => self.end(Some(now_s)),
            None => {}
        }
        let written_s = now_s.max(self.last_reached_s);
        self.pending = Some(Period { start_s: now_s, targets_deg, written_s, by_command: true, written: false, until_s: None });
        self.settle(now_s);
    }

    /// Targets written at `now_s` that reach the board by `reached_s`: the periods waiting for
    /// a write end there, and the open period holds them from then.
    pub fn wrote(&mut self, now_s: f64, reached_s: f64, targets_deg: [f64; 3]) {
        for p in self.waiting.iter_mut().filter(|p| p.until_s.is_none()) {
            p.until_s = Some(now_s);
        }
        self.last_reached_s = reached_s;
        if let Some(p) = self.pending.as_mut() {
            p.targets_deg = targets_deg;
            p.written_s = reached_s;
            p.written = true;
        }
        self.settle(now_s);
    }

    /// The state clock at `now_s`, with the targets the board holds: a period without a
    /// command for [`HOLD_PERIOD_S`] ends, and the held targets start the next.
    pub fn tick(&mut self, now_s: f64, held_deg: Option<[f64; 3]>) {
        let ended = match self.pending {
            Some(Period { start_s, by_command: true, .. }) => now_s - start_s >= HOLD_PERIOD_S,
            Some(Period { start_s, by_command: false, .. }) => now_s - start_s >= HELD_PERIOD_S,
            None => true,
        };
        if ended {
            self.end(Some(now_s));
            let written_s = now_s.max(self.last_reached_s);
            self.pending = held_deg.map(|c| Period { start_s: now_s, targets_deg: c, written_s, by_command: false, written: false, until_s: None });
        }
        self.settle(now_s);
    }

    /// The board went away or was reset: the open and waiting periods are left out, since what
    /// it held in them is unknown (a write on its way may not have reached it).
    pub fn board_gone(&mut self) {
        self.dropped.board_gone += u64::from(self.pending.take().is_some());
        // A waiting period whose tip came before the last confirmation is a row all the same.
        while let Some(mut p) = self.waiting.pop_front() {
            p.until_s = Some(p.until_s.unwrap_or(self.confirmed_s).min(self.confirmed_s));
            self.close(p);
        }
    }

    /// The recording ends at `now_s`: every period ends there, and closes as its samples and
    /// answers come in.
    pub fn end_all(&mut self, now_s: f64) {
        self.end(Some(now_s));
        for p in self.waiting.iter_mut().filter(|p| p.until_s.is_none()) {
            p.until_s = Some(now_s);
        }
        self.settle(now_s);
    }

    /// Every period is closed.
    pub fn done(&self) -> bool {
        self.pending.is_none() && self.waiting.is_empty()
    }

    /// The recording ends at `now_s`: every period closes with the samples and answers in.
    pub fn finish(&mut self, now_s: f64) {
        self.end(Some(now_s));
        for p in self.waiting.iter_mut().filter(|p| p.until_s.is_none()) {
            p.until_s = Some(now_s);
        }
        while let Some(p) = self.waiting.pop_front() {
            self.close(p);
        }
    }
}

/// One open trial file: `DIR/<session>-<n>.csv`, the header, then a flushed line per row.
pub struct RecordFile {
    path: PathBuf,
    out: BufWriter<File>,
}

impl RecordFile {
    /// Create `path` (its folder too) and write the header.
    pub fn create(path: &Path) -> std::io::Result<RecordFile> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        out.flush()?;
        Ok(RecordFile { path: path.to_path_buf(), out })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write one row and flush it.
    pub fn row(&mut self, s: &Sample) -> std::io::Result<()> {
        writeln!(self.out, "{}", s.csv_row())?;
        self.out.flush()
    }
}

/// The first free trial number of `session` in `dir` (1 when the folder is empty or absent).
pub fn first_free(dir: &Path, session: &str) -> u32 {
    (1..).find(|n| !dir.join(trial_name(session, *n)).exists()).expect("a free number")
}

/// The file name of trial `n` of `session`.
pub fn trial_name(session: &str, n: u32) -> String {
    format!("{session}-{n:03}.csv")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows as the trial file holds them.
    fn csv(r: &mut Rows) -> String {
        let dir = tempfile::tempdir().unwrap();
        let mut f = RecordFile::create(&dir.path().join("s.csv")).unwrap();
        for row in r.take() {
            f.row(&row).unwrap();
        }
        std::fs::read_to_string(f.path()).unwrap()
    }

    fn tip(seen_s: f64, x: f64) -> Tip {
        Tip { seen_s, margin_s: 0.0, mm: [x, 0.0] }
    }

    fn c(a: f64) -> [f64; 3] {
        [a, a + 180.0, 1.0]
    }

    /// Rows whose board every answer confirms.
    fn confirmed() -> Rows {
        let mut r = Rows::default();
        r.confirmed(0.0, 100.0);
        r
    }

    #[test]
    fn a_row_waits_for_an_answer_that_finds_the_board_as_it_was_left() {
        let mut r = Rows::default();
        r.command(1.0, c(-40.0));
        r.wrote(1.0, 1.002, c(-35.0));
        r.sample(1.05, tip(1.05, 1.0));
        r.command(1.1, c(-35.0));
        r.wrote(1.1, 1.102, c(-30.0));
        r.sample(1.15, tip(1.15, 2.0));
        // The answer to the poll at 1.04 s says nothing of 1.05 s.
        r.confirmed(1.06, 1.04);
        assert_eq!(r.rows(), 0);
        r.confirmed(1.11, 1.1);
        assert_eq!(r.rows(), 1);
        // The board is found reset before an answer covers the second row's tip: left out.
        r.board_gone();
        r.finish(1.3);
        assert_eq!((r.rows(), r.dropped().board_gone), (1, 1), "{:?}", r.dropped());
    }

    #[test]
    fn a_row_holds_the_step_written_and_the_latest_tip_seen_before_the_next_step_reached_the_board() {
        let mut r = confirmed();
        // A command at 1.000 s writes nothing at once; the tick writes the step at 1.006 s, and
        // it reaches the board by 1.008 s.
        r.command(1.0, c(-40.0));
        r.wrote(1.006, 1.008, c(-35.0));
        r.sample(1.05, tip(1.05, 1.0));
        r.command(1.1, c(-35.0));
        r.wrote(1.104, 1.106, c(-30.0));
        // Seen at 1.09 s (before the next step), arriving after it: still the first row's tip.
        r.sample(1.13, tip(1.09, 2.0));
        assert_eq!(r.rows(), 0, "waits for a sample seen after the period's end");
        r.sample(1.14, tip(1.12, 3.0));
        assert_eq!(r.rows(), 1);
        r.finish(1.2);
        assert_eq!(csv(&mut r), format!("{HEADER}\n0.000,-35.000,145.000,1.000,2.0000,0.0000\n0.100,-30.000,150.000,1.000,3.0000,0.0000\n"));
        assert_eq!(r.t0_s(), Some(1.0));
    }

    #[test]
    fn a_tip_that_may_have_been_seen_before_the_targets_arrived_is_not_theirs_and_none_is_used_twice() {
        let mut r = confirmed();
        r.command(1.0, c(-40.0));
        r.wrote(1.0, 1.01, c(-35.0));
        // Seen at 1.02 s at the latest, but up to 15 ms earlier: perhaps before 1.01 s.
        r.sample(1.03, Tip { seen_s: 1.02, margin_s: 0.015, mm: [1.0, 0.0] });
        r.command(1.1, c(-35.0));
        r.wrote(1.1, 1.11, c(-30.0));
        r.sample(1.2, tip(1.2, 2.0));
        assert_eq!((r.rows(), r.dropped().tip_before_targets), (0, 1));
        // The board holds the second step through three periods that write nothing, with one
        // sample: one row; the next period's only sample is the row's, and the last two saw none.
        r.command(1.2, c(-30.0));
        r.sample(1.25, tip(1.25, 3.0));
        r.command(1.3, c(-30.0));
        r.command(1.4, c(-30.0));
        r.finish(1.5);
        let d = r.dropped();
        assert_eq!((r.rows(), d.tip_used, d.no_tip, d.tip_before_targets), (1, 1, 2, 1), "{d:?}");
    }

    #[test]
    fn a_board_that_goes_away_leaves_its_open_periods_out() {
        let mut r = confirmed();
        r.command(1.0, c(-40.0));
        r.wrote(1.0, 1.002, c(-35.0));
        r.board_gone();
        r.sample(1.05, tip(1.05, 1.0));
        r.finish(1.2);
        assert_eq!((r.rows(), r.dropped().board_gone), (0, 1));
    }

    #[test]
    fn every_period_keeps_its_tip_when_commands_and_frames_lock_in_phase() {
        // The phase a 10 Hz controller and a 10 Hz tracker can settle into: each command comes
        // 5 ms before a frame, and its rate-limited step goes out 2 ms after the frame. Every
        // frame shows the previous period's targets, which the board still held: each row
        // keeps its tip.
        let mut r = confirmed();
        for k in 0..10 {
            let t = 1.095 + 0.1 * k as f64;
            r.command(t, c(-40.0 + k as f64));
            r.sample(t + 0.005, tip(t + 0.005, k as f64));
            r.wrote(t + 0.007, t + 0.008, c(-39.0 + k as f64));
        }
        r.sample(2.1, tip(2.1, 10.0));
        r.finish(2.2);
        let log = catheter_twin::log::TrialLog::parse("s.csv", &csv(&mut r)).unwrap();
        assert_eq!(log.samples.len(), 10);
        for (k, s) in log.samples.iter().enumerate() {
            // Row k: the step written at k, with the frame that came just before step k + 1.
            assert_eq!(s.servo1_deg, -39.0 + k as f64);
            assert_eq!(s.x_mm, (k + 1) as f64);
        }
    }
}
