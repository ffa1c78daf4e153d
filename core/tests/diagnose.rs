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
    if common::update_fingerprints() {
        std::fs::write(format!("{}/tests/data/diagnosis_small.json", env!("CARGO_MANIFEST_DIR")), format!("{got}\n")).unwrap();
        return;
    }
    assert_eq!(got, common::EXPECTED_DIAGNOSIS.trim_end(), "the diagnosis changed; if on purpose, rerun with UPDATE_FINGERPRINTS=1");
}

/// `logs` as a real rig writes them: time stamps that jitter by up to 5 ms, 3 % of frames
/// dropped by the tracker (NaN positions), four rows lost in every third trial, and the
/// second half of the trials logged a day later (another session). Returns the frames
/// dropped and the gaps made.
fn damage(logs: &mut [(String, catheter_core::log::TrialLog)]) -> (usize, usize) {
    let mut rng = catheter_core::rng::Rng::new(17);
    let (mut dropped, mut gaps) = (0, 0);
    let n = logs.len();
    for (i, (_, log)) in logs.iter_mut().enumerate() {
        if i % 3 == 0 && log.samples.len() > 80 {
            log.samples.drain(40..44);
            gaps += 1;
        }
        for s in &mut log.samples {
            s.t_s += 0.005 * (2.0 * rng.uniform() - 1.0) + if i >= n / 2 { 86_400.0 } else { 0.0 };
            if rng.uniform() < 0.03 {
                s.x_mm = f64::NAN;
                s.y_mm = f64::NAN;
                dropped += 1;
            }
        }
    }
    (dropped, gaps)
}

#[test]
fn messy_logs_give_the_same_verdicts_and_say_what_was_left_out() {
    let model = common::shipped_models().surrogate;
    let reference = common::named_logs(50, 2, "nominal");
    for (effects, verdict) in [("hysteresis,latency:steps=2", "latency"), ("nominal", "none")] {
        let mut real = common::named_logs(50, 3, effects);
        let (dropped, gaps) = damage(&mut real);
        let d = diagnose::diagnose(&model, &real, Some(&reference), DiagnoseConfig::default()).unwrap();
        assert_eq!(d.verdict, verdict, "{effects}: {:#?}", d.effects);
        if verdict == "latency" {
            assert!((param(&d, "steps") - 2.0).abs() < 0.5, "{:?}", d.verdict_params);
        }
        let n = &d.data;
        assert_eq!((n.dropped_samples, n.gaps), (dropped, gaps), "{n:?}");
        assert!(n.masked_after_gaps > 0 && n.masked_after_gaps <= gaps * (catheter_core::surrogate::WINDOW - 1), "{n:?}");
        let all: usize = real.iter().map(|(_, l)| l.samples.len()).sum();
        assert_eq!(n.observed_samples + n.dropped_samples + n.masked_after_gaps, all);
        assert_eq!(d.samples, n.observed_samples);
        assert_eq!(n.sessions.iter().map(|s| (s.first.as_str(), s.trials)).collect::<Vec<_>>(), [("trial_000.csv", 25), ("trial_025.csv", 25)]);
        assert!(n.interval_jitter_s > 0.001 && n.interval_jitter_s < 0.005, "{n:?}");
        assert!(diagnose::report::text(&d).contains(&format!("logs: {dropped} samples without a position")));
    }
}

#[test]
fn a_spreadsheet_export_with_renamed_and_reordered_columns_reads_as_the_same_logs() {
    let logs = common::named_logs(4, 3, "latency:steps=2");
    for (name, log) in &logs {
        let csv = log.to_csv();
        let mut lines = csv.lines();
        lines.next();
        let mut text = String::from("\u{feff}Time (s),X [mm],Y [mm],S1,S2,S3\r\n");
        for l in lines {
            let f: Vec<&str> = l.split(',').collect();
            text += &format!("{},{},{},{},{},{}\r\n", f[0], f[4], f[5], f[1], f[2], f[3]);
        }
        let (read, notes) = catheter_core::log::TrialLog::parse_lenient(name, &text, &catheter_core::log::ServoRanges::RIG).unwrap();
        assert_eq!(&catheter_core::log::TrialLog::parse(name, &csv).unwrap(), &read);
        assert!(notes.dropped.is_empty() && notes.columns.is_some());
    }
}

