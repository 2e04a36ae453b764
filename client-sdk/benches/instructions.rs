//! A fixed workload of the reference brain, for counting instructions with
//! `valgrind --tool=callgrind --toggle-collect='*try_step*'` (repeatable on a shared machine,
//! unlike wall time) and, under `cargo bench`, a quick wall-clock figure of each part.
//!
//! `instructions [sample|busy|script|thousand] [portable]` runs one part (all by default):
//! - `sample`: one brain, 300 robot steps of `bench::sample_frame` (the neuron-update figure);
//! - `busy`: one brain, 300 robot steps of `bench::busy_frame` (every sensor driven);
//! - `script`: one brain, 600 robot steps of changing frames with quiet stretches, as in closed
//!   loop (traces and currents decay into the subnormal range between bursts);
//! - `thousand`: 1000 brains, 3 robot steps each, one after the other.
//!
//! `portable` runs the portable kernel instead of the one picked at run time.

use std::hint::black_box;
use std::time::Instant;
use swarmstep_proto::SensorFrame;
use swarmstep_sdk::bench::{busy_frame, paper_brains, sample_frame};
use swarmstep_sdk::network::Kernel;
use swarmstep_sdk::{Brain, SpikingBrain};

/// Robot step `t` of the closed-loop-like script.
fn script_frame(robot: &str, t: u64) -> SensorFrame {
    let mut f = sample_frame(robot, t);
    let quiet = t % 200 >= 120;
    let k = (t / 25 % 4) as usize;
    for (j, c) in f.colours.iter_mut().enumerate() {
        let fill = ((t % 25) as f32 / 25.0) * f32::from(u8::from(j == k && !quiet));
        c.vision = [fill, fill * 0.5, 0.0];
        c.touch = [j == k && !quiet && t % 25 == 24, false];
    }
    f.distance = if quiet || t % 9 > 2 {
        [0.0; 2]
    } else {
        [0.5, 0.1]
    };
    f.contact = [!quiet && t.is_multiple_of(37), false];
    if t % 50 == 49 {
        f.signals = vec![1.0];
    }
    f
}

fn run(name: &str, brains: usize, steps: u64, kernel: Kernel, frame: fn(&str, u64) -> SensorFrame) {
    let mut bs: Vec<SpikingBrain> = paper_brains(brains).expect("default brains");
    for b in &mut bs {
        b.set_kernel(kernel);
    }
    let per_step = bs[0].neuron_updates_per_step();
    let start = Instant::now();
    for t in 0..steps {
        for b in &mut bs {
            black_box(b.step(&frame(b.robot(), t)));
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let robot_steps = brains as f64 * steps as f64;
    println!(
        "{name:>8} ({}): {:8.2} µs per robot step, {:.3} G neuron updates/s",
        bs[0].kernel().name(),
        secs * 1e6 / robot_steps,
        per_step as f64 * robot_steps / secs / 1e9
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let kernel = if args.iter().any(|a| a == "portable") {
        Kernel::Portable
    } else {
        Kernel::best()
    };
    let parts = ["sample", "busy", "script", "thousand"];
    let chosen: Vec<&str> = parts
        .into_iter()
        .filter(|p| args.iter().any(|a| a == p))
        .collect();
    let chosen = if chosen.is_empty() {
        parts.to_vec()
    } else {
        chosen
    };
    for part in chosen {
        match part {
            "sample" => run(part, 1, 300, kernel, sample_frame),
            "busy" => run(part, 1, 300, kernel, busy_frame),
            "script" => run(part, 1, 600, kernel, script_frame),
            _ => run(part, 1000, 3, kernel, sample_frame),
        }
    }
}
