//! `swarmstep sweep`: many seeds over a grid of parameter settings, on all cores, with per-cell
//! statistics. Every run is the same run `swarmstep run` makes with that config and seed, so the
//! deterministic part of the output (`sweep`, `cells`, `runs`) is the same bytes on every
//! machine and thread count; what a run cost in wall time is kept apart in `timing`.

use super::grid::{self, Axis};
use super::run::{load_scenario, run_experiment};
use super::stats::{Mean, Proportion};
use super::sweep_args::SweepArgs;
use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::time::Instant;
use swarmstep_proto::{RunSummary, ScenarioConfig};

/// Version of the sweep's JSON layout (`sweep.format`); bumped when a field changes meaning.
pub const FORMAT: u32 = 1;

/// What a sweep is: enough to tell whether two sweeps (or two shards of one) measured the same
/// thing. Deterministic: no time, no host, no thread count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepIdentity {
    pub format: u32,
    /// Version of swarmstep that ran it.
    pub version: String,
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
/// rates, percentile bootstrap for the means, `cli::stats`).
#[derive(Debug, Clone, Serialize)]
pub struct CellStats {
    pub cell: usize,
    /// The value of every grid path in this cell.
    pub set: BTreeMap<String, Value>,
    /// SHA-256 of this cell's scenario JSON.
    pub config_hash: String,
    /// Runs that end with a full division of labour.
    pub division_of_labour: Proportion,
    /// Runs that end with a division of labour whose split is even (`RunSummary::split_even`).
    pub even_split: Proportion,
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
/// For a merged sweep, `threads` is the sum over its parts, `wall_seconds` the longest part's and
/// `parts` has each part's own.
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub threads: usize,
    pub wall_seconds: f64,
    /// Per run, in the order of `runs`.
    pub runs: Vec<RunTiming>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<PartTiming>,
}

/// What one part of a sharded sweep cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartTiming {
    /// `K/N`.
    pub shard: String,
    pub threads: usize,
    pub wall_seconds: f64,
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

fn cell_stats(cell: &CellPlan, runs: &[&RunSummary], id: &SweepIdentity) -> CellStats {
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
        cell: cell.cell,
        set: cell.set.clone(),
        config_hash: cell.config_hash.clone(),
        division_of_labour: Proportion::new(
            runs.iter().filter(|r| r.division_of_labour).count() as u64,
            n,
        ),
        even_split: Proportion::new(
            runs.iter()
                .filter(|r| r.division_of_labour && r.split_even)
                .count() as u64,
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

/// One cell of the grid as planned: its settings and the hash of its scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellPlan {
    pub cell: usize,
    pub set: BTreeMap<String, Value>,
    pub config_hash: String,
}

/// A sweep before it runs: what it is, its cells, and (to run them) every cell's scenario.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    pub id: SweepIdentity,
    pub cells: Vec<CellPlan>,
    pub configs: Vec<ScenarioConfig>,
}

/// Every run of a sweep as (cell, seed), in the sweep's order: cell by cell, each over every
/// seed. Run `i` of this list is the run with index `i` (`--shard` deals these out).
pub fn jobs(id: &SweepIdentity, cells: usize) -> Vec<(usize, u64)> {
    (0..cells)
        .flat_map(|c| id.seeds.iter().map(move |&s| (c, s)))
        .collect()
}

/// Parse and check the arguments into a plan; a bad argument is refused naming it before
/// anything runs.
pub fn plan(args: &SweepArgs) -> anyhow::Result<SweepPlan> {
    let base = load_scenario(&args.preset, args.config.as_deref())?;
    let seeds: Vec<u64> = parse_seed_range(&args.seeds)?.collect();
    let early_cycles = parse_cycles(&args.early)?;
    if args.late == 0 {
        bail!("--late: must be at least 1 cycle");
    }
    let axes = grid::parse_axes(&args.set)?;
    grid::check(&base, &axes)?;
    let mut cells = Vec::new();
    let mut configs = Vec::new();
    for (c, idx) in grid::cells(&axes).into_iter().enumerate() {
        let set: Vec<(&str, &Value)> = axes
            .iter()
            .zip(&idx)
            .map(|(a, &i)| (a.path.as_str(), &a.values[i]))
            .collect();
        let cfg = grid::apply(&base, &set)?;
        cells.push(CellPlan {
            cell: c,
            set: set
                .iter()
                .map(|(p, v)| (p.to_string(), (*v).clone()))
                .collect(),
            config_hash: config_hash(&cfg),
        });
        configs.push(cfg);
    }
    let id = SweepIdentity {
        format: FORMAT,
        version: env!("CARGO_PKG_VERSION").to_string(),
        preset: base.name.clone(),
        config_hash: config_hash(&base),
        grid: axes,
        seeds,
        rewards: args.rewards,
        max_ticks: args.max_ticks,
        early_cycles,
        late_cycles: args.late,
    };
    Ok(SweepPlan { id, cells, configs })
}

/// Run the runs with these indices (into `jobs`) on rayon's pool; results in the order given.
pub fn run_jobs(
    plan: &SweepPlan,
    indices: &[usize],
) -> anyhow::Result<Vec<(usize, SweepRun, RunTiming)>> {
    let jobs = jobs(&plan.id, plan.cells.len());
    indices
        .par_iter()
        .map(|&i| {
            let (cell, seed) = jobs[i];
            let t = Instant::now();
            let exp = run_experiment(
                plan.configs[cell].clone(),
                seed,
                plan.id.rewards,
                plan.id.max_ticks,
                &[],
                |_| {},
            )
            .with_context(|| format!("cell {cell}, seed {seed}"))?;
            Ok((
                i,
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
        .collect()
}

/// The sweep's report from its identity, its cells and every run in the sweep's order: the one
/// place the statistics are made, for a sweep run whole and for one merged from its parts.
pub fn report(
    id: SweepIdentity,
    cells: &[CellPlan],
    runs: Vec<SweepRun>,
    timing: Timing,
) -> SweepReport {
    let stats = cells
        .iter()
        .map(|cell| {
            let mine: Vec<&RunSummary> = runs
                .iter()
                .filter(|r| r.cell == cell.cell)
                .map(|r| &r.summary)
                .collect();
            cell_stats(cell, &mine, &id)
        })
        .collect();
    SweepReport {
        sweep: id,
        cells: stats,
        runs,
        timing,
    }
}

/// Run the whole sweep: every (cell, seed) on rayon's pool, results in (cell, seed) order.
pub fn run_sweep(args: &SweepArgs) -> anyhow::Result<SweepReport> {
    let plan = plan(args)?;
    let all: Vec<usize> = (0..plan.cells.len() * plan.id.seeds.len()).collect();
    let started = Instant::now();
    let done = run_jobs(&plan, &all)?;
    let wall_seconds = started.elapsed().as_secs_f64();
    let (runs, timings): (Vec<SweepRun>, Vec<RunTiming>) =
        done.into_iter().map(|(_, r, t)| (r, t)).unzip();
    let SweepPlan { id, cells, .. } = plan;
    Ok(report(
        id,
        &cells,
        runs,
        Timing {
            threads: rayon::current_num_threads(),
            wall_seconds,
            runs: timings,
            parts: Vec::new(),
        },
    ))
}
