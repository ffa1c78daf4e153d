//! `catheter collect`: run the paper's acquisition protocol on the twin (here) or on a rig
//! through the bridge ([`crate::collect_rig`]) and write the logs.

use anyhow::{bail, Context, Result};
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::{Effects, EFFECT_NAMES};
use catheter_core::rig::geometry::RigGeometry;
use catheter_wire::reports::{CollectRecord, CollectedTrial, TwinCollect};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Run the paper's acquisition protocol on the physics twin, or on a rig through the bridge
/// (--bridge), and write one CSV per trial.
///
/// The trials are linear sweeps, sinusoids and steps of Servo1 (Servo2 = Servo1 + 180), with
/// Servo3 held at one of 0, 8, ..., 88 deg or moving continuously, at 10 Hz. The whole set is
/// one session of the twin, so drift accumulates across trials and the timestamps run on.
/// DIR also gets collect.json: the protocol, seed, effects and trial names.
///
/// On a rig (--bridge URL --token T) the set runs in real time (160 trials of 10-30 s take
/// about an hour): each trial goes to its first command under the bridge's rate limit, rests
/// there a second, then sends one command per 100 ms and writes each row as the tracker sees
/// it, with the targets the board held. collect.json is rewritten after every trial; --resume
/// keeps the finished trials and redoes the one interrupted. A tracker that loses the tip or a
/// deadman hold redoes the trial (--retries); an e-stop, a lost board or a bridge gone stops
/// the collection, keeping what is done. The protocol moves up to 60 deg per 100 ms: start the
/// bridge with --collect-step-deg 60 for the paper's data, or pass --slow to slow the
/// protocol to the bridge's limit (recorded in collect.json).
#[derive(clap::Args)]
#[command(after_long_help = effects_help())]
pub struct Args {
    /// Folder to write the trial logs into (created if missing).
    #[arg(long, value_name = "DIR")]
    pub(crate) out: PathBuf,
    /// Which protocol: train (160 trials of 10-30 s), test (50 trials of at most 240 steps), or
    /// the hard set: hard-train (10 trials of 20 s, minor loops in the middle of the ranges)
    /// and hard-test (5 trials, minor loops near the ends), each one session without resets,
    /// on strong hysteresis and backlash (the default effects of these two).
    #[arg(long, default_value = "train", value_parser = ProtocolSet::parse)]
    pub(crate) protocol: ProtocolSet,
    /// Seed of the protocol's random draws and of the twin's noise.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Number of trials [default: 160 for train, 50 for test].
    #[arg(long)]
    trials: Option<usize>,
    /// The twin's effects: `nominal` (the lab: hysteresis), `none`, or a comma-separated
    /// list of name[:key=value...]; see below. [default: nominal; for hard-train and
    /// hard-test, theirs]
    #[arg(long, value_parser = Effects::parse)]
    effects: Option<Effects>,
    /// The twin of another rig: its geometry from a JSON file (catheter length, diameter and
    /// stiffness, magnets, slider, camera, servo speed; absent fields keep the paper's rig).
    /// The effects apply on top. Recorded in collect.json.
    #[arg(long, value_name = "FILE", value_parser = crate::parse_rig_geometry)]
    rig_params: Option<RigGeometry>,
    /// Run the set this many times on twins of the next seeds (same commands; the tracker's
    /// noise and frame phase differ) and write each sample's mean position: the part of the
    /// tip's position a surrogate can predict from the commands.
    #[arg(long, default_value_t = 1, value_name = "N")]
    repeats: u64,
    /// Overwrite trial logs already in DIR.
    #[arg(long)]
    pub(crate) force: bool,
    /// On a rig: keep the trials DIR's collect.json lists as finished, and run the rest.
    #[arg(long)]
    pub(crate) resume: bool,
    /// On a rig: cut each trial to at most N steps (a quick check of the rig and the loop).
    #[arg(long, value_name = "N")]
    pub(crate) max_steps: Option<usize>,
    /// On a rig: if the protocol moves faster than the bridge allows, slow it to the bridge's
    /// limit (each command at most that far from the one before) instead of refusing.
    #[arg(long)]
    pub(crate) slow: bool,
    /// On a rig: run a trial this many more times when the tracker loses the tip, the start is
    /// not reached, or the deadman takes over.
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub(crate) retries: u32,
    #[command(flatten)]
    pub(crate) bridge: crate::rig_client::BridgeArgs,
}

