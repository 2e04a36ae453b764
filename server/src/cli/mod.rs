//! The command-line front end: `presets`, `run`, `replay`, `paper`, `sweep` (whole, one
//! `--shard`, or `sweep merge`).
//! Each command is a plain function over parsed arguments; `main.rs` only parses and dispatches.

pub mod grid;
pub mod paper;
pub mod replay;
pub mod run;
pub mod shard;
pub mod stats;
pub mod sweep;
mod sweep_out;

pub use paper::{PaperArgs, paper_command};
pub use replay::{ReplayArgs, replay_command};
pub use run::{RunArgs, load_scenario, run_command};
pub use sweep::{SweepArgs, sweep_command};
