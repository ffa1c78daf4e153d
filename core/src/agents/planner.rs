//! An open-loop planner on the surrogate: a reference for how few steps the goal takes, not a
//! controller for the rig.
//!
//! At an episode's first step it searches, on its own copy of the surrogate, for the shortest
//! action sequence (at most [`MAX_STEP_DEG`] per servo per step) after which the tip is within
//! ε of the goal, then plays it. For `T` from the 5 deg/step bound up, it starts from the
//! straight line to the nearest command that settles on the goal (full speed, then hold) and
//! refines it by Gauss-Newton on the tip's position at step `T`: the surrogate's output there
//! depends only on its window, the last [`WINDOW`] commands, so an action before the window
//! moves every command in it alike, and the Jacobian takes `2 min(T, WINDOW)` short rollouts.
//! The plan can lead the surrogate's lag (command past the goal and come back), which is how it
//! beats "move, then wait for the tip to settle". Where the plant is not the surrogate, or the
//! plan runs out, the Jacobian baseline takes over.

use crate::agents::baseline::JacobianController;
use crate::agents::Controller;
use crate::env::{distance, next_command, Observation, Plant, SurrogatePlant};
use crate::lattice::{settle_solutions, settle_solutions_from};
use crate::linalg::solve2;
use crate::rig::{ServoCommand, MAX_STEP_DEG};
use crate::surrogate::WINDOW;

/// The planner's search limits.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannerConfig {
    /// ε it plans to, mm (the evaluation's).
    pub epsilon_mm: f64,
    /// Horizons tried beyond the 5 deg/step bound.
    pub extra_steps: usize,
    /// Gauss-Newton iterations per horizon.
    pub iterations: usize,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig { epsilon_mm: 0.02, extra_steps: 15, iterations: 40 }
    }
}

/// The planner (see the module doc).
#[derive(Clone, Debug)]
pub struct Planner {
    model: SurrogatePlant,
    /// Search limits.
    pub cfg: PlannerConfig,
    fallback: JacobianController,
    solutions: Option<([f64; 2], Vec<ServoCommand>)>,
    plan: Vec<[f64; 2]>,
    next: usize,
    last_command: Option<ServoCommand>,
}

impl Planner {
    /// A planner on the surrogate `model`.
    pub fn new(model: SurrogatePlant, cfg: PlannerConfig) -> Self {
        let fallback = JacobianController::new(model.clone());
        Planner { model, cfg, fallback, solutions: None, plan: Vec::new(), next: 0, last_command: None }
    }

    /// The commands that settle on `goal_mm`, found once per goal: by Newton's method from the
    /// last goal's when it is within 2 mm (a path's next waypoint), else by a full scan.
    fn solutions(&mut self, goal_mm: [f64; 2]) -> Vec<ServoCommand> {
        if self.solutions.as_ref().is_none_or(|(g, _)| *g != goal_mm) {
            let m = &mut self.model;
            let near = match &self.solutions {
                Some((g, seeds)) if distance(*g, goal_mm) < 2.0 => settle_solutions_from(&mut |c| m.settled_mm(c), seeds, goal_mm),
                _ => Vec::new(),
            };
            let sols = if near.is_empty() { settle_solutions(&mut |c| m.settled_mm(c), goal_mm) } else { near };
            self.solutions = Some((goal_mm, sols));
        }
        self.solutions.as_ref().map(|(_, s)| s.clone()).unwrap_or_default()
    }

    /// Tip positions after each action of `plan` from the model's state `from` holding `cmd`,
    /// and the state (plant, command) just before action `keep`.
    fn rollout(from: &SurrogatePlant, cmd: ServoCommand, plan: &[[f64; 2]], keep: usize) -> (Vec<[f64; 2]>, (SurrogatePlant, ServoCommand)) {
        let (mut p, mut c) = (from.clone(), cmd);
        let mut tips = Vec::with_capacity(plan.len());
        let mut kept = None;
        for (k, &a) in plan.iter().enumerate() {
            if k == keep {
                kept = Some((p.clone(), c));
            }
            c = next_command(c, a);
            tips.push(p.step(c));
        }
        (tips, kept.unwrap_or((p, c)))
    }

