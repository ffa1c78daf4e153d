//! The bridge on the virtual rig, over a real websocket: the handshake and its refusals, a
//! command down to the bytes the virtual Maestro parsed, every safety rule, malformed input,
//! a board that vanishes and returns, and a recording that survives the bridge being killed.
//! The virtual Maestro answers as a real one does: position 0 before a channel's first target,
//! no speed limit on that first move, its factory channel limits unless widened.
//!
//! These are the real-time shell's tests: they wait on the bridge's state stream (its frames
//! counted, never a sleep) and assert what happens, not how long it takes. The rules' timings
//! (the deadman's hold, the rate limit's windows, nothing after an e-stop, rows paired with
//! the targets the board held) are asserted on the simulated clock in `bridge/tests/hub.rs`
//! and `bridge/tests/sim.rs`.

use bridge::board::{BoardKind, Calibration};
use bridge::virtual_rig::{MaestroSettings, VirtualBoard};
use bridge::{Config, RigSpec, TrackerSpec};
use serde_json::{json, Value};
use std::time::Instant;
use tests::rig::{config, refused_status, BridgeProcess, Client, TOKEN};

/// States until `cond` holds (within `frames` of the bridge's state stream): for what the
/// virtual board parsed, which reaches it a moment after the state that decided it.
async fn until(c: &mut Client, frames: usize, what: &str, cond: impl Fn() -> bool) {
    for _ in 0..frames {
        if cond() {
            return;
        }
        c.state().await;
    }
    assert!(cond(), "{what}: not within {frames} states");
}

