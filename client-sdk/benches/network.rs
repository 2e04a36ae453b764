//! Criterion benches of the reference brain's network update: one robot step of one brain
//! (throughput in neuron updates = neurons × Euler steps) with the representative frame, with
//! every sensor driven, and on the portable kernel; and 1000 brains stepped one after the
//! other, as the server steps a large session on one core.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use swarmstep_proto::SensorFrame;
use swarmstep_sdk::bench::{busy_frame, paper_brains, sample_frame};
use swarmstep_sdk::network::Kernel;
use swarmstep_sdk::{Brain, SpikingBrain};

fn bench_one(c: &mut Criterion, name: &str, kernel: Kernel, frame: fn(&str, u64) -> SensorFrame) {
    let mut brain: SpikingBrain = paper_brains(1)
        .expect("default brain")
        .into_iter()
        .next()
        .expect("one brain");
    brain.set_kernel(kernel);
    let mut g = c.benchmark_group("robot_step");
    g.throughput(Throughput::Elements(brain.neuron_updates_per_step()));
    let mut frame = frame(brain.robot(), 0);
    g.bench_function(name, |b| {
        b.iter(|| {
            frame.tick += 1;
            black_box(brain.step(black_box(&frame)))
        })
    });
    g.finish();
}

fn one_brain(c: &mut Criterion) {
    bench_one(c, "1_brain_4_colours", Kernel::best(), sample_frame);
    bench_one(c, "1_brain_4_colours_busy", Kernel::best(), busy_frame);
    bench_one(
        c,
        "1_brain_4_colours_portable",
        Kernel::Portable,
        sample_frame,
    );
    bench_one(
        c,
        "1_brain_4_colours_busy_portable",
        Kernel::Portable,
        busy_frame,
    );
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
