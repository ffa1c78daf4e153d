//! Shared by the native and the wasm fingerprint tests and the runner's tests (each uses a part).
#![allow(dead_code)]
use catheter_core::protocol::{self, ProtocolSet};
use catheter_core::rig::effects::Effects;
use catheter_core::rig::{RigParams, Twin};

/// Whether to rewrite the committed fingerprints instead of checking them
/// (`UPDATE_FINGERPRINTS=1`). Refused when `CI` is set: CI checks them, it never writes them.
pub fn update_fingerprints() -> bool {
    let update = std::env::var_os("UPDATE_FINGERPRINTS").is_some();
    assert!(
        !(update && std::env::var_os("CI").is_some()),
        "UPDATE_FINGERPRINTS is refused when CI is set: the committed fingerprints are checked, never rewritten, in CI"
    );
    update
}

/// The reference run: three test-protocol trials on a twin with effects that exercise every
/// transcendental (lens distortion, camera rotation, drift, noise) as well as the nominal
/// hysteresis. Returns the fingerprint of all rows.
pub fn reference_fingerprint() -> u64 {
    let effects = Effects::parse("hysteresis,lens_distortion,camera_rotation,drift:ramp_s=30,noise,latency,backlash").unwrap();
    let mut twin = Twin::new(RigParams::with_effects(&effects), 42);
    let mut fp = catheter_core::log::Fingerprint::new();
    for spec in protocol::generate(ProtocolSet::Test, 3, 7) {
        for r in twin.run_trial(&spec).samples {
            for v in [r.t_s, r.servo1_deg, r.servo3_deg, r.x_mm, r.y_mm] {
                fp.add_f64(v);
            }
        }
    }
    fp.finish()
}

/// The fingerprint the native build computed, committed beside the tests.
pub const EXPECTED: &str = include_str!("../data/twin_fingerprint.txt");

/// The plain-Rust LSTM forward pass on a freshly initialised network (seed 7) over the windows
/// of one test-protocol trial: fingerprint of every output's bits.
pub fn lstm_fingerprint() -> u64 {
    use catheter_core::surrogate::fast::FastLstm;
    use catheter_core::surrogate::windows::push_window;
    use catheter_core::surrogate::{NetConfig, NetParams, Scaling, WINDOW};
    let fast = FastLstm::new(&NetParams::init(&NetConfig { seed: 7, ..NetConfig::default() }));
    let spec = &protocol::generate(ProtocolSet::Test, 1, 7)[0];
    let log = Twin::nominal(3).run_trial(spec);
    let scaling = Scaling::fit(std::slice::from_ref(&log));
    let x: Vec<[f32; 3]> = spec.commands.iter().map(|c| scaling.input(c)).collect();
    let mut fp = catheter_core::log::Fingerprint::new();
    let mut state = fast.zero_state();
    for end in 0..x.len() {
        let mut flat = Vec::new();
        push_window(&x, end, &mut flat);
        let win: [[f32; 3]; WINDOW] = core::array::from_fn(|k| [flat[3 * k], flat[3 * k + 1], flat[3 * k + 2]]);
        let y = fast.window(&win);
        let s = fast.step(x[end], &mut state);
        for v in [y[0], y[1], s[0], s[1]] {
            fp.add_f64(v as f64);
        }
    }
    fp.finish()
}

/// The fingerprint of [`lstm_fingerprint`] the native build computed.
pub const EXPECTED_LSTM: &str = include_str!("../data/lstm_fingerprint.txt");

/// The shipped TD3 policy regulating on the shipped surrogate (plain-Rust LSTM and MLP) from
/// three of the evaluation's initial states, with the training noise on: fingerprint of every
/// observed position and action. Both files are embedded, so the wasm build runs the same.
pub fn control_fingerprint() -> u64 {
    use catheter_core::surrogate::weights;
    let lstm = include_bytes!("../../../models/lstm.safetensors");
    let s = weights::from_bytes(lstm, None).unwrap().0;
    control_fingerprint_on(&s)
}

