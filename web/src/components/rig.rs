//! The rig panel: the bridge's address and token, the connection's status (role, round trip,
//! rig, tracker age, board, safety, recording), a large e-stop that works in every state, arm,
//! the first move after the board powered up (which it cannot rate-limit), servos the board
//! holds short of their targets, recording on or off, and the camera tracker's view with its
//! frame rate, latency and confidence.

use web_sys::HtmlInputElement;
use yew::prelude::*;

use crate::rig::{Conn, Drive};
use crate::store::{Action, PageRef};
use catheter_wire::{FirstMoveFrom, Mode, Rig};

/// Properties of [`RigPanel`].
#[derive(Properties, PartialEq, Clone)]
pub struct RigPanelProps {
    /// The page, whose rig link is shown.
    pub page: PageRef,
    /// Where the panel's actions go.
    pub dispatch: Callback<Action>,
}

fn input_value(id: &str) -> String {
    web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id(id))
        .and_then(|e| wasm_bindgen::JsCast::dyn_into::<HtmlInputElement>(e).ok())
        .map(|e| e.value())
        .unwrap_or_default()
}

/// The tracker's frame rate, latency and confidence, as the status line shows them.
fn tracker_figures(t: &catheter_wire::TrackerStatus) -> String {
    let mut out = String::new();
    if t.fps > 0.0 {
        out += &format!(" · {:.1} fps", t.fps);
    }
    if let Some(l) = t.latency_s {
        out += &format!(" · {:.1} ms frame to sample", l * 1e3);
    }
    if let Some(c) = t.confidence {
        out += &format!(" · confidence {c:.2}");
    }
    if let Some(w) = &t.why_not {
        out += &format!(" ({})", w.replace('_', " "));
    }
    out
}

