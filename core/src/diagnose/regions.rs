//! Where the gap lies: the residual (logged minus predicted, mm) broken down by what it may
//! depend on, its correlation with the commands' motion at lags, and its spectrum.

use std::collections::BTreeMap;

use serde::Serialize;

use super::data::{is_observed, Trial};
use super::sq;
use crate::surrogate::WINDOW;

/// One bin of one breakdown.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Region {
    /// What the breakdown is by (`servo1_deg`, `servo3_deg`, `servo1_direction`,
    /// `servo1_speed_deg_s`, `command`, `since_reversal_s`, `since_start_s`, `workspace_mm`).
    pub by: String,
    /// The bin (`-55..-25`, `up`, `held`, `x 10..20 y -10..0`).
    pub bin: String,
    /// Samples in it.
    pub samples: usize,
    /// RMSE of its samples (both axes), mm.
    pub rmse_mm: f64,
    /// Its share of the squared error.
    pub share: f64,
    /// Its share of the samples (a share above it: the bin is worse than average).
    pub sample_share: f64,
}

/// One bin before and after an operator, on the held-out trials.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RegionChange {
    /// As [`Region::by`].
    pub by: String,
    /// As [`Region::bin`].
    pub bin: String,
    /// Samples in it.
    pub samples: usize,
    /// RMSE before, mm.
    pub rmse_before_mm: f64,
    /// RMSE after, mm.
    pub rmse_after_mm: f64,
}

/// The residual's correlation with one servo's motion (its command's change per sample).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LagCorrelation {
    /// 1 or 3.
    pub servo: u8,
    /// `x` or `y`.
    pub axis: String,
    /// Lags, s: positive when the residual follows the motion.
    pub lags_s: Vec<f64>,
    /// Pearson correlation at each lag.
    pub corr: Vec<f64>,
    /// The lag of the largest |correlation|, s.
    pub peak_lag_s: f64,
    /// The correlation there.
    pub peak_corr: f64,
}

/// Residual power in one frequency band (both axes, mean removed per trial).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Band {
    /// Lower edge, Hz.
    pub from_hz: f64,
    /// Upper edge, Hz.
    pub to_hz: f64,
    /// Mean square of the residual in the band, mm^2.
    pub power_mm2: f64,
}

/// One trial's time series for the report's figure.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// Trial name.
    pub name: String,
    /// Time from the trial's start, s.
    pub t_s: Vec<f64>,
    /// Servo1 and Servo3, deg.
    pub servo_deg: Vec<[f64; 2]>,
    /// |residual| before, mm.
    pub before_mm: Vec<f64>,
    /// |residual| after, mm.
    pub after_mm: Vec<f64>,
}

impl Trace {
    /// The trace of trial `t` with predictions `before` and `after`.
    pub fn of(t: &Trial, before: &[[f64; 2]], after: &[[f64; 2]]) -> Trace {
        let err = |p: &[[f64; 2]]| t.obs_mm.iter().zip(p).map(|(o, q)| libm::hypot(o[0] - q[0], o[1] - q[1])).collect();
        Trace {
            name: t.name.clone(),
            t_s: t.t_s.iter().map(|x| x - t.t_s[0]).collect(),
            servo_deg: t.cmd_deg.iter().map(|c| [c[0], c[2]]).collect(),
            before_mm: err(before),
            after_mm: err(after),
        }
    }
}

fn range_bin(x: f64, edges: &[f64]) -> String {
    for w in edges.windows(2) {
        if x < w[1] {
            return format!("{}..{}", w[0], w[1]);
        }
    }
    format!(">={}", edges[edges.len() - 1])
}

/// The bins of every breakdown a sample falls in.
fn sample_bins(t: &Trial, k: usize, run: usize, since_rev: Option<f64>) -> Vec<(&'static str, String)> {
    let c = t.cmd_deg[k];
    let du = if k > 0 { c[0] - t.cmd_deg[k - 1][0] } else { 0.0 };
    let dt = if k > 0 { t.t_s[k] - t.t_s[k - 1] } else { 0.1 };
    let speed = du.abs() / dt.max(1e-9);
    let cell = |v: f64| {
        let lo = (v / 10.0).floor() * 10.0;
        format!("{lo}..{}", lo + 10.0)
    };
    let o = t.obs_mm[k];
    vec![
        ("servo1_deg", range_bin(c[0], &[-175.0, -145.0, -115.0, -85.0, -55.0, -25.0, 5.0, 35.0, 65.0, 85.0])),
        ("servo3_deg", range_bin(c[2], &[0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 88.0])),
        (
            "servo1_direction",
            (if du > 0.0 {
                "up"
            } else if du < 0.0 {
                "down"
            } else {
                "still"
            })
            .to_string(),
        ),
        ("servo1_speed_deg_s", if speed == 0.0 { "0".to_string() } else { range_bin(speed, &[0.0, 10.0, 25.0, 50.0]) }),
        ("command", (if run >= WINDOW { "held" } else { "moving" }).to_string()),
        ("since_reversal_s", since_rev.map(|s| range_bin(s, &[0.0, 0.5, 1.0, 2.0, 5.0])).unwrap_or_else(|| "no reversal yet".into())),
        ("since_start_s", range_bin(t.t_s[k] - t.t_s[0], &[0.0, 1.0, 2.0, 5.0, 10.0])),
        ("workspace_mm", format!("x {} y {}", cell(o[0]), cell(o[1]))),
    ]
}

