//! The bridge on the virtual rig, over a real websocket: the handshake and its refusals, a
//! command down to the bytes the virtual Maestro parsed, every safety rule, malformed input,
//! a board that vanishes and returns, and a recording that survives the bridge being killed.

use bridge::board::{BoardKind, Calibration};
use bridge::safety::Limits;
use bridge::virtual_rig::VirtualBoard;
use bridge::{Config, RigSpec, TrackerSpec};
use catheter_core::rig::effects::Effects;
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tests::rig::{refused_status, BridgeProcess, Client, TOKEN};

fn config(rig: RigSpec, tracker: TrackerSpec) -> Config {
    Config {
        rig,
        calibration: Calibration::default(),
        tracker,
        token: TOKEN.into(),
        record: None,
        allow_origins: vec!["http://lab.example:8080".into()],
        limits: Limits::default(),
        www: None,
        effects: Effects::nominal(),
        seed: 1,
    }
}

async fn virtual_bridge() -> (bridge::Bridge, String) {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(config(RigSpec::Virtual, TrackerSpec::Virtual), l).await.unwrap();
    let addr = b.addr.to_string();
    (b, addr)
}

/// The targets the virtual board parsed last, deg.
fn parsed(b: &bridge::Bridge) -> Option<[f64; 3]> {
    b.app.virtual_rig.as_ref().unwrap().board.log.lock().unwrap().targets_deg
}

fn writes(b: &bridge::Bridge) -> Vec<(Instant, [f64; 3])> {
    b.app.virtual_rig.as_ref().unwrap().board.log.lock().unwrap().writes.clone()
}

fn near(a: [f64; 3], b: [f64; 3]) -> bool {
    // A quarter-microsecond is 0.035 deg on Servo1 and Servo2's calibration.
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 0.05)
}

async fn ready(c: &mut Client) -> Value {
    c.state_until(5.0, |s| s["board"] == "ok" && s["tracker"] == "ok").await
}

#[tokio::test]
async fn hello_auth_and_the_state_stream() {
    let (_b, addr) = virtual_bridge().await;
    let mut c = Client::connect(&addr, None).await.unwrap();
    assert_eq!(c.hello["protocol"], 1);
    assert_eq!(c.hello["rig"]["kind"], "virtual");
    assert_eq!(c.hello["limits"]["max_step_deg"], 5.0);
    assert!(c.hello["session"].as_str().unwrap().starts_with("session-"));
    assert_eq!(c.ask(json!({"op": "command", "seq": 1, "servo1": 0, "servo3": 0})).await["code"], "not_authed");
    assert_eq!(c.ask(json!({"op": "auth", "token": "wrong", "role": "control"})).await["code"], "bad_token");
    assert_eq!(c.ask(json!({"op": "auth", "token": TOKEN, "role": "control"})).await["op"], "authed");
    let s = ready(&mut c).await;
    for k in ["t_s", "safety", "targets_deg", "actual_deg", "tip", "tracker_age_s", "board", "controller"] {
        assert!(s.get(k).is_some(), "state lacks {k}: {s}");
    }
    assert_eq!(s["safety"], "idle");
    assert!(s["tip"]["x_mm"].as_f64().is_some(), "{s}");
    let a = c.state().await;
    let mut b = a.clone();
    for _ in 0..5 {
        b = c.state().await;
    }
    let dt = (b["t_s"].as_f64().unwrap() - a["t_s"].as_f64().unwrap()) / 5.0;
    assert!((0.08..0.15).contains(&dt), "states {dt} s apart on average");
    assert_eq!(b["seq"].as_u64().unwrap() - a["seq"].as_u64().unwrap(), 5, "consecutive states");
    assert_eq!(c.ask(json!({"op": "ping", "t": 12.5})).await, json!({"op": "pong", "t": 12.5}));
}

