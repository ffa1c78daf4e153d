//! The playground in the browser: a link opened in the page runs to the fingerprint the runner
//! gives for the same setup; bad links give notices and a working page; the embedded models
//! decode.
#![cfg(target_arch = "wasm32")]
use std::time::Duration;

use catheter_core::link::Setup;
use catheter_core::runner::Runner;
use wasm_bindgen_test::*;
use web::App;

wasm_bindgen_test_configure!(run_in_browser);

/// Render the page as if opened at `#fragment`, in a fresh root.
fn open(fragment: &str) -> web_sys::Element {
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
    let m = web::models().unwrap();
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
    // The workspace shows both trails, the reference path, the catheter and the field.
    assert_eq!(root.query_selector_all("#workspace polyline.trail").unwrap().length(), 2);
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
    let root = open(&format!("agent=baseline&speed=max&models={}", web::shipped_set_hash()));
    until_done(&root).await;
    assert!(text(&root, "#fingerprint").is_some());
}

#[wasm_bindgen_test]
fn the_embedded_models_decode_in_wasm() {
    let m = web::models().expect("embedded models decode");
    assert_eq!(m.surrogate.net.hidden(), 64);
    assert_eq!(m.td3.policy.algorithm(), "td3");
    assert_eq!(m.dqn.policy.algorithm(), "dqn");
}
