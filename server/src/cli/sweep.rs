//! `swarmstep sweep`: many seeds over a grid of parameter settings, on all cores, with per-cell
//! statistics. Every run is the same run `swarmstep run` makes with that config and seed, so the
//! deterministic part of the output (`sweep`, `cells`, `runs`) is the same bytes on every
//! machine and thread count; what a run cost in wall time is kept apart in `timing`.

use super::grid::{self, Axis};
use super::run::{DEFAULT_MAX_TICKS, DEFAULT_REWARDS, load_scenario, run_experiment};
use super::stats::{Mean, Proportion};
use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;
use swarmstep_proto::{RunSummary, ScenarioConfig};

/// Version of the sweep's JSON layout (`sweep.format`); bumped when a field changes meaning.
pub const FORMAT: u32 = 1;

#[derive(Debug, Clone, clap::Args)]
pub struct SweepArgs {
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
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a sweep is: enough to tell whether two sweeps (or two shards of one) measured the same
/// thing. Deterministic: no time, no host, no thread count.
#[derive(Debug, Clone, Serialize)]
pub struct SweepIdentity {
    pub format: u32,
    /// Version of swarmstep that ran it.
    pub version: &'static str,
    /// Name of the base scenario.
    pub preset: String,
    /// SHA-256 of the base scenario's JSON (every field, defaults included).
    pub config_hash: String,
    /// The axes of the grid, in order (the last varies fastest).
    pub grid: Vec<Axis>,
    pub seeds: Vec<u64>,
    pub rewards: u32,
    pub max_ticks: u64,
    /// First and last cycle (1-based, inclusive) of the `early` figure.
    pub early_cycles: [u32; 2],
    /// Number of last cycles of the `late` figure.
    pub late_cycles: u32,
}

/// One cell of the grid and its statistics over the seeds (95 % intervals: Wilson for the
/// rate, Student t for the means).
#[derive(Debug, Clone, Serialize)]
pub struct CellStats {
    pub cell: usize,
    /// The value of every grid path in this cell.
    pub set: BTreeMap<String, Value>,
    /// SHA-256 of this cell's scenario JSON.
    pub config_hash: String,
    /// Runs that end with a full division of labour.
    pub division_of_labour: Proportion,
    /// Reward from which the division of labour held to the end, over the runs that end with it.
    pub held_from: Mean,
    /// Mean robot steps per cycle over the early cycles, over the runs that completed them.
    pub early: Mean,
    /// Mean robot steps per cycle over the last `late_cycles` cycles, over the runs that
    /// completed at least that many.
    pub late: Mean,
    /// Where the late cycles' steps went (per cycle, means over the same runs as `late`):
    /// searching, travelling to the target, avoiding (`CycleStats::search`, …).
    pub late_search: Mean,
    pub late_travel: Mean,
    pub late_avoid: Mean,
    /// Total robot steps to the sweep's rewards, over the runs that reached them.
    pub steps_to_rewards: Mean,
    /// Runs that reached the sweep's rewards within `max_ticks`.
    pub reached_rewards: u64,
}

/// One run of the sweep: its cell and its summary, exactly as `swarmstep run --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRun {
    pub cell: usize,
    #[serde(flatten)]
    pub summary: RunSummary,
}

/// What the sweep cost: the only part of the output that differs between two runs of it.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub threads: usize,
    pub wall_seconds: f64,
    /// Per run, in the order of `runs`.
    pub runs: Vec<RunTiming>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RunTiming {
    pub cell: usize,
    pub seed: u64,
    pub wall_seconds: f64,
}

/// The whole sweep, as `--json` prints it and `--out DIR` writes it to `sweep.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    pub sweep: SweepIdentity,
    pub cells: Vec<CellStats>,
    pub runs: Vec<SweepRun>,
    pub timing: Timing,
}

