//! `swarmstep paper`: every number the paper gives about its two simulations, beside ours over
//! many seeds with 95 % intervals (docs/REPLICATION.md, "The paper's numbers beside ours").
//!
//! The paper reports single runs, read off its figures and text; ours are the same quantities
//! measured in each run of `paper-sim1` and `paper-sim2`, summarised by their median and mean
//! with the sweep's percentile bootstrap interval (`cli::stats`). A paper value outside our
//! interval is flagged: the table's point is to show where the model differs, not to tune it.

use super::grid::{self, Axis};
use super::run::DEFAULT_REWARDS;
use super::stats::Mean;
use super::sweep::parse_seed_range;
use crate::presets;
use crate::session::{Experiment, StopCondition};
use anyhow::Context;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use swarmstep_proto::{Event, RunSummary, ScenarioConfig};

#[derive(Debug, Clone, clap::Args)]
pub struct PaperArgs {
    /// Seeds of each simulation (A..B, inclusive).
    #[arg(long, default_value = "1..20")]
    pub seeds: String,
    /// Rewards of each run.
    #[arg(long, default_value_t = DEFAULT_REWARDS)]
    pub rewards: u32,
    /// Change a field of both presets by its JSON path, one value (repeatable), to see which
    /// assumption moves a number: `--set body.max_speed=0.4`.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
    /// Print the table and every run's measurements as one JSON object instead.
    #[arg(long)]
    pub json: bool,
}

/// One number of the paper and where it is given.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PaperValue {
    pub value: f64,
    /// `≈` where the paper says "about" or "approximately".
    pub approximate: bool,
    pub source: &'static str,
}

/// A quantity measured in every run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Reward at which the first bias of any robot fell to I_ina.
    FirstCrossing,
    /// Reward at which the division of labour first held (threshold adaptation complete).
    DivisionComplete,
    /// Robot steps of the first cycle (to the first reward).
    FirstCycle,
    /// Robot steps elapsed when the k-th target of the first cycle was reached (1-based).
    FirstCycleReach(usize),
    /// Whether the division of labour holds when the 40th reward is delivered (Fig. 9b).
    DividedAtReward40,
    /// Share of the last 10 cycles' reaches made by the robot that owns the colour (Fig. 8).
    OwnerShareLast10,
}

/// What the paper says, per simulation (1 or 2) and quantity.
pub fn paper_values() -> Vec<(u8, Quantity, PaperValue)> {
    let v = |value, approximate, source| PaperValue {
        value,
        approximate,
        source,
    };
    use Quantity::*;
    vec![
        (
            1,
            FirstCrossing,
            v(17.0, false, "Fig. 5(b): robot 2's blue needs 17 rewards"),
        ),
        (
            1,
            DivisionComplete,
            v(35.0, false, "Fig. 5(b): robot 2's yellow after 35 rewards"),
        ),
        (
            1,
            FirstCycle,
            v(18.0, false, "Fig. 9(a): violet disabled at 18 rs"),
        ),
        (
            1,
            FirstCycleReach(1),
            v(2.0, false, "Fig. 9(a): blue disabled at 2 rs"),
        ),
        (
            1,
            FirstCycleReach(2),
            v(12.0, false, "Fig. 9(a): yellow disabled at 12 rs"),
        ),
        (
            1,
            FirstCycleReach(3),
            v(15.0, false, "Fig. 9(a): red disabled at 15 rs"),
        ),
        (
            1,
            FirstCycleReach(4),
            v(18.0, false, "Fig. 9(a): violet disabled at 18 rs"),
        ),
        (
            1,
            DividedAtReward40,
            v(
                1.0,
                false,
                "Fig. 9(b): division clearly visible at e_r = 40",
            ),
        ),
        (
            1,
            OwnerShareLast10,
            v(
                f64::NAN,
                false,
                "Fig. 8: owned colours dominate (no number)",
            ),
        ),
        (
            2,
            FirstCrossing,
            v(
                15.0,
                true,
                "Fig. 7(a): robot 1's red after about 15 rewards",
            ),
        ),
        (
            2,
            DivisionComplete,
            v(
                23.0,
                true,
                "Fig. 7: about 23 rewards to complete the adaptation",
            ),
        ),
    ]
}

/// The measurements of one run.
#[derive(Debug, Clone, Serialize)]
pub struct PaperRun {
    pub sim: u8,
    pub seed: u64,
    pub first_crossing: Option<u32>,
    pub division_complete: Option<u32>,
    pub first_cycle: Option<u64>,
    /// Robot steps elapsed at each reach of the first cycle (tick of the reach + 1).
    pub first_cycle_reaches: Vec<u64>,
    pub divided_at_reward_40: Option<bool>,
    pub owner_share_last10: Option<f64>,
    pub split_even: bool,
    pub state_hash: String,
}

