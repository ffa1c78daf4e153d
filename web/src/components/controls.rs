//! The setup panel: controller, plant (effects, noise, the rig's status), task, ε, seed, speed,
//! comparison; the run buttons; the manual controller's sliders; the share link.

use catheter_core::link::{AgentKind, Compare, PlantKind, Setup, Speed, TaskKind};
use catheter_core::rig::effects::{Effect, Effects};
use web_sys::{HtmlInputElement, HtmlSelectElement};
use yew::prelude::*;

/// The effects offered as checkboxes (any other goes in the text field).
pub const COMMON_EFFECTS: [&str; 8] = ["hysteresis", "latency", "backlash", "deadband", "gain", "camera_scale", "lens_distortion", "noise"];

/// Properties of [`Controls`].
#[derive(Properties, PartialEq, Clone)]
pub struct ControlsProps {
    /// The setup shown.
    pub setup: Setup,
    /// The run is playing.
    pub playing: bool,
    /// A change of setup (the runs restart).
    pub on_change: Callback<Setup>,
    /// Run / pause.
    pub on_play: Callback<bool>,
    /// One step.
    pub on_step: Callback<()>,
    /// Back to the start.
    pub on_reset: Callback<()>,
    /// Make the share link.
    pub on_share: Callback<()>,
    /// The link last made.
    pub link: Option<AttrValue>,
    /// A manual action (dθ1, dθ3), deg.
    pub on_act: Callback<[f64; 2]>,
    /// Drawing mode on or off.
    pub drawing: bool,
    /// Toggle drawing mode.
    pub on_draw: Callback<bool>,
}

fn select<T: Copy + PartialEq + ToString + 'static>(id: &'static str, all: &[T], now: T, on: Callback<T>) -> Html {
    let all_v = all.to_vec();
    let onchange = Callback::from(move |e: Event| {
        let i = e.target_unchecked_into::<HtmlSelectElement>().selected_index();
        if let Some(v) = usize::try_from(i).ok().and_then(|i| all_v.get(i)) {
            on.emit(*v);
        }
    });
    html! {
        <select id={id} {onchange}>
            { for all.iter().map(|v| html! { <option value={v.to_string()} selected={*v == now}>{v.to_string()}</option> }) }
        </select>
    }
}

