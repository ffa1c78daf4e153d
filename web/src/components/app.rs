//! The page: reads the link it was opened with, runs it, and wires the panels to the session.

use std::rc::Rc;

use catheter_core::lattice;
use catheter_core::link::{AgentKind, Notice, PlantKind, Setup, TaskKind};
use catheter_core::rig::ServoCommand;
use catheter_core::runner::{settled_outline_mm, Status};
use catheter_core::tasks;
use wasm_bindgen::closure::Closure;
use wasm_bindgen::JsCast;
use yew::prelude::*;

use super::charts::{Charts, MetricsTable, RunView};
use super::controls::Controls;
use super::diagnosis::DiagnosisPanel;
use super::rig::{rig_panel, RigActions};
use super::workspace::{Trail, Workspace};
use crate::model_set::{self, PageSet, SetRef, Source};
use crate::rig::{self as bridge, Drive, RigLink};
use crate::run_loop::RunLoop;
use crate::session::Session;

/// The set the playground runs, and whether it was chosen in the page (files dropped in, or
/// the button back to the shipped set) rather than found at the start.
struct Running {
    set: Rc<PageSet>,
    chosen_here: bool,
}

/// The page's root: decodes the embedded models once and shows the playground on a model set
/// ([`crate::model_set`]): the shipped one, the one the page's bridge serves (`bridge --models
/// DIR`) once it has loaded, or one dropped in as files. A new set starts the playground again.
#[function_component(App)]
pub fn app() -> Html {
    let shipped = use_memo((), |_| model_set::shipped().map(Rc::new));
    let running = use_state(|| None::<Rc<Running>>);
    let load_error = use_state(|| None::<String>);
    {
        let (running, load_error) = (running.clone(), load_error.clone());
        use_effect_with((), move |_| {
            wasm_bindgen_futures::spawn_local(async move {
                match model_set::served().await {
                    Ok(Some(set)) => running.set(Some(Rc::new(Running { set: Rc::new(set), chosen_here: false }))),
                    Ok(None) => {}
                    Err(e) => load_error.set(Some(format!("The model set the bridge offers did not load ({e}); the page runs the shipped set."))),
                }
            });
        });
    }
    let on_files = {
        let (running, load_error) = (running.clone(), load_error.clone());
        Callback::from(move |e: Event| {
            let files = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).and_then(|i| i.files());
            let (running, load_error) = (running.clone(), load_error.clone());
            wasm_bindgen_futures::spawn_local(async move {
                let loaded = model_set::read_files(files).await.and_then(|f| {
                    let names = f.iter().map(|(n, _)| n.clone()).collect();
                    model_set::decode(&f, Source::Files(names))
                });
                match loaded {
                    Ok(set) => {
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
        Err(e) => return html! { <main><p id="load-error" class="error">{format!("The embedded models do not decode: {e}")}</p></main> },
    };
    let on_shipped = {
        let (running, load_error, shipped) = (running.clone(), load_error.clone(), shipped.clone());
        Callback::from(move |_: MouseEvent| {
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
    html! { <Playground key={key} set={SetRef(set)} chosen_here={chosen_here}>{bar}</Playground> }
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

/// Properties of [`Playground`].
#[derive(Properties, PartialEq, Clone)]
pub struct PlaygroundProps {
    /// The model set it runs.
    pub set: SetRef,
    /// The set was chosen in the page: the setup moves to it (its links name it).
    pub chosen_here: bool,
    /// Shown under the lede (the model-set bar).
    pub children: Html,
}

const COLOURS: [&str; 2] = ["#c0392b", "#2980b9"];

/// The playground (see the crate doc).
#[function_component(Playground)]
pub fn playground(p: &PlaygroundProps) -> Html {
    let models = p.set.0.models.clone();
    let session = {
        let (models, chosen_here) = (models.clone(), p.chosen_here);
        use_mut_ref(move || {
            let (mut setup, notices) = opening_setup();
            // Opened without a setup on a page with another set than the shipped one, or a set
            // chosen in the page: runs are of that set, and their links name it.
            let fragment = web_sys::window().and_then(|w| w.location().hash().ok()).unwrap_or_default();
            let shipped = crate::shipped_set_hash();
            if chosen_here || (fragment.len() <= 1 && models.set_hash.as_deref() != Some(shipped.as_str())) {
                setup.models = models.set_hash.clone().filter(|h| *h != shipped);
            }
            let mut s = Session::new(setup, &models);
            if chosen_here && fragment.len() > 1 {
                show_in_address_bar(&s.link_setup().to_link(&page_base()));
            }
            s.notices = notices;
            s.playing = s.error.is_none() && !s.idle();
            s
        })
    };
    let run_loop = use_mut_ref(RunLoop::default);
    let rig = use_mut_ref(RigLink::default);
    let drawing = use_state(|| false);
    let link = use_state(|| None::<AttrValue>);
    let update = use_force_update();
    let redraw: Rc<dyn Fn()> = Rc::new(move || update.force_update());
    let outline = {
        let models = models.clone();
        use_memo((), move |_| settled_outline_mm(&mut models.surrogate_plant(), 40))
    };
    let ensure: Rc<dyn Fn()> = {
        let (session, run_loop, redraw) = (session.clone(), run_loop.clone(), redraw.clone());
        Rc::new(move || {
            // A run on the rig is paced by the bridge's states (`crate::rig`), not by frames.
            if session.borrow().playing && session.borrow().setup.plant != PlantKind::Rig {
                run_loop.borrow().ensure(session.clone(), redraw.clone());
            }
            redraw();
        })
    };
    let connect: Rc<dyn Fn()> = {
        let (rig, session, models, redraw) = (rig.clone(), session.clone(), models.clone(), redraw.clone());
        Rc::new(move || bridge::connect(&rig, session.clone(), models.clone(), redraw.clone()))
    };
    let restart = {
        let (session, models, ensure, rig, connect) = (session.clone(), models.clone(), ensure.clone(), rig.clone(), connect.clone());
        Rc::new(move |setup: Setup| {
            rig.borrow_mut().drive = Drive::Idle;
            let to_rig = setup.plant == PlantKind::Rig;
            {
                let mut s = session.borrow_mut();
                s.setup = setup;
                s.rebuild(&models);
                s.playing = s.error.is_none() && !s.idle();
                show_in_address_bar(&s.link_setup().to_link(&page_base()));
            }
            let auto = {
                let r = rig.borrow();
                to_rig && matches!(r.conn, bridge::Conn::Closed(None)) && !r.url.is_empty() && !r.token.is_empty()
            };
            if auto {
                connect();
            }
            ensure();
        })
    };
    // Start playing the opening link; listen to the arrow keys for the manual controller.
    {
        let (ensure, session, redraw, restart, rig, connect) = (ensure.clone(), session.clone(), redraw.clone(), restart.clone(), rig.clone(), connect.clone());
        use_effect_with((), move |_| {
            ensure();
            // Opened on the rig from the bridge's URL (it holds the token): connect. The run
            // itself waits for the visitor's click.
            let auto = {
                let r = rig.borrow();
                session.borrow().setup.plant == PlantKind::Rig && !r.url.is_empty() && !r.token.is_empty()
            };
            if auto {
                connect();
            }
            // A new link pasted into the address bar of the open page (the fragment alone
            // changes, so the page does not reload): run it.
            let hash = {
                let session = session.clone();
                Closure::<dyn FnMut()>::new(move || {
                    let (setup, notices) = opening_setup();
                    {
                        let mut s = session.borrow_mut();
                        s.notices = notices;
                        s.timing = Default::default();
                    }
                    restart(setup);
                })
            };
            let (rig_at_end, session_at_end) = (rig.clone(), session.clone());
            let keys = Closure::<dyn FnMut(KeyboardEvent)>::new(move |e: KeyboardEvent| {
                if e.key() == "Escape" && session.borrow().setup.plant == PlantKind::Rig {
                    rig.borrow_mut().estop();
                    session.borrow_mut().playing = false;
                    redraw();
                    return;
                }
                let in_field = e
                    .target()
                    .and_then(|t| t.dyn_into::<web_sys::Element>().ok())
                    .is_some_and(|t| matches!(t.tag_name().as_str(), "INPUT" | "SELECT" | "TEXTAREA"));
                if in_field || session.borrow().setup.agent != AgentKind::Manual {
                    return;
                }
                let k = if e.shift_key() { 5.0 } else { 1.0 };
                let a = match e.key().as_str() {
                    "ArrowLeft" => [-k, 0.0],
                    "ArrowRight" => [k, 0.0],
                    "ArrowUp" => [0.0, k],
                    "ArrowDown" => [0.0, -k],
                    _ => return,
                };
                e.prevent_default();
                session.borrow_mut().act(a);
                redraw();
            });
            let window = web_sys::window();
            if let Some(w) = &window {
                let _ = w.add_event_listener_with_callback("keydown", keys.as_ref().unchecked_ref());
                let _ = w.add_event_listener_with_callback("hashchange", hash.as_ref().unchecked_ref());
            }
            move || {
                if let Some(w) = window {
                    let _ = w.remove_event_listener_with_callback("keydown", keys.as_ref().unchecked_ref());
                    let _ = w.remove_event_listener_with_callback("hashchange", hash.as_ref().unchecked_ref());
                }
                drop((keys, hash));
                // Unmounted (another model set starts the playground again): this playground's
                // runs stop and its bridge connection closes, so that the next one can control.
                session_at_end.borrow_mut().playing = false;
                rig_at_end.borrow_mut().close();
            }
        });
    }
    let on_change = {
        let restart = restart.clone();
        Callback::from(move |s: Setup| restart(s))
    };
    let on_play = {
        let (session, models, ensure, rig) = (session.clone(), models.clone(), ensure.clone(), rig.clone());
        Callback::from(move |on: bool| {
            if session.borrow().setup.plant == PlantKind::Rig {
                {
                    let mut s = session.borrow_mut();
                    let mut l = rig.borrow_mut();
                    s.playing = false;
                    if !on {
                        l.drive = Drive::Idle;
                    } else {
                        match l.begin() {
                            Ok(()) => s.playing = true,
                            Err(e) => l.error = Some(e),
                        }
                    }
                }
                ensure();
                return;
            }
            {
                let mut s = session.borrow_mut();
                if on && s.finished() {
                    s.rebuild(&models);
                }
                s.playing = on && !s.idle();
            }
            ensure();
        })
    };
    let on_step = {
        let (session, redraw) = (session.clone(), redraw.clone());
        Callback::from(move |_| {
            {
                let mut s = session.borrow_mut();
                s.playing = false;
                // On the rig a step is one period of the bridge's loop: run or pause it there.
                if s.setup.plant != PlantKind::Rig {
                    s.step();
                }
            }
            redraw();
        })
    };
    let on_reset = {
        let (session, models, redraw) = (session.clone(), models.clone(), redraw.clone());
        Callback::from(move |_| {
            {
                let mut s = session.borrow_mut();
                s.playing = false;
                s.rebuild(&models);
            }
            redraw();
        })
    };
    let on_share = {
        let (session, link) = (session.clone(), link.clone());
        Callback::from(move |_| {
            let l = session.borrow().link_setup().to_link(&page_base());
            show_in_address_bar(&l);
            if let Some(w) = web_sys::window() {
                // Without a secure context or permission the copy fails; the link is shown anyway.
                let _ = w.navigator().clipboard().write_text(&l);
            }
            link.set(Some(l.into()));
        })
    };
    let on_act = {
        let (session, redraw) = (session.clone(), redraw.clone());
        Callback::from(move |a: [f64; 2]| {
            session.borrow_mut().act(a);
            redraw();
        })
    };
    let on_goal = {
        let (session, models, ensure) = (session.clone(), models.clone(), ensure.clone());
        Callback::from(move |g: [f64; 2]| {
            {
                let mut s = session.borrow_mut();
                let was_playing = s.playing;
                s.move_goal(g, &models);
                s.playing = (was_playing || s.runs.first().is_some_and(|r| r.trace().steps() == 0)) && !s.idle();
                show_in_address_bar(&s.link_setup().to_link(&page_base()));
            }
            ensure();
        })
    };
    let on_start = {
        let (session, models, restart) = (session.clone(), models.clone(), restart.clone());
        Callback::from(move |at: [f64; 2]| {
            let mut setup = session.borrow().setup.clone();
            let mut plant = models.surrogate_plant();
            let sols = lattice::settle_solutions(&mut |c| plant.settled_mm(c), at);
            let now = ServoCommand::new(setup.start_deg[0], setup.start_deg[1]);
            let d = |c: &ServoCommand| libm::hypot(c.servo1_deg - now.servo1_deg, c.servo3_deg - now.servo3_deg);
            match sols.iter().min_by(|a, b| d(a).total_cmp(&d(b))) {
                Some(c) => {
                    setup.start_deg = [libm::round(c.servo1_deg * 100.0) / 100.0, libm::round(c.servo3_deg * 100.0) / 100.0];
                    setup.actions.clear();
                    setup.retarget.clear();
                }
                None => session.borrow_mut().notices.push(Notice {
                    key: "start".into(),
                    value: format!("{:.1},{:.1} mm", at[0], at[1]),
                    problem: "the surrogate's tip cannot settle there".into(),
                }),
            }
            // Unreachable, the runs restart as they were (the marker goes back).
            restart(setup);
        })
    };
    let on_draw = {
        let drawing = drawing.clone();
        Callback::from(move |on: bool| drawing.set(on))
    };
    let on_path = {
        let (session, restart, drawing) = (session.clone(), restart.clone(), drawing.clone());
        Callback::from(move |pts: Vec<[f64; 2]>| {
            let mut setup = session.borrow().setup.clone();
            let wps = tasks::resample_path(&pts, setup.waypoints);
            drawing.set(false);
            if wps.len() >= 2 && wps.first() != wps.last() {
                setup.task = TaskKind::Drawn;
                setup.path_mm = wps;
                restart(setup);
            }
        })
    };

    let rig_actions = {
        let (r1, r2, r3, r4, r5) = (rig.clone(), rig.clone(), rig.clone(), rig.clone(), rig.clone());
        let (s2, red2, red4, connect) = (session.clone(), redraw.clone(), redraw.clone(), connect.clone());
        RigActions {
            connect: Callback::from(move |(url, token): (String, String)| {
                {
                    let mut l = r1.borrow_mut();
                    l.url = url;
                    l.token = token;
                }
                connect();
            }),
            estop: Callback::from(move |_| {
                r2.borrow_mut().estop();
                s2.borrow_mut().playing = false;
                red2();
            }),
            arm: Callback::from(move |_| r3.borrow().arm()),
            first_move: Callback::from(move |_| r5.borrow().first_move()),
            record: Callback::from(move |on: bool| {
                r4.borrow_mut().record = on;
                red4();
            }),
        }
    };
    let s = session.borrow();
    let path_task = s.setup.task != TaskKind::Regulation;
    let views: Vec<RunView> = s
        .runs
        .iter()
        .enumerate()
        .map(|(i, r)| RunView {
            label: format!("{} on the {}", r.agent, r.plant).into(),
            colour: COLOURS[i.min(1)].into(),
            trace: Rc::new(r.trace().clone()),
            metrics: r.metrics(),
        })
        .collect();
    let trails: Vec<Trail> = views.iter().map(|v| (v.label.clone(), v.colour.clone(), v.trace.clone())).collect();
    let main = s.runs.first();
    let status = |r: Option<&catheter_core::runner::Runner>| match r.map(|r| r.status()) {
        Some(Status::Finished) => "finished",
        Some(Status::Waiting) => "waiting",
        Some(Status::Running) if s.playing => "running",
        Some(Status::Running) => "paused",
        None => "error",
    };
    let rig_drive = (s.setup.plant == PlantKind::Rig).then(|| rig.borrow().drive.clone());
    let status_text = match (status(main), &rig_drive) {
        (_, Some(Drive::ToStart(_))) => "moving the rig to the start".to_string(),
        (_, Some(Drive::Running(Some(_)))) => "running on the rig".to_string(),
        (_, Some(Drive::Running(None))) => "waiting for your action on the rig (arrow keys or the sliders)".to_string(),
        ("error", Some(Drive::Idle)) => "ready: connect to the bridge, then run".to_string(),
        ("waiting", _) => "waiting for your action (arrow keys or the sliders)".to_string(),
        ("finished", _) if s.runs.len() > 1 && s.runs[1].status() != Status::Finished => "running the comparison".to_string(),
        (st, _) => st.to_string(),
    };
    let all_done = s.finished() || (main.is_some_and(|r| r.status() == Status::Waiting) && s.idle());
    let fingerprint = |r: Option<&catheter_core::runner::Runner>, id: &'static str| {
        r.map(|r| html! { <code id={id} data-status={status(Some(r))}>{format!("{:016x}", r.fingerprint())}</code> })
    };
    let timing = &s.timing;
    let notices = (!s.notices.is_empty()).then(|| {
        html! {
            <div id="notices" class="notice">
                <strong>{"Some of the link was ignored:"}</strong>
                <ul>{ for s.notices.iter().map(|n| html! { <li>{n.to_string()}</li> }) }</ul>
            </div>
        }
    });
    let error = s.error.as_ref().map(|e| html! { <p id="run-error" class="error">{e.clone()}</p> });
    let goal = main.map(|r| r.trace().goal_mm.last().copied().unwrap_or(s.setup.goal_mm));
    let plant_name = s.setup.plant.to_string();
    html! {
        <main>
            <h1>{"Magnetic catheter lab — playground"}</h1>
            <p class="lede">{"Try the paper's controllers on the LSTM surrogate or on the physics twin of the rig, watch them as the paper's figures, \
                and share a link that replays the run bit for bit (here, in another browser, or with "}<code>{"catheter run --link"}</code>{")."}</p>
            { p.children.clone() }
            { for notices }
            <Controls setup={s.setup.clone()} playing={s.playing} on_change={on_change} on_play={on_play} on_step={on_step} on_reset={on_reset}
                on_share={on_share} link={(*link).clone()} on_act={on_act} drawing={*drawing} on_draw={on_draw}/>
            { for (s.setup.plant == PlantKind::Rig).then(|| rig_panel(&rig.borrow(), &rig_actions)) }
            { for error }
            <p class="status">{"run: "}<span id="run-status" data-done={all_done.to_string()}>{status_text}</span>
                {" · fingerprint "}{ for fingerprint(main, "fingerprint") }
                { for fingerprint(s.runs.get(1), "fingerprint-compare").map(|f| html! { <>{" · comparison "}{f}</> }) }</p>
            <div class="top">
                <Workspace trails={trails} outline={outline.clone()} reference={main.and_then(|r| r.waypoints_mm()).map(<[_]>::to_vec).unwrap_or_default()}
                    goal={goal} start={main.map(|r| r.trace().true_mm[0])} shape={main.and_then(|r| r.shape_mm())} field_rad={main.and_then(|r| r.field_direction_rad())}
                    drawing={*drawing} on_goal={on_goal} on_start={on_start} on_path={on_path}/>
                <div class="side">
                    <MetricsTable runs={views.clone()} path={path_task}/>
                </div>
            </div>
            <Charts runs={views} path={path_task}/>
            <DiagnosisPanel set={p.set.clone()}/>
            <footer>
                <span id="steps-per-second" data-value={timing.steps_per_second().map(|v| format!("{v:.0}")).unwrap_or_default()}>
                    { timing.steps_per_second().map_or("steps per second: run at max speed to measure".to_string(), |v| format!("{v:.0} env steps per second at max speed ({plant_name})")) }</span>
                {" · longest frame "}<span id="longest-frame-ms">{format!("{:.1}", timing.longest_frame_ms)}</span>{" ms"}
                {" · longest burst "}<span id="longest-burst-ms">{format!("{:.1}", timing.longest_burst_ms)}</span>{" ms"}
                {" · frames over 17 ms "}<span id="slow-frames">{format!("{}/{}", timing.slow_frames, timing.frames)}</span>
                {" · first frame at "}<span id="first-frame-ms">{timing.first_frame_ms.map(|v| format!("{v:.0}")).unwrap_or_default()}</span>{" ms"}
            </footer>
        </main>
    }
}
