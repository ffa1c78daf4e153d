//! `catheter-core`: what runs on the twin's logs, natively and in the page: the LSTM surrogate
//! as plain weights ([`surrogate`]), the RL environment ([`env`]), the DQN and TD3 controllers,
//! a classical baseline and a planner ([`agents`]), the paper's tasks and evaluations, the run
//! a share link names ([`link`], [`runner`]) and the sim-to-real diagnosis ([`diagnose`]).
//!
//! It builds on `catheter-twin` (the rig's physics, the protocol, the logs: re-exported below
//! as [`rig`], [`protocol`], [`log`], [`rng`]) and `catheter-wire` (the bridge's messages, for
//! [`rig_loop`]). Training with burn lives in `catheter-train`; nothing here depends on burn.
//!
//! Deterministic: randomness only from explicit seeds through [`rng::Rng`], transcendentals
//! through `libm`, and every sum in a fixed order, so the same inputs give the same bits
//! natively and in wasm. Threads run only natively and never change a result (batches of
//! windowed predictions, [`linalg::join_if`]); no clock; the only file read is
//! [`rig::geometry::RigGeometry::read`], for the command-line front ends.
#![warn(missing_docs)]

pub mod agents;
pub mod diagnose;
pub mod env;
pub mod kernels;
pub mod lattice;
pub mod linalg;
pub mod link;
pub mod model_file;
pub mod rig_loop;
pub mod runner;
pub mod surrogate;
pub mod tasks;

// The twin's modules, under the names the rest of this crate and its front ends use.
pub use catheter_twin::{log, protocol, rig, rng};
