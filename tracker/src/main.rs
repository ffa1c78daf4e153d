//! `tracker`: the rig's camera tracker from the command line.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use catheter_tracker::bench::{self, BenchConfig};
use catheter_tracker::board::Board;
use catheter_tracker::calibration::Calibration;
use catheter_tracker::frame::Frame;
use catheter_tracker::live;
use catheter_tracker::render::{render, Look};
use catheter_tracker::source::{frame_names, FrameSource, Playback, Recorded, SourceSpec};
use catheter_tracker::track::{Tracker, TrackerConfig};
use catheter_tracker::virtual_camera::{board_images_through, camera, camera_for, twin_scenes};
use catheter_twin::rng::Rng;
use clap::{Parser, Subcommand};

/// The catheter's camera tracker: the coloured tip found in frames and mapped to mm.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Track a recorded sequence: PNG or JPEG frames whose names sort in capture order, their
    /// times from `times.csv` beside them (`frame,t_s`) or from `--fps`. Writes
    /// `t_s,x_mm,y_mm,confidence`, one row per frame (X and Y empty where confidence is 0).
    Track {
        /// The frames' directory.
        #[arg(long)]
        frames: PathBuf,
        /// The calibration file (JSON).
        #[arg(long)]
        calibration: PathBuf,
        /// The CSV to write.
        #[arg(long)]
        out: PathBuf,
        /// The frame rate, where there is no `times.csv`.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Render frames of the twin's catheter through the virtual rig's camera, with the truth
    /// (`truth.csv`), the capture times (`times.csv`) and the camera's exact calibration
    /// (`calibration.json`; with --effects, `nominal-calibration.json` is the unmoved
    /// camera's: tracking through it is the calibration skipped).
    Render {
        /// The directory to write.
        #[arg(long)]
        out: PathBuf,
        /// How many frames (one per 10 Hz step of the test protocol).
        #[arg(long, default_value_t = 30)]
        frames: usize,
        /// The seed of the commands and the noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The twin's camera effects as properties of the rendered camera (catheter effects
        /// syntax: camera_offset, camera_scale, camera_rotation, lens_distortion, at their
        /// defaults or with sizes, e.g. camera_scale:pct=3); other effects are refused.
        #[arg(long, default_value = "none")]
        effects: String,
    },
    /// Track live and send each position to the bridge's tracker port: one JSON sample per UDP
    /// datagram (`t_s`, `x_mm`, `y_mm`, `confidence`, `latency_s`). The frames come from a V4L2
    /// camera (--camera) at the calibration's size, or from a recording replayed at its capture
    /// times (--frames, --mjpeg). Frames without a position send nothing, so the bridge sees
    /// the tracker go stale rather than a guess. A camera that vanishes is reported and
    /// reopened every second. Prints the frame rate, latency and confidence once a second.
    Run {
        /// A V4L2 camera, e.g. /dev/video0 (MJPEG, YUYV or RGB24).
        #[arg(long, group = "source")]
        camera: Option<PathBuf>,
        /// A directory of frames (as for `track`), replayed in real time.
        #[arg(long, group = "source")]
        frames: Option<PathBuf>,
        /// An MJPEG file (JPEG images one after another), replayed at --fps.
        #[arg(long, group = "source")]
        mjpeg: Option<PathBuf>,
        /// The calibration file (JSON).
        #[arg(long)]
        calibration: PathBuf,
        /// The bridge's tracker port, HOST:PORT (its `--tracker udp:ADDRESS`).
        #[arg(long)]
        send: String,
        /// The camera's frame rate, or a recording's where it has no `times.csv`.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Play a recording this many times over (0: until stopped).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
    },
    /// Save frames from a camera (or a recording) as PNG with their capture times
    /// (`times.csv`): the checkerboard images for `calibrate` (--every 2: a frame every 2 s,
    /// time to move the board), or a sequence to replay with `track`, `run --frames` or the
    /// bridge's `--tracker frames:DIR`.
    Capture {
        /// A V4L2 camera, e.g. /dev/video0.
        #[arg(long, group = "source")]
        camera: Option<PathBuf>,
        /// An MJPEG file (JPEG images one after another), read at --fps.
        #[arg(long, group = "source")]
        mjpeg: Option<PathBuf>,
        /// The directory to write.
        #[arg(long)]
        out: PathBuf,
        /// How many frames to save.
        #[arg(long, default_value_t = 1)]
        count: usize,
        /// Seconds between saved frames (0: every frame).
        #[arg(long, default_value_t = 0.0)]
        every: f64,
        /// The camera's frame size, WIDTHxHEIGHT (the size you will calibrate and track at).
        #[arg(long, value_parser = parse_board_size, default_value = "1280x720")]
        size: (usize, usize),
        /// The camera's frame rate (or the MJPEG file's).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Calibrate a camera from checkerboard images (PNG or JPEG, in name order): its
    /// intrinsics and lens distortion from all of them, the workspace plane from the last, in
    /// which the board lies flat with its first inner corner at --origin-mm, its rows along +X
    /// and its columns along -Y (seen from above with +Y up, the first inner corner is the
    /// board's top-left one, the square outside it black).
    Calibrate {
        /// The images' directory.
        #[arg(long)]
        images: PathBuf,
        /// Inner corners, COLSxROWS (along a row x along a column), e.g. 9x6.
        #[arg(long, value_parser = parse_board_size)]
        board: (usize, usize),
        /// The squares' side, mm.
        #[arg(long)]
        square_mm: f64,
        /// Where the last image's first inner corner lies, X,Y mm of the paper's frame.
        #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
        origin_mm: [f64; 2],
        /// The tip's diameter, mm (the detector's expected size).
        #[arg(long, default_value_t = 2.0)]
        tip_diameter_mm: f64,
        /// The calibration file to write (JSON).
        #[arg(long)]
        out: PathBuf,
    },
    /// Render the virtual rig's calibration set: a 9x6 board (8 mm squares) in seven poses, the
    /// last flat on the plane with its first inner corner at -10,20 mm.
    RenderBoards {
        /// The directory to write.
        #[arg(long)]
        out: PathBuf,
        /// The noise's seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The twin's camera effects as properties of the rendered camera (catheter effects
        /// syntax: camera_offset, camera_scale, camera_rotation, lens_distortion, at their
        /// defaults or with sizes, e.g. camera_scale:pct=3); other effects are refused.
        #[arg(long, default_value = "none")]
        effects: String,
    },
    /// The tracker on rendered frames with known truth: tip error, repeatability, time per frame.
    Bench {
        /// Frames of the moving tip.
        #[arg(long, default_value_t = 1000)]
        moving: usize,
        /// Frames of a still tip.
        #[arg(long, default_value_t = 100)]
        still: usize,
        /// The seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Track { frames, calibration, out, fps } => track(&frames, &calibration, &out, fps),
        Command::Run { camera, frames, mjpeg, calibration, send, fps, repeat } => {
            let spec = match (camera, frames, mjpeg) {
                (Some(c), _, _) => SourceSpec::Camera(c),
                (_, Some(f), _) => SourceSpec::Frames(f),
                (_, _, Some(m)) => SourceSpec::Mjpeg(m),
                _ => return Err("tracker run needs --camera DEVICE, --frames DIR or --mjpeg FILE".into()),
            };
            run_live(&spec, &calibration, &send, Playback { fps, paced: true, repeat })
        }
        Command::Capture { camera, mjpeg, out, count, every, size, fps } => {
            let spec = match (camera, mjpeg) {
                (Some(c), _) => SourceSpec::Camera(c),
                (_, Some(m)) => SourceSpec::Mjpeg(m),
                _ => return Err("tracker capture needs --camera DEVICE or --mjpeg FILE".into()),
            };
            capture(&spec, &out, count, every, [size.0 as u32, size.1 as u32], fps)
        }
        Command::Calibrate { images, board, square_mm, origin_mm, tip_diameter_mm, out } => {
            let names = frame_names(&images)?;
            let frames = names.iter().map(|n| Ok((n.clone(), Frame::read(&images.join(n))?))).collect::<Result<Vec<_>>>()?;
            let board = Board { cols: board.0, rows: board.1, square_mm };
            let cal = Calibration::from_boards(&frames, &board, origin_mm, tip_diameter_mm).map_err(|e| format!("{}/{e}", images.display()))?;
            cal.write(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            println!(
                "calibrated from {} images: reprojection {:.3} px RMS ({:.4} mm on the plane), {:.2} px/mm; wrote {}",
                frames.len(),
                cal.reprojection_px,
                cal.reprojection_mm,
                cal.camera.px_per_mm(),
                out.display()
            );
            Ok(())
        }
        Command::RenderBoards { out, seed, effects } => {
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            let images = board_images_through(&camera_for(&camera_effects(&effects)?), seed);
            for (name, frame) in &images {
                frame.write_png(&out.join(name))?;
            }
            println!("wrote {} board images to {}", images.len(), out.display());
            Ok(())
        }
        Command::Render { out, frames, seed, effects } => {
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            let effects = camera_effects(&effects)?;
            let (cam, look) = (camera_for(&effects), Look::default());
            if effects.iter().next().is_some() {
                Calibration::rendered(camera(), look.tip_diameter_mm).write(&out.join("nominal-calibration.json"))?;
            }
            let mut rng = Rng::derive(seed, 7);
            let (mut times, mut truth) = (String::from("frame,t_s\n"), String::from("frame,t_s,x_mm,y_mm\n"));
            for (i, scene) in twin_scenes(seed, frames).iter().enumerate() {
                let name = format!("frame_{i:05}.png");
                render(&cam, &look, scene, &mut rng).write_png(&out.join(&name))?;
                let t_s = i as f64 * catheter_twin::rig::PERIOD_S;
                let p = scene.truth_mm();
                times += &format!("{name},{t_s}\n");
                truth += &format!("{name},{t_s},{},{}\n", p[0], p[1]);
            }
            std::fs::write(out.join("times.csv"), times)?;
            std::fs::write(out.join("truth.csv"), truth)?;
            Calibration::rendered(cam, look.tip_diameter_mm).write(&out.join("calibration.json"))?;
            println!("wrote {frames} frames, times.csv, truth.csv and calibration.json to {}", out.display());
            Ok(())
        }
        Command::Bench { moving, still, seed, json } => {
            let cfg = BenchConfig { moving, still, seed };
            let r = bench::run(&cfg, |done, total| {
                if done % 50 == 0 || done == total {
                    eprint!("\rrendered and tracked {done}/{total} frames");
                    let _ = std::io::stderr().flush();
                }
            })?;
            eprintln!();
            println!(
                "tracker bench: {} frames of {}x{} px ({moving} moving along the test protocol, {still} still), seed {seed}",
                r.frames, r.size_px[0], r.size_px[1]
            );
            println!(
                "  calibration      {} rendered checkerboards: reprojection {:.3} px RMS ({:.4} mm); the plane within {:.4} mm RMS, {:.4} mm at worst",
                r.board_images, r.reprojection_px, r.reprojection_mm, r.plane_rms_mm, r.plane_max_mm
            );
            println!("  found            {} of {} ({} from the full-frame search)", r.found, r.frames, r.full_frame);
            println!(
                "  tip error        RMS {:.4} mm, p99 {:.4} mm, max {:.4} mm through the calibration ({:.4} mm RMS through the exact camera)",
                r.rms_mm, r.p99_mm, r.max_mm, r.exact_rms_mm
            );
            println!("  still tip        SD {:.4} mm over {still} frames", r.still_sd_mm);
            println!("  time per frame   {:.2} ms in the region of interest, {:.2} ms searched whole (median, one core)", r.roi_ms, r.full_ms);
            println!(
                "  latency          {:.2} ms from a JPEG frame to its sample ({:.2} ms decoding it); {:.3} ms more over UDP to the bridge (median)",
                r.frame_to_sample_ms, r.jpeg_decode_ms, r.udp_hop_ms
            );
            println!(
                "  camera effects   the twin's {} in the rendered camera: tip RMS {:.4} mm calibrated, {:.3} mm with the calibration skipped",
                bench::CAMERA_EFFECTS,
                r.effects_calibrated_rms_mm,
                r.effects_skipped_rms_mm
            );
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)? + "\n").map_err(|e| format!("{}: {e}", p.display()))?;
            }
            Ok(())
        }
    }
}

