//! `catheter collect --bridge`: the paper's acquisition protocol on the virtual rig, through
//! the bridge. The logs are the protocol's commands with the tips the tracker saw; an e-stop
//! stops the collection keeping the finished trials, an interrupted command line leaves no
//! partial trial, `--resume` goes on where it stopped; a tracker that loses the tip redoes the
//! trial; a protocol faster than the bridge allows is refused, or slowed with `--slow`.

use catheter_core::log::TrialLog;
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::{SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use serde_json::{json, Value};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};
use tests::rig::{catheter_binary, BridgeProcess, Client, TOKEN};

fn collect_cmd(addr: &str, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(catheter_binary());
    let url = format!("ws://{addr}/ws");
    c.args(["collect", "--out", out.to_str().unwrap(), "--bridge", &url, "--token", TOKEN]).args(extra).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

async fn run(mut c: Command) -> Output {
    tokio::task::spawn_blocking(move || c.output().expect("catheter runs")).await.unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn manifest(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("collect.json")).unwrap()).unwrap()
}

/// The finished trials collect.json lists (0 before it is written).
fn listed(dir: &Path) -> usize {
    let v = std::fs::read_to_string(dir.join("collect.json")).ok().and_then(|t| serde_json::from_str::<Value>(&t).ok());
    v.and_then(|v| v["trials"].as_array().map(Vec::len)).unwrap_or(0)
}

/// The rows a trial in progress (its `.csv.part`) holds, 0 if none is.
fn rows_in_progress(dir: &Path) -> usize {
    let parts = std::fs::read_dir(dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.path().to_string_lossy().ends_with(".csv.part"));
    parts.filter_map(|e| std::fs::read_to_string(e.path()).ok()).map(|t| t.lines().count().saturating_sub(1)).max().unwrap_or(0)
}

fn csvs(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "csv")).collect();
    v.sort();
    v
}