/// Walk the samples of trials `idx` with their bins and squared errors (both axes) of each
/// prediction set; `f(bins, errors)`.
fn walk(trials: &[Trial], idx: &[usize], preds: &[&[Vec<[f64; 2]>]], mut f: impl FnMut(Vec<(&'static str, String)>, Vec<f64>)) {
    for (j, &i) in idx.iter().enumerate() {
        let t = &trials[i];
        let runs = t.held_runs();
        let (mut last_dir, mut rev_t) = (0.0f64, None::<f64>);
        for (k, &run) in runs.iter().enumerate() {
            if k > 0 {
                let du = t.cmd_deg[k][0] - t.cmd_deg[k - 1][0];
                if du != 0.0 {
                    if last_dir != 0.0 && du.signum() != last_dir {
                        rev_t = Some(t.t_s[k]);
                    }
                    last_dir = du.signum();
                }
            }
            let o = t.obs_mm[k];
            if !is_observed(&o) {
                continue;
            }
            let e: Vec<f64> = preds.iter().map(|p| sq(o[0] - p[j][k][0]) + sq(o[1] - p[j][k][1])).collect();
            f(sample_bins(t, k, run, rev_t.map(|r| t.t_s[k] - r)), e);
        }
    }
}

/// (breakdown, bin) -> (samples, summed squared error per prediction set).
type Tally = BTreeMap<(&'static str, String), (usize, Vec<f64>)>;

/// Per bin of every breakdown over trials `idx`: its samples and the summed squared error of
/// each prediction set (`preds` indexed like `idx`); the sample count and the first set's
/// summed squared error.
fn tally(trials: &[Trial], idx: &[usize], preds: &[&[Vec<[f64; 2]>]]) -> (Tally, usize, f64) {
    let mut acc = Tally::new();
    let (mut n, mut total) = (0, 0.0);
    walk(trials, idx, preds, |bins, e| {
        n += 1;
        total += e[0];
        for b in bins {
            let a = acc.entry(b).or_insert_with(|| (0, vec![0.0; e.len()]));
            a.0 += 1;
            for (s, x) in a.1.iter_mut().zip(&e) {
                *s += x;
            }
        }
    });
    (acc, n, total)
}

/// RMSE (both axes) of `m` samples summing `sse`.
fn rmse(sse: f64, m: usize) -> f64 {
    (sse / (2 * m) as f64).sqrt()
}

/// Every breakdown's bins over trials `idx` (`pred` indexed like the trials), ranked by
/// their share of the squared error.
pub fn regions(trials: &[Trial], pred: &[Vec<[f64; 2]>], idx: &[usize]) -> Vec<Region> {
    let p: Vec<Vec<[f64; 2]>> = idx.iter().map(|&i| pred[i].clone()).collect();
    let (acc, n, total) = tally(trials, idx, &[&p]);
    let mut out: Vec<Region> = acc
        .into_iter()
        .map(|((by, bin), (m, s))| Region {
            by: by.to_string(),
            bin,
            samples: m,
            rmse_mm: rmse(s[0], m),
            share: if total > 0.0 { s[0] / total } else { 0.0 },
            sample_share: m as f64 / n.max(1) as f64,
        })
        .collect();
    out.sort_by(|a, b| b.share.total_cmp(&a.share).then_with(|| a.by.cmp(&b.by)).then_with(|| a.bin.cmp(&b.bin)));
    out
}

/// Every bin's RMSE before and after over trials `idx` (`before`, `after` indexed like `idx`),
/// by breakdown and bin.
pub fn changes(trials: &[Trial], idx: &[usize], before: &[Vec<[f64; 2]>], after: &[Vec<[f64; 2]>]) -> Vec<RegionChange> {
    tally(trials, idx, &[before, after])
        .0
        .into_iter()
        .map(|((by, bin), (m, s))| RegionChange { by: by.to_string(), bin, samples: m, rmse_before_mm: rmse(s[0], m), rmse_after_mm: rmse(s[1], m) })
        .collect()
}

/// Lags of the correlation, samples.
const MAX_LAG: i64 = 10;

/// The residual's correlation with each servo's motion, per axis, at lags `-10..=10` samples.
pub fn lag_correlation(trials: &[Trial], pred: &[Vec<[f64; 2]>], idx: &[usize]) -> Vec<LagCorrelation> {
    let dt = super::median_interval_s(trials);
    let mut out = Vec::new();
    for (servo, col) in [(1u8, 0usize), (3, 2)] {
        for (axis, a) in [("x", 0usize), ("y", 1)] {
            let mut corr = Vec::new();
            for lag in -MAX_LAG..=MAX_LAG {
                let (mut sx, mut sy, mut sxx, mut syy, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
                for &i in idx {
                    let t = &trials[i];
                    for k in 1..t.len() as i64 {
                        let j = k - lag;
                        if j < 1 || j >= t.len() as i64 {
                            continue;
                        }
                        let (k, j) = (k as usize, j as usize);
                        if !is_observed(&t.obs_mm[k]) {
                            continue;
                        }
                        let r = t.obs_mm[k][a] - pred[i][k][a];
                        let v = t.cmd_deg[j][col] - t.cmd_deg[j - 1][col];
                        sx += r;
                        sy += v;
                        sxx += r * r;
                        syy += v * v;
                        sxy += r * v;
                        n += 1.0;
                    }
                }
                let cov = sxy / n - sx / n * sy / n;
                let den = ((sxx / n - sq(sx / n)) * (syy / n - sq(sy / n))).sqrt();
                corr.push(if n > 1.0 && den > 0.0 { cov / den } else { 0.0 });
            }
            let (peak, &pc) = corr.iter().enumerate().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs())).expect("lags");
            out.push(LagCorrelation {
                servo,
                axis: axis.into(),
                lags_s: (-MAX_LAG..=MAX_LAG).map(|l| l as f64 * dt).collect(),
                corr,
                peak_lag_s: (peak as i64 - MAX_LAG) as f64 * dt,
                peak_corr: pc,
            });
        }
    }
    out
}

/// The residual's power in bands up to the Nyquist frequency: a periodogram per trial and
/// axis (mean removed), summed by band and averaged over samples (Parseval: the bands add up
/// to the residual's variance about each trial's mean).
pub fn spectrum(trials: &[Trial], pred: &[Vec<[f64; 2]>], idx: &[usize]) -> Vec<Band> {
    let dt = super::median_interval_s(trials);
    let nyquist = 0.5 / dt;
    let edges: Vec<f64> = [0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0].iter().map(|f| f * nyquist / 5.0).chain([nyquist * 1.0001]).collect();
    let mut power = vec![0.0; edges.len() - 1];
    let mut samples = 0usize;
    for &i in idx {
        let t = &trials[i];
        let n = t.len();
        for a in 0..2 {
            // Without a position the residual counts as the mean (nothing is interpolated).
            let seen = t.observed().max(1);
            let mean = t.obs_mm.iter().zip(&pred[i]).filter(|(o, _)| is_observed(o)).map(|(o, p)| o[a] - p[a]).sum::<f64>() / seen as f64;
            let r: Vec<f64> = t.obs_mm.iter().zip(&pred[i]).map(|(o, p)| if is_observed(o) { o[a] - p[a] } else { mean }).collect();
            for f in 0..n {
                let (mut re, mut im) = (0.0, 0.0);
                for (k, v) in r.iter().enumerate() {
                    let ph = -2.0 * core::f64::consts::PI * (f * k) as f64 / n as f64;
                    re += (v - mean) * libm::cos(ph);
                    im += (v - mean) * libm::sin(ph);
                }
                let hz = if f <= n / 2 { f } else { n - f } as f64 / (n as f64 * dt);
                if let Some(b) = edges.windows(2).position(|w| hz >= w[0] && hz < w[1]) {
                    power[b] += (re * re + im * im) / n as f64;
                }
            }
        }
        samples += 2 * t.observed();
    }
    edges.windows(2).zip(power).map(|(w, p)| Band { from_hz: w[0], to_hz: w[1].min(nyquist), power_mm2: p / samples.max(1) as f64 }).collect()
}