fn effects_help() -> String {
    let mut s = String::from("Effects (with their defaults):\n");
    for name in EFFECT_NAMES {
        let e = catheter_core::rig::effects::Effect::default_of(name).expect("catalogue");
        s.push_str(&format!("  {e}\n"));
    }
    s.push_str(
        "\nExamples:\n  catheter collect --out data/train\n  catheter collect --out data/test --protocol test --seed 2\n  \
         catheter collect --out data/lab2 --effects hysteresis,latency:steps=2,backlash:servo=3:deg=1.5\n  \
         catheter collect --out data/ideal --effects none\n  \
         catheter collect --out data/hard-train --protocol hard-train\n  \
         catheter collect --out data/hard-test --protocol hard-test --seed 2\n  \
         catheter collect --out data/other --rig-params rigs/long-soft.json --effects nominal,latency:steps=2\n  \
         catheter collect --out data/rig --bridge ws://127.0.0.1:8080/ws --token T\n  \
         catheter collect --out data/rig --bridge ws://127.0.0.1:8080/ws --token T --resume\n",
    );
    s
}

pub fn run(a: Args) -> Result<ExitCode> {
    let n = a.trials.unwrap_or(a.protocol.default_trials());
    if n == 0 {
        bail!("--trials must be at least 1");
    }
    if a.bridge.bridge.is_some() {
        if a.effects.is_some() || a.repeats != 1 || a.rig_params.is_some() {
            bail!(
                "--effects, --rig-params and --repeats are the twin's: a rig behind --bridge has its own effects and geometry (start a virtual rig with bridge --rig-params), and runs each trial once"
            );
        }
        return crate::collect_rig::run(&a, n);
    }
    if a.resume || a.max_steps.is_some() || a.slow {
        bail!("--resume, --max-steps and --slow are for a rig (--bridge URL --token T); the twin collects a whole set in seconds");
    }
    let effects = a.effects.clone().unwrap_or_else(|| a.protocol.default_effects());
    if a.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    if !a.force {
        let existing = std::fs::read_dir(&a.out)?.filter_map(|e| e.ok()).filter(|e| e.path().extension().is_some_and(|x| x == "csv")).count();
        if existing > 0 {
            bail!("{} already holds {existing} trial logs; pass --force to overwrite them", a.out.display());
        }
    }
    let specs = protocol::generate(a.protocol, n, a.seed);
    let geometry = a.rig_params.clone().unwrap_or_default();
    let rig = geometry.params().and_effects(&effects);
    let mut twins: Vec<_> = (0..a.repeats).map(|r| protocol::repeat_twin(a.protocol, a.seed, &rig, r)).collect();
    let bar = ProgressBar::new(n as u64).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} trials, {msg} samples, {elapsed} (eta {eta})").expect("template").progress_chars("=> "),
    );
    bar.set_prefix(format!("collect {}", a.protocol.name()));
    let start = Instant::now();
    let mut samples = 0usize;
    let mut names = Vec::with_capacity(n);
    for (i, spec) in specs.iter().enumerate() {
        let runs: Vec<_> = twins.iter_mut().map(|t| protocol::run_in_set(a.protocol, t, spec)).collect();
        let log = if runs.len() == 1 { runs.into_iter().next().expect("one run") } else { protocol::mean_of_runs(&runs) };
        samples += log.samples.len();
        let file = protocol::file_name(i, spec);
        let path = a.out.join(&file);
        std::fs::write(&path, log.to_csv()).with_context(|| format!("writing {}", path.display()))?;
        names.push(CollectedTrial { file, samples: log.samples.len(), fingerprint: format!("{:016x}", log.fingerprint()) });
        bar.set_message(samples.to_string());
        bar.inc(1);
    }
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let record = TwinCollect {
        protocol: a.protocol.name().to_string(),
        seed: a.seed,
        effects: effects.to_string(),
        rig_params: geometry.to_json(),
        repeats: a.repeats,
        session: a.protocol.in_session(),
        servo_speed_deg_s: Some(rig.servo_speed_deg_s()),
        trials: names,
        samples,
    };
    crate::write_json(&a.out.join("collect.json"), &serde_json::to_value(CollectRecord::Twin(record))?)?;
    let mean = if a.repeats > 1 { format!(", each sample the mean of {} runs", a.repeats) } else { String::new() };
    println!(
        "wrote {n} trials, {samples} samples ({:.0} s of rig time{mean}) to {} in {secs:.1} s; effects: {}",
        twins[0].session_time_s(),
        a.out.display(),
        effects
    );
    Ok(ExitCode::SUCCESS)
}
