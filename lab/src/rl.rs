//! `catheter train dqn|td3`, `catheter eval regulation|path`: thin front ends over
//! `catheter_core::{env, agents, tasks}`.

use anyhow::{anyhow, bail, Context, Result};
use catheter_core::agents::dqn::{self, DqnConfig};
use catheter_core::agents::policy::{self, Policy, PolicyFile};
use catheter_core::agents::td3::{self, Td3Config};
use catheter_core::agents::{catheter_actions_with, check_levels, CatheterRl, Controller, NoiseSchedule, Progress, RlEnv, Selection, PAPER_LEVELS_DEG};
use catheter_core::diagnose::randomize::Randomization;
use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, ObsRange, Plant, RandomizedPlant, SurrogatePlant, SurrogateTrialPlant, TwinPlant};
use catheter_core::lattice;
use catheter_core::link::{AgentKind, PlantKind, Setup, TaskKind};
use catheter_core::rig::effects::Effects;
use catheter_core::rig::geometry::RigGeometry;
use catheter_core::rig::{RigParams, Twin};
use catheter_core::runner::{self, AnyPlant};
use catheter_core::surrogate::Surrogate;
use catheter_core::tasks::{self, Evaluate, PathKind, PathRule};
use catheter_wire::reports::{
    Lattice, PathAgentResult, PathReport, PolicyProvenance, PolicySelection, PolicyTrainReport, RegulationReport, RegulationResult, TrainProgress,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The shipped policies.
pub const DEFAULT_DQN: &str = "models/dqn.safetensors";
/// The shipped TD3 actor.
pub const DEFAULT_TD3: &str = "models/td3.safetensors";

/// The options of `catheter train dqn` and `catheter train td3` both take.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Surrogate model file the environment runs.
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_MODEL)]
    surrogate: PathBuf,
    /// Policy file to write (safetensors).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Environment steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of the weights, exploration, replay sampling and episodes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the training report (config, episodes, wall time) as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Observation noise: σ = 0.3 mm until this fraction of the steps, then down linearly to 0
    /// at --noise-to; 1 keeps the paper's σ throughout.
    #[arg(long, default_value_t = 1.0)]
    noise_from: f64,
    /// Fraction of the steps at which the noise reaches 0.
    #[arg(long, default_value_t = 1.0)]
    noise_to: f64,
    /// ε of the training episodes, mm: an episode terminates (and stops costing) once the tip
    /// is this close to its goal. Validation and evaluation keep their own ε.
    #[arg(long, value_name = "MM", default_value_t = EnvConfig::default().epsilon_mm)]
    epsilon: f64,
    /// Domain randomisation: each training episode draws these command operators' parameters
    /// from their ranges and runs the surrogate with them in place, e.g.
    /// `latency:s=0..0.3,deadband:deg=0..2` (operators latency:s, backlash:deg, deadband:deg,
    /// gain:percent, offset:deg, each on servo=1 unless `:servo=3`). The validation episodes
    /// draw theirs too (from their own seeds), so the policy kept is the best on the ranges.
    #[arg(long, value_name = "SPEC")]
    randomize: Option<String>,
    /// The plant it trains and is validated on: the surrogate (the paper's), or the physics
    /// twin (`twin`, with --effects and --rig-params): a controller that learns on the rig
    /// itself, the best this observation can reach there (the sim-to-real table's ceiling).
    /// The surrogate still scales the observation; on the twin, the goals are where it settles.
    #[arg(long, default_value = "surrogate", value_name = "surrogate|twin")]
    plant: String,
    /// Effects of the twin plant (as `catheter collect --effects`).
    #[arg(long, default_value = "nominal", value_parser = Effects::parse)]
    effects: Effects,
    /// The twin plant of another rig: its geometry from a JSON file (as `catheter collect
    /// --rig-params`); the effects apply on top.
    #[arg(long, value_name = "FILE", value_parser = crate::parse_rig_geometry)]
    rig_params: Option<RigGeometry>,
}

/// Train the DQN on the surrogate (the paper's environment: random start, random
/// reachable goal, σ = 0.3 mm noise on the observed position, Tmax = 150 steps; 60,000 steps by
/// default). Hyperparameters are the paper's where it gives them (see
/// `catheter_core::agents::{dqn, td3}`). Every 5000 steps the policy is scored on 30
/// noise-free validation episodes (their own seed, never the evaluation's) and the best by mean
/// final distance is written; the policy file records the config, seed, selection and wall time.
#[derive(clap::Args)]
pub struct DqnArgs {
    #[command(flatten)]
    common: TrainArgs,
    /// Double DQN targets (the online network picks the next action, the target network
    /// values it).
    #[arg(long)]
    double: bool,
    /// The step sizes per servo, deg, ascending; each servo gets 0 and each size either way
    /// (the paper's 1,2,3,4,5 gives its 11 levels, 1 deg apart). Finer sizes (e.g.
    /// 0.05,0.2,1,2.5,5: still 11 levels and 121 actions) depart from the paper.
    #[arg(long, value_name = "DEG,...", value_delimiter = ',', default_values_t = PAPER_LEVELS_DEG)]
    levels: Vec<f32>,
}