impl PaperRun {
    fn get(&self, q: Quantity) -> Option<f64> {
        match q {
            Quantity::FirstCrossing => self.first_crossing.map(f64::from),
            Quantity::DivisionComplete => self.division_complete.map(f64::from),
            Quantity::FirstCycle => self.first_cycle.map(|t| t as f64),
            Quantity::FirstCycleReach(k) => self.first_cycle_reaches.get(k - 1).map(|&t| t as f64),
            Quantity::DividedAtReward40 => {
                self.divided_at_reward_40.map(|d| f64::from(u8::from(d)))
            }
            Quantity::OwnerShareLast10 => self.owner_share_last10,
        }
    }
}

/// Simulation `sim`'s preset with `set` applied.
pub fn scenario(sim: u8, set: &[Axis]) -> anyhow::Result<ScenarioConfig> {
    let name = format!("paper-sim{sim}");
    let base = presets::get(&name).with_context(|| format!("preset {name}"))?;
    let pairs: Vec<(&str, &Value)> = set
        .iter()
        .map(|a| (a.path.as_str(), &a.values[0]))
        .collect();
    grid::apply(&base, &pairs).with_context(|| format!("--set on {name}"))
}

/// Run `cfg` (simulation `sim`, 1 or 2) with `seed` to `rewards`, measuring as it goes.
pub fn measure(sim: u8, cfg: ScenarioConfig, seed: u64, rewards: u32) -> anyhow::Result<PaperRun> {
    let colours = cfg.chain.len();
    let mut exp = Experiment::new(cfg, seed)?;
    let mut first_cycle_reaches = Vec::new();
    let mut first_cycle = None;
    let mut divided_at_reward_40 = None;
    // Reaches per cycle: (robot, colour) of each, for the owner share of the last cycles.
    let mut cycles: Vec<Vec<(String, String)>> = vec![Vec::new()];
    while !exp.reached(StopCondition::Rewards(rewards))
        && !exp.reached(StopCondition::Ticks(super::run::DEFAULT_MAX_TICKS))
    {
        let events = exp.step()?;
        for ev in &events {
            match ev {
                Event::TargetReached {
                    tick,
                    robot,
                    colour,
                    ..
                } => {
                    if first_cycle.is_none() && first_cycle_reaches.len() < colours {
                        first_cycle_reaches.push(tick + 1);
                    }
                    if let Some(c) = cycles.last_mut() {
                        c.push((robot.clone(), colour.clone()));
                    }
                }
                Event::Reward {
                    index, cycle_ticks, ..
                } => {
                    if *index == 1 {
                        first_cycle = Some(*cycle_ticks);
                    }
                    if *index == 40 {
                        divided_at_reward_40 = Some(exp.division_of_labour());
                    }
                    cycles.push(Vec::new());
                }
                _ => {}
            }
        }
    }
    let s: RunSummary = exp.summary();
    let first_crossing = s
        .robots
        .iter()
        .flat_map(|r| r.inactivated_at.values().copied())
        .min();
    // The owner of a colour: the robot for which it is active at the end, if exactly one.
    let owner = |colour: &str| {
        let mut owners = s
            .robots
            .iter()
            .filter(|r| r.active_colours.iter().any(|c| c == colour));
        match (owners.next(), owners.next()) {
            (Some(r), None) => Some(r.id.as_str()),
            _ => None,
        }
    };
    // The completed cycles are all but the last (running) entry.
    let done = &cycles[..cycles.len() - 1];
    let last10 = &done[done.len().saturating_sub(10)..];
    let reaches: Vec<&(String, String)> = last10.iter().flatten().collect();
    let owner_share_last10 = (s.division_of_labour && done.len() >= 10 && !reaches.is_empty())
        .then(|| {
            let own = reaches
                .iter()
                .filter(|(r, c)| owner(c) == Some(r.as_str()))
                .count();
            own as f64 / reaches.len() as f64
        });
    Ok(PaperRun {
        sim,
        seed,
        first_crossing,
        division_complete: s.division_of_labour_first_at,
        first_cycle,
        first_cycle_reaches,
        divided_at_reward_40,
        owner_share_last10,
        split_even: s.split_even,
        state_hash: s.state_hash,
    })
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct PaperRow {
    pub sim: u8,
    pub quantity: Quantity,
    pub paper: PaperValue,
    /// Runs in which the quantity is defined.
    pub n: u64,
    pub median: Option<f64>,
    pub ours: Mean,
    /// The paper's value lies outside our 95 % interval.
    pub outside: Option<bool>,
}

#[derive(Debug, Clone, Serialize)]
pub struct PaperReport {
    pub seeds: Vec<u64>,
    pub rewards: u32,
    /// The `--set` changes applied to both presets.
    pub set: BTreeMap<String, Value>,
    pub rows: Vec<PaperRow>,
    pub runs: Vec<PaperRun>,
}

fn median(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len().is_multiple_of(2) {
        (v[m - 1] + v[m]) / 2.0
    } else {
        v[m]
    })
}

