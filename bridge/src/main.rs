//! `bridge`: serves the page and relays its commands to the rig (see the library's docs and
//! `bridge/PROTOCOL.md`).

use bridge::board::Calibration;
use bridge::safety::{default_limits, Limits};
use bridge::virtual_rig::MaestroSettings;
use bridge::{Config, RigSpec, TrackerSpec};
use catheter_twin::rig::effects::Effects;
use clap::Parser;
use std::path::PathBuf;
use tokio::signal::unix::{signal, SignalKind};

/// Relay the catheter lab's page to the rig: servo board over serial, tip positions from the
/// camera tracker over UDP, the page and its websocket on one address.
///
/// Examples:
///   bridge --rig virtual                       the twin behind a virtual Maestro (no hardware)
///   bridge --rig maestro:/dev/ttyACM0 --tracker udp:0.0.0.0:5005 --record logs/
///   bridge --rig ascii:/dev/ttyUSB0 --calibration cal.json
///
/// Without --token a random one is made; open the URL printed at start. Safety: targets are
/// clamped to the servo ranges and to 5 deg per 100 ms, Servo2 = Servo1 + 180; a controller
/// silent for 0.5 s (or gone) makes the rig hold, then go to the safe pose; e-stop latches.
/// A board that powered up cannot limit its first move: nothing is written until the first
/// move (to the last targets written, kept in --state-file, or to the safe pose) is confirmed
/// in the page. Ctrl-C (or SIGTERM) takes the rig to the safe pose under the rate limit, closes
/// the recording and exits; a second one exits at once.
#[derive(Parser)]
#[command(name = "bridge", version, verbatim_doc_comment)]
struct Args {
    /// The rig: virtual (the physics twin on a pty), maestro:PORT (Pololu Maestro, compact
    /// protocol) or ascii:PORT (the line protocol of bridge/firmware/).
    #[arg(long, default_value = "virtual")]
    rig: RigSpec,
    /// The board's angle-to-pulse calibration (JSON; see PROTOCOL.md). Default: channels 0-2,
    /// Servo1 and Servo2 over 574-2426 us (270 deg servos), Servo3 over 1500-2478 us (0-88 deg
    /// of a 180 deg servo).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Tip positions: virtual (with --rig virtual: the twin's tip), virtual-camera (with --rig
    /// virtual: each step's frame of the twin rendered through a camera and tracked),
    /// udp:ADDR:PORT where a tracker sends JSON datagrams (`tracker run --send`), or the
    /// tracker run by the bridge itself on camera:DEVICE (a V4L2 camera, e.g.
    /// camera:/dev/video0), frames:DIR or mjpeg:FILE (a recording, replayed over and over),
    /// with --camera-calibration. A camera that is missing or unplugged is shown in the page
    /// and reopened every second. Default: virtual with the virtual rig,
    /// udp:127.0.0.1:5005 otherwise.
    #[arg(long, verbatim_doc_comment)]
    tracker: Option<TrackerSpec>,
    /// The camera's calibration (`tracker calibrate` writes it), for --tracker camera:,
    /// frames: or mjpeg:. With virtual-camera: a calibration of the rendered camera (from
    /// `tracker render-boards --effects ...`), which removes the twin's camera effects; without
    /// it the tracker takes the unmoved camera's, as if calibration were skipped.
    #[arg(long, value_name = "FILE")]
    camera_calibration: Option<PathBuf>,
    /// Address for the page (/) and the websocket (/ws).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// The token clients must send (default: a random one, printed in the URL).
    #[arg(long)]
    token: Option<String>,
    /// Write every session's trials here, as the paper's CSV (flushed row by row).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Another origin (e.g. http://pi.local:8080) allowed to open the websocket; repeatable.
    /// The bridge's own address is always allowed.
    #[arg(long = "allow-origin")]
    allow_origin: Vec<String>,
    /// The safe pose (Servo1,Servo3 in deg) the rig goes to after a deadman hold.
    #[arg(long, default_value = "-45,0", value_parser = pose)]
    safe_pose: [f64; 2],
    /// The built page (index.html and pkg/); cargo xtask demo builds it.
    #[arg(long, default_value = "dist")]
    www: PathBuf,
    /// The virtual rig's unmodelled effects (catheter effects syntax, e.g. backlash,latency).
    #[arg(long, default_value = "nominal")]
    effects: String,
    /// The virtual rig of another geometry: a JSON file (as catheter collect --rig-params:
    /// catheter, magnets, slider, camera, servo speed; absent fields keep the paper's rig).
    #[arg(long, value_name = "FILE")]
    rig_params: Option<PathBuf>,
    /// The virtual twin's seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Keep the last targets written in this file, and make the first move after the board
    /// powers up to them. Default: DIR/bridge-state.json with --record DIR on a real board;
    /// none on the virtual rig (its twin starts at the safe pose each time).
    #[arg(long)]
    state_file: Option<PathBuf>,
    /// The first move after the board powers up (or is reset), which the board cannot
    /// rate-limit: ask (the page shows a button; commands wait) or auto (made at once: only
    /// for a rig parked where it goes, e.g. by the bridge's own stop).
    #[arg(long, default_value = "ask", value_parser = ["ask", "auto"])]
    first_move: String,
    /// The virtual Maestro's channel limits: widened (400-2600 us, as PROTOCOL.md asks of a
    /// real board) or factory (992-2000 us: it holds servos short, as a new board does).
    #[arg(long, default_value = "widened", value_parser = ["widened", "factory"])]
    virtual_limits: String,
    /// The rate limit while a controller collects data (`catheter collect --bridge`), deg per
    /// 100 ms. The paper's protocol moves up to 60 deg in one period; the servos turn about
    /// 40. Default: the controllers' 5 (collect then refuses the protocol, or slows it with
    /// --slow). Only for a rig whose whole range is safe to sweep at that speed.
    #[arg(long, value_name = "DEG")]
    collect_step_deg: Option<f64>,
    /// A real board's servos' own no-load speed, deg/s (their datasheet's: 0.15 s per 60 deg is
    /// 400). Stated in hello, so that a diagnosis of the logs can fit a latency below one
    /// period on servos that slew. The virtual rig states its twin's (--rig-params sets it).
    #[arg(long, value_name = "DEG_PER_S")]
    servo_speed_deg_s: Option<f64>,
    /// A model set made by catheter train set (or cargo xtask train-all --data): the page this
    /// bridge serves runs its surrogate, DQN and TD3 instead of the shipped ones.
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Serve nothing: run the bridge's hub on a simulated clock and print a table. `sweep`:
    /// every 1 ms of phase between the controller's commands and the tracker's frames, for
    /// tracker rates of 10, 15, 30 and 60 Hz, serial link delays of 0-30 ms and jitters of 0
    /// and 20 ms: the rows kept, the periods dropped and why, the invariants broken. `soak`:
    /// 8 h of rig time with a fault every 3 minutes (unplugged, reset, tracker gap, a client
    /// that stops reading, a silent board, stray bytes, a silent controller, an e-stop).
    #[arg(long, value_parser = ["sweep", "soak"])]
    simulate: Option<String>,
}

