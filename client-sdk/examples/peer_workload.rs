//! Prints, as one JSON object, the workload of the neuron-update figure (`swarmstep bench`,
//! `swarmstep_sdk::bench`) for the Brian2 and NEST scripts of `bench/peers/`, so they build
//! the same network rather than a copy typed by hand:
//!
//! - `params`: the brain parameters (`BrainParams::default()`), the sensor encoding included;
//! - `frame`: the sensor frame every bench brain is stepped with (`bench::sample_frame`);
//! - `brain`: the snapshot of a fresh bench brain — every neuron's bias, `v`, `u` (its resting
//!   point) and every synapse with its weight (the pre-trained CS weights included);
//! - `check`: per neuron, spikes in each of the first `CHECK_STEPS` robot steps of that brain
//!   with `motor_noise = 0` (the one random input), for the peers to compare with.
//!
//! `cargo run --release -p swarmstep-sdk --example peer_workload > workload.json`

use swarmstep_proto::BrainParams;
use swarmstep_sdk::bench::{PAPER_COLOURS, paper_brains, sample_frame};
use swarmstep_sdk::{Brain, SpikingBrain};

const CHECK_STEPS: u64 = 5;

fn main() {
    if let Err(e) = run() {
        eprintln!("peer_workload: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let brain = paper_brains(1)?.remove(0);
    let frame = sample_frame(brain.robot(), 0);
    let snapshot = brain.snapshot(None);

    let quiet = BrainParams {
        motor_noise: 0.0,
        ..BrainParams::default()
    };
    let colours: Vec<String> = PAPER_COLOURS.iter().map(|c| c.to_string()).collect();
    let mut b = SpikingBrain::new(&quiet, &colours, brain.robot(), 0)?;
    let mut spikes: Vec<(String, Vec<u32>)> = Vec::new();
    for t in 0..CHECK_STEPS {
        b.step(&sample_frame(b.robot(), t));
        let snap = b.snapshot(None);
        for (k, n) in snap
            .neurons
            .iter()
            .filter(|n| n.role != "adaptation")
            .enumerate()
        {
            if t == 0 {
                spikes.push((n.name.clone(), Vec::new()));
            }
            spikes[k].1.push(n.spikes_last_step);
        }
    }
    let check: serde_json::Map<String, serde_json::Value> = spikes
        .into_iter()
        .map(|(name, s)| (name, serde_json::json!(s)))
        .collect();

    let out = serde_json::json!({
        "params": BrainParams::default(),
        "frame": frame,
        "brain": snapshot,
        "neuron_updates_per_step": brain.neuron_updates_per_step(),
        "check": { "motor_noise": 0.0, "robot_steps": CHECK_STEPS, "spikes": check },
    });
    println!("{out}");
    Ok(())
}
