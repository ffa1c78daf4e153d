//! Fitting the candidate operators on the fitting trials and judging them on the held-out ones.
//!
//! A command operator changes the surrogate's input, so its exact effect needs the surrogate
//! run again. To search its parameter cheaply the prediction is first linearised:
//! `p'(k) ~ p(k) + J_s(k) Delta_s(k)`, where `J_s(k)` (mm/deg) is the response at sample `k`
//! to the servo's whole window shifted by one degree (central differences, two extra runs per
//! servo) and `Delta_s(k)` the operator's change of that servo's command at `k`. A grid over
//! the linearised objective finds the basin (and, for a servo effect, the servo); a
//! golden-section search on the exact surrogate polishes the parameter. Position operators are linear in their parameters and fitted by
//! least squares. Every candidate is then judged by its exact error on the held-out trials.

use super::data::{is_observed, Predictor, Trial};
use super::sq;
use crate::rig::effects::ServoId;
use crate::surrogate::operators::command_change;
use crate::surrogate::operators::{self, PositionKind};
pub use crate::surrogate::operators::{chain_commands, chain_tip, position_corrected, CommandKind, Operator};
use crate::surrogate::trial;

/// Shift of a servo for the response `J_s`, deg (central differences at +-this).
const JACOBIAN_STEP_DEG: f64 = 1.0;
/// Golden-section iterations of the exact polish.
const POLISH_ITERATIONS: usize = 7;

/// What the fit works on: the trials, the surrogate, its prediction and its response to each
/// servo, and which trials fit and which judge.
pub struct Context {
    /// The surrogate.
    pub predictor: Predictor,
    /// Every trial.
    pub trials: Vec<Trial>,
    /// The surrogate's prediction of every sample, mm.
    pub base: Vec<Vec<[f64; 2]>>,
    /// `J_s(k)` for Servo1 (with Servo2) and Servo3, mm/deg.
    pub response: [Vec<Vec<[f64; 2]>>; 2],
    /// Trials the parameters are fitted on.
    pub fit: Vec<usize>,
    /// Trials the candidates are judged on.
    pub held: Vec<usize>,
    /// The surrogate's residual's integrated autocorrelation time on the held-out trials,
    /// samples: how many samples make one independent one.
    pub correlation_samples: f64,
    /// Operators always in place after the candidate: effects named in earlier rounds, then
    /// what the surrogate lacks on its own rig (fitted on reference logs). Commands pass them
    /// in this order; predicted positions in the reverse one.
    pub prior: Vec<Operator>,
    /// With a trial model that estimates its start ([`trial::Start::Estimate`]): each trial's
    /// history ([`trial::Prefix::History`]), chosen once on the surrogate's prediction with
    /// `prior` in place and kept for every candidate, so that a fit does not jump where
    /// another history would win.
    pub histories: Option<Vec<usize>>,
    /// The rig's servo speed where it is known, deg/s: the latency is then fitted on servos
    /// that slew at it ([`operators::slewed_delay`]).
    pub servo_speed_deg_s: Option<f64>,
}

/// The mid-range of a servo from the model's input scaling (the neutral pulse of a hobby servo).
pub fn mid_range_deg(p: &Predictor, s: ServoId) -> f64 {
    let c = if s == ServoId::S1 { 0 } else { 2 };
    0.5 * (p.scaling.input_min_deg[c] + p.scaling.input_max_deg[c])
}