/// Train the TD3 on the surrogate (the paper's environment: random start, random
/// reachable goal, σ = 0.3 mm noise on the observed position, Tmax = 150 steps; 60,000 steps by
/// default). Hyperparameters are the paper's where it gives them (see
/// `catheter_core::agents::{dqn, td3}`). Every 5000 steps the policy is scored on 30
/// noise-free validation episodes (their own seed, never the evaluation's) and the best by mean
/// final distance is written; the policy file records the config, seed, selection and wall time.
#[derive(clap::Args)]
pub struct Td3Args {
    #[command(flatten)]
    common: TrainArgs,
    /// Anchor the actor at the goal, μ(s) = tanh(f(s) - f(s*)) with s* = [Xg, Yg, Xg, Yg], so
    /// that the action at the goal is exactly zero (our addition to the paper's actor; the
    /// same 4-256-256-2 network, run twice).
    #[arg(long)]
    anchor_goal: bool,
    /// Fine-tune this policy (e.g. the shipped one on a calibrated surrogate) instead of
    /// starting from random weights. The critics start afresh; the actor acts from the first
    /// step (no random steps) and waits --actor-warmup critic steps before it moves. The policy
    /// itself is scored first, so the file written is never worse on validation.
    #[arg(long, value_name = "POLICY")]
    init: Option<PathBuf>,
    /// The agent's last K actions in its observation, newest first (0: the paper's [X, Y, Xg,
    /// Yg]). A latency of d periods makes the paper's observation miss the commands still on
    /// their way; K >= d gives them back. A narrower --init actor is widened with zero weights
    /// for them, so it starts acting as it did.
    #[arg(long, value_name = "K", default_value_t = 0)]
    last_actions: usize,
    /// Critic steps after learning starts before the actor moves (default 10000 with --init,
    /// 0 without).
    #[arg(long, value_name = "N")]
    actor_warmup: Option<usize>,
}

/// Which controller `catheter train` trains, with its options.
pub enum Algorithm {
    /// The paper's DQN.
    Dqn(DqnArgs),
    /// The paper's TD3.
    Td3(Td3Args),
}

impl Algorithm {
    fn common(&self) -> &TrainArgs {
        match self {
            Algorithm::Dqn(d) => &d.common,
            Algorithm::Td3(t) => &t.common,
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Algorithm::Dqn(_) => "dqn",
            Algorithm::Td3(_) => "td3",
        }
    }
}

/// Default environment steps.
pub const DQN_STEPS: usize = 60_000;
/// Default environment steps.
pub const TD3_STEPS: usize = 60_000;

fn bar(total: usize) -> ProgressBar {
    ProgressBar::new(total as u64)
        .with_style(ProgressStyle::with_template("{bar:30} {pos}/{len} steps {msg} [{elapsed_precise}, {eta} left]").expect("template"))
}

fn report(bar: &ProgressBar, p: &Progress, history: &mut Vec<Progress>) {
    bar.set_position(p.step as u64);
    bar.set_message(format!("ep {} return {:.1} (mean {:.1}) success {:.0} %", p.episodes, p.last_return, p.mean_return, 100.0 * p.success_rate));
    if bar.is_hidden() && p.episodes.is_multiple_of(50) {
        println!(
            "step {:>7}/{}: episode {:>5} return {:>9.1} mean of 20 {:>9.1} success {:>3.0} %",
            p.step,
            p.total_steps,
            p.episodes,
            p.last_return,
            p.mean_return,
            100.0 * p.success_rate
        );
    }
    history.push(p.clone());
}

/// Validation episodes scored during training (random starts and goals from their own seed,
/// no noise): the best policy by mean final distance is the one written.
const VALIDATION_EPISODES: usize = 30;
const VALIDATION_EVERY: usize = 5000;
const VALIDATION_SEED: u64 = 0x7a11d;

/// The twin of `rig` seeded `seed`, and another of it that draws the goals (the points the rig
/// itself reaches: another geometry or camera reaches others than the surrogate; it is reseeded
/// from each episode's seed).
fn twins(rig: &RigParams, seed: u64) -> (TwinPlant, TwinPlant) {
    (TwinPlant { twin: Twin::new(rig.clone(), seed) }, TwinPlant { twin: Twin::new(rig.clone(), seed) })
}

/// The plant a policy trains on, and is validated on.
#[derive(Clone)]
enum TrainPlant {
    /// The surrogate as its context runs it: the paper's windows, or a trial model's state.
    Surrogate { trial: bool },
    /// The window surrogate with command operators drawn for each episode.
    Randomized(Randomization),
    /// The physics twin of a rig (its geometry and effects), seeded: what a controller can
    /// reach when it learns on the rig itself.
    Twin(Box<RigParams>, u64),
}

