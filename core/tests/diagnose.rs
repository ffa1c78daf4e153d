//! The diagnosis on small twin data: withheld effects are named with their parameter, the
//! null case says `none`, bad inputs give an error and no verdict, and the numbers are the
//! browser's (the wasm test compares the same committed JSON).
mod common;

use catheter_core::diagnose::{self, DiagnoseConfig, Diagnosis};

/// Diagnose the 50 test trials with `effects` on top of the nominal twin (other commands:
/// seed 3) against the 50 reference trials of the nominal twin (seed 2), as the bench does
/// (with 24 the null case already mistakes the commands' own variation for a play).
fn diagnosis(effects: &str) -> Diagnosis {
    let model = common::shipped_models().surrogate;
    let list = if effects.is_empty() { "nominal".to_string() } else { format!("hysteresis,{effects}") };
    let real = common::named_logs(50, 3, &list);
    let reference = common::named_logs(50, 2, "nominal");
    diagnose::diagnose(&model, &real, Some(&reference), DiagnoseConfig::default()).unwrap()
}

fn param(d: &Diagnosis, key: &str) -> f64 {
    d.verdict_params[key].as_f64().unwrap_or_else(|| panic!("verdict {} has no {key}: {:?}", d.verdict, d.verdict_params))
}

#[test]
fn a_latency_of_two_steps_is_named_with_its_delay() {
    let d = diagnosis("latency:steps=2");
    assert_eq!(d.verdict, "latency", "{:#?}", d.effects);
    assert!((param(&d, "steps") - 2.0).abs() < 0.5, "{:?}", d.verdict_params);
    assert!(d.effects[0].shrink > 0.5, "shrink {}", d.effects[0].shrink);
}

#[test]
fn backlash_on_servo1_is_named_with_its_width() {
    let d = diagnosis("backlash:servo=1:deg=4");
    assert_eq!(d.verdict, "backlash", "{:#?}", d.effects);
    assert_eq!(param(&d, "servo"), 1.0);
    assert!((param(&d, "deg") - 4.0).abs() < 1.0, "{:?}", d.verdict_params);
}

#[test]
fn a_camera_scale_error_is_named_with_its_percent() {
    let d = diagnosis("camera_scale:pct=3");
    assert_eq!(d.verdict, "camera_scale", "{:#?}", d.effects);
    assert!((param(&d, "pct") - 3.0).abs() < 0.75, "{:?}", d.verdict_params);
}

#[test]
fn the_same_rig_gives_none() {
    let d = diagnosis("");
    assert_eq!(d.verdict, "none", "{:#?}", d.effects);
    assert!(d.verdict_params.is_empty());
    // The regions still say where the surrogate's own error lies, and they add up.
    let by_servo3: f64 = d.regions.iter().filter(|r| r.by == "servo3_deg").map(|r| r.share).sum();
    assert!((by_servo3 - 1.0).abs() < 1e-9);
}

#[test]
fn bad_inputs_give_an_error_and_no_verdict() {
    let model = common::shipped_models().surrogate;
    let cfg = DiagnoseConfig::default();
    let few = common::named_logs(3, 3, "nominal");
    let e = diagnose::diagnose(&model, &few, None, cfg.clone()).unwrap_err().to_string();
    assert!(e.contains("3 trial log(s): a diagnosis needs at least 4"), "{e}");
    let mut short = common::named_logs(4, 3, "nominal");
    short[2].1.samples.truncate(12);
    let e = diagnose::diagnose(&model, &short, None, cfg.clone()).unwrap_err().to_string();
    assert!(e.starts_with("trial_002.csv: 12 samples; a trial needs at least 20"), "{e}");
    // Positions in another unit (here cm read as mm after a factor of 10 too many).
    let mut far = common::named_logs(4, 3, "nominal");
    for s in &mut far[1].1.samples {
        s.x_mm *= 10.0;
        s.y_mm *= 10.0;
    }
    let e = diagnose::diagnose(&model, &far, None, cfg.clone()).unwrap_err().to_string();
    assert!(e.starts_with("trial_001.csv:") && e.contains("outside the positions the model was trained on"), "{e}");
    let e = diagnose::diagnose(&model, &common::named_logs(4, 3, "nominal"), Some(&few), cfg).unwrap_err().to_string();
    assert!(e.starts_with("reference logs: 3 trial log(s)"), "{e}");
}

#[test]
fn the_diagnosis_is_the_committed_one_which_the_browser_checks() {
    let got = common::small_diagnosis_json();
    if std::env::var_os("UPDATE_FINGERPRINTS").is_some() {
        std::fs::write(format!("{}/tests/data/diagnosis_small.json", env!("CARGO_MANIFEST_DIR")), format!("{got}\n")).unwrap();
        return;
    }
    assert_eq!(got, common::EXPECTED_DIAGNOSIS.trim_end(), "the diagnosis changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
}
