//! Run with `wasm-pack test --headless --chrome core`: the twin compiled to wasm reproduces
//! the fingerprints the native build committed (the twin, the plain-Rust LSTM pass, and the
//! shipped TD3 regulating on the shipped surrogate).
#![cfg(target_arch = "wasm32")]
mod common;
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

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
fn wasm_control_loop_matches_the_native_fingerprint() {
    let got = format!("{:016x}", common::control_fingerprint());
    assert_eq!(got, common::EXPECTED_CONTROL.trim());
}

#[wasm_bindgen_test]
fn wasm_playground_runs_match_the_native_table() {
    // Every agent x plant x task the page offers, through the runner the page uses.
    let got = common::playground_table();
    for (g, w) in got.lines().zip(common::EXPECTED_PLAYGROUND.lines()) {
        assert_eq!(g, w);
    }
    assert_eq!(got.lines().count(), common::EXPECTED_PLAYGROUND.lines().count());
}

#[wasm_bindgen_test]
fn wasm_links_round_trip() {
    for s in catheter_core::link::generated_setups(300, 11) {
        let (back, notices) = catheter_core::link::Setup::from_link(&s.to_link("http://127.0.0.1:8080/"));
        assert!(notices.is_empty(), "{notices:?}");
        assert_eq!(back, s);
    }
}
