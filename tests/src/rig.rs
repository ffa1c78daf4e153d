//! What the bridge's tests share: the bridge in-process or as its own process, and a
//! websocket client that speaks its protocol.

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// The token the tests start bridges with.
pub const TOKEN: &str = "test-token";

/// An in-process bridge's configuration: [`TOKEN`], one other allowed origin
/// (`http://lab.example:8080`), no recording, the default limits, the first move asked for.
pub fn config(rig: bridge::RigSpec, tracker: bridge::TrackerSpec) -> bridge::Config {
    bridge::Config {
        rig,
        calibration: bridge::board::Calibration::default(),
        tracker,
        camera_calibration: None,
        token: TOKEN.into(),
        record: None,
        allow_origins: vec!["http://lab.example:8080".into()],
        limits: bridge::safety::default_limits(),
        www: None,
        effects: catheter_core::rig::effects::Effects::nominal(),
        geometry: Default::default(),
        seed: 1,
        virtual_maestro: bridge::virtual_rig::MaestroSettings::widened(),
        state_file: None,
        first_move_auto: false,
        models: None,
        servo_speed_deg_s: None,
    }
}

/// A bridge in-process on a Maestro emulated on a pty in `dir` with no twin behind it (the
/// first move made at once), its tracker on a UDP address the test feeds (returned), and the
/// board (keep it alive).
pub async fn bridge_on_a_bare_maestro(dir: &std::path::Path) -> (bridge::Bridge, bridge::virtual_rig::VirtualBoard, std::net::SocketAddr) {
    use bridge::board::{BoardKind, Calibration};
    let link = dir.join("maestro");
    let (master, slave) = serialport::TTYPort::pair().expect("a pty");
    std::os::unix::fs::symlink(serialport::SerialPort::name(&slave).expect("its name"), &link).expect("a link to it");
    let board = bridge::virtual_rig::VirtualBoard::spawn(master, BoardKind::Maestro, Calibration::default(), bridge::virtual_rig::MaestroSettings::widened());
    // The bridge binds the tracker's socket on a port the system picks, and says which: a port
    // found free here and bound again there could be taken in between by a test beside it.
    let any: std::net::SocketAddr = "127.0.0.1:0".parse().expect("an address");
    let cfg = bridge::Config {
        first_move_auto: true,
        ..config(bridge::RigSpec::Board(BoardKind::Maestro, link.display().to_string()), bridge::TrackerSpec::Udp(any))
    };
    let b = bridge::start(cfg, tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("a free port")).await.expect("the bridge starts");
    let tracker = b.tracker_addr;
    (b, board, tracker)
}

/// The built `bridge` binary, next to this test's executable (`cargo build -p bridge` makes
/// it; `cargo xtask test` does that first).
pub fn bridge_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target/<profile>");
    let bin = dir.join("bridge");
    assert!(bin.is_file(), "{} is missing: run `cargo build -p bridge` first (cargo xtask test does)", bin.display());
    bin
}

/// The built `catheter` binary, next to this test's executable (the native suite builds it).
pub fn catheter_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's path");
    let bin = exe.parent().and_then(|d| d.parent()).expect("target/<profile>").join("catheter");
    assert!(bin.is_file(), "{} is missing: run `cargo build -p lab` first (cargo xtask test does)", bin.display());
    bin
}

/// A bridge in its own process, killed on drop.
pub struct BridgeProcess {
    /// The process.
    pub child: Child,
    /// `127.0.0.1:PORT`.
    pub addr: String,
    /// What it printed.
    pub printed: Vec<String>,
}

