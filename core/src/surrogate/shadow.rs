//! The surrogate's shadow of a rig: fed a trial's rows as they are recorded (time, the
//! commands the board held, the tip the tracker saw), it predicts each row's tip from the
//! commands alone, as [`Surrogate::predict_logs_from`] predicts the finished trial (what
//! `catheter validate` prints), bit for bit, one row at a time.
//!
//! The predictions are causal: a window model's from the last [`WINDOW`] commands, a trial
//! model's from the trial's start (its state carried, one LSTM step a row), and a calibrated
//! model's commands through its chain, which is causal as well (the chain is run again over
//! the trial's commands at each row, so a row costs O(rows) of the chain's work). A trial model
//! whose start is fitted to the trial's first second ([`Start::Estimate`], [`Start::Anchored`])
//! is provisional until that second is in: its predictions there are recomputed with each row,
//! then the history is fixed and the rows go on one step each.

use std::sync::Arc;

use super::calibration::Calibration;
use super::fast::{FastLstm, FastState};
use super::trial::{self, Context, Prefix, Start, WARMUP_STEPS};
use super::{windows, Scaling, Surrogate, WINDOW};
use crate::log::{Fingerprint, Sample};

/// The fingerprint of a sequence of predicted tips (mm), as `catheter validate` prints it and
/// the page shows it: FNV-1a over the bits of X and Y of each, in order.
pub fn fingerprint<'a>(pred_mm: impl IntoIterator<Item = &'a [f64; 2]>) -> u64 {
    let mut f = Fingerprint::new();
    for p in pred_mm {
        f.add_f64(p[0]);
        f.add_f64(p[1]);
    }
    f.finish()
}

/// A trial model's run in progress: its state after the last row, and how it started.
#[derive(Clone, Debug)]
struct Run {
    state: FastState,
    /// A fitted start's history ahead of the rows: (times, commands), deg.
    before: (Vec<f64>, Vec<[f64; 3]>),
    /// Servo2 followed Servo1 over the rows when the history was chosen (the history's own
    /// commands depend on it: [`trial::with_history`]).
    follows: bool,
    /// [`Start::Anchored`]'s shift, mm.
    offset_mm: [f64; 2],
}

/// One trial's shadow (see the module doc).
#[derive(Clone, Debug)]
pub struct Shadow {
    lstm: Arc<FastLstm>,
    scaling: Scaling,
    calibration: Calibration,
    context: Context,
    start: Start,
    t_s: Vec<f64>,
    cmd_deg: Vec<[f64; 3]>,
    logged_mm: Vec<[f64; 2]>,
    /// A window model's scaled inputs (uncalibrated).
    scaled: Vec<[f32; 3]>,
    pred_mm: Vec<[f64; 2]>,
    run: Option<Run>,
}

impl Shadow {
    /// The shadow of `model` run as `context` says (a trial model's start as `start` says).
    pub fn new(model: &Surrogate, context: Context, start: Start) -> Shadow {
        Shadow {
            lstm: model.lstm().clone(),
            scaling: model.scaling.clone(),
            calibration: model.calibration.clone(),
            context,
            start,
            t_s: Vec::new(),
            cmd_deg: Vec::new(),
            logged_mm: Vec::new(),
            scaled: Vec::new(),
            pred_mm: Vec::new(),
            run: None,
        }
    }

    /// The next row of the trial: its tip is predicted from the commands so far.
    pub fn push(&mut self, s: &Sample) {
        self.t_s.push(s.t_s);
        self.cmd_deg.push([s.servo1_deg, s.servo2_deg, s.servo3_deg]);
        self.logged_mm.push([s.x_mm, s.y_mm]);
        match self.context {
            Context::Window => {
                let p = self.window_prediction();
                self.pred_mm.push(p);
            }
            Context::Trial if self.start == Start::Warmup => self.warmup_step(),
            Context::Trial => self.estimated_step(),
        }
    }

    /// Every row's predicted tip so far, mm (a fitted start's first second may still change).
    pub fn predicted_mm(&self) -> &[[f64; 2]] {
        &self.pred_mm
    }

