//! The browser playground: every controller (TD3, DQN, the baseline, the planner, manual) on the
//! LSTM surrogate or the physics twin, on the paper's tasks or a drawn path, watched as the
//! paper's figures and shared as a link that replays the run bit for bit.
//!
//! The page is a thin front end over `catheter_core`: a [`catheter_core::link::Setup`] read
//! from the URL is the single source of truth for what runs, [`catheter_core::runner::Runner`]
//! runs it (the same type `catheter run --link` uses), [`session::Session`] holds the page's
//! runs, [`store`] is the page's state and its reducer (every change is an
//! [`store::Action`]: a click, a key, an animation frame, a message from the bridge),
//! [`run_loop`] steps the runs in bursts per animation frame, and [`components`] draws them.
//! [`model_set`] loads a lab's own models (served by its bridge or dropped in as files);
//! [`diagnosis`] runs `catheter_core::diagnose` in a Web Worker (`worker.js`); [`rig`] drives
//! the real (or virtual) rig through the bridge's websocket.

pub mod components;
pub mod diagnosis;
pub mod model_set;
pub mod plot;
pub mod rig;
pub mod run_loop;
pub mod session;
pub mod store;

use std::rc::Rc;

use catheter_core::runner::Models;
use wasm_bindgen::prelude::*;

pub use components::app::App;

/// The shipped LSTM surrogate (`models/lstm.safetensors`), embedded in the wasm build.
pub static LSTM_MODEL: &[u8] = include_bytes!("../../models/lstm.safetensors");
/// The shipped DQN (`models/dqn.safetensors`).
pub static DQN_MODEL: &[u8] = include_bytes!("../../models/dqn.safetensors");
/// The shipped TD3 actor (`models/td3.safetensors`).
pub static TD3_MODEL: &[u8] = include_bytes!("../../models/td3.safetensors");
/// The shipped stateful surrogate (`models/lstm_trial.safetensors`), the plant `surrogate-trial`.
pub static LSTM_TRIAL_MODEL: &[u8] = include_bytes!("../../models/lstm_trial.safetensors");

thread_local! {
    static MODELS: Result<Rc<Models>, String> = Models::decode(LSTM_MODEL, DQN_MODEL, TD3_MODEL).and_then(|m| m.with_trial(LSTM_TRIAL_MODEL)).map(Rc::new);
}

/// The content hash of the embedded (shipped) model set, as a share link's `models=` names a
/// set (a link of the shipped set names none).
pub fn shipped_set_hash() -> String {
    // From the decoded set (statics, not consts: a const's bytes would be copied into the
    // bundle at each use, 612 kB each time).
    models().ok().and_then(|m| m.set_hash.clone()).unwrap_or_default()
}

/// The embedded models, decoded once per page.
pub fn models() -> Result<Rc<Models>, String> {
    MODELS.with(|m| m.clone())
}

/// Mount the page on `#app` (called by index.html once the module is loaded).
#[wasm_bindgen]
pub fn start() {
    let root = web_sys::window().and_then(|w| w.document()).and_then(|d| d.get_element_by_id("app")).expect("index.html has a #app element");
    yew::Renderer::<App>::with_root(root).render();
}
