//! The page's Yew function components: the root ([`app`]), the setup panel ([`controls`]), the
//! workspace view ([`workspace`]), the paper's figures and tables ([`charts`]) and the
//! sim-to-real diagnosis ([`diagnosis`]), and the rig panel ([`rig`]).

pub mod app;
pub mod charts;
pub mod controls;
pub mod diagnosis;
pub mod rig;
pub mod workspace;
