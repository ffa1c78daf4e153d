//! The diagnosis panel: drop trial logs from the rig (and, optionally, reference logs the
//! surrogate is known to fit), or make example logs on the twin, and see the report
//! `catheter diagnose --report` writes, computed in the browser with the same code (in a Web
//! Worker, by the crate `diagnosis-worker`: its own wasm module, loaded when a diagnosis runs).

use std::cell::RefCell;
use std::rc::Rc;

use catheter_core::diagnose::report;
use gloo::events::EventListener;
use wasm_bindgen::JsCast;
use yew::prelude::*;

use crate::model_set::SetRef;
use catheter_core::diagnose::job::{Answer, Request};

/// What the panel shows.
#[derive(Clone, PartialEq, Default)]
enum State {
    #[default]
    Idle,
    Running(String),
    Done {
        body: String,
        json: String,
    },
    Failed(String),
}

/// The chosen files of an `<input type=file multiple>`: (name, text).
async fn read_files(input: Option<web_sys::HtmlInputElement>) -> Result<Vec<(String, String)>, String> {
    let files = crate::model_set::read_files(input.and_then(|i| i.files())).await?;
    files.into_iter().map(|(n, b)| String::from_utf8(b).map(|t| (n.clone(), t)).map_err(|_| format!("{n}: not text"))).collect()
}

/// GET `url` as text.
async fn fetch_text(url: &str) -> Result<String, String> {
    let b = crate::model_set::fetch_bytes(url).await?.ok_or_else(|| format!("{url}: not found"))?;
    String::from_utf8(b).map_err(|_| format!("{url}: not text"))
}

/// The trial logs the bridge that served the page recorded (`/sessions`), those long enough
/// for the diagnosis (two windows); and how many were too short.
async fn bridge_logs(token: &str) -> Result<(Vec<(String, String)>, usize), String> {
    let list: catheter_wire::SessionList =
        serde_json::from_str(&fetch_text(&format!("sessions?token={token}")).await?).map_err(|e| format!("the bridge's list: {e}"))?;
    let mut out = Vec::new();
    let mut short = 0;
    for f in list.files {
        let name = f.name;
        let text = fetch_text(&format!("sessions/{name}?token={token}")).await?;
        // The header, then at least two windows of rows.
        if text.lines().filter(|l| !l.trim().is_empty()).count() > 2 * catheter_core::surrogate::WINDOW {
            out.push((name, text));
        } else {
            short += 1;
        }
    }
    Ok((out, short))
}

/// The worker and the listener that hears it (kept alive together).
pub type Worker = (web_sys::Worker, EventListener);

/// What the worker says.
pub enum Heard {
    /// A stage's name.
    Progress(String),
    /// The answer.
    Answer(Answer),
    /// It could not be asked, or its answer could not be read.
    Failed(String),
}

/// Send `req` to the worker (started on first use); what it says goes to `on`.
pub fn ask(worker: &Rc<RefCell<Option<Worker>>>, req: &Request, on: Rc<dyn Fn(Heard)>) {
    let mut slot = worker.borrow_mut();
    if slot.is_none() {
        let opts = web_sys::WorkerOptions::new();
        opts.set_type(web_sys::WorkerType::Module);
        let w = match web_sys::Worker::new_with_options("worker.js", &opts) {
            Ok(w) => w,
            Err(_) => return on(Heard::Failed("this browser cannot start the diagnosis worker (module workers)".into())),
        };
        let hear = on.clone();
        let listener = EventListener::new(&w, "message", move |e| {
            let Some(e) = e.dyn_ref::<web_sys::MessageEvent>() else { return };
            let data = e.data();
            let get = |k: &str| js_sys::Reflect::get(&data, &k.into()).ok().and_then(|v| v.as_string());
            if let Some(p) = get("progress") {
                hear(Heard::Progress(p));
            } else if let Some(done) = get("done") {
                hear(match serde_json::from_str::<Answer>(&done) {
                    Ok(a) => Heard::Answer(a),
                    Err(e) => Heard::Failed(format!("the worker's answer: {e}")),
                });
            }
        });
        *slot = Some((w, listener));
    }
    let (w, _) = slot.as_ref().expect("started");
    let text = serde_json::to_string(req).unwrap_or_default();
    if w.post_message(&text.into()).is_err() {
        on(Heard::Failed("could not reach the diagnosis worker".into()));
    }
}

/// What the panel shows of what the worker says.
fn shown(state: UseStateHandle<State>) -> Rc<dyn Fn(Heard)> {
    Rc::new(move |h| {
        state.set(match h {
            Heard::Progress(p) => State::Running(p),
            Heard::Answer(Answer::Done { body, json, .. }) => State::Done { body, json },
            Heard::Answer(Answer::Failed(e)) | Heard::Failed(e) => State::Failed(e),
        })
    })
}

/// Properties of [`DiagnosisPanel`].
#[derive(Properties, PartialEq, Clone)]
pub struct DiagnosisProps {
    /// The model set the page runs: its surrogate is the one diagnosed.
    pub set: SetRef,
}