/// `tracker track`: the recording's frames through the tracker, one row each.
fn track(dir: &std::path::Path, calibration: &std::path::Path, out: &std::path::Path, fps: f64) -> Result<()> {
    let cal = Calibration::read(calibration)?;
    let mut frames = Recorded::frames(dir, Playback { fps, ..Playback::default() })?;
    let mut tracker = Tracker::new(cal, TrackerConfig::default());
    let mut csv = String::from("t_s,x_mm,y_mm,confidence\n");
    let (mut n, mut found) = (0, 0);
    while let Some(c) = frames.next_frame()? {
        let fix = tracker.track(&c.frame, c.t_s, &c.name)?;
        n += 1;
        match fix.mm {
            Some(p) => {
                found += 1;
                csv += &format!("{},{:.4},{:.4},{:.3}\n", c.t_s, p[0], p[1], fix.confidence);
            }
            None => csv += &format!("{},,,0\n", c.t_s),
        }
    }
    std::fs::write(out, csv).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("tracked {n} frames, the tip in {found}; wrote {}", out.display());
    Ok(())
}

/// `tracker capture`: every `every_s`-th second's frame saved, `count` of them.
fn capture(spec: &SourceSpec, out: &std::path::Path, count: usize, every_s: f64, size: [u32; 2], fps: f64) -> Result<()> {
    let mut source = spec.open(size, Playback { fps, paced: false, repeat: 1 })?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut times = String::from("frame,t_s\n");
    let (mut saved, mut last) = (0usize, f64::NEG_INFINITY);
    while saved < count {
        let Some(c) = source.next_frame()? else { break };
        if c.t_s - last < every_s {
            continue;
        }
        last = c.t_s;
        let name = format!("frame_{saved:05}.png");
        c.frame.write_png(&out.join(&name))?;
        times += &format!("{name},{}\n", c.t_s);
        saved += 1;
        eprint!("\rsaved {saved}/{count} frames ({}x{} px)", c.frame.width, c.frame.height);
        let _ = std::io::stderr().flush();
    }
    eprintln!();
    std::fs::write(out.join("times.csv"), times).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("wrote {saved} frames and times.csv to {} from {}", out.display(), source.describe());
    Ok(())
}

