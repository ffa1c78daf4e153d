//! The page: reads the link it was opened with, runs it, and wires the panels to the session.

use std::rc::Rc;

use catheter_core::link::{Notice, PlantKind, Setup, TaskKind};
use catheter_core::runner::settled_outline_mm;
use gloo::events::{EventListener, EventListenerOptions};
use wasm_bindgen::JsCast;
use yew::prelude::*;

use super::charts::{run_views, Charts, MetricsTable};
use super::controls::Controls;
use super::diagnosis::DiagnosisPanel;
use super::rig::RigPanel;
use super::shadow::ShadowPanel;
use super::status::{Notices, RunStatus, Timings};
use super::workspace::{Trail, Workspace};
use crate::model_set::{self, PageSet, SetRef, Source};
use crate::rig::RigLink;
use crate::session::Session;
use crate::store::{key_action, Action, Host, Page, Store};

/// The set the playground runs, and whether it was chosen in the page (files dropped in, or
/// the button back to the shipped set) rather than found at the start.
struct Running {
    set: Rc<PageSet>,
    chosen_here: bool,
}

/// The page's root: shows the playground on a model set
/// ([`crate::model_set`]): the shipped one, the one the page's bridge serves (`bridge --models
/// DIR`) once it has loaded, or one dropped in as files. A new set starts the playground again.
#[function_component(App)]
pub fn app() -> Html {
    let shipped = use_memo((), |_| model_set::shipped().map(Rc::new));
    let running = use_state(|| None::<Rc<Running>>);
    let load_error = use_state(|| None::<String>);
    // Until the server has said whether it offers a set, the page does not know its set.
    let set_pending = use_state(|| true);
    // A set chosen in the page before the server answered stays chosen.
    let chosen = use_mut_ref(|| false);
    // The bridge's address and token as the page was opened (a later link in the address bar
    // has no token), for every playground the page starts.
    let rig_address = use_memo((), |_| crate::rig::default_address());
    {
        let (running, load_error, set_pending, chosen) = (running.clone(), load_error.clone(), set_pending.clone(), chosen.clone());
        use_effect_with((), move |_| {
            wasm_bindgen_futures::spawn_local(async move {
                let served = model_set::served().await;
                if !*chosen.borrow() {
                    match served {
                        Ok(Some(set)) => running.set(Some(Rc::new(Running { set: Rc::new(set), chosen_here: false }))),
                        Ok(None) => {}
                        Err(e) => load_error.set(Some(format!("The model set the bridge offers did not load ({e}); the page runs the shipped set."))),
                    }
                }
                set_pending.set(false);
            });
        });
    }
    let on_files = {
        let (running, load_error, chosen) = (running.clone(), load_error.clone(), chosen.clone());
        Callback::from(move |e: Event| {
            let files = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).and_then(|i| i.files());
            let (running, load_error, chosen) = (running.clone(), load_error.clone(), chosen.clone());
            wasm_bindgen_futures::spawn_local(async move {
                let loaded = model_set::read_files(files).await.and_then(|f| {
                    let names = f.iter().map(|(n, _)| n.clone()).collect();
                    model_set::decode(&f, Source::Files(names))
                });
                match loaded {
                    Ok(set) => {
                        *chosen.borrow_mut() = true;
                        load_error.set(None);
                        running.set(Some(Rc::new(Running { set: Rc::new(set), chosen_here: true })));
                    }
                    Err(e) => load_error.set(Some(format!("Those files are not a model set the page can run: {e}. The page runs the set it ran before."))),
                }
            });
        })
    };
    let shipped = match &*shipped {
        Ok(s) => s.clone(),
        Err(e) => return html! { <main><p id="load-error" class="error">{format!("The shipped models did not load: {e}")}</p></main> },
    };
    let on_shipped = {
        let (running, load_error, shipped, chosen) = (running.clone(), load_error.clone(), shipped.clone(), chosen.clone());
        Callback::from(move |_: MouseEvent| {
            *chosen.borrow_mut() = true;
            load_error.set(None);
            running.set(Some(Rc::new(Running { set: shipped.clone(), chosen_here: true })));
        })
    };
    let (set, chosen_here) = match &*running {
        Some(r) => (r.set.clone(), r.chosen_here),
        None => (shipped, false),
    };
    let back = (set.source != Source::Shipped).then(|| html! { <button id="model-shipped" onclick={on_shipped}>{"back to the shipped set"}</button> });
    let bar = html! {
        <div id="model-set" class="models">
            <span class="label">{"models: "}</span><span id="model-set-name" data-hash={set.hash()}>{set.describe()}</span>
            <label>{" · run your own set (the files "}<code>{"catheter train set --out DIR"}</code>{" wrote) "}
                <input id="model-files" type="file" multiple=true accept=".json,.safetensors" onchange={on_files}/></label>
            { for back }
            { for (*load_error).clone().map(|e| html! { <p id="models-error" class="error">{e}</p> }) }
        </div>
    };
    let key = set.hash();
    html! {
        <Playground key={key} set={SetRef(set)} chosen_here={chosen_here} set_pending={*set_pending && running.is_none()} rig_address={rig_address}>
            {bar}
        </Playground>
    }
}

