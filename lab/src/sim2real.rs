//! `catheter sim2real`: the sim-to-real table. Every rig of a table file is one the controllers
//! were not trained on; on each, the shipped policy runs zero-shot, then the loop runs
//! (collect logs on the rig, `calibrate` the surrogate to them, retrain it past the operators
//! where they leave it far from the rig, fine-tune the policy on it, choose among the
//! candidates on a few episodes of the rig), and the loop is judged against the ceiling (TD3
//! trained on the rig's own plant), the zero-shot policy and the baseline. Each step is a
//! `catheter` command, printed, its output kept in OUT; a step whose output is there from the
//! same command and newer than its inputs is not run again, so an interrupted table resumes.

use crate::subcommand::{catheter, read_json, read_report, s, strings};
use anyhow::{anyhow, bail, Context, Result};
use catheter_core::tasks::Episode;
use catheter_wire::reports::{CollectRecord, PathReport, PolicyTrainReport, RegulationReport, RegulationResult};
use serde::Deserialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The sim-to-real table: held-out rigs before and after the loop (diagnose + calibrate +
/// fine-tune on logs of the rig, then a choice on the rig), judged against a ceiling, with
/// domain randomisation and the baseline beside.
///
/// The rigs come from a JSON table file (rigs/sim2real.json): each is the twin with effects
/// (`--effects` syntax) and optionally another geometry (`--rig-params`); a rig with
/// `"bridge": true` also runs behind a virtual rig of the bridge in real time (its loop's logs
/// and choice through the bridge), and the table shows it both ways. For every rig:
///
///   collect (the test protocol, the table's logs.trials trials of the rig), calibrate (against
///   the surrogate's own reference logs, diagnosed again until nothing more is named); where the
///   calibrated surrogate is still far from the rig (the table's retrain), more logs and the
///   network fine-tuned on all of them; train td3 --init (the fine-tuning); the choice (the
///   candidates on the table's choice episodes of the rig); train td3 --plant twin (the
///   ceiling); then eval regulation at 0.02 and 0.2 mm and eval path (line, half-sine) of the
///   five controllers.
///
/// Rows: zero-shot (the policy as shipped), fine-tuned (on the calibrated surrogate),
/// randomised (fine-tuned once on the surrogate with the table's --randomize ranges, for every
/// rig alike), the baseline, the loop (the candidate it chose, and whether it meets the rule:
/// 98 % where the ceiling reaches it, else within 5 points of the ceiling, and never below the
/// zero-shot policy or the baseline, at the rig's judge_mm) and the ceiling. Rig time is what
/// the loop took of the rig (its logs and its choice: the bridge's wall time; on the twin, their
/// duration); compute is calibrate, the retraining and the fine-tuning.
///
/// Needs the release `bridge` binary beside this one for bridge rigs (cargo build --release
/// -p bridge).
#[derive(clap::Args)]
pub struct Args {
    /// The table file: the rigs, the reference logs, the randomisation and the fine-tuning.
    #[arg(long, value_name = "FILE", default_value = "rigs/sim2real.json")]
    rigs: PathBuf,
    /// Folder for every step's output (logs, models, evaluations) and the table.
    #[arg(long, value_name = "DIR", default_value = "runs/sim2real")]
    out: PathBuf,
    /// Regulation episodes per controller and rig.
    #[arg(long, default_value_t = 30)]
    episodes: usize,
    /// Regulation episodes per controller through a bridge (in real time; the first of the
    /// twin's starts, which the table also shows on the twin alone).
    #[arg(long, default_value_t = 10)]
    bridge_episodes: usize,
    /// Only these rigs (by name; comma-separated).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Steps run at once (a real-time rig waits more than it computes).
    #[arg(long, default_value_t = 3)]
    jobs: usize,
    /// A small table for a quick check: 4 trials of logs, 2,000 fine-tuning steps, 3 episodes,
    /// no path runs.
    #[arg(long)]
    quick: bool,
}

/// A table file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Table {
    /// The policy the rigs get zero-shot; the loop and the randomisation fine-tune it.
    policy: String,
    /// The surrogate it was trained on.
    surrogate: String,
    /// The surrogate's own validation logs (`calibrate --sim`): the twin it was trained for.
    reference: Collection,
    /// The loop's logs on each rig.
    logs: Collection,
    /// `train td3 --randomize` ranges of the randomised policy.
    randomize: String,
    /// Options of both fine-tunings (`train td3 --init POLICY ...`).
    fine_tune: Vec<String>,
    /// More options of the loop's `calibrate` (e.g. `--fine-tune-epochs 40`).
    #[serde(default)]
    calibrate: Vec<String>,
    /// The loop's last step: its candidates tried on the rig itself.
    #[serde(default)]
    choice: Choice,
    /// Past the operators: more logs and the network retrained, where the operators leave the
    /// surrogate far from the rig.
    #[serde(default)]
    retrain: Option<Retrain>,
    /// The held-out rigs.
    rigs: Vec<Rig>,
}

/// A collection of trials of the test protocol.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Collection {
    trials: usize,
    seed: u64,
    /// The reference's effects (the loop's logs take the rig's).
    #[serde(default)]
    effects: Option<String>,
}

/// How the loop chooses what it ships: each candidate (zero-shot, fine-tuned, randomised, the
/// baseline) regulates on the rig itself from a few starts of their own (not the evaluation's),
/// at the rig's judging ε; the most successes win, then the fewest steps. These episodes count
/// in the loop's rig time.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Choice {
    /// Episodes per candidate.
    episodes: usize,
    /// Seed of their initial states.
    starts_seed: u64,
}

impl Default for Choice {
    fn default() -> Self {
        Choice { episodes: 5, starts_seed: 77 }
    }
}

/// Where the calibrated surrogate's held-out error on the rig's logs is still above `above`
/// times its own error on its own rig (what the operators could not say: another camera's
/// projection, less friction), the loop collects `trials` more trials of the rig (protocol
/// test, `seed`) and calibrates again on all of them with the network fine-tuned from the
/// shipped weights (`calibrate --fine-tune-epochs`, the held-out trials judging it), and the
/// policy is fine-tuned on that surrogate. The more trials count in the rig time.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Retrain {
    above: f64,
    trials: usize,
    seed: u64,
    epochs: usize,
}