impl TrainPlant {
    fn name(&self) -> &'static str {
        match self {
            TrainPlant::Surrogate { trial: false } | TrainPlant::Randomized(_) => "surrogate",
            TrainPlant::Surrogate { trial: true } => "surrogate-trial",
            TrainPlant::Twin(..) => "twin",
        }
    }

    /// The training environment on this plant.
    fn env(&self, s: &Surrogate, cfg: EnvConfig, noise: NoiseSchedule, last_actions: usize) -> Box<dyn RlEnv> {
        fn rl<P: Plant + 'static>(p: P, s: &Surrogate, cfg: EnvConfig, noise: NoiseSchedule, k: usize) -> Box<dyn RlEnv> {
            Box::new(CatheterRl::new(CatheterEnv::new(p, s, cfg, GoalMode::Random), noise).with_last_actions(k))
        }
        match self {
            TrainPlant::Surrogate { trial: false } => rl(SurrogatePlant::new(s), s, cfg, noise, last_actions),
            TrainPlant::Surrogate { trial: true } => rl(SurrogateTrialPlant::new(s), s, cfg, noise, last_actions),
            TrainPlant::Randomized(spec) => rl(RandomizedPlant::new(s, spec.clone()), s, cfg, noise, last_actions),
            TrainPlant::Twin(rig, seed) => {
                let (plant, goals) = twins(rig, *seed);
                Box::new(CatheterRl::new(CatheterEnv::with_twin_goals(plant, s, cfg, GoalMode::Random, goals), noise).with_last_actions(last_actions))
            }
        }
    }

    /// Minus the mean final distance of [`VALIDATION_EPISODES`] noise-free episodes on this
    /// plant (randomised: each episode draws its own operators from its seed, the same ones for
    /// every candidate, so the policy kept is the best on the ranges).
    fn validation_score(&self, s: &Surrogate, c: &mut dyn Controller) -> f64 {
        fn v<P: Plant>(p: P, s: &Surrogate, c: &mut dyn Controller) -> f64 {
            let cfg = EnvConfig { noise_mm: 0.0, ..EnvConfig::default() };
            -tasks::validation(&mut CatheterEnv::new(p, s, cfg, GoalMode::Random), c, VALIDATION_EPISODES, VALIDATION_SEED).1
        }
        match self {
            TrainPlant::Surrogate { trial: false } => v(SurrogatePlant::new(s), s, c),
            TrainPlant::Surrogate { trial: true } => v(SurrogateTrialPlant::new(s), s, c),
            TrainPlant::Randomized(spec) => v(RandomizedPlant::new(s, spec.clone()), s, c),
            TrainPlant::Twin(rig, seed) => {
                let (plant, goals) = twins(rig, *seed);
                let cfg = EnvConfig { noise_mm: 0.0, ..EnvConfig::default() };
                -tasks::validation(&mut CatheterEnv::with_twin_goals(plant, s, cfg, GoalMode::Random, goals), c, VALIDATION_EPISODES, VALIDATION_SEED).1
            }
        }
    }
}

fn schedule(a: &TrainArgs, steps: usize) -> NoiseSchedule {
    let sigma = EnvConfig::default().noise_mm;
    if a.noise_from >= 1.0 {
        NoiseSchedule::constant(sigma)
    } else {
        NoiseSchedule { sigma_mm: sigma, ramp_from: (a.noise_from * steps as f64) as usize, ramp_to: (a.noise_to.max(a.noise_from) * steps as f64) as usize }
    }
}