/// `--simulate`: the sweep's or the soak's figures; failure if an invariant broke.
fn simulate(which: &str) -> std::process::ExitCode {
    use bridge::sim::{run, soak_faults, sweep, sweep_table, SimConfig};
    let t0 = std::time::Instant::now();
    let broken = if which == "sweep" {
        let base = SimConfig { duration_s: 6.0, tracker_latency_s: 0.03, ..SimConfig::default() };
        let cells = sweep(&base, &[10.0, 15.0, 30.0, 60.0], &[0.0, 0.01, 0.02, 0.03], &[0.0, 0.02]);
        print!("{}", sweep_table(&cells));
        println!(
            "\n{} sessions of 6 s (the tracker states a 30 ms latency; the jitter is unstated), in {:.1} s",
            cells.iter().map(|c| c.runs).sum::<usize>(),
            t0.elapsed().as_secs_f64()
        );
        cells.iter().map(|c| c.violations).sum::<usize>()
    } else {
        let r = run(&SimConfig { faults: soak_faults(8.0, 180.0), duration_s: 8.0 * 3600.0, stop_at_end: true, ..SimConfig::default() });
        let d = r.dropped;
        let in_files: usize = r.files.iter().map(|f| f.lines().count() - 1).sum();
        println!("8 h of rig time, a fault every 3 minutes ({} faults), run in {:.1} s:", soak_faults(8.0, 180.0).len(), t0.elapsed().as_secs_f64());
        println!(
            "  rows recorded {} (in the files: {in_files}); periods dropped {} (no tip {}, tip before its targets {}, tip used {}, board gone {})",
            r.rows.len(),
            d.total(),
            d.no_tip,
            d.tip_before_targets,
            d.tip_used + d.same_ms,
            d.board_gone
        );
        println!("  commands {} (answered {}); writes that reached the board {}; port reopened {} times; writes into a reset board before the hub knew {}; messages a slow client lost {}", r.commands, r.command_replies, r.board_writes, r.reopened, r.writes_into_reset, r.lost_to_slow_client);
        println!("  samples {} (dropped as late or repeated {}); stop: {}", r.samples, r.samples_late, r.stopped.as_deref().unwrap_or("none"));
        println!("  invariants broken: {}", r.violations.len());
        for v in r.violations.iter().take(10) {
            println!("    {v}");
        }
        r.violations.len()
    };
    if broken == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

fn pose(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>().map_err(|e| format!("'{x}': {e}"))).collect::<Result<_, _>>()?;
    match v[..] {
        [a, b] if a.is_finite() && b.is_finite() => Ok([a, b]),
        _ => Err(format!("'{s}': expected T1,T3 in deg, e.g. -45,0")),
    }
}

