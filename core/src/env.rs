//! `CatheterEnv`: the paper's RL environment (section IV-A/B) over a pluggable plant.
//!
//! - State `s = [X, Y, Xg, Yg]`, each min-max scaled to [0, 1] over the surrogate's output
//!   ranges (the experimental data's ranges, as the paper scales them).
//! - Action `(dθ1, dθ3)` in deg, clipped to ±[`MAX_STEP_DEG`]; `dθ2 = dθ1` (Servo2 follows
//!   Servo1 + 180 deg); the servos are clamped to their ranges.
//! - Reward `r = -‖x - xg‖ - λ (|dθ1| + |dθ2| + |dθ3|)` with the distance in mm and the applied
//!   servo changes in deg, λ = 5e-3 per deg: a full 5 deg step on every servo costs 0.075, as
//!   much as being 0.075 mm off the goal, so accuracy dominates and effort breaks ties.
//! - The episode terminates when `‖x - xg‖ < ε` and is truncated at `t >= Tmax` = 150 steps.
//! - Zero-mean Gaussian noise (σ = 0.3 mm during training) is added to the plant's position
//!   the controller observes. The reward and the success test judge where the tip is (the
//!   plant's noise-free position) unless `noisy_reward` is set: the noise models the tracker the
//!   controller reads, and a reward of the noisy distance, `E‖d + n‖ ≈ sqrt(d² + 2σ²)` near the
//!   goal, is flat where the last tenths of a millimetre are won.
//!
//! The plant is the LSTM surrogate over the last 10 commands, zero padded at the start of an
//! episode ([`SurrogatePlant`], the paper's environment), the stateful surrogate carried from
//! the episode's start ([`SurrogateTrialPlant`]), the physics twin ([`TwinPlant`]), or a live
//! rig ([`RigPlant`]): anything implementing [`Plant`].

use serde::{Deserialize, Serialize};
use std::sync::Arc;

use crate::diagnose::randomize::Randomization;
use crate::rig::{ServoCommand, Twin, MAX_STEP_DEG, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use crate::rng::Rng;
use crate::surrogate::calibration::Calibration;
use crate::surrogate::fast::{BatchState, FastLstm, FastState};
use crate::surrogate::{Scaling, Surrogate, WINDOW};

/// What the controller drives: a rig, real or simulated, stepped at 10 Hz.
pub trait Plant {
    /// Put the servos at rest at `cmd` and return the tip position (mm) reported there.
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2];
    /// Send `cmd` for one 100 ms step and return the tip position (mm) at its end.
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2];
    /// A short name for tables (`surrogate`, `twin`).
    fn name(&self) -> &'static str;
    /// Start the plant's own random streams and clocks afresh from `seed`, so that an episode
    /// does not depend on the ones before it (the twin's camera phase and session clock). The
    /// surrogate has none.
    fn reseed(&mut self, _seed: u64) {}
}

/// The LSTM surrogate as a plant: each step runs the window of the last [`WINDOW`] commands,
/// zero padded before the episode's first (the paper's environment), through the plain-Rust
/// forward pass (bit-identical natively and in wasm). A calibrated surrogate
/// ([`Calibration`]) sees the episode's commands through its chain (at 100 ms per step, the
/// episode's start at 0 s), and its tip goes through the chain's position operators.
#[derive(Clone, Debug)]
pub struct SurrogatePlant {
    /// The weights, shared by the clones of a plant (one copy for a whole [`VecCatheterEnv`]).
    lstm: Arc<FastLstm>,
    scaling: Scaling,
    window: [[f32; 3]; WINDOW],
    scratch: FastState,
    /// The calibration (`None`: the surrogate alone) and the episode's commands so far.
    calibration: Option<Arc<Calibration>>,
    episode: Vec<[f64; 3]>,
}

/// A command as the logs hold it: Servo1, Servo2, Servo3 (deg).
fn degrees(c: ServoCommand) -> [f64; 3] {
    [c.servo1_deg, c.servo2_deg(), c.servo3_deg]
}

impl SurrogatePlant {
    /// The plant of a trained surrogate (with its calibration, if it has one).
    pub fn new(s: &Surrogate) -> Self {
        let lstm = s.lstm().clone();
        let scratch = lstm.zero_state();
        let calibration = (!s.calibration.is_empty()).then(|| Arc::new(s.calibration.clone()));
        SurrogatePlant { lstm, scaling: s.scaling.clone(), window: [[0.0; 3]; WINDOW], scratch, calibration, episode: Vec::new() }
    }

