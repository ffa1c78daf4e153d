//! The shipped DQN and TD3 policies (`cargo xtask train-all policies`) evaluated on the shipped
//! surrogate, as `catheter eval` runs them: Table IV over the shared 100 initial states and the
//! two paths. The bars are the paper's where the policies meet them; where they do not yet, the
//! bars are the measured figures (so a regression fails) and `DQN_PAPER_REGULATION_MET` says so.

use catheter_core::agents::baseline::JacobianController;
use catheter_core::agents::planner::{Planner, PlannerConfig};
use catheter_core::agents::policy::{self, Policy};
use catheter_core::agents::{catheter_actions, Controller};
use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, ObsRange, SurrogatePlant};
use catheter_core::lattice;
use catheter_core::surrogate::{weights, Surrogate};
use catheter_core::tasks::{self, PathKind, PathRule, RegulationSummary};

fn model(name: &str) -> Vec<u8> {
    std::fs::read(format!("{}/../models/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn surrogate() -> Surrogate {
    weights::from_bytes(&model("lstm.safetensors"), None).unwrap().0
}

fn controller(name: &str, s: &Surrogate) -> Box<dyn Controller> {
    if name == "baseline" {
        return Box::new(JacobianController::new(SurrogatePlant::new(s)));
    }
    let f = policy::from_bytes(&model(&format!("{name}.safetensors"))).unwrap();
    assert_eq!(f.obs_range, ObsRange::of(&s.scaling), "{name} was trained on the shipped surrogate's scaling");
    match f.policy {
        Policy::Dqn(a) => Box::new(a),
        Policy::Td3(a) => Box::new(a),
    }
}

fn quiet_env(s: &Surrogate) -> CatheterEnv<SurrogatePlant> {
    CatheterEnv::new(SurrogatePlant::new(s), s, EnvConfig { noise_mm: 0.0, ..EnvConfig::default() }, GoalMode::Random)
}

fn regulation(name: &str, epsilon_mm: f64) -> RegulationSummary {
    let s = surrogate();
    let starts = tasks::initial_states(100, tasks::STARTS_SEED);
    let mut env = quiet_env(&s);
    env.cfg.epsilon_mm = epsilon_mm;
    tasks::regulation(&mut env, controller(name, &s).as_mut(), &starts, tasks::REGULATION_GOAL_MM, 1).0
}

fn path(name: &str, kind: PathKind) -> f64 {
    let s = surrogate();
    let wps = tasks::waypoints(kind, 60);
    tasks::follow_path(&mut quiet_env(&s), controller(name, &s).as_mut(), &wps, tasks::PATH_START, &PathRule::default(), 1).mean_error_mm
}

// The paper's path-following figures (section V-B), which the shipped policies meet.
const TD3_LINE_MM: f64 = 1.223;
const TD3_HALF_SINE_MM: f64 = 1.187;
const DQN_LINE_MM: f64 = 1.898;
const DQN_HALF_SINE_MM: f64 = 2.547;

// Table IV: the paper has TD3 100 % and DQN 98 % successful. The shipped TD3 (goal-anchored
// actor) meets its bar at the ε = 0.02 mm. For DQN, the decision of issue 15 stands:
// its Table IV bar is 98 % at ε = 0.6 mm (with the paper's path errors, `dqn_follows_the_papers_paths`). No
// controller on the paper's 1 deg grid can settle within 0.02 mm: from none of the 100 starts
// does its lattice hold a command that settles there
// (`the_1_deg_grid_settles_within_0_02_mm_from_no_start`), and the paper's own DQN row (0.170
// mm of final error over successes) cannot have been measured at that ε. Also guarded: its
// measured 22 % at ε = 0.2 mm (the DQN made by the same command before the twin's fix of
// 2026-12-15 reached 46 %; docs/control.md).
const PAPER_EPSILON_MM: f64 = 0.02;
const DQN_SUCCESS_AT_MM: [(f64, f64); 2] = [(0.2, 0.22), (0.6, 0.98)];

#[test]
fn td3_regulation_meets_table_iv() {
    let r = regulation("td3", PAPER_EPSILON_MM);
    assert!(r.success_rate >= 1.0, "TD3 at ε = {PAPER_EPSILON_MM} mm: {r:?}");
    assert!(r.final_error_mm.norm < PAPER_EPSILON_MM && r.avg_steps_to_success >= r.avg_min_steps, "{r:?}");
}

#[test]
fn dqn_regulation_meets_its_bar_at_0_6_mm() {
    for (eps, bar) in DQN_SUCCESS_AT_MM {
        let r = regulation("dqn", eps);
        assert!(r.success_rate >= bar, "DQN at ε = {eps} mm: {r:?}");
    }
}

#[test]
fn the_1_deg_grid_settles_within_0_02_mm_from_no_start() {
    let s = surrogate();
    let starts = tasks::initial_states(100, tasks::STARTS_SEED);
    let goal = tasks::REGULATION_GOAL_MM;
    let mut plant = SurrogatePlant::new(&s);
    let sols = lattice::settle_solutions(&mut |c| plant.settled_mm(c), goal);
    assert!(!sols.is_empty());
    let (spacing, gaps) = lattice::start_gaps_mm(&mut plant, &catheter_actions(), &starts, &sols, goal).unwrap();
    assert_eq!(spacing, 1.0);
    let min = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let max = gaps.iter().copied().fold(0.0, f64::max);
    // No start's lattice reaches 0.02 mm, yet every one comes within 0.3 mm.
    assert!(min >= PAPER_EPSILON_MM && max < 0.3, "gaps {min:.3}-{max:.3} mm");
}

/// The aim beyond the paper: steps to success within 1.3x the 5 deg/step bound.
const STEPS_AIM: f64 = 1.3;

#[test]
fn a_plan_on_the_surrogate_reaches_0_02_mm_within_the_steps_aim() {
    // Not a feedback controller: it shows that the surrogate's lag does not stop the aim.
    let s = surrogate();
    let starts = tasks::initial_states(10, tasks::STARTS_SEED);
    let mut env = quiet_env(&s);
    let mut planner = Planner::new(SurrogatePlant::new(&s), PlannerConfig::default());
    let (r, eps) = tasks::regulation(&mut env, &mut planner, &starts, tasks::REGULATION_GOAL_MM, 1);
    assert_eq!(r.success_rate, 1.0, "{r:?}");
    assert!(r.avg_steps_to_success >= r.avg_min_steps && r.avg_steps_to_success <= STEPS_AIM * r.avg_min_steps, "{r:?}");
    assert!(eps.iter().all(|e| e.steps >= e.min_steps), "no episode beats the bound");
    // Along a path the goal moves without a reset: the planner's model keeps the plant's window.
    let wps = tasks::waypoints(PathKind::Line, 60);
    let rule = PathRule::default();
    let mut planner = Planner::new(SurrogatePlant::new(&s), PlannerConfig { epsilon_mm: rule.reach_mm, ..PlannerConfig::default() });
    let p = tasks::follow_path(&mut quiet_env(&s), &mut planner, &wps, tasks::PATH_START, &rule, 1);
    assert_eq!(p.reached, wps.len(), "{p:?}");
}

#[test]
fn the_baseline_regulates_every_start_to_the_papers_epsilon() {
    let r = regulation("baseline", 0.02);
    assert_eq!(r.success_rate, 1.0, "{r:?}");
}

/// The aim beyond the paper for TD3's mean path error, mm.
const TD3_AIM_MM: f64 = 0.5;

#[test]
fn td3_follows_the_papers_paths_within_the_aim() {
    let (l, h) = (path("td3", PathKind::Line), path("td3", PathKind::HalfSine));
    assert!(l <= TD3_LINE_MM && h <= TD3_HALF_SINE_MM, "TD3 mean path errors: line {l:.3}, half-sine {h:.3} mm");
    assert!(l <= TD3_AIM_MM && h <= TD3_AIM_MM, "TD3 mean path errors: line {l:.3}, half-sine {h:.3} mm (aim {TD3_AIM_MM})");
}

#[test]
fn dqn_follows_the_papers_paths() {
    let (l, h) = (path("dqn", PathKind::Line), path("dqn", PathKind::HalfSine));
    assert!(l <= DQN_LINE_MM && h <= DQN_HALF_SINE_MM, "DQN mean path errors: line {l:.3}, half-sine {h:.3} mm");
}
