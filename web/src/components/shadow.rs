//! The shadow panel: the surrogate beside the real tip as the session runs (how far apart,
//! over how many rows), and "why does it miss?" answered from the session just run: its rows
//! diagnosed in the worker, the verdict, and the shadow again with the verdict in place.

use std::rc::Rc;

use catheter_core::diagnose::job::{Answer, Request};
use yew::prelude::*;

use super::diagnosis::{ask, Heard, Worker};
use crate::model_set::SetRef;
use crate::store::{Action, PageRef};

/// The verdict as the panel shows it, read from the diagnosis's JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// The effect named, `none` or `cannot_tell`.
    pub name: String,
    /// Its parameters, `key=value` (units in the keys).
    pub params: Vec<String>,
    /// How much of the held-out gap it removes (0-1).
    pub shrink: Option<f64>,
    /// Held-out RMSE before and after it, mm.
    pub rmse_mm: (f64, Option<f64>),
    /// The diagnosis's JSON, as `catheter diagnose --json` writes it.
    pub json: String,
}

impl Verdict {
    /// Read from `catheter diagnose --json`'s text.
    pub fn of(json: &str) -> Result<Verdict, String> {
        let v: serde_json::Value = serde_json::from_str(json).map_err(|e| format!("the diagnosis's JSON: {e}"))?;
        let name = v["verdict"].as_str().unwrap_or("?").to_string();
        let params = v["verdict_params"].as_object().map(|m| m.iter().map(|(k, x)| format!("{k}={x}")).collect()).unwrap_or_default();
        let winner = v["effects"].as_array().and_then(|e| e.iter().find(|e| e["name"] == name.as_str()));
        Ok(Verdict {
            params,
            shrink: winner.and_then(|w| w["shrink"].as_f64()),
            rmse_mm: (v["baseline_rmse_mm"].as_f64().unwrap_or(f64::NAN), winner.and_then(|w| w["rmse_after_mm"].as_f64())),
            name,
            json: json.to_string(),
        })
    }
}

#[derive(Clone, PartialEq, Default)]
enum State {
    #[default]
    Idle,
    Running(String),
    Done(Verdict),
    Failed(String),
}

/// Properties of [`ShadowPanel`].
#[derive(Properties, PartialEq, Clone)]
pub struct ShadowProps {
    /// The page, whose shadow is shown.
    pub page: PageRef,
    /// The model set: its stateful surrogate's file is the one diagnosed.
    pub set: SetRef,
    /// Sends the page actions.
    pub dispatch: Callback<Action>,
}

