//! proptest strategies for every wire type of `swarmstep-proto`, shared by the property tests.
//!
//! Floats are finite where the wire demands it (JSON has no NaN or infinity); strings are any
//! Unicode, except names used as map keys, which follow the id rule so that a JSON path of them
//! reads unambiguously.

#![allow(dead_code)]

use proptest::collection::{btree_map, vec};
use proptest::num::{f32 as pf32, f64 as pf64};
use proptest::option;
use proptest::prelude::*;
use swarmstep_proto::brain::{CsWeights, StdpGate};
use swarmstep_proto::config::{
    Arena, BrainHost, Obstacle, RobotBody, RobotStart, Sensors, Target, Timing,
};
use swarmstep_proto::remote::{
    BrainSetup, Claim, CommandBatch, DigestBatch, FrameBatch, Lease, LeaseQuery, Refused,
    StateDigest,
};
use swarmstep_proto::snapshot::{RobotPose, TargetState};
use swarmstep_proto::summary::CycleStats;
use swarmstep_proto::wire::TickEncoding;
use swarmstep_proto::*;

pub fn f32s() -> impl Strategy<Value = f32> {
    pf32::POSITIVE | pf32::NEGATIVE | pf32::NORMAL | pf32::SUBNORMAL | pf32::ZERO
}

pub fn f64s() -> impl Strategy<Value = f64> {
    pf64::POSITIVE | pf64::NEGATIVE | pf64::NORMAL | pf64::SUBNORMAL | pf64::ZERO
}

/// A robot id or colour: `[A-Za-z0-9_-]{1,12}`.
pub fn id() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_-]{1,12}"
}

/// Free text: any Unicode, control characters and quotes included.
pub fn text() -> impl Strategy<Value = String> {
    any::<String>()
}

pub fn arena() -> impl Strategy<Value = Arena> {
    (f32s(), f32s(), f32s()).prop_map(|(width, height, wall_thickness)| Arena {
        width,
        height,
        wall_thickness,
    })
}

pub fn obstacle() -> impl Strategy<Value = Obstacle> {
    (f32s(), f32s(), f32s(), f32s(), f32s()).prop_map(|(x, y, width, height, angle)| Obstacle {
        x,
        y,
        width,
        height,
        angle,
    })
}

pub fn target() -> impl Strategy<Value = Target> {
    (text(), f32s(), f32s(), f32s()).prop_map(|(colour, x, y, radius)| Target {
        colour,
        x,
        y,
        radius,
    })
}

pub fn robot_start() -> impl Strategy<Value = RobotStart> {
    (text(), f32s(), f32s(), f32s()).prop_map(|(id, x, y, heading)| RobotStart {
        id,
        x,
        y,
        heading,
    })
}

pub fn body() -> impl Strategy<Value = RobotBody> {
    (f32s(), f32s(), f32s()).prop_map(|(radius, wheel_base, max_speed)| RobotBody {
        radius,
        wheel_base,
        max_speed,
    })
}

pub fn sensors() -> impl Strategy<Value = Sensors> {
    (vec(f32s(), 8), any::<u32>()).prop_map(|(v, rays)| Sensors {
        distance_angle: v[0],
        distance_range: v[1],
        camera_fov: v[2],
        camera_range: v[3],
        camera_rays_per_sector: rays,
        target_sensor_forward: v[4],
        target_sensor_lateral: v[5],
        contact_margin: v[6],
        contact_head_on: v[7],
    })
}

pub fn timing() -> impl Strategy<Value = Timing> {
    (f32s(), f32s()).prop_map(|(step_seconds, physics_dt)| Timing {
        step_seconds,
        physics_dt,
    })
}

pub fn cs_weights() -> impl Strategy<Value = CsWeights> {
    prop_oneof![
        Just(CsWeights::Pretrained),
        Just(CsWeights::Naive),
        ([f64s(), f64s(), f64s()], [f64s(), f64s(), f64s()])
            .prop_map(|(to_visln, to_visrn)| CsWeights::Explicit { to_visln, to_visrn }),
    ]
}