const PLAN: [&str; 8] = ["--protocol", "test", "--trials", "4", "--max-steps", "25", "--seed", "3"];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn collect_on_the_virtual_rig_is_the_protocol_stops_on_an_estop_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rig");
    let p = BridgeProcess::start(&["--rig", "virtual", "--first-move", "auto", "--collect-step-deg", "60"]);
    // 1. An e-stop after the first trial: the collection stops, keeps that trial, and says how
    // to go on.
    let child = collect_cmd(&p.addr, &out, &PLAN);
    let running = tokio::spawn(run(child));
    // The files looked at once per state of the bridge's (its clock, not a timer).
    let mut obs = Client::authed(&p.addr, "observe").await;
    obs.state_until(60.0, |_| listed(&out) >= 1).await;
    assert_eq!(obs.ask(json!({"op": "estop"})).await["op"], "estopped");
    let o = running.await.unwrap();
    let t = text(&o);
    assert!(!o.status.success() && t.contains("e-stopped") && t.contains("--resume"), "{t}");
    let m = manifest(&out);
    assert!(m["stopped"].as_str().is_some_and(|s| s.contains("e-stopped")) && m["complete"] == false, "{m}");
    let kept = m["trials"].as_array().unwrap().len();
    assert_eq!(csvs(&out).len(), kept, "{m}");
    let first = std::fs::read(&csvs(&out)[0]).unwrap();
    // The latched stop is for a person to release: the command line says so.
    let o = run(collect_cmd(&p.addr, &out, &[&PLAN[..], &["--resume"]].concat())).await;
    assert!(!o.status.success() && text(&o).contains("--arm"), "{}", text(&o));
    // 2. Resumed, released, and interrupted itself during a trial: no partial trial is left
    // among the logs.
    let mut child = collect_cmd(&p.addr, &out, &[&PLAN[..], &["--resume", "--arm"]].concat()).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let mut obs = Client::authed(&p.addr, "observe").await;
    obs.state_until(60.0, |_| listed(&out) > kept).await;
    // Three rows into the next trial.
    obs.state_until(60.0, |_| rows_in_progress(&out) >= 3).await;
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(csvs(&out).len(), kept + 1);
    // 3. Resumed again: the rest, and the finished trials untouched.
    let o = run(collect_cmd(&p.addr, &out, &[&PLAN[..], &["--resume"]].concat())).await;
    assert!(o.status.success(), "{}", text(&o));
    let m = manifest(&out);
    assert!(m["complete"] == true && m["stopped"].is_null() && m["plant"] == "rig" && m["slowed_to_step_deg"].is_null(), "{m}");
    // The twin's servos are slower than the collection's limit (60 deg per 100 ms): theirs.
    assert_eq!(m["servo_speed_deg_s"], catheter_core::rig::RigParams::default().servo_speed_deg_s(), "{m}");
    let files = csvs(&out);
    assert_eq!(files.len(), 4);
    assert_eq!(std::fs::read(&files[0]).unwrap(), first, "a finished trial was rewritten");
    assert!(!std::fs::read_dir(&out).unwrap().any(|e| e.unwrap().path().to_string_lossy().ends_with(".part")));
    // Each log is the protocol's trial as the board held it (the bridge allows its steps), with
    // the tips the tracker saw; the clock runs on across the trials.
    let specs = protocol::generate_within(ProtocolSet::Test, 4, 3, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG);
    let mut last_t = f64::NEG_INFINITY;
    for (i, (f, spec)) in files.iter().zip(&specs).enumerate() {
        assert!(f.file_name().unwrap().to_string_lossy().starts_with(&format!("trial_{i:03}_{}", spec.name)), "{f:?}");
        let log = TrialLog::parse(&f.display().to_string(), &std::fs::read_to_string(f).unwrap()).unwrap();
        assert_eq!(log.samples.len(), 25, "{f:?}");
        for (s, c) in log.samples.iter().zip(&spec.commands) {
            assert!((s.servo1_deg - c.servo1_deg).abs() < 1e-3 && (s.servo3_deg - c.servo3_deg).abs() < 1e-3, "{f:?}: {s:?} for {c:?}");
            assert!((s.servo2_deg - s.servo1_deg - 180.0).abs() < 1e-3);
        }
        assert!(log.samples[0].t_s > last_t, "{f:?} starts before the trial before it ended");
        last_t = log.samples.last().unwrap().t_s;
        let (lo, hi) = log.samples.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| (lo.min(s.x_mm), hi.max(s.x_mm)));
        let moved = (spec.commands[0].servo1_deg - spec.commands[24].servo1_deg).abs() > 20.0;
        assert!(!moved || hi - lo > 1.0, "{f:?}: the tip stayed within {lo:.2}..{hi:.2} mm while Servo1 moved");
    }
    // Nothing more to do: it says so.
    let o = run(collect_cmd(&p.addr, &out, &[&PLAN[..], &["--resume"]].concat())).await;
    assert!(o.status.success() && text(&o).contains("all 4 trials are there"), "{}", text(&o));
    // 4. A model set from the rig's logs (tiny: --quick), named by its hash; a share link runs
    // only on the set it names.
    let set = dir.path().join("set");
    let o = catheter(&["train", "set", "--data", out.to_str().unwrap(), "--out", set.to_str().unwrap(), "--quick"]).await;
    assert!(o.status.success(), "{}", text(&o));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(set.join("manifest.json")).unwrap()).unwrap();
    let read = |f: &str| std::fs::read(set.join(f)).unwrap();
    let hash = catheter_core::link::model_set_hash_of(&read("lstm.safetensors"), &read("dqn.safetensors"), &read("td3.safetensors"));
    assert_eq!(m["set_hash"].as_str(), Some(hash.as_str()), "{m}");
    assert_eq!((m["data"]["plant"].as_str(), m["data"]["trials"].as_u64()), (Some("rig"), Some(4)), "{m}");
    assert!(
        m["commands"].as_array().is_some_and(|c| c.len() == 6) && m["policy_evaluation"]["surrogate"]["regulation"].as_array().is_some_and(|r| r.len() == 3),
        "{m}"
    );
    let json = dir.path().join("run.json");
    let link = format!("#agent=td3&task=regulation&models={hash}");
    let o = catheter(&["run", "--link", &link, "--models", set.to_str().unwrap(), "--json", json.to_str().unwrap()]).await;
    assert!(o.status.success(), "{}", text(&o));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["models"].as_str(), Some(hash.as_str()));
    assert!(v["link"].as_str().unwrap().contains(&format!("models={hash}")), "{v}");
    // A link of the shipped set, or of another set, does not run on this one.
    let o = catheter(&["run", "--link", "#agent=td3", "--models", set.to_str().unwrap()]).await;
    assert!(!o.status.success() && text(&o).contains("shipped model set"), "{}", text(&o));
    let o = catheter(&["run", "--link", "#agent=td3&models=0123456789abcdef", "--models", set.to_str().unwrap()]).await;
    assert!(!o.status.success() && text(&o).contains("0123456789abcdef"), "{}", text(&o));
}

/// The lines a child writes to its standard error, as it writes them.
struct Said(tokio::sync::mpsc::UnboundedReceiver<String>);