    /// The window and the tip's time (s) of a calibrated plant after `episode`'s commands.
    fn calibrated_window(&self, c: &Calibration, episode: &[[f64; 3]]) -> ([[f32; 3]; WINDOW], f64) {
        let t_s: Vec<f64> = (0..episode.len()).map(|k| k as f64 * crate::rig::PERIOD_S).collect();
        let through = c.commands(&t_s, episode);
        let n = through.len();
        let w = core::array::from_fn(|k| (n + k).checked_sub(WINDOW).map_or([0.0; 3], |i| self.scaling.input_raw(through[i])));
        (w, t_s.last().copied().unwrap_or(0.0))
    }

    /// The scaling the surrogate was trained with (its output ranges scale the observations).
    pub fn scaling(&self) -> &Scaling {
        &self.scaling
    }

    /// Where the tip settles when the servos are held at `cmd` (a full window of it).
    pub fn settled_mm(&mut self, cmd: ServoCommand) -> [f64; 2] {
        if let Some(c) = self.calibration.clone() {
            let (x, _) = self.calibrated_window(&c, &[degrees(cmd.clamped()); 2 * WINDOW]);
            let y = self.lstm.window_in(&x, &mut self.scratch);
            return c.tip(self.scaling.output_mm(y[0], y[1]), 0.0);
        }
        let x = [self.scaling.input(&cmd.clamped()); WINDOW];
        let y = self.lstm.window_in(&x, &mut self.scratch);
        self.scaling.output_mm(y[0], y[1])
    }

    /// Shift `cmd` into the window (without predicting).
    fn push(&mut self, cmd: ServoCommand) {
        if self.calibration.is_some() {
            self.episode.push(degrees(cmd.clamped()));
            return;
        }
        self.window.copy_within(1.., 0);
        self.window[WINDOW - 1] = self.scaling.input(&cmd.clamped());
    }

    /// The window the network sees now, and the time (s) of its last command.
    fn current_window(&self) -> ([[f32; 3]; WINDOW], f64) {
        match &self.calibration {
            Some(c) => self.calibrated_window(c, &self.episode),
            None => (self.window, 0.0),
        }
    }

    /// The tip (mm) from the network's output `y` for a window ending at `t_s`.
    fn tip_of(&self, y: [f32; 2], t_s: f64) -> [f64; 2] {
        let p = self.scaling.output_mm(y[0], y[1]);
        self.calibration.as_ref().map_or(p, |c| c.tip(p, t_s))
    }

    fn predict(&mut self) -> [f64; 2] {
        let (x, t_s) = self.current_window();
        let y = self.lstm.window_in(&x, &mut self.scratch);
        self.tip_of(y, t_s)
    }
}

impl Plant for SurrogatePlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.episode.clear();
        self.window = [[0.0; 3]; WINDOW];
        self.push(cmd);
        self.predict()
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.push(cmd);
        self.predict()
    }
    fn name(&self) -> &'static str {
        "surrogate"
    }
}

/// The surrogate under domain randomisation ([`Randomization`]): each episode (each
/// [`Plant::reseed`]) draws the operators' parameters from their ranges and runs the surrogate
/// with them outermost (around its own calibration, if any).
#[derive(Clone, Debug)]
pub struct RandomizedPlant {
    inner: SurrogatePlant,
    own: Calibration,
    spec: Arc<Randomization>,
    mid_deg: [f64; 2],
}

impl RandomizedPlant {
    /// The surrogate `s` under `spec`; gains act about the mid-range of its servo ranges.
    pub fn new(s: &Surrogate, spec: Randomization) -> Self {
        let r = &s.scaling;
        let mid_deg = [0.5 * (r.input_min_deg[0] + r.input_max_deg[0]), 0.5 * (r.input_min_deg[2] + r.input_max_deg[2])];
        RandomizedPlant { inner: SurrogatePlant::new(s), own: s.calibration.clone(), spec: Arc::new(spec), mid_deg }
    }

    /// The operators the current episode runs with.
    pub fn drawn(&self) -> Option<&Calibration> {
        self.inner.calibration.as_deref()
    }
}

impl Plant for RandomizedPlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.inner.reset(cmd)
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.inner.step(cmd)
    }
    fn name(&self) -> &'static str {
        "surrogate"
    }
    fn reseed(&mut self, seed: u64) {
        self.inner.calibration = Some(Arc::new(self.spec.draw(seed, self.mid_deg).around(&self.own)));
    }
}

