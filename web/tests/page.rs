//! The playground in the browser: a link opened in the page runs to the fingerprint the runner
//! gives for the same setup; bad links give notices and a working page; the shipped models
//! decode. The page fetches its shipped models; these tests embed them and install them.
#![cfg(target_arch = "wasm32")]
use std::time::Duration;

use catheter_core::link::Setup;
use catheter_core::runner::Runner;
use wasm_bindgen_test::*;
use web::App;

wasm_bindgen_test_configure!(run_in_browser);

static LSTM_MODEL: &[u8] = include_bytes!("../../models/lstm.safetensors");
static DQN_MODEL: &[u8] = include_bytes!("../../models/dqn.safetensors");
static TD3_MODEL: &[u8] = include_bytes!("../../models/td3.safetensors");
static LSTM_TRIAL_MODEL: &[u8] = include_bytes!("../../models/lstm_trial.safetensors");

/// The shipped models, installed as the page installs what it fetched.
fn models() -> std::rc::Rc<catheter_core::runner::Models> {
    if web::models().is_err() {
        web::install_shipped(LSTM_MODEL, DQN_MODEL, TD3_MODEL, LSTM_TRIAL_MODEL).expect("the shipped models decode");
    }
    web::models().unwrap()
}

/// The shipped set's hash.
fn shipped_hash() -> String {
    models();
    web::shipped_set_hash()
}

/// Render the page as if opened at `#fragment`, in a fresh root.
fn open(fragment: &str) -> web_sys::Element {
    models();
    let w = web_sys::window().unwrap();
    w.history().unwrap().replace_state_with_url(&wasm_bindgen::JsValue::NULL, "", Some(&format!("#{fragment}"))).unwrap();
    let doc = w.document().unwrap();
    let root = doc.create_element("div").unwrap();
    doc.body().unwrap().append_child(&root).unwrap();
    yew::Renderer::<App>::with_root(root.clone()).render();
    root
}

fn text(root: &web_sys::Element, sel: &str) -> Option<String> {
    root.query_selector(sel).unwrap().and_then(|e| e.text_content())
}

async fn until_done(root: &web_sys::Element) {
    for _ in 0..600 {
        yew::platform::time::sleep(Duration::from_millis(50)).await;
        let done = root.query_selector("#run-status").unwrap().and_then(|e| e.get_attribute("data-done"));
        if done.as_deref() == Some("true") {
            return;
        }
    }
    panic!("the run did not end in 30 s: {:?}", text(root, "#run-status"));
}

fn expected(fragment: &str) -> (String, Option<String>) {
    let m = models();
    let (s, _) = Setup::from_link(fragment);
    let mut r = Runner::primary(&s, &m).unwrap();
    r.run_to_end();
    let c = Runner::comparison(&s, &m).map(|c| {
        let mut c = c.unwrap();
        c.run_to_end();
        format!("{:016x}", c.fingerprint())
    });
    (format!("{:016x}", r.fingerprint()), c)
}

#[wasm_bindgen_test]
async fn a_link_runs_in_the_page_to_the_runners_fingerprint() {
    let link = "agent=td3&plant=twin&effects=hysteresis,backlash&task=line&speed=max&compare=baseline&seed=2";
    let root = open(link);
    until_done(&root).await;
    let (want, want_c) = expected(link);
    assert_eq!(text(&root, "#fingerprint").unwrap(), want);
    assert_eq!(text(&root, "#fingerprint-compare"), want_c);
    // The workspace shows both trails (on its canvas, a marker at each end), the reference
    // path, the catheter and the field.
    assert_eq!(root.query_selector_all("#workspace circle.trail-tip").unwrap().length(), 2);
    let painted = root.query_selector("#workspace-lines").unwrap().and_then(|c| c.get_attribute("data-full-redraws"));
    assert!(painted.is_some_and(|n| n.parse::<u32>().unwrap() >= 1), "the trails' canvas was painted");
    assert!(root.query_selector("#reference").unwrap().is_some());
    assert!(root.query_selector("#catheter").unwrap().is_some() && root.query_selector("#field-arrow").unwrap().is_some());
    assert!(root.query_selector("#reachable").unwrap().is_some());
    // The path metrics, one column per run.
    assert_eq!(root.query_selector_all("#metrics td[data-key=reached]").unwrap().length(), 2);
    let sps = root.query_selector("#steps-per-second").unwrap().unwrap().get_attribute("data-value").unwrap();
    assert!(sps.parse::<f64>().unwrap() > 0.0, "the page timed its steps: {sps}");
}

