//! The shell around the hub: axum over hyper (its websocket is tokio-tungstenite) serves the
//! page, the websocket and the recordings; one task owns the [`Hub`] and feeds it every input
//! with its time on the bridge's clock, ticks it every 10 ms and carries out what it returns
//! (the port's bytes to the board thread, messages to the clients, rows to the trial file).
//! Nothing here decides anything the hub could.
//!
//! - [`start`]: start-up: the tracker's socket, the rig (virtual or real), the board thread, the
//!   hub's task, the routes;
//! - [`ws`]: one task per websocket client;
//! - [`routes`]: the HTTP routes.

mod routes;
mod ws;

pub use routes::serve;

use crate::board::{self, BoardKind};
use crate::camera::{ViewSlot, Viewer};
use crate::config::{check_model_set, session_name, Config, RigSpec, TrackerSpec};
use crate::hub::link::{BoardOp, LinkConfig};
use crate::hub::{BoardEvent, ClientId, Hub, HubConfig, Out, RecordOp, Reply, TrackerEvent};
use crate::recorder::{first_free, RecordFile};
use crate::virtual_rig::{Eye, VirtualRig};
use axum::extract::ws::Utf8Bytes;
use catheter_wire::{self as wire, ServerMsg, MAX_MESSAGE_BYTES, PROTOCOL};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};

/// Messages queued for a client that reads slowly; beyond them its messages are dropped (the
/// hub never waits for a client).
pub const CLIENT_QUEUE_LEN: usize = 64;

/// An input for the hub's task, stamped with its time on the bridge's clock (s).
pub(crate) enum Event {
    /// A client connected: where its messages go, and where its number is to be sent.
    Connect { tx: mpsc::Sender<Utf8Bytes>, id: oneshot::Sender<ClientId> },
    /// A client's text message.
    Text(f64, ClientId, String),
    /// A client's binary message.
    Binary(f64, ClientId),
    /// A client went away.
    Disconnect(f64, ClientId),
    /// The port did something.
    Board(f64, BoardEvent),
    /// The tracker sent something.
    Tracker(f64, TrackerEvent),
    /// Stop; the outcome goes to the sender.
    Signal(f64, oneshot::Sender<String>),
}

/// The bridge's shared state (the routes' and the client tasks').
pub struct App {
    cfg: Config,
    origins: Vec<String>,
    events: mpsc::UnboundedSender<Event>,
    /// The camera's view for `/camera.mjpeg`, where the bridge tracks frames itself.
    view: Option<ViewSlot>,
    t0: Instant,
    /// The virtual rig, when there is one.
    pub virtual_rig: Option<VirtualRig>,
}

/// A running bridge.
pub struct Bridge {
    /// Its address.
    pub addr: SocketAddr,
    /// The tracker's UDP address.
    pub tracker_addr: SocketAddr,
    /// Its state.
    pub app: std::sync::Arc<App>,
}

impl App {
    /// The bridge's clock now, s.
    fn now_s(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }

    /// The bridge's clock at `t`, s (the state's `t_s`).
    pub fn clock_s(&self, t: Instant) -> f64 {
        t.saturating_duration_since(self.t0).as_secs_f64()
    }

    fn origin_allowed(&self, origin: &str) -> bool {
        self.origins.iter().any(|o| o.eq_ignore_ascii_case(origin))
    }

    /// Stop, as on a signal (see [`Hub::on_signal`]): what happened, for the user.
    pub async fn stop(&self) -> String {
        let (tx, rx) = oneshot::channel();
        if self.events.send(Event::Signal(self.now_s(), tx)).is_err() {
            return "the bridge had already stopped".into();
        }
        rx.await.unwrap_or_else(|_| "the bridge had already stopped".into())
    }
}

