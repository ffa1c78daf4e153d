//! The bridge: the only code that touches hardware. It serves the built page and relays its
//! websocket commands to the servo board, under the safety rules of [`safety`], with the
//! camera tracker's tip positions streamed back and every session recorded as trial logs.
//!
//! - the websocket messages (`bridge/PROTOCOL.md`) are the types of `catheter_wire`, shared
//!   with the page and the command line;
//! - [`safety`]: clamping, the rate limit, the deadman and the e-stop, as plain logic;
//! - [`board`]: the Maestro and ASCII byte protocols, the calibration, the serial thread;
//! - [`tracker`]: tip samples over UDP, the tracker's frame rate, latency and confidence;
//! - [`camera`]: the camera tracker run in process (a V4L2 camera or a recording), its view;
//! - [`recorder`]: the paper's CSV, flushed row by row;
//! - [`last_targets`]: the last targets written, kept across runs for the first move;
//! - [`virtual_rig`]: the twin behind a virtual board on a pty and a virtual tracker;
//! - [`server`]: axum: `/`, `/ws` and `/camera.mjpeg`, the hub, the 10 Hz state stream.
#![warn(missing_docs)]

pub mod board;
pub mod camera;
pub mod last_targets;
pub mod recorder;
pub mod safety;
pub mod server;
pub mod tracker;
pub mod virtual_rig;

pub use server::{serve, start, Bridge, Config, RigSpec, TrackerSpec};

/// A random token (32 hex digits from the OS's random source).
pub fn random_token() -> std::io::Result<String> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b).map_err(std::io::Error::other)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}