#[tokio::test]
async fn a_foreign_origin_is_refused_at_the_handshake() {
    let (_b, addr) = virtual_bridge().await;
    let e = Client::connect(&addr, Some("http://evil.example")).await.err().expect("refused");
    assert_eq!(refused_status(&e), Some(403));
    Client::connect(&addr, Some(&format!("http://{addr}"))).await.expect("its own origin");
    Client::connect(&addr, Some("http://lab.example:8080")).await.expect("an --allow-origin");
}

#[tokio::test]
async fn a_command_reaches_the_boards_bytes_clamped_and_rate_limited() {
    let (b, addr) = virtual_bridge().await;
    let mut c = Client::authed(&addr, "control").await;
    ready(&mut c).await;
    assert_eq!(parsed(&b), None, "nothing is written before the first command");
    // Within a step of the safe pose (-45, 0): applied at once, Servo2 = Servo1 + 180.
    let a = c.ask(json!({"op": "command", "seq": 7, "servo1": -42.5, "servo3": 3.0})).await;
    assert_eq!((a["op"].as_str(), a["seq"].as_u64()), (Some("ack"), Some(7)), "{a}");
    assert_eq!([a["servo1"].as_f64().unwrap(), a["servo2"].as_f64().unwrap(), a["servo3"].as_f64().unwrap()], [-42.5, 137.5, 3.0]);
    assert_eq!((a["clamped"].as_bool(), a["rate_limited"].as_bool()), (Some(false), Some(false)));
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert!(near(parsed(&b).unwrap(), [-42.5, 137.5, 3.0]), "{:?}", parsed(&b));
    // The board itself holds each servo to 5 deg per 100 ms (Set Speed, 0.25 us per 10 ms).
    assert_eq!(b.app.virtual_rig.as_ref().unwrap().board.log.lock().unwrap().speeds, [Some(14), Some(14), Some(22)]);
    // Outside the ranges: clamped, and reached 5 deg per 100 ms.
    let a = c.ask(json!({"op": "command", "seq": 8, "servo1": 300.0, "servo3": -20.0})).await;
    assert_eq!((a["goal_servo1"].as_f64(), a["goal_servo3"].as_f64()), (Some(85.0), Some(0.0)), "{a}");
    assert_eq!((a["clamped"].as_bool(), a["rate_limited"].as_bool()), (Some(true), Some(true)));
    assert!(a["servo1"].as_f64().unwrap() <= -37.5 + 1e-9, "{a}");
    // Keep the controller alive while the rig moves towards the goal.
    let t0 = Instant::now();
    let mut seq = 9;
    while t0.elapsed() < Duration::from_millis(1200) {
        tokio::time::sleep(Duration::from_millis(100)).await;
        c.ask(json!({"op": "command", "seq": seq, "servo1": 300.0, "servo3": -20.0})).await;
        seq += 1;
    }
    let w = writes(&b);
    // No 100 ms window holds more than 5 deg of motion, whatever the commands asked.
    for (i, (ti, vi)) in w.iter().enumerate() {
        for (tj, vj) in &w[i + 1..] {
            if tj.duration_since(*ti) < Duration::from_millis(95) {
                assert!((vj[0] - vi[0]).abs() <= 5.05, "{:?} then {:?} {:?} later", vi, vj, tj.duration_since(*ti));
            }
        }
        assert!((vi[1] - vi[0] - 180.0).abs() < 0.05, "Servo2 follows Servo1: {vi:?}");
    }
    let last = w.last().unwrap().1[0];
    assert!(last > -42.5 + 5.0 * 9.0 && last < 85.0, "moved {last}");
    let s = c.state().await;
    assert_eq!(s["safety"], "armed");
    assert_eq!(s["last_seq"].as_u64(), Some(seq - 1));
    // The twin's servo follows what the board was told.
    assert!(s["actual_deg"][0].as_f64().unwrap() > -30.0, "{s}");
}