/// Parse `A..B` (inclusive) or a single seed.
pub fn parse_seed_range(text: &str) -> anyhow::Result<std::ops::RangeInclusive<u64>> {
    let parse = |s: &str| {
        s.trim()
            .parse::<u64>()
            .with_context(|| format!("--seeds: {s:?} is not a seed (want A..B)"))
    };
    let range = match text.split_once("..") {
        Some((a, b)) => parse(a)?..=parse(b.trim_start_matches('='))?,
        None => {
            let s = parse(text)?;
            s..=s
        }
    };
    if range.is_empty() {
        bail!("--seeds: {text:?} is empty (want A..B with A <= B)");
    }
    if range.end() - range.start() >= 100_000 {
        bail!("--seeds: {text:?} has more than 100000 seeds");
    }
    Ok(range)
}

/// Parse `--early A..B` (cycles, 1-based, inclusive).
fn parse_cycles(text: &str) -> anyhow::Result<[u32; 2]> {
    let bad = || format!("--early: {text:?} is not a cycle range (want A..B, e.g. 1..5)");
    let (a, b) = text.split_once("..").with_context(bad)?;
    let a: u32 = a.trim().parse().with_context(bad)?;
    let b: u32 = b.trim().trim_start_matches('=').parse().with_context(bad)?;
    if a == 0 || a > b {
        bail!("--early: {text:?} must be A..B with 1 <= A <= B");
    }
    Ok([a, b])
}

/// SHA-256 of a scenario's JSON, hex.
pub fn config_hash(cfg: &ScenarioConfig) -> String {
    let text = serde_json::to_string(cfg).unwrap_or_default();
    hex::encode(Sha256::digest(text.as_bytes()))
}

fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len() as f64
}

/// Mean steps per cycle over cycles `a..=b` (1-based), if the run completed them all.
pub fn early_mean(s: &RunSummary, [a, b]: [u32; 2]) -> Option<f64> {
    let l = &s.cycles.lengths;
    (l.len() >= b as usize).then(|| mean(&l[a as usize - 1..b as usize]))
}

/// Mean steps per cycle over the last `n` cycles, if the run completed at least `n`.
pub fn late_mean(s: &RunSummary, n: u32) -> Option<f64> {
    last_mean(&s.cycles.lengths, n)
}

/// Mean of the last `n` entries, if there are at least `n`.
fn last_mean(l: &[u64], n: u32) -> Option<f64> {
    let n = n as usize;
    (n > 0 && l.len() >= n).then(|| mean(&l[l.len() - n..]))
}

fn cell_stats(
    cell: usize,
    set: BTreeMap<String, Value>,
    cfg: &ScenarioConfig,
    runs: &[&RunSummary],
    id: &SweepIdentity,
) -> CellStats {
    let n = runs.len() as u64;
    let held: Vec<f64> = runs
        .iter()
        .filter_map(|r| r.division_of_labour_held_from.map(f64::from))
        .collect();
    let collect = |f: &dyn Fn(&RunSummary) -> Option<f64>| -> Vec<f64> {
        runs.iter().filter_map(|r| f(r)).collect()
    };
    let reached: Vec<f64> = runs
        .iter()
        .filter(|r| r.rewards >= id.rewards)
        .map(|r| r.ticks as f64)
        .collect();
    CellStats {
        cell,
        set,
        config_hash: config_hash(cfg),
        division_of_labour: Proportion::new(
            runs.iter().filter(|r| r.division_of_labour).count() as u64,
            n,
        ),
        held_from: Mean::of(&held),
        early: Mean::of(&collect(&|r| early_mean(r, id.early_cycles))),
        late: Mean::of(&collect(&|r| late_mean(r, id.late_cycles))),
        late_search: Mean::of(&collect(&|r| last_mean(&r.cycles.search, id.late_cycles))),
        late_travel: Mean::of(&collect(&|r| last_mean(&r.cycles.travel, id.late_cycles))),
        late_avoid: Mean::of(&collect(&|r| last_mean(&r.cycles.avoid, id.late_cycles))),
        reached_rewards: reached.len() as u64,
        steps_to_rewards: Mean::of(&reached),
    }
}