impl Context {
    /// The trials predicted with `prior` in place, without the servos' responses (enough
    /// for [`Self::sse`] of the surrogate as it is).
    pub fn predicted(predictor: Predictor, trials: Vec<Trial>, fit: Vec<usize>, held: Vec<usize>, prior: Vec<Operator>) -> Self {
        let all: Vec<usize> = (0..trials.len()).collect();
        let cmds: Vec<Vec<[f64; 3]>> = trials.iter().map(|t| t.cmd_deg.clone()).collect();
        let mut ctx = Context {
            predictor,
            trials,
            base: Vec::new(),
            response: [Vec::new(), Vec::new()],
            fit,
            held,
            correlation_samples: 1.0,
            prior,
            histories: None,
            servo_speed_deg_s: None,
        };
        if !ctx.predictor.start().estimates_history() {
            ctx.base = ctx.predict_commands(&all, &cmds);
            return ctx;
        }
        // Every history for every trial; each trial keeps its best one and its prediction.
        let fitted: Vec<usize> = ctx.trials.iter().map(|t| trial::estimate_samples(&t.t_s)).collect();
        let mut candidates: Vec<Vec<(f64, Vec<[f64; 2]>)>> = vec![Vec::with_capacity(trial::HISTORIES); ctx.trials.len()];
        for k in 0..trial::HISTORIES {
            ctx.histories = Some(vec![k; ctx.trials.len()]);
            for (i, p) in ctx.predict_commands(&all, &cmds).into_iter().enumerate() {
                candidates[i].push((trial::start_misfit(&p, &ctx.trials[i].obs_mm, fitted[i]), p));
            }
        }
        let (histories, base) = candidates.into_iter().map(trial::best_history).unzip();
        (ctx.histories, ctx.base) = (Some(histories), base);
        ctx
    }

    /// Predict every trial and the response to each servo, with `prior` in place.
    pub fn new(predictor: Predictor, trials: Vec<Trial>, fit: Vec<usize>, held: Vec<usize>, prior: Vec<Operator>) -> Self {
        let mut ctx = Context::predicted(predictor, trials, fit, held, prior);
        let all: Vec<usize> = (0..ctx.trials.len()).collect();
        let cmds: Vec<Vec<[f64; 3]>> = ctx.trials.iter().map(|t| t.cmd_deg.clone()).collect();
        let response = [ServoId::S1, ServoId::S3].map(|s| {
            let shifted = |d: f64| -> Vec<Vec<[f64; 2]>> {
                let moved: Vec<Vec<[f64; 3]>> = cmds
                    .iter()
                    .map(|c| {
                        let z: Vec<f64> = operators::servo_sequence(c, s).iter().map(|u| u + d).collect();
                        operators::with_sequence(c, s, &z)
                    })
                    .collect();
                ctx.predict_commands(&all, &moved)
            };
            let (up, down) = (shifted(JACOBIAN_STEP_DEG), shifted(-JACOBIAN_STEP_DEG));
            up.iter()
                .zip(&down)
                .map(|(u, d)| u.iter().zip(d).map(|(a, b)| core::array::from_fn(|i| (a[i] - b[i]) / (2.0 * JACOBIAN_STEP_DEG))).collect())
                .collect()
        });
        ctx.response = response;
        let white = sq(super::white_noise_mm(&ctx, &ctx.held));
        ctx.correlation_samples = autocorrelation_samples(&ctx.trials, &ctx.base, &ctx.held, white);
        ctx
    }

    /// The surrogate's prediction of trials `idx` from commands `cmds` (one sequence per
    /// trial of `idx`), with the prior operators in place after them.
    /// A trial's history (if [`Self::histories`]) leads its commands through the chain.
    pub fn predict_commands(&self, idx: &[usize], cmds: &[Vec<[f64; 3]>]) -> Vec<Vec<[f64; 2]>> {
        let mut pred = match &self.histories {
            None => {
                let through: Vec<Vec<[f64; 3]>> = idx.iter().zip(cmds).map(|(&i, c)| chain_commands(&self.prior, &self.trials[i].t_s, c)).collect();
                self.predictor.predict(&through)
            }
            Some(h) => {
                let (mut seqs, mut lead) = (Vec::with_capacity(idx.len()), Vec::with_capacity(idx.len()));
                for (&i, c) in idx.iter().zip(cmds) {
                    let (t, full, n) = trial::with_history(&self.predictor.scaling, &self.trials[i].t_s, c, h[i]);
                    seqs.push(chain_commands(&self.prior, &t, &full));
                    lead.push(n);
                }
                self.predictor.predict_after(&seqs, &lead)
            }
        };
        for (&i, p) in idx.iter().zip(pred.iter_mut()) {
            for (q, &ts) in p.iter_mut().zip(&self.trials[i].t_s) {
                *q = chain_tip(&self.prior, *q, ts);
            }
        }
        pred
    }