/// Send `cmd` (its `seq` set from `k`) once a state frame for each `k`: the state stream
/// paces the commands at 10 Hz.
async fn paced(c: &mut Client, n: usize, cmd: impl Fn(usize) -> Value) {
    for k in 0..n {
        c.state().await;
        let a = c.ask(cmd(k)).await;
        assert_eq!(a["op"], "ack", "{a}");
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

/// Ready, and the first move (to the safe pose) made.
async fn moved(c: &mut Client) {
    ready(c).await;
    assert_eq!(c.first_move().await, [-45.0, 135.0, 0.0]);
}

#[tokio::test]
async fn hello_auth_and_the_state_stream() {
    let (_b, addr) = virtual_bridge().await;
    let mut c = Client::connect(&addr, None).await.unwrap();
    assert_eq!(c.hello["protocol"], catheter_wire::PROTOCOL);
    assert_eq!(c.hello["rig"]["kind"], "virtual");
    assert_eq!(c.hello["limits"]["max_step_deg"], 5.0);
    assert_eq!(c.hello["servo_speed_deg_s"], catheter_core::rig::RigParams::default().servo_speed_deg_s(), "the virtual rig states its twin's servo speed");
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
    assert_eq!(s["board_limit"], Value::Null, "{s}");
    assert_eq!(s["stopping"], false, "{s}");
    let a = c.state().await;
    let mut b = a.clone();
    for _ in 0..5 {
        b = c.state().await;
    }
    // Consecutive, in time (their period is the hub's, timed on the simulated clock).
    assert!(b["t_s"].as_f64().unwrap() > a["t_s"].as_f64().unwrap());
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
    assert_eq!(c.ask(json!({"op": "command", "seq": 6, "servo1": -42.5, "servo3": 3.0})).await["code"], "first_move");
    assert_eq!(parsed(&b), None, "nothing is written before the first move");
    assert_eq!(c.first_move().await, [-45.0, 135.0, 0.0]);
    until(&mut c, 5, "the first move reached the board", || !writes(&b).is_empty()).await;
    assert_eq!(writes(&b).len(), 1, "the first move is one write");
    assert!(near(parsed(&b).unwrap(), [-45.0, 135.0, 0.0]));
    // Within a step of the safe pose (-45, 0): applied at once, Servo2 = Servo1 + 180.
    let a = c.ask(json!({"op": "command", "seq": 7, "servo1": -42.5, "servo3": 3.0})).await;
    assert_eq!((a["op"].as_str(), a["seq"].as_u64()), (Some("ack"), Some(7)), "{a}");
    assert_eq!([a["servo1"].as_f64().unwrap(), a["servo2"].as_f64().unwrap(), a["servo3"].as_f64().unwrap()], [-42.5, 137.5, 3.0]);
    assert_eq!((a["clamped"].as_bool(), a["rate_limited"].as_bool(), a["written"].as_bool()), (Some(false), Some(false), Some(true)));
    until(&mut c, 5, "the command reached the board", || parsed(&b).is_some_and(|p| near(p, [-42.5, 137.5, 3.0]))).await;
    // The board itself holds each servo to 5 deg per 100 ms (Set Speed, 0.25 us per 10 ms).
    assert_eq!(b.app.virtual_rig.as_ref().unwrap().board.log.lock().unwrap().speeds, [Some(14), Some(14), Some(22)]);
    // Outside the ranges: clamped, and reached 5 deg per 100 ms.
    let a = c.ask(json!({"op": "command", "seq": 8, "servo1": 300.0, "servo3": -20.0})).await;
    assert_eq!((a["goal_servo1"].as_f64(), a["goal_servo3"].as_f64()), (Some(85.0), Some(0.0)), "{a}");
    assert_eq!((a["clamped"].as_bool(), a["rate_limited"].as_bool()), (Some(true), Some(true)));
    assert!(a["servo1"].as_f64().unwrap() <= -37.5 + 1e-9, "{a}");
    // Keep the controller alive while the rig moves towards the goal (how fast it may move
    // is timed on the simulated clock: bridge/tests/hub.rs).
    paced(&mut c, 12, |k| json!({"op": "command", "seq": 9 + k, "servo1": 300.0, "servo3": -20.0})).await;
    let w = writes(&b);
    for (i, (_, v)) in w.iter().enumerate() {
        assert!((v[1] - v[0] - 180.0).abs() < 0.05, "Servo2 follows Servo1: {v:?}");
        if let Some((_, next)) = w.get(i + 1) {
            assert!((next[0] - v[0]).abs() <= 5.05, "one step at a time: {v:?} then {next:?}");
        }
    }
    let last = w.last().unwrap().1[0];
    assert!(last > -42.5 + 5.0 * 9.0 && last < 85.0, "moved {last}");
    let s = c.state().await;
    assert_eq!(s["safety"], "armed");
    assert_eq!(s["last_seq"].as_u64(), Some(20));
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
    moved(&mut a).await;
    assert_eq!(b.ask(json!({"op": "first_move"})).await["code"], "not_controller");
    assert_eq!(a.ask(json!({"op": "command", "seq": 1, "servo1": -44, "servo3": 0})).await["op"], "ack");
    // The observer stops the rig; the stop latches for the controller until it arms.
    assert_eq!(b.ask(json!({"op": "estop"})).await["op"], "estopped");
    assert_eq!(a.ask(json!({"op": "command", "seq": 2, "servo1": -40, "servo3": 0})).await["code"], "estopped");
    let s = a.state_until(1.0, |s| s["safety"] == "estop").await;
    assert_eq!(a.states(7).await["targets_deg"], s["targets_deg"], "nothing moves in an e-stop");
    assert_eq!(a.ask(json!({"op": "arm"})).await["op"], "armed");
    assert_eq!(a.ask(json!({"op": "command", "seq": 3, "servo1": -40, "servo3": 0})).await["op"], "ack");
    // An e-stop in the middle of an approach: nothing more reaches the board.
    a.ask(json!({"op": "command", "seq": 4, "servo1": 60, "servo3": 80})).await;
    a.states(2).await;
    assert_eq!(b.ask(json!({"op": "estop"})).await["op"], "estopped");
    // What the hub wrote before the e-stop reaches the board within a state; nothing after.
    let n = writes(&bridge).len();
    a.states(1).await;
    let n1 = writes(&bridge).len();
    a.states(6).await;
    assert!(n1 <= n + 1 && writes(&bridge).len() == n1, "written after the e-stop: {:?}", &writes(&bridge)[n..]);
    assert!(writes(&bridge).last().unwrap().1[0] < 0.0, "stopped short of the goal");
    // When the controller leaves, another client may take control.
    a.close().await;
    b.state_until(2.0, |s| s["controller"] == false).await;
    let mut c = Client::connect(&addr, None).await.unwrap();
    assert_eq!(c.ask(json!({"op": "auth", "token": TOKEN, "role": "control"})).await["op"], "authed");
}

/// Command the rig away from the safe pose, then let `leave` end the controller; an observer
/// sees the hold, then the return to the safe pose under the rate limit.
async fn deadman(leave: impl FnOnce(Client) -> Option<Client>) {
    let (b, addr) = virtual_bridge().await;
    let mut obs = Client::authed(&addr, "observe").await;
    let mut c = Client::authed(&addr, "control").await;
    moved(&mut c).await;
    let steps = [-41.0, -37.0, -33.0];
    paced(&mut c, 3, |k| json!({"op": "command", "seq": k, "servo1": steps[k], "servo3": 4.0 * (k + 1) as f64})).await;
    let _kept = leave(c);
    // The hold (how long, on the simulated clock: bridge/tests/hub.rs), then the safe pose.
    let held = obs.state_until(2.0, |s| s["safety"] == "deadman-hold").await;
    // Where the rate limit had got to (-33 deg, unless the socket dropped on the way there).
    let at = held["targets_deg"][0].as_f64().unwrap();
    assert!((-37.0..=-33.0).contains(&at), "{held}");
    assert_eq!(obs.states(3).await["targets_deg"], held["targets_deg"], "it holds there");
    let n = writes(&b).len();
    let moving = obs.state_until(3.0, |s| s["safety"] == "safe-pose").await;
    assert_eq!(moving["goal_deg"], json!([-45.0, 0.0]));
    assert!(writes(&b).len() <= n + 1, "moved while holding: {:?}", &writes(&b)[n..]);
    let back = obs.state_until(4.0, |s| s["safety"] == "safe-pose" && s["targets_deg"][0].as_f64() == Some(-45.0)).await;
    assert_eq!(back["targets_deg"][2].as_f64(), Some(0.0));
    let w = writes(&b);
    let tail: Vec<f64> = w.iter().rev().take(4).map(|(_, v)| v[0]).collect();
    for p in tail.windows(2) {
        assert!((p[0] - p[1]).abs() <= 5.05, "steps back to the safe pose: {tail:?}");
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
    moved(&mut c).await;
    c.ask(json!({"op": "command", "seq": 1, "servo1": -44, "servo3": 1})).await;
    until(&mut c, 5, "the command reached the board", || parsed(&b).is_some_and(|p| near(p, [-44.0, 136.0, 1.0]))).await;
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

/// A board on a pty behind a symlink that tests can unplug and plug back.
struct Socket {
    link: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

impl Socket {
    fn new() -> Socket {
        let dir = tempfile::tempdir().unwrap();
        Socket { link: dir.path().join("maestro"), _dir: dir }
    }

    /// Plug in a virtual Maestro set up by `settings`.
    fn plug(&self, settings: MaestroSettings) -> (VirtualBoard, serialport::TTYPort) {
        let (master, slave) = serialport::TTYPort::pair().unwrap();
        let name = serialport::SerialPort::name(&slave).unwrap();
        let _ = std::fs::remove_file(&self.link);
        std::os::unix::fs::symlink(&name, &self.link).unwrap();
        (VirtualBoard::spawn(master, BoardKind::Maestro, Calibration::default(), settings), slave)
    }

    /// A bridge on it, with no tracker sending.
    async fn bridge(&self) -> bridge::Bridge {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let c = config(RigSpec::Board(BoardKind::Maestro, self.link.display().to_string()), TrackerSpec::Udp("127.0.0.1:0".parse().unwrap()));
        bridge::start(c, l).await.unwrap()
    }
}

#[tokio::test]
async fn a_board_that_vanishes_is_reported_and_reopened_when_it_returns() {
    let socket = Socket::new();
    let (board, slave) = socket.plug(MaestroSettings::widened());
    let b = socket.bridge().await;
    let addr = b.addr.to_string();
    let mut c = Client::authed(&addr, "control").await;
    let s = c.state_until(3.0, |s| s["board"] == "ok").await;
    // No tracker sends here: shown as missing, never made up.
    assert_eq!((s["tracker"].as_str(), s["tip"].is_null()), (Some("missing"), true), "{s}");
    assert_eq!(c.first_move().await, [-45.0, 135.0, 0.0]);
    c.ask(json!({"op": "command", "seq": 1, "servo1": -41, "servo3": 2})).await;
    until(&mut c, 5, "the command reached the board", || board.log.lock().unwrap().targets_deg.is_some_and(|t| near(t, [-41.0, 139.0, 2.0]))).await;
    // Unplugged.
    board.stop();
    drop(slave);
    drop(board);
    std::fs::remove_file(&socket.link).unwrap();
    let s = c.state_until(3.0, |s| s["board"] == "disconnected").await;
    assert!(s["board_problem"].as_str().is_some(), "{s}");
    assert_eq!(c.ask(json!({"op": "command", "seq": 2, "servo1": -40, "servo3": 2})).await["code"], "board_disconnected");
    // Plugged back in, reset (its channels off): reopened, and nothing written until the
    // first move, to the targets it last received, is confirmed.
    let (board, _slave) = socket.plug(MaestroSettings::widened());
    let s = c.state_until(3.0, |s| s["board"] == "ok" && s["first_move"].is_object()).await;
    assert_eq!(s["first_move"]["from"], "last-written", "{s}");
    assert_eq!(s["actual_deg"], json!([null, null, null]), "a channel that is off has no position: {s}");
    assert_eq!(s["targets_deg"], Value::Null, "the reset board holds nothing: {s}");
    assert_eq!(c.ask(json!({"op": "command", "seq": 3, "servo1": -40, "servo3": 2})).await["code"], "first_move");
    c.states(2).await;
    assert_eq!(board.log.lock().unwrap().targets_deg, None, "nothing written before the first move");
    assert!(board.log.lock().unwrap().speeds.iter().all(|v| v.is_some()), "the speed limits are set at the open");
    let to = c.first_move().await;
    assert!(near(to, [-41.0, 139.0, 2.0]), "{to:?}");
    until(&mut c, 5, "the first move reached the board", || board.log.lock().unwrap().targets_deg.is_some_and(|t| near(t, [-41.0, 139.0, 2.0]))).await;
    assert_eq!(c.ask(json!({"op": "command", "seq": 4, "servo1": -40, "servo3": 2})).await["op"], "ack");
    assert!(c.ask(json!({"op": "stats"})).await["board_reopened"].as_u64() >= Some(1));
    // A board that kept its power (its channels on) is taken from what it reports: no first
    // move, and the rate limit from there.
    board.stop();
    drop(board);
    std::fs::remove_file(&socket.link).unwrap();
    c.state_until(3.0, |s| s["board"] == "disconnected").await;
    let (board, _slave) = socket.plug(MaestroSettings { on_at_deg: Some([-40.0, 140.0, 2.0]), ..MaestroSettings::widened() });
    // The bridge writes back what the board reports (stopping any move it was making).
    let s = c.state_until(3.0, |s| s["board"] == "ok" && s["targets_deg"].is_array()).await;
    assert_eq!(s["first_move"], Value::Null, "{s}");
    let base = s["targets_deg"][0].as_f64().unwrap();
    assert!((base + 40.0).abs() < 0.05, "{s}");
    let a = c.ask(json!({"op": "command", "seq": 5, "servo1": -20, "servo3": 2})).await;
    assert_eq!(a["op"], "ack", "{a}");
    let t1 = a["servo1"].as_f64().unwrap();
    assert!((t1 - base - 5.0).abs() < 0.05, "5 deg from where the board is: {a}");
    // (The rate limit's next steps follow: the step is among what the board parsed.)
    until(&mut c, 5, "the step reached the board", || board.log.lock().unwrap().writes.iter().any(|(_, t)| near(*t, [t1, t1 + 180.0, 2.0]))).await;
}

#[tokio::test]
async fn an_ascii_board_gets_its_lines_and_reports_back() {
    let (master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    let board = VirtualBoard::spawn(master, BoardKind::Ascii, Calibration::default(), MaestroSettings::widened());
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(config(RigSpec::Board(BoardKind::Ascii, name), TrackerSpec::Udp("127.0.0.1:0".parse().unwrap())), l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    let s = c.state_until(3.0, |s| s["board"] == "ok").await;
    // `R`: nothing written yet, so no positions, and a first move to confirm.
    assert_eq!(s["actual_deg"], json!([null, null, null]), "{s}");
    assert_eq!(c.first_move().await, [-45.0, 135.0, 0.0]);
    c.ask(json!({"op": "command", "seq": 1, "servo1": -43.25, "servo3": 1.5})).await;
    let s = c.state_until(2.0, |s| s["actual_deg"][0].as_f64() == Some(-43.25)).await;
    assert_eq!(s["actual_deg"], json!([-43.25, 136.75, 1.5]));
    assert_eq!(board.log.lock().unwrap().targets_deg, Some([-43.25, 136.75, 1.5]));
}

/// A scripted ASCII board that answers every line one line late: a poll's `R` comes after the
/// next line was sent, so the answer to the poll before the first move arrives after that move
/// was written. A late `R` is not a reset: the command after the first move still reaches it.
/// A real reset later (the board answers `R` again) is still seen, and asks for a first move.
#[tokio::test]
async fn a_late_ready_from_a_poll_before_the_first_move_is_not_a_reset() {
    use std::io::{Read, Write};
    let (mut master, slave) = serialport::TTYPort::pair().unwrap();
    let name = serialport::SerialPort::name(&slave).unwrap();
    let targets = std::sync::Arc::new(std::sync::Mutex::new(None::<[f64; 3]>));
    let seen = targets.clone();
    let reset = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reset_board = reset.clone();
    std::thread::spawn(move || {
        let (mut line, mut pending, mut written) = (Vec::new(), None::<String>, None::<String>);
        let mut buf = [0u8; 256];
        loop {
            let n = match master.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(_) => return,
            };
            for &b in &buf[..n] {
                if b != b'\n' {
                    line.push(b);
                    continue;
                }
                let l = String::from_utf8_lossy(&line).trim().to_string();
                line.clear();
                if reset_board.swap(false, std::sync::atomic::Ordering::SeqCst) {
                    // Power lost and back: nothing attached, nothing written.
                    written = None;
                }
                if let Some(t) = l.strip_prefix("T ") {
                    let v: Vec<f64> = t.split_whitespace().map(|x| x.parse().unwrap()).collect();
                    *seen.lock().unwrap() = Some([v[0], v[1], v[2]]);
                    written = Some(format!("A {t}\n"));
                }
                // This line's answer is held until the next line; the last one's goes now.
                let answer = written.clone().unwrap_or_else(|| "R\n".to_string());
                if let Some(late) = pending.replace(answer) {
                    if master.write_all(late.as_bytes()).is_err() {
                        return;
                    }
                }
            }
        }
    });
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(config(RigSpec::Board(BoardKind::Ascii, name), TrackerSpec::Udp("127.0.0.1:0".parse().unwrap())), l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    c.state_until(3.0, |s| s["board"] == "ok").await;
    assert_eq!(c.first_move().await, [-45.0, 135.0, 0.0]);
    // The late `R` answering the last poll before the move arrives now; then the move's `A`.
    c.state_until(2.0, |s| s["actual_deg"][0].as_f64() == Some(-45.0)).await;
    let r = c.ask(json!({"op": "command", "seq": 1, "servo1": -43.25, "servo3": 1.5})).await;
    assert_eq!(r["op"], "ack", "{r}");
    let s = c.state_until(2.0, |s| s["actual_deg"][0].as_f64() == Some(-43.25)).await;
    assert_eq!((s["actual_deg"].clone(), s["first_move"].clone()), (json!([-43.25, 136.75, 1.5]), Value::Null), "{s}");
    assert_eq!(*targets.lock().unwrap(), Some([-43.25, 136.75, 1.5]));
    reset.store(true, std::sync::atomic::Ordering::SeqCst);
    let s = c.state_until(3.0, |s| s["first_move"].is_object()).await;
    assert_eq!(s["targets_deg"], Value::Null, "{s}");
}

#[tokio::test]
async fn positions_are_unknown_until_the_first_move_and_it_goes_where_the_last_run_left_the_servos() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("bridge-state.json");
    bridge::last_targets::save(&state, [-20.0, 160.0, 30.0], "an earlier run").unwrap();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let cfg = Config { state_file: Some(state.clone()), record: Some(dir.path().join("rec")), ..config(RigSpec::Virtual, TrackerSpec::Virtual) };
    let b = bridge::start(cfg, l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    let s = ready(&mut c).await;
    // A Maestro reports 0 for a channel that is off: no position, not -255.6 deg.
    assert_eq!(s["actual_deg"], json!([null, null, null]), "{s}");
    assert_eq!(s["targets_deg"], Value::Null, "{s}");
    assert_eq!(s["first_move"], json!({"targets_deg": [-20.0, 160.0, 30.0], "from": "last-written"}), "{s}");
    assert_eq!(c.ask(json!({"op": "arm"})).await["code"], "first_move");
    assert_eq!(c.ask(json!({"op": "command", "seq": 1, "servo1": -44, "servo3": 0})).await["code"], "first_move");
    // Nothing is recorded while nothing is written.
    assert_eq!(c.states(4).await["recording"]["rows"].as_u64(), Some(0));
    assert!(writes(&b).is_empty());
    let to = c.first_move().await;
    assert_eq!(to, [-20.0, 160.0, 30.0]);
    let s = c.state_until(1.0, |s| s["actual_deg"][0].is_number()).await;
    let actual: Vec<f64> = (0..3).map(|i| s["actual_deg"][i].as_f64().unwrap()).collect();
    assert!(near([actual[0], actual[1], actual[2]], [-20.0, 160.0, 30.0]), "the first target is reached at once: {s}");
    assert!(near(writes(&b)[0].1, [-20.0, 160.0, 30.0]));
    // The last targets are kept for the next run.
    paced(&mut c, 5, |k| json!({"op": "command", "seq": 2 + k, "servo1": -20.0 - 2.0 * k as f64, "servo3": 30.0})).await;
    until(&mut c, 10, "the state file holds the last targets", || bridge::last_targets::load(&state).unwrap() == Some([-28.0, 152.0, 30.0])).await;
    // With --first-move auto the bridge makes it without asking.
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(Config { first_move_auto: true, ..config(RigSpec::Virtual, TrackerSpec::Virtual) }, l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "observe").await;
    let s = c.state_until(3.0, |s| s["targets_deg"].is_array()).await;
    assert_eq!((s["targets_deg"].clone(), s["first_move"].clone()), (json!([-45.0, 135.0, 0.0]), Value::Null), "{s}");
}

#[tokio::test]
async fn a_board_at_its_factory_limits_is_reported_holding_the_servos_short() {
    for (settings, short) in [(MaestroSettings::factory(), true), (MaestroSettings::widened(), false)] {
        let socket = Socket::new();
        let (board, _slave) = socket.plug(settings);
        let b = socket.bridge().await;
        let mut c = Client::authed(&b.addr.to_string(), "control").await;
        c.state_until(3.0, |s| s["board"] == "ok").await;
        // The default calibration needs more than 992-2000 us: the bridge says so at the start.
        let outside = c.hello["outside_factory_limits"].as_array().unwrap().len();
        assert_eq!(outside, 3, "{}", c.hello);
        c.first_move().await;
        // Hold -120, 80 until the rate-limited move has ended (75 deg at 5 deg per 100 ms).
        paced(&mut c, 25, |k| json!({"op": "command", "seq": k, "servo1": -120.0, "servo3": 80.0})).await;
        let s = c.state_until(2.0, |s| s["targets_deg"][0].as_f64().is_some_and(|v| (v + 120.0).abs() < 1e-9)).await;
        assert_eq!(s["targets_deg"], json!([-120.0, 60.0, 80.0]));
        let s = c.state_until(2.0, |s| if short { s["board_limit"].as_array().is_some_and(|l| l.len() == 3) } else { s["board_limit"].is_null() }).await;
        if short {
            // 992 us on Servo1 and Servo2, 2000 us on Servo3: each servo, with its channel.
            let l = s["board_limit"].as_array().unwrap();
            let got: Vec<(u64, u64, f64)> =
                l.iter().map(|b| (b["servo"].as_u64().unwrap(), b["channel"].as_u64().unwrap(), b["actual_deg"].as_f64().unwrap())).collect();
            assert_eq!(got.len(), 3, "{s}");
            for ((servo, channel, actual), want) in got.into_iter().zip([-116.3, 63.7, 45.0]) {
                assert_eq!(channel + 1, servo);
                assert!((actual - want).abs() < 0.1, "servo{servo} held at {actual}, not {want}: {s}");
            }
        } else {
            assert!((s["actual_deg"][2].as_f64().unwrap() - 80.0).abs() < 0.1, "{s}");
        }
        drop(board);
    }
}

/// Slews of 40 deg at 10 Hz and the deadman's way back, recorded: every row holds targets the
/// board was sent, and every command counts once. (Which targets a row holds against when its
/// tip was seen, at every phase, rate and delay, is the simulated clock's: bridge/tests/sim.rs.)
#[tokio::test]
async fn recorded_rows_hold_targets_that_reached_the_board() {
    let dir = tempfile::tempdir().unwrap();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let b = bridge::start(Config { record: Some(dir.path().to_path_buf()), ..config(RigSpec::Virtual, TrackerSpec::Virtual) }, l).await.unwrap();
    let mut c = Client::authed(&b.addr.to_string(), "control").await;
    moved(&mut c).await;
    let file = c.ask(json!({"op": "record", "on": true})).await["file"].as_str().unwrap().to_string();
    let mut sent = 0u64;
    for k in 0..50u32 {
        c.state().await;
        let goal = if (k / 10) % 2 == 0 { -5.0 } else { -45.0 };
        let a = c.ask(json!({"op": "command", "seq": k, "servo1": goal, "servo3": 10.0})).await;
        assert_eq!(a["op"], "ack", "{a}");
        sent += 1;
        if a["written"] == false && a["rate_limited"] == true {
            assert!(a["next_step_in_s"].as_f64().is_some_and(|t| (0.0..=0.1).contains(&t)), "{a}");
        }
    }
    c.state_until(4.0, |s| s["safety"] == "safe-pose" && s["targets_deg"] == json!([-45.0, 135.0, 0.0])).await;
    c.states(3).await;
    let stats = c.ask(json!({"op": "stats"})).await;
    c.ask(json!({"op": "record", "on": false})).await;
    // Every accepted command counts, whether it wrote at once or not.
    assert_eq!(stats["commands"].as_u64(), Some(sent), "{stats}");
    assert!(stats["commands_written_at_once"].as_u64().unwrap() <= sent, "{stats}");
    assert!(stats["writes"].as_u64().unwrap() > 20, "{stats}");
    // The file closes once its last rows are confirmed (within half a second).
    c.states(7).await;
    let text = std::fs::read_to_string(&file).unwrap();
    let log = catheter_core::log::TrialLog::parse(&file, &text).unwrap();
    let w = writes(&b);
    for r in &log.samples {
        let row = [r.servo1_deg, r.servo2_deg, r.servo3_deg];
        assert!(w.iter().any(|(_, v)| near(*v, row)), "a row at {:.3} s holds {row:?}, which the board was never sent", r.t_s);
    }
    assert!(log.samples.len() >= 40, "{} rows of about 60 periods:\n{text}", log.samples.len());
}

#[tokio::test]
async fn a_recording_is_a_valid_trial_log_after_the_bridge_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = BridgeProcess::start(&["--rig", "virtual", "--record", dir.path().to_str().unwrap()]);
    let mut c = Client::authed(&p.addr, "control").await;
    moved(&mut c).await;
    paced(&mut c, 25, |k| json!({"op": "command", "seq": k, "servo1": -45.0 + 2.0 * (k % 10) as f64, "servo3": k as f64})).await;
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

/// Send `sig` to the bridge.
fn signal(p: &BridgeProcess, sig: &str) {
    let ok = std::process::Command::new("kill").args([sig, &p.pid().to_string()]).status().unwrap().success();
    assert!(ok, "kill {sig}");
}

/// A bridge process with a controller that has moved the rig to (-25, 20) and an observer.
async fn away_from_the_safe_pose(dir: &std::path::Path) -> (BridgeProcess, Client, Client) {
    let state = dir.join("state.json");
    let p = BridgeProcess::start(&["--rig", "virtual", "--record", dir.join("rec").to_str().unwrap(), "--state-file", state.to_str().unwrap()]);
    let obs = Client::authed(&p.addr, "observe").await;
    let mut c = Client::authed(&p.addr, "control").await;
    moved(&mut c).await;
    paced(&mut c, 8, |k| json!({"op": "command", "seq": k, "servo1": -25.0, "servo3": 20.0})).await;
    (p, c, obs)
}

#[tokio::test]
async fn a_signal_takes_the_rig_to_the_safe_pose_under_the_rate_limit_then_exits() {
    let dir = tempfile::tempdir().unwrap();
    let (mut p, mut c, mut obs) = away_from_the_safe_pose(dir.path()).await;
    let s = obs.state_until(1.0, |s| s["targets_deg"][0].as_f64() == Some(-25.0)).await;
    assert_eq!(s["targets_deg"], json!([-25.0, 155.0, 20.0]));
    signal(&p, "-TERM");
    let first = obs.state_until(1.0, |s| s["stopping"] == true).await;
    assert_eq!(first["goal_deg"], json!([-45.0, 0.0]), "{first}");
    assert_eq!(c.ask(json!({"op": "command", "seq": 99, "servo1": 0, "servo3": 0})).await["code"], "stopping");
    // States until the bridge closes: every step under the rate limit.
    let mut seen = vec![first];
    while let Some(v) = obs.next_or_closed().await {
        if v["op"] == "state" {
            seen.push(v);
        }
    }
    let t1: Vec<(f64, f64)> = seen.iter().filter_map(|s| Some((s["t_s"].as_f64()?, s["targets_deg"][0].as_f64()?))).collect();
    for w in t1.windows(2) {
        // Within dt, at most one step per 100 ms window, and one more at its edge.
        let steps = (w[1].0 - w[0].0) / 0.1 + 1.0;
        assert!((w[1].1 - w[0].1).abs() <= 5.0 * steps + 1e-9, "too fast for the rate limit: {t1:?}");
    }
    let t1: Vec<f64> = t1.into_iter().map(|(_, v)| v).collect();
    assert_eq!(t1.last().copied(), Some(-45.0), "{t1:?}");
    assert_eq!(p.exit_code(), 0, "a clean stop exits 0");
    // The recording is closed with the way back in it; the state file says the safe pose.
    let rec: Vec<_> = std::fs::read_dir(dir.path().join("rec")).unwrap().map(|e| e.unwrap().path()).collect();
    let text = std::fs::read_to_string(&rec[0]).unwrap();
    let log = catheter_core::log::TrialLog::parse("rec.csv", &text).unwrap();
    assert_eq!(log.samples.last().map(|r| (r.servo1_deg, r.servo3_deg)), Some((-45.0, 0.0)), "{text}");
    assert_eq!(bridge::last_targets::load(&dir.path().join("state.json")).unwrap(), Some([-45.0, 135.0, 0.0]));
}

#[tokio::test]
async fn a_second_signal_exits_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let (mut p, _c, mut obs) = away_from_the_safe_pose(dir.path()).await;
    signal(&p, "-INT");
    obs.state_until(1.0, |s| s["stopping"] == true).await;
    signal(&p, "-INT");
    // 130, not the clean stop's 0: it did not wait to park.
    assert_eq!(p.exit_code(), 130, "a second signal exits at once, with 130");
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
    moved(&mut c).await;
    paced(&mut c, 8, |k| json!({"op": "command", "seq": k, "servo1": -45.0 + k as f64, "servo3": 0.0})).await;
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

#[tokio::test]
async fn a_virtual_rig_of_another_geometry_shows_its_own_tip() {
    use catheter_core::rig::{effects::Effects, geometry::RigGeometry, Twin};
    let other = RigGeometry::read(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../rigs/long-soft.json"))).unwrap();
    let mut tips = Vec::new();
    for geometry in [RigGeometry::default(), other] {
        // Where that rig's twin rests at the safe pose, as the camera sees it without error.
        let want = *Twin::new(geometry.params().and_effects(&Effects::nominal()), 1).shape_mm().last().unwrap();
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let b = bridge::start(Config { geometry, ..config(RigSpec::Virtual, TrackerSpec::Virtual) }, l).await.unwrap();
        let mut c = Client::connect(&b.addr.to_string(), None).await.unwrap();
        assert_eq!(c.ask(json!({"op": "auth", "token": TOKEN, "role": "control"})).await["op"], "authed");
        let s = ready(&mut c).await;
        let tip = [s["tip"]["x_mm"].as_f64().unwrap(), s["tip"]["y_mm"].as_f64().unwrap()];
        assert!((tip[0] - want[0]).hypot(tip[1] - want[1]) < 0.3, "the tracker says {tip:?}, the twin rests at {want:?}");
        tips.push(tip);
    }
    assert!((tips[0][1] - tips[1][1]).abs() > 5.0, "the two rigs' tips: {tips:?}");
}