/// [`control_fingerprint`] on the surrogate `s`.
pub fn control_fingerprint_on(s: &catheter_core::surrogate::Surrogate) -> u64 {
    use catheter_core::agents::policy::{self, Policy};
    use catheter_core::agents::Controller;
    use catheter_core::env::{CatheterEnv, EnvConfig, GoalMode, SurrogatePlant};
    use catheter_core::tasks;
    let td3 = include_bytes!("../../../models/td3.safetensors");
    let Policy::Td3(mut agent) = policy::from_bytes(td3).unwrap().policy else { panic!("td3.safetensors holds a TD3 actor") };
    let mut env = CatheterEnv::new(SurrogatePlant::new(s), s, EnvConfig::default(), GoalMode::Random);
    let mut fp = catheter_core::log::Fingerprint::new();
    for (k, start) in tasks::initial_states(3, tasks::STARTS_SEED).into_iter().enumerate() {
        let mut o = env.reset_to(start, tasks::REGULATION_GOAL_MM, k as u64);
        for _ in 0..40 {
            let a = Controller::act(&mut agent, &o);
            o = env.step(a).obs;
            for v in [a[0], a[1], o.position_mm[0], o.position_mm[1]] {
                fp.add_f64(v);
            }
        }
    }
    fp.finish()
}

/// A calibration with a command operator of each kind of state (a delay, a play) and a
/// position operator: what `catheter calibrate` puts in a model file.
pub fn calibration() -> catheter_core::surrogate::calibration::Calibration {
    use catheter_core::diagnose::fit::{CommandKind, Operator};
    use catheter_core::rig::effects::ServoId;
    use catheter_core::surrogate::operators::PositionKind;
    catheter_core::surrogate::calibration::Calibration {
        operators: vec![
            Operator::Command { kind: CommandKind::Latency, servo: None, theta: 0.2, mid_deg: 0.0, speed_deg_s: None },
            Operator::Command { kind: CommandKind::Backlash, servo: Some(ServoId::S1), theta: 4.0, mid_deg: -45.0, speed_deg_s: None },
            Operator::Position { kind: PositionKind::Scale, theta: vec![0.03, -0.2, 0.1], centre_mm: [0.0, 0.0] },
        ],
        names: vec!["latency".into(), "backlash".into(), "camera_scale".into()],
    }
}

/// The shipped surrogate with [`calibration`] in place, through a model file and back.
pub fn calibrated_surrogate() -> catheter_core::surrogate::Surrogate {
    use catheter_core::surrogate::weights;
    let lstm = include_bytes!("../../../models/lstm.safetensors");
    let mut s = weights::from_bytes(lstm, None).unwrap().0;
    s.calibration = calibration();
    weights::from_bytes(&weights::to_bytes(&s, None, &[]), None).unwrap().0
}

/// The grey-box surrogate: the shipped stateful model with plays of 6 and 4 deg on Servo1's and
/// Servo3's commands, through a model file's bytes and back; its fingerprint covers a trial
/// predicted from an estimated start (the plays' state fitted too) and the plant the page runs
/// (`SurrogateTrialPlant`) under 60 scripted steps.
pub fn grey_box_fingerprint() -> u64 {
    use catheter_core::env::{Plant, SurrogateTrialPlant};
    use catheter_core::rig::ServoCommand;
    use catheter_core::surrogate::trial::{Context, Start};
    use catheter_core::surrogate::{grey_box, weights};
    let lstm = include_bytes!("../../../models/lstm_trial.safetensors");
    let mut s = weights::from_bytes(lstm, None).unwrap().0;
    s.calibration = grey_box::play_chain([6.0, 4.0]);
    let s = weights::from_bytes(&weights::to_bytes(&s, None, &[]), None).unwrap().0;
    let spec = &protocol::generate(ProtocolSet::Test, 1, 7)[0];
    let log = Twin::nominal(3).run_trial(spec);
    let mut fp = catheter_core::log::Fingerprint::new();
    for p in s.predict_logs_from(Context::Trial, Start::Estimate, std::slice::from_ref(&log)) {
        fp.add_f64(p[0]);
        fp.add_f64(p[1]);
    }
    let mut plant = SurrogateTrialPlant::new(&s);
    let mut p = plant.reset(ServoCommand::new(-45.0, 40.0));
    for k in 0..60 {
        let a = -45.0 + 30.0 * libm::sin(0.2 * k as f64);
        fp.add_f64(p[0]);
        fp.add_f64(p[1]);
        p = plant.step(ServoCommand::new(a, 40.0 + 0.5 * k as f64));
    }
    fp.finish()
}

/// The fingerprint of [`grey_box_fingerprint`] the native build computed.
pub const EXPECTED_GREY_BOX: &str = include_str!("../data/grey_box_fingerprint.txt");