    /// Sum of squared errors of `pred` (one per sample of the trials `idx`) and the sample count.
    pub fn sse(&self, idx: &[usize], pred: &[Vec<[f64; 2]>]) -> (f64, usize) {
        let mut s = 0.0;
        let mut n = 0;
        for (&i, p) in idx.iter().zip(pred) {
            for (o, q) in self.trials[i].obs_mm.iter().zip(p).filter(|(o, _)| is_observed(o)) {
                s += sq(o[0] - q[0]) + sq(o[1] - q[1]);
                n += 1;
            }
        }
        (s, n)
    }

    /// The surrogate's prediction of trials `idx` unchanged.
    pub fn base_of(&self, idx: &[usize]) -> Vec<Vec<[f64; 2]>> {
        idx.iter().map(|&i| self.base[i].clone()).collect()
    }
}

/// The integrated autocorrelation time `1 + 2 sum_l rho(l)` of the residual's smooth part
/// (both axes, each trial's mean removed; `rho` normalised by the variance less the tracker's
/// white variance `white_mm2` per axis, so that white noise does not shorten it), summed while
/// `rho(l)` stays above 0.05 (at most 100 lags).
pub fn autocorrelation_samples(trials: &[Trial], pred: &[Vec<[f64; 2]>], idx: &[usize], white_mm2: f64) -> f64 {
    let res: Vec<Vec<[f64; 2]>> = idx
        .iter()
        .map(|&i| {
            // Samples without a position count as zero residual (nothing is interpolated).
            let r: Vec<Option<[f64; 2]>> = trials[i].obs_mm.iter().zip(&pred[i]).map(|(o, p)| is_observed(o).then(|| [o[0] - p[0], o[1] - p[1]])).collect();
            let n = r.iter().flatten().count().max(1) as f64;
            let m = [r.iter().flatten().map(|v| v[0]).sum::<f64>() / n, r.iter().flatten().map(|v| v[1]).sum::<f64>() / n];
            r.iter().map(|v| v.map_or([0.0; 2], |v| [v[0] - m[0], v[1] - m[1]])).collect()
        })
        .collect();
    let c = |lag: usize| -> f64 { res.iter().map(|r| (lag..r.len()).map(|k| r[k][0] * r[k - lag][0] + r[k][1] * r[k - lag][1]).sum::<f64>()).sum() };
    let samples: usize = idx.iter().map(|&i| trials[i].observed()).sum();
    let c0 = c(0) - 2.0 * white_mm2 * samples as f64;
    if c0 <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for lag in 1..=100 {
        let rho = c(lag) / c0;
        if rho < 0.05 {
            break;
        }
        tau += 2.0 * rho;
    }
    tau
}

impl CommandKind {
    /// The grid the linearised search scans: (lowest, highest, step).
    fn grid(self) -> (f64, f64, f64) {
        match self {
            CommandKind::Latency => (0.0, 0.6, 0.025),
            CommandKind::Backlash | CommandKind::CoupledPlay => (0.0, 20.0, 0.25),
            // As wide as the play's: a dead band moves the tip only where the commands change
            // by less than it, so one that moves the tip 0.5 mm RMS over the test protocol is
            // about 8 deg wide (1 deg moves it 0.01 mm).
            CommandKind::Deadband => (0.0, 20.0, 0.125),
            CommandKind::Gain => (-25.0, 25.0, 0.5),
            CommandKind::Offset => (-10.0, 10.0, 0.25),
        }
    }
}

impl Operator {
    /// The prediction of trials `idx` with the operator in place (before the context's prior),
    /// exactly.
    pub fn predict(&self, ctx: &Context, idx: &[usize]) -> Vec<Vec<[f64; 2]>> {
        match self {
            Operator::Identity => ctx.base_of(idx),
            Operator::Position { kind, theta, centre_mm } => idx
                .iter()
                .map(|&i| {
                    let t = &ctx.trials[i];
                    ctx.base[i].iter().zip(&t.t_s).map(|(p, &ts)| position_corrected(*kind, theta, *centre_mm, *p, ts)).collect()
                })
                .collect(),
            _ => {
                let cmds: Vec<Vec<[f64; 3]>> =
                    idx.iter().map(|&i| self.commands(&ctx.trials[i].t_s, &ctx.trials[i].cmd_deg).expect("command operator")).collect();
                ctx.predict_commands(idx, &cmds)
            }
        }
    }
}