/// `catheter train dqn|td3`: see [`DqnArgs`] and [`Td3Args`].
pub fn run_train(which: Algorithm) -> Result<ExitCode> {
    let (algo, a) = (which.name(), which.common());
    let (s, context) = crate::lstm::load_model_in(&a.surrogate)?;
    let trial = context == catheter_core::surrogate::trial::Context::Trial;
    let last_actions = match &which {
        Algorithm::Dqn(_) => 0,
        Algorithm::Td3(t) => t.last_actions,
    };
    let steps = a.steps.unwrap_or(match which {
        Algorithm::Dqn(_) => DQN_STEPS,
        Algorithm::Td3(_) => TD3_STEPS,
    });
    let noise = schedule(a, steps);
    if !(a.epsilon > 0.0 && a.epsilon.is_finite()) {
        bail!("--epsilon must be a positive distance in mm, got {}", a.epsilon);
    }
    let env_cfg = EnvConfig { epsilon_mm: a.epsilon, ..EnvConfig::default() };
    let randomize = a.randomize.as_deref().map(Randomization::parse).transpose().map_err(|e| anyhow!("--randomize: {e}"))?;
    if randomize.is_some() && trial {
        bail!("--randomize runs the window surrogate; {} is a trial-context model", a.surrogate.display());
    }
    let plant = match (a.plant.as_str(), randomize) {
        ("surrogate", Some(spec)) => TrainPlant::Randomized(spec),
        ("surrogate", None) => TrainPlant::Surrogate { trial },
        ("twin", None) => TrainPlant::Twin(Box::new(a.rig_params.clone().unwrap_or_default().params().and_effects(&a.effects)), a.seed),
        ("twin", Some(_)) => bail!("--randomize draws operators around the surrogate; the twin plant has its own --effects"),
        (p, _) => bail!("--plant {p}: expected surrogate or twin"),
    };
    if !matches!(plant, TrainPlant::Twin(..)) && (a.rig_params.is_some() || a.effects != Effects::nominal()) {
        bail!("--effects and --rig-params are the twin plant's: use them with --plant twin");
    }
    let mut env = plant.env(&s, env_cfg.clone(), noise, last_actions);
    let mut history = Vec::new();
    let t0 = Instant::now();
    let selected: (usize, f64);
    let (policy, steps, config) = match &which {
        Algorithm::Dqn(d) => {
            check_levels(&d.levels).map_err(|e| anyhow!("--levels: {e}"))?;
            let cfg = DqnConfig { seed: a.seed, double: d.double, ..DqnConfig::paper() };
            let b = bar(steps);
            let mut sel = Selection::new(VALIDATION_EVERY, |a: &dqn::DqnAgent| plant.validation_score(&s, &mut a.clone()));
            let last = dqn::train(env.as_mut(), catheter_actions_with(&d.levels), &cfg, steps, |p| report(&b, p, &mut history), Some(&mut sel));
            b.finish_and_clear();
            sel.consider(steps, last);
            let (score, at, agent) = sel.best().expect("scored");
            selected = (at, -score);
            (Policy::Dqn(agent), steps, serde_json::to_value(&cfg)?)
        }
        Algorithm::Td3(t) => {
            let od = env.obs_dim();
            let init = match &t.init {
                Some(p) => {
                    let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
                    let file = policy::from_bytes(&bytes).map_err(|e| anyhow!("{}: {e}", p.display()))?;
                    let Policy::Td3(agent) = file.policy else { bail!("{}: --init takes a TD3 policy, this is a {}", p.display(), file.policy.algorithm()) };
                    if t.anchor_goal && agent.anchor.is_none() {
                        bail!("{}: a plain actor; --anchor-goal fine-tunes an anchored one", p.display());
                    }
                    Some(agent.widened(od).map_err(|e| anyhow!("{}: {e}", p.display()))?.with_last_actions(t.last_actions))
                }
                None => None,
            };
            // An anchored initial actor fine-tunes anchored; the last actions map to themselves.
            let anchored = t.anchor_goal || init.as_ref().is_some_and(|i| i.anchor.is_some());
            let anchor = anchored.then(|| td3::GOAL_ANCHOR.iter().copied().chain(4..od).collect::<Vec<_>>());
            let actor_warmup = t.actor_warmup.unwrap_or(if init.is_some() { 10_000 } else { 0 });
            let cfg = Td3Config { seed: a.seed, anchor, last_actions: t.last_actions, actor_warmup, ..Td3Config::paper() };
            let b = bar(steps);
            let mut sel = Selection::new(VALIDATION_EVERY, |a: &td3::Td3Agent| plant.validation_score(&s, &mut a.clone()));
            if let Some(i) = &init {
                sel.consider(0, i.clone());
            }
            let last = td3::train_from(env.as_mut(), &cfg, steps, init.as_ref(), |p| report(&b, p, &mut history), Some(&mut sel));
            b.finish_and_clear();
            sel.consider(steps, last);
            let (score, at, agent) = sel.best().expect("scored");
            selected = (at, -score);
            (Policy::Td3(agent), steps, serde_json::to_value(&cfg)?)
        }
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let init_path = match &which {
        Algorithm::Dqn(_) => None,
        Algorithm::Td3(t) => t.init.as_ref(),
    };
    let provenance = PolicyProvenance {
        algorithm: algo.to_string(),
        steps,
        seed: a.seed,
        wall_s,
        init: init_path.map(|p| p.display().to_string()),
        last_actions,
        randomize: a.randomize.clone(),
        surrogate: a.surrogate.display().to_string(),
        surrogate_context: context.to_string(),
        plant: matches!(plant, TrainPlant::Twin(..)).then(|| {
            let geometry = a.rig_params.as_ref().map(|g| format!(", rig {}", g.name.as_deref().unwrap_or("unnamed"))).unwrap_or_default();
            format!("{}, effects {}{geometry}", plant.name(), a.effects)
        }),
        env: serde_json::to_value(&env_cfg)?,
        noise_schedule: serde_json::to_value(noise)?,
        selection: PolicySelection {
            rule: format!("every {VALIDATION_EVERY} steps, {VALIDATION_EPISODES} noise-free validation episodes (random start and goal, seed {VALIDATION_SEED}); kept the lowest mean final distance"),
            kept_step: selected.0,
            validation_final_distance_mm: selected.1,
        },
    };
    // Through `Value` (sorted keys), as the metadata always was.
    let provenance_json = serde_json::to_value(&provenance)?.to_string();
    let bytes = policy::to_bytes(&policy, &ObsRange::of(&s.scaling), &[("config", config.to_string()), ("provenance", provenance_json)]);
    std::fs::write(&a.out, bytes).with_context(|| format!("writing {}", a.out.display()))?;
    let last = history.last().cloned().unwrap_or_default();
    println!(
        "{algo}: {steps} steps, {} episodes in {wall_s:.0} s; last 20 episodes: mean return {:.1}, success {:.0} %",
        last.episodes,
        last.mean_return,
        100.0 * last.success_rate
    );
    println!("kept the policy of step {} (validation: mean final distance {:.3} mm); wrote {}", selected.0, selected.1, a.out.display());
    if let Some(p) = &a.json {
        let history = history.iter().map(progress).collect();
        crate::write_json(p, &serde_json::to_value(PolicyTrainReport { provenance, config, history })?)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Read a policy file.
pub fn load_policy(path: &Path) -> Result<PolicyFile> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    policy::from_bytes(&bytes).map_err(|e| anyhow!("{}: {e}", path.display()))
}

/// Options shared by both evaluations.
#[derive(clap::Args, Clone)]
pub struct EvalCommon {
    /// Controller: dqn, td3 (the shipped policies), baseline (the Jacobian controller),
    /// planner (an open-loop plan on the surrogate at each goal: a reference for how few steps
    /// the goal takes, not a feedback controller), or a policy FILE; repeat or comma-separate
    /// to compare several in one table.
    #[arg(long, value_delimiter = ',', default_value = "baseline,dqn,td3")]
    agent: Vec<String>,
    /// The plant: the LSTM surrogate (the paper's evaluation), the stateful surrogate
    /// (`surrogate-trial`: give a `--context trial` model with --surrogate, e.g.
    /// models/lstm_trial.safetensors), the physics twin, or a live rig through its bridge
    /// (`rig`, with --bridge and --token: each episode first drives to its initial state under
    /// the bridge's rate limit; a step is one 100 ms period of the rig).
    #[arg(long, default_value = "surrogate", value_name = "surrogate|surrogate-trial|twin|rig")]
    plant: String,
    #[command(flatten)]
    bridge: crate::rig_client::BridgeArgs,
    /// Surrogate model (the environment's plant and observation scaling, and the baseline's model).
    #[arg(long, value_name = "FILE", default_value = crate::lstm::DEFAULT_MODEL)]
    surrogate: PathBuf,
    /// Add the training noise (σ = 0.3 mm) to the observed position.
    #[arg(long)]
    noise: bool,
    /// Effects of the twin plant (as `catheter collect --effects`).
    #[arg(long, default_value = "nominal", value_parser = Effects::parse)]
    effects: Effects,
    /// The twin plant of another rig: its geometry from a JSON file (as `catheter collect
    /// --rig-params`); the effects apply on top.
    #[arg(long, value_name = "FILE", value_parser = crate::parse_rig_geometry)]
    rig_params: Option<RigGeometry>,
    /// Seed of the noise (episode k uses seed + k) and of the twin.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the results (tables and trajectories) as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also print, for each agent, the share link that replays episode N of this evaluation in
    /// the page (regulation: the N-th initial state, from 0; a path has the one episode 0).
    #[arg(long, value_name = "N")]
    link: Option<usize>,
    /// The page's address the printed links open.
    #[arg(long, value_name = "URL", default_value = "http://127.0.0.1:8080/")]
    link_base: String,
}

impl EvalCommon {
    /// The setup every link of this evaluation shares (the agent, task and episode are set by
    /// the caller).
    fn link_setup(&self) -> Result<Setup> {
        if self.surrogate != Path::new(crate::lstm::DEFAULT_MODEL) {
            eprintln!("warning: the page runs the shipped surrogate, not {}", self.surrogate.display());
        }
        if self.rig_params.is_some() {
            eprintln!("warning: the page's twin is the paper's rig; a link does not carry --rig-params");
        }
        let plant = self.plant.parse::<PlantKind>().map_err(|e| anyhow!("--plant: {e}"))?;
        Ok(Setup { plant, effects: self.effects.clone(), noise: self.noise, ..Setup::default() })
    }

    /// Print the links of `setup` for every agent that a link can name.
    fn print_links(&self, setup: &Setup, episode: usize) {
        for name in &self.agent {
            match name.parse::<AgentKind>() {
                Ok(agent) => println!("link, {name}, episode {episode}: {}", Setup { agent, ..setup.clone() }.to_link(&self.link_base)),
                Err(_) => println!("link, {name}: a policy file cannot travel in a link (the page has the shipped td3 and dqn)"),
            }
        }
    }
}

/// The paper's Table IV: regulation to a fixed goal from the same randomised initial states
/// (random servo configurations from a fixed seed) for every controller. An episode succeeds
/// when the observed distance falls below ε before Tmax = 150 steps; the final errors are
/// averaged over the successes.
#[derive(clap::Args)]
pub struct RegulationArgs {
    #[command(flatten)]
    common: EvalCommon,
    /// Episodes (initial states).
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Goal X,Y in mm.
    #[arg(long, value_delimiter = ',', num_args = 2, default_values_t = [20.0, -10.0], allow_hyphen_values = true)]
    goal: Vec<f64>,
    /// Success distance ε, mm.
    #[arg(long, default_value_t = 0.02)]
    epsilon: f64,
    /// Seed of the initial states.
    #[arg(long, default_value_t = tasks::STARTS_SEED)]
    starts_seed: u64,
}

/// The paper's path following: 60 waypoints along the line (20,-10)→(30,-30) mm or the
/// half-sine X = 20 + 8 sin(πt), Y = -10 - 20t, from rest at (-45, 0) deg. The controller
/// regulates to each waypoint in turn: a waypoint counts as reached within --reach-mm; the
/// next one becomes the goal once it is reached or after --steps-per-waypoint steps (150 for
/// the first). The error of a waypoint is the tip's distance to it when the next one starts;
/// `mean_error_mm` is their mean (the paper's ē).
#[derive(clap::Args)]
pub struct PathArgs {
    #[command(flatten)]
    common: EvalCommon,
    /// Which path.
    #[arg(long, value_name = "line|half-sine")]
    path: PathKind,
    /// Waypoints.
    #[arg(long, default_value_t = 60)]
    waypoints: usize,
    /// Distance that counts as reached, mm.
    #[arg(long, default_value_t = PathRule::default().reach_mm)]
    reach_mm: f64,
    /// Step budget per waypoint after the first.
    #[arg(long, default_value_t = PathRule::default().steps_per_waypoint)]
    steps_per_waypoint: usize,
}

/// One controller of an evaluation, `name` as `--agent` takes it; the planner plans to within
/// `epsilon_mm`.
pub fn controller(name: &str, s: &Surrogate, epsilon_mm: f64) -> Result<Box<dyn Controller>> {
    let file = match name.parse::<AgentKind>() {
        Ok(AgentKind::Manual) => bail!("--agent manual: a manual run is played in the page (or replayed with catheter run --link)"),
        Ok(AgentKind::Dqn) => DEFAULT_DQN,
        Ok(AgentKind::Td3) => DEFAULT_TD3,
        Ok(kind) => return Ok(runner::model_controller(kind, SurrogatePlant::new(s), epsilon_mm).expect("a model-based agent")),
        Err(_) => name,
    };
    let f = load_policy(Path::new(file))?;
    if f.obs_range != ObsRange::of(&s.scaling) {
        eprintln!("warning: the policy was trained with observation ranges {:?}, the surrogate scales by {:?}", f.obs_range, ObsRange::of(&s.scaling));
    }
    Ok(runner::policy_controller(&f))
}

/// `x` with `decimals` decimals, or `-` where it is undefined (a mean over no successes).
fn fixed(x: f64, decimals: usize) -> String {
    if x.is_finite() {
        format!("{x:.decimals$}")
    } else {
        "-".to_string()
    }
}

/// Width of the agent column: the longest name (a policy file's path), at least 10.
fn name_width(names: &[String]) -> usize {
    names.iter().map(|n| n.chars().count()).max().unwrap_or(0).max(10)
}

/// The surrogate of `--surrogate`, checked against the plant: `surrogate-trial` runs a trial
/// model, the others read a window model's windows.
fn load_surrogate(c: &EvalCommon) -> Result<Surrogate> {
    use catheter_core::surrogate::trial::Context;
    let (s, context) = crate::lstm::load_model_in(&c.surrogate)?;
    match (c.plant.as_str(), context) {
        ("surrogate-trial", Context::Window) => bail!(
            "--plant surrogate-trial needs a trial-context model; {} is a window model (try --surrogate models/lstm_trial.safetensors)",
            c.surrogate.display()
        ),
        ("surrogate-trial", Context::Trial) | (_, Context::Window) => Ok(s),
        (p, Context::Trial) => bail!("{} is a trial-context model: use it with --plant surrogate-trial, not {p}", c.surrogate.display()),
    }
}

/// A training's progress as its report writes it.
fn progress(p: &Progress) -> TrainProgress {
    let Progress { step, total_steps, episodes, last_return, mean_return, success_rate } = *p;
    TrainProgress { step, total_steps, episodes, last_return, mean_return, success_rate }
}

/// Run `f` on an environment over the chosen plant.
fn with_env<T>(c: &EvalCommon, s: &Surrogate, f: &mut dyn FnMut(&mut dyn Evaluate) -> T) -> Result<T> {
    let cfg = EnvConfig { noise_mm: if c.noise { EnvConfig::default().noise_mm } else { 0.0 }, ..EnvConfig::default() };
    let kind = match c.plant.parse::<PlantKind>() {
        Ok(k @ (PlantKind::Surrogate | PlantKind::SurrogateTrial | PlantKind::Twin)) => k,
        _ => bail!("unknown plant '{}' (expected surrogate, surrogate-trial, twin or rig)", c.plant),
    };
    // `load_surrogate` has checked that a trial model goes with `surrogate-trial` only.
    let trial = (kind == PlantKind::SurrogateTrial).then(|| SurrogateTrialPlant::new(s));
    if c.rig_params.is_some() && kind != PlantKind::Twin {
        bail!("--rig-params is the twin plant's geometry: use it with --plant twin (a rig behind a bridge has its own)");
    }
    let rig = c.rig_params.clone().unwrap_or_default().params().and_effects(&c.effects);
    let plant = AnyPlant::of(kind, &rig, c.seed, SurrogatePlant::new(s), trial).map_err(|e| anyhow!(e))?;
    Ok(f(&mut CatheterEnv::new(plant, s, cfg, GoalMode::Random)))
}

pub fn run_regulation(a: RegulationArgs) -> Result<ExitCode> {
    let s = load_surrogate(&a.common)?;
    let goal = [a.goal[0], a.goal[1]];
    let starts = tasks::initial_states(a.episodes, a.starts_seed);
    let mut ctrls = a.common.agent.iter().map(|n| controller(n, &s, a.epsilon)).collect::<Result<Vec<_>>>()?;
    let w = name_width(&a.common.agent);
    let noise = if a.common.noise { "σ = 0.3 mm noise" } else { "no noise" };
    println!(
        "Regulation to ({}, {}) mm on the {}, {} initial states (seed {}), ε = {} mm, Tmax = 150, {noise}",
        goal[0], goal[1], a.common.plant, a.episodes, a.starts_seed, a.epsilon
    );
    println!(
        "{:<w$} {:>9} {:>11} {:>7} {:>7} {:>10} {:>10} {:>10} {:>8} {:>8}",
        "agent", "success", "avg steps", "bound", "/bound", "|ex| mm", "|ey| mm", "|e| mm", "lattice", "time s"
    );
    let mut out = Vec::new();
    let mut solutions = None;
    let mut rig = open_rig(&a.common, &s)?;
    let mut stopped = None;
    for (name, ctrl) in a.common.agent.iter().zip(ctrls.iter_mut()) {
        // A grid controller's settled-lattice bound, on the surrogate's settled map.
        let lattice = match (ctrl.action_table(), a.common.plant.as_str()) {
            (Some(acts), "surrogate") => {
                let mut plant = SurrogatePlant::new(&s);
                let sols = solutions.get_or_insert_with(|| lattice::settle_solutions(&mut |c| plant.settled_mm(c), goal));
                lattice::start_gaps_mm(&mut plant, acts, &starts, sols, goal)
            }
            _ => None,
        };
        let lattice = lattice.map(|(spacing_deg, gaps_mm)| Lattice {
            spacing_deg,
            within_epsilon: gaps_mm.iter().filter(|&&g| g < a.epsilon).count() as f64 / gaps_mm.len().max(1) as f64,
            // An infinite gap (no grid command settles) is JSON's null.
            gap_mm: gaps_mm.into_iter().map(|g| g.is_finite().then_some(g)).collect(),
        });
        let within = lattice.as_ref().map(|l| l.within_epsilon);
        let t = Instant::now();
        let (sum, eps) = match rig.as_mut() {
            Some(env) => {
                let (eps, why) = rig_regulation(env, ctrl.as_mut(), &starts, goal, a.epsilon, a.common.seed);
                stopped = why.map(|w| format!("{name}: {w}"));
                (tasks::summarise(&eps), eps)
            }
            None => with_env(&a.common, &s, &mut |env| {
                env.set_epsilon(a.epsilon);
                env.regulation(ctrl.as_mut(), &starts, goal, a.common.seed)
            })?,
        };
        let f = &sum.final_error_mm;
        println!(
            "{:<w$} {:>8.1}% {:>11} {:>7} {:>7} {:>10} {:>10} {:>10} {:>8} {:>8.1}",
            name,
            100.0 * sum.success_rate,
            fixed(sum.avg_steps_to_success, 2),
            fixed(sum.avg_min_steps, 2),
            fixed(sum.avg_steps_to_success / sum.avg_min_steps, 2),
            fixed(f.x, 3),
            fixed(f.y, 3),
            fixed(f.norm, 3),
            within.map_or("-".to_string(), |w| format!("{:.0}%", 100.0 * w)),
            t.elapsed().as_secs_f64()
        );
        let n_eps = eps.len();
        out.push(RegulationResult { agent: name.clone(), summary: serde_json::to_value(&sum)?, episodes: eps, lattice });
        if let Some(why) = &stopped {
            eprintln!("stopped on the rig after {n_eps} of {} episodes ({why}); the table holds the episodes that ran", starts.len());
            break;
        }
    }
    if let Some(env) = rig {
        env.plant.close();
    }
    if let Some(n) = a.common.link {
        let Some(start) = starts.get(n) else { bail!("--link {n}: the evaluation has episodes 0..{}", starts.len()) };
        let setup = Setup {
            task: TaskKind::Regulation,
            goal_mm: goal,
            start_deg: [start.servo1_deg, start.servo3_deg],
            eps_mm: a.epsilon,
            seed: a.common.seed + n as u64,
            ..a.common.link_setup()?
        };
        a.common.print_links(&setup, n);
    }
    if a.common.plant == "surrogate" && ctrls.iter().any(|c| c.action_table().is_some()) {
        println!("lattice: starts whose action grid holds a command settling within ε (clamping at a servo limit included)");
    }
    if let Some(p) = &a.common.json {
        let report = RegulationReport {
            plant: a.common.plant.clone(),
            noise: a.common.noise,
            epsilon_mm: a.epsilon,
            goal_mm: goal,
            results: out,
            stopped: stopped.clone(),
        };
        crate::write_json(p, &serde_json::to_value(report)?)?;
    }
    Ok(if stopped.is_some() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

/// The environment on a live rig through its bridge, when `--plant rig`.
fn open_rig(c: &EvalCommon, s: &Surrogate) -> Result<Option<CatheterEnv<crate::rig_client::RigPlant>>> {
    if c.plant != "rig" {
        return Ok(None);
    }
    if c.rig_params.is_some() {
        bail!("--rig-params is the twin plant's geometry: a rig behind a bridge has its own (start a virtual rig with bridge --rig-params)");
    }
    if c.noise {
        eprintln!("note: --noise adds simulated noise to the rig's tracker positions");
    }
    let plant = crate::rig_client::RigPlant::connect(&c.bridge)?;
    let cfg = EnvConfig { noise_mm: if c.noise { EnvConfig::default().noise_mm } else { 0.0 }, ..EnvConfig::default() };
    Ok(Some(CatheterEnv::new(plant, s, cfg, GoalMode::Random)))
}

/// Regulation episodes on the rig, one at a time: the episodes that ran, and why the rig
/// stopped before the last, if it did (that episode is left out).
fn rig_regulation(
    env: &mut CatheterEnv<crate::rig_client::RigPlant>,
    ctrl: &mut dyn Controller,
    starts: &[catheter_core::rig::ServoCommand],
    goal: [f64; 2],
    epsilon: f64,
    seed: u64,
) -> (Vec<tasks::Episode>, Option<String>) {
    env.set_epsilon(epsilon);
    let mut episodes = Vec::new();
    for (k, &start) in starts.iter().enumerate() {
        let mut run = tasks::RegulationRun::new(env, start, goal, seed + k as u64);
        while env.plant.failure().is_none() && run.step(env, ctrl).is_some() {}
        if let Some(why) = env.plant.failure() {
            return (episodes, Some(format!("episode {k}: {why}")));
        }
        episodes.push(run.episode());
    }
    (episodes, None)
}

pub fn run_path(a: PathArgs) -> Result<ExitCode> {
    let s = load_surrogate(&a.common)?;
    let wps = tasks::waypoints(a.path, a.waypoints);
    let rule = PathRule { reach_mm: a.reach_mm, steps_per_waypoint: a.steps_per_waypoint, ..PathRule::default() };
    let mut ctrls = a.common.agent.iter().map(|n| controller(n, &s, rule.reach_mm)).collect::<Result<Vec<_>>>()?;
    let w = name_width(&a.common.agent);
    let noise = if a.common.noise { "σ = 0.3 mm noise" } else { "no noise" };
    println!(
        "Path {} ({} waypoints) on the {}, reach {} mm, {} steps per waypoint, {noise}",
        serde_json::to_value(a.path)?.as_str().unwrap_or("?"),
        a.waypoints,
        a.common.plant,
        rule.reach_mm,
        rule.steps_per_waypoint
    );
    println!("{:<w$} {:>14} {:>12} {:>9} {:>7}", "agent", "mean error mm", "max error mm", "reached", "steps");
    let mut out = Vec::new();
    let mut rig = open_rig(&a.common, &s)?;
    let mut stopped = None;
    for (name, ctrl) in a.common.agent.iter().zip(ctrls.iter_mut()) {
        let r = match rig.as_mut() {
            Some(env) => {
                let r = env.path(ctrl.as_mut(), &wps, tasks::PATH_START, &rule, a.common.seed);
                if let Some(why) = env.plant.failure() {
                    stopped = Some(format!("{name}: {why}"));
                    eprintln!("stopped on the rig ({name}: {why}); its path is left out");
                    break;
                }
                r
            }
            None => with_env(&a.common, &s, &mut |env| env.path(ctrl.as_mut(), &wps, tasks::PATH_START, &rule, a.common.seed))?,
        };
        println!("{:<w$} {:>14.3} {:>12.3} {:>6}/{} {:>7}", name, r.mean_error_mm, r.max_error_mm, r.reached, wps.len(), r.steps);
        out.push(PathAgentResult { agent: name.clone(), mean_error_mm: r.mean_error_mm, result: serde_json::to_value(&r)? });
    }
    if let Some(n) = a.common.link {
        if n != 0 {
            bail!("--link {n}: a path evaluation has one episode, 0");
        }
        let setup = Setup {
            task: match a.path {
                PathKind::Line => TaskKind::Line,
                PathKind::HalfSine => TaskKind::HalfSine,
            },
            start_deg: [tasks::PATH_START.servo1_deg, tasks::PATH_START.servo3_deg],
            waypoints: a.waypoints,
            reach_mm: rule.reach_mm,
            wp_steps: rule.steps_per_waypoint,
            seed: a.common.seed,
            ..a.common.link_setup()?
        };
        a.common.print_links(&setup, 0);
    }
    if let Some(env) = rig {
        env.plant.close();
    }
    if let Some(p) = &a.common.json {
        let report = PathReport {
            path: serde_json::to_value(a.path)?,
            plant: a.common.plant.clone(),
            noise: a.common.noise,
            rule: serde_json::to_value(rule)?,
            results: out,
            stopped: stopped.clone(),
        };
        crate::write_json(p, &serde_json::to_value(report)?)?;
    }
    Ok(if stopped.is_some() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}
