//! The bridge: the only code that touches hardware. It serves the built page and relays its
//! websocket commands to the servo board, under the safety rules of [`safety`], with the
//! camera tracker's tip positions streamed back and every session recorded as trial logs.
//!
//! - the websocket messages (`bridge/PROTOCOL.md`) are the types of `catheter_wire`, shared
//!   with the page and the command line;
//! - [`hub`]: everything the bridge decides, one state machine with no clock and no I/O: it is
//!   handed each input with its time and returns what to do;
//! - [`safety`]: clamping, the rate limit, the deadman and the e-stop, as plain logic;
//! - [`hub::link`]: the board's link: polls, answers, resets, the serial link's delay;
//! - [`recorder`]: which rows a session records, and the paper's CSV, flushed row by row;
//! - [`tracker`]: tip samples over UDP, when each was seen, the tracker's rate and latency;
//! - [`board`]: the Maestro and ASCII byte protocols, the calibration, the port's thread;
//! - [`camera`]: the camera tracker run in process (a V4L2 camera or a recording), its view;
//! - [`last_targets`]: the last targets written, kept across runs for the first move;
//! - [`virtual_rig`]: the twin behind a virtual board on a pty and a virtual tracker;
//! - [`sim`]: the hub, a virtual Maestro, the twin and a tracker on one simulated clock, with
//!   the invariants checked at every step, for the tests, the sweeps and the soak;
//! - [`config`] and [`server`]: the shell: start-up, axum's routes and websocket, the hub's task.
#![warn(missing_docs)]

pub mod board;
pub mod camera;
pub mod config;
pub mod hub;
pub mod last_targets;
pub mod recorder;
pub mod safety;
pub mod server;
pub mod sim;
pub mod tracker;
pub mod virtual_rig;

pub use config::{Config, RigSpec, TrackerSpec};
pub use server::{serve, start, Bridge};

/// A random token (32 hex digits from the OS's random source).
pub fn random_token() -> std::io::Result<String> {
    let mut b = [0u8; 16];
    getrandom::fill(&mut b).map_err(std::io::Error::other)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}
