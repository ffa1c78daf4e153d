//! The shadow panel: the surrogate beside the real tip as the session runs (how far apart,
//! over how many rows), and "why does it miss?" answered from the session just run: its rows
//! diagnosed in the worker, the verdict, and the shadow again with the verdict in place.

use std::rc::Rc;

use catheter_core::diagnose::job::{Answer, Request, Verdict};
use wasm_bindgen::JsCast;
use yew::prelude::*;

use super::diagnosis::{ask, Heard, Worker};
use crate::model_set::SetRef;
use crate::store::{Action, PageRef};

#[derive(Clone, PartialEq, Default)]
enum State {
    #[default]
    Idle,
    Running(String),
    Done(Verdict, String),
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
    let on_recording = {
        let dispatch = p.dispatch.clone();
        Callback::from(move |e: Event| {
            let files = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).and_then(|i| i.files());
            let dispatch = dispatch.clone();
            wasm_bindgen_futures::spawn_local(async move {
                match crate::model_set::read_files(files).await {
                    Ok(f) if f.is_empty() => {}
                    read => dispatch.emit(Action::Replay(read)),
                }
            });
        })
    };
    let linked = page.session.setup.recording.clone();
    let replaying = page.replay.as_ref().map(|r| {
        let (k, n) = r.at();
        let state = if r.done() { "replayed".to_string() } else { format!("replaying trial {k} of {n}") };
        html! { <span id="replay-status" data-done={r.done().to_string()} data-hash={r.recording.hash.clone()}>
            {format!("recording {}: {} trials, {} rows; {state} at the page's speed", r.recording.hash, n, r.recording.rows())}
        </span> }
    });
    let asked = (page.replay.is_none()).then_some(linked).flatten().map(|h| html! {
        <p id="replay-asked" class="notice">{format!("This link replays recording {h}: choose its trial logs (the folder the bridge's --record or catheter collect wrote; catheter check DIR prints its hash).")}</p>
    });
    let recording_row = html! {
        <div class="row">
            <span class="label">{"replay a recording:"}</span>
            <label>{"trial logs "}<input id="replay-files" type="file" multiple=true accept=".csv" onchange={on_recording.clone()}/></label>
            <label>{"or a folder "}<input id="replay-folder" type="file" webkitdirectory=true onchange={on_recording}/></label>
            { for replaying }
            { for page.replay_error.clone().map(|e| html! { <span id="replay-error" class="error">{e}</span> }) }
        </div>
    };
    if sh.rows() == 0 {
        return html! {
            <section class="shadow" id="shadow-panel">
                <h2>{"The surrogate's shadow"}</h2>
                { for asked }
                { recording_row }
                <p class="hint">{"Drive the rig (or the twin) and the surrogate runs beside it, fed the same commands; or replay a recording with it."}</p>
            </section>
        };
    }
    let busy = matches!(*state, State::Running(_));
    let not_ready = sh.not_ready();
    let on_diagnose = {
        let (state, worker, dispatch, page) = (state.clone(), worker.clone(), p.dispatch.clone(), p.page.clone());
        let surrogate = p.set.0.shadow_file();
        Callback::from(move |_: MouseEvent| {
            // The session's trials as files, made when asked for (not at every redraw).
            let real = page.get().shadow.trial_files();
            state.set(State::Running(format!("{} trials", real.len())));
            let (st, dispatch) = (state.clone(), dispatch.clone());
            let on: Rc<dyn Fn(Heard)> = Rc::new(move |h| match h {
                Heard::Progress(s) => st.set(State::Running(s)),
                Heard::Answer(Answer::Done { json, calibration, verdict, .. }) => {
                    dispatch.emit(Action::Calibrated(calibration));
                    st.set(State::Done(verdict, json));
                }
                Heard::Answer(Answer::Failed(e)) | Heard::Failed(e) => st.set(State::Failed(e)),
            });
            let req = Request { real: real.clone(), reference_twin: true, surrogate: surrogate.to_vec(), ..Request::default() };
            ask(&worker, &req, on);
        })
    };
    let rmse = sh.rmse_mm().unwrap_or(f64::NAN);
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
        State::Done(v, json) => {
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
                <pre id="session-json" hidden=true>{json.clone()}</pre>
            </div> }
        }
    };
    html! {
        <section class="shadow" id="shadow-panel">
            <h2>{"The surrogate's shadow"}</h2>
            <p class="lede">
                <span class="swatch real"></span>{"the real tip "}
                <span class="swatch shadow"></span>{match sh.fed {
                    Some(crate::shadow::Fed::Twin) => "the surrogate fed the twin's commands, step by step (dashed, hollow marker). ",
                    Some(crate::shadow::Fed::Recording) => "the surrogate fed the recording's commands, row by row (dashed, hollow marker). ",
                    _ => "the surrogate fed the commands the board held, from the rows the bridge records (dashed, hollow marker). ",
                }}
                {"Shaded cells of the workspace: where the gap is largest."}
            </p>
            <p id="shadow-summary" data-rows={sh.rows().to_string()} data-fingerprint={format!("{:016x}", sh.shadows.fingerprint())} data-rmse={format!("{rmse:.4}")}>
                {format!("gap RMSE {rmse:.3} mm over {} rows of {} trials", sh.rows(), sh.trials())}
                { if sh.missed > 0 { format!("; {} rows of the bridge's did not come (the files have them: diagnose them from the panel below)", sh.missed) } else { String::new() } }
                <span class="hint">{format!(" (prediction fingerprint {:016x}: catheter validate lstm --model <the stateful surrogate> --data <the recording> prints the same)", sh.shadows.fingerprint())}</span>
            </p>
            { for sh.error.clone().map(|e| html! { <p class="error">{e}</p> }) }
            { for asked }
            { recording_row }
            { for calibrated }
            <div class="row">
                <button id="diagnose-session" onclick={on_diagnose} disabled={busy || not_ready.is_some()}>{"why does it miss? diagnose this session"}</button>
                <span class="hint">{ not_ready.unwrap_or_else(|| "its trials, against the surrogate's own validation logs (the nominal twin), in a worker".into()) }</span>
            </div>
            { verdict }
        </section>
    }
}
