//! A run of one [`Setup`]: the plant, the controller and the task it names, stepped one step at
//! a time, with everything the page draws (the trace) and the run's fingerprint. The page's run
//! loop, `catheter run --link` and the fingerprint tests all drive this type, so a link gives
//! the same bits wherever it is opened: every step goes through the plain-Rust surrogate pass,
//! the MLPs and the twin, which compute alike natively and in wasm.

use crate::agents::baseline::JacobianController;
use crate::agents::planner::{Planner, PlannerConfig};
use crate::agents::policy::{self, Policy, PolicyFile};
use crate::agents::Controller;
use crate::env::{distance, next_command, CatheterEnv, EnvConfig, GoalMode, Observation, Plant, RigPlant, SurrogatePlant, SurrogateTrialPlant, TwinPlant};
use crate::link::{AgentKind, Compare, PlantKind, Retarget, Setup, TaskKind};
use crate::log::Fingerprint;
use crate::model_file::ModelFileError;
use crate::rig::{RigParams, ServoCommand, Twin, SERVO1_RANGE_DEG, SERVO3_RANGE_DEG};
use crate::surrogate::{weights, Surrogate};
use crate::tasks::{self, PathKind, PathRun, RegulationRun, TaskStep};

/// The shipped models a run may use, decoded once.
#[derive(Clone, Debug)]
pub struct Models {
    /// The LSTM surrogate (its scaling sets the observations).
    pub surrogate: Surrogate,
    plant: SurrogatePlant,
    /// The DQN policy file.
    pub dqn: PolicyFile,
    /// The TD3 policy file.
    pub td3: PolicyFile,
    /// The stateful surrogate's plant, when its model was given ([`Models::with_trial`]).
    trial: Option<SurrogateTrialPlant>,
    /// The stateful surrogate itself and how its trials start, when given.
    pub trial_model: Option<(Surrogate, crate::surrogate::trial::Start)>,
    /// The set's content hash ([`crate::link::model_set_hash_of`] of the three files), when
    /// decoded from them.
    pub set_hash: Option<String>,
}

/// Why a model set does not decode.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelsError {
    /// One of its files.
    #[error("the {which}: {error}")]
    File {
        /// Which model.
        which: &'static str,
        /// What is wrong with its file.
        error: ModelFileError,
    },
    /// The stateful surrogate's file holds a window model.
    #[error("the stateful surrogate's file is not a trial-context model")]
    NotTrial,
}

impl Models {
    /// Decode the surrogate and the two policies from their files' bytes.
    pub fn decode(lstm: &[u8], dqn: &[u8], td3: &[u8]) -> Result<Models, ModelsError> {
        let set_hash = Some(crate::link::model_set_hash_of(lstm, dqn, td3));
        let file = |which: &'static str| move |error| ModelsError::File { which, error };
        let surrogate = weights::from_bytes(lstm, None).map_err(file("surrogate"))?.0;
        let dqn = policy::from_bytes(dqn).map_err(file("DQN policy"))?;
        let td3 = policy::from_bytes(td3).map_err(file("TD3 policy"))?;
        Ok(Models { set_hash, ..Models::new(surrogate, dqn, td3) })
    }

    /// From models already decoded.
    pub fn new(surrogate: Surrogate, dqn: PolicyFile, td3: PolicyFile) -> Models {
        let plant = SurrogatePlant::new(&surrogate);
        Models { surrogate, plant, dqn, td3, trial: None, trial_model: None, set_hash: None }
    }

    /// Add the stateful surrogate (a `--context trial` model file's bytes) as the plant
    /// `surrogate-trial`. Its observations keep the window model's scaling.
    pub fn with_trial(mut self, lstm_trial: &[u8]) -> Result<Models, ModelsError> {
        let file = |error| ModelsError::File { which: "stateful surrogate", error };
        let (m, meta) = weights::from_bytes(lstm_trial, None).map_err(file)?;
        if crate::surrogate::trial::context_of(&meta).map_err(file)? != crate::surrogate::trial::Context::Trial {
            return Err(ModelsError::NotTrial);
        }
        self.trial = Some(SurrogateTrialPlant::new(&m));
        let start = crate::surrogate::trial::start_of(&meta).map_err(file)?;
        self.trial_model = Some((m, start));
        Ok(self)
    }

