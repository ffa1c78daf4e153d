//! The twin's reference run gives the committed fingerprint; the wasm build checks the same
//! file (tests/wasm.rs), so native and wasm agree bit for bit.
mod common;

/// Compare `got` with the committed `expected`, or rewrite `file` with UPDATE_FINGERPRINTS=1.
fn check_or_update(got: u64, expected: &str, file: &str, what: &str) {
    let got = format!("{got:016x}");
    if common::update_fingerprints() {
        std::fs::write(format!("{}/tests/data/{file}", env!("CARGO_MANIFEST_DIR")), format!("{got}\n")).unwrap();
        return;
    }
    assert_eq!(got, expected.trim(), "{what}'s numbers changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
}

#[test]
fn native_run_matches_the_committed_fingerprint() {
    check_or_update(common::reference_fingerprint(), common::EXPECTED, "twin_fingerprint.txt", "the twin");
}

#[test]
fn native_plain_rust_lstm_matches_the_committed_fingerprint() {
    check_or_update(common::lstm_fingerprint(), common::EXPECTED_LSTM, "lstm_fingerprint.txt", "the plain-Rust LSTM");
}

#[test]
fn the_fingerprint_depends_on_the_seed() {
    use catheter_core::protocol::{generate, ProtocolSet};
    use catheter_core::rig::Twin;
    let spec = &generate(ProtocolSet::Test, 1, 7)[0];
    let a = Twin::nominal(1).run_trial(spec).fingerprint();
    let b = Twin::nominal(1).run_trial(spec).fingerprint();
    let c = Twin::nominal(2).run_trial(spec).fingerprint();
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn native_control_loop_matches_the_committed_fingerprint() {
    check_or_update(common::control_fingerprint(), common::EXPECTED_CONTROL, "control_fingerprint.txt", "the shipped TD3 on the shipped surrogate");
}

#[test]
fn native_control_loop_on_a_calibrated_surrogate_matches_the_committed_fingerprint() {
    let s = common::calibrated_surrogate();
    check_or_update(common::control_fingerprint_on(&s), common::EXPECTED_CALIBRATED, "calibrated_fingerprint.txt", "the shipped TD3 on a calibrated surrogate");
}

#[test]
fn native_grey_box_surrogate_matches_the_committed_fingerprint() {
    check_or_update(common::grey_box_fingerprint(), common::EXPECTED_GREY_BOX, "grey_box_fingerprint.txt", "the grey-box surrogate");
}

#[test]
fn native_playground_runs_match_the_committed_table() {
    // Every agent x plant x task of the page through `runner::Runner`; tests/wasm.rs runs the
    // same setups in Chromium against the same file.
    let got = common::playground_table();
    if common::update_fingerprints() {
        std::fs::write(format!("{}/tests/data/playground_fingerprints.txt", env!("CARGO_MANIFEST_DIR")), &got).unwrap();
        return;
    }
    assert_eq!(got, common::EXPECTED_PLAYGROUND, "the playground's runs changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
}
