//! The playground's runner and links: a link's run is the evaluation's episode, manual runs and
//! goal moves replay from their links, and no link makes the parser panic.

use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, SurrogatePlant, TwinPlant};
use catheter_core::link::{AgentKind, PlantKind, Setup, TaskKind};
use catheter_core::rig::effects::Effects;
use catheter_core::rig::{RigParams, Twin};
use catheter_core::rng::Rng;
use catheter_core::runner::{Runner, Status};
use catheter_core::tasks::{self, PathKind, PathRule};

mod common;
use common::shipped_models as models;

#[test]
fn a_links_regulation_run_is_the_evaluations_episode() {
    let m = models();
    let starts = tasks::initial_states(4, tasks::STARTS_SEED);
    for plant in [PlantKind::Surrogate, PlantKind::Twin] {
        let effects = Effects::parse("hysteresis,latency").unwrap();
        let cfg = EnvConfig { noise_mm: 0.3, ..EnvConfig::default() };
        let mut ctrl = m.controller(AgentKind::Td3, 0.02);
        let (_, episodes) = match plant {
            PlantKind::Surrogate => {
                let mut env = CatheterEnv::new(SurrogatePlant::new(&m.surrogate), &m.surrogate, cfg, GoalMode::Random);
                tasks::regulation(&mut env, ctrl.as_mut(), &starts, tasks::REGULATION_GOAL_MM, 5)
            }
            _ => {
                let twin = Twin::new(RigParams::with_effects(&effects), 5);
                let mut env = CatheterEnv::new(TwinPlant { twin }, &m.surrogate, cfg, GoalMode::Random);
                tasks::regulation(&mut env, ctrl.as_mut(), &starts, tasks::REGULATION_GOAL_MM, 5)
            }
        };
        // Episode k of the evaluation, seeded 5 + k, is the link with that start and seed.
        for (k, e) in episodes.iter().enumerate() {
            let s = Setup {
                plant,
                effects: effects.clone(),
                noise: true,
                start_deg: [starts[k].servo1_deg, starts[k].servo3_deg],
                seed: 5 + k as u64,
                ..Setup::default()
            };
            let mut r = Runner::primary(&s, &m).unwrap();
            r.run_to_end();
            let got = r.metrics();
            assert_eq!((got.success, got.steps, got.final_abs_error_mm), (e.success, e.steps, e.final_error_mm), "{plant} episode {k}");
            assert_eq!(r.trace().true_mm, e.trajectory_mm);
            assert_eq!(r.status(), Status::Finished);
        }
    }
}

#[test]
fn a_links_path_run_is_the_evaluations_path() {
    let m = models();
    let wps = tasks::waypoints(PathKind::HalfSine, 60);
    let mut ctrl = m.controller(AgentKind::Baseline, 0.1);
    let mut env = CatheterEnv::new(SurrogatePlant::new(&m.surrogate), &m.surrogate, EnvConfig { noise_mm: 0.0, ..EnvConfig::default() }, GoalMode::Random);
    let want = tasks::follow_path(&mut env, ctrl.as_mut(), &wps, tasks::PATH_START, &PathRule::default(), 1);
    let s = Setup { agent: AgentKind::Baseline, task: TaskKind::HalfSine, ..Setup::default() };
    let mut r = Runner::primary(&s, &m).unwrap();
    r.run_to_end();
    let got = r.metrics();
    assert_eq!((got.mean_error_mm, got.max_error_mm, got.reached, got.steps), (want.mean_error_mm, want.max_error_mm, want.reached, want.steps));
    assert_eq!(r.trace().true_mm, want.trajectory_mm);
}

#[test]
fn a_manual_run_and_its_goal_moves_replay_from_the_link() {
    let m = models();
    let s = Setup { agent: AgentKind::Manual, plant: PlantKind::Twin, compare: None, ..Setup::default() };
    let mut live = Runner::primary(&s, &m).unwrap();
    assert_eq!(live.status(), Status::Waiting);
    assert!(!live.step(), "a manual run waits for an action");
    let mut rng = Rng::new(4);
    for k in 0..25 {
        if k == 10 {
            live.retarget_now([24.0, -12.0]);
        }
        assert!(live.act([rng.range(-5.0, 5.0), rng.range(-2.0, 2.0)]));
    }
    let link = Setup { actions: live.actions().to_vec(), retarget: live.retargets().to_vec(), ..s.clone() }.to_link("http://x/");
    let (back, notices) = Setup::from_link(&link);
    assert!(notices.is_empty());
    let mut replay = Runner::primary(&back, &m).unwrap();
    assert_eq!(replay.run_to_end(), 25);
    assert_eq!(replay.fingerprint(), live.fingerprint());
    assert_eq!(replay.trace(), live.trace());
    assert_eq!(replay.trace().goal_mm[11], [24.0, -12.0]);
    assert_eq!(replay.trace().goal_mm[10], tasks::REGULATION_GOAL_MM);
}

