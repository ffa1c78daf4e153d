//! The page's Yew function components: the root ([`app`]), the setup panel ([`controls`]), the
//! workspace view ([`workspace`]) and the paper's figures and tables ([`charts`]).

pub mod app;
pub mod charts;
pub mod controls;
pub mod workspace;
