//! The logs as the diagnosis reads them, and the surrogate's prediction of them.
//!
//! A [`Trial`] holds one log's commands, timestamps and tracked positions. The [`Predictor`]
//! runs the surrogate's windowed forward pass ([`crate::surrogate::fast`]) over any command
//! sequence, so that an operator on the commands (a latency, a gear play) can be tried by
//! predicting the trials again with the operated commands. Natively the windows run on all
//! cores (each window alone, so the bits do not depend on the split); in wasm in turn.

use std::sync::Arc;

use crate::log::{median_interval_s, TrialLog, GAP_FACTOR};
use crate::surrogate::fast::FastLstm;
use crate::surrogate::trial::{self, Context, Start};
use crate::surrogate::{predict_windowed, Scaling, Surrogate, WINDOW};

/// One trial log: per sample the time (s), the three servo values as logged (deg) and the
/// tracked tip (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct Trial {
    /// The file it came from (for messages and the report).
    pub name: String,
    /// Timestamps, s (session time: they may run on across trials).
    pub t_s: Vec<f64>,
    /// Servo1, Servo2, Servo3 per sample, deg.
    pub cmd_deg: Vec<[f64; 3]>,
    /// Tracked X, Y per sample, mm; NaN where there is none to compare with (a frame the
    /// tracker dropped, or a sample whose window reaches across a gap: [`prepare`]).
    pub obs_mm: Vec<[f64; 2]>,
    /// Samples logged without a position (frames the tracker dropped).
    pub dropped: usize,
    /// Gaps in its time stamps (rows absent).
    pub gaps: usize,
    /// Samples after a gap left out: their windows reach across it.
    pub masked: usize,
    /// Which session it belongs to (0-based; [`prepare`]).
    pub session: usize,
    /// The time stamp its session starts at in the log, s ([`Trial::t_s`] counts from there).
    pub session_start_s: f64,
}

impl Trial {
    /// The trial of a parsed log.
    pub fn of(name: &str, log: &TrialLog) -> Trial {
        Trial {
            name: name.to_string(),
            t_s: log.samples.iter().map(|s| s.t_s).collect(),
            cmd_deg: log.samples.iter().map(|s| [s.servo1_deg, s.servo2_deg, s.servo3_deg]).collect(),
            obs_mm: log.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect(),
            dropped: log.samples.iter().filter(|s| s.x_mm.is_nan() || s.y_mm.is_nan()).count(),
            gaps: 0,
            masked: 0,
            session: 0,
            session_start_s: 0.0,
        }
    }

    /// Samples with a position to compare with.
    pub fn observed(&self) -> usize {
        self.obs_mm.iter().filter(|o| is_observed(o)).count()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when the trial has no sample.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Per sample, how many consecutive samples up to it hold its command (1 where it changed).
    pub fn held_runs(&self) -> Vec<usize> {
        let mut run = 0;
        (0..self.len())
            .map(|k| {
                run = if k > 0 && self.cmd_deg[k] == self.cmd_deg[k - 1] { run + 1 } else { 1 };
                run
            })
            .collect()
    }
}

/// Whether a sample has a tracked position (every residual skips those without).
pub fn is_observed(o: &[f64; 2]) -> bool {
    !(o[0].is_nan() || o[1].is_nan())
}

/// Consecutive trials whose time stamps go backwards, or jump by more than this, belong to
/// different sessions (another day, a restarted logger): drift and offsets start again.
pub const SESSION_GAP_S: f64 = 600.0;

/// A session of the logs: consecutive trials on one clock.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Session {
    /// Its first trial's name.
    pub first: String,
    /// Its trials.
    pub trials: usize,
    /// The time stamp it starts at in the logs, s (its trials' times are read from there).
    pub start_s: f64,
}

