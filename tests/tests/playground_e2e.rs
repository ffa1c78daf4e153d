//! The playground end to end in a real browser (headless Chromium over WebDriver): open a share
//! link and compare its fingerprint and metrics with `catheter run --link`; the same link in a
//! second browser; drag the goal; draw a path; a manual run with the arrow keys, shared and
//! replayed; a corpus of bad links. Prints the page's speed and frame figures beside the native
//! ones, and saves screenshots.
//!
//! `cargo xtask test` builds the page and runs this with `--ignored`, setting CATHETER_DIST (the
//! built page), CATHETER_BIN (the `catheter` binary) and E2E_OUT (where screenshots go).

use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tests::webdriver::{Driver, Session, ELEMENT};

const WAIT: Duration = Duration::from_secs(90);

fn env_path(key: &str) -> PathBuf {
    PathBuf::from(std::env::var_os(key).unwrap_or_else(|| panic!("{key} is not set: run this test through `cargo xtask test`")))
}

/// Serve the built page on a loopback port with the bridge; its base URL.
fn serve(dist: PathBuf) -> String {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    listener.set_nonblocking(true).unwrap();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(async move {
            let l = tokio::net::TcpListener::from_std(listener).unwrap();
            bridge::serve(l, dist).await.unwrap();
        });
    });
    format!("http://{addr}/")
}