    /// The shadows of rig trials as the set predicts them ([`crate::surrogate::shadow`]): by
    /// its stateful surrogate where it has one (as its file says it starts), else by its
    /// window surrogate; `catheter validate --model` of the same file predicts the same.
    pub fn shadows(&self) -> crate::surrogate::shadow::Shadows {
        self.shadows_within(&crate::surrogate::calibration::Calibration::default())
    }

    /// [`Models::shadows`] with `outer`'s operators around the surrogate's own (a diagnosis's
    /// verdict in place, as `catheter calibrate` puts it).
    pub fn shadows_within(&self, outer: &crate::surrogate::calibration::Calibration) -> crate::surrogate::shadow::Shadows {
        use crate::surrogate::shadow::Shadows;
        use crate::surrogate::trial::{Context, Start};
        let (m, context, start) = match &self.trial_model {
            Some((m, start)) => (m, Context::Trial, *start),
            None => (&self.surrogate, Context::Window, Start::Warmup),
        };
        let mut m = m.clone();
        m.calibration = outer.clone().around(&m.calibration);
        Shadows::new(m, context, start)
    }

    /// A fresh surrogate plant (sharing the weights).
    pub fn surrogate_plant(&self) -> SurrogatePlant {
        self.plant.clone()
    }

    /// The controller `agent`; the planner plans to within `epsilon_mm`. A manual agent
    /// plays [`Scripted`] actions.
    pub fn controller(&self, agent: AgentKind, epsilon_mm: f64) -> Box<dyn Controller> {
        match agent {
            AgentKind::Td3 => policy_controller(&self.td3),
            AgentKind::Dqn => policy_controller(&self.dqn),
            AgentKind::Baseline | AgentKind::Planner | AgentKind::Manual => {
                model_controller(agent, self.surrogate_plant(), epsilon_mm).expect("a model-based agent")
            }
        }
    }
}

/// The controller of a policy file.
pub fn policy_controller(f: &PolicyFile) -> Box<dyn Controller> {
    match &f.policy {
        Policy::Dqn(a) => Box::new(a.clone()),
        Policy::Td3(a) => Box::new(a.clone()),
    }
}

/// The controllers that need no policy file: the baseline and the planner (on the surrogate
/// `model`; the planner plans to within `epsilon_mm`) and the manual one; `None` for a policy.
pub fn model_controller(agent: AgentKind, model: SurrogatePlant, epsilon_mm: f64) -> Option<Box<dyn Controller>> {
    Some(match agent {
        AgentKind::Baseline => Box::new(JacobianController::new(model)),
        AgentKind::Planner => Box::new(Planner::new(model, PlannerConfig { epsilon_mm, ..PlannerConfig::default() })),
        AgentKind::Manual => Box::new(Scripted::default()),
        AgentKind::Td3 | AgentKind::Dqn => return None,
    })
}

/// A controller that plays the action it is given (a visitor's key press, or a link's
/// `actions` on replay).
#[derive(Clone, Debug, Default)]
pub struct Scripted {
    /// The action the next step plays, deg.
    pub next_deg: [f64; 2],
}

impl Controller for Scripted {
    fn name(&self) -> &str {
        "manual"
    }
    fn act(&mut self, _o: &Observation) -> [f64; 2] {
        self.next_deg
    }
}

/// The surrogate or the twin behind one type.
// One plant per run, never stored in bulk: the twin's size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum AnyPlant {
    /// The LSTM surrogate.
    Surrogate(SurrogatePlant),
    /// The stateful LSTM surrogate.
    SurrogateTrial(SurrogateTrialPlant),
    /// The physics twin.
    Twin(TwinPlant),
    /// A live rig, stepped from outside ([`Runner::prepare`], [`Runner::measured`]).
    Rig(RigPlant),
}

/// Why a setup cannot run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RunError {
    /// The plant `surrogate-trial` without the stateful surrogate loaded.
    #[error("the stateful surrogate (models/lstm_trial.safetensors) is not loaded")]
    NoTrialModel,
    /// The plant `rig` without a bridge.
    #[error("no bridge connected: the rig plant runs through the bridge")]
    RigNeedsBridge,
    /// A drawn path without waypoints.
    #[error("the drawn path has no waypoints")]
    NoWaypoints,
}

