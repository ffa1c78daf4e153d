//! `catheter-core`: the physics twin of a magnetically actuated catheter rig, the paper's
//! data-acquisition protocol, its trial logs, the LSTM surrogate (burn), the RL environment,
//! the DQN and TD3 controllers and a classical baseline, and the paper's evaluations.
//!
//! Pure and deterministic: no threads, no clock, no file system; randomness only from
//! explicit seeds through [`rng::Rng`], transcendentals through `libm`. The same inputs give
//! the same bits natively and in wasm.
#![warn(missing_docs)]

pub mod agents;
pub mod diagnose;
pub mod env;
pub mod kernels;
pub mod lattice;
pub mod linalg;
pub mod link;
pub mod log;
pub mod protocol;
pub mod rig;
pub mod rig_loop;
pub mod rng;
pub mod runner;
pub mod surrogate;
pub mod tasks;
