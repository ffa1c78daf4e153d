//! The page as the lab's cockpit, in headless Chromium: TD3 driven from the page on the
//! bridge's virtual rig, the surrogate's shadow fed the rows the bridge records, and the
//! session diagnosed from the page.
//!
//! - The shadow of the session is `catheter validate` of the bridge's recording (the same
//!   prediction fingerprint).
//! - On a rig with a latency of two steps, the page's diagnosis of the session names it, with
//!   the parameter and the shrink `catheter diagnose` gives on the recording (against the
//!   reference logs `catheter collect --protocol test --seed 2` writes); on the nominal
//!   virtual rig it names nothing (`none`, or `cannot_tell` for a candidate below the
//!   surrogate's own error, where three held-out trials are too few for the sign test).
//!
//! `cargo xtask test` runs it with `--ignored`, setting CATHETER_DIST and E2E_OUT.

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;
use tests::page::{bridge_states, catheter, env_path, first_move, play_to_end, CONNECTED};
use tests::rig::{BridgeProcess, TOKEN};

/// The goals of the controller's runs in a session, mm (as the run status's `data-goal` shows
/// them): each run is a trial of the recording, and the diagnosis needs four of two windows or
/// more.
const GOALS_MM: [&str; 5] = ["12.000,-8.000", "25.000,5.000", "5.000,10.000", "30.000,-15.000", "18.000,0.000"];

/// The shipped stateful surrogate: the shadow's model, and `catheter diagnose`'s default.
const TRIAL_MODEL: &str = "models/lstm_trial.safetensors";

/// The files of `dir` with at least `rows` rows, copied into `to`; how many.
fn copy_trials(dir: &Path, to: &Path, rows: usize) -> usize {
    std::fs::create_dir_all(to).unwrap();
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        if text.lines().skip(1).filter(|l| !l.trim().is_empty()).count() >= rows {
            std::fs::write(to.join(p.file_name().unwrap()), text).unwrap();
            n += 1;
        }
    }
    n
}