/// Linearised sum of squared errors over the fitting trials of a change of the commands:
/// `sum |obs - base - J_1 D_1 - J_3 D_3|^2`, `D_s` the change of servo `s` per sample.
fn linear_sse(ctx: &Context, change: impl Fn(&Trial) -> [Vec<f64>; 2]) -> f64 {
    let mut s = 0.0;
    for &i in &ctx.fit {
        let t = &ctx.trials[i];
        let d = change(t);
        for k in (0..t.len()).filter(|&k| is_observed(&t.obs_mm[k])) {
            let mut q = ctx.base[i][k];
            for (si, ds) in d.iter().enumerate() {
                if let Some(&dk) = ds.get(k) {
                    let j = ctx.response[si][i][k];
                    q = [q[0] + j[0] * dk, q[1] + j[1] * dk];
                }
            }
            s += sq(t.obs_mm[k][0] - q[0]) + sq(t.obs_mm[k][1] - q[1]);
        }
    }
    s
}

/// The change of each servo's command the command operator `op` makes on a trial.
fn command_delta(op: &Operator, t: &Trial) -> [Vec<f64>; 2] {
    let Operator::Command { kind, servo, theta, mid_deg, .. } = *op else { unreachable!("a command operator") };
    match (kind, servo) {
        (CommandKind::Latency, _) | (_, None) => {
            let d = op.commands(&t.t_s, &t.cmd_deg).expect("a command operator");
            [d.iter().zip(&t.cmd_deg).map(|(a, b)| a[0] - b[0]).collect(), d.iter().zip(&t.cmd_deg).map(|(a, b)| a[2] - b[2]).collect()]
        }
        (k, Some(s)) => {
            let u = operators::servo_sequence(&t.cmd_deg, s);
            let z = command_change(k, &u, theta, mid_deg);
            let d: Vec<f64> = z.iter().zip(&u).map(|(a, b)| a - b).collect();
            if s == ServoId::S1 {
                [d, Vec::new()]
            } else {
                [Vec::new(), d]
            }
        }
    }
}

/// How many of the linearised scan's best local minima are checked on the exact surrogate.
pub const EXACT_CHECKS: usize = 3;

/// The linearised grid search of a one-parameter command operator: its local minima, best
/// first, at most [`EXACT_CHECKS`] of them, as (linearised SSE, parameter).
pub fn linear_fit(ctx: &Context, kind: CommandKind, servo: Option<ServoId>) -> Vec<(f64, f64)> {
    let (lo, hi, step) = kind.grid();
    let n = ((hi - lo) / step).round() as usize;
    let scan: Vec<(f64, f64)> = (0..=n)
        .map(|g| {
            let theta = lo + step * g as f64;
            let op = op_of(ctx, kind, servo, theta);
            (linear_sse(ctx, |t| command_delta(&op, t)), theta)
        })
        .collect();
    let mut minima: Vec<(f64, f64)> =
        (0..scan.len()).filter(|&g| (g == 0 || scan[g].0 <= scan[g - 1].0) && (g + 1 == scan.len() || scan[g].0 < scan[g + 1].0)).map(|g| scan[g]).collect();
    minima.sort_by(|a, b| a.0.total_cmp(&b.0));
    minima.truncate(EXACT_CHECKS);
    minima
}

/// Polish a linearised fit with a golden-section search on the exact surrogate, within one
/// grid step of it.
pub fn polish(ctx: &Context, kind: CommandKind, servo: Option<ServoId>, theta0: f64) -> Operator {
    let (lo, hi, step) = kind.grid();
    let exact = |theta: f64| exact_sse(ctx, kind, servo, theta);
    op_of(ctx, kind, servo, golden((theta0 - step).max(lo), (theta0 + step).min(hi), POLISH_ITERATIONS, exact))
}