#[tokio::test]
async fn one_controller_any_observers_and_any_client_may_estop() {
    let (bridge, addr) = virtual_bridge().await;
    let mut a = Client::authed(&addr, "control").await;
    let mut b = Client::connect(&addr, None).await.unwrap();
    assert_eq!(b.ask(json!({"op": "auth", "token": TOKEN, "role": "control"})).await["code"], "controller_taken");
    assert_eq!(b.ask(json!({"op": "auth", "token": TOKEN, "role": "observe"})).await["op"], "authed");
    assert_eq!(b.ask(json!({"op": "command", "seq": 1, "servo1": -45, "servo3": 0})).await["code"], "not_controller");
    assert_eq!(b.ask(json!({"op": "arm"})).await["code"], "not_controller");
    ready(&mut a).await;
    assert_eq!(a.ask(json!({"op": "command", "seq": 1, "servo1": -44, "servo3": 0})).await["op"], "ack");
    // The observer stops the rig; the stop latches for the controller until it arms.
    assert_eq!(b.ask(json!({"op": "estop"})).await["op"], "estopped");
    assert_eq!(a.ask(json!({"op": "command", "seq": 2, "servo1": -40, "servo3": 0})).await["code"], "estopped");
    let s = a.state_until(1.0, |s| s["safety"] == "estop").await;
    tokio::time::sleep(Duration::from_millis(700)).await;
    assert_eq!(a.state().await["targets_deg"], s["targets_deg"], "nothing moves in an e-stop");
    assert_eq!(a.ask(json!({"op": "arm"})).await["op"], "armed");
    assert_eq!(a.ask(json!({"op": "command", "seq": 3, "servo1": -40, "servo3": 0})).await["op"], "ack");
    // An e-stop in the middle of an approach: nothing more reaches the board.
    a.ask(json!({"op": "command", "seq": 4, "servo1": 60, "servo3": 80})).await;
    tokio::time::sleep(Duration::from_millis(250)).await;
    assert_eq!(b.ask(json!({"op": "estop"})).await["op"], "estopped");
    let stopped = Instant::now();
    let n = writes(&bridge).len();
    tokio::time::sleep(Duration::from_millis(600)).await;
    let after: Vec<_> = writes(&bridge).into_iter().skip(n).collect();
    assert!(after.iter().all(|(t, _)| t.duration_since(stopped) < Duration::from_millis(20)), "written after the e-stop: {after:?}");
    assert!(writes(&bridge).last().unwrap().1[0] < 0.0, "stopped short of the goal");
    // When the controller leaves, another client may take control.
    a.close().await;
    let mut c = Client::connect(&addr, None).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(c.ask(json!({"op": "auth", "token": TOKEN, "role": "control"})).await["op"], "authed");
}

/// Command the rig away from the safe pose, then let `leave` end the controller; an observer
/// sees the hold, then the return to the safe pose under the rate limit.
async fn deadman(leave: impl FnOnce(Client) -> Option<Client>) {
    let (b, addr) = virtual_bridge().await;
    let mut obs = Client::authed(&addr, "observe").await;
    let mut c = Client::authed(&addr, "control").await;
    ready(&mut c).await;
    for (k, t1) in [-41.0, -37.0, -33.0].into_iter().enumerate() {
        c.ask(json!({"op": "command", "seq": k, "servo1": t1, "servo3": 4.0 * (k + 1) as f64})).await;
        tokio::time::sleep(Duration::from_millis(110)).await;
    }
    let _kept = leave(c);
    let left = Instant::now();
    let held = obs.state_until(2.0, |s| s["safety"] == "deadman-hold").await;
    let held_at = Instant::now();
    assert!(left.elapsed() < Duration::from_millis(800), "held after {:?}", left.elapsed());
    assert_eq!(held["targets_deg"][0].as_f64(), Some(-33.0), "{held}");
    // It holds for a second before it moves.
    let n = writes(&b).len();
    let moving = obs.state_until(3.0, |s| s["safety"] == "safe-pose").await;
    assert!(held_at.elapsed() >= Duration::from_millis(850), "held only {:?}", held_at.elapsed());
    assert!(writes(&b)[n..].iter().all(|(t, _)| t.duration_since(held_at) >= Duration::from_millis(850)), "moved while holding");
    assert_eq!(moving["goal_deg"], json!([-45.0, 0.0]));
    let back = obs.state_until(4.0, |s| s["safety"] == "safe-pose" && s["targets_deg"][0].as_f64() == Some(-45.0)).await;
    assert_eq!(back["targets_deg"][2].as_f64(), Some(0.0));
    let w = writes(&b);
    let tail: Vec<(Instant, f64)> = w.iter().rev().take(4).map(|(t, v)| (*t, v[0])).collect();
    for p in tail.windows(2) {
        assert!((p[0].1 - p[1].1).abs() <= 5.05 && p[0].0.duration_since(p[1].0) >= Duration::from_millis(90), "steps back to the safe pose: {tail:?}");
    }
}