/// The stateful surrogate (`--context trial`, [`crate::surrogate::trial`]) as a plant: an
/// episode starts as a trial does (a zero state, the start command held for the warm-up),
/// then each step is one LSTM step carrying the state, a tenth of a window's work. A model
/// with operators in place (the grey-box surrogate's plays, a calibration) sees the episode's
/// commands through its chain, as [`crate::surrogate::trial::predict_deg`] does.
#[derive(Clone, Debug)]
pub struct SurrogateTrialPlant {
    lstm: Arc<FastLstm>,
    scaling: Scaling,
    run: Option<crate::surrogate::trial::TrialRun>,
    /// The chain (`None`: the network alone) and the episode's commands so far.
    calibration: Option<Arc<Calibration>>,
    episode: Vec<[f64; 3]>,
}

impl SurrogateTrialPlant {
    /// The plant of a trained stateful surrogate (with its operators, if it has any).
    pub fn new(s: &Surrogate) -> Self {
        let calibration = (!s.calibration.is_empty()).then(|| Arc::new(s.calibration.clone()));
        SurrogateTrialPlant { lstm: s.lstm().clone(), scaling: s.scaling.clone(), run: None, calibration, episode: Vec::new() }
    }

    /// The network's input for the latest command, and the time (s) of the step.
    fn input(&mut self, cmd: ServoCommand) -> ([f32; 3], f64) {
        let Some(c) = &self.calibration else { return (self.scaling.input(&cmd.clamped()), 0.0) };
        self.episode.push(degrees(cmd.clamped()));
        let t_s: Vec<f64> = (0..self.episode.len()).map(|k| k as f64 * crate::rig::PERIOD_S).collect();
        let last = *c.commands(&t_s, &self.episode).last().expect("the episode has a command");
        (self.scaling.input_raw(last), t_s.last().copied().unwrap_or(0.0))
    }

    fn tip_of(&self, y: [f32; 2], t_s: f64) -> [f64; 2] {
        let p = self.scaling.output_mm(y[0], y[1]);
        self.calibration.as_ref().map_or(p, |c| c.tip(p, t_s))
    }
}

impl Plant for SurrogateTrialPlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.episode.clear();
        let (x, t_s) = self.input(cmd);
        let (run, y) = crate::surrogate::trial::TrialRun::start(&self.lstm, x);
        self.run = Some(run);
        self.tip_of(y, t_s)
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        if self.run.is_none() {
            // Stepped before a reset: start the trial here.
            return self.reset(cmd);
        }
        let (x, t_s) = self.input(cmd);
        let y = self.run.as_mut().expect("started").step(&self.lstm, x);
        self.tip_of(y, t_s)
    }
    fn name(&self) -> &'static str {
        "surrogate-trial"
    }
}

/// The physics twin as a plant: servo dynamics, hysteresis and the tracker's noise included.
#[derive(Clone, Debug)]
pub struct TwinPlant {
    /// The twin.
    pub twin: Twin,
}

impl Plant for TwinPlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.twin.reset(cmd);
        self.twin.step(cmd)
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        self.twin.step(cmd)
    }
    fn name(&self) -> &'static str {
        "twin"
    }
    fn reseed(&mut self, seed: u64) {
        self.twin.restart(seed);
    }
}

/// A live rig as a plant, driven from outside: whoever talks to the rig (the page, over the
/// bridge) sends the command [`crate::runner::Runner::prepare`] gives ahead of the step and,
/// once the rig has held it for a period, hands back the tracker's position
/// ([`crate::runner::Runner::measured`], which sets [`RigPlant::latest_mm`]) before the step
/// that reads it.
#[derive(Clone, Debug, Default)]
pub struct RigPlant {
    /// The tracker's latest position, mm.
    pub latest_mm: [f64; 2],
}

impl Plant for RigPlant {
    fn reset(&mut self, _cmd: ServoCommand) -> [f64; 2] {
        self.latest_mm
    }
    fn step(&mut self, _cmd: ServoCommand) -> [f64; 2] {
        self.latest_mm
    }
    fn name(&self) -> &'static str {
        "rig"
    }
}

/// The environment's constants; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// λ, reward per deg of servo change.
    pub lambda_per_deg: f64,
    /// ε, success distance, mm.
    pub epsilon_mm: f64,
    /// Tmax, steps per episode.
    pub t_max: usize,
    /// σ of the Gaussian noise on the position, mm (0 for none).
    pub noise_mm: f64,
    /// Judge the reward and success on the noisy position instead of the true one.
    #[serde(default)]
    pub noisy_reward: bool,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig { lambda_per_deg: 5e-3, epsilon_mm: 0.02, t_max: 150, noise_mm: 0.3, noisy_reward: false }
    }
}