impl Said {
    /// The first line not read yet for which `pred` holds; panics with the lines it read if
    /// the child closes its standard error first.
    async fn until(&mut self, pred: impl Fn(&str) -> bool) -> String {
        let mut read = Vec::new();
        while let Some(l) = self.0.recv().await {
            if pred(&l) {
                return l;
            }
            read.push(l);
        }
        panic!("the command ended without the line the test waits for:\n{}", read.join("\n"));
    }

    /// The lines left, once the child has closed its standard error.
    async fn rest(&mut self) -> String {
        let mut t = String::new();
        while let Some(l) = self.0.recv().await {
            t.push_str(&l);
            t.push('\n');
        }
        t
    }
}

/// Start `c` with its standard error read line by line as it comes (its standard output is
/// not read: null).
fn spawn_saying(mut c: Command) -> (std::process::Child, Said) {
    use std::io::BufRead;
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("catheter runs");
    let err = child.stderr.take().unwrap();
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    (child, Said(rx))
}

/// `catheter ARGS`, on a blocking thread.
async fn catheter(args: &[&str]) -> Output {
    let mut c = Command::new(catheter_binary());
    c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    run(c).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_protocol_too_fast_for_the_bridge_is_refused_or_slowed_and_a_lost_tip_redoes_the_trial() {
    // A Maestro on a pty without a twin, and a tracker this test feeds, with a gap.
    let dir = tempfile::tempdir().unwrap();
    let (b, _board, tracker) = tests::rig::bridge_on_a_bare_maestro(dir.path()).await;
    let addr = b.addr.to_string();
    let out = dir.path().join("slow");
    // Trials of 8 s, long enough that the gap falls within the trials' steps, however late the
    // observer below reads the states; the second is a sine too fast for the bridge.
    let plan = ["--protocol", "train", "--trials", "2", "--max-steps", "80", "--seed", "5"];
    // The bridge's collection limit is the controllers' 5 deg per 100 ms: refused, with the way
    // out.
    let o = run(collect_cmd(&addr, &out, &plan)).await;
    let t = text(&o);
    assert!(!o.status.success() && t.contains("--collect-step-deg") && t.contains("--slow"), "{t}");
    let gap = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let g = gap.clone();
    let feed = tokio::spawn(async move {
        let s = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let t0 = Instant::now();
        // Until the test stops it.
        loop {
            if !g.load(std::sync::atomic::Ordering::Relaxed) {
                let m = json!({"t_s": t0.elapsed().as_secs_f64(), "x_mm": 20.0 + t0.elapsed().as_secs_f64(), "y_mm": -5.0}).to_string();
                let _ = s.send_to(m.as_bytes(), tracker).await;
            }
            tokio::time::sleep(Duration::from_millis(33)).await;
        }
    });
    let (mut child, mut said) = spawn_saying(collect_cmd(&addr, &out, &[&plan[..], &["--slow"]].concat()));
    // From the first trial's steps (a sweep: the targets change every step, after a second at
    // rest at its start), the tracker loses the tip until the collection says so.
    let mut obs = Client::authed(&addr, "observe").await;
    obs.state_until(30.0, |s| s["collecting"] == true && s["safety"] == "armed").await;
    obs.until_a_run_steps(30.0).await;
    gap.store(true, std::sync::atomic::Ordering::Relaxed);
    let line = said.until(|l| l.contains("no fresh tip")).await;
    gap.store(false, std::sync::atomic::Ordering::Relaxed);
    assert!(line.contains("running it again"), "{line}");
    let status = tokio::task::spawn_blocking(move || child.wait().unwrap()).await.unwrap();
    let t = said.rest().await;
    feed.abort();
    assert!(status.success(), "{line}\n{t}");
    let m = manifest(&out);
    assert_eq!((m["slowed_to_step_deg"].as_f64(), m["complete"].as_bool()), (Some(5.0), Some(true)), "{m}");
    // A bare board's servos state no speed (no --servo-speed-deg-s): none is recorded.
    assert!(m.get("servo_speed_deg_s").is_none(), "{m}");
    for f in csvs(&out) {
        let log = TrialLog::parse("slow.csv", &std::fs::read_to_string(&f).unwrap()).unwrap();
        assert_eq!(log.samples.len(), 80);
        for w in log.samples.windows(2) {
            assert!((w[1].servo1_deg - w[0].servo1_deg).abs() <= 5.0 + 1e-3 && (w[1].servo3_deg - w[0].servo3_deg).abs() <= 5.0 + 1e-3, "{f:?}: {w:?}");
        }
    }
}