fn op_of(ctx: &Context, kind: CommandKind, servo: Option<ServoId>, theta: f64) -> Operator {
    let mid_deg = servo.map(|s| mid_range_deg(&ctx.predictor, s)).unwrap_or(0.0);
    Operator::Command { kind, servo, theta, mid_deg, speed_deg_s: ctx.servo_speed_deg_s.filter(|_| kind == CommandKind::Latency) }
}

/// The fitting trials' SSE with the operator in place, on the exact surrogate.
fn exact_sse(ctx: &Context, kind: CommandKind, servo: Option<ServoId>, theta: f64) -> f64 {
    ctx.sse(&ctx.fit, &op_of(ctx, kind, servo, theta).predict(ctx, &ctx.fit)).0
}

/// Fit a command operator on the servo (or, for the latency, all servos) where its
/// linearised fit is best, then polish it. The linearisation misleads where the change it
/// makes is large (a dead band many degrees wide): the best few minima of its scan are
/// checked on the exact surrogate first, and the best of them is polished.
pub fn fit_command(ctx: &Context, kind: CommandKind, servos: &[Option<ServoId>]) -> Operator {
    let (servo, minima) = servos
        .iter()
        .map(|&s| (s, linear_fit(ctx, kind, s)))
        .min_by(|a, b| a.1.first().map_or(f64::INFINITY, |m| m.0).total_cmp(&b.1.first().map_or(f64::INFINITY, |m| m.0)))
        .expect("at least one servo");
    let theta = match minima.as_slice() {
        [] => kind.grid().0,
        [(_, only)] => *only,
        _ => minima.iter().map(|&(_, th)| (exact_sse(ctx, kind, servo, th), th)).min_by(|a, b| a.0.total_cmp(&b.0)).expect("minima").1,
    };
    polish(ctx, kind, servo, theta)
}

/// Golden-section search for the minimum of `f` on `[a, b]`; the best point seen.
fn golden(mut a: f64, mut b: f64, iterations: usize, f: impl Fn(f64) -> f64) -> f64 {
    const R: f64 = 0.618_033_988_749_894_8;
    let (mut c, mut d) = (b - R * (b - a), a + R * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - R * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + R * (b - a);
            fd = f(d);
        }
    }
    if fc < fd {
        c
    } else {
        d
    }
}

/// Least squares `min |A x - y|^2` by the normal equations (small `x`), with a tiny ridge so
/// that a column of zeros gives zero rather than a failure.
pub fn least_squares(rows: impl Iterator<Item = (Vec<f64>, f64)>, m: usize) -> Vec<f64> {
    let mut ata = vec![0.0; m * m];
    let mut aty = vec![0.0; m];
    for (a, y) in rows {
        for i in 0..m {
            aty[i] += a[i] * y;
            for j in 0..m {
                ata[i * m + j] += a[i] * a[j];
            }
        }
    }
    let scale = (0..m).map(|i| ata[i * m + i]).fold(0.0, f64::max).max(1e-300);
    for i in 0..m {
        ata[i * m + i] += 1e-12 * scale;
    }
    solve(ata, aty, m)
}