#[test]
fn a_goal_moved_mid_run_retargets_and_replays() {
    let m = models();
    let s = Setup::default();
    let mut live = Runner::primary(&s, &m).unwrap();
    for _ in 0..5 {
        live.step();
    }
    live.retarget_now([25.0, -15.0]);
    live.run_to_end();
    assert!(live.metrics().success, "TD3 reaches the moved goal");
    assert!(live.trace().goal_mm.last() == Some(&[25.0, -15.0]));
    let (back, _) = Setup::from_link(&Setup { retarget: live.retargets().to_vec(), ..s }.to_pairs());
    let mut replay = Runner::primary(&back, &m).unwrap();
    replay.run_to_end();
    assert_eq!(replay.fingerprint(), live.fingerprint());
}

#[test]
fn a_comparison_runs_the_other_agent_or_plant_on_the_same_setup() {
    let m = models();
    let (s, _) = Setup::from_link("#agent=td3&compare=dqn&seed=3&start=-100,30");
    let c = Runner::comparison(&s, &m).unwrap().unwrap();
    assert_eq!((c.agent, c.plant), (AgentKind::Dqn, PlantKind::Surrogate));
    assert_eq!(c.trace().true_mm[0], Runner::primary(&s, &m).unwrap().trace().true_mm[0]);
    let (s, _) = Setup::from_link("#agent=baseline&compare=twin");
    let c = Runner::comparison(&s, &m).unwrap().unwrap();
    assert_eq!((c.agent, c.plant), (AgentKind::Baseline, PlantKind::Twin));
    let (s, n) = Setup::from_link("#agent=dqn&compare=dqn");
    assert!(s.compare.is_none() && n[0].problem.contains("itself"));
}

#[test]
fn the_rig_without_a_bridge_is_an_error_not_a_run() {
    let (s, n) = Setup::from_link("#plant=rig");
    assert!(n.is_empty());
    let e = Runner::primary(&s, &models()).err().unwrap();
    assert_eq!(e, catheter_core::runner::RunError::RigNeedsBridge);
    assert!(e.to_string().contains("no bridge connected"), "{e}");
}

#[test]
fn bad_links_give_notices_and_the_rest_applies() {
    let cases: [(&str, &str, &str); 9] = [
        ("#agent=dqn&colour=red", "colour", "unknown key"),
        ("#agent=dqn&goal=20;-10", "goal", "X,Y"),
        ("#agent=dqn&goal=1e308,5", "goal", "outside"),
        ("#agent=dqn&seed=123456789012345678901234567890", "seed", "whole number"),
        ("#agent=dqn&eps=<script>alert(1)</script>", "eps", "not a number"),
        ("#agent=dqn&effects=%3Cscript%3E", "effects", "unknown effect"),
        ("#agent=dqn&actions=1,2;3", "actions", "entry 2"),
        ("#agent=dqn&task=drawn", "task", "needs a 'path'"),
        ("#agent=dqn&path=NaN,1;2,3", "path", "entry 1"),
    ];
    for (link, key, problem) in cases {
        let (s, n) = Setup::from_link(link);
        assert_eq!(s.agent, AgentKind::Dqn, "{link}");
        assert_eq!(n.len(), 1, "{link}: {n:?}");
        assert_eq!(n[0].key, key, "{link}");
        assert!(n[0].problem.contains(problem), "{link}: {}", n[0]);
    }
    // A 100 kB link: one notice, the rest applies.
    let long = format!("#agent=dqn&path={}", "1,2;".repeat(25_000));
    let (s, n) = Setup::from_link(&long);
    assert_eq!((s.agent, n.len()), (AgentKind::Dqn, 1));
    assert!(n[0].value.chars().count() <= 41);
}

#[test]
fn no_string_makes_the_link_parser_panic() {
    let alphabet: Vec<char> = "=&#?%;,:.-+e0123456789abcdefghijklmnopqrstuvwxyz_<>\"' é\u{0}".chars().collect();
    let keys = [
        "agent",
        "plant",
        "effects",
        "noise",
        "task",
        "goal",
        "start",
        "eps",
        "seed",
        "speed",
        "path",
        "compare",
        "actions",
        "retarget",
        "waypoints",
        "reach",
        "wp_steps",
    ];
    let mut rng = Rng::new(9);
    for _ in 0..20_000 {
        let mut s = String::from("#");
        for _ in 0..rng.below(6) {
            s.push_str(keys[rng.below(keys.len())]);
            s.push('=');
            for _ in 0..rng.below(30) {
                s.push(alphabet[rng.below(alphabet.len())]);
            }
            s.push('&');
        }
        let (setup, _) = Setup::from_link(&s);
        // Whatever it read is a setup the link writes back as itself.
        assert_eq!(Setup::from_link(&setup.to_pairs()).0, setup, "{s}");
    }
}

