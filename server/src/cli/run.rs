//! `swarmstep run`: one experiment, headless, to N rewards; the scenario and signal-log loading
//! that `sweep` shares.

use crate::presets;
use crate::session::{Experiment, StopCondition};
use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use swarmstep_proto::{RunSummary, ScenarioConfig, SignalRecord};

/// Default number of rewards of a run: enough for the paper's division of labour (MODEL.md §5).
pub const DEFAULT_REWARDS: u32 = 60;
/// Default tick budget: a run that has not reached its rewards by then stops.
pub const DEFAULT_MAX_TICKS: u64 = 200_000;

#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Shipped scenario to run (see `swarmstep presets`).
    #[arg(long, default_value = "paper-sim1")]
    pub preset: String,
    /// Scenario config file (JSON); replaces the preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed (default: the scenario's own).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this many rewards.
    #[arg(long, default_value_t = DEFAULT_REWARDS)]
    pub rewards: u32,
    /// Stop after this many ticks (robot steps) whatever the rewards.
    #[arg(long, default_value_t = DEFAULT_MAX_TICKS)]
    pub max_ticks: u64,
    /// Signal log (JSON list of `{"tick", "value", "robots"}`) injected into the run.
    #[arg(long)]
    pub signals: Option<PathBuf>,
    /// Write the data behind the paper's figures (CSV, JSON manifest, SVG plots) to this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The scenario a command runs: a config file if given, else the named preset.
pub fn load_scenario(preset: &str, config: Option<&Path>) -> anyhow::Result<ScenarioConfig> {
    match config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            let cfg: ScenarioConfig = serde_json::from_str(&text)
                .with_context(|| format!("parsing config {}", path.display()))?;
            swarmstep_proto::validate(&cfg)
                .with_context(|| format!("config {} is invalid", path.display()))?;
            let remote: Vec<&String> = cfg
                .brains
                .iter()
                .filter(|(_, h)| **h == swarmstep_proto::config::BrainHost::Remote)
                .map(|(r, _)| r)
                .collect();
            if !remote.is_empty() {
                bail!(
                    "config {}: brains.{}: \"remote\" brains attach over Zenoh, which `swarmstep run` and `swarmstep sweep` do not have; run it with `swarmstep serve` (docs/PROTOCOL.md), or remove \"brains\" to run every brain in-process (`swarmstep replay replay.json` replays a session's export with every brain in-process)",
                    path.display(),
                    remote[0]
                );
            }
            Ok(cfg)
        }
        None => match presets::get(preset) {
            Some(cfg) => Ok(cfg),
            None => bail!(
                "unknown preset {preset:?}; known presets: {}",
                presets::names().join(", ")
            ),
        },
    }
}

/// A signal log file, checked by the same decoder as every other signal (unknown fields, values
/// outside [−1, 1] and out-of-order ticks are refused, naming the entry).
pub fn load_signals(path: &Path) -> anyhow::Result<Vec<SignalRecord>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading signal log {}", path.display()))?;
    swarmstep_proto::decode::signal_log(&bytes)
        .with_context(|| format!("signal log {} is invalid", path.display()))
}

/// Run one experiment to `rewards` (or `max_ticks`), calling `progress` after every tick.
pub fn run_experiment(
    cfg: ScenarioConfig,
    seed: u64,
    rewards: u32,
    max_ticks: u64,
    signals: &[SignalRecord],
    mut progress: impl FnMut(&Experiment),
) -> anyhow::Result<Experiment> {
    let mut exp = Experiment::new(cfg, seed)?;
    for s in signals {
        exp.inject(s.clone())?;
    }
    while !exp.reached(StopCondition::Rewards(rewards))
        && !exp.reached(StopCondition::Ticks(max_ticks))
    {
        exp.step()?;
        progress(&exp);
    }
    Ok(exp)
}

pub fn run_command(args: &RunArgs) -> anyhow::Result<RunSummary> {
    let cfg = load_scenario(&args.preset, args.config.as_deref())?;
    let seed = args.seed.unwrap_or(cfg.seed);
    let signals = match &args.signals {
        Some(p) => load_signals(p)?,
        None => Vec::new(),
    };
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = ProgressBar::new(args.rewards as u64);
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} rewards  {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    });
    let exp = run_experiment(cfg, seed, args.rewards, args.max_ticks, &signals, |exp| {
        if let Some(bar) = &bar
            && exp.tick().is_multiple_of(10)
        {
            bar.set_position(exp.rewards() as u64);
            bar.set_message(progress_message(exp));
        }
    })?;
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let summary = exp.summary();
    if let Some(dir) = &args.out {
        crate::export::write_all(&exp, &summary, dir)
            .with_context(|| format!("writing results to {}", dir.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_human(&summary, args.out.as_deref());
    }
    Ok(summary)
}

fn progress_message(exp: &Experiment) -> String {
    let colours = exp.world().colours();
    let mut msg = format!("tick {}", exp.tick());
    for (id, b) in exp.world().robot_ids().iter().zip(exp.biases()) {
        msg.push_str(&format!("  {id}:"));
        for (c, v) in colours.iter().zip(b) {
            msg.push_str(&format!(" {}={v:.1}", &c[..c.len().min(3)]));
        }
    }
    msg
}

pub(crate) fn print_human(s: &RunSummary, out: Option<&Path>) {
    println!(
        "{} seed {}: {} rewards in {} robot steps",
        s.preset, s.seed, s.rewards, s.ticks
    );
    for r in &s.robots {
        let bias: Vec<String> = r.bias.iter().map(|(c, b)| format!("{c}={b:.1}")).collect();
        println!(
            "  {}: active {:?}  bias {}",
            r.id,
            r.active_colours,
            bias.join(" ")
        );
    }
    match (
        s.division_of_labour_first_at,
        s.division_of_labour_held_from,
    ) {
        (Some(first), Some(held)) => println!(
            "division of labour: yes, held from reward {held} to the end (first reached at reward {first})"
        ),
        (Some(first), None) => println!(
            "division of labour: not at the end (first reached at reward {first}, lost since)"
        ),
        _ => println!("division of labour: never reached"),
    }
    let split: Vec<String> = s.split.iter().map(u32::to_string).collect();
    println!(
        "split of the colours (active per robot): {} ({})",
        split.join(" + "),
        if s.split_even { "even" } else { "uneven" }
    );
    if let (Some(a), Some(b)) = (s.cycles.first5_mean, s.cycles.last5_mean) {
        println!("robot steps per cycle: first 5 cycles {a:.1}, last 5 cycles {b:.1}");
    }
    println!("state hash {}", s.state_hash);
    if let Some(dir) = out {
        println!("results written to {}", dir.display());
    }
}