/// The diagnosis panel.
#[function_component(DiagnosisPanel)]
pub fn diagnosis_panel(p: &DiagnosisProps) -> Html {
    // Shared, not copied: the bytes are copied once, into a request, when one is sent.
    let surrogate = p.set.0.surrogate_file.clone();
    let state = use_state(State::default);
    let busy = matches!(*state, State::Running(_));
    let worker = use_mut_ref(|| None::<Worker>);
    let real_ref = use_node_ref();
    let reference_ref = use_node_ref();
    let effects = use_state(|| "latency".to_string());
    let on_files = {
        let (state, worker, real_ref, reference_ref, surrogate) = (state.clone(), worker.clone(), real_ref.clone(), reference_ref.clone(), surrogate.clone());
        Callback::from(move |_: MouseEvent| {
            let (state, worker, surrogate) = (state.clone(), worker.clone(), surrogate.clone());
            let real = real_ref.cast::<web_sys::HtmlInputElement>();
            let reference = reference_ref.cast::<web_sys::HtmlInputElement>();
            state.set(State::Running("reading the logs".into()));
            wasm_bindgen_futures::spawn_local(async move {
                let (real, reference) = match (read_files(real).await, read_files(reference).await) {
                    (Ok(a), Ok(b)) => (a, b),
                    (Err(e), _) | (_, Err(e)) => return state.set(State::Failed(e)),
                };
                let req = Request { real, reference: (!reference.is_empty()).then_some(reference), surrogate: surrogate.to_vec(), ..Request::default() };
                ask(&worker, &req, shown(state));
            });
        })
    };
    let token = crate::rig::default_address().1;
    let on_bridge = {
        let (state, worker, token, surrogate) = (state.clone(), worker.clone(), token.clone(), surrogate.clone());
        Callback::from(move |_: MouseEvent| {
            let (state, worker, token, surrogate) = (state.clone(), worker.clone(), token.clone(), surrogate.clone());
            state.set(State::Running("fetching the bridge's recorded runs".into()));
            wasm_bindgen_futures::spawn_local(async move {
                match bridge_logs(&token).await {
                    Ok((real, short)) if real.is_empty() => state.set(State::Failed(format!(
                        "the bridge has {short} recorded runs and none has the {} rows a diagnosis needs at least: record longer runs (a smaller ε, or a path)",
                        2 * catheter_core::surrogate::WINDOW + 1
                    ))),
                    Ok((real, short)) => {
                        state.set(State::Running(format!("{} recorded runs ({short} too short to use)", real.len())));
                        ask(&worker, &Request { real, surrogate: surrogate.to_vec(), ..Request::default() }, shown(state));
                    }
                    Err(e) => state.set(State::Failed(e)),
                }
            });
        })
    };
    let from_bridge = (!token.is_empty()).then(|| {
        html! {
            <div class="row">
                <span class="label">{"or the runs this bridge recorded:"}</span>
                <button id="diagnose-bridge" onclick={on_bridge} disabled={busy}>{"diagnose the recorded runs"}</button>
                <span class="hint">{"every trial log the bridge wrote with --record, as the rig logs"}</span>
            </div>
        }
    });
    let on_example = {
        let (state, worker, effects) = (state.clone(), worker.clone(), effects.clone());
        Callback::from(move |_: MouseEvent| {
            state.set(State::Running("starting".into()));
            ask(&worker, &Request { example: Some((*effects).clone()), surrogate: surrogate.to_vec(), ..Request::default() }, shown(state.clone()));
        })
    };
    let on_effects = {
        let effects = effects.clone();
        Callback::from(move |e: Event| {
            if let Some(i) = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()) {
                effects.set(i.value());
            }
        })
    };
    let shown = match &*state {
        State::Idle => html! {},
        State::Running(s) => html! { <p id="diagnosis-progress">{format!("diagnosing… {s}")}</p> },
        State::Failed(e) => html! { <p id="diagnosis-error" class="error">{e.clone()}</p> },
        State::Done { body, json } => html! {
            <div id="diagnosis-report">
                { Html::from_html_unchecked(AttrValue::from(body.clone())) }
                <pre id="diagnosis-json" hidden=true>{json.clone()}</pre>
            </div>
        },
    };
    html! {
        <section class="diagnosis">
            <style>{report::STYLE}</style>
            <h2>{"Why does it miss on the rig? Diagnose the sim-to-real gap"}</h2>
            <p class="lede">{"Give trial logs from your rig (the paper's CSV, one file per trial, at least 4) and, if you have them, reference logs the surrogate is known to fit. \
                The surrogate diagnosed is that of the model set the page runs ("}<span id="diagnosis-set">{p.set.0.describe()}</span>{"). \
                One generic operator per unmodelled effect is fitted on half of the trials and judged on the other half; the verdict names the cause with its parameters, or none. \
                Nothing leaves the browser; "}<code>{"catheter diagnose --real DIR --sim DIR"}</code>{" gives the same numbers."}</p>
            <div class="controls">
                <div class="row">
                    <label>{"rig logs "}<input id="diagnose-real" type="file" multiple=true accept=".csv" ref={real_ref}/></label>
                    <label>{"reference logs (optional) "}<input id="diagnose-reference" type="file" multiple=true accept=".csv" ref={reference_ref}/></label>
                    <button id="diagnose-files" onclick={on_files} disabled={busy}>{"diagnose"}</button>
                </div>
                { for from_bridge }
                <div class="row">
                    <span class="label">{"or an example:"}</span>
                    <label>{"the twin with "}<input id="diagnose-effects" type="text" value={(*effects).clone()} onchange={on_effects}/></label>
                    <button id="diagnose-example" onclick={on_example} disabled={busy}>{"make logs and diagnose"}</button>
                    <span class="hint">{"50 test trials with these effects on the nominal twin, against 50 trials of the nominal twin with other commands, as catheter diagnose-bench makes them"}</span>
                </div>
            </div>
            { shown }
        </section>
    }
}