/// One held-out rig.
#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct Rig {
    name: String,
    /// The twin's effects (`--effects`).
    effects: String,
    /// Another geometry (`--rig-params`), relative to the table file's folder.
    #[serde(default)]
    rig_params: Option<String>,
    /// Also behind the bridge's virtual rig, in real time.
    #[serde(default)]
    bridge: bool,
    /// The rig's own seed (its noise and the twin's draws).
    #[serde(default = "one")]
    seed: u64,
    /// The ε the rig is judged at, mm (0.02; 0.2 where the tracker's noise is 0.1 mm, since at
    /// 0.02 mm the observed distance falls below ε only by chance): the loop's choice, and the
    /// rule it must meet against the ceiling. The table has both ε either way.
    #[serde(default = "judge_default")]
    judge_mm: f64,
}

fn judge_default() -> f64 {
    0.02
}

fn one() -> u64 {
    1
}

/// How a plant is reached: the twin directly, or a virtual rig behind a bridge.
#[derive(Clone, Copy, PartialEq)]
enum Via {
    Twin,
    Bridge,
}

impl Via {
    fn name(self) -> &'static str {
        match self {
            Via::Twin => "twin",
            Via::Bridge => "bridge",
        }
    }
}

/// The controllers evaluated on every rig, in `--agent`'s order: the loop's candidates, then
/// the ceiling (TD3 trained on the rig's own plant).
const AGENTS: [&str; 5] = ["zero-shot", "fine-tuned", "randomised", "baseline", "ceiling"];
/// The loop's candidates: the first of [`AGENTS`].
const CANDIDATES: usize = 4;
/// Where the table shows the loop's row: after the candidates, before the ceiling.
const LOOP_ROW: usize = CANDIDATES;

/// Run a step unless its output `done` exists from the same command (recorded beside it in
/// `.cmd`; `--force`, `--resume` and the bridge's address aside) and is newer than each of its
/// `inputs` (a step whose input was made again runs again); its output goes to `done`'s
/// `.log`. A step that fails leaves no `done`, so a rerun runs it again. Refused once another
/// job has failed. Returns the step's wall time, s, where it ran.
fn step(args: Vec<String>, done: &Path, inputs: &[&Path], abort: &AtomicBool) -> Result<Option<f64>> {
    // The bridge's address changes from run to run (it listens on a free port): not part of it.
    let cmd = args
        .iter()
        .enumerate()
        .filter(|(_, a)| *a != "--force" && *a != "--resume")
        .map(|(i, a)| if i > 0 && args[i - 1] == "--bridge" { "URL" } else { a.as_str() })
        .collect::<Vec<_>>()
        .join(" ");
    let cmd_file = done.with_extension("cmd");
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let fresh = modified(done).is_some_and(|d| inputs.iter().all(|i| modified(i).is_some_and(|m| m <= d)));
    if fresh && std::fs::read_to_string(&cmd_file).is_ok_and(|c| c == cmd) {
        return Ok(None);
    }
    if abort.load(Ordering::Relaxed) {
        bail!("stopped: another step failed");
    }
    let log = done.with_extension("log");
    if let Some(d) = log.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let _ = std::fs::remove_file(done);
    match catheter(&args, Some(&log)) {
        Ok(wall) => {
            std::fs::write(&cmd_file, &cmd).with_context(|| format!("writing {}", cmd_file.display()))?;
            Ok(Some(wall))
        }
        Err(e) => {
            // An evaluation stopped part way still writes its JSON: not a finished step.
            let _ = std::fs::remove_file(done);
            Err(e)
        }
    }
}

/// Seconds recorded for a step (`times.json` in the rig's folder, by step), kept across resumed
/// runs; an unreadable file counts as none.
struct Times {
    path: PathBuf,
    v: BTreeMap<String, f64>,
}

impl Times {
    fn open(dir: &Path) -> Times {
        let path = dir.join("times.json");
        let v = std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
        Times { path, v }
    }
    fn record(&mut self, name: &str, secs: Option<f64>) -> Result<()> {
        if let Some(t) = secs {
            self.v.insert(name.to_string(), t);
            crate::write_json(&self.path, &serde_json::to_value(&self.v)?)?;
        }
        Ok(())
    }
    fn get(&self, name: &str) -> f64 {
        self.v.get(name).copied().unwrap_or(f64::NAN)
    }
    fn forget(&mut self, names: &[&str]) -> Result<()> {
        if names.iter().any(|n| self.v.remove(*n).is_some()) {
            crate::write_json(&self.path, &serde_json::to_value(&self.v)?)?;
        }
        Ok(())
    }
    /// A step that does not always run (the retraining): none counts as 0 s.
    fn get_or_zero(&self, name: &str) -> f64 {
        self.v.get(name).copied().unwrap_or(0.0)
    }
}

/// A bridge serving a virtual rig, stopped when dropped.
struct Bridge {
    child: std::process::Child,
    url: String,
    token: String,
}