    /// The shortest plan found from the model's current state (holding `cmd`) to within ε of
    /// `goal_mm`, cut at its first success; `None` if no horizon tried succeeds.
    pub fn search(&mut self, cmd: ServoCommand, goal_mm: [f64; 2]) -> Option<Vec<[f64; 2]>> {
        let sols = self.solutions(goal_mm);
        let span = |s: &ServoCommand| (s.servo1_deg - cmd.servo1_deg).abs().max((s.servo3_deg - cmd.servo3_deg).abs());
        let target = *sols.iter().min_by(|a, b| span(a).total_cmp(&span(b)))?;
        let bound = libm::ceil(span(&target) / MAX_STEP_DEG - 1e-9).max(1.0) as usize;
        let eps = self.cfg.epsilon_mm;
        for t in bound..=bound + self.cfg.extra_steps {
            let v = [(target.servo1_deg - cmd.servo1_deg) / bound as f64, (target.servo3_deg - cmd.servo3_deg) / bound as f64];
            let mut plan: Vec<[f64; 2]> = (0..t).map(|i| if i < bound { v } else { [0.0, 0.0] }).collect();
            for _ in 0..self.cfg.iterations {
                // The Jacobian's rollouts start where the tip's window at step t begins.
                let (tips, window_start) = Self::rollout(&self.model, cmd, &plan, t.saturating_sub(WINDOW));
                if let Some(k) = tips.iter().position(|&p| distance(p, goal_mm) < eps) {
                    plan.truncate(k + 1);
                    return Some(plan);
                }
                Self::refine(&mut plan, &tips[t - 1], &window_start, goal_mm);
            }
        }
        None
    }

    /// One Gauss-Newton step on the tip's position after the last action, in place; `from` is
    /// the state just before action `plan.len() - WINDOW` (or the first).
    fn refine(plan: &mut [[f64; 2]], tip: &[f64; 2], from: &(SurrogatePlant, ServoCommand), goal_mm: [f64; 2]) {
        const H_DEG: f64 = 1e-3;
        let t = plan.len();
        let s0 = t.saturating_sub(WINDOW);
        // Column of action i (servo c): actions before the window share the first column.
        let mut cols = vec![[[0.0f64; 2]; 2]; t - s0];
        for i in s0..t {
            for c in 0..2 {
                let mut tail = plan[s0..].to_vec();
                tail[i - s0][c] += H_DEG;
                let (tips, _) = Self::rollout(&from.0, from.1, &tail, tail.len());
                let p = tips[t - s0 - 1];
                cols[i - s0][c] = [(p[0] - tip[0]) / H_DEG, (p[1] - tip[1]) / H_DEG];
            }
        }
        let col = |i: usize, c: usize| cols[i.max(s0) - s0][c];
        // Minimum-norm step: Δ = Jᵀ (J Jᵀ + μ I)⁻¹ r.
        let r = [goal_mm[0] - tip[0], goal_mm[1] - tip[1]];
        let mut jj = [[1e-9, 0.0], [0.0, 1e-9]];
        for i in 0..t {
            for c in 0..2 {
                let g = col(i, c);
                jj[0][0] += g[0] * g[0];
                jj[0][1] += g[0] * g[1];
                jj[1][1] += g[1] * g[1];
            }
        }
        jj[1][0] = jj[0][1];
        let (y, _) = solve2(jj, r);
        for (i, a) in plan.iter_mut().enumerate() {
            for (c, v) in a.iter_mut().enumerate() {
                let g = col(i, c);
                *v = (*v + g[0] * y[0] + g[1] * y[1]).clamp(-MAX_STEP_DEG, MAX_STEP_DEG);
            }
        }
    }
}

impl Controller for Planner {
    fn name(&self) -> &str {
        "planner"
    }
    fn act(&mut self, o: &Observation) -> [f64; 2] {
        if o.t == 0 {
            // A new episode (the command is not the one it left) restarts the model from rest
            // as the environment restarts its plant; a new goal alone (path following) keeps it.
            if self.last_command != Some(o.command) {
                self.model.reset(o.command);
            }
            self.plan = self.search(o.command, o.goal_mm).unwrap_or_default();
            self.next = 0;
        }
        let a = match self.plan.get(self.next) {
            Some(&a) => a,
            None => self.fallback.act(o),
        };
        self.next += 1;
        let c = next_command(o.command, a);
        self.model.step(c);
        self.last_command = Some(c);
        a
    }
}
