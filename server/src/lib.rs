//! The swarmstep server: the arena (`sim`), the lockstep session driver (`session`), the shipped
//! scenarios (`presets`) and the command-line front end (`cli`).

pub mod cli;
pub mod presets;
pub mod session;
pub mod sim;