/// Every `f64` field of the brain parameters set at random, through their JSON form so that no
/// field is forgotten when one is added.
pub fn brain_params() -> impl Strategy<Value = BrainParams> {
    let template = serde_json::to_value(BrainParams::default()).expect("serialise defaults");
    let n = template
        .as_object()
        .expect("an object")
        .values()
        .filter(|v| v.is_f64())
        .count();
    (vec(f64s(), n), cs_weights(), any::<bool>(), any::<bool>()).prop_map(
        move |(floats, cs, stdp, gate)| {
            let mut value = template.clone();
            let fields = value.as_object_mut().expect("an object");
            for (v, x) in fields.values_mut().filter(|v| v.is_f64()).zip(floats) {
                *v = serde_json::json!(x);
            }
            let mut p: BrainParams = serde_json::from_value(value).expect("same shape");
            p.cs_weights = cs;
            p.stdp_enabled = stdp;
            p.stdp_gate = if gate {
                StdpGate::Always
            } else {
                StdpGate::TargetSensor
            };
            p
        },
    )
}

pub fn brain_host() -> impl Strategy<Value = BrainHost> {
    prop_oneof![Just(BrainHost::Local), Just(BrainHost::Remote)]
}

pub fn scenario_config() -> impl Strategy<Value = ScenarioConfig> {
    (
        (text(), text(), any::<u64>(), arena()),
        (
            vec(obstacle(), 0..3),
            vec(target(), 0..4),
            vec(text(), 0..4),
            vec(robot_start(), 0..4),
        ),
        (body(), sensors(), timing(), brain_params()),
        btree_map(id(), brain_host(), 0..3),
    )
        .prop_map(
            |(
                (name, description, seed, arena),
                (obstacles, targets, chain, robots),
                (body, sensors, timing, brain),
                brains,
            )| ScenarioConfig {
                name,
                description,
                seed,
                arena,
                obstacles,
                targets,
                chain,
                robots,
                body,
                sensors,
                timing,
                brain,
                brains,
            },
        )
}

pub fn colour_sense() -> impl Strategy<Value = ColourSense> {
    (
        text(),
        [f32s(), f32s(), f32s()],
        [any::<bool>(), any::<bool>()],
    )
        .prop_map(|(colour, vision, touch)| ColourSense {
            colour,
            vision,
            touch,
        })
}

pub fn sensor_frame() -> impl Strategy<Value = SensorFrame> {
    (
        any::<u32>(),
        any::<u64>(),
        text(),
        any::<u64>(),
        [any::<bool>(), any::<bool>()],
        [f32s(), f32s()],
        vec(colour_sense(), 0..4),
        vec(f32s(), 0..3),
    )
        .prop_map(
            |(protocol_version, tick, robot, epoch, contact, distance, colours, signals)| {
                SensorFrame {
                    protocol_version,
                    tick,
                    robot,
                    epoch,
                    contact,
                    distance,
                    colours,
                    signals,
                }
            },
        )
}

pub fn motor_command() -> impl Strategy<Value = MotorCommand> {
    (
        any::<u32>(),
        any::<u64>(),
        text(),
        any::<u64>(),
        f32s(),
        f32s(),
        option::of(vec(f64s(), 0..5)),
    )
        .prop_map(
            |(protocol_version, tick, robot, epoch, left, right, bias)| MotorCommand {
                protocol_version,
                tick,
                robot,
                epoch,
                left,
                right,
                bias,
            },
        )
}

pub fn signal_record() -> impl Strategy<Value = SignalRecord> {
    (any::<u64>(), f32s(), vec(text(), 0..3)).prop_map(|(tick, value, robots)| SignalRecord {
        tick,
        value,
        robots,
    })
}

pub fn brain_setup() -> impl Strategy<Value = BrainSetup> {
    (
        text(),
        any::<usize>(),
        any::<u64>(),
        vec(text(), 0..4),
        brain_params(),
        any::<u64>(),
    )
        .prop_map(|(robot, index, seed, colours, brain, tick)| BrainSetup {
            robot,
            index,
            seed,
            colours,
            brain,
            tick,
        })
}

pub fn claim() -> impl Strategy<Value = Claim> {
    (
        any::<u32>(),
        text(),
        text(),
        vec(text(), 0..3),
        any::<bool>(),
        any::<bool>(),
        prop_oneof![Just(TickEncoding::Json), Just(TickEncoding::Binary)],
        text(),
    )
        .prop_map(
            |(
                protocol_version,
                session,
                brain,
                robots,
                all,
                take_over,
                tick_encoding,
                key_share,
            )| {
                Claim {
                    protocol_version,
                    session,
                    brain,
                    robots,
                    all,
                    take_over,
                    tick_encoding,
                    key_share,
                }
            },
        )
}

