//! Print the frames and commands of one robot over a tick range of a run, then the state of its
//! avoidance and motor neurons (and, with `SYNAPSES=1`, its plastic weights): a debugging aid for
//! tuning sensors and brains.
//!
//! `cargo run -p swarmstep-server --example trace_frames -- PRESET SEED ROBOT FROM TO`
//!
//! The frame printed is the arena's sensing for the tick (signals are attached by the session).
use swarmstep_server::session::Experiment;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let preset = a.get(1).map_or("paper-sim1", String::as_str);
    let seed: u64 = a.get(2).map_or(Ok(1), |s| s.parse())?;
    let robot = a.get(3).map_or("r1", String::as_str).to_string();
    let from: u64 = a.get(4).map_or(Ok(0), |s| s.parse())?;
    let to: u64 = a.get(5).map_or(Ok(20), |s| s.parse())?;
    let cfg = swarmstep_server::presets::get(preset).ok_or_else(|| anyhow::anyhow!("no preset"))?;
    let mut exp = Experiment::new(cfg, seed)?;
    let idx = exp
        .world()
        .robot_ids()
        .iter()
        .position(|r| *r == robot)
        .ok_or_else(|| anyhow::anyhow!("no robot"))?;
    while exp.tick() < to {
        let frame = exp.world().sense().remove(idx);
        let events = exp.step()?;
        if exp.tick() > from {
            let w = exp.world().snapshot();
            let p = &w.robots[idx];
            let vis: Vec<String> = frame
                .colours
                .iter()
                .filter(|c| c.vision.iter().any(|&v| v > 0.0) || c.touch.iter().any(|&t| t))
                .map(|c| format!("{}:{:?}{:?}", c.colour, c.vision, c.touch))
                .collect();
            println!(
                "t{} active={} pos=({:.2},{:.2}) hd={:.2} wheels=({:.3},{:.3}) contact={:?} dist={:?} {} {:?}",
                frame.tick,
                w.active_colour,
                p.x,
                p.y,
                p.heading,
                p.left,
                p.right,
                frame.contact,
                frame.distance,
                vis.join(" "),
                events.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>()
            );
        }
    }
    if let Some(b) = exp.brain(&robot) {
        for n in b.snapshot(None).neurons.iter().filter(|n| {
            ["CL", "CR", "DL", "DR", "MLN", "MRN", "VISLN", "VISRN"].contains(&n.name.as_str())
        }) {
            println!(
                "{}: v {:.1} u {:.1} bias {:.1} input {:.1} spikes {} at {:?}",
                n.name,
                n.v,
                n.u,
                n.bias,
                n.input,
                n.spikes_last_step,
                &n.spike_times_ms[..n.spike_times_ms.len().min(12)]
            );
        }
    }
    if std::env::var_os("SYNAPSES").is_some()
        && let Some(b) = exp.brain(&robot)
    {
        for s in b.snapshot(None).synapses.iter().filter(|s| s.plastic) {
            println!("{} -> {}: {:.2}", s.pre, s.post, s.weight);
        }
    }
    Ok(())
}