#[wasm_bindgen_test]
async fn a_bad_link_gives_notices_and_a_working_page() {
    let root = open("agent=baseline&colour=red&goal=abc&seed=-3&speed=max&eps=%3Cb%3E");
    until_done(&root).await;
    let notices = text(&root, "#notices").unwrap();
    for key in ["'colour=red'", "'goal=abc'", "'seed=-3'", "'eps=<b>'"] {
        assert!(notices.contains(key), "{key} in {notices}");
    }
    assert!(root.query_selector("#notices b").unwrap().is_none(), "values are shown as text, not markup");
    let (want, _) = expected("agent=baseline&speed=max");
    assert_eq!(text(&root, "#fingerprint").unwrap(), want);
}

#[wasm_bindgen_test]
async fn the_rig_without_a_bridge_says_so() {
    let root = open("plant=rig");
    yew::platform::time::sleep(Duration::from_millis(100)).await;
    assert!(text(&root, "#rig-panel").unwrap().contains("no bridge connected"));
    // Nothing runs: the status says what to do; the e-stop and the connect button are there.
    assert!(text(&root, "#run-status").unwrap().contains("connect to the bridge"));
    assert!(root.query_selector("#rig-estop").unwrap().is_some() && root.query_selector("#rig-connect").unwrap().is_some());
    assert!(root.query_selector("#fingerprint").unwrap().is_none(), "no run without a bridge");
}

#[wasm_bindgen_test]
async fn a_link_of_another_model_set_runs_nothing_and_says_so() {
    let root = open("agent=td3&models=0123456789abcdef");
    yew::platform::time::sleep(Duration::from_millis(100)).await;
    let e = text(&root, "#run-error").unwrap_or_default();
    assert!(e.contains("0123456789abcdef") && e.contains("does not have"), "{e}");
    assert!(root.query_selector("#fingerprint").unwrap().is_none(), "no run under another set's name");
    // The shipped set's own hash is the shipped set: it runs.
    let root = open(&format!("agent=baseline&speed=max&models={}", shipped_hash()));
    until_done(&root).await;
    assert!(text(&root, "#fingerprint").is_some());
}

#[wasm_bindgen_test]
fn the_shipped_models_decode_in_wasm() {
    let m = models();
    assert_eq!(m.surrogate.hidden(), 64);
    assert_eq!(m.td3.policy.algorithm(), "td3");
    assert_eq!(m.dqn.policy.algorithm(), "dqn");
}

/// `files` as the chosen files of the `<input type=file>` at `sel`, and its change event.
fn choose_files(root: &web_sys::Element, sel: &str, files: &[(&str, &[u8])]) {
    use wasm_bindgen::JsCast;
    let dt = web_sys::DataTransfer::new().unwrap();
    for (name, bytes) in files {
        let parts = js_sys::Array::of1(&js_sys::Uint8Array::from(*bytes));
        dt.items().add_with_file(&web_sys::File::new_with_u8_array_sequence(&parts, name).unwrap()).unwrap();
    }
    let input: web_sys::HtmlInputElement = root.query_selector(sel).unwrap().unwrap().unchecked_into();
    input.set_files(Some(&dt.files().unwrap()));
    input.dispatch_event(&web_sys::Event::new("change").unwrap()).unwrap();
}

async fn until_set(root: &web_sys::Element, hash: &str) {
    for _ in 0..200 {
        yew::platform::time::sleep(Duration::from_millis(50)).await;
        let h = root.query_selector("#model-set-name").unwrap().and_then(|e| e.get_attribute("data-hash"));
        if h.as_deref() == Some(hash) {
            return;
        }
    }
    panic!("the page did not switch to the set {hash}: {:?} {:?}", text(root, "#model-set-name"), text(root, "#models-error"));
}

