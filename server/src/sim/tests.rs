//! Behaviour of the arena: drive, walls, sensors, chain, reward and determinism.
//!
//! *Why one file* (past 700 lines): the arena's behaviour tests share one set of builders (a
//! two-target config, commands, runs, poses, snapshot bits); split, each file would repeat them.

use super::*;
use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};
use swarmstep_proto::PROTOCOL_VERSION;

/// A 3 m × 2 m arena with blue and red targets and the given robots `(x, y, heading)`.
fn config(robots: &[(f32, f32, f32)], blue: (f32, f32), red: (f32, f32)) -> ScenarioConfig {
    let robots: Vec<String> = robots
        .iter()
        .enumerate()
        .map(|(i, (x, y, h))| {
            format!(
                r#"{{"id": "r{}", "x": {x}, "y": {y}, "heading": {h}}}"#,
                i + 1
            )
        })
        .collect();
    let json = format!(
        r#"{{
            "name": "test",
            "targets": [
                {{"colour": "blue", "x": {}, "y": {}}},
                {{"colour": "red", "x": {}, "y": {}}}
            ],
            "chain": ["blue", "red"],
            "robots": [{}]
        }}"#,
        blue.0,
        blue.1,
        red.0,
        red.1,
        robots.join(",")
    );
    serde_json::from_str(&json).expect("test config parses")
}

fn world(c: &ScenarioConfig) -> World {
    World::new(c).expect("test config is valid")
}

fn commands(w: &World, wheels: &[(f32, f32)]) -> Vec<MotorCommand> {
    w.robot_ids()
        .iter()
        .zip(wheels)
        .map(|(id, (l, r))| MotorCommand {
            protocol_version: PROTOCOL_VERSION,
            tick: w.tick(),
            robot: id.clone(),
            epoch: 0,
            left: *l,
            right: *r,
            bias: None,
        })
        .collect()
}

/// Advance `ticks` robot steps with constant wheel speeds; returns the events.
fn run(w: &mut World, wheels: &[(f32, f32)], ticks: u64) -> Vec<Event> {
    let mut events = Vec::new();
    for _ in 0..ticks {
        let cmds = commands(w, wheels);
        w.advance(&cmds, &mut events).expect("valid commands");
    }
    events
}

fn pose(w: &World, i: usize) -> RobotPose {
    w.snapshot().robots[i].clone()
}

/// Wheel speeds for `robots` robots from a fixed integer sequence (an LCG, not randomness in the
/// sim), uniform over [−0.3, 0.4) m/s.
fn lcg_wheels(state: &mut u64, robots: usize) -> Vec<(f32, f32)> {
    (0..robots)
        .map(|_| {
            *state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let a = ((*state >> 40) % 700) as f32 / 1000.0 - 0.3;
            let b = ((*state >> 20) % 700) as f32 / 1000.0 - 0.3;
            (a, b)
        })
        .collect()
}

const FAR_BLUE: (f32, f32) = (2.7, 1.7);
const FAR_RED: (f32, f32) = (2.7, 0.3);