impl Bridge {
    /// Start it for `rig` (its geometry from `params`), its messages into `log`.
    fn start(rig: &Rig, params: Option<&Path>, log: &Path) -> Result<Bridge> {
        let exe = std::env::current_exe()?.with_file_name("bridge");
        if !exe.exists() {
            bail!("{} is missing: build it (cargo build --release -p bridge) for the bridge rigs", exe.display());
        }
        let token = format!("sim2real-{}", rig.name);
        let mut c = std::process::Command::new(&exe);
        c.args(["--rig", "virtual", "--listen", "127.0.0.1:0", "--token", &token, "--collect-step-deg", "60", "--first-move", "auto"]);
        c.args(["--effects", &rig.effects, "--seed", &rig.seed.to_string(), "--www", "/nonexistent"]);
        if let Some(p) = params {
            c.arg("--rig-params").arg(p);
        }
        if let Some(d) = log.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let errors = std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let mut to_log = errors.try_clone()?;
        c.stdout(std::process::Stdio::piped()).stderr(errors);
        // The bridge dies with this process, however it ends.
        #[cfg(target_os = "linux")]
        // SAFETY: prctl is async-signal-safe and runs in the child before exec.
        unsafe {
            use std::os::unix::process::CommandExt;
            c.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let mut child = c.spawn().with_context(|| format!("starting {}", exe.display()))?;
        let out = child.stdout.take().expect("piped");
        // Its output into the log; the address it listens on back here.
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            use std::io::Write;
            for l in std::io::BufReader::new(out).lines().map_while(|l| l.ok()) {
                if let Some(rest) = l.strip_prefix("bridge: open http://") {
                    let _ = tx.send(rest.split('/').next().unwrap_or_default().to_string());
                }
                let _ = writeln!(to_log, "{l}");
            }
        });
        let addr = match rx.recv_timeout(std::time::Duration::from_secs(30)) {
            Ok(a) => a,
            Err(_) => {
                let _ = child.kill();
                let _ = child.wait();
                bail!("the bridge for {} did not start listening within 30 s (see {})", rig.name, log.display());
            }
        };
        Ok(Bridge { child, url: format!("ws://{addr}/ws"), token })
    }

    fn args(&self) -> Vec<String> {
        strings(&["--bridge", &self.url, "--token", &self.token])
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Paths and settings shared by every rig's steps.
struct Plan {
    table: Table,
    base: PathBuf,
    out: PathBuf,
    episodes: usize,
    bridge_episodes: usize,
    trials: usize,
    fine_tune: Vec<String>,
    paths: bool,
    /// Episodes per candidate of the loop's choice.
    choice_episodes: usize,
    /// A quick table: the table's trials of logs, reference logs and more logs, all at `trials`.
    quick: bool,
    /// Set when a job has failed: the others stop waiting.
    abort: AtomicBool,
    /// One lock per shared step (the randomised policy, each rig's ceiling): its own job and a
    /// rig that needs it both run it, the second to come finds it done.
    shared: BTreeMap<String, Mutex<()>>,
}

impl Plan {
    fn reference(&self) -> PathBuf {
        self.out.join("reference")
    }
    fn randomised(&self) -> PathBuf {
        self.out.join("randomised").join("td3.safetensors")
    }
    fn rig_dir(&self, rig: &Rig) -> PathBuf {
        self.out.join(&rig.name)
    }
    fn params(&self, rig: &Rig) -> Option<PathBuf> {
        rig.rig_params.as_ref().map(|p| self.base.join(p))
    }
    /// The twin's effects and geometry of `rig` (`collect` and `eval --plant twin`).
    fn twin_args(&self, rig: &Rig) -> Vec<String> {
        let mut a = strings(&["--effects", &rig.effects]);
        if let Some(p) = self.params(rig) {
            a.extend(["--rig-params".to_string(), s(&p)]);
        }
        a
    }

    /// The plant of `rig`'s evaluations: the twin (seeded as the rig), or the rig behind `bridge`.
    fn plant_args(&self, rig: &Rig, bridge: Option<&Bridge>) -> Vec<String> {
        match bridge {
            Some(b) => strings(&["--plant", "rig"]).into_iter().chain(b.args()).collect(),
            None => strings(&["--plant", "twin", "--seed", &rig.seed.to_string()]).into_iter().chain(self.twin_args(rig)).collect(),
        }
    }
    fn ceiling_policy(&self, rig: &Rig) -> PathBuf {
        self.rig_dir(rig).join("td3-ceiling.safetensors")
    }
    fn fine_tuned(&self, rig: &Rig) -> PathBuf {
        self.rig_dir(rig).join("td3-loop.safetensors")
    }

    /// The surrogate's reference logs (`calibrate --sim`), shared by every rig.
    fn reference_logs(&self) -> Result<()> {
        let r = &self.table.reference;
        let dir = self.reference();
        let effects = r.effects.as_deref().unwrap_or("nominal");
        let trials = if self.quick { self.trials } else { r.trials };
        step(
            strings(&[
                "collect",
                "--protocol",
                "test",
                "--trials",
                &trials.to_string(),
                "--seed",
                &r.seed.to_string(),
                "--effects",
                effects,
                "--out",
                &s(&dir),
                "--force",
            ]),
            &dir.join("collect.json"),
            &[],
            &self.abort,
        )?;
        Ok(())
    }

    /// Run the shared step `key` once: whoever comes first runs it, the others wait for it.
    /// Each caller runs the step: the first makes it, the step's cache makes it a no-op for the
    /// later ones. A failure stops every job before the lock is released, so no waiting job
    /// makes it again.
    fn once(&self, key: &str, f: impl FnOnce() -> Result<()>) -> Result<()> {
        let _held = self.shared[key].lock().map_err(|_| anyhow!("stopped: the job running {key} failed"))?;
        if self.abort.load(Ordering::Relaxed) {
            bail!("stopped: another step failed");
        }
        f().inspect_err(|_| self.abort.store(true, Ordering::Relaxed))
    }

    /// The randomised policy (one for every rig); returns its training's wall time, s.
    fn randomised_policy(&self) -> Result<f64> {
        let mut wall = f64::NAN;
        self.once(RANDOMISED, || {
            wall = self.train_randomised()?;
            Ok(())
        })?;
        Ok(wall)
    }

    fn train_randomised(&self) -> Result<f64> {
        let t = &self.table;
        let dir = self.out.join("randomised");
        std::fs::create_dir_all(&dir)?;
        let mut times = Times::open(&dir);
        let mut args = strings(&["train", "td3", "--surrogate", &t.surrogate, "--init", &t.policy, "--randomize", &t.randomize]);
        args.extend(self.fine_tune.iter().cloned());
        args.extend(strings(&["--out", &s(&self.randomised()), "--json", &s(&dir.join("train.json"))]));
        let inputs = [Path::new(&t.surrogate), Path::new(&t.policy)];
        times.record("train", step(args, &dir.join("train.json"), &inputs, &self.abort)?)?;
        Ok(times.get("train"))
    }

    /// The ceiling of `rig`: TD3 fine-tuned from the shipped actor, with the loop's options and
    /// step budget, on the rig's own plant (the twin with its effects and geometry) instead of
    /// a surrogate: what a controller with this observation can reach there, the loop's judge.
    fn ceiling(&self, rig: &Rig) -> Result<()> {
        self.once(&rig.name, || self.train_ceiling(rig))
    }

    fn train_ceiling(&self, rig: &Rig) -> Result<()> {
        let t = &self.table;
        let dir = self.rig_dir(rig);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut args = strings(&["train", "td3", "--plant", "twin"]);
        args.extend(self.twin_args(rig));
        args.extend(strings(&["--surrogate", &t.surrogate, "--init", &t.policy]));
        args.extend(self.fine_tune.iter().cloned());
        args.extend(strings(&["--out", &s(&self.ceiling_policy(rig)), "--json", &s(&dir.join("ceiling.json"))]));
        let params = self.params(rig);
        let mut inputs = vec![Path::new(&t.surrogate), Path::new(&t.policy)];
        inputs.extend(params.as_deref());
        step(args, &dir.join("ceiling.json"), &inputs, &self.abort)?;
        Ok(())
    }

    /// The loop on `rig`: its logs (through `bridge` if given), calibrate, fine-tune.
    fn run_loop(&self, rig: &Rig, bridge: Option<&Bridge>) -> Result<()> {
        let dir = self.rig_dir(rig);
        std::fs::create_dir_all(&dir)?;
        let mut times = Times::open(&dir);
        let (logs, marker) = (dir.join("logs"), dir.join("logs.json"));
        self.collect(rig, bridge, &logs, &marker, self.trials, self.table.logs.seed, "rig", &mut times)?;
        let cal = dir.join("lstm-cal.safetensors");
        let mut calibrate = strings(&[
            "calibrate",
            "--model",
            &self.table.surrogate,
            "--real",
            &s(&logs),
            "--sim",
            &s(&self.reference()),
            "--out",
            &s(&cal),
            "--json",
            &s(&dir.join("calibrate.json")),
        ]);
        calibrate.extend(self.table.calibrate.iter().cloned());
        let reference = self.reference().join("collect.json");
        let inputs = [marker.as_path(), reference.as_path(), Path::new(&self.table.surrogate)];
        times.record("calibrate", step(calibrate, &dir.join("calibrate.json"), &inputs, &self.abort)?)?;
        let cal = match &self.table.retrain {
            Some(r) if self.far(&dir.join("calibrate.json"), r.above)? => self.retrain(rig, bridge, r, &mut times)?,
            // Not retrained this time: an earlier run's more logs and retraining are not the loop's.
            _ => {
                times.forget(&["rig_more", "retrain"])?;
                cal
            }
        };
        let policy = self.fine_tuned(rig);
        let mut train = strings(&["train", "td3", "--surrogate", &s(&cal), "--init", &self.table.policy]);
        train.extend(self.fine_tune.iter().cloned());
        train.extend(strings(&["--out", &s(&policy), "--json", &s(&dir.join("train.json"))]));
        times.record("fine_tune", step(train, &dir.join("train.json"), &[cal.as_path(), Path::new(&self.table.policy)], &self.abort)?)
    }

    /// Collect `trials` test trials of `rig` (seed `seed`) into `logs`, through `bridge` where
    /// there is one; `marker` records that it finished, and their rig time goes to `times` as
    /// `key`.
    #[allow(clippy::too_many_arguments)]
    fn collect(&self, rig: &Rig, bridge: Option<&Bridge>, logs: &Path, marker: &Path, trials: usize, seed: u64, key: &str, times: &mut Times) -> Result<()> {
        let mut collect = strings(&["collect", "--protocol", "test", "--trials", &trials.to_string(), "--seed", &seed.to_string(), "--out", &s(logs)]);
        match bridge {
            Some(b) => collect.extend(b.args()),
            None => collect.extend(self.twin_args(rig)),
        }
        // A collection through the bridge that was interrupted resumes; otherwise start afresh.
        collect.push(if bridge.is_some() && logs.join("collect.json").exists() { "--resume" } else { "--force" }.into());
        // The marker is written after the step, so a .cmd without the marker reruns it.
        let params = self.params(rig);
        let wall = step(collect, marker, params.as_slice().iter().map(PathBuf::as_path).collect::<Vec<_>>().as_slice(), &self.abort)?;
        if wall.is_some() {
            let samples = read_report::<CollectRecord>(&logs.join("collect.json"))?.samples() as f64;
            // On the twin the logs' own duration; through the bridge, what the collection took,
            // and never less than the logs' duration (a resumed collection's wall time is only
            // its last part's).
            let duration_s = samples * catheter_core::rig::PERIOD_S;
            let rig_s = if bridge.is_some() { wall.unwrap_or(0.0).max(duration_s) } else { duration_s };
            times.record(key, Some(rig_s))?;
            crate::write_json(marker, &json!({"wall_s": wall, "rig_s": rig_s}))?;
        }
        Ok(())
    }

    /// Whether a calibration left the surrogate's held-out error on the rig above `above` times
    /// its own error on its own rig (the reference logs' held-out RMSE).
    fn far(&self, calibrate_json: &Path, above: f64) -> Result<bool> {
        let c = read_json(calibrate_json)?;
        let after = c["held_rmse_after_mm"].as_f64();
        let own = c["diagnosis"]["reference_rmse_mm"].as_f64();
        match (after, own) {
            (Some(a), Some(o)) => Ok(a > above * o),
            _ => bail!("{}: no held_rmse_after_mm or diagnosis.reference_rmse_mm", calibrate_json.display()),
        }
    }

    /// Past the operators ([`Retrain`]): more logs of the rig, and the surrogate calibrated on
    /// all of them with its network fine-tuned. Returns the surrogate's file.
    fn retrain(&self, rig: &Rig, bridge: Option<&Bridge>, r: &Retrain, times: &mut Times) -> Result<PathBuf> {
        let dir = self.rig_dir(rig);
        let (more, marker) = (dir.join("logs-more"), dir.join("logs-more.json"));
        self.collect(rig, bridge, &more, &marker, if self.quick { self.trials } else { r.trials }, r.seed, "rig_more", times)?;
        // Both collections in one folder, each file under its collection's name.
        let all = dir.join("logs-retrain");
        let made = all.join("made.json");
        let first = dir.join("logs.json");
        let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
        if !modified(&made).is_some_and(|m| [&first, &marker].iter().all(|k| modified(k).is_some_and(|k| k <= m))) {
            let _ = std::fs::remove_dir_all(&all);
            std::fs::create_dir_all(&all).with_context(|| format!("creating {}", all.display()))?;
            for (from, prefix) in [(dir.join("logs"), "logs"), (more.clone(), "more")] {
                for f in crate::check::csv_files(&from)? {
                    let name = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                    std::fs::copy(&f, all.join(format!("{prefix}-{name}"))).with_context(|| format!("copying {}", f.display()))?;
                }
            }
            crate::write_json(&made, &json!({"from": ["logs", "logs-more"]}))?;
        }
        let out = dir.join("lstm-retrained.safetensors");
        let mut calibrate = strings(&["calibrate", "--model", &self.table.surrogate, "--real", &s(&all), "--sim", &s(&self.reference())]);
        calibrate.extend(self.table.calibrate.iter().cloned());
        set_option(&mut calibrate, "--fine-tune-epochs", &r.epochs.to_string());
        calibrate.extend(strings(&["--out", &s(&out), "--json", &s(&dir.join("retrain.json"))]));
        let reference = self.reference().join("collect.json");
        let inputs = [made.as_path(), first.as_path(), marker.as_path(), reference.as_path(), Path::new(&self.table.surrogate)];
        times.record("retrain", step(calibrate, &dir.join("retrain.json"), &inputs, &self.abort)?)?;
        Ok(out)
    }

    /// The first `n` of [`AGENTS`] for `rig`, as `--agent` takes them.
    fn agents(&self, rig: &Rig, n: usize) -> String {
        let all = [self.table.policy.clone(), s(&self.fine_tuned(rig)), s(&self.randomised()), "baseline".into(), s(&self.ceiling_policy(rig))];
        all[..n].join(",")
    }

    /// What an evaluation of the first `n` of [`AGENTS`] on `rig` reads: their policy files,
    /// the surrogate (the observation's scaling, the baseline's model) and the rig's geometry.
    fn agent_inputs(&self, rig: &Rig, n: usize) -> Vec<PathBuf> {
        let files = [Some(PathBuf::from(&self.table.policy)), Some(self.fine_tuned(rig)), Some(self.randomised()), None, Some(self.ceiling_policy(rig))];
        files[..n].iter().flatten().cloned().chain([PathBuf::from(&self.table.surrogate)]).chain(self.params(rig)).collect()
    }

    /// The loop's last step: its candidates regulate on the rig itself (through `bridge` where
    /// there is one), as [`Choice`] says; the rig time it took is the loop's too.
    fn choose(&self, rig: &Rig, bridge: Option<&Bridge>) -> Result<()> {
        let dir = self.rig_dir(rig);
        let c = &self.table.choice;
        let mut args = strings(&["eval", "regulation", "--agent", &self.agents(rig, CANDIDATES), "--surrogate", &self.table.surrogate]);
        args.extend(strings(&[
            "--episodes",
            &self.choice_episodes.to_string(),
            "--starts-seed",
            &c.starts_seed.to_string(),
            "--epsilon",
            &rig.judge_mm.to_string(),
        ]));
        args.extend(self.plant_args(rig, bridge));
        let done = dir.join("choice.json");
        args.extend(strings(&["--json", &s(&done)]));
        let inputs = self.agent_inputs(rig, CANDIDATES);
        let wall = step(args, &done, &inputs.iter().map(PathBuf::as_path).collect::<Vec<_>>(), &self.abort)?;
        if let Some(w) = wall {
            let report = read_report::<RegulationReport<Episode>>(&done)?;
            let steps: usize = report.results.iter().flat_map(|r| &r.episodes).map(|e| e.steps).sum();
            Times::open(&dir).record("choice_rig", Some(if bridge.is_some() { w } else { steps as f64 * catheter_core::rig::PERIOD_S }))?;
        }
        Ok(())
    }

    /// The evaluations of `rig` on one plant.
    fn evaluate(&self, rig: &Rig, via: Via, bridge: Option<&Bridge>) -> Result<()> {
        let dir = self.rig_dir(rig);
        let plant = self.plant_args(rig, bridge);
        let common = |what: &[&str], json_name: String| -> Vec<String> {
            let mut a = strings(&["eval"]);
            a.extend(strings(what));
            a.extend(strings(&["--agent", &self.agents(rig, AGENTS.len()), "--surrogate", &self.table.surrogate]));
            a.extend(plant.iter().cloned());
            a.extend(strings(&["--json", &s(&dir.join(&json_name))]));
            a
        };
        let inputs = self.agent_inputs(rig, AGENTS.len());
        let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        for eps in ["0.02", "0.2"] {
            let name = format!("regulation-{}-{eps}.json", via.name());
            let n = if via == Via::Bridge { self.bridge_episodes } else { self.episodes };
            step(common(&["regulation", "--episodes", &n.to_string(), "--epsilon", eps], name.clone()), &dir.join(&name), &inputs, &self.abort)?;
        }
        if self.paths {
            for path in ["line", "half-sine"] {
                let name = format!("path-{}-{path}.json", via.name());
                step(common(&["path", "--path", path], name.clone()), &dir.join(&name), &inputs, &self.abort)?;
            }
        }
        Ok(())
    }

    /// Everything for one rig: the loop and its choice, then the evaluations (both ways for a
    /// bridge rig).
    fn rig(&self, rig: &Rig) -> Result<()> {
        let params = self.params(rig);
        let bridge = if rig.bridge { Some(Bridge::start(rig, params.as_deref(), &self.rig_dir(rig).join("bridge.log"))?) } else { None };
        self.run_loop(rig, bridge.as_ref())?;
        self.randomised_policy()?;
        self.choose(rig, bridge.as_ref())?;
        self.ceiling(rig)?;
        self.evaluate(rig, Via::Twin, None)?;
        if let Some(b) = &bridge {
            self.evaluate(rig, Via::Bridge, Some(b))?;
        }
        Ok(())
    }
}

/// The shared step of the randomised policy ([`Plan::once`]).
const RANDOMISED: &str = "randomised";

/// One row of the table.
#[derive(serde::Serialize, Clone)]
struct Row {
    rig: String,
    via: String,
    row: String,
    /// The loop's row: the candidate it chose.
    chosen: Option<String>,
    episodes: usize,
    success_002: f64,
    success_02: f64,
    steps: f64,
    final_error_mm: f64,
    line_mm: Option<f64>,
    half_sine_mm: Option<f64>,
    rig_s: Option<f64>,
    compute_s: Option<f64>,
    /// The loop's row: whether it meets the rule against the ceiling ([`judge`]).
    rule: Option<String>,
}

/// Success rate, mean steps and mean final distance (mm) of the successes, over the first
/// `n` episodes of one agent's regulation results.
fn regulation_stats(result: &RegulationResult<Episode>, n: usize) -> (f64, f64, f64) {
    let eps: Vec<&Episode> = result.episodes.iter().take(n).collect();
    let ok: Vec<&Episode> = eps.iter().copied().filter(|e| e.success).collect();
    let mean = |f: &dyn Fn(&Episode) -> f64| if ok.is_empty() { f64::NAN } else { ok.iter().map(|e| f(e)).sum::<f64>() / ok.len() as f64 };
    let steps = mean(&|e| e.steps as f64);
    let dist = mean(&|e| e.final_error_mm[0].hypot(e.final_error_mm[1]));
    (ok.len() as f64 / eps.len().max(1) as f64, steps, dist)
}

/// The candidate a choice ships, by index: the most successes, then the fewest mean steps to
/// them, then the smallest mean final distance over every episode; a tie goes to the earlier
/// of [`AGENTS`] (what the lab already has before what the loop made).
fn chosen(report: &RegulationReport<Episode>) -> usize {
    let key = |r: &RegulationResult<Episode>| {
        let ok = r.episodes.iter().filter(|e| e.success).count();
        let (_, steps, _) = regulation_stats(r, usize::MAX);
        let dist = r.episodes.iter().map(|e| e.final_error_mm[0].hypot(e.final_error_mm[1])).sum::<f64>() / r.episodes.len().max(1) as f64;
        (std::cmp::Reverse(ok), if steps.is_finite() { steps } else { f64::INFINITY }, dist)
    };
    let keys: Vec<_> = report.results.iter().map(key).collect();
    (0..keys.len())
        .min_by(|&a, &b| {
            let (ka, kb) = (&keys[a], &keys[b]);
            ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1)).then(ka.2.total_cmp(&kb.2)).then(a.cmp(&b))
        })
        .unwrap_or(0)
}

