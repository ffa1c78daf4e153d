//! The diagnosis as one job, as the page's worker runs it: a [`Request`] of logs (or of effects
//! to make example logs with on the twin) and the surrogate's file, an [`Answer`] with the
//! report's HTML body and the JSON `catheter diagnose --json` writes. Serde types, so that the
//! page sends a request and reads an answer without linking the diagnosis itself.

use serde::{Deserialize, Serialize};

use super::{check_inputs, report, DiagnoseConfig, Diagnoser};
use crate::log::{ServoRanges, TrialLog};
use crate::protocol::{self, ProtocolSet};
use crate::rig::effects::Effects;
use crate::surrogate::weights;

/// A diagnosis to run.
#[derive(Serialize, Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// The rig's logs: (file name, CSV text).
    pub real: Vec<(String, String)>,
    /// Reference logs the surrogate is known to fit, if any.
    pub reference: Option<Vec<(String, String)>>,
    /// Instead of logs: make them on the twin with these effects on top of the nominal ones
    /// (50 test trials, seed 3), against 50 nominal reference trials (seed 2).
    pub example: Option<String>,
    /// Without reference logs: make them on the nominal twin, as `catheter collect --protocol
    /// test --seed 2` writes them (the shipped surrogate's own validation logs).
    #[serde(default)]
    pub reference_twin: bool,
    /// The surrogate to diagnose: its `lstm.safetensors`.
    pub surrogate: Vec<u8>,
}

/// The answer: the report's HTML body and the diagnosis as JSON, or an error.
#[derive(Serialize, Deserialize, Debug)]
pub enum Answer {
    /// The report (with the stages' timings) and the JSON `catheter diagnose --json` writes
    /// (without them).
    Done {
        /// The report's HTML body.
        body: String,
        /// The diagnosis.
        json: String,
        /// The operators the verdict puts in place around the surrogate (`catheter calibrate`'s
        /// chain; empty for `none`).
        calibration: crate::surrogate::calibration::Calibration,
        /// The verdict in short, for a page to show without reading the JSON.
        verdict: Verdict,
    },
    /// Why there is no diagnosis.
    Failed(String),
}

/// A diagnosis's verdict in short.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The effect named, `none` or `cannot_tell`.
    pub name: String,
    /// Its fitted parameters, `key=value` (units in the keys).
    pub params: Vec<String>,
    /// How much of the held-out gap it removes (0-1), when an effect is named.
    pub shrink: Option<f64>,
    /// The held-out RMSE before it, and after it where one is named, mm.
    pub rmse_mm: (f64, Option<f64>),
}

impl Verdict {
    /// The verdict of `d`.
    pub fn of(d: &super::Diagnosis) -> Verdict {
        let winner = d.effects.iter().find(|e| e.name == d.verdict);
        Verdict {
            name: d.verdict.clone(),
            params: d.verdict_params.iter().map(|(k, v)| format!("{k}={v}")).collect(),
            shrink: winner.map(|w| w.shrink),
            rmse_mm: (d.baseline_rmse_mm, winner.map(|w| w.rmse_after_mm)),
        }
    }
}

type Logs = Vec<(String, TrialLog)>;

fn parse_all(files: &[(String, String)]) -> Result<Logs, String> {
    let mut logs = files
        .iter()
        .map(|(n, t)| TrialLog::parse_lenient(n, t, &ServoRanges::RIG).map(|(l, _)| (n.clone(), l)).map_err(|e| e.to_string()))
        .collect::<Result<Logs, _>>()?;
    logs.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(logs)
}

/// The logs as CSV text (numbers rounded as in the files), so that `catheter diagnose` on the
/// written files gives the same numbers.
fn as_written(logs: Logs) -> Vec<(String, String)> {
    logs.into_iter().map(|(n, l)| (n, l.to_csv())).collect()
}

/// Run `req`: `progress` hears each stage's name, `now_s` is the clock the stages are timed by.
pub fn run(req: Request, mut progress: impl FnMut(&str), now_s: &dyn Fn() -> f64) -> Answer {
    match run_inner(req, &mut progress, now_s) {
        Ok((body, json, calibration, verdict)) => Answer::Done { body, json, calibration, verdict },
        Err(e) => Answer::Failed(e),
    }
}