impl BridgeProcess {
    /// Start `bridge --listen 127.0.0.1:0 --token TOKEN <args>` and wait for its URL.
    pub fn start(args: &[&str]) -> BridgeProcess {
        let mut child = Command::new(bridge_binary())
            .args(["--listen", "127.0.0.1:0", "--token", TOKEN])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("the bridge starts");
        let mut lines = std::io::BufReader::new(child.stdout.take().expect("stdout")).lines();
        let mut printed = Vec::new();
        let addr = loop {
            let l = lines.next().expect("the bridge printed its URL").expect("a line");
            printed.push(l.clone());
            if let Some(rest) = l.strip_prefix("bridge: open http://") {
                break rest.split('/').next().expect("an address").to_string();
            }
        };
        // Keep reading its stdout so it never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        BridgeProcess { child, addr, printed }
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The process's user + system CPU time so far, s (Linux `/proc`).
    pub fn cpu_s(&self) -> f64 {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid())).expect("/proc/PID/stat");
        let after = &stat[stat.rfind(')').expect("a comm field") + 2..];
        let f: Vec<&str> = after.split_whitespace().collect();
        let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
        // USER_HZ is 100 on Linux.
        ticks / 100.0
    }
}

impl BridgeProcess {
    /// Wait for the process to exit; its exit code (-1 if a minute's hang guard killed it).
    pub fn exit_code(&mut self) -> i32 {
        let (done, wait) = std::sync::mpsc::channel::<()>();
        let pid = self.pid().to_string();
        let guard = std::thread::spawn(move || {
            if wait.recv_timeout(Duration::from_secs(60)).is_err() {
                let _ = Command::new("kill").args(["-9", &pid]).status();
            }
        });
        let code = self.child.wait().expect("the exit status").code().unwrap_or(-1);
        let _ = done.send(());
        let _ = guard.join();
        code
    }
}

impl Drop for BridgeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A websocket client of the bridge.
pub struct Client {
    ws: Ws,
    /// The bridge's `hello`.
    pub hello: Value,
}

/// Why a connection failed: the HTTP status of a refused handshake, if that.
pub fn refused_status(e: &tokio_tungstenite::tungstenite::Error) -> Option<u16> {
    match e {
        tokio_tungstenite::tungstenite::Error::Http(r) => Some(r.status().as_u16()),
        _ => None,
    }
}

impl Client {
    /// Connect to `ws://addr/ws` (with this Origin header, if any) and read the `hello`.
    pub async fn connect(addr: &str, origin: Option<&str>) -> Result<Client, tokio_tungstenite::tungstenite::Error> {
        let mut req = format!("ws://{addr}/ws").into_client_request()?;
        if let Some(o) = origin {
            req.headers_mut().insert("Origin", o.parse().expect("a header value"));
        }
        let (ws, _) = tokio_tungstenite::connect_async(req).await?;
        let mut c = Client { ws, hello: Value::Null };
        c.hello = c.next().await.expect("a hello");
        assert_eq!(c.hello["op"], "hello", "{}", c.hello);
        Ok(c)
    }

    /// Connect and authenticate with `role`; panics unless `authed`.
    pub async fn authed(addr: &str, role: &str) -> Client {
        let mut c = Client::connect(addr, None).await.expect("connects");
        let r = c.ask(json!({"op": "auth", "token": TOKEN, "role": role})).await;
        assert_eq!(r["op"], "authed", "{r}");
        c
    }

    /// Send raw text.
    pub async fn send_text(&mut self, t: &str) {
        self.ws.send(Message::Text(t.to_string().into())).await.expect("sent");
    }

    /// Send a message.
    pub async fn send(&mut self, v: Value) {
        self.send_text(&v.to_string()).await;
    }

    /// The next message (within 5 s), `None` if the socket closed.
    pub async fn next(&mut self) -> Option<Value> {
        loop {
            // A hang guard, not a timing: states come ten times a second.
            let m = tokio::time::timeout(Duration::from_secs(30), self.ws.next()).await.expect("a message within 30 s (the bridge hung)")?;
            match m {
                Ok(Message::Text(t)) => return Some(serde_json::from_str(t.as_str()).expect("JSON from the bridge")),
                Ok(Message::Close(_)) | Err(_) => return None,
                Ok(_) => continue,
            }
        }
    }

    /// The next message, `None` once the socket has closed (within 5 s).
    pub async fn next_or_closed(&mut self) -> Option<Value> {
        self.next().await
    }

    /// Send raw text and wait for its reply (the streams skipped: states, recorded rows).
    pub async fn ask_text(&mut self, t: &str) -> Value {
        self.send_text(t).await;
        self.reply().await
    }