/// The setup panel.
#[function_component(Controls)]
pub fn controls(p: &ControlsProps) -> Html {
    let s = &p.setup;
    let change = |f: fn(&mut Setup, String)| {
        let (setup, on) = (s.clone(), p.on_change.clone());
        Callback::from(move |e: Event| {
            let v = e.target_unchecked_into::<HtmlInputElement>().value();
            let mut n = setup.clone();
            f(&mut n, v);
            on.emit(n);
        })
    };
    let on_agent = {
        let (setup, on) = (s.clone(), p.on_change.clone());
        Callback::from(move |a: AgentKind| on.emit(Setup { agent: a, actions: Vec::new(), ..setup.clone() }))
    };
    let on_plant = {
        let (setup, on) = (s.clone(), p.on_change.clone());
        Callback::from(move |v: PlantKind| on.emit(Setup { plant: v, ..setup.clone() }))
    };
    let on_task = {
        let (setup, on, draw) = (s.clone(), p.on_change.clone(), p.on_draw.clone());
        Callback::from(move |t: TaskKind| {
            if t == TaskKind::Drawn && setup.path_mm.len() < 2 {
                draw.emit(true);
            } else {
                on.emit(Setup { task: t, ..setup.clone() });
            }
        })
    };
    let on_speed = {
        let (setup, on) = (s.clone(), p.on_change.clone());
        Callback::from(move |v: Speed| on.emit(Setup { speed: v, ..setup.clone() }))
    };
    let compares: Vec<Option<Compare>> = std::iter::once(None)
        .chain(AgentKind::ALL.iter().filter(|a| **a != AgentKind::Manual).map(|a| Some(Compare::Agent(*a))))
        .chain([Some(Compare::Plant(PlantKind::Surrogate)), Some(Compare::Plant(PlantKind::SurrogateTrial)), Some(Compare::Plant(PlantKind::Twin))])
        .collect();
    let on_compare = {
        let (setup, on, all) = (s.clone(), p.on_change.clone(), compares.clone());
        Callback::from(move |e: Event| {
            let i = e.target_unchecked_into::<HtmlSelectElement>().selected_index();
            if let Some(c) = usize::try_from(i).ok().and_then(|i| all.get(i)) {
                on.emit(Setup { compare: *c, ..setup.clone() });
            }
        })
    };
    let effect_boxes = COMMON_EFFECTS.iter().map(|&name| {
        let on = s.effects.iter().any(|e| e.name() == name);
        let (setup, cb) = (s.clone(), p.on_change.clone());
        let onchange = Callback::from(move |_e: Event| {
            let mut list: Vec<Effect> = setup.effects.iter().filter(|e| e.name() != name).cloned().collect();
            if !on {
                list.push(Effect::default_of(name).expect("a catalogue name"));
            }
            cb.emit(Setup { effects: Effects(list), ..setup.clone() });
        });
        html! { <label class="check"><input type="checkbox" data-effect={name} checked={on} {onchange}/>{name}</label> }
    });
    let noise = {
        let (setup, on) = (s.clone(), p.on_change.clone());
        Callback::from(move |_e: Event| on.emit(Setup { noise: !setup.noise, ..setup.clone() }))
    };
    let play = {
        let (on, playing) = (p.on_play.clone(), p.playing);
        Callback::from(move |_| on.emit(!playing))
    };
    let step = p.on_step.reform(|_| ());
    let reset = p.on_reset.reform(|_| ());
    let share = p.on_share.reform(|_| ());
    let draw = {
        let (on, d) = (p.on_draw.clone(), p.drawing);
        Callback::from(move |_| on.emit(!d))
    };
    let manual = (s.agent == AgentKind::Manual).then(|| html! { <Manual on_act={p.on_act.clone()}/> });
    let twin_opts = (s.plant == PlantKind::Twin || s.compare == Some(Compare::Plant(PlantKind::Twin))).then(|| {
        html! {
            <div class="row">
                <span class="label">{"effects"}</span>{ for effect_boxes }
                <input id="effects" size="44" value={s.effects.compact()} onchange={change(|n, v| if let Ok(e) = Effects::parse(&v) { n.effects = e })}/>
            </div>
        }
    });
    html! {
        <section class="controls">
            <div class="row">
                <label>{"controller "}{ select("agent", AgentKind::ALL, s.agent, on_agent) }</label>
                <label>{"plant "}{ select("plant", PlantKind::ALL, s.plant, on_plant) }</label>
                <label class="check"><input id="noise" type="checkbox" checked={s.noise} onchange={noise}/>{"σ = 0.3 mm tracker noise"}</label>
                <label>{"task "}{ select("task", TaskKind::ALL, s.task, on_task) }</label>
                <button id="draw" class={if p.drawing { "on" } else { "" }} onclick={draw}>{ if p.drawing { "drawing…" } else { "draw a path" } }</button>
                <label>{"ε [mm] "}<input id="eps" type="number" step="0.01" min="0.001" size="6" value={s.eps_mm.to_string()} onchange={change(|n, v| if let Ok(e) = v.trim().parse::<f64>() { if e > 0.0 && e <= 10.0 { n.eps_mm = e } })}/></label>
                <label>{"seed "}<input id="seed" type="number" min="0" size="6" value={s.seed.to_string()} onchange={change(|n, v| if let Ok(x) = v.trim().parse() { n.seed = x })}/></label>
                <label>{"compare with "}
                    <select id="compare" onchange={on_compare}>
                        { for compares.iter().map(|c| html! { <option selected={*c == s.compare}>{ c.map_or("none".to_string(), |c| c.to_string()) }</option> }) }
                    </select>
                </label>
            </div>
            { for twin_opts }
            <div class="row">
                <button id="play" onclick={play}>{ if p.playing { "pause" } else { "run" } }</button>
                <button id="step" onclick={step}>{"step"}</button>
                <button id="reset" onclick={reset}>{"reset"}</button>
                <label>{"speed "}{ select("speed", Speed::ALL, s.speed, on_speed) }</label>
                <button id="share" onclick={share}>{"share link"}</button>
                { for p.link.as_ref().map(|l| html! { <input id="share-link" readonly=true size="60" value={l.clone()}/> }) }
            </div>
            { for manual }
        </section>
    }
}

/// Properties of [`Manual`].
#[derive(Properties, PartialEq, Clone)]
pub struct ManualProps {
    /// A manual action (dθ1, dθ3), deg.
    pub on_act: Callback<[f64; 2]>,
}

/// The manual controller: two sliders and a button; the arrow keys act too (the page listens).
#[function_component(Manual)]
pub fn manual(p: &ManualProps) -> Html {
    let a = use_state(|| [0.0f64, 0.0]);
    let slider = |i: usize, id: &'static str| {
        let value = a[i].to_string();
        let a = a.clone();
        let oninput = Callback::from(move |e: InputEvent| {
            if let Ok(v) = e.target_unchecked_into::<HtmlInputElement>().value().parse::<f64>() {
                let mut n = *a;
                n[i] = v;
                a.set(n);
            }
        });
        html! { <input id={id} type="range" min="-5" max="5" step="0.5" value={value} {oninput}/> }
    };
    let apply = {
        let (a, on) = (a.clone(), p.on_act.clone());
        Callback::from(move |_| on.emit(*a))
    };
    html! {
        <div class="row manual">
            <span class="label">{"manual"}</span>
            <label>{"dθ1 "}{ slider(0, "manual-d1") }{format!(" {:+.1} deg", a[0])}</label>
            <label>{"dθ3 "}{ slider(1, "manual-d3") }{format!(" {:+.1} deg", a[1])}</label>
            <button id="manual-apply" onclick={apply}>{"apply one step"}</button>
            <span class="hint">{"or the arrow keys: ← → move Servo1 by 1 deg, ↑ ↓ Servo3; with Shift, 5 deg"}</span>
        </div>
    }
}