/// The page's address without its fragment or query.
fn page_base() -> String {
    web_sys::window().map(|w| w.location()).and_then(|l| Some(format!("{}{}", l.origin().ok()?, l.pathname().ok()?))).unwrap_or_default()
}

/// The setup of the URL the page was opened with, and its notices.
fn opening_setup() -> (Setup, Vec<Notice>) {
    let href = web_sys::window().and_then(|w| w.location().href().ok()).unwrap_or_default();
    Setup::from_link(&href)
}

fn show_in_address_bar(link: &str) {
    if let Some(h) = web_sys::window().and_then(|w| w.history().ok()) {
        let _ = h.replace_state_with_url(&wasm_bindgen::JsValue::NULL, "", Some(link));
    }
}

/// The browser side of the store: Yew's redraw, the address bar and the clipboard.
struct Browser(UseForceUpdateHandle);

impl Host for Browser {
    fn redraw(&self) {
        self.0.force_update();
    }
    fn show_link(&self, link: &str) {
        show_in_address_bar(link);
    }
    fn copy(&self, text: &str) {
        if let Some(w) = web_sys::window() {
            // Without a secure context or permission the copy fails; the link is shown anyway.
            let _ = w.navigator().clipboard().write_text(text);
        }
    }
}

/// The session the page opens with: the link's setup on `models`.
fn opening_session(models: &catheter_core::runner::Models, chosen_here: bool) -> Session {
    let (mut setup, notices) = opening_setup();
    // Opened without a setup on a page with another set than the shipped one, or a set
    // chosen in the page: runs are of that set, and their links name it.
    let fragment = web_sys::window().and_then(|w| w.location().hash().ok()).unwrap_or_default();
    let shipped = crate::shipped_set_hash();
    if chosen_here || (fragment.len() <= 1 && models.set_hash.as_deref() != Some(shipped.as_str())) {
        setup.models = models.set_hash.clone().filter(|h| *h != shipped);
    }
    let mut s = Session::new(setup, models);
    if chosen_here && fragment.len() > 1 {
        show_in_address_bar(&s.link_setup().to_link(&page_base()));
    }
    s.notices = notices;
    s.playing = s.error.is_none() && !s.idle();
    s
}

/// Properties of [`Playground`].
#[derive(Properties, PartialEq, Clone)]
pub struct PlaygroundProps {
    /// The model set it runs.
    pub set: SetRef,
    /// The set was chosen in the page: the setup moves to it (its links name it).
    pub chosen_here: bool,
    /// The server has not yet said whether it offers a set ([`Action::SetSettled`] once it has).
    pub set_pending: bool,
    /// The bridge's websocket URL and token, from the address the page was opened at.
    pub rig_address: Rc<(String, String)>,
    /// Shown under the lede (the model-set bar).
    pub children: Html,
}

