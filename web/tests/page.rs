//! The page renders the twin's demo run: plots and the run's fingerprint.
#![cfg(target_arch = "wasm32")]
use std::time::Duration;
use wasm_bindgen_test::*;
use web::{run_demo, App, RunConfig};

wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
async fn page_draws_the_trajectory_and_shows_the_fingerprint() {
    let doc = web_sys::window().unwrap().document().unwrap();
    let root = doc.create_element("div").unwrap();
    doc.body().unwrap().append_child(&root).unwrap();
    yew::Renderer::<App>::with_root(root.clone()).render();
    yew::platform::time::sleep(Duration::from_millis(100)).await;
    let series = root.query_selector_all("polyline.series").unwrap();
    assert_eq!(series.length(), 5, "tip, Servo1, Servo3, X, Y");
    let want = format!("{:016x}", run_demo(&RunConfig::default()).unwrap().fingerprint());
    let shown = root.query_selector("#fingerprint").unwrap().unwrap().text_content().unwrap();
    assert_eq!(shown, want);
    let tip = root.query_selector("polyline[data-name=tip]").unwrap().unwrap();
    assert_eq!(tip.get_attribute("points").unwrap().split_whitespace().count(), 300);
}

#[wasm_bindgen_test]
fn bad_effects_are_reported_not_run() {
    let e = run_demo(&RunConfig { seed: 1, effects: "wobble".into() }).unwrap_err();
    assert!(e.contains("unknown effect 'wobble'"));
}