    /// The next message that is not of a stream (`state`, `rows`): a reply.
    pub async fn reply(&mut self) -> Value {
        loop {
            let v = self.next().await.expect("a reply before the socket closed");
            if v["op"] != "state" && v["op"] != "rows" {
                return v;
            }
        }
    }

    /// Send `v` and wait for its reply (the streams skipped: states, recorded rows).
    pub async fn ask(&mut self, v: Value) -> Value {
        self.send(v).await;
        self.reply().await
    }

    /// The next `state` message.
    pub async fn state(&mut self) -> Value {
        loop {
            let v = self.next().await.expect("a state before the socket closed");
            if v["op"] == "state" {
                return v;
            }
        }
    }

    /// States until `pred` holds, within `secs` of the bridge's own state stream (its frames
    /// counted, 10 a second: the test reads no clock), after those queued while the test was
    /// not reading (at most [`QUEUED_STATES`]); the one where it did.
    pub async fn state_until(&mut self, secs: f64, pred: impl Fn(&Value) -> bool) -> Value {
        let frames = (secs / catheter_wire::STATE_PERIOD_S).ceil() as usize + 2 + QUEUED_STATES;
        let mut last = Value::Null;
        for _ in 0..frames {
            let s = self.state().await;
            if pred(&s) {
                return s;
            }
            last = s;
        }
        panic!("no state of the next {frames} satisfied the test; last: {last}");
    }

    /// States until a run steps (within `secs` of states): with a controller connected and the
    /// bridge armed, the board's targets rested for most of the settle time ([`catheter_core::rig_loop::SETTLE_MS`], on
    /// the bridge's clock), then changed. A move to the start changes them every period; a
    /// controller's episode and a collection's trial both rest at their start first, and their
    /// first step that moves the targets ends the rest (a collection's second: its first command
    /// is its start). Rests without a controller or while not armed (before a first move, on
    /// hold) do not count. The state of that step.
    pub async fn until_a_run_steps(&mut self, secs: f64) -> Value {
        let rest_s = 0.9 * catheter_core::rig_loop::SETTLE_MS / 1000.0;
        let (mut held, mut since) = (Value::Null, f64::INFINITY);
        let frames = (secs / catheter_wire::STATE_PERIOD_S).ceil() as usize + QUEUED_STATES;
        for _ in 0..frames {
            let s = self.state().await;
            let t = s["t_s"].as_f64().expect("a state's t_s");
            if s["safety"] != "armed" || s["controller"] != true {
                (held, since) = (Value::Null, f64::INFINITY);
                continue;
            }
            if s["targets_deg"] != held {
                if !held.is_null() && t - since >= rest_s {
                    return s;
                }
                (held, since) = (s["targets_deg"].clone(), t);
            }
        }
        panic!("no run stepped within {frames} states");
    }

    /// Let `n` state frames go by; the last.
    pub async fn states(&mut self, n: usize) -> Value {
        let mut s = Value::Null;
        for _ in 0..n {
            s = self.state().await;
        }
        s
    }

    /// Wait until the board waits for its first move (within 5 s of states), confirm it, and return
    /// the targets it names (Servo1, Servo2, Servo3, deg).
    pub async fn first_move(&mut self) -> [f64; 3] {
        let s = self.state_until(5.0, |s| s["first_move"].is_object()).await;
        let t = &s["first_move"]["targets_deg"];
        let r = self.ask(json!({"op": "first_move"})).await;
        assert_eq!((r["op"].as_str(), r["moved"].as_bool()), (Some("first_moved"), Some(true)), "{r}");
        [0, 1, 2].map(|i| t[i].as_f64().expect("a first-move target"))
    }

    /// Close the socket.
    pub async fn close(mut self) {
        let _ = self.ws.close(None).await;
    }

    /// Drop the TCP connection without a close frame.
    pub fn drop_socket(self) {
        drop(self.ws);
    }
}

/// The most states a client that was not reading can find queued: the bridge's queue for it
/// and what the socket's buffers hold.
pub const QUEUED_STATES: usize = 200;