/// Min-max ranges that scale positions into the observation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsRange {
    /// X, Y at 0, mm.
    pub min_mm: [f64; 2],
    /// X, Y at 1, mm.
    pub max_mm: [f64; 2],
}

impl ObsRange {
    /// The surrogate's output ranges.
    pub fn of(s: &Scaling) -> Self {
        ObsRange { min_mm: s.output_min_mm, max_mm: s.output_max_mm }
    }
    /// `[X, Y, Xg, Yg]` scaled to [0, 1].
    pub fn observe(&self, pos_mm: [f64; 2], goal_mm: [f64; 2]) -> [f32; 4] {
        let f = |v: f64, i: usize| ((v - self.min_mm[i]) / (self.max_mm[i] - self.min_mm[i])) as f32;
        [f(pos_mm[0], 0), f(pos_mm[1], 1), f(goal_mm[0], 0), f(goal_mm[1], 1)]
    }
}

/// What a controller may read at each step: the observation and, for classical controllers,
/// the plain quantities behind it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// `[X, Y, Xg, Yg]`, scaled.
    pub obs: [f32; 4],
    /// Tip position as observed (noise included), mm.
    pub position_mm: [f64; 2],
    /// Goal, mm.
    pub goal_mm: [f64; 2],
    /// The servo command now held.
    pub command: ServoCommand,
    /// Steps taken in this episode.
    pub t: usize,
}

impl Observation {
    /// Distance to the goal, mm.
    pub fn distance_mm(&self) -> f64 {
        distance(self.position_mm, self.goal_mm)
    }
}

/// One step's outcome (gymnasium's five values, the info as [`Observation`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult {
    /// The new observation.
    pub obs: Observation,
    /// The reward.
    pub reward: f64,
    /// The goal was reached (no bootstrapping past it).
    pub terminated: bool,
    /// Tmax was hit (bootstrap: the state is not terminal).
    pub truncated: bool,
    /// The servo change applied after clipping and clamping, (dθ1, dθ3) deg.
    pub applied_deg: [f64; 2],
}

/// How `reset(seed)` draws the goal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum GoalMode {
    /// Always this goal, mm.
    Fixed([f64; 2]),
    /// Where the surrogate settles at a random servo configuration (so every goal is reachable).
    Random,
}

/// Euclidean distance, mm.
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::hypot(a[0] - b[0], a[1] - b[1])
}

/// A random servo configuration, uniform over both servos' ranges.
pub fn random_command(rng: &mut Rng) -> ServoCommand {
    ServoCommand::new(rng.range(SERVO1_RANGE_DEG.0, SERVO1_RANGE_DEG.1), rng.range(SERVO3_RANGE_DEG.0, SERVO3_RANGE_DEG.1))
}

/// The command an action moves `cmd` to: `(dθ1, dθ3)` clipped to ±[`MAX_STEP_DEG`] (a
/// non-finite one counts as 0), then the servos clamped to their ranges.
pub fn next_command(cmd: ServoCommand, action_deg: [f64; 2]) -> ServoCommand {
    let a = action_deg.map(|v| if v.is_finite() { v.clamp(-MAX_STEP_DEG, MAX_STEP_DEG) } else { 0.0 });
    ServoCommand::new(cmd.servo1_deg + a[0], cmd.servo3_deg + a[1]).clamped()
}

/// Where an environment's random goals come from: the point a plant settles at when held at a
/// random command, so that every goal is one the plant reaches.
#[derive(Clone, Debug)]
pub enum GoalSource {
    /// The surrogate's settled map (the paper's; calibrated, a rig's as far as calibrated).
    Surrogate(Box<SurrogatePlant>),
    /// A twin held at the command for [`TWIN_GOAL_STEPS`] periods after settling: what its
    /// tracker reports there.
    Twin(Box<TwinPlant>),
}

/// Periods a twin goal source holds the command before its tracker is read.
pub const TWIN_GOAL_STEPS: usize = 10;