/// `catheter run --link URL --json`: the native replay.
fn native(url: &str) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("run.json");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let o = std::process::Command::new(env_path("CATHETER_BIN")).current_dir(root).args(["run", "--link", url, "--json"]).arg(&json).output().unwrap();
    assert!(o.status.success(), "catheter run --link {url}: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// Wait for the page's runs to end; (fingerprint, status, the metric cells by key).
fn finished(s: &Session) -> (String, Value) {
    // Checked in the page: the runs are timed meanwhile.
    s.wait_in_page("document.getElementById('run-status') && document.getElementById('run-status').dataset.done === 'true'", WAIT).unwrap();
    let v = s
        .js(
            "const cells = {}; for (const td of document.querySelectorAll('#metrics td[data-key]')) { if (!(td.dataset.key in cells)) cells[td.dataset.key] = td.textContent; }
             const c = document.getElementById('fingerprint-compare');
             return {fingerprint: document.getElementById('fingerprint').textContent, compare: c && c.textContent, cells, href: location.href,
                     sps: document.getElementById('steps-per-second').dataset.value, longest: document.getElementById('longest-frame-ms').textContent,
                     burst: document.getElementById('longest-burst-ms').textContent, first: document.getElementById('first-frame-ms').textContent,
                     slow: document.getElementById('slow-frames').textContent};",
            vec![],
        )
        .unwrap();
    (v["fingerprint"].as_str().unwrap().to_string(), v)
}

fn shot(s: &Session, name: &str) {
    let out = env_path("E2E_OUT");
    std::fs::create_dir_all(&out).unwrap();
    let png = s.screenshot().unwrap();
    assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
    std::fs::write(out.join(name), png).unwrap();
}

/// The native env steps per second of a setup's run (run to the end, best of three).
fn native_steps_per_second(pairs: &str) -> f64 {
    use catheter_core::link::Setup;
    use catheter_core::runner::{Models, Runner};
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/");
    let read = |n: &str| std::fs::read(format!("{root}{n}")).unwrap();
    let m = Models::decode(&read("lstm.safetensors"), &read("dqn.safetensors"), &read("td3.safetensors"))
        .unwrap()
        .with_trial(&read("lstm_trial.safetensors"))
        .unwrap();
    let (s, _) = Setup::from_link(pairs);
    // The best of three runs of the setup's first 20,000 steps (its speed, not its length).
    (0..3)
        .map(|_| {
            let mut r = Runner::primary(&s, &m).unwrap();
            let t = Instant::now();
            let mut n = 0u64;
            while n < 20_000 && r.step() {
                n += 1;
            }
            n as f64 / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

fn pointer(moves: Vec<Value>) -> Value {
    json!([{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": moves}])
}

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_playground_in_a_real_browser() {
    let base = serve(env_path("CATHETER_DIST"));
    let driver = Driver::start().unwrap();
    let s = driver.session(1400, 1500).unwrap();

    // 1. A share link: TD3 on the half-sine, the twin with backlash, at max speed.
    let pairs = "agent=td3&plant=twin&effects=hysteresis,backlash&task=half-sine&speed=max&seed=3&compare=surrogate";
    let url = format!("{base}#{pairs}");
    let t0 = Instant::now();
    s.goto(&url).unwrap();
    let (fp, page) = finished(&s);
    println!("half-sine on the twin: page finished {:.1} s after opening", t0.elapsed().as_secs_f64());
    let nat = native(&url);
    assert_eq!(fp, nat["fingerprint"], "the page and catheter run --link replay the link alike");
    assert_eq!(page["compare"], nat["compare"]["fingerprint"], "and its comparison");
    assert_eq!(page["cells"]["steps"], nat["steps"].to_string());
    assert_eq!(page["cells"]["mean_error_mm"], format!("{:.3}", nat["mean_error_mm"].as_f64().unwrap()));
    assert_eq!(page["cells"]["reached"], format!("{}/{}", nat["reached"], nat["waypoints"]));
    shot(&s, "half-sine-twin.png");
    // Another browser opens the same link.
    {
        let other = driver.session(1200, 1000).unwrap();
        other.goto(&url).unwrap();
        assert_eq!(finished(&other).0, fp, "a second browser gives the same fingerprint");
    }

    // Speed, responsiveness and start, each setup opened afresh at max speed: a long path
    // (300 waypoints, each with a budget of steps it spends nearly whole: a reach of 1 nm), so
    // that each run lasts about two seconds of frames whatever its speed.
    println!("setup                              Chromium steps/s   native steps/s   ratio   longest frame   frames > 17 ms   longest burst   first frame");
    for pairs in [
        "agent=baseline&plant=surrogate&task=half-sine&speed=max&waypoints=300&reach=0.000001&wp_steps=25",
        "agent=td3&plant=surrogate&task=half-sine&speed=max&waypoints=300&reach=0.000001&wp_steps=100",
        "agent=td3&plant=surrogate-trial&task=half-sine&speed=max&waypoints=300&reach=0.000001&wp_steps=300",
        "agent=baseline&plant=twin&task=half-sine&speed=max&waypoints=300&reach=0.000001&wp_steps=25",
        "agent=td3&plant=twin&task=half-sine&speed=max&waypoints=300&reach=0.000001&wp_steps=300",
    ] {
        s.goto("about:blank").unwrap();
        s.goto(&format!("{base}#{pairs}")).unwrap();
        let (fp, page) = finished(&s);
        assert_eq!(fp, native(&format!("{base}#{pairs}"))["fingerprint"], "{pairs}");
        let browser: f64 = page["sps"].as_str().unwrap().parse().unwrap();
        let native = native_steps_per_second(pairs);
        let name = pairs.split("&task").next().unwrap();
        println!(
            "{name:<34} {browser:>16.0} {native:>16.0} {:>7.2} {:>12} ms {:>16} {:>12} ms {:>10} ms",
            browser / native,
            page["longest"].as_str().unwrap(),
            page["slow"].as_str().unwrap(),
            page["burst"].as_str().unwrap(),
            page["first"].as_str().unwrap()
        );
    }

    // 2. Drag the goal before the run starts (speed 1x; paused by the reset button).
    s.goto(&format!("{base}#agent=baseline&speed=max&seed=2")).unwrap();
    finished(&s);
    s.click(&s.find("#reset").unwrap()).unwrap();
    let goal = s.find("#goal-marker").unwrap();
    let before = s.js("return document.getElementById('goal-marker').dataset.mm;", vec![]).unwrap();
    s.actions(pointer(vec![
        json!({"type": "pointerMove", "origin": {ELEMENT: goal[ELEMENT].clone()}, "x": 0, "y": 0}),
        json!({"type": "pointerDown", "button": 0}),
        json!({"type": "pointerMove", "origin": "pointer", "x": 20, "y": 10, "duration": 100}),
        json!({"type": "pointerMove", "origin": "pointer", "x": 16, "y": 14, "duration": 100}),
        json!({"type": "pointerUp", "button": 0}),
    ]))
    .unwrap();
    let (fp, page) = finished(&s);
    let after = s.js("return document.getElementById('goal-marker').dataset.mm;", vec![]).unwrap();
    assert_ne!(before, after, "the goal moved");
    let href = page["href"].as_str().unwrap().to_string();
    assert!(!href.contains("goal=20,-10"), "the link holds the new goal: {href}");
    assert_eq!(fp, native(&href)["fingerprint"], "the dragged goal's run replays natively");
    println!("dragged the goal from {before} to {after} mm");

    // 3. Draw a path and run it.
    s.click(&s.find("#draw").unwrap()).unwrap();
    let ws = s.find("#workspace").unwrap();
    let mut moves =
        vec![json!({"type": "pointerMove", "origin": {ELEMENT: ws[ELEMENT].clone()}, "x": 0, "y": -60}), json!({"type": "pointerDown", "button": 0})];
    for k in 1..=12 {
        moves.push(json!({"type": "pointerMove", "origin": "pointer", "x": if k % 4 < 2 { 6 } else { -4 }, "y": 9, "duration": 30}));
    }
    moves.push(json!({"type": "pointerUp", "button": 0}));
    s.actions(pointer(moves)).unwrap();
    s.wait_for("return location.href.includes('task=drawn');", WAIT).unwrap();
    s.js("const e = document.getElementById('speed'); e.value = 'max'; e.dispatchEvent(new Event('change', {bubbles: true}));", vec![]).unwrap();
    let (fp, page) = finished(&s);
    let href = page["href"].as_str().unwrap().to_string();
    assert!(href.contains("task=drawn") && href.contains("path="), "{href}");
    let nat = native(&href);
    assert_eq!(fp, nat["fingerprint"], "the drawn path's run replays natively");
    println!("drew a path of {} waypoints: reached {}", nat["waypoints"], nat["reached"]);
    shot(&s, "drawn-path.png");

    // 4. A manual run with the arrow keys, shared and replayed.
    s.goto(&format!("{base}#agent=manual&plant=twin&seed=4")).unwrap();
    s.wait_for("return document.getElementById('run-status').textContent.startsWith('waiting');", WAIT).unwrap();
    let keys = |v: &[&str]| {
        let mut acts = Vec::new();
        for k in v {
            acts.push(json!({"type": "keyDown", "value": k}));
            acts.push(json!({"type": "keyUp", "value": k}));
        }
        json!([{"type": "key", "id": "keyboard", "actions": acts}])
    };
    let (right, up, down) = ("\u{E014}", "\u{E013}", "\u{E015}");
    s.actions(keys(&[right, right, right, up, up, down, right])).unwrap();
    // Shift + ArrowLeft: a 5 deg step.
    s.actions(json!([{"type": "key", "id": "keyboard", "actions": [
        {"type": "keyDown", "value": "\u{E008}"}, {"type": "keyDown", "value": "\u{E012}"}, {"type": "keyUp", "value": "\u{E012}"}, {"type": "keyUp", "value": "\u{E008}"}]}]))
    .unwrap();
    s.wait_for("return document.querySelector('#metrics td[data-key=steps]').textContent === '8';", WAIT).unwrap();
    let live = s.js("return document.getElementById('fingerprint').textContent;", vec![]).unwrap();
    s.click(&s.find("#share").unwrap()).unwrap();
    let link = s.wait_for("const e = document.getElementById('share-link'); return e && e.value;", WAIT).unwrap();
    let link = link.as_str().unwrap().to_string();
    assert!(link.contains("actions=1,0;1,0;1,0;0,1;0,1;0,-1;1,0;-5,0"), "{link}");
    s.goto("about:blank").unwrap();
    s.goto(&link).unwrap();
    let (fp, _) = finished(&s);
    assert_eq!(fp, live.as_str().unwrap(), "the shared manual run replays");
    assert_eq!(fp, native(&link)["fingerprint"]);

    // 5. Bad links: a notice naming the key, and a working page.
    let long = format!("agent=dqn&path={}", "1,2;".repeat(25_000));
    let bad = [
        ("agent=dqn&colour=red&speed=max", "colour"),
        ("agent=dqn&goal=abc&speed=max", "goal"),
        ("agent=dqn&goal=1e300,2&speed=max", "goal"),
        ("agent=dqn&seed=99999999999999999999999&speed=max", "seed"),
        ("agent=dqn&effects=%3Cscript%3Ealert(1)%3C/script%3E&speed=max", "effects"),
        ("agent=dqn&eps=<img src=x onerror=alert(1)>&speed=max", "eps"),
        (long.as_str(), "path"),
        ("%zz=1&agent=dqn&speed=max", "%zz"),
    ];
    for (pairs, key) in bad {
        s.goto("about:blank").unwrap();
        s.goto(&format!("{base}#{pairs}")).unwrap();
        let notice = s.wait_for("const n = document.getElementById('notices'); return n && n.textContent;", WAIT).unwrap();
        assert!(notice.as_str().unwrap().contains(&format!("'{key}")), "{key}: {notice}");
        assert_eq!(s.js("return document.querySelectorAll('#app img').length;", vec![]).unwrap(), 0, "no markup from the link ({key})");
        let agent = s.js("return document.getElementById('agent').value;", vec![]).unwrap();
        assert_eq!(agent, "dqn", "the rest of the link applied ({key})");
        s.wait_for("return document.getElementById('fingerprint') !== null;", WAIT).unwrap();
    }
    shot(&s, "bad-link.png");
    println!("bad links: {} each gave a notice and a working page", bad.len());
}

/// Write named logs into `dir`.
fn write_logs(dir: &std::path::Path, logs: &[(String, catheter_core::log::TrialLog)]) {
    std::fs::create_dir_all(dir).unwrap();
    for (name, l) in logs {
        std::fs::write(dir.join(name), l.to_csv()).unwrap();
    }
}

#[test]
#[ignore = "needs the built page and chromedriver: cargo xtask test runs it"]
fn the_diagnosis_in_a_real_browser_is_the_clis() {
    use catheter_core::protocol::{collect_named, ProtocolSet};
    use catheter_core::rig::effects::Effects;
    let base = serve(env_path("CATHETER_DIST"));
    let driver = Driver::start().unwrap();
    let s = driver.session(1400, 2400).unwrap();
    // A link that runs nothing long, then the example: the twin with a latency of 2 steps.
    s.goto(&format!("{base}#agent=baseline&plant=twin&task=regulation")).unwrap();
    s.wait_for("return !!document.getElementById('diagnose-example');", WAIT).unwrap();
    s.js("const e = document.getElementById('diagnose-effects'); e.value = 'latency:steps=2'; e.dispatchEvent(new Event('change', {bubbles: true}));", vec![])
        .unwrap();
    let t0 = Instant::now();
    let button = s.find("#diagnose-example").unwrap();
    s.click(&button).unwrap();
    // The diagnosis runs in a worker: the page answers every poll meanwhile (a busy main
    // thread would time the WebDriver script out and fail here).
    s.wait_for("return !!document.getElementById('diagnosis-verdict') || !!document.getElementById('diagnosis-error');", Duration::from_secs(400)).unwrap();
    let page_s = t0.elapsed().as_secs_f64();
    let v = s.js("const e = document.getElementById('diagnosis-error'); return {error: e && e.textContent, json: document.getElementById('diagnosis-json').textContent, verdict: document.getElementById('diagnosis-verdict').dataset.verdict};", vec![]).unwrap();
    assert!(v["error"].is_null(), "{}", v["error"]);
    let timings = s.js("const n = document.querySelector('#diagnosis-report .note:last-of-type'); return n && n.textContent;", vec![]).unwrap();
    println!("the page's timings: {timings}");
    assert_eq!(v["verdict"], "latency");
    shot(&s, "diagnosis.png");
    // The CLI on the same logs, written as files.
    let dir = tempfile::tempdir().unwrap();
    let n = ProtocolSet::Test.default_trials();
    write_logs(&dir.path().join("real"), &collect_named(ProtocolSet::Test, n, 3, &Effects::parse("hysteresis,latency:steps=2").unwrap()));
    write_logs(&dir.path().join("sim"), &collect_named(ProtocolSet::Test, n, 2, &Effects::nominal()));
    let json = dir.path().join("d.json");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let t1 = Instant::now();
    // The page diagnoses the surrogate of the model set it runs: the shipped window model.
    let o = std::process::Command::new(env_path("CATHETER_BIN"))
        .current_dir(root)
        .args(["diagnose", "--model", "models/lstm.safetensors", "--real"])
        .arg(dir.path().join("real"))
        .arg("--sim")
        .arg(dir.path().join("sim"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let native_s = t1.elapsed().as_secs_f64();
    let mut cli: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let mut page: Value = serde_json::from_str(v["json"].as_str().unwrap()).unwrap();
    for d in [&mut cli, &mut page] {
        // Where the time went differs; the grey box is the CLI's second stage (the page does
        // not train).
        d.as_object_mut().unwrap().remove("timings_s");
        d.as_object_mut().unwrap().remove("grey_box");
    }
    assert_eq!(page, cli, "the page's diagnosis is the CLI's");
    println!("diagnosis of 50 + 50 trials: {page_s:.1} s in Chromium (from the click, logs made on the twin included), {native_s:.1} s for catheter diagnose (debug build)");
}
