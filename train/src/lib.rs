//! `catheter-train`: training of the LSTM surrogate, the lab's alone.
//!
//! - [`net`]: the paper's network in burn (two stacked LSTM layers of 64 units, dropout 0.2
//!   between them, a dense layer to 2 outputs), its parameters under PyTorch's names and
//!   layout, to and from `catheter_core`'s plain weights.
//! - [`bptt`]: backpropagation through time in plain Rust over the same equations, in a fixed
//!   order (the default engine; burn's autodiff is the other).
//! - [`lstm`]: the paper's training loop (Adam, ReduceLROnPlateau, early stopping) for the
//!   window model and the stateful one, and the fine-tuning of a trained one.
//! - [`grey_box`]: the diagnosis's second stage, the surrogate fine-tuned with the verdict's
//!   operators in place.
//!
//! What it trains is read and run by `catheter-core` without burn; the page and the bridge
//! never build this crate.
#![warn(missing_docs)]

pub mod bptt;
pub mod grey_box;
pub mod lstm;
pub mod net;

pub use net::LstmNet;

/// The CPU device burn trains on: burn-ndarray in wasm, flex natively (the faster of the two
/// in `catheter bench`).
#[allow(deprecated)]
pub fn cpu_device() -> burn::prelude::Device {
    use burn::prelude::*;
    #[cfg(target_arch = "wasm32")]
    {
        Device::ndarray()
    }
    #[cfg(not(target_arch = "wasm32"))]
    {
        Device::flex()
    }
}