fn run_inner(
    mut req: Request,
    progress: &mut dyn FnMut(&str),
    now_s: &dyn Fn() -> f64,
) -> Result<(String, String, crate::surrogate::calibration::Calibration, Verdict), String> {
    if let Some(list) = req.example.take() {
        progress("making the example logs on the twin");
        let effects = Effects::parse(&format!("hysteresis,{list}")).map_err(|e| format!("effects: {e}"))?;
        let n = ProtocolSet::Test.default_trials();
        req.real = as_written(protocol::collect_named(ProtocolSet::Test, n, 3, &effects));
        req.reference = Some(as_written(protocol::collect_named(ProtocolSet::Test, n, 2, &Effects::nominal())));
    }
    if req.real.is_empty() {
        return Err("choose the rig's trial logs (CSV) first".into());
    }
    let made_reference = req.reference_twin && req.reference.as_ref().is_none_or(Vec::is_empty);
    if made_reference {
        progress("making the reference logs on the nominal twin (catheter collect --protocol test --seed 2)");
        let n = ProtocolSet::Test.default_trials();
        req.reference = Some(as_written(protocol::collect_as_files(ProtocolSet::Test, n, 2, &Effects::nominal())));
    }
    let (model, meta) = weights::from_bytes(&req.surrogate, None).map_err(|e| format!("the surrogate: {e}"))?;
    let real = parse_all(&req.real)?;
    let trials = check_inputs(&model, &real).map_err(|e| e.to_string())?;
    let reference = match &req.reference {
        Some(r) if !r.is_empty() => Some(check_inputs(&model, &parse_all(r)?).map_err(|e| format!("reference logs: {e}"))?),
        _ => None,
    };
    let start = now_s();
    // A stateful model runs as its file says (context and start), as `catheter diagnose` runs it.
    let mut cfg = DiagnoseConfig::default().for_model(&meta).map_err(|e| format!("the surrogate: {e}"))?;
    if made_reference {
        // The reference logs made here are the nominal twin's, whose servos' speed is known
        // (as catheter collect records it).
        cfg.reference_servo_speed_deg_s = Some(crate::rig::RigParams::default().servo_speed_deg_s());
    }
    let mut d = Diagnoser::new(&model, trials, reference, cfg);
    let mut timings = Vec::new();
    let mut k = 0;
    while let Some(stage) = d.next_stage() {
        k += 1;
        progress(&format!("{k}/{}: {stage}", d.stages()));
        let t = now_s();
        d.step();
        timings.push((stage, now_s() - t));
    }
    let t = now_s();
    let mut out = d.finish();
    let calibration = crate::surrogate::calibration::Calibration::of(&out);
    let verdict = Verdict::of(&out);
    timings.push(("judge on held-out trials, regions".into(), now_s() - t));
    let json = serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?;
    timings.push(("total (in the browser's worker)".into(), now_s() - start));
    out.timings_s = timings;
    Ok((report::body(&out), json, calibration, verdict))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_without_logs_or_with_a_bad_surrogate_is_answered_with_why() {
        let surrogate = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm.safetensors")).unwrap();
        let failed = |req: Request| match run(req, |_| {}, &|| 0.0) {
            Answer::Failed(why) => why,
            Answer::Done { .. } => panic!("a diagnosis"),
        };
        assert!(failed(Request { surrogate: surrogate.clone(), ..Default::default() }).contains("logs"));
        let real = vec![("a.csv".to_string(), "t_s,servo1_deg\n0,1\n".to_string())];
        assert!(failed(Request { real: real.clone(), surrogate: b"not weights".to_vec(), ..Default::default() }).contains("the surrogate"));
        let why = failed(Request { real, surrogate, ..Default::default() });
        assert!(why.contains("a.csv"), "the bad log is named: {why}");
        // The request as the page writes it reads back, and refuses fields it does not know.
        let json = serde_json::to_string(&Request { example: Some("latency".into()), surrogate: vec![1, 2], ..Default::default() }).unwrap();
        assert!(serde_json::from_str::<Request>(&json).is_ok());
        assert!(serde_json::from_str::<Request>(&json.replacen('{', r#"{"extra":1,"#, 1)).is_err());
    }
}
