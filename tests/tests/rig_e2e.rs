//! The page drives the virtual rig through the bridge, in headless Chromium: the bridge
//! serves the page, the page connects with the token of the URL the bridge printed, a click
//! makes the board's first move, another runs TD3 on the rig (to the start, then one step per
//! 100 ms period), the bridge records the run as a trial log, the diagnosis panel reads the
//! bridge's recordings, and the e-stop latches until armed. Saves screenshots (the first-move
//! prompt, and the page after the run). The rig panel shows the camera tracker's view.
//!
//! `cargo xtask test` runs it with `--ignored`, setting CATHETER_DIST and E2E_OUT.

use std::time::Duration;
use tests::page::{bridge_states, catheter, env_path, play_to_end, CONNECTED};
use tests::rig::{BridgeProcess, TOKEN};
use tests::webdriver::Driver;

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_page_drives_the_virtual_rig_through_the_bridge() {
    let dist = env_path("CATHETER_DIST");
    let rec = tempfile::tempdir().unwrap();
    let p = BridgeProcess::start(&["--rig", "virtual", "--www", dist.to_str().unwrap(), "--record", rec.path().to_str().unwrap()]);
    let driver = Driver::start().unwrap();
    let s = driver.session(1400, 1500).unwrap();
    s.goto(&format!("http://{}/?token={TOKEN}#plant=rig&agent=td3&eps=0.3&goal=12,-8", p.addr)).unwrap();
    s.wait_for(CONNECTED, Duration::from_secs(30)).unwrap();
    // Nothing moves until the visitor makes the first move, which the board cannot limit,
    // and then runs it.
    assert_eq!(s.js("return document.getElementById('rig-status').dataset.safety;", vec![]).unwrap(), "idle");
    s.wait_for("return !!document.getElementById('rig-first-move');", Duration::from_secs(10)).unwrap();
    let text = s.js("return document.getElementById('rig-first-move-needed').textContent;", vec![]).unwrap();
    assert!(text.as_str().is_some_and(|t| t.contains("Servo1 -45.0, Servo2 135.0, Servo3 0.0 deg")), "{text}");
    let out = env_path("E2E_OUT");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("rig-first-move.png"), s.screenshot().unwrap()).unwrap();
    let first = s.find("#rig-first-move").unwrap();
    s.click(&first).unwrap();
    s.wait_for("return !document.getElementById('rig-first-move');", Duration::from_secs(5)).unwrap();
    let v = play_to_end(&s);
    let steps: usize = v["cells"]["steps"].as_str().unwrap().parse().unwrap();
    println!("TD3 on the virtual rig through the bridge: {steps} steps, final error {} mm; {}", v["cells"]["final_error_mm"], v["status"]);
    assert!(steps >= 1, "{v}");
    let png = s.screenshot().unwrap();
    std::fs::write(out.join("rig.png"), png).unwrap();
    // The run is a trial log the diagnosis reads: one row per step, as on the paper's rig. Its
    // file closes once its last rows are confirmed: half a second of the bridge's states.
    bridge_states(&p, 7);
    // The session's first file holds what came before the run (the move to the start); the
    // page asked for a new one for the run, and closed it at the end.
    let mut files: Vec<_> = std::fs::read_dir(rec.path()).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert_eq!(files.len(), 2, "{files:?}");
    let text = std::fs::read_to_string(&files[1]).unwrap();
    let log = catheter_core::log::TrialLog::parse("rig.csv", &text).unwrap_or_else(|e| panic!("{e}"));
    assert!(log.samples.len() + 2 >= steps && log.samples.len() <= steps + 2, "{} rows for {steps} steps", log.samples.len());
    // The diagnosis panel reads the bridge's recordings: one short run is too little, and it
    // says so.
    let diagnose = s.find("#diagnose-bridge").unwrap();
    s.click(&diagnose).unwrap();
    s.wait_for("return !!document.getElementById('diagnosis-error');", Duration::from_secs(60)).unwrap();
    let e = s.js("return document.getElementById('diagnosis-error').textContent;", vec![]).unwrap();
    assert!(e.as_str().unwrap().contains("the bridge has 2 recorded runs"), "{e}");
    // A second run, e-stopped while it moves: it ends, and the stop latches until armed.
    let play = s.find("#play").unwrap();
    s.click(&play).unwrap();
    s.wait_for("return document.getElementById('rig-status').dataset.safety === 'armed' && !!document.getElementById('rig-phase');", Duration::from_secs(10))
        .unwrap();
    let estop = s.find("#rig-estop").unwrap();
    s.click(&estop).unwrap();
    s.wait_for("return document.getElementById('rig-status').dataset.safety === 'estop' && !document.getElementById('rig-phase');", Duration::from_secs(5))
        .unwrap();
    let e = s.js("const e = document.getElementById('rig-error'); return e && e.textContent;", vec![]).unwrap();
    assert!(e.as_str().is_some_and(|t| t.contains("e-stopped")), "{e}");
    let arm = s.find("#rig-arm").unwrap();
    s.click(&arm).unwrap();
    s.wait_for("return document.getElementById('rig-status').dataset.safety !== 'estop';", Duration::from_secs(5)).unwrap();
}

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_rig_panel_shows_what_the_camera_tracker_sees() {
    let dist = env_path("CATHETER_DIST");
    let p = BridgeProcess::start(&["--rig", "virtual", "--tracker", "virtual-camera", "--www", dist.to_str().unwrap()]);
    let driver = Driver::start().unwrap();
    let s = driver.session(1400, 1500).unwrap();
    s.goto(&format!("http://{}/?token={TOKEN}#plant=rig&agent=td3", p.addr)).unwrap();
    s.wait_for(CONNECTED, Duration::from_secs(30)).unwrap();
    // The view's MJPEG stream shows in an <img> (640x360: half the camera's frame).
    s.wait_for("const i = document.getElementById('rig-camera'); return !!i && i.complete && i.naturalWidth === 640;", Duration::from_secs(15)).unwrap();
    let status = s.js("return document.getElementById('rig-status').textContent;", vec![]).unwrap();
    let text = status.as_str().unwrap_or_default();
    assert!(text.contains(" fps") && text.contains("ms frame to sample") && text.contains("confidence"), "{status}");
    let out = env_path("E2E_OUT");
    std::fs::create_dir_all(&out).unwrap();
    s.js("document.getElementById('rig-panel').scrollIntoView();", vec![]).unwrap();
    std::fs::write(out.join("rig-camera.png"), s.screenshot().unwrap()).unwrap();
    // Switched off, the view goes (and its stream with it).
    let toggle = s.find("#rig-camera-on").unwrap();
    s.click(&toggle).unwrap();
    s.wait_for("return !document.getElementById('rig-camera');", Duration::from_secs(5)).unwrap();
}

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_page_runs_the_model_set_its_bridge_serves() {
    let dist = env_path("CATHETER_DIST");
    // A lab's set: made from its logs (here, a few of the twin's, and tiny: --quick).
    let dir = tempfile::tempdir().unwrap();
    let (data, set) = (dir.path().join("data"), dir.path().join("set"));
    catheter(&["collect", "--out", data.to_str().unwrap(), "--trials", "6", "--seed", "4"]);
    catheter(&["train", "set", "--data", data.to_str().unwrap(), "--out", set.to_str().unwrap(), "--quick"]);
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(set.join("manifest.json")).unwrap()).unwrap();
    let hash = m["set_hash"].as_str().unwrap().to_string();
    let p = BridgeProcess::start(&["--rig", "virtual", "--www", dist.to_str().unwrap(), "--models", set.to_str().unwrap()]);
    let driver = Driver::start().unwrap();
    let s = driver.session(1200, 1000).unwrap();
    // A link of the shipped set: the page, once it has the bridge's set, runs nothing under it.
    s.goto(&format!("http://{}/#agent=td3&speed=max", p.addr)).unwrap();
    let e = s.wait_for("const e = document.getElementById('run-error'); return e && e.textContent;", Duration::from_secs(30)).unwrap();
    assert!(e.as_str().is_some_and(|t| t.contains("the shipped model set") && t.contains(&hash)), "{e}");
    // A link of this set runs on it, to the fingerprint the command line gives with the set.
    let link = format!("agent=td3&speed=max&models={hash}");
    s.goto(&format!("http://{}/?r=1#{link}", p.addr)).unwrap();
    s.wait_for("const e = document.getElementById('run-status'); return e && e.dataset.done === 'true';", Duration::from_secs(60)).unwrap();
    let fp = s.js("return document.getElementById('fingerprint').textContent;", vec![]).unwrap();
    let json = dir.path().join("run.json");
    catheter(&["run", "--link", &format!("#{link}"), "--models", set.to_str().unwrap(), "--json", json.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(fp, v["fingerprint"], "the page and catheter run --link --models");
    println!("the bridge's model set {hash} in the page: fingerprint {fp}");
    // The set's TD3 on the rig, from the page the bridge serves.
    s.goto(&format!("http://{}/?token={TOKEN}&r=2#plant=rig&agent=td3&eps=0.3&goal=12,-8&models={hash}", p.addr)).unwrap();
    s.wait_for(CONNECTED, Duration::from_secs(30)).unwrap();
    let name = s.js("return document.getElementById('model-set-name').textContent;", vec![]).unwrap();
    assert!(name.as_str().is_some_and(|t| t.contains(&hash) && t.contains("served by the bridge")), "{name}");
    s.wait_for("return !!document.getElementById('rig-first-move');", Duration::from_secs(10)).unwrap();
    let first = s.find("#rig-first-move").unwrap();
    s.click(&first).unwrap();
    s.wait_for("return !document.getElementById('rig-first-move');", Duration::from_secs(5)).unwrap();
    let v = play_to_end(&s);
    let steps: usize = v["cells"]["steps"].as_str().unwrap().parse().unwrap();
    assert!(steps >= 1 && s.js("return document.getElementById('run-error');", vec![]).unwrap().is_null(), "{v}");
    println!("the set's TD3 on the virtual rig from the page: {steps} steps, final error {} mm", v["cells"]["final_error_mm"]);
}