impl AnyPlant {
    /// The plant `kind`: the surrogate `surrogate`, the stateful surrogate `trial` (if there
    /// is one), or the twin of `rig` (its geometry and effects) seeded `seed`; the rig runs
    /// only through the bridge ([`Runner::on_rig`]).
    pub fn of(kind: PlantKind, rig: &RigParams, seed: u64, surrogate: SurrogatePlant, trial: Option<SurrogateTrialPlant>) -> Result<AnyPlant, RunError> {
        match kind {
            PlantKind::Surrogate => Ok(AnyPlant::Surrogate(surrogate)),
            PlantKind::SurrogateTrial => trial.map(AnyPlant::SurrogateTrial).ok_or(RunError::NoTrialModel),
            PlantKind::Twin => Ok(AnyPlant::Twin(TwinPlant { twin: Twin::new(rig.clone(), seed) })),
            PlantKind::Rig => Err(RunError::RigNeedsBridge),
        }
    }

    /// The twin, where this is the twin.
    pub fn twin(&self) -> Option<&Twin> {
        match self {
            AnyPlant::Twin(t) => Some(&t.twin),
            AnyPlant::Surrogate(_) | AnyPlant::SurrogateTrial(_) | AnyPlant::Rig(_) => None,
        }
    }
}

impl Plant for AnyPlant {
    fn reset(&mut self, cmd: ServoCommand) -> [f64; 2] {
        match self {
            AnyPlant::Surrogate(p) => p.reset(cmd),
            AnyPlant::SurrogateTrial(p) => p.reset(cmd),
            AnyPlant::Twin(p) => p.reset(cmd),
            AnyPlant::Rig(p) => p.reset(cmd),
        }
    }
    fn step(&mut self, cmd: ServoCommand) -> [f64; 2] {
        match self {
            AnyPlant::Surrogate(p) => p.step(cmd),
            AnyPlant::SurrogateTrial(p) => p.step(cmd),
            AnyPlant::Twin(p) => p.step(cmd),
            AnyPlant::Rig(p) => p.step(cmd),
        }
    }
    fn name(&self) -> &'static str {
        match self {
            AnyPlant::Surrogate(p) => p.name(),
            AnyPlant::SurrogateTrial(p) => p.name(),
            AnyPlant::Twin(p) => p.name(),
            AnyPlant::Rig(p) => p.name(),
        }
    }
    fn reseed(&mut self, seed: u64) {
        match self {
            AnyPlant::Surrogate(p) => p.reseed(seed),
            AnyPlant::SurrogateTrial(p) => p.reseed(seed),
            AnyPlant::Twin(p) => p.reseed(seed),
            AnyPlant::Rig(p) => p.reseed(seed),
        }
    }
}

/// What happened at each step, from the reset (entry 0, action zero) on.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// The tip (before observation noise), mm.
    pub true_mm: Vec<[f64; 2]>,
    /// The tip as the controller observed it, mm.
    pub observed_mm: Vec<[f64; 2]>,
    /// The goal at that step, mm.
    pub goal_mm: Vec<[f64; 2]>,
    /// The action that led to it (dθ1, dθ3), deg.
    pub action_deg: Vec<[f64; 2]>,
    /// The servo command held after it (Servo1, Servo3), deg.
    pub command_deg: Vec<[f64; 2]>,
    /// The tip's distance to the goal, mm.
    pub error_mm: Vec<f64>,
}

impl Trace {
    fn push(&mut self, true_mm: [f64; 2], o: &Observation, action_deg: [f64; 2]) {
        self.true_mm.push(true_mm);
        self.observed_mm.push(o.position_mm);
        self.goal_mm.push(o.goal_mm);
        self.action_deg.push(action_deg);
        self.command_deg.push([o.command.servo1_deg, o.command.servo3_deg]);
        self.error_mm.push(distance(true_mm, o.goal_mm));
    }
    /// Steps taken (the reset is not a step).
    pub fn steps(&self) -> usize {
        self.true_mm.len().saturating_sub(1)
    }
}

/// A run's figures, as `catheter eval` computes them for the same episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Regulation: within ε before Tmax. Paths: every waypoint reached.
    pub success: bool,
    /// Steps taken.
    pub steps: usize,
    /// Regulation: `|ex|, |ey|` at the end, mm. Paths: to the last waypoint aimed at.
    pub final_abs_error_mm: [f64; 2],
    /// `‖e‖` at the end, mm.
    pub final_error_mm: f64,
    /// Regulation: the mean distance to the goal over the steps taken. Paths: the paper's
    /// `ē`, the mean of the waypoint errors.
    pub mean_error_mm: f64,
    /// Regulation: the largest distance over the steps. Paths: the largest waypoint error.
    pub max_error_mm: f64,
    /// Waypoints (1 for regulation).
    pub waypoints: usize,
    /// Waypoints reached (regulation: 1 on success).
    pub reached: usize,
}