    /// Every row's logged tip so far, mm.
    pub fn logged_mm(&self) -> &[[f64; 2]] {
        &self.logged_mm
    }

    /// Every row's time so far, s.
    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }

    /// Row `k` as it was fed.
    pub fn row(&self, k: usize) -> Sample {
        let ([servo1_deg, servo2_deg, servo3_deg], [x_mm, y_mm]) = (self.cmd_deg[k], self.logged_mm[k]);
        Sample { t_s: self.t_s[k], servo1_deg, servo2_deg, servo3_deg, x_mm, y_mm }
    }

    /// Rows so far.
    pub fn len(&self) -> usize {
        self.pred_mm.len()
    }

    /// No row yet.
    pub fn is_empty(&self) -> bool {
        self.pred_mm.is_empty()
    }

    /// The rows whose predictions are final: all of them, but a fitted start's until its
    /// first second is in.
    pub fn settled(&self) -> usize {
        if self.context == Context::Trial && self.start.estimates_history() && self.run.is_none() {
            0
        } else {
            self.pred_mm.len()
        }
    }

    /// The row's gap |logged - predicted|, mm (`None` where the tip was not logged).
    pub fn gap_mm(&self, k: usize) -> Option<f64> {
        let (r, p) = (self.logged_mm.get(k)?, self.pred_mm.get(k)?);
        (r[0].is_finite() && r[1].is_finite()).then(|| libm::hypot(r[0] - p[0], r[1] - p[1]))
    }

    /// The model's network input for the last row, with `before` (times, commands) ahead of
    /// the rows through the chain.
    fn last_input(&self, before: Option<(&[f64], &[[f64; 3]])>) -> [f32; 3] {
        let last = *self.cmd_deg.last().expect("a row");
        if self.calibration.is_empty() {
            return self.scaling.input_raw(last);
        }
        let through = match before {
            None => self.calibration.commands(&self.t_s, &self.cmd_deg),
            Some((t, c)) => {
                let t: Vec<f64> = t.iter().chain(&self.t_s).copied().collect();
                let c: Vec<[f64; 3]> = c.iter().chain(&self.cmd_deg).copied().collect();
                self.calibration.commands(&t, &c)
            }
        };
        self.scaling.input_raw(*through.last().expect("a row"))
    }

    /// The network's output `y` at time `t_s` as a tip, mm.
    fn tip(&self, y: [f32; 2], t_s: f64) -> [f64; 2] {
        let p = self.scaling.output_mm(y[0], y[1]);
        if self.calibration.is_empty() {
            p
        } else {
            self.calibration.tip(p, t_s)
        }
    }

    /// A window model: the window of the last [`WINDOW`] inputs, zero padded.
    fn window_prediction(&mut self) -> [f64; 2] {
        let t = *self.t_s.last().expect("a row");
        let mut scratch = self.lstm.zero_state();
        let end = self.cmd_deg.len() - 1;
        let x: [[f32; 3]; WINDOW] = if self.calibration.is_empty() {
            self.scaled.push(self.scaling.input_raw(self.cmd_deg[end]));
            core::array::from_fn(|k| windows::window_sample(end, k).map_or([0.0; 3], |i| self.scaled[i]))
        } else {
            let through = self.calibration.commands(&self.t_s, &self.cmd_deg);
            core::array::from_fn(|k| windows::window_sample(end, k).map_or([0.0; 3], |i| self.scaling.input_raw(through[i])))
        };
        let y = self.lstm.window_in(&x, &mut scratch);
        self.tip(y, t)
    }

    /// A trial model from the warm-up: the first row starts the run, each later row one step.
    fn warmup_step(&mut self) {
        let t = *self.t_s.last().expect("a row");
        let x = self.last_input(None);
        let mut run = match self.run.take() {
            Some(r) => r,
            None => {
                let mut state = self.lstm.zero_state();
                for _ in 0..WARMUP_STEPS {
                    self.lstm.step(x, &mut state);
                }
                Run { state, before: (Vec::new(), Vec::new()), follows: true, offset_mm: [0.0; 2] }
            }
        };
        let y = self.lstm.step(x, &mut run.state);
        self.run = Some(run);
        let p = self.tip(y, t);
        self.pred_mm.push(p);
    }

    /// A trial model whose start is fitted to the first second: provisional (the whole trial
    /// again) until the second is in, then the chosen history's run goes on a step a row.
    fn estimated_step(&mut self) {
        let follows = super::operators::servo2_follows(&self.cmd_deg);
        if let Some(mut run) = self.run.take().filter(|r| r.follows == follows) {
            let x = self.last_input(Some((&run.before.0, &run.before.1)));
            let y = self.lstm.step(x, &mut run.state);
            let p = self.tip(y, *self.t_s.last().expect("a row"));
            self.pred_mm.push([p[0] + run.offset_mm[0], p[1] + run.offset_mm[1]]);
            self.run = Some(run);
            return;
        }
        // The whole trial so far, as the batch predicts it.
        self.pred_mm = trial::predict_deg(&self.lstm, &self.scaling, &self.calibration, &self.t_s, &self.cmd_deg, self.start, &self.logged_mm);
        self.run = None;
        let t0 = self.t_s[0];
        let second_in = *self.t_s.last().expect("a row") - t0 >= trial::ESTIMATE_S - 1e-9;
        if second_in {
            self.fix_history(follows);
        }
    }

    /// The first second is in: fix the history the batch chose and carry its state.
    fn fix_history(&mut self, follows: bool) {
        let n = trial::estimate_samples(&self.t_s);
        let (k, _) =
            trial::estimate_history(&self.lstm, &self.scaling, &self.calibration, &self.t_s, &self.cmd_deg, &self.logged_mm, self.start == Start::Anchored);
        let (x, _) = trial::prefixed_inputs(&self.scaling, &self.calibration, &self.t_s, &self.cmd_deg, Prefix::History(k));
        let mut state = self.lstm.zero_state();
        for x in &x {
            self.lstm.step(*x, &mut state);
        }
        let offset_mm = if self.start == Start::Anchored {
            // The batch's prediction before its shift, over the first second.
            let unshifted = trial::predict_prefixed(&self.lstm, &self.scaling, &self.calibration, &self.t_s, &self.cmd_deg, Prefix::History(k));
            trial::anchor_offset_mm(&unshifted, &self.logged_mm, n)
        } else {
            [0.0; 2]
        };
        let (t, c, h) = trial::with_history(&self.scaling, &self.t_s, &self.cmd_deg, k);
        self.run = Some(Run { state, before: (t[..h].to_vec(), c[..h].to_vec()), follows, offset_mm });
    }
}

