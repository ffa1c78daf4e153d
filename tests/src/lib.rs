//! Cross-crate tests live in `tests/`; this library holds what they share: a small WebDriver
//! client for the browser end-to-end test, the bridge's process and websocket client, and what the tests that drive the rig from the
//! page share.

pub mod page;
pub mod rig;
pub mod webdriver;