/// What the hub's task keeps besides the hub: the clients' queues, the trial file, the port's
/// queue, who waits for the stop.
struct Shell {
    clients: HashMap<ClientId, mpsc::Sender<Utf8Bytes>>,
    /// The trial files open, by number.
    record: HashMap<u32, RecordFile>,
    board: std::sync::mpsc::Sender<BoardOp>,
    stopped: Option<oneshot::Sender<String>>,
    /// The camera's view, until its first one is made (the virtual camera's or the bridge's own
    /// tracker's): the hub is told once.
    view: Option<ViewSlot>,
}

impl Shell {
    /// Carry out `out`; an error writing the recording goes back to the hub.
    fn apply(&mut self, hub: &mut Hub, out: Out) {
        for op in out.board {
            let _ = self.board.send(op);
        }
        // A state goes to every client: it is written out once.
        let mut state: Option<(u64, Utf8Bytes)> = None;
        for (id, reply) in out.send {
            let Some(tx) = self.clients.get(&id) else { continue };
            let text = match &reply {
                Reply::Msg(ServerMsg::State(s)) => match &state {
                    Some((seq, t)) if *seq == s.seq => t.clone(),
                    _ => state.insert((s.seq, Utf8Bytes::from(reply.to_json()))).1.clone(),
                },
                _ => Utf8Bytes::from(reply.to_json()),
            };
            // A client that does not read loses messages beyond its queue, not the hub's time.
            let _ = tx.try_send(text);
        }
        for id in out.close {
            self.clients.remove(&id);
        }
        for op in out.record {
            let (n, result) = match op {
                RecordOp::Open(n, path) => {
                    (n, RecordFile::create(&path).map(|f| drop(self.record.insert(n, f))).map_err(|e| format!("{}: {e}", path.display())))
                }
                RecordOp::Row(n, s) => match self.record.get_mut(&n) {
                    Some(f) => (n, f.row(&s).map_err(|e| format!("{}: {e}", f.path().display()))),
                    None => (n, Ok(())),
                },
                RecordOp::Close(n) => {
                    self.record.remove(&n);
                    (n, Ok(()))
                }
            };
            if let Err(e) = result {
                self.record.remove(&n);
                hub.on_record_error(n, e);
            }
        }
        if let Some(outcome) = out.stopped {
            if let Some(tx) = self.stopped.take() {
                let _ = tx.send(outcome);
            }
        }
    }
}

/// The hub's task: every input in the order it came, and a tick every 10 ms.
async fn run_hub(mut hub: Hub, mut shell: Shell, mut events: mpsc::UnboundedReceiver<Event>, t0: Instant) {
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let now = || t0.elapsed().as_secs_f64();
    loop {
        let out = tokio::select! {
            e = events.recv() => match e {
                None => return,
                Some(Event::Connect { tx, id }) => {
                    let (n, out) = hub.on_connect(now());
                    shell.clients.insert(n, tx);
                    let _ = id.send(n);
                    out
                }
                Some(Event::Text(t, id, text)) => hub.on_client(t, id, &text),
                Some(Event::Binary(t, id)) => hub.on_binary(t, id),
                Some(Event::Disconnect(t, id)) => {
                    shell.clients.remove(&id);
                    hub.on_disconnect(t, id)
                }
                Some(Event::Board(t, e)) => hub.on_board(t, e),
                Some(Event::Tracker(t, e)) => hub.on_sample(t, e),
                Some(Event::Signal(t, tx)) => {
                    shell.stopped = Some(tx);
                    hub.on_signal(t)
                }
            },
            _ = tick.tick() => {
                if shell.view.as_ref().is_some_and(|v| v.lock().unwrap().seq > 0) {
                    shell.view = None;
                    let _ = hub.on_sample(now(), TrackerEvent::View);
                }
                hub.tick(now())
            }
        };
        shell.apply(&mut hub, out);
    }
}