/// Where a run stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// It steps when asked.
    Running,
    /// A manual run waiting for the visitor's next action.
    Waiting,
    /// The task has ended.
    Finished,
}

enum TaskRun {
    Regulation(RegulationRun),
    Path(PathRun),
}

/// One run (see the module doc).
pub struct Runner {
    /// The environment (its plant is the run's plant).
    pub env: CatheterEnv<AnyPlant>,
    ctrl: Box<dyn Controller>,
    manual: Scripted,
    task: TaskRun,
    /// The controller.
    pub agent: AgentKind,
    /// The plant.
    pub plant: PlantKind,
    actions: Vec<[f64; 2]>,
    retarget: Vec<Retarget>,
    next_retarget: usize,
    /// The action [`Runner::prepare`] chose for the next step.
    prepared: Option<[f64; 2]>,
    trace: Trace,
    fp: Fingerprint,
}

impl Runner {
    /// The setup's main run.
    pub fn primary(setup: &Setup, models: &Models) -> Result<Runner, RunError> {
        Runner::new(setup, setup.agent, setup.plant, models)
    }

    /// The second run of the setup's comparison, if it has one.
    pub fn comparison(setup: &Setup, models: &Models) -> Option<Result<Runner, RunError>> {
        let (agent, plant) = match setup.compare? {
            Compare::Agent(a) => (a, setup.plant),
            Compare::Plant(p) => (setup.agent, p),
        };
        let mut s = setup.clone();
        if agent != AgentKind::Manual {
            s.actions.clear();
        }
        Some(Runner::new(&s, agent, plant, models))
    }

    /// The waypoints of the setup's path task (`None` for regulation).
    pub fn waypoints(setup: &Setup) -> Option<Vec<[f64; 2]>> {
        match setup.task {
            TaskKind::Regulation => None,
            TaskKind::Line => Some(tasks::waypoints(PathKind::Line, setup.waypoints)),
            TaskKind::HalfSine => Some(tasks::waypoints(PathKind::HalfSine, setup.waypoints)),
            TaskKind::Drawn => Some(setup.path_mm.clone()),
        }
    }

    /// The run of `setup` with this controller on this plant, reset and ready to step.
    pub fn new(setup: &Setup, agent: AgentKind, plant: PlantKind, models: &Models) -> Result<Runner, RunError> {
        let any = AnyPlant::of(plant, &RigParams::with_effects(&setup.effects), setup.seed, models.surrogate_plant(), models.trial.clone())?;
        Runner::with_plant(setup, agent, plant, any, models)
    }

    /// The setup's main run on a live rig whose tracker last saw the tip at `tip_mm` (the rig
    /// has been brought to the setup's start). Step it with [`Runner::prepare`], then
    /// [`Runner::measured`] and [`Runner::step`] once the rig has held the command.
    pub fn on_rig(setup: &Setup, models: &Models, tip_mm: [f64; 2]) -> Result<Runner, RunError> {
        Runner::with_plant(setup, setup.agent, PlantKind::Rig, AnyPlant::Rig(RigPlant { latest_mm: tip_mm }), models)
    }

    fn with_plant(setup: &Setup, agent: AgentKind, plant: PlantKind, any: AnyPlant, models: &Models) -> Result<Runner, RunError> {
        let wps = Runner::waypoints(setup);
        if wps.as_ref().is_some_and(|w| w.is_empty()) {
            return Err(RunError::NoWaypoints);
        }
        let s = &models.surrogate;
        let cfg = EnvConfig { noise_mm: if setup.noise { EnvConfig::default().noise_mm } else { 0.0 }, epsilon_mm: setup.eps_mm, ..EnvConfig::default() };
        let mut env = CatheterEnv::new(any, s, cfg, GoalMode::Fixed(setup.goal_mm));
        let start = ServoCommand::new(setup.start_deg[0], setup.start_deg[1]);
        let rule = setup.path_rule();
        let plan_eps = if wps.is_some() { rule.reach_mm } else { setup.eps_mm };
        let ctrl = models.controller(agent, plan_eps);
        let task = match &wps {
            None => TaskRun::Regulation(RegulationRun::new(&mut env, start, setup.goal_mm, setup.seed)),
            Some(w) => TaskRun::Path(PathRun::new(&mut env, w, start, &rule, setup.seed)),
        };
        let mut r = Runner {
            env,
            ctrl,
            manual: Scripted::default(),
            task,
            agent,
            plant,
            actions: if agent == AgentKind::Manual { setup.actions.clone() } else { Vec::new() },
            // Goal moves apply to regulation only.
            retarget: if wps.is_none() { setup.retarget.clone() } else { Vec::new() },
            next_retarget: 0,
            prepared: None,
            trace: Trace::default(),
            fp: Fingerprint::new(),
        };
        let (p, o) = (r.env.true_position_mm(), r.env.observation());
        r.trace.push(p, &o, [0.0, 0.0]);
        r.fp.add_f64(p[0]);
        r.fp.add_f64(p[1]);
        Ok(r)
    }