#[test]
fn right_wheel_faster_turns_left() {
    let mut w = world(&config(&[(1.5, 1.0, 0.0)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(0.05, 0.15)], 1);
    let p = pose(&w, 0);
    // ω = (0.15 − 0.05) / 0.18 rad/s for 1 s.
    assert!(
        (p.heading - 0.1 / 0.18).abs() < 1e-3,
        "heading {}",
        p.heading
    );
    assert!(
        p.y > 1.0,
        "turning left from heading 0 moves towards +y, got y {}",
        p.y
    );
}

#[test]
fn straight_drive_covers_speed_times_time() {
    let mut w = world(&config(&[(0.5, 1.0, 0.0)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(0.3, 0.3)], 2);
    let p = pose(&w, 0);
    assert!((p.x - 1.1).abs() < 1e-3, "x {}", p.x);
    assert!((p.y - 1.0).abs() < 1e-4, "y {}", p.y);
    // Commands above top speed are clamped.
    let mut w = world(&config(&[(0.5, 1.0, 0.0)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(5.0, 5.0)], 2);
    assert!((pose(&w, 0).x - 1.1).abs() < 1e-3);
    assert_eq!(pose(&w, 0).left, 0.3);
}

#[test]
fn wall_stops_a_robot_head_on() {
    let mut w = world(&config(&[(1.5, 0.4, -FRAC_PI_2)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(0.3, 0.3)], 3);
    let before = pose(&w, 0);
    run(&mut w, &[(0.3, 0.3)], 1);
    let after = pose(&w, 0);
    assert!(
        after.y > 0.1 - 0.005,
        "robot went into the wall: y {}",
        after.y
    );
    assert!(
        (after.y - before.y).abs() < 1e-3,
        "robot keeps moving: {} → {}",
        before.y,
        after.y
    );
    assert!((after.x - 1.5).abs() < 1e-3, "robot slid: x {}", after.x);
    assert!(
        (after.heading + FRAC_PI_2).abs() < 1e-3,
        "robot spun: {}",
        after.heading
    );
    assert_eq!(
        w.sense()[0].contact,
        [true, true],
        "head-on contact sets both"
    );
}

#[test]
fn wall_on_the_right_is_a_right_contact() {
    // Heading down-right towards the bottom wall: it meets the robot's right side.
    let mut w = world(&config(&[(1.5, 0.3, -FRAC_PI_4)], FAR_BLUE, FAR_RED));
    assert_eq!(w.sense()[0].contact, [false, false]);
    run(&mut w, &[(0.3, 0.3)], 2);
    let p = pose(&w, 0);
    assert!(p.y > 0.1 - 0.005 && p.y < 0.11, "y {}", p.y);
    assert!(
        (p.heading + FRAC_PI_4).abs() < 1e-3,
        "robot spun: {}",
        p.heading
    );
    assert_eq!(w.sense()[0].contact, [false, true]);
    // Driving away clears it once a whole tick passes without touching (the first backing-off
    // substep still touches).
    run(&mut w, &[(-0.3, -0.3)], 2);
    assert_eq!(w.sense()[0].contact, [false, false]);
}

#[test]
fn robots_pushing_head_on_stop_without_spinning() {
    let mut w = world(&config(
        &[(1.0, 1.0, 0.0), (1.6, 1.0, std::f32::consts::PI)],
        FAR_BLUE,
        FAR_RED,
    ));
    run(&mut w, &[(0.3, 0.3), (0.3, 0.3)], 3);
    let before = w.snapshot();
    run(&mut w, &[(0.3, 0.3), (0.3, 0.3)], 5);
    let after = w.snapshot();
    let (a, b) = (&after.robots[0], &after.robots[1]);
    assert!(
        b.x - a.x > 0.2 - 0.005,
        "bodies interpenetrate: {} {}",
        a.x,
        b.x
    );
    for (p, q) in before.robots.iter().zip(&after.robots) {
        assert!(
            (p.x - q.x).abs() < 1e-3 && (p.y - q.y).abs() < 1e-3,
            "still moving: {p:?} {q:?}"
        );
        assert!(
            (p.heading - q.heading).abs() < 1e-3,
            "spinning: {p:?} {q:?}"
        );
    }
    for f in w.sense() {
        assert_eq!(f.contact, [true, true], "{}", f.robot);
        // The side rays leave at ±0.5 rad and meet the other ball just ahead.
        assert!(
            f.distance[0] > 0.8 && (f.distance[0] - f.distance[1]).abs() < 1e-4,
            "{f:?}"
        );
    }
}

#[test]
fn an_obstacle_stops_a_robot() {
    let mut c = config(&[(0.5, 1.0, 0.0)], FAR_BLUE, FAR_RED);
    c.obstacles.push(swarmstep_proto::config::Obstacle {
        x: 1.0,
        y: 1.0,
        width: 0.05,
        height: 0.6,
        angle: 0.0,
    });
    let mut w = world(&c);
    run(&mut w, &[(0.3, 0.3)], 10);
    let p = pose(&w, 0);
    assert!(p.x < 1.0 - 0.025 - 0.1 + 0.005, "went through: x {}", p.x);
    assert!((p.y - 1.0).abs() < 1e-3 && p.heading.abs() < 1e-3, "{p:?}");
}

#[test]
fn distance_ray_sees_wall_ahead_left_before_any_step() {
    let w = world(&config(&[(1.5, 1.85, 0.0)], FAR_BLUE, FAR_RED));
    let f = &w.sense()[0];
    // Left ray at +0.5 rad from the body surface to the top wall (y = 2).
    let origin_y = 1.85 + 0.1 * libm::sinf(0.5);
    let expected = 1.0 - (2.0 - origin_y) / libm::sinf(0.5) / 0.25;
    assert!(
        (f.distance[0] - expected).abs() < 1e-3,
        "{:?} vs {expected}",
        f.distance
    );
    assert_eq!(f.distance[1], 0.0);
    assert_eq!(f.tick, 0);
    assert_eq!(f.protocol_version, PROTOCOL_VERSION);
    assert!(f.signals.is_empty());
}

fn vision(w: &World, robot: usize, colour: usize) -> [f32; 3] {
    w.sense()[robot].colours[colour].vision
}

#[test]
fn target_straight_ahead_fills_the_centre_sector() {
    let w = world(&config(&[(0.5, 1.0, 0.0)], (1.0, 1.0), FAR_RED));
    let v = vision(&w, 0, 0);
    assert_eq!(v[1], 1.0, "{v:?}");
    assert_eq!(v[0], v[2], "symmetric: {v:?}");
    assert!(v[0] < 0.2, "{v:?}");
    assert_eq!(vision(&w, 0, 1), [0.0; 3], "red is inactive");
    let f = &w.sense()[0];
    assert_eq!(f.colours[0].colour, "blue");
    assert_eq!(f.colours[1].colour, "red");
}

#[test]
fn target_to_the_left_fills_the_left_sector() {
    // 0.8 m from the camera, 0.5 rad counter-clockwise of the heading.
    let target = (0.6 + 0.8 * libm::cosf(0.5), 1.0 + 0.8 * libm::sinf(0.5));
    let w = world(&config(&[(0.5, 1.0, 0.0)], target, FAR_RED));
    let v = vision(&w, 0, 0);
    assert!(v[0] > 0.3, "{v:?}");
    assert_eq!([v[1], v[2]], [0.0, 0.0], "{v:?}");
}

#[test]
fn an_obstacle_in_between_blocks_the_view() {
    let mut c = config(&[(0.5, 1.0, 0.0)], (1.5, 1.0), FAR_RED);
    assert!(vision(&world(&c), 0, 0)[1] > 0.0);
    c.obstacles.push(swarmstep_proto::config::Obstacle {
        x: 1.0,
        y: 1.0,
        width: 0.1,
        height: 0.6,
        angle: 0.0,
    });
    assert_eq!(vision(&world(&c), 0, 0), [0.0; 3]);
}

#[test]
fn a_robot_in_between_blocks_the_view() {
    let c = config(
        &[(0.5, 1.0, 0.0), (1.0, 1.0, FRAC_PI_2)],
        (1.5, 1.0),
        FAR_RED,
    );
    let w = world(&c);
    assert_eq!(vision(&w, 0, 0), [0.0; 3]);
    // Without the other robot the same view is clear.
    let c = config(&[(0.5, 1.0, 0.0)], (1.5, 1.0), FAR_RED);
    assert!(vision(&world(&c), 0, 0)[1] > 0.0);
}

#[test]
fn an_inactive_target_is_invisible() {
    // Red straight ahead, but blue (behind the robot) is the active one.
    let w = world(&config(&[(0.5, 1.0, 0.0)], (0.3, 0.3), (1.5, 1.0)));
    for colour in 0..2 {
        assert_eq!(vision(&w, 0, colour), [0.0; 3]);
    }
}

#[test]
fn reaching_the_active_target_activates_the_next() {
    // The robot's right target sensor (y = 1.00) enters the blue disc before the left (1.10).
    let mut w = world(&config(&[(0.5, 1.05, 0.0)], (1.1, 1.0), FAR_RED));
    let events = run(&mut w, &[(0.3, 0.3)], 1);
    assert!(events.is_empty(), "{events:?}");
    let events = run(&mut w, &[(0.3, 0.3)], 1);
    assert_eq!(
        events,
        vec![
            Event::TargetReached {
                tick: 1,
                robot: "r1".into(),
                colour: "blue".into(),
                chain_index: 0
            },
            Event::TargetActivated {
                tick: 1,
                colour: "red".into(),
                chain_index: 1
            },
        ]
    );
    let f = &w.sense()[0];
    assert_eq!(f.colours[0].touch, [false, true]);
    assert_eq!(f.colours[1].touch, [false, false]);
    assert_eq!(f.colours[0].vision, [0.0; 3], "blue is gone");
    assert_eq!(w.snapshot().active_colour, "red");
    assert_eq!(w.chain_position(), 1);
    // The touch lasts one frame.
    run(&mut w, &[(0.0, 0.0)], 1);
    assert_eq!(w.sense()[0].colours[0].touch, [false, false]);
}

#[test]
fn completing_the_chain_rewards_and_resets() {
    let mut w = world(&config(&[(0.5, 1.0, 0.0)], (1.1, 1.0), (1.6, 1.0)));
    let events = run(&mut w, &[(0.3, 0.3)], 4);
    assert_eq!(
        events,
        vec![
            Event::TargetReached {
                tick: 1,
                robot: "r1".into(),
                colour: "blue".into(),
                chain_index: 0
            },
            Event::TargetActivated {
                tick: 1,
                colour: "red".into(),
                chain_index: 1
            },
            Event::TargetReached {
                tick: 3,
                robot: "r1".into(),
                colour: "red".into(),
                chain_index: 1
            },
            Event::Reward {
                tick: 3,
                index: 1,
                cycle_ticks: 4
            },
            Event::TargetActivated {
                tick: 3,
                colour: "blue".into(),
                chain_index: 0
            },
        ]
    );
    assert_eq!(w.rewards(), 1);
    assert_eq!(w.cycle_start_tick(), 4);
    assert_eq!(w.chain_position(), 0);
    let s = w.snapshot();
    assert_eq!(s.active_colour, "blue");
    assert!(s.targets[0].active && !s.targets[1].active);
    // Robots are not moved on reset.
    assert!((s.robots[0].x - 1.7).abs() < 1e-3);
    assert_eq!(w.sense()[0].colours[1].touch, [true, true]);
}

#[test]
fn a_tie_goes_to_the_lower_robot_index() {
    // Mirror images about the target's centre line: both enter in the same substep.
    let tie = |x2: f32| {
        let mut c = config(&[(0.5, 0.8, 0.0), (x2, 1.2, 0.0)], (1.1, 1.0), FAR_RED);
        c.targets[0].radius = 0.3;
        let mut w = world(&c);
        run(&mut w, &[(0.3, 0.3), (0.3, 0.3)], 3)
    };
    let winner = |events: &[Event]| match events.first() {
        Some(Event::TargetReached { robot, .. }) => robot.clone(),
        other => panic!("expected a reach, got {other:?}"),
    };
    assert_eq!(winner(&tie(0.5)), "r1");
    // The tie is real: a head start of 1 cm makes r2 the winner.
    assert_eq!(winner(&tie(0.51)), "r2");
}

#[test]
fn bad_commands_are_refused_and_nan_is_zero() {
    let mut w = world(&config(
        &[(0.5, 1.0, 0.0), (0.5, 1.5, 0.0)],
        FAR_BLUE,
        FAR_RED,
    ));
    let mut events = Vec::new();
    let one = commands(&w, &[(0.1, 0.1)]);
    assert_eq!(
        w.advance(&one, &mut events),
        Err(SimError::CommandCount {
            expected: 2,
            got: 1
        })
    );
    let mut swapped = commands(&w, &[(0.1, 0.1), (0.1, 0.1)]);
    swapped.swap(0, 1);
    assert!(matches!(
        w.advance(&swapped, &mut events),
        Err(SimError::CommandOrder { index: 0, .. })
    ));
    assert_eq!(w.tick(), 0, "refused commands change nothing");

    let nan = commands(&w, &[(f32::NAN, 0.2), (0.1, 0.1)]);
    let e = w.advance(&nan, &mut events).expect_err("NaN is reported");
    assert!(e.applied());
    assert_eq!(
        e,
        SimError::NanCommand {
            tick: 0,
            robots: vec!["r1".into()]
        }
    );
    assert_eq!(w.tick(), 1);
    assert_eq!((pose(&w, 0).left, pose(&w, 0).right), (0.0, 0.2));
}

fn snapshot_bits(s: &WorldSnapshot) -> Vec<u32> {
    s.robots
        .iter()
        .flat_map(|r| [r.x, r.y, r.heading, r.left, r.right])
        .chain(s.targets.iter().flat_map(|t| [t.x, t.y, t.radius]))
        .map(f32::to_bits)
        .collect()
}

#[test]
fn same_commands_same_bits() {
    // Two robots that meet each other and the walls, under a varied command sequence.
    let c = config(
        &[(0.5, 1.0, 0.0), (1.5, 1.0, 3.0), (2.5, 0.5, 1.0)],
        (1.0, 1.6),
        (2.0, 0.4),
    );
    let drive = |w: &mut World| {
        let mut state: u64 = 42;
        let mut events = Vec::new();
        for _ in 0..150 {
            let wheels = lcg_wheels(&mut state, 3);
            let cmds = commands(w, &wheels);
            w.advance(&cmds, &mut events).expect("valid commands");
        }
        events
    };
    let (mut a, mut b) = (world(&c), world(&c));
    let (ea, eb) = (drive(&mut a), drive(&mut b));
    assert_eq!(ea, eb);
    let hash = |w: &World| {
        let mut h = StateHasher::new();
        w.hash_state(&mut h);
        h.finish()
    };
    assert_eq!(hash(&a), hash(&b));
    assert_eq!(snapshot_bits(&a.snapshot()), snapshot_bits(&b.snapshot()));
    assert_eq!(a.snapshot(), b.snapshot());
    assert_eq!(a.sense(), b.sense());
    // And the hash does see motion.
    let fresh = world(&c);
    assert_ne!(hash(&a), hash(&fresh));
}

#[test]
fn a_vision_steered_robot_completes_paper_chains() {
    // Steering towards the fuller side sector closes the loop on the camera's sign convention
    // (left = counter-clockwise) and on the chain in a real preset.
    let c = crate::presets::get("paper-sim1").expect("preset exists");
    let mut w = world(&c);
    let mut events = Vec::new();
    for _ in 0..400 {
        let wheels: Vec<(f32, f32)> = w
            .sense()
            .iter()
            .map(|f| {
                let v = f.colours.iter().fold([0.0f32; 3], |a, c| {
                    [a[0] + c.vision[0], a[1] + c.vision[1], a[2] + c.vision[2]]
                });
                if v == [0.0; 3] {
                    (-0.1, 0.1) // search: turn left on the spot
                } else {
                    let turn = 0.15 * (v[0] - v[2]);
                    (0.15 - turn, 0.15 + turn)
                }
            })
            .collect();
        let cmds = commands(&w, &wheels);
        w.advance(&cmds, &mut events).expect("valid commands");
    }
    let cycles: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            Event::Reward { cycle_ticks, .. } => Some(*cycle_ticks),
            _ => None,
        })
        .collect();
    assert!(cycles.len() >= 3, "chains completed: {cycles:?}");
    assert_eq!(cycles.iter().sum::<u64>(), w.cycle_start_tick());
}

/// A world whose robots rapier moves whatever their surroundings (the reference the closed form
/// is checked against).
fn all_in_rapier(c: &ScenarioConfig) -> World {
    let mut w = world(c);
    w.all_in_rapier = true;
    w
}

#[test]
fn a_sensor_crossing_a_disc_between_two_substeps_reaches_it() {
    // At top speed a sensor moves 1.5 cm per substep (20 per tick). The left sensor (5 cm
    // left of the heading line) passes 10 µm inside the lower edge of a disc of radius 0.15
    // (the right one 5 cm below, outside): its chord through the disc is 3.5 mm long and lies
    // between two substep ends, at 1.497 and 1.512 m. Sampling the sensors at the ends of
    // substeps never sees it inside; the swept test does.
    let mut c = config(&[(1.117, 0.8 + 1e-5, 0.0)], (1.5, 1.0), FAR_RED);
    c.targets[0].radius = 0.15;
    let mut w = world(&c);
    let events = run(&mut w, &[(0.3, 0.3)], 3);
    assert_eq!(
        events.first(),
        Some(&Event::TargetReached {
            tick: 1,
            robot: "r1".into(),
            colour: "blue".into(),
            chain_index: 0
        }),
        "{events:?}"
    );
    // It entered with its left sensor only.
    let mut w = world(&c);
    run(&mut w, &[(0.3, 0.3)], 2);
    assert_eq!(w.sense()[0].colours[0].touch, [true, false]);
}

#[test]
fn a_robot_that_touches_nothing_moves_without_rapier() {
    // In the middle of the arena, turning: the closed form alone.
    let mut w = world(&config(&[(1.5, 1.0, 0.0)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(0.1, 0.3)], 3);
    assert_eq!(w.physics_steps(), 0);
    // Driving into a wall: rapier from the substep by which it may touch it, then every
    // substep while it presses against it.
    let mut w = world(&config(&[(1.5, 0.5, -FRAC_PI_2)], FAR_BLUE, FAR_RED));
    run(&mut w, &[(0.3, 0.3)], 1);
    assert_eq!(w.physics_steps(), 0, "0.4 m from the wall: free for a tick");
    run(&mut w, &[(0.3, 0.3)], 1);
    // 0.2 m from the wall's face, 0.094 m of clearance at 0.3 m/s: free until t = 0.31 s, so
    // for 6 of the 20 substeps.
    assert_eq!(w.physics_steps(), 20 - 6);
    assert_eq!(w.sense()[0].contact, [true, true]);
    run(&mut w, &[(0.3, 0.3)], 1);
    assert_eq!(w.physics_steps(), 20 - 6 + 20);
    // Two robots passing each other closely: both to rapier.
    let mut w = world(&config(
        &[(1.2, 1.0, 0.0), (1.8, 1.15, std::f32::consts::PI)],
        FAR_BLUE,
        FAR_RED,
    ));
    run(&mut w, &[(0.3, 0.3), (0.3, 0.3)], 1);
    assert_eq!(w.physics_steps(), 20);
}

#[test]
fn the_closed_form_follows_rapiers_arc() {
    // Robots in open space under a varied drive: the closed form and rapier (driven with the
    // chord of the arc over each substep) end at the same poses to within rapier's linearised
    // rotation.
    let c = config(&[(0.8, 0.7, 0.4), (2.2, 1.3, -2.0)], FAR_BLUE, FAR_RED);
    let (mut free, mut reference) = (world(&c), all_in_rapier(&c));
    let drives = [
        (0.1, 0.3),
        (0.3, 0.28),
        (-0.2, 0.1),
        (0.25, -0.05),
        (0.0, 0.0),
    ];
    for (t, d) in drives.iter().enumerate() {
        let wheels = [*d, (d.1, d.0)];
        run(&mut free, &wheels, 1);
        run(&mut reference, &wheels, 1);
        for (a, b) in free
            .snapshot()
            .robots
            .iter()
            .zip(&reference.snapshot().robots)
        {
            let dist = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt();
            assert!(dist < 2e-4, "tick {t}: {a:?} {b:?}");
            assert!(
                (a.heading - b.heading).abs() < 2e-4,
                "tick {t}: {a:?} {b:?}"
            );
        }
    }
    assert_eq!(free.physics_steps(), 0);
    assert_eq!(reference.physics_steps(), 5 * 20);
}

#[test]
fn a_crowd_never_leaves_the_bounds_the_closed_form_relies_on() {
    // Twenty robots and two boxes in the paper's arena, driven hard: robots rapier moves never
    // end a substep beyond `group_reach` of their start, and nobody ends inside a wall or
    // another robot by more than rapier's allowed error.
    let starts: Vec<(f32, f32, f32)> = (0..20)
        .map(|i| {
            let (col, row) = (i % 5, i / 5);
            (
                0.3 + 0.6 * col as f32,
                0.25 + 0.5 * row as f32,
                i as f32 * 1.3,
            )
        })
        .collect();
    let mut c = config(&starts, FAR_BLUE, FAR_RED);
    for (x, y) in [(1.2, 1.0), (2.4, 1.0)] {
        c.obstacles.push(swarmstep_proto::config::Obstacle {
            x,
            y,
            width: 0.08,
            height: 0.3,
            angle: 0.6,
        });
    }
    let mut w = world(&c);
    let mut state: u64 = 7;
    for tick in 0..300 {
        let wheels = lcg_wheels(&mut state, 20);
        run(&mut w, &wheels, 1);
        assert_eq!(w.escapes, 0, "tick {tick}");
        let s = w.snapshot();
        for (i, a) in s.robots.iter().enumerate() {
            assert!(
                a.x > 0.1 - 0.006 && a.x < 2.9 + 0.006 && a.y > 0.1 - 0.006 && a.y < 1.9 + 0.006,
                "tick {tick}: {a:?} in a wall"
            );
            for b in &s.robots[i + 1..] {
                let d = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt();
                assert!(d > 0.2 - 0.012, "tick {tick}: {a:?} and {b:?} overlap");
            }
        }
    }
    // Not a vacuous check: some robots were in contact all along.
    assert!(w.physics_steps() > 100 * 20, "{}", w.physics_steps());
}

/// The arena's bits, pinned: three robots that meet each other, the walls and a turned box
/// under a fixed drive. The same bits on every machine is the claim (IEEE arithmetic, `libm`
/// trig, rapier's enhanced determinism, fixed order); a change of the integration rule changes
/// this digest on purpose, and says so in its commit.
#[test]
fn the_arena_digest_is_pinned() {
    let mut c = config(
        &[(0.5, 1.0, 0.0), (1.5, 1.0, 3.0), (2.5, 0.5, 1.0)],
        (1.0, 1.6),
        (2.0, 0.4),
    );
    c.obstacles.push(swarmstep_proto::config::Obstacle {
        x: 1.6,
        y: 1.5,
        width: 0.1,
        height: 0.5,
        angle: 0.4,
    });
    let mut w = world(&c);
    let mut state: u64 = 42;
    let mut events = Vec::new();
    for _ in 0..200 {
        let wheels = lcg_wheels(&mut state, 3);
        let cmds = commands(&w, &wheels);
        w.advance(&cmds, &mut events).expect("valid commands");
    }
    let mut h = StateHasher::new();
    w.hash_state(&mut h);
    for f in w.sense() {
        for x in f
            .distance
            .iter()
            .chain(f.colours.iter().flat_map(|c| c.vision.iter()))
        {
            h.f32(*x);
        }
    }
    h.u64(events.len() as u64);
    h.u64(w.physics_steps());
    assert!(
        w.physics_steps() > 0 && w.rewards() > 0,
        "not a vacuous run"
    );
    assert_eq!(
        h.finish(),
        "926fa40eeac07ad4f0ec56506274c252ca3d2bb729e02bb9554ec416aa3734bf",
        "the arena's bits changed"
    );
}