pub fn lease_query() -> impl Strategy<Value = LeaseQuery> {
    (
        any::<u32>(),
        (text(), text(), text(), text()),
        vec((text(), any::<u64>(), option::of(brain_setup())), 0..3),
    )
        .prop_map(
            |(protocol_version, (session, brain, challenge, reason), leases)| LeaseQuery {
                protocol_version,
                session,
                brain,
                challenge,
                reason,
                leases: leases
                    .into_iter()
                    .map(|(robot, epoch, setup)| Lease {
                        robot,
                        epoch,
                        setup,
                    })
                    .collect(),
            },
        )
}

pub fn frame_batch() -> impl Strategy<Value = FrameBatch> {
    (
        any::<u32>(),
        text(),
        text(),
        any::<u64>(),
        vec(sensor_frame(), 0..3),
    )
        .prop_map(
            |(protocol_version, session, brain, tick, frames)| FrameBatch {
                protocol_version,
                session,
                brain,
                tick,
                frames,
            },
        )
}

pub fn refused() -> impl Strategy<Value = Refused> {
    (text(), any::<u64>(), option::of(any::<u64>()), text()).prop_map(
        |(robot, epoch, tick, message)| Refused {
            robot,
            epoch,
            tick,
            message,
        },
    )
}

pub fn command_batch() -> impl Strategy<Value = CommandBatch> {
    (
        any::<u32>(),
        text(),
        text(),
        any::<u64>(),
        vec(motor_command(), 0..3),
        vec(refused(), 0..2),
    )
        .prop_map(
            |(protocol_version, session, brain, tick, commands, refused)| CommandBatch {
                protocol_version,
                session,
                brain,
                tick,
                commands,
                refused,
            },
        )
}

pub fn state_digest() -> impl Strategy<Value = StateDigest> {
    (text(), any::<u64>(), option::of(any::<u64>()), text()).prop_map(
        |(robot, epoch, tick, digest)| StateDigest {
            robot,
            epoch,
            tick,
            digest,
        },
    )
}

pub fn digest_batch() -> impl Strategy<Value = DigestBatch> {
    (
        any::<u32>(),
        text(),
        text(),
        vec(state_digest(), 0..3),
        vec(refused(), 0..2),
    )
        .prop_map(
            |(protocol_version, session, brain, digests, refused)| DigestBatch {
                protocol_version,
                session,
                brain,
                digests,
                refused,
            },
        )
}

pub fn neuron_snapshot() -> impl Strategy<Value = NeuronSnapshot> {
    (
        (text(), text(), option::of(text())),
        (f64s(), f64s(), f64s(), f64s()),
        (any::<u32>(), any::<u64>(), vec(f32s(), 0..3)),
        (option::of(vec(f32s(), 0..3)), option::of(f32s())),
    )
        .prop_map(
            |(
                (name, role, module),
                (v, u, bias, input),
                (spikes_last_step, spikes_total, spike_times_ms),
                (trace, trace_dt_ms),
            )| NeuronSnapshot {
                name,
                role,
                module,
                v,
                u,
                bias,
                input,
                spikes_last_step,
                spikes_total,
                spike_times_ms,
                trace,
                trace_dt_ms,
            },
        )
}

pub fn synapse_snapshot() -> impl Strategy<Value = SynapseSnapshot> {
    (text(), text(), f64s(), any::<bool>()).prop_map(|(pre, post, weight, plastic)| {
        SynapseSnapshot {
            pre,
            post,
            weight,
            plastic,
        }
    })
}

pub fn brain_snapshot() -> impl Strategy<Value = BrainSnapshot> {
    (
        option::of(any::<u64>()),
        vec(text(), 0..3),
        vec(f64s(), 0..3),
        vec(neuron_snapshot(), 0..3),
        vec(synapse_snapshot(), 0..3),
    )
        .prop_map(|(tick, colours, bias, neurons, synapses)| BrainSnapshot {
            tick,
            colours,
            bias,
            neurons,
            synapses,
        })
}