fn fail(msg: String) -> std::process::ExitCode {
    eprintln!("error: {msg}");
    std::process::ExitCode::FAILURE
}

/// The bridge's configuration from the arguments, every one checked (nothing is opened yet);
/// the notes for the user on the way.
fn config(a: &Args) -> Result<Config, String> {
    let calibration = a.calibration.as_deref().map(Calibration::load).transpose()?.unwrap_or_default();
    let effects = match a.effects.as_str() {
        "nominal" => Effects::nominal(),
        s => Effects::parse(s).map_err(|e| format!("--effects: {e}"))?,
    };
    let geometry = match &a.rig_params {
        Some(_) if a.rig != RigSpec::Virtual => return Err("--rig-params is the virtual rig's geometry: a real board has its own".into()),
        Some(p) => catheter_twin::rig::geometry::RigGeometry::read(p).map_err(|e| format!("--rig-params: {e}"))?,
        None => Default::default(),
    };
    let servo_speed_deg_s = match (a.servo_speed_deg_s, &a.rig) {
        (Some(_), RigSpec::Virtual) => {
            return Err("--servo-speed-deg-s is a real board's: the virtual rig's servos are its twin's (servos.speed_deg_s in --rig-params)".into())
        }
        (Some(v), _) if !(v.is_finite() && v > 0.0) => return Err(format!("--servo-speed-deg-s {v}: must be a positive speed")),
        (v, _) => v,
    };
    let mut limits = default_limits();
    if let Some(d) = a.collect_step_deg {
        if !(d.is_finite() && d >= limits.max_step_deg) {
            return Err(format!("--collect-step-deg {d}: must be at least the controllers' {} deg per 100 ms", limits.max_step_deg));
        }
        limits.collect_step_deg = d;
    }
    if limits.clamp(a.safe_pose) != a.safe_pose {
        let (s, l) = (a.safe_pose, &limits);
        return Err(format!("--safe-pose {},{} is outside the servo ranges (Servo1 {:?}, Servo3 {:?} deg)", s[0], s[1], l.servo1_deg, l.servo3_deg));
    }
    let camera_calibration =
        a.camera_calibration.as_deref().map(catheter_tracker::calibration::Calibration::read).transpose().map_err(|e| format!("--camera-calibration {e}"))?;
    let tracker = a.tracker.clone().unwrap_or(match a.rig {
        RigSpec::Virtual => TrackerSpec::Virtual,
        RigSpec::Board(..) => TrackerSpec::Udp("127.0.0.1:5005".parse().expect("an address")),
    });
    let token = match a.token.clone() {
        Some(t) if t.is_empty() => return Err("--token must not be empty".into()),
        Some(t) => t,
        None => bridge::random_token().map_err(|e| format!("cannot make a token: {e}"))?,
    };
    let www = a.www.join("index.html").is_file().then(|| a.www.clone());
    if www.is_none() {
        eprintln!("note: {} has no index.html: serving the websocket only (cargo xtask demo builds the page)", a.www.display());
    }
    let state_file = a.state_file.clone().or_else(|| match (&a.rig, &a.record) {
        (RigSpec::Board(..), Some(d)) => Some(d.join("bridge-state.json")),
        _ => None,
    });
    if state_file.is_none() && a.rig != RigSpec::Virtual {
        eprintln!("note: no --state-file (nor --record DIR): the first move after the board powers up goes to the safe pose; park the rig there before power-off (Ctrl-C does)");
    }
    if matches!(&a.rig, RigSpec::Board(bridge::board::BoardKind::Maestro, _)) {
        for l in bridge::board::outside_factory_limits(&calibration, limits.board_ranges_deg()) {
            eprintln!("note: {l}, outside a Maestro's factory limits (992-2000 us): widen the channel's Min and Max in the Maestro Control Center, or the board holds the servo short (the state's board_limit says so)");
        }
    }
    Ok(Config {
        rig: a.rig.clone(),
        calibration,
        tracker,
        camera_calibration,
        token,
        record: a.record.clone(),
        allow_origins: a.allow_origin.clone(),
        limits: Limits { safe_pose_deg: a.safe_pose, ..limits },
        www,
        effects,
        geometry,
        seed: a.seed,
        virtual_maestro: if a.virtual_limits == "factory" { MaestroSettings::factory() } else { MaestroSettings::widened() },
        state_file,
        first_move_auto: a.first_move == "auto",
        models: a.models.clone(),
        servo_speed_deg_s,
    })
}