/// The shadow panel (shown once the session has rows).
#[function_component(ShadowPanel)]
pub fn shadow_panel(p: &ShadowProps) -> Html {
    let state = use_state(State::default);
    let worker = use_mut_ref(|| None::<Worker>);
    let page = p.page.get();
    let sh = &page.shadow;
    if sh.rows() == 0 {
        return html! {};
    }
    let busy = matches!(*state, State::Running(_));
    let not_ready = sh.not_ready();
    let on_diagnose = {
        let (state, worker, dispatch) = (state.clone(), worker.clone(), p.dispatch.clone());
        let real = sh.trial_files();
        let surrogate = p.set.0.shadow_file();
        Callback::from(move |_: MouseEvent| {
            state.set(State::Running(format!("{} trials", real.len())));
            let (st, dispatch) = (state.clone(), dispatch.clone());
            let on: Rc<dyn Fn(Heard)> = Rc::new(move |h| match h {
                Heard::Progress(s) => st.set(State::Running(s)),
                Heard::Answer(Answer::Done { json, calibration, .. }) => match Verdict::of(&json) {
                    Ok(v) => {
                        dispatch.emit(Action::Calibrated(calibration));
                        st.set(State::Done(v));
                    }
                    Err(e) => st.set(State::Failed(e)),
                },
                Heard::Answer(Answer::Failed(e)) | Heard::Failed(e) => st.set(State::Failed(e)),
            });
            let req = Request { real: real.clone(), reference_twin: true, surrogate: surrogate.to_vec(), ..Request::default() };
            ask(&worker, &req, on);
        })
    };
    let rmse = sh.shadows.rmse_mm().unwrap_or(f64::NAN);
    let calibrated = sh.calibrated.as_ref().map(|(c, names)| {
        let r = c.rmse_mm().unwrap_or(f64::NAN);
        html! { <p id="shadow-calibrated" data-rmse={format!("{r:.4}")}>
            <span class="swatch calibrated"></span>{format!("with the verdict in place ({}): RMSE {r:.3} mm over the same rows, against {rmse:.3} mm without", names.join(", "))}
        </p> }
    });
    let verdict = match &*state {
        State::Idle => html! {},
        State::Running(s) => html! { <p id="session-progress">{format!("diagnosing the session… {s}")}</p> },
        State::Failed(e) => html! { <p id="session-error" class="error">{e.clone()}</p> },
        State::Done(v) => {
            let what = match v.name.as_str() {
                "none" => "nothing the surrogate lacks: the gap is its own error".to_string(),
                n if n == catheter_core::diagnose::CANNOT_TELL => "cannot tell: see the report below (the diagnosis panel) for why".to_string(),
                n => format!(
                    "{n} ({}), which removes {} of the held-out gap ({:.3} -> {} mm)",
                    v.params.join(", "),
                    v.shrink.map_or("?".into(), |s| format!("{:.0} %", 100.0 * s)),
                    v.rmse_mm.0,
                    v.rmse_mm.1.map_or("?".into(), |r| format!("{r:.3}"))
                ),
            };
            let next = if v.name == "none" {
                "The surrogate fits this rig: a miss here is the controller's."
            } else {
                "Next: `catheter calibrate --real DIR` on the recording puts it in place for good, and `catheter sim2real` fine-tunes the controller on it."
            };
            html! { <div id="session-verdict" data-verdict={v.name.clone()} data-params={v.params.join(" ")} data-shrink={v.shrink.map(|s| format!("{s:.4}")).unwrap_or_default()}>
                <p><strong>{"Why it misses: "}</strong>{what}</p>
                <p class="hint">{next}</p>
                <pre id="session-json" hidden=true>{v.json.clone()}</pre>
            </div> }
        }
    };
    html! {
        <section class="shadow" id="shadow-panel">
            <h2>{"The surrogate's shadow"}</h2>
            <p class="lede">
                <span class="swatch real"></span>{"the real tip "}
                <span class="swatch shadow"></span>{"the surrogate fed the same commands (dashed, hollow marker), from the rows as the recording holds them. "}
                {"Shaded cells of the workspace: where the gap is largest."}
            </p>
            <p id="shadow-summary" data-rows={sh.rows().to_string()} data-fingerprint={format!("{:016x}", sh.shadows.fingerprint())} data-rmse={format!("{rmse:.4}")}>
                {format!("gap RMSE {rmse:.3} mm over {} rows of {} trials", sh.rows(), sh.lines.len())}
                { if sh.missed > 0 { format!("; {} rows of the bridge's did not come (the files have them: diagnose them from the panel below)", sh.missed) } else { String::new() } }
                <span class="hint">{format!(" (prediction fingerprint {:016x}: catheter validate lstm --model <the stateful surrogate> --data <the recording> prints the same)", sh.shadows.fingerprint())}</span>
            </p>
            { for sh.error.clone().map(|e| html! { <p class="error">{e}</p> }) }
            { for calibrated }
            <div class="row">
                <button id="diagnose-session" onclick={on_diagnose} disabled={busy || not_ready.is_some()}>{"why does it miss? diagnose this session"}</button>
                <span class="hint">{ not_ready.unwrap_or_else(|| "its trials, against the surrogate's own validation logs (the nominal twin), in a worker".into()) }</span>
            </div>
            { verdict }
        </section>
    }
}