/// The playground (see the crate doc): the page's [`Store`], the window's keys and address
/// bar turned into actions, and the panels, each drawing its part of the page.
#[function_component(Playground)]
pub fn playground(p: &PlaygroundProps) -> Html {
    let update = use_force_update();
    let store = {
        let (models, chosen_here, set_pending, (url, token)) = (p.set.0.models.clone(), p.chosen_here, p.set_pending, (*p.rig_address).clone());
        use_memo((), move |_| {
            let session = opening_session(&models, chosen_here);
            let mut page = Page::new(models, session, RigLink::new(url, token), page_base());
            page.set_pending = set_pending;
            Store::new(page, Box::new(Browser(update)))
        })
    };
    {
        let store = (*store).clone();
        use_effect_with(p.set_pending, move |pending| {
            if !*pending {
                store.dispatch(Action::SetSettled);
            }
        });
    }
    let outline = {
        let models = p.set.0.models.clone();
        use_memo((), move |_| settled_outline_mm(&mut models.surrogate_plant(), 40))
    };
    let dispatch = {
        let store = (*store).clone();
        Callback::from(move |a: Action| store.dispatch(a))
    };
    // Play the opening link; turn the window's keys and a new fragment into actions.
    {
        let store = (*store).clone();
        use_effect_with((), move |_| {
            store.dispatch(Action::Mounted);
            let window = web_sys::window().expect("a window");
            // A new link pasted into the address bar of the open page (the fragment alone
            // changes, so the page does not reload): run it.
            let hash = {
                let store = store.clone();
                EventListener::new(&window, "hashchange", move |_| {
                    let (setup, notices) = opening_setup();
                    store.dispatch(Action::OpenLink(setup, notices));
                })
            };
            let keys = {
                let store = store.clone();
                EventListener::new_with_options(&window, "keydown", EventListenerOptions::enable_prevent_default(), move |e| {
                    let Some(e) = e.dyn_ref::<KeyboardEvent>() else { return };
                    let in_field = e
                        .target()
                        .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                        .is_some_and(|t| matches!(t.tag_name().as_str(), "INPUT" | "SELECT" | "TEXTAREA"));
                    let action = key_action(&store.view().get(), &e.key(), e.shift_key(), in_field);
                    if let Some(a) = action {
                        if matches!(a, Action::Act(_)) {
                            e.prevent_default();
                        }
                        store.dispatch(a);
                    }
                })
            };
            // A new window size: the charts take the new width (each repaints once).
            let resize = {
                let store = store.clone();
                EventListener::new(&window, "resize", move |_| store.dispatch(Action::Resized))
            };
            move || {
                // The listeners go with the playground.
                drop((keys, hash, resize));
                // Unmounted (another model set starts the playground again): this playground's
                // runs stop and its bridge connection closes, so that the next one can control.
                store.dispatch(Action::Unmounted);
            }
        });
    }
    let view = store.view();
    let runs = run_views(&view);
    let page = view.get();
    let s = &page.session;
    let path_task = s.setup.task != TaskKind::Regulation;
    let trails: Vec<Trail> = runs.iter().map(|v| (v.label.clone(), v.colour.clone())).collect();
    let main = s.runs.first();
    let goal = main.map(|r| r.trace().goal_mm.last().copied().unwrap_or(s.setup.goal_mm));
    let on_draw = dispatch.reform(Action::Drawing);
    html! {
        <main>
            <h1>{"Magnetic catheter lab — playground"}</h1>
            <p class="lede">{"Try the paper's controllers on the LSTM surrogate or on the physics twin of the rig, watch them as the paper's figures, \
                and share a link that replays the run bit for bit (here, in another browser, or with "}<code>{"catheter run --link"}</code>{")."}</p>
            { p.children.clone() }
            <Notices page={view.clone()}/>
            <Controls setup={s.setup.clone()} playing={s.playing} on_change={dispatch.reform(Action::Restart)} on_play={dispatch.reform(Action::Play)}
                on_step={dispatch.reform(|_| Action::Step)} on_reset={dispatch.reform(|_| Action::Reset)} on_share={dispatch.reform(|_| Action::Share)}
                link={page.link.clone().map(AttrValue::from)} on_act={dispatch.reform(Action::Act)} drawing={page.drawing} on_draw={on_draw}/>
            { for (s.setup.plant == PlantKind::Rig).then(|| html! { <RigPanel page={view.clone()} dispatch={dispatch.clone()}/> }) }
            { for s.error.as_ref().map(|e| html! { <p id="run-error" class="error">{e.clone()}</p> }) }
            <RunStatus page={view.clone()}/>
            <div class="top">
                <Workspace page={view.clone()} trails={trails} outline={outline.clone()} reference={main.and_then(|r| r.waypoints_mm()).map(<[_]>::to_vec).unwrap_or_default()}
                    goal={goal} start={main.map(|r| r.trace().true_mm[0])} shape={main.and_then(|r| r.shape_mm())} field_rad={main.and_then(|r| r.field_direction_rad())}
                    drawing={page.drawing} on_goal={dispatch.reform(Action::MoveGoal)} on_start={dispatch.reform(Action::MoveStart)} on_path={dispatch.reform(Action::Path)}/>
                <div class="side">
                    <MetricsTable page={view.clone()} runs={runs.clone()} path={path_task}/>
                </div>
            </div>
            <ShadowPanel page={view.clone()} set={p.set.clone()} dispatch={dispatch.clone()}/>
            <Charts page={view.clone()} runs={runs} path={path_task}/>
            <DiagnosisPanel set={p.set.clone()}/>
            <Timings page={view.clone()}/>
        </main>
    }
}