/// What the started bridge tells its user.
fn announce(a: &Args, b: &bridge::Bridge, tracker: &TrackerSpec, limits: &Limits, token: &str) {
    let rig = match &a.rig {
        RigSpec::Virtual => format!("the virtual rig (twin on {})", b.app.virtual_rig.as_ref().map(|v| v.port_path.as_str()).unwrap_or("?")),
        RigSpec::Board(_, p) => p.clone(),
    };
    match tracker {
        TrackerSpec::Camera(s) => println!("bridge: {rig}; the tracker runs here on {s} (its view at /camera.mjpeg)"),
        _ => println!("bridge: {rig}; tracker on udp:{}", b.tracker_addr),
    }
    if let Some(d) = &a.record {
        println!("bridge: recording sessions to {}", d.display());
    }
    if limits.collect_step_deg > limits.max_step_deg {
        println!("bridge: data collection may move the servos {} deg per 100 ms (controllers: {})", limits.collect_step_deg, limits.max_step_deg);
    }
    if let Some(d) = &a.models {
        println!("bridge: the page runs the model set in {}", d.display());
    }
    if let Some(p) = &a.rig_params {
        println!("bridge: the virtual rig's geometry is {}", p.display());
    }
    println!("bridge: open http://{}/?token={token}", b.addr);
}

/// Serve until a signal; then stop safely, unless a second signal comes first.
async fn until_stopped(b: &bridge::Bridge) -> std::process::ExitCode {
    let (mut int, mut term) = match (signal(SignalKind::interrupt()), signal(SignalKind::terminate())) {
        (Ok(i), Ok(t)) => (i, t),
        (Err(e), _) | (_, Err(e)) => return fail(format!("cannot listen for signals: {e}")),
    };
    tokio::select! {
        _ = int.recv() => {}
        _ = term.recv() => {}
    }
    println!("bridge: stopping: the rig goes to the safe pose under the rate limit (a second Ctrl-C exits at once)");
    tokio::select! {
        outcome = b.app.stop() => {
            println!("bridge: stopped: {outcome}");
            std::process::ExitCode::SUCCESS
        }
        _ = int.recv() => second_signal(),
        _ = term.recv() => second_signal(),
    }
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> std::process::ExitCode {
    let a = Args::parse();
    if let Some(which) = &a.simulate {
        return simulate(which);
    }
    let cfg = match config(&a) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    let listener = match tokio::net::TcpListener::bind(&a.listen).await {
        Ok(l) => l,
        Err(e) => return fail(format!("cannot listen on {}: {e}", a.listen)),
    };
    let (tracker, limits, token) = (cfg.tracker.clone(), cfg.limits.clone(), cfg.token.clone());
    let b = match bridge::start(cfg, listener).await {
        Ok(b) => b,
        Err(e) => return fail(e),
    };
    announce(&a, &b, &tracker, &limits, &token);
    until_stopped(&b).await
}

fn second_signal() -> std::process::ExitCode {
    println!("bridge: a second signal: exiting at once, the servos where they are");
    std::process::ExitCode::from(130)
}