impl GoalSource {
    /// The goal for `cmd`; a twin is reseeded from `seed` first, so the episode's seed alone
    /// fixes its goal.
    fn settled_mm(&mut self, cmd: ServoCommand, seed: u64) -> [f64; 2] {
        match self {
            GoalSource::Surrogate(s) => s.settled_mm(cmd),
            GoalSource::Twin(t) => {
                t.reseed(Rng::derive(seed, 0x90a1).next_u64());
                let mut p = t.reset(cmd);
                for _ in 1..TWIN_GOAL_STEPS {
                    p = t.step(cmd);
                }
                p
            }
        }
    }
}

/// The paper's environment over plant `P`.
#[derive(Clone, Debug)]
pub struct CatheterEnv<P: Plant> {
    /// The plant.
    pub plant: P,
    /// Constants.
    pub cfg: EnvConfig,
    /// Observation scaling.
    pub range: ObsRange,
    goal_mode: GoalMode,
    /// Where random goals come from; only for random goals.
    goal_source: Option<GoalSource>,
    rng: Rng,
    command: ServoCommand,
    position_mm: [f64; 2],
    true_position_mm: [f64; 2],
    goal_mm: [f64; 2],
    t: usize,
}

impl<P: Plant> CatheterEnv<P> {
    /// An environment on `plant`; `surrogate` scales the observations and draws random goals.
    pub fn new(plant: P, surrogate: &Surrogate, cfg: EnvConfig, goal_mode: GoalMode) -> Self {
        Self::with_goal_source(plant, surrogate, cfg, goal_mode, || GoalSource::Surrogate(Box::new(SurrogatePlant::new(surrogate))))
    }

    /// [`Self::new`] with random goals where `twin` settles instead of the surrogate: goals
    /// the twin of another rig (its geometry, its camera) can reach.
    pub fn with_twin_goals(plant: P, surrogate: &Surrogate, cfg: EnvConfig, goal_mode: GoalMode, twin: TwinPlant) -> Self {
        Self::with_goal_source(plant, surrogate, cfg, goal_mode, || GoalSource::Twin(Box::new(twin)))
    }

    /// [`Self::new`] with random goals drawn from the plant `goal_source` makes (called only
    /// for [`GoalMode::Random`]).
    fn with_goal_source(plant: P, surrogate: &Surrogate, cfg: EnvConfig, goal_mode: GoalMode, goal_source: impl FnOnce() -> GoalSource) -> Self {
        CatheterEnv {
            plant,
            cfg,
            range: ObsRange::of(&surrogate.scaling),
            goal_mode,
            goal_source: matches!(goal_mode, GoalMode::Random).then(goal_source),
            rng: Rng::new(0),
            command: ServoCommand::new(0.0, 0.0),
            position_mm: [0.0; 2],
            true_position_mm: [0.0; 2],
            goal_mm: [0.0; 2],
            t: 0,
        }
    }

    /// Start an episode from a random servo configuration and a goal drawn per the goal mode;
    /// the seed fixes both and the episode's noise.
    pub fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = Rng::derive(seed, 0xe4f);
        let start = random_command(&mut rng);
        let goal = match self.goal_mode {
            GoalMode::Fixed(g) => g,
            GoalMode::Random => {
                let c = random_command(&mut rng);
                self.goal_source.as_mut().expect("built for random goals").settled_mm(c, seed)
            }
        };
        self.reset_to(start, goal, seed)
    }

    /// Start an episode at rest at `start` with this goal; `seed` fixes the noise and reseeds
    /// the plant ([`Plant::reseed`]), so the episode is the same whatever ran before it.
    pub fn reset_to(&mut self, start: ServoCommand, goal_mm: [f64; 2], seed: u64) -> Observation {
        self.rng = Rng::derive(seed, 0x9015e);
        self.plant.reseed(seed);
        self.command = start.clamped();
        self.goal_mm = goal_mm;
        self.t = 0;
        let p = self.plant.reset(self.command);
        self.true_position_mm = p;
        self.position_mm = self.noisy(p);
        self.observation()
    }

    /// Move the goal without resetting the plant (path following), restarting the step count.
    pub fn set_goal(&mut self, goal_mm: [f64; 2]) -> Observation {
        self.goal_mm = goal_mm;
        self.t = 0;
        self.observation()
    }

    /// The plant's position before the noise, mm.
    pub fn true_position_mm(&self) -> [f64; 2] {
        self.true_position_mm
    }

    /// The current observation.
    pub fn observation(&self) -> Observation {
        Observation {
            obs: self.range.observe(self.position_mm, self.goal_mm),
            position_mm: self.position_mm,
            goal_mm: self.goal_mm,
            command: self.command,
            t: self.t,
        }
    }

    fn noisy(&mut self, p: [f64; 2]) -> [f64; 2] {
        if self.cfg.noise_mm > 0.0 {
            [p[0] + self.cfg.noise_mm * self.rng.normal(), p[1] + self.cfg.noise_mm * self.rng.normal()]
        } else {
            p
        }
    }

    /// Apply `(dθ1, dθ3)` deg for one 100 ms step.
    pub fn step(&mut self, action_deg: [f64; 2]) -> StepResult {
        let applied = self.command_step(action_deg);
        let p = self.plant.step(self.command);
        self.finish_step(p, applied)
    }

    /// The first half of a step: clip the action, move (and clamp) the command; returns the
    /// servo changes actually applied, deg.
    fn command_step(&mut self, action_deg: [f64; 2]) -> [f64; 2] {
        let next = next_command(self.command, action_deg);
        let applied = [next.servo1_deg - self.command.servo1_deg, next.servo3_deg - self.command.servo3_deg];
        self.command = next;
        applied
    }

    /// The second half: the plant's position `p` after the step gives the observation (with
    /// noise), the reward, termination and truncation.
    fn finish_step(&mut self, p: [f64; 2], applied: [f64; 2]) -> StepResult {
        self.true_position_mm = p;
        self.position_mm = self.noisy(p);
        self.t += 1;
        let d = distance(if self.cfg.noisy_reward { self.position_mm } else { p }, self.goal_mm);
        // dθ2 = dθ1, so it counts twice.
        let effort_deg = 2.0 * applied[0].abs() + applied[1].abs();
        let terminated = d < self.cfg.epsilon_mm;
        StepResult {
            obs: self.observation(),
            reward: -d - self.cfg.lambda_per_deg * effort_deg,
            terminated,
            truncated: !terminated && self.t >= self.cfg.t_max,
            applied_deg: applied,
        }
    }
}

