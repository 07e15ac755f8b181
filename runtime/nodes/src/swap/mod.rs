//! The nodes' sides of a live swap: the plant's [`plant::Switchboard`] (which controller's
//! command is applied, period by period) and the controller's export/import and gating
//! ([`controller`]).

pub mod controller;
pub mod plant;