/// Solve the symmetric positive system `a x = b` (Gaussian elimination with partial pivoting).
fn solve(mut a: Vec<f64>, mut b: Vec<f64>, m: usize) -> Vec<f64> {
    for col in 0..m {
        let piv = (col..m).max_by(|&i, &j| a[i * m + col].abs().total_cmp(&a[j * m + col].abs())).expect("rows");
        if a[piv * m + col].abs() < 1e-300 {
            continue;
        }
        for k in 0..m {
            a.swap(col * m + k, piv * m + k);
        }
        b.swap(col, piv);
        for r in col + 1..m {
            let f = a[r * m + col] / a[col * m + col];
            for k in col..m {
                a[r * m + k] -= f * a[col * m + k];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| a[r * m + k] * x[k]).sum();
        x[r] = if a[r * m + r].abs() < 1e-300 { 0.0 } else { (b[r] - s) / a[r * m + r] };
    }
    x
}

/// Fit Prandtl-Ishlinskii weights by linearised least squares on each servo, and keep the
/// servo where they fit best (the other's weights are zero).
pub fn fit_hysteresis(ctx: &Context, thresholds_deg: &[f64]) -> Operator {
    let m = thresholds_deg.len();
    let fit_servo = |si: usize, servo: ServoId| -> (Vec<f64>, f64) {
        let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
        for &i in &ctx.fit {
            let t = &ctx.trials[i];
            let u = operators::servo_sequence(&t.cmd_deg, servo);
            let plays: Vec<Vec<f64>> = thresholds_deg.iter().map(|r| operators::play(&u, 2.0 * r).iter().zip(&u).map(|(p, x)| p - x).collect()).collect();
            for k in (0..t.len()).filter(|&k| is_observed(&t.obs_mm[k])) {
                for axis in 0..2 {
                    let j = ctx.response[si][i][k][axis];
                    rows.push((plays.iter().map(|d| j * d[k]).collect(), t.obs_mm[k][axis] - ctx.base[i][k][axis]));
                }
            }
        }
        let x = least_squares(rows.iter().cloned(), m);
        let sse: f64 = rows.iter().map(|(a, y)| sq(y - a.iter().zip(&x).map(|(a, w)| a * w).sum::<f64>())).sum();
        (x, sse)
    };
    let (w1, s1) = fit_servo(0, ServoId::S1);
    let (w3, s3) = fit_servo(1, ServoId::S3);
    let weights = if s1 <= s3 { [w1, vec![0.0; m]] } else { [vec![0.0; m], w3] };
    Operator::Hysteresis { thresholds_deg: thresholds_deg.to_vec(), weights }
}

/// Fit a position operator by least squares on the fitting trials; the distortion's centre
/// by a shrinking pattern search around the middle of the predicted workspace.
pub fn fit_position(ctx: &Context, kind: PositionKind) -> Operator {
    let fit_at = |c: [f64; 2]| -> (Vec<f64>, f64) {
        let m = operators::features(kind, [0.0, 0.0], 0.0, c).len();
        let rows = ctx.fit.iter().flat_map(|&i| {
            let t = &ctx.trials[i];
            (0..t.len()).filter(|&k| is_observed(&t.obs_mm[k])).flat_map(move |k| {
                let p = ctx.base[i][k];
                let f = operators::features(kind, p, t.t_s[k], c);
                (0..2).map(move |axis| (f.iter().map(|v| v[axis]).collect::<Vec<f64>>(), t.obs_mm[k][axis] - p[axis]))
            })
        });
        let theta = least_squares(rows, m);
        let mut s = 0.0;
        for &i in &ctx.fit {
            let t = &ctx.trials[i];
            for k in (0..t.len()).filter(|&k| is_observed(&t.obs_mm[k])) {
                let q = position_corrected(kind, &theta, c, ctx.base[i][k], t.t_s[k]);
                s += sq(t.obs_mm[k][0] - q[0]) + sq(t.obs_mm[k][1] - q[1]);
            }
        }
        (theta, s)
    };
    let mut centre = [0.0, 0.0];
    if kind == PositionKind::Distortion {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for &i in &ctx.fit {
            for p in &ctx.base[i] {
                for a in 0..2 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        // The centre stays within the workspace widened by half its size on each side (a
        // vanishing distortion is as good anywhere, and must not walk away).
        let size = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0);
        let inside = |c: [f64; 2]| (0..2).all(|a| c[a] >= lo[a] - 0.5 * size && c[a] <= hi[a] + 0.5 * size);
        let mut step = 0.25 * size;
        let mut best = fit_at(centre).1;
        let mut moves = 0;
        while step > 0.05 && moves < 200 {
            let mut moved = false;
            for d in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
                let c = [centre[0] + step * d[0], centre[1] + step * d[1]];
                if !inside(c) {
                    continue;
                }
                moves += 1;
                let s = fit_at(c).1;
                if s < best {
                    best = s;
                    centre = c;
                    moved = true;
                }
            }
            if !moved {
                step *= 0.5;
            }
        }
    }
    let (theta, _) = fit_at(centre);
    Operator::Position { kind, theta, centre_mm: centre }
}