/// Success at the rig's judging ε (the table runs 0.02 and 0.2 mm).
fn judged(r: &Row, judge_mm: f64) -> f64 {
    if judge_mm >= 0.2 {
        r.success_02
    } else {
        r.success_002
    }
}

/// The rule the loop meets on a rig, at its judging ε, against the rows of [`AGENTS`]: where
/// the ceiling reaches 98 % the loop does too, elsewhere it comes within 5 points of it, and
/// it never falls below the zero-shot policy or the baseline. `met`, or what it missed.
fn judge(loop_row: &Row, agents: &[Row], judge_mm: f64) -> String {
    // Rates are counts over episodes: a tolerance keeps "exactly 5 points" within.
    const TOL: f64 = 1e-9;
    let at = |name: &str| agents.iter().find(|r| r.row == name).map_or(f64::NAN, |r| judged(r, judge_mm));
    let (l, ceiling) = (judged(loop_row, judge_mm), at("ceiling"));
    let mut missed = Vec::new();
    if ceiling >= 0.98 - TOL && l < 0.98 - TOL {
        missed.push(format!("the ceiling reaches {:.1} %, the loop {:.1} %", 100.0 * ceiling, 100.0 * l));
    } else if ceiling < 0.98 - TOL && l < ceiling - 0.05 - TOL {
        missed.push(format!("more than 5 points below the ceiling's {:.1} %", 100.0 * ceiling));
    }
    for name in ["zero-shot", "baseline"] {
        if l < at(name) - TOL {
            missed.push(format!("below the {name}'s {:.1} %", 100.0 * at(name)));
        }
    }
    let eps = if judge_mm >= 0.2 { "0.2" } else { "0.02" };
    if missed.is_empty() {
        format!("met at {eps} mm")
    } else {
        format!("missed at {eps} mm: {}", missed.join("; "))
    }
}