/// Start the bridge on `listener`: the tracker, the rig (virtual or real), the board thread,
/// the hub; serve until the runtime ends.
pub async fn start(cfg: Config, listener: tokio::net::TcpListener) -> Result<Bridge, String> {
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let models_hash = cfg.models.as_deref().map(check_model_set).transpose()?;
    let tracker_bind = tracker_bind(&cfg)?;
    let view = matches!(cfg.tracker, TrackerSpec::Camera(_) | TrackerSpec::VirtualCamera).then(ViewSlot::default);
    let udp = tokio::net::UdpSocket::bind(tracker_bind).await.map_err(|e| format!("tracker: cannot listen on udp:{tracker_bind}: {e}"))?;
    let tracker_addr = udp.local_addr().map_err(|e| e.to_string())?;
    let (virtual_rig, kind, path) = match &cfg.rig {
        RigSpec::Virtual => {
            let v = start_virtual_rig(&cfg, tracker_addr, view.as_ref())?;
            let p = v.port_path.clone();
            (Some(v), BoardKind::Maestro, p)
        }
        RigSpec::Board(k, p) => (None, k.clone(), p.clone()),
    };
    let t0 = Instant::now();
    let (events, events_rx) = mpsc::unbounded_channel();
    let clock = move || t0.elapsed().as_secs_f64();
    let tx = events.clone();
    tokio::spawn(crate::tracker::listen(udp, clock, move |t, r| {
        let e = match r {
            crate::tracker::Received::Sample(s) => TrackerEvent::Sample(s),
            crate::tracker::Received::Rejected => TrackerEvent::Rejected,
        };
        tx.send(Event::Tracker(t, e)).is_ok()
    }));
    if let (TrackerSpec::Camera(spec), Some(cal), Some(view)) = (&cfg.tracker, &cfg.camera_calibration, &view) {
        let tx = events.clone();
        let to = move |e: TrackerEvent| tx.send(Event::Tracker(clock(), e)).is_ok();
        crate::camera::spawn(spec.clone(), cal.clone(), to, view).map_err(|e| format!("the camera tracker: {e}"))?;
    }
    let last_sent_deg = match &cfg.state_file {
        Some(f) => crate::last_targets::load(f)?,
        None => None,
    };
    let (board_tx, board_rx) = std::sync::mpsc::channel();
    let tx = events.clone();
    let pump = board::Pump { path: path.clone(), state_file: cfg.state_file.clone() };
    std::thread::spawn(move || pump.run(board_rx, |e| tx.send(Event::Board(clock(), e)).is_ok()));
    let session = session_name();
    let hub = Hub::new(HubConfig {
        limits: cfg.limits.clone(),
        link: LinkConfig { kind: kind.clone(), cal: cfg.calibration.clone(), poll_s: 0.1, max_deg_per_s: cfg.limits.max_step_deg / cfg.limits.window_s, path },
        token: cfg.token.clone(),
        record_dir: cfg.record.clone(),
        first_trial: cfg.record.as_deref().map_or(1, |d| first_free(d, &session)),
        session: session.clone(),
        first_move_auto: cfg.first_move_auto,
        last_sent_deg,
        hello: hello(&cfg, &kind, session, models_hash),
        stop_timeout_s: 60.0,
    });
    let shell = Shell { clients: HashMap::new(), record: HashMap::new(), board: board_tx, stopped: None, view: view.clone() };
    tokio::spawn(run_hub(hub, shell, events_rx, t0));
    let mut origins = vec![format!("http://{addr}")];
    if addr.ip().is_loopback() {
        origins.push(format!("http://localhost:{}", addr.port()));
    }
    origins.extend(cfg.allow_origins.iter().map(|o| o.trim_end_matches('/').to_string()));
    let app = std::sync::Arc::new(App { cfg, origins, events, view, t0, virtual_rig });
    let router = routes::router(app.clone());
    tokio::spawn(async move {
        let _ = axum::serve(listener, router).await;
    });
    Ok(Bridge { addr, tracker_addr, app })
}

