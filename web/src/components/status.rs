//! The page's status lines: the notices of the link it was opened with, the run's status and
//! fingerprints, and the timing footer.

use catheter_core::link::PlantKind;
use catheter_core::runner::{Runner, Status};
use yew::prelude::*;

use crate::rig::Drive;
use crate::store::PageRef;

/// Properties of the status components.
#[derive(Properties, PartialEq, Clone)]
pub struct StatusProps {
    /// The page shown.
    pub page: PageRef,
}

/// What was ignored of the opening link, if anything.
#[function_component(Notices)]
pub fn notices(p: &StatusProps) -> Html {
    let page = p.page.get();
    let notices = &page.session.notices;
    if notices.is_empty() {
        return html! {};
    }
    html! {
        <div id="notices" class="notice">
            <strong>{"Some of the link was ignored:"}</strong>
            <ul>{ for notices.iter().map(|n| html! { <li>{n.to_string()}</li> }) }</ul>
        </div>
    }
}

/// The run's status in words and the runs' fingerprints (their `data-status` says whether
/// each is finished, for the tests and for a person).
#[function_component(RunStatus)]
pub fn run_status(p: &StatusProps) -> Html {
    let page = p.page.get();
    let s = &page.session;
    let main = s.runs.first();
    let status = |r: Option<&Runner>| match r.map(|r| r.status()) {
        Some(Status::Finished) => "finished",
        Some(Status::Waiting) => "waiting",
        Some(Status::Running) if s.playing => "running",
        Some(Status::Running) => "paused",
        None => "error",
    };
    let rig_drive = (s.setup.plant == PlantKind::Rig).then_some(&page.rig.drive);
    let status_text = match (status(main), rig_drive) {
        (_, Some(Drive::ToStart(_))) => "moving the rig to the start".to_string(),
        (_, Some(Drive::Running(Some(_)))) => "running on the rig".to_string(),
        (_, Some(Drive::Running(None))) => "waiting for your action on the rig (arrow keys or the sliders)".to_string(),
        ("error", Some(Drive::Idle)) => "ready: connect to the bridge, then run".to_string(),
        ("waiting", _) => "waiting for your action (arrow keys or the sliders)".to_string(),
        ("finished", _) if s.runs.len() > 1 && s.runs[1].status() != Status::Finished => "running the comparison".to_string(),
        (st, _) => st.to_string(),
    };
    let all_done = s.finished() || (main.is_some_and(|r| r.status() == Status::Waiting) && s.idle());
    let fingerprint =
        |r: Option<&Runner>, id: &'static str| r.map(|r| html! { <code id={id} data-status={status(Some(r))}>{format!("{:016x}", r.fingerprint())}</code> });
    html! {
        <p class="status">{"run: "}<span id="run-status" data-done={all_done.to_string()} data-goal={format!("{:.3},{:.3}", s.setup.goal_mm[0], s.setup.goal_mm[1])}>{status_text}</span>
            {" · fingerprint "}{ for fingerprint(main, "fingerprint") }
            { for fingerprint(s.runs.get(1), "fingerprint-compare").map(|f| html! { <>{" · comparison "}{f}</> }) }</p>
    }
}

/// The footer: steps per second at max speed, the longest frame and burst, the frames over
/// 17 ms and when the first frame was drawn.
#[function_component(Timings)]
pub fn timings(p: &StatusProps) -> Html {
    let page = p.page.get();
    let timing = &page.session.timing;
    let plant_name = page.session.setup.plant.to_string();
    html! {
        <footer>
            <span id="steps-per-second" data-value={timing.steps_per_second().map(|v| format!("{v:.0}")).unwrap_or_default()}>
                { timing.steps_per_second().map_or("steps per second: run at max speed to measure".to_string(), |v| format!("{v:.0} env steps per second at max speed ({plant_name})")) }</span>
            {" · longest frame "}<span id="longest-frame-ms">{format!("{:.1}", timing.longest_frame_ms)}</span>{" ms"}
            {" · longest burst "}<span id="longest-burst-ms">{format!("{:.1}", timing.longest_burst_ms)}</span>{" ms"}
            {" · frames over 17 ms "}<span id="slow-frames">{format!("{}/{}", timing.slow_frames, timing.frames)}</span>
            {" · first frame at "}<span id="first-frame-ms">{timing.first_frame_ms.map(|v| format!("{v:.0}")).unwrap_or_default()}</span>{" ms"}
        </footer>
    }
}