/// `tracker run`: the live loop, each position sent as the bridge's UDP sample.
fn run_live(spec: &SourceSpec, calibration: &std::path::Path, send: &str, playback: Playback) -> Result<()> {
    let cal = Calibration::read(calibration)?;
    let size = [cal.camera.width_px, cal.camera.height_px];
    // A recording that cannot be opened is an error at once; a camera is waited for.
    let first = match spec.open(size, playback) {
        Ok(s) => Some(s),
        Err(e) if matches!(spec, SourceSpec::Camera(_)) => {
            eprintln!("tracker: {e}; trying again every second");
            None
        }
        Err(e) => return Err(e.into()),
    };
    let socket = std::net::UdpSocket::bind("0.0.0.0:0")?;
    socket.connect(send).map_err(|e| format!("--send {send}: {e}"))?;
    let mut tracker = Tracker::new(cal, TrackerConfig::default());
    let (mut sent, mut failed) = (0usize, None);
    let mut first = first;
    let mut printed = std::time::Instant::now();
    let status = live::run(
        || first.take().map_or_else(|| spec.open(size, playback), Ok),
        &mut tracker,
        std::time::Duration::from_secs(1),
        |event, status| {
            match event {
                live::Event::Fix { fix, at, .. } => {
                    if let Some(p) = fix.mm {
                        let latency_s = at.elapsed().as_secs_f64();
                        let sample =
                            catheter_wire::TipSample { t_s: fix.t_s, x_mm: p[0], y_mm: p[1], confidence: Some(fix.confidence), latency_s: Some(latency_s) };
                        if let Err(e) = socket.send(serde_json::to_string(&sample).expect("a sample").as_bytes()) {
                            failed = Some(format!("--send {send}: {e}"));
                            return std::ops::ControlFlow::Break(());
                        }
                        sent += 1;
                    }
                }
                live::Event::Lost(e) | live::Event::Skipped(e) => eprintln!("tracker: {e}"),
                live::Event::Ended => {}
            }
            if printed.elapsed().as_secs_f64() >= 1.0 {
                printed = std::time::Instant::now();
                eprintln!(
                    "tracker: {:.1} fps, {:.1} ms frame to sample, confidence {:.2}, the tip in {} of {} frames",
                    status.fps,
                    status.latency_s * 1e3,
                    status.confidence,
                    status.found,
                    status.frames
                );
            }
            std::ops::ControlFlow::Continue(())
        },
    );
    if let Some(e) = failed {
        return Err(e.into());
    }
    println!("sent {sent} samples to {send} ({} frames without a position)", status.frames - status.found);
    Ok(())
}