/// The fingerprint of [`control_fingerprint_on`] the calibrated surrogate the native build
/// computed.
pub const EXPECTED_CALIBRATED: &str = include_str!("../data/calibrated_fingerprint.txt");

/// The fingerprint of [`control_fingerprint`] the native build computed.
pub const EXPECTED_CONTROL: &str = include_str!("../data/control_fingerprint.txt");

/// The playground's table: every agent x plant x task, as links (the twin with backlash, noise
/// on the regulation runs, a manual run's 40 scripted actions, a drawn S of 12 waypoints).
pub fn playground_setups() -> Vec<catheter_core::link::Setup> {
    use catheter_core::link::{AgentKind, PlantKind, Setup, TaskKind};
    let drawn: Vec<[f64; 2]> = (0..12)
        .map(|i| {
            let t = i as f64 / 11.0;
            [22.0 + 6.0 * libm::sin(2.0 * core::f64::consts::PI * t), -5.0 - 20.0 * t]
        })
        .collect();
    let manual: Vec<[f64; 2]> = (0..40).map(|k| [if k % 7 < 4 { 5.0 } else { -1.0 }, if k % 3 == 0 { 2.0 } else { 0.0 }]).collect();
    let mut out = Vec::new();
    for &plant in &[PlantKind::Surrogate, PlantKind::Twin, PlantKind::SurrogateTrial] {
        for &task in TaskKind::ALL {
            for &agent in AgentKind::ALL {
                out.push(Setup {
                    agent,
                    plant,
                    task,
                    effects: catheter_core::rig::effects::Effects::parse("hysteresis,backlash").unwrap(),
                    noise: task == TaskKind::Regulation,
                    start_deg: [-60.0, 10.0],
                    seed: 7,
                    path_mm: if task == TaskKind::Drawn { drawn.clone() } else { Vec::new() },
                    actions: if agent == AgentKind::Manual { manual.clone() } else { Vec::new() },
                    ..Setup::default()
                });
            }
        }
    }
    out
}

/// One line per setup of [`playground_setups`]: its run's fingerprint, steps, and the link.
pub fn playground_table() -> String {
    playground_rows(0..playground_setups().len())
}

/// The lines of [`playground_table`] for the setups `range` (the browser checks the table in
/// slices: a test that holds the page's thread for long stalls its runner).
pub fn playground_rows(range: core::ops::Range<usize>) -> String {
    use catheter_core::runner::Runner;
    let models = shipped_models();
    let mut out = String::new();
    for s in &playground_setups()[range] {
        let mut r = Runner::primary(s, &models).unwrap();
        r.run_to_end();
        out.push_str(&format!("{:016x} {:>4} {}\n", r.fingerprint(), r.trace().steps(), s.to_pairs()));
    }
    out
}

/// The three shipped models, embedded.
pub fn shipped_models() -> catheter_core::runner::Models {
    catheter_core::runner::Models::decode(
        include_bytes!("../../../models/lstm.safetensors"),
        include_bytes!("../../../models/dqn.safetensors"),
        include_bytes!("../../../models/td3.safetensors"),
    )
    .unwrap()
    .with_trial(include_bytes!("../../../models/lstm_trial.safetensors"))
    .unwrap()
}

/// The table the native build computed.
pub const EXPECTED_PLAYGROUND: &str = include_str!("../data/playground_fingerprints.txt");

/// Trial logs with names, from the test protocol on the twin with `effects`.
pub fn named_logs(trials: usize, seed: u64, effects: &str) -> Vec<(String, catheter_core::log::TrialLog)> {
    protocol::collect_named(ProtocolSet::Test, trials, seed, &Effects::parse(effects).unwrap())
}

/// A small diagnosis (8 trials with a latency of 2 steps, 8 reference trials) as JSON: the
/// native tests and the browser's must print the same text.
pub fn small_diagnosis_json() -> String {
    let model = shipped_models().surrogate;
    let real = named_logs(8, 3, "hysteresis,latency:steps=2");
    let reference = named_logs(8, 2, "nominal");
    let d = catheter_core::diagnose::diagnose(&model, &real, Some(&reference), Default::default()).unwrap();
    serde_json::to_string_pretty(&d).unwrap()
}

/// What the native build printed for [`small_diagnosis_json`].
pub const EXPECTED_DIAGNOSIS: &str = include_str!("../data/diagnosis_small.json");
