//! `tracker`: the rig's camera tracker from the command line.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use catheter_tracker::bench::{self, BenchConfig};
use catheter_tracker::board::Board;
use catheter_tracker::calibration::Calibration;
use catheter_tracker::frame::Frame;
use catheter_tracker::render::{render, Look};
use catheter_tracker::track::{Tracker, TrackerConfig};
use catheter_tracker::virtual_camera::{board_images, camera, twin_scenes};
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
    /// (`calibration.json`).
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
    },
    /// Replay a recorded sequence in real time (each frame at its capture time) and send each
    /// position to the bridge's tracker port as it would come from a live camera: one JSON
    /// sample per UDP datagram (`t_s`, `x_mm`, `y_mm`, `confidence`); frames without a
    /// position send nothing, so the bridge sees the tracker go stale rather than a guess.
    Run {
        /// The frames' directory (as for `track`).
        #[arg(long)]
        frames: PathBuf,
        /// The calibration file (JSON).
        #[arg(long)]
        calibration: PathBuf,
        /// The bridge's tracker port, HOST:PORT (its `--tracker udp:ADDRESS`).
        #[arg(long)]
        send: String,
        /// The frame rate, where there is no `times.csv`.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Play the sequence this many times over (0: until stopped).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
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
        Command::Run { frames, calibration, send, fps, repeat } => run_live(&frames, &calibration, &send, fps, repeat),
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
        Command::RenderBoards { out, seed } => {
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            let images = board_images(seed);
            for (name, frame) in &images {
                frame.write_png(&out.join(name))?;
            }
            println!("wrote {} board images to {}", images.len(), out.display());
            Ok(())
        }
        Command::Render { out, frames, seed } => {
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            let (cam, look) = (camera(), Look::default());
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
            if let Some(p) = json {
                std::fs::write(&p, serde_json::to_string_pretty(&r)? + "\n").map_err(|e| format!("{}: {e}", p.display()))?;
            }
            Ok(())
        }
    }
}

/// `tracker track`.
fn track(dir: &std::path::Path, calibration: &std::path::Path, out: &std::path::Path, fps: f64) -> Result<()> {
    let cal = Calibration::read(calibration)?;
    let names = frame_names(dir)?;
    let times = read_times(&dir.join("times.csv"))?;
    let mut tracker = Tracker::new(cal, TrackerConfig::default());
    let mut csv = String::from("t_s,x_mm,y_mm,confidence\n");
    let mut found = 0;
    for (i, name) in names.iter().enumerate() {
        let path = dir.join(name);
        let t_s = capture_time(dir, &times, name, i, fps)?;
        let fix = tracker.track(&Frame::read(&path)?, t_s, &path.display().to_string())?;
        match fix.mm {
            Some(p) => {
                found += 1;
                csv += &format!("{t_s},{:.4},{:.4},{:.3}\n", p[0], p[1], fix.confidence);
            }
            None => csv += &format!("{t_s},,,0\n"),
        }
    }
    std::fs::write(out, csv).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("tracked {} frames, the tip in {found}; wrote {}", names.len(), out.display());
    Ok(())
}

/// `tracker run`: the sequence read once, then played at its capture times.
fn run_live(dir: &std::path::Path, calibration: &std::path::Path, send: &str, fps: f64, repeat: usize) -> Result<()> {
    let cal = Calibration::read(calibration)?;
    let names = frame_names(dir)?;
    let times = read_times(&dir.join("times.csv"))?;
    let mut frames = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let t_s = capture_time(dir, &times, name, i, fps)?;
        frames.push((dir.join(name), Frame::read(&dir.join(name))?, t_s));
    }
    let socket = std::net::UdpSocket::bind("0.0.0.0:0")?;
    socket.connect(send).map_err(|e| format!("--send {send}: {e}"))?;
    let mut tracker = Tracker::new(cal, TrackerConfig::default());
    let start = std::time::Instant::now();
    let span_s = frames.last().map_or(0.0, |f| f.2) - frames.first().map_or(0.0, |f| f.2) + 1.0 / fps;
    let (mut sent, mut blank) = (0usize, 0usize);
    for pass in (0..).take_while(|&p| repeat == 0 || p < repeat) {
        for (path, frame, t_s) in &frames {
            let t = pass as f64 * span_s + t_s - frames[0].2;
            if let Some(wait) = std::time::Duration::from_secs_f64(t.max(0.0)).checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
            let fix = tracker.track(frame, t, &path.display().to_string())?;
            match fix.mm {
                Some(p) => {
                    let sample = catheter_wire::TipSample { t_s: t, x_mm: p[0], y_mm: p[1], confidence: Some(fix.confidence) };
                    socket.send(serde_json::to_string(&sample)?.as_bytes()).map_err(|e| format!("--send {send}: {e}"))?;
                    sent += 1;
                }
                None => blank += 1,
            }
        }
    }
    println!("sent {sent} samples to {send} ({blank} frames without a position)");
    Ok(())
}

/// The PNG and JPEG files in `dir`, in name order; none is an error.
fn frame_names(dir: &std::path::Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| {
            let l = n.to_ascii_lowercase();
            l.ends_with(".png") || l.ends_with(".jpg") || l.ends_with(".jpeg")
        })
        .collect();
    names.sort();
    if names.is_empty() {
        return Err(format!("{}: no PNG or JPEG frames", dir.display()).into());
    }
    Ok(names)
}

/// `COLSxROWS`.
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

/// Frame `i`'s capture time, s: its row of `times.csv`, or `i / fps` where there is none.
fn capture_time(dir: &std::path::Path, times: &Option<std::collections::HashMap<String, f64>>, name: &str, i: usize, fps: f64) -> Result<f64> {
    match times {
        Some(t) => Ok(*t.get(name).ok_or_else(|| format!("{}: no row for {name}", dir.join("times.csv").display()))?),
        None => Ok(i as f64 / fps),
    }
}

/// `times.csv` (`frame,t_s`), if there is one.
fn read_times(path: &std::path::Path) -> Result<Option<std::collections::HashMap<String, f64>>> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(None) };
    let mut out = std::collections::HashMap::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let (name, t) = line.split_once(',').ok_or_else(|| format!("{}:{}: expected frame,t_s", path.display(), n + 1))?;
        let t: f64 = t.trim().parse().map_err(|_| format!("{}:{}: t_s '{}' is not a number", path.display(), n + 1, t.trim()))?;
        out.insert(name.trim().to_string(), t);
    }
    Ok(Some(out))
}
