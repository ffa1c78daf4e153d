//! The page's diagnosis, in its own wasm module: `worker.js` loads it in a Web Worker when the
//! diagnosis panel runs, so that the page's own module does not carry the diagnosis and the
//! page stays responsive while the surrogate runs thousands of windows. The job itself is
//! `catheter_core::diagnose::job`, the same code the tests run natively.

#![warn(missing_docs)]

use catheter_core::diagnose::job::{self, Answer, Request};
use wasm_bindgen::prelude::*;

/// The worker's entry: a [`Request`] as JSON in, an [`Answer`] as JSON out; `progress` is
/// called with each stage's name.
#[wasm_bindgen]
pub fn diagnose_json(request: &str, progress: &js_sys::Function) -> String {
    let answer = match serde_json::from_str::<Request>(request) {
        Ok(req) => job::run(
            req,
            |s| {
                let _ = progress.call1(&JsValue::NULL, &JsValue::from_str(s));
            },
            &|| js_sys::Date::now() / 1000.0,
        ),
        Err(e) => Answer::Failed(format!("bad request: {e}")),
    };
    serde_json::to_string(&answer).unwrap_or_default()
}
