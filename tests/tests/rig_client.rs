//! The command line as the bridge's controller client (`catheter eval --plant rig`, `catheter
//! run --link --bridge`), against the virtual rig: a controller runs on the rig as in the page;
//! the first move is the user's to allow; an e-stop, a stale tracker and a bridge that goes
//! away each stop it with a clear message, keeping what ran before.

use serde_json::{json, Value};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};
use tests::rig::{catheter_binary, BridgeProcess, Client, TOKEN};

/// `catheter ARGS` against the bridge at `addr`, on a blocking thread.
async fn catheter(addr: &str, args: &[&str]) -> Output {
    let url = format!("ws://{addr}/ws");
    let mut c = Command::new(catheter_binary());
    // In the workspace, where models/ is.
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c.args(args).args(["--bridge", &url, "--token", TOKEN]).stdout(Stdio::piped()).stderr(Stdio::piped());
    tokio::task::spawn_blocking(move || c.output().expect("catheter runs")).await.unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Wait until the run of `catheter` steps on the rig ([`Client::until_a_run_steps`]); if the
/// command ends first, panic with what it said.
async fn stepping(obs: &mut Client, run: &mut tokio::task::JoinHandle<Output>) {
    tokio::select! {
        _ = obs.until_a_run_steps(30.0) => {}
        o = run => panic!("catheter ended before its run stepped: {}", text(&o.unwrap())),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn eval_on_the_rig_runs_td3_and_the_first_move_is_the_users_to_allow() {
    let dir = tempfile::tempdir().unwrap();
    let p = BridgeProcess::start(&["--rig", "virtual"]);
    let json = dir.path().join("eval.json");
    let args = ["eval", "regulation", "--plant", "rig", "--agent", "td3", "--episodes", "1", "--json", json.to_str().unwrap()];
    // The board has just powered up: without --first-move the command line says so and moves
    // nothing.
    let o = catheter(&p.addr, &args).await;
    assert!(!o.status.success() && text(&o).contains("--first-move"), "{}", text(&o));
    let mut with = args.to_vec();
    with.push("--first-move");
    let o = catheter(&p.addr, &with).await;
    assert!(o.status.success(), "{}", text(&o));
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &v["results"][0];
    assert_eq!((r["agent"].as_str(), v["plant"].as_str(), v["stopped"].clone()), (Some("td3"), Some("rig"), Value::Null), "{v}");
    assert_eq!(r["summary"]["success_rate"].as_f64(), Some(1.0), "TD3 on the virtual rig: {v}");
    // A share link's setup on the rig, as the page runs it.
    let o = catheter(&p.addr, &["run", "--link", "agent=td3&plant=rig&goal=12,-8&eps=0.3"]).await;
    assert!(o.status.success() && text(&o).contains("td3 on the rig"), "{}", text(&o));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_or_a_bridge_that_goes_away_stops_the_run_and_keeps_what_ran() {
    let dir = tempfile::tempdir().unwrap();
    for kill in [false, true] {
        let mut p = BridgeProcess::start(&["--rig", "virtual", "--first-move", "auto"]);
        let json = dir.path().join(format!("eval-{kill}.json"));
        let addr = p.addr.clone();
        let j = json.clone();
        let mut run = tokio::spawn(async move {
            catheter(&addr, &["eval", "regulation", "--plant", "rig", "--agent", "td3", "--episodes", "3", "--json", j.to_str().unwrap()]).await
        });
        // Let it run into its first episode (five of its steps, the bridge's periods), then stop it.
        let mut obs = Client::authed(&p.addr, "observe").await;
        stepping(&mut obs, &mut run).await;
        obs.states(5).await;
        if kill {
            p.child.kill().unwrap();
            p.child.wait().unwrap();
        } else {
            assert_eq!(obs.ask(json!({"op": "estop"})).await["op"], "estopped");
        }
        let o = run.await.unwrap();
        assert!(!o.status.success(), "{}", text(&o));
        let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let why = v["stopped"].as_str().unwrap_or_else(|| panic!("{v}"));
        let want = if kill { "the bridge" } else { "e-stopped" };
        assert!(why.contains(want) && text(&o).contains(want), "{why}\n{}", text(&o));
        // The interrupted episode is left out, never counted as a failure.
        assert!(v["results"][0]["episodes"].as_array().unwrap().len() < 3, "{v}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_tracker_stops_the_run_with_what_it_says() {
    // A Maestro on a pty without a twin, and a tracker this test feeds at 30 frames a second
    // until the episode's first step, then stops.
    let dir = tempfile::tempdir().unwrap();
    let (b, _board, tracker) = tests::rig::bridge_on_a_bare_maestro(dir.path()).await;
    let addr = b.addr.to_string();
    let feeding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let on = feeding.clone();
    let feed = tokio::spawn(async move {
        let s = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let t0 = Instant::now();
        while on.load(std::sync::atomic::Ordering::Relaxed) {
            let m = json!({"t_s": t0.elapsed().as_secs_f64(), "x_mm": 20.0, "y_mm": -5.0}).to_string();
            s.send_to(m.as_bytes(), tracker).await.unwrap();
            tokio::time::sleep(Duration::from_millis(33)).await;
        }
    });
    let a = addr.clone();
    let mut run = tokio::spawn(async move { catheter(&a, &["eval", "regulation", "--plant", "rig", "--agent", "td3", "--episodes", "1"]).await });
    let mut obs = Client::authed(&addr, "observe").await;
    stepping(&mut obs, &mut run).await;
    feeding.store(false, std::sync::atomic::Ordering::Relaxed);
    let o = run.await.unwrap();
    feed.await.unwrap();
    let t = text(&o);
    assert!(!o.status.success() && t.contains("no fresh tip") && t.contains("tracker: stale"), "{t}");
}
