//! The twin's reference run gives the committed fingerprint; the wasm build checks the same
//! file (tests/wasm.rs), so native and wasm agree bit for bit.
mod common;

#[test]
fn native_run_matches_the_committed_fingerprint() {
    let got = format!("{:016x}", common::reference_fingerprint());
    if std::env::var_os("UPDATE_FINGERPRINTS").is_some() {
        std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/twin_fingerprint.txt"), format!("{got}\n")).unwrap();
        return;
    }
    assert_eq!(got, common::EXPECTED.trim(), "the twin's numbers changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
}

#[test]
fn native_plain_rust_lstm_matches_the_committed_fingerprint() {
    let got = format!("{:016x}", common::lstm_fingerprint());
    if std::env::var_os("UPDATE_FINGERPRINTS").is_some() {
        std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lstm_fingerprint.txt"), format!("{got}\n")).unwrap();
        return;
    }
    assert_eq!(got, common::EXPECTED_LSTM.trim(), "the plain-Rust LSTM's numbers changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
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