/// What the diagnosis made of logs as a real rig writes them ([`prepare`]).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct DataNotes {
    /// Samples without a position (frames the tracker dropped), left out of every figure.
    pub dropped_samples: usize,
    /// Gaps in the time stamps: intervals over 1.5 median intervals, rows absent.
    pub gaps: usize,
    /// Samples after a gap left out, since their windows reach across it (nothing is
    /// interpolated across a gap).
    pub masked_after_gaps: usize,
    /// Samples the figures are computed on.
    pub observed_samples: usize,
    /// The median sampling interval, s.
    pub median_interval_s: f64,
    /// The sampling intervals' standard deviation, gaps aside, s.
    pub interval_jitter_s: f64,
    /// The sessions, in file order; each one's times are read from its start.
    pub sessions: Vec<Session>,
}

/// Make `trials` (in file order) ready for the diagnosis, as a real rig's logs need:
/// - after a gap in a trial's time stamps (an interval over 1.5 median intervals: rows the
///   tracker or logger lost), the `WINDOW - 1` samples whose window reaches across it have
///   their positions left out, since the commands in the gap are unknown;
/// - trials whose first time stamp is before the last one of the trial before, or more than
///   [`SESSION_GAP_S`] after it, start a new session, and every session's times are read
///   from its first time stamp, so that a drift or a time-varying offset starts again.
///
/// Frames the tracker dropped (NaN positions) stay NaN: every figure skips them.
pub fn prepare(trials: &mut [Trial]) {
    let median = median_interval_s(trials.iter().map(|t| t.t_s.as_slice())).unwrap_or(0.1);
    for t in trials.iter_mut() {
        let mut masked_until = 0;
        for k in 1..t.len() {
            if t.t_s[k] - t.t_s[k - 1] > GAP_FACTOR * median {
                t.gaps += 1;
                masked_until = k + WINDOW - 1;
            }
            if k < masked_until && is_observed(&t.obs_mm[k]) {
                t.obs_mm[k] = [f64::NAN; 2];
                t.masked += 1;
            }
        }
    }
    let (mut last_end, mut session, mut start_s): (Option<f64>, usize, f64) = (None, 0, 0.0);
    for t in trials.iter_mut() {
        let (Some(&start), Some(&end)) = (t.t_s.first(), t.t_s.last()) else { continue };
        match last_end {
            None => start_s = start,
            Some(e) if start < e || start - e > SESSION_GAP_S => {
                session += 1;
                start_s = start;
            }
            Some(_) => {}
        }
        last_end = Some(end);
        t.session = session;
        t.session_start_s = start_s;
        t.t_s.iter_mut().for_each(|x| *x -= start_s);
    }
}

/// The notes on `trials` once [`prepare`]d.
pub fn notes_of(trials: &[Trial]) -> DataNotes {
    let median = median_interval_s(trials.iter().map(|t| t.t_s.as_slice())).unwrap_or(0.0);
    let mut notes = DataNotes { median_interval_s: median, ..DataNotes::default() };
    let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
    for (i, t) in trials.iter().enumerate() {
        for w in t.t_s.windows(2) {
            let dt = w[1] - w[0];
            if dt <= GAP_FACTOR * median {
                n += 1;
                sum += dt;
                sum2 += dt * dt;
            }
        }
        notes.dropped_samples += t.dropped;
        notes.gaps += t.gaps;
        notes.masked_after_gaps += t.masked;
        notes.observed_samples += t.observed();
        if i == 0 || t.session != trials[i - 1].session {
            notes.sessions.push(Session { first: t.name.clone(), trials: 0, start_s: t.session_start_s });
        }
        notes.sessions.last_mut().expect("a session").trials += 1;
    }
    if n > 0 {
        let mean = sum / n as f64;
        notes.interval_jitter_s = libm::sqrt((sum2 / n as f64 - mean * mean).max(0.0));
    }
    notes
}