    /// Where the run stands.
    pub fn status(&self) -> Status {
        let done = match &self.task {
            TaskRun::Regulation(r) => r.finished(),
            TaskRun::Path(p) => p.finished(),
        };
        if done {
            Status::Finished
        } else if self.agent == AgentKind::Manual && self.trace.steps() >= self.actions.len() {
            Status::Waiting
        } else {
            Status::Running
        }
    }

    /// One step; false if none was taken (the run has ended, or a manual run has no action).
    /// A path run may close several waypoints before its step, or close the last one without
    /// a step (and then return false).
    pub fn step(&mut self) -> bool {
        if self.status() != Status::Running {
            return false;
        }
        self.apply_retargets();
        let k = self.trace.steps();
        let ctrl: &mut dyn Controller = if let Some(a) = self.prepared.take() {
            self.manual.next_deg = a;
            &mut self.manual
        } else if self.agent == AgentKind::Manual {
            self.manual.next_deg = self.actions[k];
            &mut self.manual
        } else {
            self.ctrl.as_mut()
        };
        let step: Option<TaskStep> = match &mut self.task {
            TaskRun::Regulation(r) => r.step(&mut self.env, ctrl),
            TaskRun::Path(p) => p.step(&mut self.env, ctrl),
        };
        let Some(s) = step else { return false };
        self.trace.push(s.true_mm, &s.result.obs, s.action_deg);
        for v in [s.action_deg[0], s.action_deg[1], s.true_mm[0], s.true_mm[1]] {
            self.fp.add_f64(v);
        }
        true
    }

    /// The goal moves due by this step.
    fn apply_retargets(&mut self) {
        let k = self.trace.steps();
        while let Some(r) = self.retarget.get(self.next_retarget).filter(|r| r.step <= k).copied() {
            if let TaskRun::Regulation(run) = &mut self.task {
                run.retarget(&mut self.env, r.goal_mm);
            }
            self.next_retarget += 1;
        }
    }

    /// Choose the next step's action now and return the servo command it leads to (for a live
    /// rig: send it, let the rig hold it for a period, hand the tracker's position to
    /// [`Runner::measured`], then [`Runner::step`] plays this action). `None` if the run cannot
    /// step. Asking again before the step returns the same command.
    pub fn prepare(&mut self) -> Option<ServoCommand> {
        if self.status() != Status::Running {
            return None;
        }
        self.apply_retargets();
        let k = self.trace.steps();
        let o = match &mut self.task {
            TaskRun::Regulation(r) => *r.observation(),
            TaskRun::Path(p) => {
                if !p.advance(&mut self.env) {
                    return None;
                }
                *p.observation()
            }
        };
        let action = match self.prepared {
            Some(a) => a,
            None if self.agent == AgentKind::Manual => self.actions[k],
            None => self.ctrl.act(&o),
        };
        self.prepared = Some(action);
        Some(next_command(o.command, action))
    }

    /// A live rig's tracker position after the prepared command was held (ignored on the
    /// twin and the surrogate).
    pub fn measured(&mut self, tip_mm: [f64; 2]) {
        if let AnyPlant::Rig(r) = &mut self.env.plant {
            r.latest_mm = tip_mm;
        }
    }

    /// Step until the run ends (or a manual run runs out of actions); returns the steps taken.
    pub fn run_to_end(&mut self) -> usize {
        let mut n = 0;
        while self.step() {
            n += 1;
        }
        n
    }

    /// A manual run: play `action_deg` as the next step (recorded for the link).
    pub fn act(&mut self, action_deg: [f64; 2]) -> bool {
        if self.agent != AgentKind::Manual || self.status() == Status::Finished {
            return false;
        }
        self.actions.truncate(self.trace.steps());
        self.actions.push(action_deg);
        self.step()
    }