/// The rows of `rig` on the plant `via`, over the first `n` regulation episodes; `label`
/// names the plant in the table.
fn rows_of(plan: &Plan, rig: &Rig, via: Via, n: usize, label: String, randomised_s: f64) -> Result<Vec<Row>> {
    let dir = plan.rig_dir(rig);
    let reg = |eps: &str| read_report::<RegulationReport<Episode>>(&dir.join(format!("regulation-{}-{eps}.json", via.name())));
    let (r002, r02) = (reg("0.02")?, reg("0.2")?);
    for (v, eps) in [(&r002, "0.02"), (&r02, "0.2")] {
        if v.results.len() != AGENTS.len() || v.stopped.is_some() {
            bail!("{}: regulation at {eps} mm on the {} did not finish all {} controllers; delete it and run again", dir.display(), via.name(), AGENTS.len());
        }
    }
    let choice = read_report::<RegulationReport<Episode>>(&dir.join("choice.json"))?;
    if choice.results.len() != CANDIDATES || choice.stopped.is_some() {
        bail!("{}: the loop's choice did not finish its {CANDIDATES} candidates; delete choice.json and run again", dir.display());
    }
    let pick = chosen(&choice);
    // A path evaluation that is not there (none in a quick table) shows as "-".
    let path = |p: &str| -> Result<Option<PathReport>> {
        let file = dir.join(format!("path-{}-{p}.json", via.name()));
        if plan.paths && file.exists() {
            read_report(&file).map(Some)
        } else {
            Ok(None)
        }
    };
    let (line, sine) = (path("line")?, path("half-sine")?);
    let times = Times::open(&dir);
    let ceiling_s = read_report::<PolicyTrainReport>(&dir.join("ceiling.json"))?.provenance.wall_s;
    let mean_path = |v: &Option<PathReport>, i: usize| v.as_ref().and_then(|v| v.results.get(i)).map(|r| r.mean_error_mm).filter(|x| !x.is_nan());
    let agents: Vec<Row> = AGENTS
        .iter()
        .enumerate()
        .map(|(i, &row)| {
            let (success_002, steps, final_error_mm) = regulation_stats(&r002.results[i], n);
            Row {
                rig: rig.name.clone(),
                via: label.clone(),
                row: row.to_string(),
                chosen: None,
                success_002,
                success_02: regulation_stats(&r02.results[i], n).0,
                steps,
                final_error_mm,
                episodes: n.min(r002.results[i].episodes.len()),
                line_mm: mean_path(&line, i),
                half_sine_mm: mean_path(&sine, i),
                rig_s: None,
                compute_s: match row {
                    "fine-tuned" => Some(times.get("calibrate") + times.get_or_zero("retrain") + times.get("fine_tune")),
                    "randomised" => Some(randomised_s),
                    "ceiling" => Some(ceiling_s),
                    _ => None,
                },
                rule: None,
            }
        })
        .collect();
    let c = &agents[pick];
    let mut looped = Row {
        rig: c.rig.clone(),
        via: c.via.clone(),
        row: "loop".into(),
        chosen: Some(AGENTS[pick].to_string()),
        rig_s: Some(times.get("rig") + times.get_or_zero("rig_more") + times.get("choice_rig")),
        compute_s: Some(times.get("calibrate") + times.get_or_zero("retrain") + times.get("fine_tune")),
        rule: None,
        ..c.clone()
    };
    looped.rule = Some(judge(&looped, &agents, rig.judge_mm));
    let mut rows = agents;
    rows.insert(LOOP_ROW, looped);
    Ok(rows)
}

