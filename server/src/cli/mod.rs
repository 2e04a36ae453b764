//! The command-line front end: `presets`, `run`, `sweep`. Each command is a plain function over
//! parsed arguments; `main.rs` only parses and dispatches.

pub mod output;
pub mod run;

pub use run::{RunArgs, SweepArgs, load_scenario, run_command, sweep_command};