#[tokio::test]
async fn a_silent_controller_trips_the_deadman() {
    deadman(Some).await;
}

#[tokio::test]
async fn a_dropped_socket_trips_the_deadman() {
    deadman(|c| {
        c.drop_socket();
        None
    })
    .await;
}

/// Messages that must each get an error and move nothing.
const MALFORMED: &[&str] = &[
    "",
    "{",
    "null",
    "[]",
    "42",
    "\"command\"",
    r#"{"op":null}"#,
    r#"{"op":"COMMAND","seq":1,"servo1":0,"servo3":0}"#,
    r#"{"op":"command"}"#,
    r#"{"op":"command","seq":1,"servo1":0}"#,
    r#"{"op":"command","seq":"1","servo1":0,"servo3":0}"#,
    r#"{"op":"command","seq":1,"servo1":"NaN","servo3":0}"#,
    r#"{"op":"command","seq":1,"servo1":1e400,"servo3":0}"#,
    r#"{"op":"command","seq":1,"servo1":[1],"servo3":0}"#,
    r#"{"op":"command","seq":1,"servo1":0,"servo3":0,"servo2":99}"#,
    r#"{"op":"command","seq":18446744073709551616,"servo1":0,"servo3":0}"#,
    r#"{"op":"record","on":"yes"}"#,
    r#"{"op":"auth","token":"test-token","role":"control"}"#,
    r#"{"op":"\u0000"}"#,
    "\u{feff}{\"op\":\"estop\"}",
];