/// The panel for the link as it stands.
#[function_component(RigPanel)]
pub fn rig_panel(p: &RigPanelProps) -> Html {
    // The camera view is shown until switched off (it closes the stream).
    let shown = use_state(|| true);
    let page = p.page.get();
    let l = &page.rig;
    let a = &p.dispatch;
    let st = l.state.as_ref();
    let safety = st.map_or("?", |s| s.safety.as_str());
    let tracker = st.map_or("?", |s| s.tracker.as_str());
    let board = st.map_or("?", |s| s.board.as_str());
    let status = match &l.conn {
        Conn::Closed(why) => html! {
            <span id="rig-status" data-conn="closed">{"Rig: no bridge connected. "}{ why.clone().map(|w| format!("({w}) ")).unwrap_or_default() }
                {"Start "}<code>{"bridge --rig ..."}</code>{" on the machine wired to the servo board and open the page it serves, or give its address and token here."}</span>
        },
        Conn::Connecting => {
            html! { <span id="rig-status" data-conn="connecting">{format!("connecting to {}…", l.url)}</span> }
        }
        Conn::Open(role) => {
            let rig = l.hello.as_ref().map(|h| match &h.rig {
                Rig::Virtual { board, .. } => format!("virtual ({board})"),
                Rig::Maestro { port } => format!("maestro ({port})"),
                Rig::Ascii { port } => format!("ascii ({port})"),
            });
            let age = st.and_then(|s| s.tracker_age_s).map(|a| format!(" {:.0} ms old", a * 1000.0)).unwrap_or_default();
            let eye = st.map(|s| tracker_figures(&s.tracker_status)).unwrap_or_default();
            let rec = st.and_then(|s| s.recording.as_ref()).map(|r| {
                let name = r.file.rsplit('/').next().unwrap_or(&r.file).to_string();
                format!(" · recording {name} ({} rows)", r.rows)
            });
            let role = role.as_str();
            html! {
                <span id="rig-status" data-conn="open" data-role={role} data-safety={safety} data-tracker={tracker}>
                    {format!("connected as {role} · rig {} · round trip {} · tracker {tracker}{age}{eye} · board {board} · safety {safety}{}",
                        rig.unwrap_or_default(), l.rtt_ms.map(|r| format!("{r:.1} ms")).unwrap_or("…".into()), rec.unwrap_or_default())}
                </span>
            }
        }
    };
    let connect = {
        let c = a.clone();
        Callback::from(move |_| c.emit(Action::Connect(input_value("rig-url"), input_value("rig-token"))))
    };
    let estop = a.reform(|_| Action::Estop);
    let arm = a.reform(|_| Action::Arm);
    let record = {
        let (r, on) = (a.clone(), l.record);
        Callback::from(move |_e: Event| r.emit(Action::Record(!on)))
    };
    let phase = match &l.drive {
        Drive::Idle => None,
        Drive::ToStart(_) => Some("bringing the rig to the start and letting the tip settle…"),
        Drive::Running(Some(_)) => Some("running on the rig: each step is one 100 ms period"),
        Drive::Running(None) => Some("holding: waiting for your action (arrow keys or the sliders)"),
    };
    let estopped = st.is_some_and(|s| s.safety == Mode::Estop);
    let first_move = st.and_then(|s| s.first_move).map(|f| {
        let deg = |i: usize| f.targets_deg[i];
        let whence = match f.from {
            FirstMoveFrom::LastWritten => "where the bridge last sent them",
            FirstMoveFrom::SafePose => "the safe pose",
        };
        let go = a.reform(|_| Action::FirstMove);
        html! {
            <p id="rig-first-move-needed" class="warning">
                {format!("The servo board has just powered up: it cannot limit the speed of its first move. The servos should rest at {whence}: Servo1 {:.1}, Servo2 {:.1}, Servo3 {:.1} deg. Check that they do, then ", deg(0), deg(1), deg(2))}
                <button id="rig-first-move" onclick={go} disabled={!l.controls() || estopped}>{"make the first move"}</button>
            </p>
        }
    });
    let limits = st.and_then(|s| s.board_limit.as_ref()).filter(|v| !v.is_empty()).map(|v| {
        let text: Vec<String> =
            v.iter().map(|b| format!("Servo{} (channel {}) held at {:.1} deg, target {:.1} deg", b.servo, b.channel, b.actual_deg, b.target_deg)).collect();
        html! { <p id="rig-board-limit" class="error">{format!("The board holds servos short of their targets: {}. Widen the channels' limits in the Maestro Control Center (see PROTOCOL.md).", text.join("; "))}</p> }
    });
    let camera_problem = st
        .and_then(|s| s.tracker_status.problem.clone())
        .map(|why| html! { <p id="rig-camera-problem" class="error">{format!("The camera tracker: {why}")}</p> });
    let view = l.camera_view_url().map(|src| {
        let toggle = {
            let shown = shown.clone();
            Callback::from(move |_e: Event| shown.set(!*shown))
        };
        html! {
            <div id="rig-camera-view">
                <label class="check"><input id="rig-camera-on" type="checkbox" checked={*shown} onchange={toggle}/>
                    {"camera view: what the tracker sees, the workspace's axes (a tick every 10 mm) and the tip it found"}</label>
                { for shown.then(|| html! { <div><img id="rig-camera" src={src} alt="the camera's view" width="640" height="360"/></div> }) }
            </div>
        }
    });
    let stopping = st
        .is_some_and(|s| s.stopping)
        .then(|| html! { <p id="rig-stopping" class="warning">{"The bridge is stopping: the rig goes to the safe pose, then the bridge exits."}</p> });
    html! {
        <div id="rig-panel">
            <div class="row">
                <button id="rig-estop" class="estop" onclick={estop} title="Hold the servos where they are and refuse commands until armed (Escape)">{"E-STOP"}</button>
                { for estopped.then(|| html! { <button id="rig-arm" onclick={arm}>{"arm"}</button> }) }
                {" "}{status}
            </div>
            <div class="row">
                <label>{"bridge "}<input id="rig-url" size="28" value={l.url.clone()}/></label>
                <label>{" token "}<input id="rig-token" size="20" type="password" value={l.token.clone()}/></label>
                <button id="rig-connect" onclick={connect}>{ if matches!(l.conn, Conn::Open(_)) { "reconnect" } else { "connect" } }</button>
                <label class="check"><input id="rig-record" type="checkbox" checked={l.record} disabled={!l.bridge_records()} onchange={record}/>
                    { if l.bridge_records() { "record each run as a trial log" } else { "recording: start the bridge with --record DIR" } }</label>
            </div>
            { for camera_problem }
            { for view }
            { for stopping }
            { for first_move }
            { for limits }
            { for phase.map(|p| html! { <p id="rig-phase">{p}</p> }) }
            { for l.error.clone().map(|e| html! { <p id="rig-error" class="error">{e}</p> }) }
        </div>
    }
}
