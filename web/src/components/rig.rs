//! The rig panel: the bridge's address and token, the connection's status (role, round trip,
//! rig, tracker age, board, safety, recording), a large e-stop that works in every state, arm,
//! the first move after the board powered up (which it cannot rate-limit), servos the board
//! holds short of their targets, and recording on or off.

use web_sys::HtmlInputElement;
use yew::prelude::*;

use crate::rig::{Conn, Drive, RigLink};

/// What the panel can ask.
#[derive(Clone, PartialEq)]
pub struct RigActions {
    /// Connect to (url, token).
    pub connect: Callback<(String, String)>,
    /// E-stop.
    pub estop: Callback<()>,
    /// Arm after an e-stop.
    pub arm: Callback<()>,
    /// Confirm the first move after the board powered up.
    pub first_move: Callback<()>,
    /// Record runs or not.
    pub record: Callback<bool>,
}

fn input_value(id: &str) -> String {
    web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id(id))
        .and_then(|e| wasm_bindgen::JsCast::dyn_into::<HtmlInputElement>(e).ok())
        .map(|e| e.value())
        .unwrap_or_default()
}

/// The panel for the link as it stands.
pub fn rig_panel(l: &RigLink, a: &RigActions) -> Html {
    let st = l.state.as_ref();
    let field = |k: &str| st.and_then(|s| s[k].as_str()).unwrap_or("?").to_string();
    let status = match &l.conn {
        Conn::Closed(why) => html! {
            <span id="rig-status" data-conn="closed">{"Rig: no bridge connected. "}{ why.clone().map(|w| format!("({w}) ")).unwrap_or_default() }
                {"Start "}<code>{"bridge --rig ..."}</code>{" on the machine wired to the servo board and open the page it serves, or give its address and token here."}</span>
        },
        Conn::Connecting => {
            html! { <span id="rig-status" data-conn="connecting">{format!("connecting to {}…", l.url)}</span> }
        }
        Conn::Open(role) => {
            let rig = l.hello.as_ref().map(|h| {
                let r = &h["rig"];
                format!("{} ({})", r["kind"].as_str().unwrap_or("?"), r["board"].as_str().or(r["port"].as_str()).unwrap_or(""))
            });
            let age = st.and_then(|s| s["tracker_age_s"].as_f64()).map(|a| format!(" {:.0} ms old", a * 1000.0)).unwrap_or_default();
            let rec = st.and_then(|s| s["recording"]["file"].as_str()).map(|f| {
                let name = f.rsplit('/').next().unwrap_or(f).to_string();
                format!(" · recording {name} ({} rows)", st.and_then(|s| s["recording"]["rows"].as_u64()).unwrap_or(0))
            });
            html! {
                <span id="rig-status" data-conn="open" data-role={role.clone()} data-safety={field("safety")} data-tracker={field("tracker")}>
                    {format!("connected as {role} · rig {} · round trip {} · tracker {}{age} · board {} · safety {}{}",
                        rig.unwrap_or_default(), l.rtt_ms.map(|r| format!("{r:.1} ms")).unwrap_or("…".into()), field("tracker"), field("board"), field("safety"), rec.unwrap_or_default())}
                </span>
            }
        }
    };
    let connect = {
        let c = a.connect.clone();
        Callback::from(move |_| c.emit((input_value("rig-url"), input_value("rig-token"))))
    };
    let estop = a.estop.reform(|_| ());
    let arm = a.arm.reform(|_| ());
    let record = {
        let (r, on) = (a.record.clone(), l.record);
        Callback::from(move |_e: Event| r.emit(!on))
    };
    let phase = match &l.drive {
        Drive::Idle => None,
        Drive::ToStart(_) => Some("bringing the rig to the start and letting the tip settle…"),
        Drive::Running(Some(_)) => Some("running on the rig: each step is one 100 ms period"),
        Drive::Running(None) => Some("holding: waiting for your action (arrow keys or the sliders)"),
    };
    let estopped = st.is_some_and(|s| s["safety"] == "estop");
    let first_move = st.and_then(|s| s["first_move"]["targets_deg"].as_array()).map(|t| {
        let deg = |i: usize| t.get(i).and_then(|v| v.as_f64()).unwrap_or(f64::NAN);
        let from = st.and_then(|s| s["first_move"]["from"].as_str()).unwrap_or("");
        let whence = if from == "last-written" { "where the bridge last sent them" } else { "the safe pose" };
        let go = a.first_move.reform(|_| ());
        html! {
            <p id="rig-first-move-needed" class="warning">
                {format!("The servo board has just powered up: it cannot limit the speed of its first move. The servos should rest at {whence}: Servo1 {:.1}, Servo2 {:.1}, Servo3 {:.1} deg. Check that they do, then ", deg(0), deg(1), deg(2))}
                <button id="rig-first-move" onclick={go} disabled={!l.controls() || estopped}>{"make the first move"}</button>
            </p>
        }
    });
    let limits = st.and_then(|s| s["board_limit"].as_array()).filter(|v| !v.is_empty()).map(|v| {
        let text: Vec<String> = v
            .iter()
            .map(|b| format!("Servo{} (channel {}) held at {:.1} deg, target {:.1} deg", b["servo"], b["channel"], b["actual_deg"].as_f64().unwrap_or(f64::NAN), b["target_deg"].as_f64().unwrap_or(f64::NAN)))
            .collect();
        html! { <p id="rig-board-limit" class="error">{format!("The board holds servos short of their targets: {}. Widen the channels' limits in the Maestro Control Center (see PROTOCOL.md).", text.join("; "))}</p> }
    });
    let stopping = st
        .is_some_and(|s| s["stopping"] == true)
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
            { for stopping }
            { for first_move }
            { for limits }
            { for phase.map(|p| html! { <p id="rig-phase">{p}</p> }) }
            { for l.error.clone().map(|e| html! { <p id="rig-error" class="error">{e}</p> }) }
        </div>
    }
}
