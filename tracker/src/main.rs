//! `tracker`: the rig's camera tracker from the command line.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use catheter_tracker::bench::{self, BenchConfig};
use catheter_tracker::calibration::Calibration;
use catheter_tracker::frame::Frame;
use catheter_tracker::render::{render, Look};
use catheter_tracker::track::{Tracker, TrackerConfig};
use catheter_tracker::virtual_camera::{camera, twin_scenes};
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
            });
            eprintln!();
            println!(
                "tracker bench: {} frames of {}x{} px ({moving} moving along the test protocol, {still} still), seed {seed}",
                r.frames, r.size_px[0], r.size_px[1]
            );
            println!("  found            {} of {} ({} from the full-frame search)", r.found, r.frames, r.full_frame);
            println!("  tip error        RMS {:.4} mm, p99 {:.4} mm, max {:.4} mm", r.rms_mm, r.p99_mm, r.max_mm);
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
    let times = read_times(&dir.join("times.csv"))?;
    let mut tracker = Tracker::new(cal, TrackerConfig::default());
    let mut csv = String::from("t_s,x_mm,y_mm,confidence\n");
    let mut found = 0;
    for (i, name) in names.iter().enumerate() {
        let path = dir.join(name);
        let t_s = match &times {
            Some(t) => *t.get(name).ok_or_else(|| format!("{}: no row for {name}", dir.join("times.csv").display()))?,
            None => i as f64 / fps,
        };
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
