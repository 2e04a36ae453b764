//! Criterion benches of what protocol 4's lease keys cost (docs/PROTOCOL.md, "Lease keys"): the
//! signatures of one 2-robot tick — the server signs the frames and verifies the commands, the
//! brain verifies the frames and signs the commands — under the attach key (protocol 3) and
//! under a lease key (protocol 4), and the key agreement a claim adds once per brain.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::lease::KeyShare;
use swarmstep_proto::remote::CommandBatch;
use swarmstep_proto::wire;
use swarmstep_proto::{MotorCommand, PROTOCOL_VERSION};
use swarmstep_sdk::bench::sample_frame;

const SESSION: &str = "s1";
const BRAIN: &str = "5d41402abc4b2a76b9719d911017c592";
const ATTACH: &str = "00112233445566778899aabbccddeeff";

/// The binary tick messages of a 2-robot tick, as they travel.
fn tick_messages() -> (Vec<u8>, Vec<u8>) {
    let frames = [sample_frame("r1", 41), sample_frame("r2", 41)];
    let refs: Vec<_> = frames.iter().collect();
    let f = wire::encode_frames(PROTOCOL_VERSION, SESSION, BRAIN, 41, &refs).expect("frames");
    let commands = CommandBatch {
        protocol_version: PROTOCOL_VERSION,
        session: SESSION.into(),
        brain: BRAIN.into(),
        tick: 41,
        commands: ["r1", "r2"]
            .iter()
            .map(|r| MotorCommand {
                bias: Some(vec![11.6; 4]),
                ..MotorCommand::stopped(41, r)
            })
            .collect(),
        refused: Vec::new(),
    };
    (f, wire::encode_commands(&commands).expect("commands"))
}

/// Both sides' signatures of one tick under `key`.
fn one_tick(key: &str, frames: &[u8], commands: &[u8]) {
    let fs = attach::sign(key, Kind::Frame, SESSION, BRAIN, frames);
    attach::verify(
        key,
        Kind::Frame,
        SESSION,
        BRAIN,
        frames,
        Some(fs.as_bytes()),
    )
    .expect("frames");
    let cs = attach::sign(key, Kind::Command, SESSION, BRAIN, commands);
    attach::verify(
        key,
        Kind::Command,
        SESSION,
        BRAIN,
        commands,
        Some(cs.as_bytes()),
    )
    .expect("commands");
}

fn signatures(c: &mut Criterion) {
    let (frames, commands) = tick_messages();
    let brain = KeyShare::from_secret([7; 32]);
    let server = KeyShare::from_secret([9; 32]);
    let lease = brain
        .agree(
            server.public(),
            ATTACH,
            SESSION,
            BRAIN,
            brain.public(),
            server.public(),
        )
        .expect("lease key");
    let mut g = c.benchmark_group("signatures");
    g.bench_function("tick_2_robots_attach_key", |b| {
        b.iter(|| one_tick(black_box(ATTACH), &frames, &commands))
    });
    g.bench_function("tick_2_robots_lease_key", |b| {
        b.iter(|| one_tick(black_box(&lease), &frames, &commands))
    });
    // Once per claim, on each side: a fresh share and the agreement.
    g.bench_function("claim_key_agreement_one_side", |b| {
        let mut n = 0u8;
        b.iter(|| {
            n = n.wrapping_add(1);
            let share = KeyShare::from_secret([n; 32]);
            black_box(
                share
                    .agree(
                        server.public(),
                        ATTACH,
                        SESSION,
                        BRAIN,
                        share.public(),
                        server.public(),
                    )
                    .expect("agree"),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, signatures);
criterion_main!(benches);