/// Where the tracker's socket listens, or why the tracker and the rig do not go together.
fn tracker_bind(cfg: &Config) -> Result<SocketAddr, String> {
    match (&cfg.tracker, &cfg.camera_calibration) {
        (TrackerSpec::Camera(s), None) => return Err(format!("--tracker {s} needs --camera-calibration FILE (tracker calibrate writes one)")),
        (TrackerSpec::Virtual | TrackerSpec::Udp(_), Some(_)) => {
            return Err(format!("--camera-calibration is for --tracker camera:DEVICE, frames:DIR, mjpeg:FILE or virtual-camera, not {}", cfg.tracker))
        }
        _ => {}
    }
    match (&cfg.tracker, &cfg.rig) {
        (TrackerSpec::Udp(a), _) => Ok(*a),
        (TrackerSpec::Virtual | TrackerSpec::VirtualCamera, RigSpec::Virtual) => Ok("127.0.0.1:0".parse().expect("an address")),
        (TrackerSpec::Virtual | TrackerSpec::VirtualCamera, RigSpec::Board(..)) => {
            Err("--tracker virtual and virtual-camera need --rig virtual; a real rig's tracker is udp:ADDR:PORT or camera:DEVICE".into())
        }
        // The port stays open for a tracker of the lab's own beside the camera.
        (TrackerSpec::Camera(_), _) => Ok("127.0.0.1:0".parse().expect("an address")),
    }
}

/// The twin behind a virtual Maestro, its tracker sending to `tracker_addr`.
fn start_virtual_rig(cfg: &Config, tracker_addr: SocketAddr, view: Option<&ViewSlot>) -> Result<VirtualRig, String> {
    let to = if tracker_addr.ip().is_unspecified() { SocketAddr::from(([127, 0, 0, 1], tracker_addr.port())) } else { tracker_addr };
    let eye = match view {
        Some(v) if cfg.tracker == TrackerSpec::VirtualCamera => {
            Eye::Camera { viewer: Viewer::new(v), calibration: cfg.camera_calibration.clone().map(Box::new) }
        }
        _ if matches!(cfg.tracker, TrackerSpec::Camera(_)) => Eye::Blind,
        _ => Eye::Direct,
    };
    VirtualRig::start(cfg.calibration.clone(), cfg.virtual_maestro.clone(), cfg.geometry.params().and_effects(&cfg.effects), cfg.seed, to, eye)
        .map_err(|e| format!("the virtual rig: {e}"))
}

/// The `hello` every client gets first.
fn hello(cfg: &Config, kind: &BoardKind, session: String, models: Option<String>) -> wire::Hello {
    let rig = match &cfg.rig {
        RigSpec::Virtual => wire::Rig::Virtual { board: "maestro".into(), effects: cfg.effects.compact() },
        RigSpec::Board(BoardKind::Maestro, p) => wire::Rig::Maestro { port: p.clone() },
        RigSpec::Board(BoardKind::Ascii, p) => wire::Rig::Ascii { port: p.clone() },
    };
    wire::Hello {
        protocol: PROTOCOL,
        rig,
        tracker: cfg.tracker.to_string(),
        limits: cfg.limits.clone(),
        session,
        recording: cfg.record.is_some(),
        max_message_bytes: MAX_MESSAGE_BYTES,
        state_period_s: wire::STATE_PERIOD_S,
        first_move: if cfg.first_move_auto { wire::FirstMovePolicy::Auto } else { wire::FirstMovePolicy::Ask },
        models,
        servo_speed_deg_s: cfg.servo_speed_deg_s.or_else(|| (cfg.rig == RigSpec::Virtual).then(|| cfg.geometry.params().servo_speed_deg_s())),
        pulse_range_us: [0, 1, 2].map(|i| board::pulse_range_us(cfg.calibration.channels()[i], cfg.limits.board_ranges_deg()[i])),
        outside_factory_limits: if *kind == BoardKind::Maestro {
            board::outside_factory_limits(&cfg.calibration, cfg.limits.board_ranges_deg())
        } else {
            Vec::new()
        },
    }
}
