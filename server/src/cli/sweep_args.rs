//! The arguments of `swarmstep sweep` and `swarmstep sweep merge` (clap): what a user types, and
//! nothing else. The sweep's model (`sweep`), its rendering (`sweep_out`) and its parts
//! (`shard`) read them; `cli/mod.rs` dispatches.

use super::run::{DEFAULT_MAX_TICKS, DEFAULT_REWARDS};
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    /// `merge`: combine the parts of a sharded sweep (see --shard).
    #[command(subcommand)]
    pub action: Option<SweepAction>,
    /// Shipped scenario to sweep (see `swarmstep presets`).
    #[arg(long, default_value = "paper-sim1")]
    pub preset: String,
    /// Scenario config file (JSON); replaces the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed range, inclusive: `A..B` (e.g. `1..20`), or one seed. Every cell runs every seed.
    #[arg(long, default_value = "1..20")]
    pub seeds: String,
    /// Stop each run after this many rewards.
    #[arg(long, default_value_t = DEFAULT_REWARDS)]
    pub rewards: u32,
    /// Stop each run after this many ticks whatever the rewards.
    #[arg(long, default_value_t = DEFAULT_MAX_TICKS)]
    pub max_ticks: u64,
    /// Vary a config or brain parameter by its JSON path: `PATH=V1,V2,…`, e.g.
    /// `brain.delta_vd=1.2,1.8,2.4`, `robots[0].x=0.3,0.5`, `brain.adaptation_rule=paper,balanced`.
    /// Repeatable; the grid is the product of every --set (the last varies fastest).
    #[arg(long = "set", value_name = "PATH=V1,V2,…")]
    pub set: Vec<String>,
    /// Cycles (1-based, inclusive) of the "early" steps-per-cycle figure.
    #[arg(long, default_value = "1..5", value_name = "A..B")]
    pub early: String,
    /// How many of the last completed cycles make the "late" steps-per-cycle figure.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub late: u32,
    /// Print the whole sweep (identity, cells, every run, timing) as one JSON object on the last
    /// line of stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write the table as `cells.csv`, one SVG plot per metric and `sweep.json` to this folder.
    /// With --shard: the file the part's JSON lines go to (instead of stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only part K of N (K counts from 1: 1/3, 2/3, 3/3) and write its runs as JSON lines
    /// (a header with the sweep's identity, one line per run, a closing `done` line) to stdout
    /// or --out FILE. Run i of the whole sweep (cells x seeds, in the unsharded order, from 0)
    /// belongs to part (i mod N) + 1. `swarmstep sweep merge` combines the N parts into exactly
    /// the unsharded sweep's output.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
}

#[derive(Debug, Clone, clap::Subcommand)]
pub enum SweepAction {
    /// Combine the parts of a sharded sweep (`swarmstep sweep --shard K/N`) into the output of
    /// the unsharded sweep: the same table, the same JSON apart from `timing`. Refuses parts of
    /// different sweeps, a missing, repeated or unfinished part.
    Merge(MergeArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct MergeArgs {
    /// The parts' files (`swarmstep sweep --shard K/N` output), every part exactly once, in any
    /// order.
    #[arg(required = true, value_name = "FILES")]
    pub files: Vec<PathBuf>,
    /// Print the whole merged sweep as one JSON object on the last line of stdout instead of the
    /// table (the same JSON as the unsharded `swarmstep sweep --json`, apart from `timing`).
    #[arg(long)]
    pub json: bool,
    /// Write `cells.csv`, the plots and `sweep.json` to this folder, as the unsharded sweep does.
    #[arg(long)]
    pub out: Option<PathBuf>,
}