pub fn report(seeds: &[u64], rewards: u32, set: &[Axis]) -> anyhow::Result<PaperReport> {
    let configs = [scenario(1, set)?, scenario(2, set)?];
    let jobs: Vec<(u8, u64)> = [1u8, 2]
        .iter()
        .flat_map(|&sim| seeds.iter().map(move |&s| (sim, s)))
        .collect();
    let runs: Vec<PaperRun> = jobs
        .par_iter()
        .map(|&(sim, seed)| measure(sim, configs[sim as usize - 1].clone(), seed, rewards))
        .collect::<anyhow::Result<_>>()?;
    let rows = paper_values()
        .into_iter()
        .map(|(sim, quantity, paper)| {
            let xs: Vec<f64> = runs
                .iter()
                .filter(|r| r.sim == sim)
                .filter_map(|r| r.get(quantity))
                .collect();
            let ours = Mean::of(&xs);
            let outside = match (paper.value.is_nan(), ours.lo, ours.hi) {
                (false, Some(lo), Some(hi)) => Some(paper.value < lo || paper.value > hi),
                _ => None,
            };
            PaperRow {
                sim,
                quantity,
                paper,
                n: xs.len() as u64,
                median: median(&xs),
                ours,
                outside,
            }
        })
        .collect();
    Ok(PaperReport {
        seeds: seeds.to_vec(),
        rewards,
        set: set
            .iter()
            .map(|a| (a.path.clone(), a.values[0].clone()))
            .collect(),
        rows,
        runs,
    })
}

fn label(q: Quantity) -> String {
    match q {
        Quantity::FirstCrossing => "first bias at I_ina (reward)".into(),
        Quantity::DivisionComplete => "division complete (reward)".into(),
        Quantity::FirstCycle => "first cycle (robot steps)".into(),
        Quantity::FirstCycleReach(k) => format!("first cycle, reach {k} (robot step)"),
        Quantity::DividedAtReward40 => "divided at reward 40 (share of runs)".into(),
        Quantity::OwnerShareLast10 => "reaches by the colour's owner, last 10 cycles".into(),
    }
}

/// The table as Markdown (docs/REPLICATION.md).
pub fn markdown(r: &PaperReport) -> String {
    let mut out = String::new();
    let (a, b) = (
        r.seeds.first().copied().unwrap_or(0),
        r.seeds.last().copied().unwrap_or(0),
    );
    let _ = writeln!(
        out,
        "| sim | quantity | paper | ours: median; mean [95 % bootstrap] (runs) | paper outside? |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|");
    for row in &r.rows {
        let paper = if row.paper.value.is_nan() {
            "–".to_string()
        } else {
            format!(
                "{}{}",
                if row.paper.approximate { "≈ " } else { "" },
                row.paper.value
            )
        };
        let num = |x: Option<f64>| x.map_or("–".to_string(), |v| format!("{v:.2}"));
        let ours = format!(
            "{}; {} [{}, {}] ({}/{})",
            num(row.median),
            num(row.ours.mean),
            num(row.ours.lo),
            num(row.ours.hi),
            row.n,
            r.seeds.len()
        );
        let outside = match row.outside {
            Some(true) => "**yes**",
            Some(false) => "no",
            None => "–",
        };
        let _ = writeln!(
            out,
            "| {} | {} ({}) | {paper} | {ours} | {outside} |",
            row.sim,
            label(row.quantity),
            row.paper.source,
        );
    }
    let set: Vec<String> = r.set.iter().map(|(p, v)| format!("`{p}={v}`")).collect();
    let _ = writeln!(
        out,
        "\nSeeds {a}..{b} of `paper-sim1` and `paper-sim2`{}, {} rewards each; a robot step counts from 1 (the paper's `rs`): a reach during tick t is at robot step t + 1.",
        if set.is_empty() {
            String::new()
        } else {
            format!(" with {}", set.join(", "))
        },
        r.rewards
    );
    out
}

pub fn paper_command(args: &PaperArgs) -> anyhow::Result<PaperReport> {
    let seeds: Vec<u64> = parse_seed_range(&args.seeds)?.collect();
    let set = grid::parse_axes(&args.set)?;
    if let Some(a) = set.iter().find(|a| a.values.len() != 1) {
        anyhow::bail!(
            "--set {}: `paper` takes one value per path (a grid of values is `swarmstep sweep`'s)",
            a.path
        );
    }
    let r = report(&seeds, args.rewards, &set)?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        print!("{}", markdown(&r));
    }
    Ok(r)
}
