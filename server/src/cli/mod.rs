//! The command-line front end: `presets`, `run`, `replay`, `paper`, `sweep` (whole, one
//! `--shard`, or `sweep merge`).
//! Each command is a plain function over parsed arguments; `main.rs` only parses and dispatches.
//! A sweep is four files: its arguments (`sweep_args`), its model (`sweep`), its rendering
//! (`sweep_out`) and its parts (`shard`), each using only those before it.

pub mod grid;
pub mod paper;
pub mod replay;
pub mod run;
pub mod shard;
pub mod stats;
pub mod sweep;
pub mod sweep_args;
mod sweep_out;

pub use paper::{PaperArgs, paper_command};
pub use replay::{ReplayArgs, replay_command};
pub use run::{RunArgs, load_scenario, run_command};
pub use sweep_args::SweepArgs;

use sweep_args::SweepAction;

/// `swarmstep sweep`: run it (or one part of it, or merge parts), then print the table (or the
/// JSON) and write `--out`.
pub fn sweep_command(args: &SweepArgs) -> anyhow::Result<()> {
    if let Some(SweepAction::Merge(m)) = &args.action {
        return shard::merge_command(m);
    }
    if let Some(shard) = &args.shard {
        return shard::shard_command(args, shard);
    }
    let report = sweep::run_sweep(args)?;
    sweep_out::emit(&report, args.json, args.out.as_deref())
}
