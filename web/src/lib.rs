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
//! [`model_set`] loads a lab's own models (served by its bridge or dropped in as files); the
//! diagnosis panel runs `catheter_core::diagnose` in a Web Worker (`worker.js`, the crate
//! `diagnosis-worker`); [`rig`] drives the real (or virtual) rig through the bridge's websocket.

pub mod canvas;
pub mod components;
pub mod model_set;
pub mod plot;
pub mod replay;
pub mod rig;
pub mod run_loop;
pub mod session;
pub mod shadow;
pub mod store;

use std::cell::RefCell;
use std::rc::Rc;

use catheter_core::runner::Models;
use wasm_bindgen::prelude::*;

pub use components::app::App;

/// Where the page finds the shipped model set (`models/` of the repository, copied there by
/// `cargo xtask demo`): fetched, not embedded, so that the page's first wasm stays small.
/// Not `models/`, which is the bridge's own set (`bridge --models DIR`).
pub const SHIPPED_DIR: &str = "shipped";

/// The shipped set, once installed: the decoded models, the surrogate's file and the stateful
/// surrogate's.
type Shipped = (Rc<Models>, Rc<Vec<u8>>, Rc<Vec<u8>>);

thread_local! {
    static SHIPPED: RefCell<Option<Shipped>> = const { RefCell::new(None) };
}

/// Install the shipped model set from its files (`lstm`, `dqn`, `td3`, `lstm_trial`
/// safetensors), before the page starts. The page fetches them ([`load_shipped`]); tests embed
/// them.
pub fn install_shipped(lstm: &[u8], dqn: &[u8], td3: &[u8], lstm_trial: &[u8]) -> Result<(), catheter_core::runner::ModelsError> {
    let m = Models::decode(lstm, dqn, td3)?.with_trial(lstm_trial)?;
    SHIPPED.with(|s| *s.borrow_mut() = Some((Rc::new(m), Rc::new(lstm.to_vec()), Rc::new(lstm_trial.to_vec()))));
    Ok(())
}

/// Fetch the shipped set from [`SHIPPED_DIR`] beside the page and install it.
pub async fn load_shipped() -> Result<(), String> {
    let get = |f: &'static str| async move {
        let url = format!("{SHIPPED_DIR}/{f}");
        model_set::fetch_bytes(&url).await?.ok_or(format!("{url} is missing"))
    };
    let (lstm, dqn, td3, trial) = futures::try_join!(get("lstm.safetensors"), get("dqn.safetensors"), get("td3.safetensors"), get(model_set::TRIAL_FILE))?;
    install_shipped(&lstm, &dqn, &td3, &trial).map_err(|e| e.to_string())
}

/// The shipped set and its surrogate's file.
pub fn shipped() -> Result<Shipped, String> {
    SHIPPED.with(|s| s.borrow().clone()).ok_or_else(|| "the shipped models are not loaded".to_string())
}

/// The content hash of the shipped model set, as a share link's `models=` names a set (a
/// link of the shipped set names none).
pub fn shipped_set_hash() -> String {
    models().ok().and_then(|m| m.set_hash.clone()).unwrap_or_default()
}

/// The shipped models, decoded once per page.
pub fn models() -> Result<Rc<Models>, String> {
    shipped().map(|s| s.0)
}

/// Mount the page on `#app` (called by index.html once the module is loaded), once the
/// shipped models have come.
#[wasm_bindgen]
pub async fn start() {
    let root = web_sys::window().and_then(|w| w.document()).and_then(|d| d.get_element_by_id("app")).expect("index.html has a #app element");
    match load_shipped().await {
        Ok(()) => {
            root.set_inner_html("");
            yew::Renderer::<App>::with_root(root).render();
        }
        Err(e) => {
            if let Some(p) = web_sys::window().and_then(|w| w.document()).and_then(|d| d.create_element("p").ok()) {
                p.set_id("load-error");
                p.set_class_name("error");
                p.set_text_content(Some(&format!("The shipped models did not load: {e}")));
                let _ = root.append_child(&p);
            }
        }
    }
}
