//! A plain-function benchmark of the reference brain, for `swarmstep bench` and the criterion
//! benches: how many Izhikevich neuron updates per second one core sustains.

use crate::{Brain, BrainError, SpikingBrain};
use std::time::Instant;
use swarmstep_proto::{BrainParams, ColourSense, PROTOCOL_VERSION, SensorFrame};

/// The paper's four colours, in its chain order.
pub const PAPER_COLOURS: [&str; 4] = ["blue", "red", "yellow", "violet"];

/// `count` brains of the paper's 4-colour network with default parameters, robots `r0`, `r1` …
pub fn paper_brains(count: usize) -> Result<Vec<SpikingBrain>, BrainError> {
    let colours: Vec<String> = PAPER_COLOURS.iter().map(|c| c.to_string()).collect();
    (0..count)
        .map(|i| {
            SpikingBrain::new(
                &BrainParams::default(),
                &colours,
                &format!("r{i}"),
                i as u64,
            )
        })
        .collect()
}

/// A representative frame: a target in the left sector of the first colour, a nearby wall on
/// the right.
pub fn sample_frame(robot: &str, tick: u64) -> SensorFrame {
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick,
        robot: robot.into(),
        epoch: 0,
        contact: [false; 2],
        distance: [0.0, 0.3],
        colours: PAPER_COLOURS
            .iter()
            .enumerate()
            .map(|(k, c)| ColourSense {
                colour: c.to_string(),
                vision: if k == 0 { [0.7, 0.2, 0.0] } else { [0.0; 3] },
                touch: [false; 2],
            })
            .collect(),
        signals: Vec::new(),
    }
}

/// A worst case for the integration: every sensor neuron driven (both bumpers, both distance
/// sensors, every sector of every colour, a target under each module's left sensor), so no
/// neuron rests and every synapse, trace and STDP update is busy.
pub fn busy_frame(robot: &str, tick: u64) -> SensorFrame {
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick,
        robot: robot.into(),
        epoch: 0,
        contact: [true; 2],
        distance: [0.4, 0.6],
        colours: PAPER_COLOURS
            .iter()
            .enumerate()
            .map(|(k, c)| ColourSense {
                colour: c.to_string(),
                vision: [0.2 + 0.1 * k as f32, 0.5, 0.9 - 0.1 * k as f32],
                touch: [true, k % 2 == 0],
            })
            .collect(),
        signals: Vec::new(),
    }
}

/// Step `brains` 4-colour brains `steps` robot steps each, sequentially, and return neuron
/// updates per second (neurons × Euler steps × robot steps × brains / wall time).
pub fn bench_neuron_updates(brains: usize, steps: usize) -> Result<f64, BrainError> {
    let mut bs = paper_brains(brains)?;
    let frames: Vec<SensorFrame> = bs.iter().map(|b| sample_frame(b.robot(), 0)).collect();
    let mut frames = frames;
    let per_step = bs.first().map_or(0, |b| b.neuron_updates_per_step());
    let start = Instant::now();
    for t in 0..steps {
        for (b, f) in bs.iter_mut().zip(frames.iter_mut()) {
            f.tick = t as u64;
            std::hint::black_box(b.step(f));
        }
    }
    let secs = start.elapsed().as_secs_f64().max(1e-9);
    Ok((per_step as f64) * (brains * steps) as f64 / secs)
}
