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
    assert_eq!(series.length(), 6, "tip, LSTM, Servo1, Servo3, X, Y");
    let want = format!("{:016x}", run_demo(&RunConfig::default()).unwrap().fingerprint());
    let shown = root.query_selector("#fingerprint").unwrap().unwrap().text_content().unwrap();
    assert_eq!(shown, want);
    let tip = root.query_selector("polyline[data-name=tip]").unwrap().unwrap();
    assert_eq!(tip.get_attribute("points").unwrap().split_whitespace().count(), 300);
    let lstm = root.query_selector("polyline[data-name=LSTM]").unwrap().unwrap();
    assert_eq!(lstm.get_attribute("points").unwrap().split_whitespace().count(), 300);
    let line = root.query_selector("#lstm-accuracy").unwrap().unwrap().text_content().unwrap();
    assert!(line.starts_with("LSTM surrogate vs twin on this run: RMSE"), "{line}");
}

#[wasm_bindgen_test]
fn the_embedded_lstm_decodes_and_predicts_in_wasm() {
    let model = web::shipped_lstm().expect("embedded model decodes");
    assert_eq!(model.net.hidden(), 64);
    let log = run_demo(&RunConfig::default()).unwrap();
    let pred = web::predict_demo(&model, &log);
    assert_eq!(pred.len(), log.samples.len());
    // The surrogate follows the twin on the demo run (burn-ndarray in wasm).
    let real: Vec<[f64; 2]> = log.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect();
    let acc = catheter_core::surrogate::metrics::Accuracy::of(&pred, &real);
    assert!(acc.rmse_mm.overall < 1.0, "{acc:?}");
}

#[wasm_bindgen_test]
fn bad_effects_are_reported_not_run() {
    let e = run_demo(&RunConfig { seed: 1, effects: "wobble".into() }).unwrap_err();
    assert!(e.contains("unknown effect 'wobble'"));
}
