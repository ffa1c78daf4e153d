//! `catheter-core`: the physics twin of a magnetically actuated catheter rig, the paper's
//! data-acquisition protocol, its trial logs, the LSTM surrogate, the RL environment, the DQN
//! and TD3 controllers and a classical baseline, the paper's evaluations and the sim-to-real
//! diagnosis.
//!
//! Deterministic: randomness only from explicit seeds through [`rng::Rng`], transcendentals
//! through `libm`, and every sum in a fixed order, so the same inputs give the same bits
//! natively and in wasm. Threads run only natively and never change a result (the trainer's
//! two fixed shards, batches of windowed predictions, [`linalg::join_if`]); the only clock is the
//! training benchmark's (`surrogate::train::batch_ms`); the only file read is
//! [`rig::geometry::RigGeometry::read`], for the command-line front ends.
//!
//! Feature `train` adds the network in burn, its training and the grey-box fine-tuning. Without
//! it nothing here depends on burn: models are read and run as plain weights
//! ([`surrogate::params`], [`surrogate::fast`]), which is what the page and the bridge take.
#![warn(missing_docs)]

pub mod agents;
pub mod diagnose;
pub mod env;
pub mod kernels;
pub mod lattice;
pub mod linalg;
pub mod link;
pub mod log;
pub mod model_file;
pub mod protocol;
pub mod rig;
pub mod rig_loop;
pub mod rng;
pub mod runner;
pub mod surrogate;
pub mod tasks;