fn fmt(x: Option<f64>, d: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.d$}"),
        _ => "-".into(),
    }
}

/// The table as Markdown.
fn markdown(rows: &[Row]) -> String {
    let mut t = String::from(
        "| rig | plant | controller | episodes | success 0.02 mm | success 0.2 mm | steps | final error mm | line ē mm | half-sine ē mm | rig time s | compute s | against the ceiling |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let controller = match &r.chosen {
            Some(c) => format!("{} ({c})", r.row),
            None => r.row.clone(),
        };
        t.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} % | {:.1} % | {} | {} | {} | {} | {} | {} | {} |\n",
            r.rig,
            r.via,
            controller,
            r.episodes,
            100.0 * r.success_002,
            100.0 * r.success_02,
            fmt(Some(r.steps), 1),
            fmt(Some(r.final_error_mm), 3),
            fmt(r.line_mm, 3),
            fmt(r.half_sine_mm, 3),
            fmt(r.rig_s, 0),
            fmt(r.compute_s, 0),
            r.rule.as_deref().unwrap_or("-"),
        ));
    }
    t
}

/// `--name value` in `args`: the value replaced where the option is given, else appended.
fn set_option(args: &mut Vec<String>, name: &str, value: &str) {
    let joined = format!("{name}=");
    args.retain(|a| !a.starts_with(&joined));
    match args.iter().position(|a| a == name) {
        Some(i) if i + 1 < args.len() => args[i + 1] = value.to_string(),
        _ => args.extend(strings(&[name, value])),
    }
}

