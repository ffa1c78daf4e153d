//! Run with `wasm-pack test --headless --chrome core`: the twin compiled to wasm reproduces
//! the fingerprints the native build committed (the twin, the plain-Rust LSTM pass, and the
//! shipped TD3 regulating on the shipped surrogate).
#![cfg(target_arch = "wasm32")]
mod common;
use wasm_bindgen_test::*;

// In a dedicated worker: the page's main thread, which ChromeDriver talks to, is never held by
// a long fingerprint, however slow the machine (a suite on the main thread once stalled the
// renderer for 30 s on a busy one).
wasm_bindgen_test_configure!(run_in_dedicated_worker);

#[wasm_bindgen_test]
fn wasm_run_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::reference_fingerprint());
    assert_eq!(got, common::EXPECTED.trim());
}

#[wasm_bindgen_test]
fn wasm_plain_rust_lstm_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::lstm_fingerprint());
    assert_eq!(got, common::EXPECTED_LSTM.trim());
}

#[wasm_bindgen_test]
fn wasm_parses_and_writes_logs() {
    use catheter_core::log::TrialLog;
    let log = TrialLog::parse("w.csv", "0,-45,135,40,15,0\n0.1,-44,136,40,15.2,0.1\n").unwrap();
    assert_eq!(log.samples.len(), 2);
    assert!(TrialLog::parse("w.csv", "0,-45,135,40,abc,0\n").unwrap_err().to_string().contains("column 5 (X)"));
}

#[wasm_bindgen_test]
fn wasm_calibrated_surrogate_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::control_fingerprint_on(&common::calibrated_surrogate()));
    assert_eq!(got, common::EXPECTED_CALIBRATED.trim());
}

#[wasm_bindgen_test]
fn wasm_grey_box_surrogate_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::grey_box_fingerprint());
    assert_eq!(got, common::EXPECTED_GREY_BOX.trim());
}

#[wasm_bindgen_test]
fn wasm_control_loop_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::control_fingerprint());
    assert_eq!(got, common::EXPECTED_CONTROL.trim());
}

/// Hand the worker's event loop a turn (a `setTimeout` of 0) between setups, so that the test
/// runner's messages are answered while a slice runs.
async fn yield_to_the_page() {
    let promise = js_sys::Promise::new(&mut |resolve, _| {
        let set_timeout: js_sys::Function = js_sys::Reflect::get(&js_sys::global(), &"setTimeout".into()).unwrap().into();
        set_timeout.call2(&wasm_bindgen::JsValue::NULL, &resolve, &0.into()).unwrap();
    });
    wasm_bindgen_futures::JsFuture::from(promise).await.unwrap();
}

/// Every agent x plant x task the page offers, through the runner the page uses, in slices of
/// five setups, one setup per turn of the page's event loop.
macro_rules! playground_slice {
    ($($name:ident: $from:literal),+) => {$(
        #[wasm_bindgen_test]
        async fn $name() {
            let want: Vec<&str> = common::EXPECTED_PLAYGROUND.lines().skip($from).take(5).collect();
            for (k, want) in want.iter().enumerate() {
                yield_to_the_page().await;
                let got = common::playground_rows($from + k..$from + k + 1);
                assert_eq!(got.trim_end(), *want);
            }
        }
    )+};
}
playground_slice!(
    wasm_playground_0: 0, wasm_playground_5: 5, wasm_playground_10: 10, wasm_playground_15: 15, wasm_playground_20: 20, wasm_playground_25: 25, wasm_playground_30: 30, wasm_playground_35: 35,
    wasm_playground_40: 40, wasm_playground_45: 45, wasm_playground_50: 50, wasm_playground_55: 55
);

#[wasm_bindgen_test]
fn wasm_playground_table_has_every_combination() {
    assert_eq!(common::playground_setups().len(), 60);
    assert_eq!(common::EXPECTED_PLAYGROUND.lines().count(), 60);
}

#[wasm_bindgen_test]
fn wasm_links_round_trip() {
    for s in catheter_core::link::generated_setups(300, 11) {
        let (back, notices) = catheter_core::link::Setup::from_link(&s.to_link("http://127.0.0.1:8080/"));
        assert!(notices.is_empty(), "{notices:?}");
        assert_eq!(back, s);
    }
}

#[wasm_bindgen_test]
fn wasm_diagnosis_is_the_native_one() {
    // The page's diagnosis runs this code: it must print what `catheter diagnose` prints.
    assert_eq!(common::small_diagnosis_json(), common::EXPECTED_DIAGNOSIS.trim_end());
}