#[test]
fn the_sign_test_is_the_binomial_tail() {
    use catheter_core::diagnose::sign_test_p;
    assert!((sign_test_p(20, 25) - 0.002_038_657_665_252_685_5).abs() < 1e-12);
    assert_eq!(sign_test_p(8, 8), 1.0 / 256.0);
    assert_eq!(sign_test_p(0, 5), 1.0);
    assert!(sign_test_p(19, 25) > catheter_core::diagnose::SIGN_TEST_P && sign_test_p(20, 25) < catheter_core::diagnose::SIGN_TEST_P);
}

#[test]
fn a_latency_below_one_period_is_reported_as_a_lag_not_named() {
    // 0.6 of a period: the servos slew part-way through it, and from the sampled tip that is a
    // lag that grows with the commands' speed, as the surrogate's own lag is.
    let d = diagnosis("latency:steps=0.6");
    assert_ne!(d.verdict, "latency", "{:#?}", d.effects);
    assert_eq!(d.verdict, diagnose::CANNOT_TELL, "{:#?}", d.effects);
    let why = d.cannot_tell.as_deref().unwrap();
    assert!(why.starts_with("a lag below one period (latency"), "{why}");
    assert!(d.verdict_params.is_empty() && d.further.is_empty());
}

#[test]
fn with_the_servo_speed_known_a_latency_below_one_period_is_named_with_its_delay() {
    // The twin's servos' speed, as its collect.json records it.
    // With the stateful surrogate, as catheter diagnose runs by default.
    let speed = catheter_core::rig::RigParams::default().servo_speed_deg_s();
    let (model, meta) = catheter_core::surrogate::weights::from_bytes(include_bytes!("../../models/lstm_trial.safetensors"), None).unwrap();
    // Both rigs are the twin's, with the same servos.
    let cfg = DiagnoseConfig { servo_speed_deg_s: Some(speed), reference_servo_speed_deg_s: Some(speed), ..Default::default() }.for_model(&meta).unwrap();
    let real = common::named_logs(50, 3, "hysteresis,latency:steps=0.6");
    let reference = common::named_logs(50, 2, "nominal");
    let d = diagnose::diagnose(&model, &real, Some(&reference), cfg.clone()).unwrap();
    assert_eq!(d.verdict, "latency", "{:#?}", d.effects);
    assert!((param(&d, "steps") - 0.6).abs() <= 0.25 * 0.6, "{:?}", d.verdict_params);
    assert_eq!(param(&d, "servo_speed_deg_s"), speed);
    assert!(d.sub_period_lag.is_none());
    // Without the speed the same logs give the lag, reported and not named.
    let unknown =
        diagnose::diagnose(&model, &real, Some(&reference), DiagnoseConfig { servo_speed_deg_s: None, reference_servo_speed_deg_s: None, ..cfg }).unwrap();
    assert_eq!(unknown.verdict, diagnose::CANNOT_TELL, "{:#?}", unknown.effects);
    assert!(unknown.sub_period_lag.is_some());
}

#[test]
fn a_dead_band_wider_than_six_degrees_is_named_with_its_width() {
    // 8 deg: the band that moves the tip 0.5 mm RMS over the test protocol (a band bites only
    // where the commands change by less than it).
    let d = diagnosis("deadband:servo=1:deg=8");
    assert_eq!(d.verdict, "deadband", "{:#?}", d.effects);
    assert_eq!(param(&d, "servo"), 1.0);
    assert!((param(&d, "deg") - 8.0).abs() < 2.0, "{:?}", d.verdict_params);
}
