//! Record a run of the reference brain: every robot's setup, then per tick the sensor frames the
//! brains were given (signals attached, exactly as a remote brain receives them), the commands
//! they answered and every neuron's spike count in that robot step — the input and the answer
//! key of a cross-simulator replay (`python -m swarmstep.brains.replay`, docs/REPLICATION.md).
//!
//! `cargo run -p swarmstep-server --example record_frames -- --preset paper-sim1 --seed 1 --ticks 200 [--state] [--set PATH=VALUE …] > run.json`
//!
//! With `--state` each robot step also carries every neuron's `v` and `u` at its end (exact
//! f64, for a bit-for-bit comparison) and the output each brain's state digest at the end
//! (`digests`, robot order); with `--snapshot NEURON` the output ends with every
//! robot's `BrainSnapshot` after the last tick, with the membrane trace of NEURON; each
//! `--set PATH=VALUE` sets one field of the preset's config, as `swarmstep sweep --set` does
//! with one value (e.g. `brain.stdp_enabled=true`). Output: one JSON object on stdout.

use anyhow::{Context, bail};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::time::Instant;
use swarmstep_proto::SensorFrame;
use swarmstep_sdk::{Brain, SpikingBrain};
use swarmstep_server::cli::grid;
use swarmstep_server::session::{Experiment, robot_seed};

struct Args {
    preset: String,
    seed: u64,
    ticks: u64,
    state: bool,
    snapshot: Option<String>,
    set: Vec<String>,
}

fn args() -> anyhow::Result<Args> {
    let mut a = Args {
        preset: "paper-sim1".into(),
        seed: 1,
        ticks: 200,
        state: false,
        snapshot: None,
        set: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--preset" => a.preset = value()?,
            "--seed" => a.seed = value()?.parse().context("--seed")?,
            "--ticks" => a.ticks = value()?.parse().context("--ticks")?,
            "--state" => a.state = true,
            "--snapshot" => a.snapshot = Some(value()?),
            "--set" => a.set.push(value()?),
            other => bail!(
                "unknown argument {other:?}; usage: --preset NAME --seed N --ticks N [--state] [--snapshot NEURON] [--set PATH=VALUE …]"
            ),
        }
    }
    Ok(a)
}

fn main() -> anyhow::Result<()> {
    let a = args()?;
    let base = swarmstep_server::presets::get(&a.preset)
        .with_context(|| format!("no preset {:?}", a.preset))?;
    let axes = grid::parse_axes(&a.set)?;
    if let Some(axis) = axes.iter().find(|x| x.values.len() != 1) {
        bail!("--set {}: give one value", axis.path);
    }
    let set: Vec<(&str, &Value)> = axes
        .iter()
        .map(|x| (x.path.as_str(), &x.values[0]))
        .collect();
    let cfg = grid::apply(&base, &set)?;
    let brain = serde_json::to_value(cfg.brain_params())?;
    let mut exp = Experiment::new(cfg, a.seed)?;
    let robots = exp.world().robot_ids().to_vec();
    let colours = exp.world().colours().to_vec();
    let setups: Vec<Value> = robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            json!({"robot": r, "index": i, "seed": robot_seed(a.seed, i),
                   "colours": colours, "brain": brain, "tick": 0})
        })
        .collect();
    let neurons: Vec<String> = exp
        .brain(&robots[0])
        .context("no brain")?
        .snapshot(None)
        .neurons
        .iter()
        .map(|n| n.name.clone())
        .collect();
    let mut steps = Vec::new();
    while exp.tick() < a.ticks {
        let pending = exp.begin_tick();
        let tick = pending.tick;
        let frames = serde_json::to_value(&pending.frames)?;
        exp.finish_tick(pending, BTreeMap::new())?;
        let world = exp.world().snapshot();
        let mut per_robot = Vec::new();
        for (i, r) in robots.iter().enumerate() {
            let snap = exp.brain(r).context("no brain")?.snapshot(None);
            let spikes: Vec<u32> = snap.neurons.iter().map(|n| n.spikes_last_step).collect();
            let mut entry = json!({
                "left": world.robots[i].left,
                "right": world.robots[i].right,
                "bias": snap.bias,
                "spikes": spikes,
            });
            if a.state {
                let state: Vec<[f64; 2]> = snap.neurons.iter().map(|n| [n.v, n.u]).collect();
                entry["state"] = serde_json::to_value(state)?;
            }
            per_robot.push(entry);
        }
        steps.push(
            json!({"tick": tick, "rewards": exp.rewards(), "frames": frames,
                          "robots": per_robot}),
        );
    }
    let mut out = json!({
        "preset": a.preset, "seed": a.seed, "ticks": a.ticks,
        "setups": setups, "neurons": neurons, "steps": steps,
    });
    if a.state {
        // Each brain's state digest at the end (what a session's `state_hash` takes of it).
        let digests = robots
            .iter()
            .map(|r| {
                exp.brain(r)
                    .context("no brain")?
                    .state_digest()
                    .map_err(anyhow::Error::msg)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        out["digests"] = serde_json::to_value(digests)?;
    }
    // The reference brain's own time per robot step on these frames (robot 0, a fresh brain,
    // stepping only: no physics), for docs/REPLICATION.md's wall-time row.
    let frames0: Vec<SensorFrame> = steps
        .iter()
        .map(|s| serde_json::from_value(s["frames"][0].clone()))
        .collect::<Result<_, _>>()?;
    let mut fresh = SpikingBrain::new(
        &exp.config().brain_params(),
        &colours,
        &robots[0],
        robot_seed(a.seed, 0),
    )?;
    let t = Instant::now();
    for f in &frames0 {
        fresh.step(f);
    }
    out["rust_wall_s_per_step"] = json!(t.elapsed().as_secs_f64() / frames0.len().max(1) as f64);
    if let Some(name) = &a.snapshot {
        let snaps = robots
            .iter()
            .map(|r| Ok(exp.brain(r).context("no brain")?.snapshot(Some(name))))
            .collect::<anyhow::Result<Vec<_>>>()?;
        out["snapshots"] = serde_json::to_value(snaps)?;
    }
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
