//! `CatheterEnv`'s contract (the paper's state, action, reward, termination and truncation),
//! the surrogate plant against the burn model, and the tasks' definitions.

use catheter_core::agents::baseline::JacobianController;
use catheter_core::env::{distance, CatheterEnv, EnvConfig, GoalMode, Plant, SurrogatePlant};
use catheter_core::rig::ServoCommand;
use catheter_core::surrogate::{weights, Surrogate};
use catheter_core::tasks::{self, PathKind};

fn shipped() -> Surrogate {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/lstm.safetensors")).unwrap();
    weights::from_bytes(&bytes, None).unwrap().0
}

fn env(s: &Surrogate, noise_mm: f64) -> CatheterEnv<SurrogatePlant> {
    CatheterEnv::new(SurrogatePlant::new(s), s, EnvConfig { noise_mm, ..EnvConfig::default() }, GoalMode::Random)
}

#[test]
fn step_clips_couples_clamps_and_rewards_as_the_paper() {
    let s = shipped();
    let mut e = env(&s, 0.0);
    let o = e.reset_to(ServoCommand::new(80.0, 40.0), [20.0, -10.0], 1);
    assert_eq!(o.t, 0);
    // Asked for +9 deg on servo1 (clipped to 5, then clamped at 85) and -7 on servo3 (clipped to -5).
    let r = e.step([9.0, -7.0]);
    assert_eq!(r.applied_deg, [5.0, -5.0]);
    assert_eq!(r.obs.command, ServoCommand::new(85.0, 35.0));
    let r = e.step([3.0, 0.0]);
    assert_eq!(r.applied_deg, [0.0, 0.0], "servo1 is at its upper limit");
    let r = e.step([-2.0, 1.5]);
    let d = distance(r.obs.position_mm, [20.0, -10.0]);
    // dθ2 = dθ1: |dθ1| + |dθ2| + |dθ3| = 2 * 2 + 1.5.
    assert!((r.reward - (-d - 5e-3 * 5.5)).abs() < 1e-12, "reward {} vs {}", r.reward, -d - 5e-3 * 5.5);
    // Observation: [X, Y, Xg, Yg] min-max scaled by the surrogate's output ranges.
    let sc = &s.scaling;
    let xg = ((20.0 - sc.output_min_mm[0]) / (sc.output_max_mm[0] - sc.output_min_mm[0])) as f32;
    assert_eq!(r.obs.obs[2], xg);
    assert!(!r.terminated && !r.truncated);
}

#[test]
fn truncation_and_termination_are_kept_apart() {
    let s = shipped();
    let mut e = env(&s, 0.0);
    let mut o = e.reset_to(ServoCommand::new(-45.0, 0.0), [20.0, -10.0], 1);
    for t in 1..=150 {
        let r = e.step([0.0, 0.0]);
        o = r.obs;
        assert!(!r.terminated, "standing still far from the goal does not reach it");
        assert_eq!(r.truncated, t == 150, "truncated exactly at Tmax (t = {t})");
    }
    // A goal where the tip settles terminates once the zero-padded window has filled (10
    // steps), and is not truncated.
    let here = o.position_mm;
    let mut e = env(&s, 0.0);
    e.reset_to(ServoCommand::new(-45.0, 0.0), here, 1);
    let end = (1..=10).map(|_| e.step([0.0, 0.0])).find(|r| r.terminated).expect("terminates within the window");
    assert!(!end.truncated && end.obs.t <= 10, "t = {}", end.obs.t);
}

#[test]
fn the_surrogate_plant_is_the_zero_padded_window_of_the_model_bit_for_bit() {
    let s = shipped();
    let mut p = SurrogatePlant::new(&s);
    let cmds: Vec<ServoCommand> = (0..25).map(|k| ServoCommand::new(-100.0 + 3.0 * k as f64, 10.0 + 2.0 * k as f64)).collect();
    // The batched windows of `predict_windows` and the plant's one window at a time: the same
    // sums in the same order (burn's own pass is compared in `surrogate.rs`).
    let batched = s.predict_windows(&cmds);
    let mut got = vec![p.reset(cmds[0])];
    got.extend(cmds[1..].iter().map(|c| p.step(*c)));
    for (k, (a, b)) in got.iter().zip(&batched).enumerate() {
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "step {k}: plant {a:?} vs batch {b:?}");
    }
}

#[test]
fn episodes_are_fixed_by_their_seed_and_noise_has_its_sigma() {
    let s = shipped();
    let run = |seed| {
        let mut e = env(&s, 0.3);
        let o = e.reset(seed);
        let mut v = vec![o.position_mm, o.goal_mm];
        for _ in 0..20 {
            v.push(e.step([1.0, -1.0]).obs.position_mm);
        }
        v
    };
    assert_eq!(run(4), run(4));
    assert_ne!(run(4), run(5));
    // Noise: held still, the observed position scatters around the noiseless one.
    let (mut quiet, mut noisy) = (env(&s, 0.0), env(&s, 0.3));
    let start = ServoCommand::new(-60.0, 30.0);
    quiet.reset_to(start, [0.0, 0.0], 1);
    noisy.reset_to(start, [0.0, 0.0], 1);
    let (mut sum, mut sq, n) = (0.0, 0.0, 4000);
    for _ in 0..n {
        let (a, b) = (quiet.step([0.0, 0.0]).obs.position_mm, noisy.step([0.0, 0.0]).obs.position_mm);
        let d = b[0] - a[0];
        sum += d;
        sq += d * d;
    }
    let (mean, sd) = (sum / n as f64, (sq / n as f64 - (sum / n as f64).powi(2)).sqrt());
    assert!(mean.abs() < 0.03 && (sd - 0.3).abs() < 0.02, "noise mean {mean}, sd {sd}");
}