/// `--effects`: only the twin's camera effects, which the rendered camera can carry.
fn camera_effects(text: &str) -> Result<catheter_twin::rig::effects::Effects> {
    let e = catheter_twin::rig::effects::Effects::parse(text).map_err(|e| format!("--effects: {e}"))?;
    const CAMERA: [&str; 4] = ["camera_offset", "camera_scale", "camera_rotation", "lens_distortion"];
    if let Some(other) = e.iter().map(|x| x.name()).find(|n| !CAMERA.contains(n)) {
        return Err(format!("--effects: {other} is not a camera effect (the rendered camera carries {})", CAMERA.join(", ")).into());
    }
    Ok(e)
}

/// `COLSxROWS` (also a frame size, WIDTHxHEIGHT).
fn parse_board_size(s: &str) -> std::result::Result<(usize, usize), String> {
    let (c, r) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected COLSxROWS, e.g. 9x6"))?;
    let n = |v: &str| v.trim().parse::<usize>().ok().filter(|&n| n >= 2).ok_or_else(|| format!("'{s}': '{v}' is not a count of inner corners (2 or more)"));
    Ok((n(c)?, n(r)?))
}

/// `X,Y`.
fn parse_pair(s: &str) -> std::result::Result<[f64; 2], String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("'{s}': expected X,Y"))?;
    let n = |v: &str| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("'{s}': '{v}' is not a number"));
    Ok([n(x)?, n(y)?])
}
