//! What the page is running: the setup, its run (and the comparison's), and the play state.
//! No DOM here: the run loop (`run_loop`) and the components drive and read it.

use catheter_core::link::{AgentKind, Notice, PlantKind, Setup, Speed, TaskKind};
use catheter_core::runner::{Models, Runner, Status};

/// Steps per second of real time at each speed (`None`: as fast as the frame budget allows).
pub fn steps_per_second(speed: Speed) -> Option<f64> {
    match speed {
        Speed::X1 => Some(10.0),
        Speed::X10 => Some(100.0),
        Speed::Max => None,
    }
}

/// Timing of the stepping, for the footer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timing {
    /// Steps taken at max speed, over all runs.
    pub max_speed_steps: u64,
    /// Milliseconds spent stepping them.
    pub max_speed_ms: f64,
    /// The longest burst of steps in one animation frame, ms.
    pub longest_burst_ms: f64,
    /// The longest time between two animation frames while playing, ms.
    pub longest_frame_ms: f64,
    /// When the first frame with a step was drawn, ms after the page started loading.
    pub first_frame_ms: Option<f64>,
    /// Animation frames timed while playing.
    pub frames: u64,
    /// Of those, the frames longer than `run_loop::SLOW_FRAME_MS`.
    pub slow_frames: u64,
}

impl Timing {
    /// Env steps per second at max speed, if any were timed.
    pub fn steps_per_second(&self) -> Option<f64> {
        (self.max_speed_steps > 0 && self.max_speed_ms > 0.0).then(|| self.max_speed_steps as f64 / (self.max_speed_ms / 1000.0))
    }
}

/// The page's running state.
pub struct Session {
    /// The setup the runs were built from (manual actions and goal moves are read back from
    /// the main run when a link is made).
    pub setup: Setup,
    /// The main run and, when comparing, the second one; empty if the setup cannot run.
    pub runs: Vec<Runner>,
    /// Why the setup cannot run (e.g. the rig without a bridge).
    pub error: Option<String>,
    /// Notices from the link the page was opened with.
    pub notices: Vec<Notice>,
    /// Playing (stepping on every animation frame).
    pub playing: bool,
    /// Steps owed to the real-time clock at 1x and 10x.
    pub owed_steps: f64,
    /// Timing figures.
    pub timing: Timing,
    /// Counts the builds of the runs ([`Session::rebuild`]).
    pub builds: u64,
}

impl Session {
    /// Build the runs of `setup`.
    pub fn new(setup: Setup, models: &Models) -> Session {
        let mut s =
            Session { setup, runs: Vec::new(), error: None, notices: Vec::new(), playing: false, owed_steps: 0.0, timing: Timing::default(), builds: 0 };
        s.rebuild(models);
        s
    }

    /// Build the runs afresh from the setup (the Reset button, or a changed setup).
    pub fn rebuild(&mut self, models: &Models) {
        self.builds += 1;
        self.runs.clear();
        self.error = None;
        self.owed_steps = 0.0;
        if let Some(e) = self.other_set(models) {
            self.error = Some(e);
            return;
        }
        if self.setup.plant == PlantKind::Rig {
            // The rig's run is built once the rig is at the start (`crate::rig`).
            return;
        }
        match Runner::primary(&self.setup, models) {
            Ok(r) => self.runs.push(r),
            Err(e) => self.error = Some(e.to_string()),
        }
        if self.error.is_none() {
            match Runner::comparison(&self.setup, models) {
                Some(Ok(r)) => self.runs.push(r),
                Some(Err(e)) => self.error = Some(format!("the comparison: {e}")),
                None => {}
            }
        }
    }

    /// Why the link's runs cannot run on `models`: it names another set (a link without
    /// `models=` ran the shipped set). Never another set's run under this link's name, in the
    /// page or on the rig.
    pub fn other_set(&self, models: &Models) -> Option<String> {
        let shipped = crate::shipped_set_hash();
        let wanted = self.setup.models.clone().unwrap_or_else(|| shipped.clone());
        let here = models.set_hash.clone().unwrap_or_default();
        (wanted != here).then(|| {
            let has = if here == shipped { "the shipped set".to_string() } else { format!("the set {here}") };
            let ran = if wanted == shipped { "the shipped model set".to_string() } else { format!("the model set {wanted}") };
            format!("this link ran {ran}, which this page does not have (it has {has}): open the link on a page with that set")
        })
    }

    /// Step every run that can step, once; the number of runs that stepped (env steps taken).
    pub fn step(&mut self) -> usize {
        self.runs.iter_mut().map(|r| usize::from(r.step())).sum()
    }

    /// No run can step on its own any more (ended, or a manual run waiting for an action).
    pub fn idle(&self) -> bool {
        self.runs.iter().all(|r| r.status() != Status::Running)
    }

    /// Every run has ended.
    pub fn finished(&self) -> bool {
        !self.runs.is_empty() && self.runs.iter().all(|r| r.status() == Status::Finished)
    }

    /// A manual step: the main run plays `action_deg`; a comparison steps alongside.
    pub fn act(&mut self, action_deg: [f64; 2]) -> bool {
        let Some(main) = self.runs.first_mut() else { return false };
        if self.setup.plant == PlantKind::Rig {
            // The rig's loop plays it in its next period (`crate::rig`).
            return main.push_action(action_deg);
        }
        let stepped = main.act(action_deg);
        if stepped {
            for r in self.runs.iter_mut().skip(1) {
                r.step();
            }
        }
        stepped
    }

    /// Move the regulation goal: mid-run it re-targets every run from the next step (and is
    /// recorded for the link); otherwise it becomes the setup's goal and the runs restart.
    pub fn move_goal(&mut self, goal_mm: [f64; 2], models: &Models) {
        let started = self.runs.first().is_some_and(|r| r.trace().steps() > 0);
        if self.setup.task == TaskKind::Regulation && started && !self.finished() {
            for r in &mut self.runs {
                r.retarget_now(goal_mm);
            }
        } else {
            self.setup.goal_mm = goal_mm;
            self.setup.retarget.clear();
            self.setup.actions.clear();
            self.rebuild(models);
        }
    }

    /// The setup as a link holds it now: the main run's manual actions and goal moves included.
    pub fn link_setup(&self) -> Setup {
        let mut s = self.setup.clone();
        if let Some(r) = self.runs.first() {
            if s.agent == AgentKind::Manual {
                s.actions = r.actions()[..r.actions().len().min(r.trace().steps())].to_vec();
            }
            s.retarget = r.retargets().to_vec();
        }
        s
    }
}