/// A session of runs of TD3 to [`GOALS_MM`] (to within `eps` mm) on the virtual rig with `effects`,
/// driven from the page; the page's session diagnosis and the CLI's of the same rows.
fn session(effects: &str, eps: &str, shot: &str) -> (Value, Value) {
    let dist = env_path("CATHETER_DIST");
    let rec = tempfile::tempdir().unwrap();
    let p = BridgeProcess::start(&["--rig", "virtual", "--effects", effects, "--www", dist.to_str().unwrap(), "--record", rec.path().to_str().unwrap()]);
    let driver = tests::webdriver::Driver::start().unwrap();
    let s = driver.session(1400, 2000).unwrap();
    s.goto(&format!("http://{}/?token={TOKEN}#plant=rig&agent=td3", p.addr)).unwrap();
    s.wait_until(CONNECTED, Duration::from_secs(30)).unwrap();
    first_move(&s);
    let mut steps = 0;
    for (k, goal) in GOALS_MM.iter().enumerate() {
        // Each run to another goal (a new link in the open page).
        s.js(&format!("location.hash = 'plant=rig&agent=td3&eps={eps}&goal={goal}';"), vec![]).unwrap();
        s.wait_until(&format!("return document.getElementById('run-status').dataset.goal === '{goal}';"), Duration::from_secs(5)).unwrap();
        let v = play_to_end(&s);
        println!("{effects}: run {k}: {v}");
        steps += v["cells"]["steps"].as_str().unwrap().parse::<usize>().unwrap();
    }
    // The last trial's file closes once its last rows are confirmed: half a second of states.
    bridge_states(&p, 7);
    let summary = "const e = document.getElementById('shadow-summary'); return e && {rows: +e.dataset.rows, fp: e.dataset.fingerprint, rmse: +e.dataset.rmse};";
    let written: usize = std::fs::read_dir(rec.path())
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap().lines().skip(1).filter(|l| !l.trim().is_empty()).count())
        .sum();
    s.wait_until(&format!("const e = document.getElementById('shadow-summary'); return e && +e.dataset.rows === {written};"), Duration::from_secs(10))
        .unwrap_or_else(|e| panic!("{e}: the recording has {written} rows, the shadow {}", s.js(summary, vec![]).unwrap()));
    let shadow = s.js(summary, vec![]).unwrap();
    println!("{effects}: TD3 to {} goals, {steps} steps; the shadow: {shadow}", GOALS_MM.len());
    // The shadow is `catheter validate` of the recording (its trials with rows).
    let dir = tempfile::tempdir().unwrap();
    let (all, long) = (dir.path().join("all"), dir.path().join("long"));
    copy_trials(rec.path(), &all, 1);
    let json = dir.path().join("validate.json");
    catheter(&["validate", "lstm", "--model", TRIAL_MODEL, "--data", all.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(shadow["fp"], v["prediction_fingerprint"], "the page's shadow and catheter validate of the recording");
    // The recording dropped into another page, by its link: it replays to the same prediction.
    let check = catheter(&["check", all.to_str().unwrap()]);
    let hash = check.lines().find_map(|l| l.trim().strip_prefix("recording hash")).and_then(|r| r.split_whitespace().next()).unwrap().to_string();
    {
        let other = driver.session(1400, 2000).unwrap();
        other.goto(&format!("http://{}/?r=2#recording={hash}&speed=max", p.addr)).unwrap();
        other.wait_until("return !!document.getElementById('replay-asked');", Duration::from_secs(20)).unwrap();
        let paths: Vec<String> = std::fs::read_dir(&all).unwrap().map(|e| e.unwrap().path().display().to_string()).collect();
        other.send_keys(&other.find("#replay-files").unwrap(), &paths.join("\n")).unwrap();
        other.wait_until("const e = document.getElementById('replay-status'); return e && e.dataset.done === 'true';", Duration::from_secs(60)).unwrap();
        let replayed = other.js(summary, vec![]).unwrap();
        assert_eq!(replayed["fp"], v["prediction_fingerprint"], "the recording replayed in the page: {replayed}");
        other.js("document.getElementById('shadow-panel').scrollIntoView();", vec![]).unwrap();
        let out = env_path("E2E_OUT");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join(format!("replay-{shot}")), other.screenshot().unwrap()).unwrap();
        println!("{effects}: the recording {hash} replayed in the page: {replayed}");
    }
    // Diagnosed from the page: the session's trials against the nominal twin's validation logs.
    s.wait_until("const b = document.getElementById('diagnose-session'); return b && !b.disabled;", Duration::from_secs(5)).unwrap();
    let t0 = Instant::now();
    s.js("document.getElementById('diagnose-session').click();", vec![]).unwrap();
    s.wait_until("return !!document.getElementById('session-verdict') || !!document.getElementById('session-error');", Duration::from_secs(500)).unwrap();
    let page_s = t0.elapsed().as_secs_f64();
    let got = s.js("const e = document.getElementById('session-error'); const v = document.getElementById('session-verdict'); return {error: e && e.textContent, json: v && document.getElementById('session-json').textContent, verdict: v && v.dataset.verdict, calibrated: (document.getElementById('shadow-calibrated') || {dataset: {}}).dataset.rmse};", vec![]).unwrap();
    assert!(got["error"].is_null(), "{}", got["error"]);
    s.js("document.getElementById('shadow-panel').scrollIntoView();", vec![]).unwrap();
    let out = env_path("E2E_OUT");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join(shot), s.screenshot().unwrap()).unwrap();
    // The CLI on the same trials.
    let n = copy_trials(rec.path(), &long, 2 * catheter_core::surrogate::WINDOW);
    // Kept with the screenshots: a diagnosis that surprises can be run again on the same rows.
    let kept = env_path("E2E_OUT").join("sessions").join(effects.replace([',', ':', '='], "-"));
    let _ = std::fs::remove_dir_all(&kept);
    copy_trials(&long, &kept, 1);
    let reference = dir.path().join("ref");
    catheter(&["collect", "--protocol", "test", "--seed", "2", "--out", reference.to_str().unwrap()]);
    let json = dir.path().join("d.json");
    let t1 = Instant::now();
    // The page's diagnosis has no grey-box stage (it trains a network); the CLI's is left out.
    catheter(&["diagnose", "--real", long.to_str().unwrap(), "--sim", reference.to_str().unwrap(), "--grey-box-epochs", "0", "--json", json.to_str().unwrap()]);
    let native_s = t1.elapsed().as_secs_f64();
    let mut cli: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut page: Value = serde_json::from_str(got["json"].as_str().unwrap()).unwrap();
    for d in [&mut cli, &mut page] {
        d.as_object_mut().unwrap().remove("timings_s");
        d.as_object_mut().unwrap().remove("grey_box");
    }
    println!(
        "{effects}: the session's {n} trials diagnosed: {} {} (shrink {}); with it in place the shadow's RMSE {} mm; {page_s:.1} s in Chromium, {native_s:.1} s for catheter diagnose",
        page["verdict"],
        page["verdict_params"],
        page["effects"][0]["shrink"],
        got["calibrated"]
    );
    assert_eq!(page, cli, "the page's diagnosis of the session is catheter diagnose's of the recording");
    (page, got)
}

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_shadow_is_validate_and_the_session_diagnosis_names_the_rigs_latency() {
    // The two sessions side by side, each with its own bridge and browser: they wait on the
    // rigs' 10 Hz clocks, not on the machine.
    // TD3 circles the goal behind the lagging rig's latency to the end of each episode; on the
    // nominal rig an ε of 1 um, which it does not reach, keeps it at the goal as long (a trial
    // of rows enough for the diagnosis either way).
    let lagging = std::thread::spawn(|| session("hysteresis,latency:steps=2", "0.02", "shadow-latency.png"));
    let nominal = std::thread::spawn(|| session("nominal", "0.001", "shadow-nominal.png"));
    // Both joined before either is judged: a session that panics leaves the other's bridge and
    // browser to end with it, not running on after the test (they had slowed CI's next runs).
    let (lagging, nominal) = (lagging.join(), nominal.join());
    let (page, got) = lagging.expect("the lagging rig's session");
    assert_eq!(page["verdict"], "latency", "{page}");
    assert_eq!(got["verdict"], "latency");
    let (page, got) = nominal.expect("the nominal rig's session");
    // Nothing named: `none`, or `cannot_tell` where a candidate removes less than the
    // surrogate's own error on its rig and three held-out trials are too few for the sign test
    // (the session's runs regulate, motion the reference logs do not hold).
    assert!(["none", "cannot_tell"].contains(&page["verdict"].as_str().unwrap()), "the nominal virtual rig: {page}");
    assert_eq!(got["verdict"], page["verdict"]);
    assert!(got["calibrated"].is_null(), "nothing put in place on the nominal rig: {}", got["calibrated"]);
}