#[wasm_bindgen_test]
async fn a_model_set_dropped_in_as_files_runs_and_its_links_name_it() {
    use wasm_bindgen::JsCast;
    // A set other than the shipped one: the shipped TD3 with one weight changed.
    let mut td3 = TD3_MODEL.to_vec();
    let n = td3.len();
    td3[n - 2] ^= 0x40;
    let hash = catheter_core::link::model_set_hash_of(LSTM_MODEL, DQN_MODEL, &td3);
    let theirs = catheter_core::runner::Models::decode(LSTM_MODEL, DQN_MODEL, &td3).unwrap();
    let fragment = "agent=td3&plant=twin&speed=max&seed=5";
    let want = {
        let (s, _) = Setup::from_link(fragment);
        let mut r = Runner::primary(&s, &theirs).unwrap();
        r.run_to_end();
        format!("{:016x}", r.fingerprint())
    };
    assert_ne!(want, expected(fragment).0, "the changed weight changes the run");

    let root = open(fragment);
    until_done(&root).await;
    assert_eq!(text(&root, "#fingerprint").unwrap(), expected(fragment).0);
    let manifest = format!(r#"{{"set_hash": "{hash}"}}"#);
    choose_files(
        &root,
        "#model-files",
        &[("manifest.json", manifest.as_bytes()), ("lstm.safetensors", LSTM_MODEL), ("dqn.safetensors", DQN_MODEL), ("td3.safetensors", &td3)],
    );
    until_set(&root, &hash).await;
    until_done(&root).await;
    assert_eq!(text(&root, "#fingerprint").unwrap(), want, "the page ran the dropped set");
    let href = web_sys::window().unwrap().location().href().unwrap();
    assert!(href.contains(&format!("models={hash}")), "the address names the set: {href}");
    assert!(text(&root, "#diagnosis-set").unwrap().contains(&hash), "the diagnosis is of the page's surrogate");

    // Files whose manifest describes another set: refused, and the page keeps its set.
    choose_files(
        &root,
        "#model-files",
        &[
            ("manifest.json", br#"{"set_hash": "0123456789abcdef"}"#),
            ("lstm.safetensors", LSTM_MODEL),
            ("dqn.safetensors", DQN_MODEL),
            ("td3.safetensors", TD3_MODEL),
        ],
    );
    for _ in 0..100 {
        yew::platform::time::sleep(Duration::from_millis(50)).await;
        if text(&root, "#models-error").is_some() {
            break;
        }
    }
    let e = text(&root, "#models-error").unwrap_or_default();
    assert!(e.contains("0123456789abcdef") && e.contains("the set was changed after"), "{e}");
    assert_eq!(root.query_selector("#model-set-name").unwrap().unwrap().get_attribute("data-hash").unwrap(), hash);
    // A set missing a file says which.
    choose_files(&root, "#model-files", &[("lstm.safetensors", LSTM_MODEL)]);
    yew::platform::time::sleep(Duration::from_millis(300)).await;
    let e = text(&root, "#models-error").unwrap_or_default();
    assert!(e.contains("dqn.safetensors, td3.safetensors"), "{e}");

    // Back to the shipped set: its run again, under a link that names no set.
    let back: web_sys::HtmlElement = root.query_selector("#model-shipped").unwrap().unwrap().unchecked_into();
    back.click();
    until_set(&root, &shipped_hash()).await;
    until_done(&root).await;
    assert_eq!(text(&root, "#fingerprint").unwrap(), expected(fragment).0);
    let href = web_sys::window().unwrap().location().href().unwrap();
    assert!(!href.contains("models="), "{href}");
}

#[wasm_bindgen_test]
fn the_axes_tick_at_round_numbers_inside_the_range() {
    use web::plot::{tick_label, ticks};
    let near = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
    assert!(near(&ticks(0.0, 15.3, 5).values, &[0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0]), "{:?}", ticks(0.0, 15.3, 5).values);
    assert!(near(&ticks(0.0, 15.3, 3).values, &[0.0, 5.0, 10.0, 15.0]), "{:?}", ticks(0.0, 15.3, 3).values);
    assert!(near(&ticks(-0.27, 0.93, 4).values, &[-0.2, 0.0, 0.2, 0.4, 0.6, 0.8]), "{:?}", ticks(-0.27, 0.93, 4).values);
    assert!(near(&ticks(12.1, 12.9, 4).values, &[12.2, 12.4, 12.6, 12.8]), "{:?}", ticks(12.1, 12.9, 4).values);
    for (lo, hi) in [(0.0, 1.0), (-3.3, 7.7), (100.0, 100.5), (-1e-3, 2e-3)] {
        let t = ticks(lo, hi, 5).values;
        assert!((3..=11).contains(&t.len()), "{lo}..{hi}: {t:?}");
        assert!(t.iter().all(|v| *v >= lo - 1e-12 && *v <= hi + 1e-12), "{lo}..{hi}: {t:?}");
    }
    assert!(ticks(1.0, 1.0, 5).values.is_empty() && ticks(f64::NAN, 1.0, 5).values.is_empty());
    assert_eq!((tick_label(0.2, 0.2), tick_label(15.0, 5.0), tick_label(0.005, 0.005)), ("0.2".into(), "15".into(), "0.005".into()));
    assert!(ticks(-1.0, 1.0, 4).values.iter().all(|v| !(*v == 0.0 && v.is_sign_negative())), "no -0 tick");
    let t = ticks(-0.27, 0.93, 4);
    assert!((t.step - 0.2).abs() < 1e-12 && t.label(0.4) == "0.4", "{t:?}");
}

#[wasm_bindgen_test]
fn a_growing_series_keeps_the_points_it_drew() {
    use web::plot::{decimated, MAX_DRAWN_POINTS};
    let (a, b): (Vec<usize>, Vec<usize>) = ((0..1000).collect(), (0..1100).collect());
    let ka: Vec<usize> = decimated(&a, MAX_DRAWN_POINTS).copied().collect();
    let kb: Vec<usize> = decimated(&b, MAX_DRAWN_POINTS).copied().collect();
    // The same k (2): every point kept before is kept now, but the old last.
    assert_eq!(ka[..ka.len() - 1], kb[..ka.len() - 1]);
    assert!(ka.len() <= MAX_DRAWN_POINTS + 1 && kb.len() <= MAX_DRAWN_POINTS + 1);
}

/// The page's reducer alone, without its DOM: a link plays to the runner's fingerprint on
/// animation-frame actions, and stops asking for frames when it ends.
#[wasm_bindgen_test]
fn the_reducer_plays_a_link_to_the_runners_fingerprint() {
    use web::store::{Action, Effect, Page};
    let link = "agent=td3&plant=surrogate&speed=max&compare=baseline&seed=4";
    let models = models();
    let (setup, _) = Setup::from_link(link);
    let session = web::session::Session::new(setup, &models);
    let mut page = Page::new(models, session, web::rig::RigLink::new(String::new(), String::new()), "http://page/".into());
    assert_eq!(page.reduce(Action::Play(true)).effects, vec![Effect::NextFrame]);
    let mut frames = 0;
    loop {
        frames += 1;
        let r = page.reduce(Action::Frame { now_ms: frames as f64 * 16.0, gap_ms: Some(16.0) });
        if !r.effects.contains(&Effect::NextFrame) {
            // The last frame redraws.
            assert!(r.render && !page.session.playing);
            break;
        }
        assert!(frames < 100_000, "the run never ended");
    }
    let (want, want_c) = expected(link);
    let fp: Vec<String> = page.session.runs.iter().map(|r| format!("{:016x}", r.fingerprint())).collect();
    assert_eq!(fp, [Some(want), want_c].into_iter().flatten().collect::<Vec<_>>());
    // The share link replays the same run.
    let r = page.reduce(Action::Share);
    let shown = page.link.clone().unwrap();
    assert!(r.effects.contains(&Effect::ShowLink(shown.clone())) && shown.starts_with("http://page/#"), "{shown}");
    assert_eq!(expected(shown.split_once('#').unwrap().1).0, fp[0]);
}

/// A rig link takes control of the rig only once the page knows its set (the bridge's may
/// still be loading), and never under another set's name: connected by hand (to watch and
/// e-stop), a run is refused.
#[wasm_bindgen_test]
fn a_rig_link_connects_once_its_set_is_known_and_never_runs_another_set() {
    use catheter_core::link::PlantKind;
    use catheter_wire::{Role, ServerMsg};
    use web::rig::{Conn, Drive, RigLink};
    use web::store::{Action, Effect, Page};
    let models = models();
    let socket = Effect::OpenSocket("ws://rig/ws".into());
    let page = |set: Option<String>, pending: bool| {
        let setup = Setup { plant: PlantKind::Rig, models: set, ..Default::default() };
        let session = web::session::Session::new(setup, &models);
        let mut page = Page::new(models.clone(), session, RigLink::new("ws://rig/ws".into(), "tok".into()), "http://page/".into());
        page.set_pending = pending;
        page
    };
    // The shipped set's link, the bridge's answer still to come: it connects once it has come.
    let mut p = page(None, true);
    assert!(!p.reduce(Action::Mounted).effects.contains(&socket));
    assert_eq!(p.rig.conn, Conn::Closed(None));
    assert!(p.reduce(Action::SetSettled).effects.contains(&socket));
    assert_eq!(p.rig.conn, Conn::Connecting);
    assert!(!p.reduce(Action::SetSettled).effects.contains(&socket), "one connection");
    // Settled before the playground mounted: at once, once.
    let mut p = page(Some(shipped_hash()), false);
    let (a, b) = (p.reduce(Action::SetSettled).effects, p.reduce(Action::Mounted).effects);
    assert_eq!(a.iter().chain(&b).filter(|e| **e == socket).count(), 1);
    // Another set's link: no connection of itself, even once settled.
    let mut p = page(Some("0123456789abcdef".into()), false);
    assert!(!p.reduce(Action::Mounted).effects.contains(&socket) && !p.reduce(Action::SetSettled).effects.contains(&socket));
    assert!(p.session.error.as_deref().is_some_and(|e| e.contains("0123456789abcdef")));
    // By hand it connects as the controller (the e-stop and the rig's state are there), but
    // runs nothing; the same page on the shipped set's link runs.
    let controlling = |p: &mut Page| {
        assert!(p.reduce(Action::Connect("ws://rig/ws".into(), "tok".into())).effects.contains(&socket));
        p.reduce(Action::SocketOpened);
        p.reduce(Action::Heard(Box::new(Ok(ServerMsg::Authed { role: Role::Control, client: 1 })), 0.0));
        assert_eq!(p.rig.conn, Conn::Open(Role::Control));
    };
    controlling(&mut p);
    p.session.error = None;
    p.reduce(Action::Play(true));
    assert!(!p.session.playing && p.rig.drive == Drive::Idle, "{:?}", p.rig.drive);
    assert!(p.session.error.as_deref().is_some_and(|e| e.contains("0123456789abcdef")));
    let mut p = page(None, false);
    controlling(&mut p);
    p.reduce(Action::Play(true));
    assert!(p.session.playing && p.rig.drive == Drive::ToStart(None), "{:?}", p.rig.drive);
    // Reset and Step stop the run on the rig where it stands.
    for stop in [Action::Reset, Action::Step] {
        p.reduce(stop);
        assert!(!p.session.playing && p.rig.drive == Drive::Idle, "{:?}", p.rig.drive);
        p.reduce(Action::Play(true));
        assert_eq!(p.rig.drive, Drive::ToStart(None));
    }
    // Connected by hand before the bridge has said which set it serves: no run yet (the page
    // may start again on the bridge's set).
    let mut p = page(None, true);
    controlling(&mut p);
    p.reduce(Action::Play(true));
    assert!(!p.session.playing && p.rig.drive == Drive::Idle, "{:?}", p.rig.drive);
    assert!(p.rig.error.as_deref().is_some_and(|e| e.contains("model set")), "{:?}", p.rig.error);
}

/// The page's rig loop driven by a bridge made of messages: it authenticates, brings the rig
/// to the start until the tip rests, runs one command per state, records the run, and ends
/// it; an e-stop ends a second run at once.
#[wasm_bindgen_test]
fn the_reducer_runs_the_rig_through_the_bridges_messages() {
    use catheter_core::link::{AgentKind, PlantKind};
    use catheter_core::rig::ServoCommand;
    use catheter_wire::{BoardLink, ClientMsg, Mode, Role, ServerMsg, State, TipSample, TrackerHealth};
    use web::rig::{Conn, Drive, RigLink};
    use web::store::{Action, Effect, Page};
    let models = models();
    let setup = Setup { plant: PlantKind::Rig, agent: AgentKind::Td3, ..Default::default() };
    let session = web::session::Session::new(setup, &models);
    let mut page = Page::new(models.clone(), session, RigLink::new("ws://rig/ws".into(), "tok".into()), "http://page/".into());
    assert!(page.reduce(Action::Mounted).effects.contains(&Effect::OpenSocket("ws://rig/ws".into())));
    assert_eq!(page.rig.conn, Conn::Connecting);
    let doc = include_str!("../../bridge/PROTOCOL.md");
    let hello = doc.split_once(r#"{"op":"hello""#).and_then(|(_, b)| b.split("```").next()).unwrap();
    let hello = ServerMsg::from_json(&format!(r#"{{"op":"hello"{hello}"#)).expect("PROTOCOL.md shows a hello");
    let heard = |page: &mut Page, m: ServerMsg, now: f64| page.reduce(Action::Heard(Box::new(Ok(m)), now));
    page.reduce(Action::SocketOpened);
    heard(&mut page, hello, 0.0);
    assert_eq!(page.rig.take_outbox(), vec![ClientMsg::Auth { token: "tok".into(), role: Role::Control }]);
    heard(&mut page, ServerMsg::Authed { role: Role::Control, client: 1 }, 0.0);
    assert_eq!(page.rig.conn, Conn::Open(Role::Control));
    // The rig: the tip settles where the surrogate says for the targets it holds.
    let mut plant = models.surrogate_plant();
    let (mut targets, mut last_seq, mut written_t_s): (Option<[f64; 2]>, Option<u64>, Option<f64>) = (None, None, None);
    let (mut records, mut commands) = (Vec::new(), 0);
    let mut state = |k: u64, targets: Option<[f64; 2]>, last_seq, written_t_s, safety| State {
        seq: k,
        t_s: k as f64 * 0.1,
        safety,
        targets_deg: targets.map(|t| [t[0], t[0] + 180.0, t[1]]),
        goal_deg: targets,
        actual_deg: targets.map(|t| [Some(t[0]), Some(t[0] + 180.0), Some(t[1])]),
        tip: targets.map(|t| {
            let p = plant.settled_mm(ServoCommand::new(t[0], t[1]));
            TipSample { t_s: k as f64 * 0.1, x_mm: p[0], y_mm: p[1], confidence: None, latency_s: None }
        }),
        tracker: if targets.is_some() { TrackerHealth::Ok } else { TrackerHealth::Missing },
        tracker_age_s: targets.map(|_| 0.02),
        tracker_rejected: 0,
        tracker_status: Default::default(),
        board: BoardLink::Ok,
        board_problem: None,
        board_refusal: None,
        board_limit: None,
        first_move: None,
        stopping: false,
        collecting: false,
        step_limit_deg: 5.0,
        controller: true,
        observers: 0,
        last_seq,
        written_t_s,
        recording: None,
        record_error: None,
    };
    assert!(page.reduce(Action::Play(true)).effects.is_empty(), "a rig run asks for no frames");
    assert_eq!(page.rig.drive, Drive::ToStart(None));
    let mut k = 0u64;
    while page.session.playing {
        k += 1;
        assert!(k < 5000, "the rig run never ended: {:?}", page.rig.drive);
        let st = state(k, targets, last_seq, written_t_s, Mode::Armed);
        heard(&mut page, ServerMsg::State(st), k as f64 * 100.0);
        for m in page.rig.take_outbox() {
            match m {
                ClientMsg::Command { seq, servo1, servo3 } => {
                    (targets, last_seq, written_t_s) = (Some([servo1, servo3]), Some(seq), Some(k as f64 * 0.1 + 0.001));
                    commands += 1;
                }
                ClientMsg::Record { on } => records.push(on),
                ClientMsg::Ping { .. } => {}
                other => panic!("the page sent {other:?}"),
            }
        }
    }
    assert_eq!(page.rig.drive, Drive::Idle);
    assert_eq!(page.rig.error, None);
    assert_eq!(records, [true, false], "the run was recorded, from its first step to its end");
    let run = &page.session.runs[0];
    let steps = run.trace().steps();
    assert!(steps > 0 && run.status() == catheter_core::runner::Status::Finished, "{steps} steps");
    // One command per step, and the start's until the tip rested for a second.
    assert!(commands > steps && commands < steps + 40, "{commands} commands for {steps} steps");
    // An e-stop from the bridge ends the next run at its next state.
    page.reduce(Action::Play(true));
    assert_eq!(page.rig.drive, Drive::ToStart(None));
    heard(&mut page, ServerMsg::State(state(k + 1, targets, last_seq, written_t_s, Mode::Estop)), (k + 1) as f64 * 100.0);
    assert_eq!(page.rig.drive, Drive::Idle);
    assert!(!page.session.playing && page.rig.error.as_deref().unwrap_or("").contains("e-stopped"), "{:?}", page.rig.error);
}

/// The canvas appends what a line gained since its last draw, and repaints whole only when the
/// frame or a line's look changes, or a line lost final points (its stride doubled: a new
/// decimation).
#[wasm_bindgen_test]
fn a_canvas_appends_new_points_and_repaints_only_when_it_must() {
    use web::canvas::{plan, Drawn, Frame, Line, Plan, Style};
    let frame = Frame { ax: 1.0, bx: 0.0, ay: -1.0, by: 100.0, clip: [0.0, 0.0, 100.0, 100.0], size: [100.0, 100.0] };
    let style = Style { colour: "red".into(), width: 1.5, dash: None };
    let line = |n: usize| Line { key: "x".into(), style: style.clone(), points: (0..n).map(|i| [i as f64, 0.0]).collect(), stable: n.saturating_sub(1) };
    let drawn = Drawn::default();
    assert_eq!(plan(&drawn, &frame, &[line(5)]), Plan::Full, "nothing drawn yet");
    // Drawn through point 4 (its four first final): the next draw strokes from point 3.
    let drawn = web::canvas::drawn_after(&frame, &[line(5)]);
    assert_eq!(plan(&drawn, &frame, &[line(9)]), Plan::Append(vec![(0, 3)]));
    assert_eq!(plan(&drawn, &frame, &[line(5)]), Plan::Append(vec![]), "nothing new: nothing stroked");
    assert_eq!(plan(&drawn, &frame, &[line(3)]), Plan::Full, "fewer final points: a new run, or a new stride");
    let moved = Frame { by: 90.0, ..frame };
    assert_eq!(plan(&drawn, &moved, &[line(9)]), Plan::Full, "rescaled");
    let mut dashed = line(9);
    dashed.style.dash = Some([5.0, 4.0]);
    assert_eq!(plan(&drawn, &frame, &[dashed]), Plan::Full, "restyled");
}

/// A plot keeps its ranges while the data stays inside them and fills half of them, and grows
/// them with headroom when it leaves; a series keeps the same points at a stride that doubles.
#[wasm_bindgen_test]
fn a_growing_plot_keeps_its_ranges_and_its_points() {
    use web::plot::{grown_view, kept_indices};
    let v = grown_view(None, [0.0, 10.0, -1.0, 1.0]);
    assert_eq!(v, [-1.0, 15.0, -1.2, 1.2]);
    assert_eq!(grown_view(Some(v), [-0.5, 14.0, -1.0, 1.1]), v, "inside: the same");
    assert_ne!(grown_view(Some(v), [-0.5, 16.0, -1.0, 1.0]), v, "past the right edge");
    assert_ne!(grown_view(Some(v), [0.0, 5.0, -0.1, 0.1]), v, "a new, smaller run refits");
    let (a, sa) = kept_indices(1000, 600);
    let (b, sb) = kept_indices(1003, 600);
    assert_eq!((a[..sa].to_vec(), sa), (b[..sa].to_vec(), 500), "stride 2: the same final points");
    assert!(sb >= sa && *b.last().unwrap() == 1002, "and the last point");
    assert!(kept_indices(1300, 600).1 < sa, "the stride doubles: fewer final points");
}

/// The page's shadow of the bridge's rows is the batch prediction of the same trial (what
/// `catheter validate` prints), its gap figures are kept as rows come, and rows that did not
/// come are counted.
#[wasm_bindgen_test]
fn the_pages_shadow_of_the_bridges_rows_is_the_batch_prediction() {
    use catheter_core::protocol::{collect_named, ProtocolSet};
    use catheter_core::rig::effects::Effects;
    let models = models();
    let mut shadow = web::shadow::Shadow::new(&models);
    let logs = collect_named(ProtocolSet::Test, 2, 9, &Effects::parse("hysteresis,latency").unwrap());
    for (name, log) in &logs {
        let lines: Vec<String> = log.samples.iter().map(|s| s.csv_row()).collect();
        // In two messages, as the bridge sends a recording's rows.
        let (a, b) = lines.split_at(lines.len() / 2);
        shadow.on_rows(catheter_wire::RecordedRows { file: name.clone(), first: 0, lines: a.to_vec() });
        shadow.on_rows(catheter_wire::RecordedRows { file: name.clone(), first: a.len() as u64, lines: b.to_vec() });
    }
    // The batch, on the logs as their files hold them.
    let read: Vec<catheter_core::log::TrialLog> = logs.iter().map(|(n, l)| catheter_core::log::TrialLog::parse(n, &l.to_csv()).unwrap()).collect();
    let (m, start) = models.trial_model.clone().expect("the shipped set has a stateful surrogate");
    let batch = m.predict_logs_from(catheter_core::surrogate::trial::Context::Trial, start, &read);
    assert_eq!(shadow.shadows.fingerprint(), catheter_core::surrogate::shadow::fingerprint(&batch));
    let whole = shadow.shadows.rmse_mm().unwrap();
    assert!((shadow.rmse_mm().unwrap() - whole).abs() < 1e-9, "{:?} vs {whole}", shadow.rmse_mm());
    assert!(!shadow.gap_cells().is_empty() && shadow.not_ready().is_some(), "two trials: not enough for a diagnosis");
    assert_eq!(shadow.missed, 0);
    shadow.on_rows(catheter_wire::RecordedRows {
        file: logs[0].0.clone(),
        first: read[0].samples.len() as u64 + 3,
        lines: vec![logs[0].1.samples[0].csv_row()],
    });
    assert_eq!(shadow.missed, 3, "a gap of three rows");
}

/// A recording dropped into the page replays with the shadow to `catheter validate`'s
/// prediction of it (the fingerprint), the link names it by its content hash, and a link of
/// another recording refuses the files, naming them.
#[wasm_bindgen_test]
fn a_dropped_recording_replays_to_validates_prediction_and_its_link_refuses_other_files() {
    use catheter_core::protocol::{collect_as_files, ProtocolSet};
    use catheter_core::rig::effects::Effects;
    use web::store::{Action, Effect, Page};
    let models = models();
    let logs = collect_as_files(ProtocolSet::Test, 3, 11, &Effects::parse("hysteresis,backlash").unwrap());
    let mut files: Vec<(String, Vec<u8>)> = logs.iter().map(|(n, l)| (n.clone(), l.to_csv().into_bytes())).collect();
    files.push(("collect.json".into(), b"{}".to_vec()));
    let new_page = |link: &str| {
        let (setup, _) = Setup::from_link(link);
        let session = web::session::Session::new(setup, &models);
        Page::new(models.clone(), session, web::rig::RigLink::new(String::new(), String::new()), "http://page/".into())
    };
    let mut page = new_page("speed=max");
    let r = page.reduce(Action::Replay(Ok(files.clone())));
    let hash = catheter_core::link::recording_hash(&files[..3]);
    assert!(r.effects.iter().any(|e| matches!(e, Effect::ShowLink(l) if l.contains(&format!("recording={hash}")))), "{:?}", r.effects);
    for k in 0..10_000 {
        let r = page.reduce(Action::Frame { now_ms: k as f64 * 16.0, gap_ms: Some(16.0) });
        if !r.effects.contains(&Effect::NextFrame) {
            break;
        }
    }
    assert!(page.replay.as_ref().is_some_and(|r| r.done()));
    let read: Vec<catheter_core::log::TrialLog> = logs.iter().map(|(n, l)| catheter_core::log::TrialLog::parse(n, &l.to_csv()).unwrap()).collect();
    let (m, start) = models.trial_model.clone().unwrap();
    let batch = m.predict_logs_from(catheter_core::surrogate::trial::Context::Trial, start, &read);
    assert_eq!(page.shadow.shadows.fingerprint(), catheter_core::surrogate::shadow::fingerprint(&batch));
    assert_eq!(page.shadow.rows(), batch.len());
    // The link of another recording: these files are refused, by name.
    let mut other = new_page(&format!("recording={}", "0123456789abcdef"));
    other.reduce(Action::Replay(Ok(files)));
    let why = other.replay_error.clone().unwrap_or_default();
    assert!(other.replay.is_none() && why.contains(&logs[0].0) && why.contains("0123456789abcdef"), "{why}");
}
