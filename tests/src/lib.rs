//! Cross-crate tests live in `tests/`; this library holds what they share: a small WebDriver
//! client for the browser end-to-end test, and the bridge's process and websocket client.

pub mod rig;
pub mod webdriver;
