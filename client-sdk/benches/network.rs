//! Criterion benches of the reference brain's network update: one robot step of one brain
//! (throughput in neuron updates = neurons × Euler steps), and 1000 brains stepped one after
//! the other, as the server steps a large session on one core.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use swarmstep_sdk::Brain;
use swarmstep_sdk::bench::{paper_brains, sample_frame};

fn one_brain(c: &mut Criterion) {
    let brains = paper_brains(1).expect("default brain");
    let updates = brains[0].neuron_updates_per_step();
    let mut g = c.benchmark_group("robot_step");
    g.throughput(Throughput::Elements(updates));
    let mut brain = brains.into_iter().next().expect("one brain");
    let mut frame = sample_frame(brain.robot(), 0);
    g.bench_function("1_brain_4_colours", |b| {
        b.iter(|| {
            frame.tick += 1;
            black_box(brain.step(black_box(&frame)))
        })
    });
    g.finish();
}

fn thousand_brains(c: &mut Criterion) {
    let brains = paper_brains(1000).expect("default brains");
    let updates: u64 = brains.iter().map(|b| b.neuron_updates_per_step()).sum();
    let mut g = c.benchmark_group("robot_step");
    g.throughput(Throughput::Elements(updates));
    g.sample_size(10);
    let mut brains = brains;
    let mut frames: Vec<_> = brains.iter().map(|b| sample_frame(b.robot(), 0)).collect();
    let mut tick = 0;
    g.bench_function("1000_brains_sequential", |b| {
        b.iter(|| {
            tick += 1;
            for (brain, f) in brains.iter_mut().zip(frames.iter_mut()) {
                f.tick = tick;
                black_box(brain.step(f));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, one_brain, thousand_brains);
criterion_main!(benches);