/// Run `jobs` closures on `n` threads, in order; the first error sets `abort` and stops the
/// rest.
fn pool(n: usize, abort: &AtomicBool, jobs: Vec<Box<dyn FnOnce() -> Result<()> + Send + '_>>) -> Result<()> {
    let queue = Mutex::new(jobs.into_iter().collect::<std::collections::VecDeque<_>>());
    let failed: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|sc| {
        for _ in 0..n.max(1) {
            sc.spawn(|| loop {
                if failed.lock().expect("lock").is_some() {
                    return;
                }
                let Some(job) = queue.lock().expect("lock").pop_front() else { return };
                if let Err(e) = job() {
                    abort.store(true, Ordering::Relaxed);
                    failed.lock().expect("lock").get_or_insert(e);
                }
            });
        }
    });
    match failed.into_inner().expect("lock") {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

pub fn run(a: Args) -> Result<ExitCode> {
    let text = std::fs::read_to_string(&a.rigs).with_context(|| format!("reading {}", a.rigs.display()))?;
    let table: Table = serde_json::from_str(&text).map_err(|e| anyhow!("{}:{}:{}: {e}", a.rigs.display(), e.line(), e.column()))?;
    let base = a.rigs.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut seen = std::collections::HashSet::new();
    for r in &table.rigs {
        let ok = !r.name.is_empty() && r.name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c)) && !r.name.starts_with('.');
        if !ok || ["reference", "randomised"].contains(&r.name.as_str()) || !seen.insert(r.name.clone()) {
            bail!("{}: rig name '{}': names are unique, of letters, digits, '.', '_' and '-', and not 'reference' or 'randomised'", a.rigs.display(), r.name);
        }
    }
    if let Some(n) = a.only.iter().find(|n| !seen.contains(*n)) {
        bail!("--only {n}: {} has no such rig (it has {})", a.rigs.display(), table.rigs.iter().map(|r| r.name.as_str()).collect::<Vec<_>>().join(", "));
    }
    let rigs: Vec<Rig> = table.rigs.iter().filter(|r| a.only.is_empty() || a.only.contains(&r.name)).cloned().collect();
    for r in &rigs {
        catheter_core::rig::effects::Effects::parse(&r.effects).map_err(|e| anyhow!("{}: rig {}: effects: {e}", a.rigs.display(), r.name))?;
        if let Some(p) = &r.rig_params {
            catheter_core::rig::geometry::RigGeometry::read(&base.join(p)).map_err(|e| anyhow!("{}: rig {}: {e}", a.rigs.display(), r.name))?;
        }
    }
    if let Some(r) = rigs.iter().find(|r| r.judge_mm != 0.02 && r.judge_mm != 0.2) {
        bail!("{}: rig {}: judge_mm {}: the table runs ε = 0.02 and 0.2 mm, judge at one of them", a.rigs.display(), r.name, r.judge_mm);
    }
    let choice_episodes = table.choice.episodes;
    if choice_episodes == 0 {
        bail!("{}: choice.episodes: the loop's choice needs at least one episode per candidate", a.rigs.display());
    }
    let mut fine_tune = table.fine_tune.clone();
    let (trials, episodes) = if a.quick { (4, 3) } else { (table.logs.trials, a.episodes) };
    if a.quick {
        set_option(&mut fine_tune, "--steps", "2000");
        set_option(&mut fine_tune, "--actor-warmup", "500");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let plan = Arc::new(Plan {
        table,
        base,
        out: a.out.clone(),
        episodes,
        bridge_episodes: a.bridge_episodes.min(episodes),
        trials,
        fine_tune,
        paths: !a.quick,
        choice_episodes: if a.quick { 2 } else { choice_episodes },
        quick: a.quick,
        abort: AtomicBool::new(false),
        shared: rigs.iter().map(|r| r.name.clone()).chain([RANDOMISED.to_string()]).map(|k| (k, Mutex::new(()))).collect(),
    });
    let randomised_s = Mutex::new(f64::NAN);
    {
        let mut jobs: Vec<Box<dyn FnOnce() -> Result<()> + Send + '_>> = Vec::new();
        // The bridge rigs first: they wait on the clock while the others compute. The shared
        // steps next (a rig that needs one first runs it itself), then the other rigs.
        let (bridged, plain): (Vec<Rig>, Vec<Rig>) = rigs.iter().cloned().partition(|r| r.bridge);
        for r in bridged.iter().cloned() {
            let p = plan.clone();
            jobs.push(Box::new(move || p.rig(&r).with_context(|| format!("rig {}", r.name))));
        }
        let p = plan.clone();
        let rs = &randomised_s;
        jobs.push(Box::new(move || {
            *rs.lock().expect("lock") = p.randomised_policy()?;
            Ok(())
        }));
        for r in rigs.iter().cloned() {
            let p = plan.clone();
            jobs.push(Box::new(move || p.ceiling(&r).with_context(|| format!("ceiling of rig {}", r.name))));
        }
        for r in plain {
            let p = plan.clone();
            jobs.push(Box::new(move || p.rig(&r).with_context(|| format!("rig {}", r.name))));
        }
        // The reference logs are needed by every loop: made before the pool starts.
        plan.reference_logs()?;
        pool(a.jobs, &plan.abort, jobs)?;
    }
    let randomised_s = *randomised_s.lock().expect("lock");
    let mut rows = Vec::new();
    for r in &rigs {
        rows.extend(rows_of(&plan, r, Via::Twin, plan.episodes, "twin".into(), randomised_s)?);
        if r.bridge {
            let n = plan.bridge_episodes;
            rows.extend(rows_of(&plan, r, Via::Bridge, n, "bridge".into(), randomised_s)?);
            // The same first starts on the twin, to compare the two ways.
            if n < plan.episodes {
                rows.extend(rows_of(&plan, r, Via::Twin, n, format!("twin, first {n}"), randomised_s)?);
            }
        }
    }
    let md = markdown(&rows);
    println!("{md}");
    std::fs::write(a.out.join("table.md"), &md).with_context(|| format!("writing {}", a.out.join("table.md").display()))?;
    crate::write_json(&a.out.join("table.json"), &json!({"rigs": a.rigs.display().to_string(), "episodes": episodes, "trials": trials, "rows": rows}))?;
    println!("wrote {} and table.json", a.out.join("table.md").display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use catheter_core::rig::ServoCommand;

    fn episode(success: bool, steps: usize, error_mm: f64) -> Episode {
        Episode { start: ServoCommand::new(0.0, 0.0), success, steps, min_steps: 1, final_error_mm: [error_mm, 0.0], trajectory_mm: Vec::new() }
    }

    fn result(episodes: Vec<Episode>) -> RegulationResult<Episode> {
        RegulationResult { agent: "a".into(), summary: serde_json::Value::Null, episodes, lattice: None }
    }

    fn report(results: Vec<RegulationResult<Episode>>) -> RegulationReport<Episode> {
        RegulationReport { plant: "twin".into(), noise: false, epsilon_mm: 0.02, goal_mm: [20.0, -10.0], results, stopped: None }
    }

    #[test]
    fn the_choice_takes_the_most_successes_then_the_fewest_steps_and_a_tie_goes_first() {
        let ok = |steps| episode(true, steps, 0.01);
        let miss = |e| episode(false, 150, e);
        // Two successes beat one, whatever the steps.
        let r =
            report(vec![result(vec![ok(90), miss(1.0)]), result(vec![ok(30), ok(80)]), result(vec![ok(20), miss(0.1)]), result(vec![miss(0.5), miss(0.5)])]);
        assert_eq!(chosen(&r), 1);
        // As many successes: the fewer mean steps; equal in everything: the earlier.
        let r = report(vec![result(vec![ok(60), ok(60)]), result(vec![ok(40), ok(50)]), result(vec![ok(45), ok(45)]), result(vec![ok(45), ok(45)])]);
        assert_eq!(chosen(&r), 1);
        let r = report(vec![result(vec![ok(50)]), result(vec![ok(50)]), result(vec![ok(70)]), result(vec![ok(50)])]);
        assert_eq!(chosen(&r), 0, "a tie goes to what the lab already had");
        // None succeeds: the smallest mean final distance.
        let r = report(vec![result(vec![miss(2.0)]), result(vec![miss(0.3)]), result(vec![miss(0.9)]), result(vec![miss(0.4)])]);
        assert_eq!(chosen(&r), 1);
    }

    fn row(name: &str, s002: f64, s02: f64) -> Row {
        Row {
            rig: "r".into(),
            via: "twin".into(),
            row: name.into(),
            chosen: None,
            episodes: 30,
            success_002: s002,
            success_02: s02,
            steps: 50.0,
            final_error_mm: 0.01,
            line_mm: None,
            half_sine_mm: None,
            rig_s: None,
            compute_s: None,
            rule: None,
        }
    }

    fn agents(zero: f64, baseline: f64, ceiling: f64) -> Vec<Row> {
        vec![
            row("zero-shot", zero, 1.0),
            row("fine-tuned", 0.5, 1.0),
            row("randomised", 0.5, 1.0),
            row("baseline", baseline, 1.0),
            row("ceiling", ceiling, 1.0),
        ]
    }

    #[test]
    fn the_rule_against_the_ceiling_the_zero_shot_policy_and_the_baseline() {
        let l = |s| row("loop", s, 1.0);
        // The ceiling reaches 98 %: so must the loop.
        assert_eq!(judge(&l(1.0), &agents(0.4, 0.7, 1.0), 0.02), "met at 0.02 mm");
        assert!(judge(&l(0.9), &agents(0.4, 0.7, 1.0), 0.02).starts_with("missed at 0.02 mm: the ceiling reaches 100.0 %, the loop 90.0 %"));
        // Below 98 %: within 5 points of it, exactly 5 included (counts over episodes).
        assert_eq!(judge(&l(7.0 / 20.0), &agents(0.1, 0.1, 8.0 / 20.0), 0.02), "met at 0.02 mm");
        assert!(judge(&l(0.30), &agents(0.1, 0.1, 0.40), 0.02).contains("more than 5 points below the ceiling's 40.0 %"));
        // Never below what the lab had, even where the ceiling is low.
        let j = judge(&l(0.5), &agents(0.6, 0.7, 0.52), 0.02);
        assert!(j.contains("below the zero-shot's 60.0 %") && j.contains("below the baseline's 70.0 %"), "{j}");
        // Judged at 0.2 mm where the rig says so.
        assert_eq!(judge(&row("loop", 0.0, 1.0), &agents(0.9, 0.9, 1.0), 0.2), "met at 0.2 mm");
    }
}