    /// A manual run on a live rig: queue `action_deg` as the next step's action without
    /// stepping ([`Runner::prepare`] then plays it). False if the run is not manual or has ended.
    pub fn push_action(&mut self, action_deg: [f64; 2]) -> bool {
        if self.agent != AgentKind::Manual || self.status() == Status::Finished || self.prepared.is_some() {
            return false;
        }
        self.actions.truncate(self.trace.steps());
        self.actions.push(action_deg);
        true
    }

    /// Move a regulation's goal from the next step on (recorded for the link); ignored on a
    /// path or once the run has ended.
    pub fn retarget_now(&mut self, goal_mm: [f64; 2]) {
        if !matches!(self.task, TaskRun::Regulation(_)) || self.status() == Status::Finished {
            return;
        }
        let step = self.trace.steps();
        self.retarget.truncate(self.next_retarget);
        self.retarget.push(Retarget { step, goal_mm });
    }

    /// The manual actions taken (or to replay), deg.
    pub fn actions(&self) -> &[[f64; 2]] {
        &self.actions
    }

    /// The goal moves applied and pending.
    pub fn retargets(&self) -> &[Retarget] {
        &self.retarget
    }

    /// A path's waypoints, mm (`None` for regulation).
    pub fn waypoints_mm(&self) -> Option<&[[f64; 2]]> {
        match &self.task {
            TaskRun::Path(p) => Some(p.waypoints_mm()),
            TaskRun::Regulation(_) => None,
        }
    }

    /// Everything that happened so far.
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// The fingerprint of the run so far: FNV-1a over the bits of the reset position and, for
    /// every step, the action and the tip's position.
    pub fn fingerprint(&self) -> u64 {
        self.fp.finish()
    }

    /// The run's figures so far (the trace's, with the task's own success and errors; nothing
    /// is copied, so the page can ask on every frame).
    pub fn metrics(&self) -> Metrics {
        let t = &self.trace;
        let last = t.steps();
        let (p, g) = (t.true_mm[last], t.goal_mm[last]);
        let abs = [(p[0] - g[0]).abs(), (p[1] - g[1]).abs()];
        let (success, mean_error_mm, max_error_mm, waypoints, reached) = match &self.task {
            TaskRun::Regulation(r) => {
                let d = &t.error_mm[1..];
                let mean = if d.is_empty() { t.error_mm[0] } else { d.iter().sum::<f64>() / d.len() as f64 };
                (r.succeeded(), mean, d.iter().cloned().fold(0.0, f64::max), 1, usize::from(r.succeeded()))
            }
            TaskRun::Path(run) => {
                let (mean, max, reached) = run.errors();
                let n = run.waypoints_mm().len();
                (run.finished() && reached == n, mean, max, n, reached)
            }
        };
        Metrics { success, steps: last, final_abs_error_mm: abs, final_error_mm: libm::hypot(abs[0], abs[1]), mean_error_mm, max_error_mm, waypoints, reached }
    }

    /// The twin's catheter shape (clamp to tip, mm), on the twin.
    pub fn shape_mm(&self) -> Option<Vec<[f64; 2]>> {
        self.env.plant.twin().map(Twin::shape_mm)
    }

    /// The field's direction at the tip, rad, on the twin.
    pub fn field_direction_rad(&self) -> Option<f64> {
        self.env.plant.twin().map(Twin::field_direction_rad)
    }
}

/// Where the surrogate's tip settles along the edge of the servos' ranges (Servo3 at 0, Servo1
/// at its top, Servo3 at its top, Servo1 at its bottom): the outline of the goals it can reach,
/// `n` points per edge, mm.
pub fn settled_outline_mm(plant: &mut SurrogatePlant, n: usize) -> Vec<[f64; 2]> {
    let (a0, a1) = SERVO1_RANGE_DEG;
    let (c0, c1) = SERVO3_RANGE_DEG;
    let lerp = |a: f64, b: f64, k: usize| a + (b - a) * k as f64 / n as f64;
    let mut out = Vec::with_capacity(4 * n + 1);
    for k in 0..n {
        out.push(plant.settled_mm(ServoCommand::new(lerp(a0, a1, k), c0)));
    }
    for k in 0..n {
        out.push(plant.settled_mm(ServoCommand::new(a1, lerp(c0, c1, k))));
    }
    for k in 0..n {
        out.push(plant.settled_mm(ServoCommand::new(lerp(a1, a0, k), c1)));
    }
    for k in 0..=n {
        out.push(plant.settled_mm(ServoCommand::new(a0, lerp(c1, c0, k))));
    }
    out
}
