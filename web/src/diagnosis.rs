//! The diagnosis as the page runs it: in a Web Worker (`worker.js` calls [`diagnose_json`]),
//! so that the page stays responsive while the surrogate runs thousands of windows.

use catheter_core::diagnose::{self, report, DiagnoseConfig, Diagnoser};
use catheter_core::log::TrialLog;
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::Effects;
use catheter_core::surrogate::weights;
use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

/// What the page asks the worker for.
#[derive(Serialize, Deserialize, Debug, Default)]
pub struct Request {
    /// The rig's logs: (file name, CSV text).
    pub real: Vec<(String, String)>,
    /// Reference logs the surrogate is known to fit, if any.
    pub reference: Option<Vec<(String, String)>>,
    /// Instead of logs: make them on the twin with these effects on top of the nominal ones
    /// (50 test trials, seed 3), against 50 nominal reference trials (seed 2).
    pub example: Option<String>,
    /// The surrogate to diagnose (its `lstm.safetensors`), when the page runs a set other
    /// than the shipped one; `None`: the shipped surrogate, embedded in the worker too.
    #[serde(default)]
    pub surrogate: Option<Vec<u8>>,
}

/// What the worker answers: the report's HTML body and the diagnosis as JSON, or an error.
#[derive(Serialize, Deserialize, Debug)]
pub enum Answer {
    /// The report and the JSON `catheter diagnose --json` writes (without its timings).
    Done {
        /// The report's HTML body.
        body: String,
        /// The diagnosis.
        json: String,
    },
    /// Why there is no diagnosis.
    Failed(String),
}

type Logs = Vec<(String, TrialLog)>;

fn parse_all(files: &[(String, String)]) -> Result<Logs, String> {
    let mut logs = files
        .iter()
        .map(|(n, t)| TrialLog::parse_lenient(n, t, &catheter_core::log::ServoRanges::RIG).map(|(l, _)| (n.clone(), l)).map_err(|e| e.to_string()))
        .collect::<Result<Logs, _>>()?;
    logs.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(logs)
}

/// The logs as CSV text (numbers rounded as in the files), so that `catheter diagnose` on the
/// written files gives the same numbers.
fn as_written(logs: Vec<(String, TrialLog)>) -> Vec<(String, String)> {
    logs.into_iter().map(|(n, l)| (n, l.to_csv())).collect()
}

/// Run a request; `progress` hears each stage's name.
pub fn run(req: Request, mut progress: impl FnMut(&str)) -> Answer {
    match run_inner(req, &mut progress) {
        Ok((body, json)) => Answer::Done { body, json },
        Err(e) => Answer::Failed(e),
    }
}

fn run_inner(mut req: Request, progress: &mut dyn FnMut(&str)) -> Result<(String, String), String> {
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
    let shipped = crate::models()?;
    let own = match req.surrogate.take() {
        Some(b) => Some(weights::from_bytes(&b, None).map_err(|e| format!("the page's surrogate: {e}"))?.0),
        None => None,
    };
    let model = own.as_ref().unwrap_or(&shipped.surrogate);
    let real = parse_all(&req.real)?;
    let trials = diagnose::check_inputs(model, &real).map_err(|e| e.to_string())?;
    let reference = match &req.reference {
        Some(r) if !r.is_empty() => Some(diagnose::check_inputs(model, &parse_all(r)?).map_err(|e| format!("reference logs: {e}"))?),
        _ => None,
    };
    let now_s = || js_sys::Date::now() / 1000.0;
    let start = now_s();
    let mut d = Diagnoser::new(model, trials, reference, DiagnoseConfig::default());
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
    timings.push(("judge on held-out trials, regions".into(), now_s() - t));
    let json = serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?;
    timings.push(("total (in the browser's worker)".into(), now_s() - start));
    out.timings_s = timings;
    Ok((report::body(&out), json))
}

/// The worker's entry: a [`Request`] as JSON in, an [`Answer`] as JSON out; `progress` is
/// called with each stage's name.
#[wasm_bindgen]
pub fn diagnose_json(request: &str, progress: &js_sys::Function) -> String {
    let answer = match serde_json::from_str::<Request>(request) {
        Ok(req) => run(req, |s| {
            let _ = progress.call1(&JsValue::NULL, &JsValue::from_str(s));
        }),
        Err(e) => Answer::Failed(format!("bad request: {e}")),
    };
    serde_json::to_string(&answer).unwrap_or_default()
}