#[test]
fn the_baseline_regulates_to_the_papers_goal() {
    let s = shipped();
    let mut e = env(&s, 0.0);
    let mut c = JacobianController::new(SurrogatePlant::new(&s));
    let starts = tasks::initial_states(10, tasks::STARTS_SEED);
    let (sum, _) = tasks::regulation(&mut e, &mut c, &starts, tasks::REGULATION_GOAL_MM, 1);
    assert!(sum.success_rate >= 0.9, "{sum:?}");
    assert!(sum.final_error_mm.norm < 0.02, "{sum:?}");
    // No controller beats the 5 deg/step bound to where it ended.
    assert!(sum.avg_steps_to_success >= sum.avg_min_steps && sum.avg_min_steps > 0.0, "{sum:?}");
}

#[test]
fn min_steps_is_the_5_deg_per_step_bound_of_the_larger_servo_move() {
    let c = ServoCommand::new;
    assert_eq!(tasks::min_steps(c(0.0, 0.0), c(0.0, 0.0)), 0);
    assert_eq!(tasks::min_steps(c(0.0, 0.0), c(10.0, 0.0)), 2);
    assert_eq!(tasks::min_steps(c(0.0, 0.0), c(-10.5, 3.0)), 3);
    assert_eq!(tasks::min_steps(c(-40.0, 80.0), c(-38.0, 60.0)), 4);
    // Ten steps of 5 deg summed in floating point still count as ten.
    let mut a = -45.0;
    for _ in 0..10 {
        a += 5.0 * (1.0 - 1e-15);
    }
    assert_eq!(tasks::min_steps(c(-45.0, 0.0), c(a, 0.0)), 10);
}

#[test]
fn the_papers_paths() {
    let l = tasks::waypoints(PathKind::Line, 60);
    assert_eq!(l.len(), 60);
    assert_eq!(l[0], [20.0, -10.0]);
    assert_eq!(l[59], [30.0, -30.0]);
    let h = tasks::waypoints(PathKind::HalfSine, 61);
    assert!((h[30][0] - 28.0).abs() < 1e-12 && (h[30][1] + 20.0).abs() < 1e-12);
    assert!((h[60][0] - 20.0).abs() < 1e-9);
    let starts = tasks::initial_states(100, tasks::STARTS_SEED);
    assert_eq!(starts, tasks::initial_states(100, tasks::STARTS_SEED));
    assert!(starts.iter().all(|c| *c == c.clamped()));
}

#[test]
fn the_vectorised_environment_steps_each_env_exactly_as_alone() {
    use catheter_core::env::VecCatheterEnv;
    use catheter_core::rng::Rng;
    let s = shipped();
    // 7 environments: a group of 4 that share weight tiles and 3 that go one by one.
    let n = 7;
    let cfg = EnvConfig { noise_mm: 0.3, ..EnvConfig::default() };
    let mut vec_env = VecCatheterEnv::new(n, &s, cfg.clone(), GoalMode::Random);
    let mut lone: Vec<_> = (0..n).map(|_| CatheterEnv::new(SurrogatePlant::new(&s), &s, cfg.clone(), GoalMode::Random)).collect();
    for (k, env) in lone.iter_mut().enumerate() {
        assert_eq!(vec_env.reset(k, 40 + k as u64), env.reset(40 + k as u64));
    }
    let mut rng = Rng::new(9);
    for _ in 0..30 {
        let actions: Vec<[f64; 2]> = (0..n).map(|_| [rng.range(-6.0, 6.0), rng.range(-6.0, 6.0)]).collect();
        let batched = vec_env.step(&actions);
        for k in 0..n {
            let alone = lone[k].step(actions[k]);
            assert_eq!(batched[k].obs, alone.obs, "env {k}");
            assert_eq!(batched[k].reward.to_bits(), alone.reward.to_bits(), "env {k}");
            assert_eq!((batched[k].terminated, batched[k].truncated), (alone.terminated, alone.truncated));
        }
    }
}

#[test]
fn twin_goals_are_the_twins_own_and_fixed_by_the_episode_seed() {
    use catheter_core::env::TwinPlant;
    use catheter_core::rig::geometry::RigGeometry;
    use catheter_core::rig::Twin;
    let s = shipped();
    // A rig with another camera: its tracker reports other coordinates than the surrogate's.
    let g = RigGeometry::parse("other", r#"{"camera": {"origin_mm": [5, 115], "focal_mm": 100}}"#).unwrap();
    let rig = g.params();
    let twin = |seed| TwinPlant { twin: Twin::new(rig.clone(), seed) };
    let mut a = CatheterEnv::with_twin_goals(twin(1), &s, EnvConfig::default(), GoalMode::Random, twin(2));
    let mut b = CatheterEnv::with_twin_goals(twin(1), &s, EnvConfig::default(), GoalMode::Random, twin(2));
    let first = a.reset(7).goal_mm;
    a.reset(8);
    assert_eq!(a.reset(7).goal_mm, first, "the seed alone fixes the goal");
    assert_eq!(b.reset(7).goal_mm, first);
    // The same random commands settle elsewhere under another camera than on the surrogate.
    let mut paper = env(&s, 0.0);
    let shift: f64 = (0..20).map(|k| distance(b.reset(k).goal_mm, paper.reset(k).goal_mm)).sum::<f64>() / 20.0;
    assert!(shift > 2.0, "mean shift {shift} mm");
}