#[tokio::test]
async fn malformed_and_oversized_messages_get_errors_and_move_nothing() {
    let (b, addr) = virtual_bridge().await;
    let mut c = Client::authed(&addr, "control").await;
    ready(&mut c).await;
    c.ask(json!({"op": "command", "seq": 1, "servo1": -44, "servo3": 1})).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let before = writes(&b).len();
    let mut rng = catheter_core::rng::Rng::new(5);
    let mut corpus: Vec<String> = MALFORMED.iter().map(|s| s.to_string()).collect();
    corpus.push("x".repeat(5000));
    corpus.push(format!(r#"{{"op":"command","seq":1,"servo1":0,"servo3":0,"pad":"{}"}}"#, " ".repeat(4100)));
    for _ in 0..200 {
        let n = (rng.uniform() * 80.0) as usize;
        corpus.push((0..n).map(|_| char::from_u32(32 + (rng.uniform() * 95.0) as u32).unwrap()).collect());
    }
    for (k, m) in corpus.iter().enumerate() {
        if k % 20 == 0 {
            // The same target again: the controller stays alive (no deadman), nothing moves.
            c.ask(json!({"op": "command", "seq": 2 + k, "servo1": -44, "servo3": 1})).await;
        }
        let r = c.ask_text(m).await;
        assert_eq!(r["op"], "error", "{m:?} -> {r}");
        assert!(r["code"].as_str().is_some_and(|c| !c.is_empty()), "{r}");
    }
    assert_eq!(writes(&b).len(), before, "a malformed message moved a servo");
    // A frame over 64 kB closes that socket; the bridge goes on serving.
    c.send_text(&"y".repeat(100_000)).await;
    assert!(c.next_or_closed().await.is_none());
    let mut d = Client::authed(&addr, "control").await;
    assert_eq!(d.ask(json!({"op": "ping", "t": 1})).await["op"], "pong");
}

#[test]
fn the_message_parser_survives_a_fuzz_of_ten_thousand_inputs() {
    let mut rng = catheter_core::rng::Rng::new(9);
    let seeds = [r#"{"op":"command","seq":1,"servo1":-40.5,"servo3":10}"#, r#"{"op":"auth","token":"x","role":"observe"}"#, r#"{"op":"record","on":true}"#, r#"{"op":"ping","t":1}"#];
    for i in 0..10_000 {
        let mut b: Vec<u8> = seeds[i % seeds.len()].as_bytes().to_vec();
        for _ in 0..1 + (rng.uniform() * 6.0) as usize {
            let k = (rng.uniform() * b.len() as f64) as usize % b.len().max(1);
            match (rng.uniform() * 3.0) as u32 {
                0 => b[k] = (rng.uniform() * 256.0) as u8,
                1 => {
                    b.remove(k);
                }
                _ => b.insert(k, (rng.uniform() * 256.0) as u8),
            }
            if b.is_empty() {
                break;
            }
        }
        let text = String::from_utf8_lossy(&b);
        // Ok or a coded error, never a panic; a command that parses has finite angles.
        match bridge::protocol::parse(&text) {
            Ok(bridge::protocol::ClientMsg::Command { servo1, servo3, .. }) => assert!(servo1.is_finite() && servo3.is_finite()),
            Ok(_) => {}
            Err(e) => assert!(!e.code.is_empty()),
        }
    }
}

#[tokio::test]
async fn a_board_that_vanishes_is_reported_and_reopened_when_it_returns() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("maestro");
    let plug = || {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let name = serialport::SerialPort::name(&slave).unwrap();
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&name, &link).unwrap();
        let board = VirtualBoard::spawn(master, BoardKind::Maestro, Calibration::default(), [-45.0, 135.0, 0.0]);
        (board, slave)
    };
    let (board, slave) = plug();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let cfg = config(RigSpec::Board(BoardKind::Maestro, link.display().to_string()), TrackerSpec::Udp("127.0.0.1:0".parse().unwrap()));
    let b = bridge::start(cfg, l).await.unwrap();
    let addr = b.addr.to_string();
    let mut c = Client::authed(&addr, "control").await;
    let s = c.state_until(3.0, |s| s["board"] == "ok").await;
    // No tracker sends here: shown as missing, never made up.
    assert_eq!((s["tracker"].as_str(), s["tip"].is_null()), (Some("missing"), true), "{s}");
    c.ask(json!({"op": "command", "seq": 1, "servo1": -41, "servo3": 2})).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(near(board.log.lock().unwrap().targets_deg.unwrap(), [-41.0, 139.0, 2.0]));
    // Unplugged.
    board.stop();
    drop(slave);
    drop(board);
    std::fs::remove_file(&link).unwrap();
    let s = c.state_until(3.0, |s| s["board"] == "disconnected").await;
    assert!(s["board_problem"].as_str().is_some(), "{s}");
    assert_eq!(c.ask(json!({"op": "command", "seq": 2, "servo1": -40, "servo3": 2})).await["code"], "board_disconnected");
    // Plugged back in: reopened, and the last targets written again.
    let (board, _slave) = plug();
    c.state_until(3.0, |s| s["board"] == "ok").await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert!(near(board.log.lock().unwrap().targets_deg.expect("rewritten"), [-41.0, 139.0, 2.0]));
    assert_eq!(c.ask(json!({"op": "command", "seq": 3, "servo1": -40, "servo3": 2})).await["op"], "ack");
    assert!(c.ask(json!({"op": "stats"})).await["board_reopened"].as_u64() >= Some(1));
}

#[tokio::test]
async fn an_ascii_board_gets_its_lines_and_reports_back() {
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    let board = VirtualBoard::spawn(master, BoardKind::Ascii, Calibration::default(), [-45.0, 135.0, 0.0]);
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(config(RigSpec::Board(BoardKind::Ascii, name), TrackerSpec::Udp("127.0.0.1:0".parse().unwrap())), l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    c.state_until(3.0, |s| s["board"] == "ok").await;
    c.ask(json!({"op": "command", "seq": 1, "servo1": -43.25, "servo3": 1.5})).await;
    let s = c.state_until(2.0, |s| s["actual_deg"][0].as_f64() == Some(-43.25)).await;
    assert_eq!(s["actual_deg"], json!([-43.25, 136.75, 1.5]));
    assert_eq!(board.log.lock().unwrap().targets_deg, Some([-43.25, 136.75, 1.5]));
}

#[tokio::test]
async fn a_recording_is_a_valid_trial_log_after_the_bridge_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = BridgeProcess::start(&["--rig", "virtual", "--record", dir.path().to_str().unwrap()]);
    let mut c = Client::authed(&p.addr, "control").await;
    ready(&mut c).await;
    for k in 0..25 {
        c.ask(json!({"op": "command", "seq": k, "servo1": -45.0 + 2.0 * (k % 10) as f64, "servo3": k as f64})).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Killed, not stopped: no chance to close the file.
    p.child.kill().unwrap();
    p.child.wait().unwrap();
    let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let text = std::fs::read_to_string(&files[0]).unwrap();
    let log = catheter_core::log::TrialLog::parse(&files[0].display().to_string(), &text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert!(log.samples.len() >= 20, "{} rows:\n{text}", log.samples.len());
    for r in &log.samples {
        assert!((r.servo2_deg - r.servo1_deg - 180.0).abs() < 1e-6);
    }
    assert!(log.samples.iter().any(|r| r.servo3_deg > 20.0), "the commands are in the log");
}

async fn http_get(addr: &str, path: &str) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes()).await.unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.unwrap();
    String::from_utf8_lossy(&out).into_owned()
}

#[tokio::test]
async fn the_recorded_runs_are_served_to_the_token_only() {
    let dir = tempfile::tempdir().unwrap();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(Config { record: Some(dir.path().to_path_buf()), ..config(RigSpec::Virtual, TrackerSpec::Virtual) }, l).await.unwrap();
    let addr = b.addr.to_string();
    let mut c = Client::authed(&addr, "control").await;
    ready(&mut c).await;
    for k in 0..8 {
        c.ask(json!({"op": "command", "seq": k, "servo1": -45.0 + k as f64, "servo3": 0.0})).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let r = c.ask(json!({"op": "record", "on": true})).await;
    assert_eq!(r["op"], "recording", "{r}");
    let list = http_get(&addr, &format!("/sessions?token={TOKEN}")).await;
    assert!(list.starts_with("HTTP/1.1 200"), "{list}");
    let body: Value = serde_json::from_str(list.split("\r\n\r\n").nth(1).unwrap()).unwrap();
    let names: Vec<&str> = body["files"].as_array().unwrap().iter().map(|f| f["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 2, "{body}");
    assert!(names[0] > names[1], "newest first: {names:?}");
    let first = http_get(&addr, &format!("/sessions/{}?token={TOKEN}", names[1])).await;
    let csv = first.split("\r\n\r\n").nth(1).unwrap();
    let log = catheter_core::log::TrialLog::parse(names[1], csv).unwrap();
    assert!(log.samples.len() >= 5, "{csv}");
    assert!(http_get(&addr, "/sessions?token=nope").await.starts_with("HTTP/1.1 401"));
    assert!(http_get(&addr, &format!("/sessions/{}", names[1])).await.starts_with("HTTP/1.1 401"));
    assert!(http_get(&addr, &format!("/sessions/..%2Fx.csv?token={TOKEN}")).await.starts_with("HTTP/1.1 404"));
}
