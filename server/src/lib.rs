//! The swarmstep server: the arena (`sim`), the lockstep session driver (`session`), the CLI
//! commands (`cli`).

pub mod sim;
pub mod session;