/// Run the sweep: every (cell, seed) on rayon's pool, results in (cell, seed) order.
pub fn run_sweep(args: &SweepArgs) -> anyhow::Result<SweepReport> {
    let base = load_scenario(&args.preset, args.config.as_deref())?;
    let seeds: Vec<u64> = parse_seed_range(&args.seeds)?.collect();
    let early_cycles = parse_cycles(&args.early)?;
    if args.late == 0 {
        bail!("--late: must be at least 1 cycle");
    }
    let axes = grid::parse_axes(&args.set)?;
    grid::check(&base, &axes)?;
    let cells: Vec<(BTreeMap<String, Value>, ScenarioConfig)> = grid::cells(&axes)
        .into_iter()
        .map(|idx| {
            let set: Vec<(&str, &Value)> = axes
                .iter()
                .zip(&idx)
                .map(|(a, &i)| (a.path.as_str(), &a.values[i]))
                .collect();
            let cfg = grid::apply(&base, &set)?;
            let named = set
                .iter()
                .map(|(p, v)| (p.to_string(), (*v).clone()))
                .collect();
            Ok((named, cfg))
        })
        .collect::<Result<_, grid::GridError>>()?;
    let id = SweepIdentity {
        format: FORMAT,
        version: env!("CARGO_PKG_VERSION"),
        preset: base.name.clone(),
        config_hash: config_hash(&base),
        grid: axes,
        seeds: seeds.clone(),
        rewards: args.rewards,
        max_ticks: args.max_ticks,
        early_cycles,
        late_cycles: args.late,
    };
    let jobs: Vec<(usize, u64)> = (0..cells.len())
        .flat_map(|c| seeds.iter().map(move |&s| (c, s)))
        .collect();
    let started = Instant::now();
    let done: Vec<(SweepRun, RunTiming)> = jobs
        .par_iter()
        .map(|&(cell, seed)| {
            let t = Instant::now();
            let exp = run_experiment(
                cells[cell].1.clone(),
                seed,
                args.rewards,
                args.max_ticks,
                &[],
                |_| {},
            )
            .with_context(|| format!("cell {cell}, seed {seed}"))?;
            Ok((
                SweepRun {
                    cell,
                    summary: exp.summary(),
                },
                RunTiming {
                    cell,
                    seed,
                    wall_seconds: t.elapsed().as_secs_f64(),
                },
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    let wall_seconds = started.elapsed().as_secs_f64();
    let (runs, timings): (Vec<SweepRun>, Vec<RunTiming>) = done.into_iter().unzip();
    let stats = cells
        .iter()
        .enumerate()
        .map(|(c, (set, cfg))| {
            let mine: Vec<&RunSummary> = runs
                .iter()
                .filter(|r| r.cell == c)
                .map(|r| &r.summary)
                .collect();
            cell_stats(c, set.clone(), cfg, &mine, &id)
        })
        .collect();
    Ok(SweepReport {
        sweep: id,
        cells: stats,
        runs,
        timing: Timing {
            threads: rayon::current_num_threads(),
            wall_seconds,
            runs: timings,
        },
    })
}

/// `swarmstep sweep`: run it, then print the table (or the JSON) and write `--out`.
pub fn sweep_command(args: &SweepArgs) -> anyhow::Result<SweepReport> {
    let report = run_sweep(args)?;
    if let Some(dir) = &args.out {
        super::sweep_out::write_all(&report, dir)
            .with_context(|| format!("writing the sweep to {}", dir.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", super::sweep_out::table(&report));
        if let Some(dir) = &args.out {
            println!("table, plots and sweep.json written to {}", dir.display());
        }
    }
    Ok(report)
}
