//! The browser playground. For now it runs the physics twin in wasm on the demo trial, and
//! the shipped LSTM surrogate (embedded, burn-ndarray) on the same commands, and draws both
//! tip trajectories and the servo commands; the seed and the effects are inputs, and the
//! run's fingerprint (the same as `catheter` computes natively) is shown.

pub mod plot;

/// The shipped LSTM surrogate (`models/lstm.safetensors`), embedded in the wasm build.
pub const LSTM_MODEL: &[u8] = include_bytes!("../../models/lstm.safetensors");

/// Decode the embedded surrogate on the CPU device (burn-ndarray in wasm).
pub fn shipped_lstm() -> Result<Surrogate, String> {
    weights::from_bytes(LSTM_MODEL, None, &cpu_device()).map(|(m, _)| m)
}

use catheter_core::log::TrialLog;
use catheter_core::protocol::demo_trial;
use catheter_core::rig::effects::Effects;
use catheter_core::rig::{RigParams, Twin};
use catheter_core::surrogate::metrics::Accuracy;
use catheter_core::surrogate::{cpu_device, weights, Surrogate};
use plot::LinePlot;
use wasm_bindgen::prelude::*;
use web_sys::HtmlInputElement;
use yew::prelude::*;

/// What the page runs: the twin's seed and effects.
#[derive(Clone, PartialEq, Debug)]
pub struct RunConfig {
    /// Seed of the twin's noise and camera phase.
    pub seed: u64,
    /// Effects list, as `catheter collect --effects` takes it.
    pub effects: String,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig { seed: 1, effects: "nominal".into() }
    }
}

/// Run the demo trial on the twin.
pub fn run_demo(cfg: &RunConfig) -> Result<TrialLog, String> {
    let effects = Effects::parse(&cfg.effects)?;
    Ok(Twin::new(RigParams::with_effects(&effects), cfg.seed).run_trial(&demo_trial()))
}

/// The surrogate's prediction of a logged run, from the logged commands (windowed mode).
pub fn predict_demo(model: &Surrogate, log: &TrialLog) -> Vec<[f64; 2]> {
    model.predict_logs(std::slice::from_ref(log))
}

/// The page.
#[function_component(App)]
pub fn app() -> Html {
    let cfg = use_state(RunConfig::default);
    let seed_ref = use_node_ref();
    let effects_ref = use_node_ref();
    let result = use_memo((*cfg).clone(), run_demo);
    let model = use_memo((), |_| shipped_lstm());
    let pred = use_memo(((*result).clone(), ()), {
        let model = model.clone();
        move |(r, _)| match (r, &*model) {
            (Ok(log), Ok(m)) => Ok(predict_demo(m, log)),
            (_, Err(e)) => Err(format!("the embedded LSTM does not decode: {e}")),
            (Err(e), _) => Err(e.clone()),
        }
    });
    let onsubmit = {
        let (cfg, seed_ref, effects_ref) = (cfg.clone(), seed_ref.clone(), effects_ref.clone());
        Callback::from(move |e: SubmitEvent| {
            e.prevent_default();
            let seed = seed_ref.cast::<HtmlInputElement>().and_then(|i| i.value().trim().parse().ok());
            let effects = effects_ref.cast::<HtmlInputElement>().map(|i| i.value());
            cfg.set(RunConfig { seed: seed.unwrap_or(cfg.seed), effects: effects.unwrap_or_else(|| cfg.effects.clone()) });
        })
    };
    let body = match &*result {
        Err(e) => html! { <p class="error">{format!("effects: {e}")}</p> },
        Ok(log) => {
            let xy: Vec<(f64, f64)> = log.samples.iter().map(|s| (s.x_mm, s.y_mm)).collect();
            let (lstm_xy, lstm_line) = match &*pred {
                Ok(p) => {
                    let real: Vec<[f64; 2]> = log.samples.iter().map(|s| [s.x_mm, s.y_mm]).collect();
                    let acc = Accuracy::of(p, &real);
                    (
                        p.iter().map(|q| (q[0], q[1])).collect::<Vec<_>>(),
                        format!("LSTM surrogate vs twin on this run: RMSE {:.3} mm, {:.1} % within 1 mm", acc.rmse_mm.overall, 100.0 * acc.coverage.le_1mm),
                    )
                }
                Err(e) => (Vec::new(), e.clone()),
            };
            let t0 = log.samples.first().map(|s| s.t_s).unwrap_or(0.0);
            let s1: Vec<(f64, f64)> = log.samples.iter().map(|s| (s.t_s - t0, s.servo1_deg)).collect();
            let s3: Vec<(f64, f64)> = log.samples.iter().map(|s| (s.t_s - t0, s.servo3_deg)).collect();
            let x: Vec<(f64, f64)> = log.samples.iter().map(|s| (s.t_s - t0, s.x_mm)).collect();
            let y: Vec<(f64, f64)> = log.samples.iter().map(|s| (s.t_s - t0, s.y_mm)).collect();
            html! {
                <>
                <p class="lstm" id="lstm-accuracy">{lstm_line}</p>
                <p class="fingerprint">{"fingerprint "}<code id="fingerprint">{format!("{:016x}", log.fingerprint())}</code>
                   {format!(" · {} samples at 10 Hz", log.samples.len())}</p>
                <div class="plots">
                    <LinePlot title="Tip trajectory (camera frame)" labels={("X [mm]".into(), "Y [mm]".into())}
                        series={vec![("tip".into(), "#c0392b".into(), xy), ("LSTM".into(), "#2980b9".into(), lstm_xy)]} equal_aspect=true />
                    <LinePlot title="Servo commands" labels={("t [s]".into(), "angle [deg]".into())}
                        series={vec![("Servo1".into(), "#2c3e50".into(), s1), ("Servo3".into(), "#27ae60".into(), s3)]} />
                    <LinePlot title="Tip position" labels={("t [s]".into(), "[mm]".into())}
                        series={vec![("X".into(), "#8e44ad".into(), x), ("Y".into(), "#d35400".into(), y)]} />
                </div>
                </>
            }
        }
    };
    html! {
        <main>
            <h1>{"Magnetic catheter lab"}</h1>
            <p class="lede">{"The physics twin of the rig, running in your browser: a 10 cm catheter with four tip magnets, \
                bent by two rotating magnets (Servo1/Servo2) and advanced by a rack (Servo3), seen by a 30 Hz camera."}</p>
            <form {onsubmit}>
                <label>{"seed "}<input ref={seed_ref} id="seed" type="number" min="0" value={cfg.seed.to_string()} /></label>
                <label>{"effects "}<input ref={effects_ref} id="effects" size="48" value={cfg.effects.clone()} /></label>
                <button type="submit">{"Run"}</button>
            </form>
            { body }
        </main>
    }
}

/// Mount the page on `#app` (called by index.html once the module is loaded).
#[wasm_bindgen]
pub fn start() {
    let root = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("app"))
        .expect("index.html has a #app element");
    yew::Renderer::<App>::with_root(root).render();
}