/// Many surrogate environments stepped as one batch: the windows of all of them go through
/// the LSTM together ([`FastLstm::window_batch`]), which gives each the bits it would get alone,
/// so `envs[k]` steps exactly as a lone [`CatheterEnv`] with the same seeds would.
#[derive(Clone, Debug)]
pub struct VecCatheterEnv {
    /// The environments (their plants hold the windows; prediction happens here, in a batch).
    pub envs: Vec<CatheterEnv<SurrogatePlant>>,
    lstm: Arc<FastLstm>,
    windows: Vec<[[f32; 3]; WINDOW]>,
    state: BatchState,
    out: Vec<[f32; 2]>,
}

impl VecCatheterEnv {
    /// `n` environments on the surrogate `s`.
    pub fn new(n: usize, s: &Surrogate, cfg: EnvConfig, goal_mode: GoalMode) -> Self {
        // One copy of the weights: every plant and goal source is a clone of this one.
        let plant = SurrogatePlant::new(s);
        let envs: Vec<_> = (0..n)
            .map(|_| CatheterEnv::with_goal_source(plant.clone(), s, cfg.clone(), goal_mode, || GoalSource::Surrogate(Box::new(plant.clone()))))
            .collect();
        VecCatheterEnv { envs, lstm: Arc::clone(&plant.lstm), windows: Vec::new(), state: BatchState::default(), out: Vec::new() }
    }

    /// Reset environment `k` from `seed` (as [`CatheterEnv::reset`]).
    pub fn reset(&mut self, k: usize, seed: u64) -> Observation {
        self.envs[k].reset(seed)
    }

    /// Step every environment with its action (`actions[k]` for `envs[k]`), the plants as one
    /// batch.
    pub fn step(&mut self, actions: &[[f64; 2]]) -> Vec<StepResult> {
        assert_eq!(actions.len(), self.envs.len(), "one action per environment");
        let applied: Vec<[f64; 2]> = self.envs.iter_mut().zip(actions).map(|(e, a)| e.command_step(*a)).collect();
        self.windows.clear();
        let mut times = Vec::with_capacity(self.envs.len());
        for e in &mut self.envs {
            let cmd = e.command;
            e.plant.push(cmd);
            let (w, t_s) = e.plant.current_window();
            self.windows.push(w);
            times.push(t_s);
        }
        self.lstm.window_batch(&self.windows, &mut self.state, &mut self.out);
        self.envs
            .iter_mut()
            .zip(&self.out)
            .zip(applied.into_iter().zip(times))
            .map(|((e, y), (applied, t_s))| {
                let p = e.plant.tip_of(*y, t_s);
                e.finish_step(p, applied)
            })
            .collect()
    }
}
