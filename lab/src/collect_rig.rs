//! `catheter collect --bridge`: the paper's acquisition protocol on a rig, as the bridge's
//! controller client ([`crate::rig_client`]).
//!
//! The protocol is drawn within the servo ranges the bridge enforces (its `hello`). Each trial
//! goes to its first command under the bridge's rate limit and rests there
//! (`rig_loop::ToStart`), then sends one command per period (`rig_loop::StepWait`). A row is
//! written, and flushed, as the tracker sees each step: its time (s since the collection began,
//! on this machine's clock, so that it runs on across trials and resumes), the targets the
//! board held when the tip was seen, and the tip. A trial is written to `NAME.csv.part` and
//! renamed when complete, and `collect.json` (the plan and the finished trials) is rewritten
//! after each: an interrupted collection leaves no partial trial among the logs, and
//! `--resume` redoes only the trial it was in.

use crate::collect::Args;
use crate::rig_client::BridgeClient;
use anyhow::{anyhow, bail, Context, Result};
use catheter_core::log::{ServoRanges, TrialLog, HEADER};
use catheter_core::protocol::{self, ProtocolSet, TrialSpec};
use catheter_core::rig::PERIOD_S;
use catheter_core::rig_loop::RigError;
use catheter_wire::reports::{self, CollectRecord, CollectedTrial, RigCollect};
use catheter_wire::Limits;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

/// The bridge's servo ranges (its `hello`), checked, and the ranges a log of its rig lies in
/// (Servo1, Servo2, Servo3).
fn servo_ranges(l: &Limits) -> Result<ServoRanges> {
    for (k, (a, b)) in [("servo1_deg", l.servo1_deg), ("servo3_deg", l.servo3_deg)] {
        if a.partial_cmp(&b) != Some(std::cmp::Ordering::Less) {
            bail!("the bridge's hello has no usable limits.{k}: [{a}, {b}]");
        }
    }
    let r = l.board_ranges_deg();
    Ok(ServoRanges { min_deg: r.map(|x| x.0), max_deg: r.map(|x| x.1) })
}

fn unix_s() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The trial file names, as the twin's collection names them.
fn file_name(i: usize, spec: &TrialSpec) -> String {
    format!("trial_{i:03}_{}.csv", spec.name)
}

/// Rig time a trial takes: its steps, and about 3 s to reach its start and rest there.
fn trial_time_s(spec: &TrialSpec) -> f64 {
    spec.commands.len() as f64 * PERIOD_S + 3.0
}

fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The collection's record (`collect.json`): the plan (what a resumed run must match), when it
/// began, and the finished trials.
struct Manifest(RigCollect);

impl Manifest {
    fn save(&mut self, dir: &Path, stopped: Option<&str>) -> Result<()> {
        let m = &mut self.0;
        m.samples = m.trials.iter().map(|t| t.samples).sum();
        m.complete = m.trials.len() == m.trials_planned;
        m.stopped = stopped.map(String::from);
        crate::write_json(&dir.join("collect.json"), &serde_json::to_value(&*m)?)
    }
}

/// What of a record a resumed run must match, as JSON (a twin's record has only its protocol
/// and seed of it).
fn plan(r: &CollectRecord) -> Value {
    match r {
        CollectRecord::Rig(r) => json!({
            "plant": r.plant,
            "protocol": r.protocol,
            "seed": r.seed,
            "trials_planned": r.trials_planned,
            "max_steps": r.max_steps,
            "slowed_to_step_deg": r.slowed_to_step_deg,
            "servo_ranges": r.servo_ranges,
        }),
        CollectRecord::Twin(t) => json!({"protocol": t.protocol, "seed": t.seed}),
    }
}