/// Shadows of several trials, each by its file name, kept in name order (the order
/// `catheter validate` reads a folder in).
#[derive(Clone, Debug)]
pub struct Shadows {
    model: Surrogate,
    context: Context,
    start: Start,
    /// (trial file, its shadow), by name.
    pub trials: Vec<(String, Shadow)>,
}

impl Shadows {
    /// No trial yet; each runs `model` as `context` and `start` say.
    pub fn new(model: Surrogate, context: Context, start: Start) -> Shadows {
        Shadows { model, context, start, trials: Vec::new() }
    }

    /// The next row of trial `file` (a new trial starts its own shadow).
    pub fn push(&mut self, file: &str, s: &Sample) {
        let k = match self.trials.binary_search_by(|(n, _)| n.as_str().cmp(file)) {
            Ok(k) => k,
            Err(k) => {
                self.trials.insert(k, (file.to_string(), Shadow::new(&self.model, self.context, self.start)));
                k
            }
        };
        self.trials[k].1.push(s);
    }

    /// Rows over all trials.
    pub fn rows(&self) -> usize {
        self.trials.iter().map(|(_, s)| s.len()).sum()
    }

    /// The RMSE of the gap over every logged row so far, mm (`None` before one).
    pub fn rmse_mm(&self) -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        for (_, s) in &self.trials {
            for k in 0..s.len() {
                if let Some(g) = s.gap_mm(k) {
                    sum += g * g;
                    n += 1;
                }
            }
        }
        (n > 0).then(|| libm::sqrt(sum / n as f64))
    }

    /// The fingerprint of every prediction, trial by trial in name order ([`fingerprint`]).
    pub fn fingerprint(&self) -> u64 {
        fingerprint(self.trials.iter().flat_map(|(_, s)| s.predicted_mm()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::TrialLog;
    use crate::protocol::{self, ProtocolSet};
    use crate::rig::effects::{Effects, ServoId};
    use crate::surrogate::operators::{CommandKind, Operator, PositionKind};
    use crate::surrogate::weights;

    fn shipped() -> Surrogate {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm_trial.safetensors")).unwrap();
        weights::from_bytes(&bytes, None).unwrap().0
    }

    fn calibrated(mut s: Surrogate) -> Surrogate {
        s.calibration = Calibration {
            operators: vec![
                Operator::Command { kind: CommandKind::Latency, servo: None, theta: 0.2, mid_deg: 0.0, speed_deg_s: None },
                Operator::Command { kind: CommandKind::Backlash, servo: Some(ServoId::S1), theta: 3.0, mid_deg: -45.0, speed_deg_s: None },
                Operator::Position { kind: PositionKind::Offset, theta: vec![0.4, -0.3], centre_mm: [0.0, 0.0] },
            ],
            names: vec!["latency".into(), "backlash".into(), "camera_offset".into()],
        };
        s
    }

    fn logs() -> Vec<TrialLog> {
        let effects = Effects::parse("hysteresis,latency").unwrap();
        protocol::collect_named(ProtocolSet::Test, 3, 5, &effects).into_iter().map(|(_, l)| l).take(2).collect()
    }

    /// The shadow of each trial, row by row, has the batch's bits.
    fn check(model: &Surrogate, context: Context, start: Start) {
        let logs = logs();
        let batch = model.predict_logs_from(context, start, &logs);
        let mut shadows = Shadows::new(model.clone(), context, start);
        for (k, l) in logs.iter().enumerate() {
            for s in &l.samples {
                shadows.push(&format!("t{k}.csv"), s);
            }
        }
        let streamed: Vec<[f64; 2]> = shadows.trials.iter().flat_map(|(_, s)| s.predicted_mm().iter().copied()).collect();
        assert_eq!(streamed.len(), batch.len());
        for (i, (a, b)) in streamed.iter().zip(&batch).enumerate() {
            assert!(
                a[0].to_bits() == b[0].to_bits() && a[1].to_bits() == b[1].to_bits(),
                "{context} {start} calibrated {}: row {i}: {a:?} vs {b:?}",
                !model.calibration.is_empty()
            );
        }
        assert_eq!(shadows.fingerprint(), fingerprint(&batch));
        assert!(shadows.rmse_mm().is_some_and(|r| r > 0.0 && r < 10.0));
    }

    #[test]
    fn the_shadow_row_by_row_is_the_batch_prediction_bit_for_bit() {
        let plain = shipped();
        let cal = calibrated(plain.clone());
        for model in [&plain, &cal] {
            check(model, Context::Window, Start::Warmup);
            for start in [Start::Warmup, Start::Estimate, Start::Anchored] {
                check(model, Context::Trial, start);
            }
        }
    }

    #[test]
    fn trials_are_kept_by_name_and_a_fitted_start_settles_after_its_first_second() {
        let model = shipped();
        let log = &logs()[0];
        let mut s = Shadows::new(model.clone(), Context::Trial, Start::Estimate);
        for row in &log.samples[..5] {
            s.push("b.csv", row);
        }
        s.push("a.csv", &log.samples[0]);
        assert_eq!(s.trials.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(), ["a.csv", "b.csv"]);
        assert_eq!(s.trials[1].1.settled(), 0, "within the first second nothing is final");
        for row in &log.samples[5..20] {
            s.push("b.csv", row);
        }
        assert_eq!(s.trials[1].1.settled(), 20);
        assert_eq!(s.rows(), 21);
    }
}