/// The surrogate's windowed prediction, ready to be run many times.
#[derive(Clone, Debug)]
pub struct Predictor {
    fast: Arc<FastLstm>,
    /// The window pass, or the stateful pass from each trial's start.
    context: Context,
    /// How a trial model's run starts (the model file's `trial_start`).
    start: Start,
    /// The model's min-max scaling (its input ranges say which commands it was trained on).
    pub scaling: Scaling,
}

impl Predictor {
    /// The predictor of a loaded surrogate.
    pub fn new(model: &Surrogate) -> Predictor {
        Predictor::in_context(model, Context::Window)
    }

    /// The predictor of a surrogate of `context`: a trial model runs each trial from its
    /// start (the warm-up at the first command, [`trial::predict_scaled`]).
    pub fn in_context(model: &Surrogate, context: Context) -> Predictor {
        Predictor { fast: model.lstm().clone(), scaling: model.scaling.clone(), context, start: Start::Warmup }
    }

    /// This predictor, a trial model's start set as `start` says: [`Start::Estimate`] makes
    /// the diagnosis choose each trial's history once, on the surrogate's own prediction
    /// ([`super::fit::Context::predicted`]), and keep it while the operators are fitted.
    pub fn starting(self, start: Start) -> Predictor {
        Predictor { start, ..self }
    }

    /// The start of each trial: [`Start::Estimate`] only for a trial model that says so.
    pub fn start(&self) -> Start {
        if self.context == Context::Trial {
            self.start
        } else {
            Start::Warmup
        }
    }

    /// A trial model's prediction of command sequences each led by `prefix[i]` commands,
    /// run from a zero state: the outputs after the prefix (mm).
    pub fn predict_after(&self, seqs: &[Vec<[f64; 3]>], prefix: &[usize]) -> Vec<Vec<[f64; 2]>> {
        let one = |(cmds, &n): (&Vec<[f64; 3]>, &usize)| {
            let mut state = self.fast.zero_state();
            let y: Vec<[f32; 2]> = cmds.iter().map(|c| self.fast.step(self.scaling.input_raw(*c), &mut state)).collect();
            y[n.min(y.len())..].iter().map(|y| self.scaling.output_mm(y[0], y[1])).collect::<Vec<_>>()
        };
        #[cfg(not(target_arch = "wasm32"))]
        {
            use rayon::prelude::*;
            seqs.par_iter().zip(prefix.par_iter()).map(one).collect()
        }
        #[cfg(target_arch = "wasm32")]
        {
            seqs.iter().zip(prefix).map(one).collect()
        }
    }

    /// The tip (mm) after every command of every trial, each from the window of the last
    /// [`WINDOW`] commands, zero padded before the trial's start: the paper's windowed model.
    /// A trial model: each from the trial's start.
    pub fn predict(&self, trials: &[Vec<[f64; 3]>]) -> Vec<Vec<[f64; 2]>> {
        if self.context == Context::Trial {
            let one = |cmds: &Vec<[f64; 3]>| {
                let x: Vec<[f32; 3]> = cmds.iter().map(|c| self.scaling.input_raw(*c)).collect();
                trial::predict_scaled(&self.fast, &x).into_iter().map(|y| self.scaling.output_mm(y[0], y[1])).collect::<Vec<_>>()
            };
            #[cfg(not(target_arch = "wasm32"))]
            {
                use rayon::prelude::*;
                return trials.par_iter().map(one).collect();
            }
            #[cfg(target_arch = "wasm32")]
            {
                return trials.iter().map(one).collect();
            }
        }
        let scaled: Vec<Vec<[f32; 3]>> = trials.iter().map(|cmds| cmds.iter().map(|c| self.scaling.input_raw(*c)).collect()).collect();
        let flat = predict_windowed(&self.fast, &self.scaling, &scaled);
        let mut out = Vec::with_capacity(trials.len());
        let mut at = 0;
        for cmds in trials {
            out.push(flat[at..at + cmds.len()].to_vec());
            at += cmds.len();
        }
        out
    }
}