/// Read the earlier run's collect.json for `--resume`: it must have the plan of `new`; its
/// finished trials are kept if their files are there and read as logs of this rig.
fn resume(dir: &Path, new: &RigCollect, ranges: &ServoRanges) -> Result<(f64, Vec<CollectedTrial>)> {
    let path = dir.join("collect.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("--resume: reading {}", path.display()))?;
    let old: CollectRecord = reports::parse(&path.display().to_string(), &text).map_err(|e| anyhow!("--resume: {e}"))?;
    let (had, want) = (plan(&old), plan(&CollectRecord::Rig(new.clone())));
    for (k, want) in want.as_object().expect("the plan is an object") {
        if &had[k] != want {
            bail!(
                "--resume: {} was collected with {k} = {}, this run has {want}: run with the same options, or collect into a new folder",
                path.display(),
                had[k]
            );
        }
    }
    let CollectRecord::Rig(old) = old else { bail!("--resume: {} is not a rig's collection", path.display()) };
    let mut kept = Vec::new();
    for t in old.trials {
        match crate::check::read_log_in(&dir.join(&t.file), ranges) {
            Ok(log) if log.samples.len() == t.samples => kept.push(t),
            Ok(_) => eprintln!("--resume: {} does not hold the rows collect.json lists: running it again", t.file),
            Err(e) => eprintln!("--resume: {e}: running it again"),
        }
    }
    Ok((old.started_unix_s, kept))
}

/// Run one trial on the rig into `path` (via `path.part`); its log, or why it failed.
fn run_trial(c: &mut BridgeClient, spec: &TrialSpec, path: &Path, started_unix_s: f64, bar: &ProgressBar) -> Result<TrialLog> {
    let part = path.with_extension("csv.part");
    let result = (|| -> Result<TrialLog> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&part).with_context(|| format!("creating {}", part.display()))?);
        writeln!(out, "{HEADER}")?;
        let first = *spec.commands.first().ok_or_else(|| anyhow!("the trial {} has no commands", spec.name))?;
        c.go_to(first)?;
        let mut log = TrialLog::default();
        let mut last_t_s = f64::NEG_INFINITY;
        for (k, &cmd) in spec.commands.iter().enumerate() {
            let t_s = unix_s() - started_unix_s;
            let seen = c.step_seen(cmd)?;
            if t_s <= last_t_s {
                bail!("this machine's clock went back by {:.3} s during the trial", last_t_s - t_s);
            }
            last_t_s = t_s;
            let [s1, s2, s3] = seen.targets_deg;
            let [x, y] = seen.tip_mm;
            let row = catheter_core::log::Sample { t_s, servo1_deg: s1, servo2_deg: s2, servo3_deg: s3, x_mm: x, y_mm: y };
            writeln!(out, "{}", row.csv_row())?;
            out.flush()?;
            log.samples.push(row);
            if k % 10 == 0 {
                bar.tick();
            }
        }
        drop(out);
        std::fs::rename(&part, path).with_context(|| format!("renaming {} to {}", part.display(), path.display()))?;
        Ok(log)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&part);
    }
    result
}

