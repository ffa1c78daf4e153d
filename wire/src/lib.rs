//! The bridge's websocket protocol (`bridge/PROTOCOL.md`) as types: what a client sends
//! ([`ClientMsg`]) and what the bridge answers ([`ServerMsg`]), JSON text messages tagged by
//! their `op` field.
//!
//! The bridge writes every message from these types and its clients (the page, `catheter`)
//! read them into these types, so a field renamed on one side fails to build on the other
//! instead of reading as a silent `null`. Every message refuses fields it does not know;
//! [`PROTOCOL`], sent in `hello`, changes when a message does.
//!
//! [`parse`] reads a client's message the way the bridge must: whatever the bytes, it returns
//! the message or a [`ProtoError`] with a stable [`ErrorCode`], and never panics.
#![warn(missing_docs)]

mod client;
pub mod model_set;
pub mod reports;
mod server;

pub use client::{parse, ClientMsg, ErrorCode, ProtoError, Role};
pub use server::{
    Ack, BoardLimit, BoardLink, FirstMove, FirstMoveFrom, FirstMovePolicy, Hello, Limits, Mode, RecordedRows, Recording, Rig, ServerMsg, SessionFile,
    SessionList, State, Stats, TipSample, TrackerHealth, TrackerStatus, UnreadableMessage,
};

/// The protocol's version, sent in `hello`.
pub const PROTOCOL: u32 = 4;

/// The largest message the bridge reads, bytes; a longer one is answered `too_large` and
/// ignored (frames over [`MAX_FRAME_BYTES`] close the socket).
pub const MAX_MESSAGE_BYTES: usize = 4096;

/// The largest websocket frame accepted at all, bytes.
pub const MAX_FRAME_BYTES: usize = 64 * 1024;

/// The bridge's state stream's period, s.
pub const STATE_PERIOD_S: f64 = 0.1;