#[test]
fn a_drawn_path_is_resampled_evenly_with_its_ends_kept() {
    let pts = [[0.0, 0.0], [10.0, 0.0], [10.0, 0.5], [10.0, 10.0]];
    let w = tasks::resample_path(&pts, 21);
    assert_eq!(w.len(), 21);
    assert_eq!((w[0], w[20]), ([0.0, 0.0], [10.0, 10.0]));
    assert_eq!(w[10], [10.0, 0.0]);
    for p in w.windows(2) {
        let d = libm::hypot(p[1][0] - p[0][0], p[1][1] - p[0][1]);
        assert!((d - 1.0).abs() < 0.02, "{d}");
    }
}

/// Drive `r`, a run on a live rig, with `twin` standing in for the rig: send each prepared
/// command, let the twin hold it for a period, hand back what its tracker saw, step.
fn drive_rig(r: &mut Runner, twin: &mut Twin) {
    while let Some(cmd) = r.prepare() {
        // Asking twice before the step gives the same command.
        assert_eq!(r.prepare(), Some(cmd));
        let tip = twin.step(cmd);
        r.measured(tip);
        assert!(r.step());
    }
}

#[test]
fn a_run_on_a_rig_stepped_from_outside_is_the_same_run_on_the_twin() {
    let m = models();
    let effects = Effects::parse("hysteresis,backlash").unwrap();
    for (agent, task) in [(AgentKind::Td3, TaskKind::Regulation), (AgentKind::Baseline, TaskKind::Line), (AgentKind::Dqn, TaskKind::Regulation)] {
        let s = Setup { agent, task, effects: effects.clone(), seed: 11, waypoints: 20, ..Setup::default() };
        let mut on_twin = Runner::new(&s, agent, PlantKind::Twin, &m).unwrap();
        on_twin.run_to_end();
        // The rig's side: the same twin, brought to the start as the plant's reset does.
        let mut twin = Twin::new(RigParams::with_effects(&effects), s.seed);
        twin.restart(s.seed);
        let start = catheter_core::rig::ServoCommand::new(s.start_deg[0], s.start_deg[1]).clamped();
        twin.reset(start);
        let tip = twin.step(start);
        let mut on_rig = Runner::on_rig(&s, &m, tip).unwrap();
        drive_rig(&mut on_rig, &mut twin);
        assert_eq!(on_rig.status(), Status::Finished, "{agent} {task}");
        assert_eq!(on_rig.trace().true_mm, on_twin.trace().true_mm, "{agent} {task}");
        assert_eq!(on_rig.trace().action_deg, on_twin.trace().action_deg, "{agent} {task}");
        assert_eq!(on_rig.fingerprint(), on_twin.fingerprint(), "{agent} {task}");
        assert!(on_rig.trace().steps() > 1);
    }
}

#[test]
fn a_manual_run_on_a_rig_plays_each_queued_action_in_its_period() {
    let m = models();
    let actions: Vec<[f64; 2]> = (0..12).map(|k| [if k % 3 == 0 { 5.0 } else { -1.0 }, (k % 4) as f64]).collect();
    let s = Setup { agent: AgentKind::Manual, plant: PlantKind::Twin, actions: actions.clone(), seed: 4, ..Setup::default() };
    let mut on_twin = Runner::primary(&s, &m).unwrap();
    on_twin.run_to_end();
    assert_eq!(on_twin.status(), Status::Waiting);
    let mut twin = Twin::new(RigParams::with_effects(&s.effects), s.seed);
    twin.restart(s.seed);
    let start = catheter_core::rig::ServoCommand::new(s.start_deg[0], s.start_deg[1]).clamped();
    twin.reset(start);
    let tip = twin.step(start);
    let mut on_rig = Runner::on_rig(&Setup { actions: Vec::new(), ..s.clone() }, &m, tip).unwrap();
    assert_eq!(on_rig.prepare(), None, "waiting for an action");
    for a in &actions {
        assert!(on_rig.push_action(*a));
        drive_rig(&mut on_rig, &mut twin);
        assert_eq!(on_rig.status(), Status::Waiting);
    }
    assert_eq!(on_rig.trace().true_mm, on_twin.trace().true_mm);
    assert_eq!(on_rig.fingerprint(), on_twin.fingerprint());
}