pub fn world_snapshot() -> impl Strategy<Value = WorldSnapshot> {
    let pose = (text(), vec(f32s(), 5)).prop_map(|(id, v)| RobotPose {
        id,
        x: v[0],
        y: v[1],
        heading: v[2],
        left: v[3],
        right: v[4],
    });
    let target = (text(), vec(f32s(), 3), any::<bool>(), any::<usize>()).prop_map(
        |(colour, v, active, chain_index)| TargetState {
            colour,
            x: v[0],
            y: v[1],
            radius: v[2],
            active,
            chain_index,
        },
    );
    (
        any::<u64>(),
        any::<u32>(),
        any::<usize>(),
        text(),
        vec(pose, 0..3),
        vec(target, 0..3),
    )
        .prop_map(
            |(tick, rewards, chain_position, active_colour, robots, targets)| WorldSnapshot {
                tick,
                rewards,
                chain_position,
                active_colour,
                robots,
                targets,
            },
        )
}

pub fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        (any::<u64>(), text(), text(), any::<usize>()).prop_map(
            |(tick, robot, colour, chain_index)| Event::TargetReached {
                tick,
                robot,
                colour,
                chain_index
            }
        ),
        (any::<u64>(), text(), any::<usize>()).prop_map(|(tick, colour, chain_index)| {
            Event::TargetActivated {
                tick,
                colour,
                chain_index,
            }
        }),
        (any::<u64>(), any::<u32>(), any::<u64>()).prop_map(|(tick, index, cycle_ticks)| {
            Event::Reward {
                tick,
                index,
                cycle_ticks,
            }
        }),
        (any::<u64>(), f32s(), vec(text(), 0..3)).prop_map(|(tick, value, robots)| Event::Signal {
            tick,
            value,
            robots
        }),
        (
            any::<u64>(),
            text(),
            text(),
            any::<u32>(),
            f64s(),
            any::<bool>()
        )
            .prop_map(|(tick, robot, colour, reward_index, bias, below)| {
                Event::BiasCrossed {
                    tick,
                    robot,
                    colour,
                    reward_index,
                    bias,
                    below,
                }
            }),
        (any::<u64>(), text(), text()).prop_map(|(tick, robot, brain)| Event::BrainAttached {
            tick,
            robot,
            brain
        }),
        (any::<u64>(), text(), text()).prop_map(|(tick, robot, brain)| Event::BrainDetached {
            tick,
            robot,
            brain
        }),
        (any::<u64>(), text(), text(), text()).prop_map(|(tick, robot, brain, previous)| {
            Event::BrainReplaced {
                tick,
                robot,
                brain,
                previous,
            }
        }),
    ]
}

pub fn run_summary() -> impl Strategy<Value = RunSummary> {
    let robot = (
        text(),
        vec(text(), 0..3),
        btree_map(id(), f64s(), 0..3),
        btree_map(id(), any::<u32>(), 0..3),
        btree_map(id(), any::<u32>(), 0..3),
    )
        .prop_map(
            |(id, active_colours, bias, inactivated_at, targets_reached)| RobotSummary {
                id,
                active_colours,
                bias,
                inactivated_at,
                targets_reached,
            },
        );
    let cycles = (
        any::<u32>(),
        option::of(f64s()),
        option::of(f64s()),
        vec(any::<u64>(), 0..4),
        vec(any::<u64>(), 0..4),
        1..=4u64,
    )
        .prop_map(
            |(completed, first5_mean, last5_mean, lengths, phase, lengths_every)| CycleStats {
                completed,
                first5_mean,
                last5_mean,
                search: phase.clone(),
                travel: phase.iter().rev().copied().collect(),
                avoid: phase,
                lengths,
                lengths_every,
            },
        );
    (
        (text(), any::<u64>(), any::<u32>(), any::<u64>()),
        (
            any::<bool>(),
            option::of(any::<u32>()),
            option::of(any::<u32>()),
            text(),
        ),
        (any::<bool>(), vec(text(), 0..2)),
        (vec(robot, 0..3), vec(any::<u32>(), 0..3), any::<bool>()),
        cycles,
    )
        .prop_map(
            |(
                (preset, seed, rewards, ticks),
                (
                    division_of_labour,
                    division_of_labour_first_at,
                    division_of_labour_held_from,
                    state_hash,
                ),
                (state_hash_complete, state_hash_missing),
                (robots, split, split_even),
                cycles,
            )| RunSummary {
                preset,
                seed,
                rewards,
                ticks,
                division_of_labour,
                division_of_labour_first_at,
                division_of_labour_held_from,
                state_hash,
                state_hash_complete,
                state_hash_missing,
                split,
                split_even,
                robots,
                cycles,
            },
        )
}
