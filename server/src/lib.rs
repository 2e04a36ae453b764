//! The swarmstep server: the arena (`sim`), the lockstep session driver (`session`), the shipped
//! scenarios (`presets`), the command-line front end (`cli`), and the co-simulation server:
//! session hosting (`hosting`), the HTTP API (`api`) and its entry point (`server`).

// The axum router's `Send` bounds run through zenoh's transport types (the session state holds
// the Zenoh peer); with every workspace feature on they nest deeper than the default limit.
#![recursion_limit = "256"]

pub mod api;
pub mod bench;
pub mod cli;
pub mod connections;
pub mod export;
pub mod hosting;
pub mod metrics;
pub mod presets;
pub mod remote;
pub mod server;
pub mod session;
pub mod sim;
pub mod transport;

pub use server::{ServeConfig, run};
