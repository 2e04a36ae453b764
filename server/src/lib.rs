//! The swarmstep server: the arena (`sim`), the lockstep session driver (`session`), the CLI
//! commands (`cli`).

pub mod presets;
pub mod session;
pub mod sim;
