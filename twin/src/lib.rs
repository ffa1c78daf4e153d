//! `catheter-twin`: the physics twin of a magnetically actuated catheter rig ([`rig`]), the
//! paper's data-acquisition protocol ([`protocol`]), the trial logs ([`log`]) and the seeded
//! random numbers everything draws from ([`rng`]).
//!
//! This is what the rig's side needs: the bridge checks commands against the twin's servo
//! ranges, runs the twin as its virtual rig and writes the logs; `catheter-core` builds the
//! surrogate, the controllers and the diagnosis on it. No model, no network, no burn.
//!
//! Deterministic: randomness only from explicit seeds through [`rng::Rng`], transcendentals
//! through `libm`, every sum in a fixed order, so the same inputs give the same bits natively
//! and in wasm. No threads and no clock; the only file read is
//! [`rig::geometry::RigGeometry::read`], for the command-line front ends.
#![warn(missing_docs)]

pub mod log;
pub mod protocol;
pub mod rig;
pub mod rng;