/// `catheter collect --bridge`: see the module doc and `catheter collect --help`.
pub fn run(a: &Args, n: usize) -> Result<ExitCode> {
    let (dir, set, seed, force): (&Path, ProtocolSet, u64, bool) = (&a.out, a.protocol, a.seed, a.force);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut c = BridgeClient::connect(&a.bridge)?;
    let limits = c.hello.limits.clone();
    let ranges = servo_ranges(&limits)?;
    let mut specs = protocol::generate_within(set, n, seed, limits.servo1_deg, limits.servo3_deg);
    if let Some(m) = a.max_steps {
        if m < 2 {
            bail!("--max-steps must be at least 2");
        }
        for s in &mut specs {
            s.commands.truncate(m);
        }
    }
    let need = specs.iter().map(protocol::max_step_deg).fold(0.0, f64::max);
    let slowed = need > limits.collect_step_deg + 1e-9;
    if slowed {
        if !a.slow {
            bail!(
                "the protocol moves a servo up to {need:.1} deg in one 100 ms period, and the bridge allows {:.1} for data collection: \
                 restart the bridge with --collect-step-deg {:.0} (a rig whose whole range is safe at that speed), \
                 or pass --slow to slow the protocol to {:.1} deg per period (recorded in collect.json)",
                limits.collect_step_deg,
                need.ceil(),
                limits.collect_step_deg
            );
        }
        specs = specs.iter().map(|s| protocol::slowed(s, limits.collect_step_deg)).collect();
    }
    let mut record = RigCollect {
        plant: "rig".into(),
        protocol: set.name().into(),
        seed,
        trials_planned: n,
        max_steps: a.max_steps,
        slowed_to_step_deg: slowed.then_some(limits.collect_step_deg),
        servo_ranges: ranges.to_string(),
        started_unix_s: f64::NAN,
        bridge: json!({"rig": c.hello.rig, "session": c.hello.session, "limits": c.hello.limits}),
        trials: Vec::new(),
        samples: 0,
        complete: false,
        stopped: None,
        // A Maestro's speed limit (the virtual rig's too) follows the collection's rate limit
        // and may hold the servos below their own speed.
        servo_speed_deg_s: c.hello.servo_speed_deg_s.map(|v| match c.hello.rig {
            catheter_wire::Rig::Ascii { .. } => v,
            _ => v.min(limits.collect_step_deg / limits.window_s),
        }),
    };
    let csvs = || -> Result<usize> { Ok(std::fs::read_dir(dir)?.filter_map(|e| e.ok()).filter(|e| e.path().extension().is_some_and(|x| x == "csv")).count()) };
    let (started_unix_s, kept) = if a.resume {
        resume(dir, &record, &ranges)?
    } else {
        let existing = csvs()?;
        if existing > 0 && !force {
            bail!("{} already holds {existing} trial logs: pass --resume to go on with that collection, or --force to start again", dir.display());
        }
        (unix_s(), Vec::new())
    };
    for e in std::fs::read_dir(dir)?.filter_map(|e| e.ok()) {
        if e.path().to_string_lossy().ends_with(".csv.part") {
            let _ = std::fs::remove_file(e.path());
        }
    }
    record.started_unix_s = started_unix_s;
    record.trials = kept;
    let mut m = Manifest(record);
    let done: std::collections::HashSet<String> = m.0.trials.iter().map(|t| t.file.clone()).collect();
    let todo: Vec<usize> = (0..n).filter(|&i| !done.contains(&file_name(i, &specs[i]))).collect();
    if todo.is_empty() {
        println!("{}: all {n} trials are there already", dir.display());
        m.save(dir, None)?;
        c.close();
        return Ok(ExitCode::SUCCESS);
    }
    m.save(dir, None)?;
    c.set_collecting(true)?;
    let bar = ProgressBar::new(n as u64).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} trials, rig time left {msg}, {elapsed}").expect("template").progress_chars("=> "),
    );
    bar.set_prefix(format!("collect {} on the rig", set.name()));
    bar.set_position((n - todo.len()) as u64);
    let mut left_s: f64 = todo.iter().map(|&i| trial_time_s(&specs[i])).sum();
    bar.set_message(clock(left_s));
    let mut stopped = None;
    'trials: for &i in &todo {
        let spec = &specs[i];
        let file = file_name(i, spec);
        let path = dir.join(&file);
        let mut attempt = 0;
        loop {
            match run_trial(&mut c, spec, &path, m.0.started_unix_s, &bar) {
                Ok(log) => {
                    m.0.trials.push(CollectedTrial { file: file.clone(), samples: log.samples.len(), fingerprint: format!("{:016x}", log.fingerprint()) });
                    m.0.trials.sort_by(|a, b| a.file.cmp(&b.file));
                    m.save(dir, None)?;
                    break;
                }
                Err(e) => {
                    let why = e.to_string();
                    if e.downcast_ref::<RigError>().is_some_and(RigError::retryable) && attempt < a.retries {
                        attempt += 1;
                        // (Printed past the bar: its own println prints nothing when the bar is hidden.)
                        bar.suspend(|| eprintln!("trial {i} ({}): {why}; running it again ({attempt} of {})", spec.name, a.retries));
                        // The hold that may have come with it ended data collection.
                        if let Err(e) = c.set_collecting(true) {
                            stopped = Some(format!("trial {i}: {e}"));
                            break 'trials;
                        }
                        continue;
                    }
                    stopped = Some(format!("trial {i} ({}): {why}", spec.name));
                    break 'trials;
                }
            }
        }
        left_s -= trial_time_s(spec);
        bar.set_message(clock(left_s));
        bar.inc(1);
    }
    bar.finish_and_clear();
    m.save(dir, stopped.as_deref())?;
    let samples = m.0.samples;
    if let Some(why) = stopped {
        c.close();
        eprintln!(
            "collection stopped at {why}. {} of {n} trials ({samples} samples) are kept in {}; the trial in progress was dropped. \
             See to the rig, then run the same command with --resume to go on.",
            m.0.trials.len(),
            dir.display()
        );
        return Ok(ExitCode::FAILURE);
    }
    let _ = c.set_collecting(false);
    c.close();
    let slow = if slowed { format!(", slowed to {:.1} deg per period", limits.collect_step_deg) } else { String::new() };
    println!("wrote {n} trials, {samples} samples on the rig to {} (protocol {}, seed {seed}{slow})", dir.display(), set.name());
    Ok(ExitCode::SUCCESS)
}
