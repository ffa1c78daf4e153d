//! The page's Yew function components: the root ([`app`]), the setup panel ([`controls`]), the
//! workspace view ([`workspace`]), the paper's figures and tables ([`charts`]) and the
//! sim-to-real diagnosis ([`diagnosis`]), the rig panel ([`rig`]), the surrogate's shadow ([`shadow`]) and the status lines
//! ([`status`]). Each reads the page's state (`crate::store`) and sends it actions.

pub mod app;
pub mod charts;
pub mod controls;
pub mod diagnosis;
pub mod rig;
pub mod shadow;
pub mod status;
pub mod workspace;
