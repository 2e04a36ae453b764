//! What a robot step of the reference brain allocates, counted by the global allocator: the
//! command it returns (its robot id and bias vector) and nothing else — no allocation in the
//! network's update, the adaptation or the frame's checks, whatever the frame asks of them.

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use std::alloc::System;
use swarmstep_proto::{BrainParams, ColourSense, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::bench::PAPER_COLOURS;
use swarmstep_sdk::{Brain, SpikingBrain};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// A frame of tick `t` that sees, touches and bumps into things in turn, with rewards and a
/// punishment now and then: every path of a step (STDP windows, adaptation, avoidance).
fn frame(t: u64) -> SensorFrame {
    let k = (t / 5 % 4) as usize;
    let fill = (t % 5) as f32 * 0.25;
    let colours = PAPER_COLOURS
        .iter()
        .enumerate()
        .map(|(i, c)| ColourSense {
            colour: c.to_string(),
            vision: if i == k {
                [fill, 1.0 - fill, 0.0]
            } else {
                [0.0; 3]
            },
            touch: [i == k && t % 5 == 4, i == k && t % 10 == 4],
        })
        .collect();
    SensorFrame {
        protocol_version: PROTOCOL_VERSION,
        tick: t,
        robot: "r1".into(),
        epoch: 0,
        contact: [t.is_multiple_of(11), t.is_multiple_of(13)],
        distance: [if t.is_multiple_of(7) { 0.9 } else { 0.0 }, 0.2],
        colours,
        signals: match t % 20 {
            19 => vec![1.0],
            9 => vec![-0.5, 1.0],
            _ => Vec::new(),
        },
    }
}

#[test]
fn a_robot_step_allocates_only_the_command_it_returns() {
    let colours: Vec<String> = PAPER_COLOURS.iter().map(|c| c.to_string()).collect();
    let params = BrainParams {
        stdp_enabled: true,
        ..BrainParams::default()
    };
    let mut brain = SpikingBrain::new(&params, &colours, "r1", 7).expect("a brain");
    let frames: Vec<SensorFrame> = (0..300).map(frame).collect();
    let mut counted = Vec::new();
    for f in &frames {
        let region = Region::new(GLOBAL);
        let command = brain.step(f);
        let stats = region.change();
        assert!(command.bias.is_some(), "frame {} rejected", f.tick);
        counted.push((f.tick, stats.allocations, stats.reallocations));
        drop(command);
    }
    // Two allocations a step: the command's robot id and its bias vector.
    let over: Vec<&(u64, usize, usize)> = counted
        .iter()
        .filter(|(_, allocations, reallocations)| *allocations > 2 || *reallocations > 0)
        .collect();
    assert!(
        over.is_empty(),
        "steps that allocate more than their command (tick, allocations, reallocations): {over:?}"
    );
    assert!(counted.iter().all(|(_, a, _)| *a == 2), "{counted:?}");
    // The counter counts: the frames built above did allocate.
    let region = Region::new(GLOBAL);
    let f = frame(3);
    assert!(region.change().allocations > 0);
    drop(f);
}
