//! Property tests of config validation, from the paper's Simulation 1 preset: random changes that
//! break one physical rule are refused with an error naming the field changed, random changes
//! that keep every rule are accepted. Values are refused, never clamped: a refused config is
//! never silently repaired.

use proptest::prelude::*;
use proptest::sample::Index;
use std::f32::consts::{PI, TAU};
use swarmstep_proto::config::{BrainHost, Obstacle};
use swarmstep_proto::decode::{self, DecodeError};
use swarmstep_proto::validate::{MAX_LENGTH, MAX_OBSTACLES, MAX_ROBOTS, MAX_TARGETS};
use swarmstep_proto::{ScenarioConfig, validate};

/// The shipped preset itself, so the base cannot drift from what the server runs.
const PAPER: &str = include_str!("../../server/presets/paper-sim1.json");

fn base() -> ScenarioConfig {
    serde_json::from_str(PAPER).expect("the preset parses")
}

/// A change that breaks one rule, and the field its error must name.
#[derive(Debug, Clone)]
enum Break {
    /// A size, length or duration set to zero or below.
    NotPositive(usize, f32),
    /// Any float of the config set to NaN or ±∞.
    NonFinite(usize, f32),
    /// A length beyond what the simulation resolves.
    TooLong(usize, f32),
    /// A target disc sticking out of the arena: (target, along y?, towards the far wall?, by).
    TargetOutside(Index, bool, bool, f32),
    /// A robot's body crossing a wall.
    RobotInWall(Index, bool, bool, f32),
    /// Robot 1 placed at (angle, distance) from robot 0, closer than two radii.
    RobotsOverlap(f32, f32),
    /// An obstacle over a robot's start pose, clear of the targets.
    ObstacleOnRobot(Index, f32),
    /// An obstacle over a target's centre.
    ObstacleOnTarget(Index, f32),
    /// An obstacle centred outside the arena.
    ObstacleOutside(f32),
    EmptyChain,
    OneColourChain,
    DuplicateRobotId,
    DuplicateColour(Index, Index),
    BadRobotId(String),
    /// More robots, targets, chain entries or obstacles than a scenario may have.
    HugeCount(usize, usize),
    TooManyRays(u32),
    /// A physics substep that does not divide the robot step.
    UnevenSubstep(u32),
    /// A physics substep so long that a robot at top speed could tunnel.
    TunnellingSubstep(u32),
    UnknownBrainRobot(String),
    /// A brain parameter outside its range.
    BrainDt(f64),
}

/// The f32 fields of the preset (after defaults), by path.
fn floats(c: &mut ScenarioConfig) -> Vec<(String, &mut f32)> {
    let mut v: Vec<(String, &mut f32)> = vec![
        ("arena.width".into(), &mut c.arena.width),
        ("arena.height".into(), &mut c.arena.height),
        ("arena.wall_thickness".into(), &mut c.arena.wall_thickness),
        ("body.radius".into(), &mut c.body.radius),
        ("body.wheel_base".into(), &mut c.body.wheel_base),
        ("body.max_speed".into(), &mut c.body.max_speed),
        (
            "sensors.distance_angle".into(),
            &mut c.sensors.distance_angle,
        ),
        (
            "sensors.distance_range".into(),
            &mut c.sensors.distance_range,
        ),
        ("sensors.camera_fov".into(), &mut c.sensors.camera_fov),
        ("sensors.camera_range".into(), &mut c.sensors.camera_range),
        (
            "sensors.target_sensor_forward".into(),
            &mut c.sensors.target_sensor_forward,
        ),
        (
            "sensors.target_sensor_lateral".into(),
            &mut c.sensors.target_sensor_lateral,
        ),
        (
            "sensors.contact_margin".into(),
            &mut c.sensors.contact_margin,
        ),
        (
            "sensors.contact_head_on".into(),
            &mut c.sensors.contact_head_on,
        ),
        ("timing.step_seconds".into(), &mut c.timing.step_seconds),
        ("timing.physics_dt".into(), &mut c.timing.physics_dt),
    ];
    for (i, t) in c.targets.iter_mut().enumerate() {
        v.push((format!("targets[{i}].x"), &mut t.x));
        v.push((format!("targets[{i}].y"), &mut t.y));
        v.push((format!("targets[{i}].radius"), &mut t.radius));
    }
    for (i, r) in c.robots.iter_mut().enumerate() {
        v.push((format!("robots[{i}].x"), &mut r.x));
        v.push((format!("robots[{i}].y"), &mut r.y));
        v.push((format!("robots[{i}].heading"), &mut r.heading));
    }
    v
}

/// Fields that must be positive.
fn sizes(c: &mut ScenarioConfig) -> Vec<(String, &mut f32)> {
    let keep = |p: &str| {
        [
            "arena.width",
            "arena.height",
            "arena.wall_thickness",
            "body.radius",
            "body.wheel_base",
            "body.max_speed",
            "sensors.distance_range",
            "sensors.camera_fov",
            "sensors.camera_range",
            "timing.step_seconds",
            "timing.physics_dt",
        ]
        .contains(&p)
            || p.ends_with(".radius")
    };
    floats(c).into_iter().filter(|(p, _)| keep(p)).collect()
}

/// Lengths bounded by `MAX_LENGTH`, whose growth alone breaks no other rule first.
fn lengths(c: &mut ScenarioConfig) -> Vec<(String, &mut f32)> {
    let keep = [
        "arena.width",
        "arena.height",
        "arena.wall_thickness",
        "sensors.distance_range",
        "sensors.camera_range",
    ];
    floats(c)
        .into_iter()
        .filter(|(p, _)| keep.contains(&p.as_str()))
        .collect()
}

fn breaks() -> impl Strategy<Value = Break> {
    let neg = prop_oneof![Just(0.0f32), Just(-0.0f32), -1.0e30f32..0.0];
    let non_finite = prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY)];
    prop_oneof![
        (any::<usize>(), neg).prop_map(|(i, v)| Break::NotPositive(i, v)),
        (any::<usize>(), non_finite).prop_map(|(i, v)| Break::NonFinite(i, v)),
        (any::<usize>(), 1000.001f32..3.0e38).prop_map(|(i, v)| Break::TooLong(i, v)),
        (
            any::<Index>(),
            any::<bool>(),
            any::<bool>(),
            1.0e-3f32..100.0
        )
            .prop_map(|(i, y, far, d)| Break::TargetOutside(i, y, far, d)),
        (any::<Index>(), any::<bool>(), any::<bool>(), 0.0f32..0.0999)
            .prop_map(|(i, y, far, d)| Break::RobotInWall(i, y, far, d)),
        (-PI..PI, 0.0f32..0.199).prop_map(|(a, d)| Break::RobotsOverlap(a, d)),
        (any::<Index>(), 0.01f32..0.5).prop_map(|(i, s)| Break::ObstacleOnRobot(i, s)),
        (any::<Index>(), 0.01f32..0.5).prop_map(|(i, s)| Break::ObstacleOnTarget(i, s)),
        (3.0001f32..1.0e6).prop_map(Break::ObstacleOutside),
        Just(Break::EmptyChain),
        Just(Break::OneColourChain),
        Just(Break::DuplicateRobotId),
        (any::<Index>(), any::<Index>()).prop_map(|(i, j)| Break::DuplicateColour(i, j)),
        "[a-z]{0,3}[ /.*#é][a-z]{0,3}".prop_map(Break::BadRobotId),
        (0..4usize, 1..64usize).prop_map(|(k, extra)| Break::HugeCount(k, extra)),
        (1025u32..).prop_map(Break::TooManyRays),
        (12u32..5000).prop_map(Break::UnevenSubstep),
        (1u32..12).prop_map(Break::TunnellingSubstep),
        "[a-z]{1,8}".prop_map(|s| Break::UnknownBrainRobot(format!("x{s}"))),
        prop_oneof![1.0001f64..1.0e300, -1.0e300f64..=0.0].prop_map(Break::BrainDt),
    ]
}

/// Apply `b` to the preset; returns the field whose error is expected.
fn apply(c: &mut ScenarioConfig, b: &Break) -> String {
    let (w, h, r) = (c.arena.width, c.arena.height, c.body.radius);
    match b {
        Break::NotPositive(i, v) => {
            let mut f = sizes(c);
            let n = f.len();
            let (path, x) = &mut f[i % n];
            **x = *v;
            path.clone()
        }
        Break::NonFinite(i, v) => {
            let mut f = floats(c);
            let n = f.len();
            let (path, x) = &mut f[i % n];
            **x = *v;
            path.clone()
        }
        Break::TooLong(i, v) => {
            let mut f = lengths(c);
            let n = f.len();
            let (path, x) = &mut f[i % n];
            **x = *v;
            path.clone()
        }
        Break::TargetOutside(i, along_y, far, d) => {
            let i = i.index(c.targets.len());
            let t = &mut c.targets[i];
            let (v, size, k) = if *along_y {
                (&mut t.y, h, "y")
            } else {
                (&mut t.x, w, "x")
            };
            // The disc's edge passes the wall by `d`.
            *v = if *far {
                size - t.radius + d
            } else {
                t.radius - d
            };
            format!("targets[{i}].{k}")
        }
        Break::RobotInWall(i, along_y, far, d) => {
            let i = i.index(c.robots.len());
            let robot = &mut c.robots[i];
            let (v, size, k) = if *along_y {
                (&mut robot.y, h, "y")
            } else {
                (&mut robot.x, w, "x")
            };
            // The centre is closer to the wall than the radius.
            *v = if *far { size - d } else { *d };
            format!("robots[{i}].{k}")
        }
        Break::RobotsOverlap(a, d) => {
            let (x, y) = (c.robots[0].x, c.robots[0].y);
            c.robots[1].x = x + d * a.cos();
            c.robots[1].y = y + d * a.sin();
            "robots[1]".into()
        }
        Break::ObstacleOnRobot(i, s) => {
            let i = i.index(c.robots.len());
            let robot = &c.robots[i];
            c.obstacles.push(Obstacle {
                x: robot.x,
                y: robot.y,
                width: *s,
                height: *s,
                angle: 0.3,
            });
            format!("robots[{i}]")
        }
        Break::ObstacleOnTarget(i, s) => {
            let i = i.index(c.targets.len());
            let t = &c.targets[i];
            c.obstacles.push(Obstacle {
                x: t.x,
                y: t.y,
                width: *s,
                height: *s,
                angle: 1.1,
            });
            format!("targets[{i}]")
        }
        Break::ObstacleOutside(x) => {
            c.obstacles.push(Obstacle {
                x: *x,
                y: 1.0,
                width: 0.1,
                height: 0.1,
                angle: 0.0,
            });
            "obstacles[0].x".into()
        }
        Break::EmptyChain => {
            c.chain.clear();
            "chain".into()
        }
        Break::OneColourChain => {
            c.chain.truncate(1);
            "chain".into()
        }
        Break::DuplicateRobotId => {
            c.robots[1].id = c.robots[0].id.clone();
            "robots[1].id".into()
        }
        Break::DuplicateColour(i, j) => {
            let n = c.targets.len();
            let (i, j) = (i.index(n), j.index(n));
            let (i, j) = match (i.min(j), i.max(j)) {
                (0, 0) => (0, 1),
                (i, j) if i == j => (0, i),
                pair => pair,
            };
            c.targets[j].colour = c.targets[i].colour.clone();
            format!("targets[{j}].colour")
        }
        Break::BadRobotId(id) => {
            c.robots[0].id = id.clone();
            "robots[0].id".into()
        }
        Break::HugeCount(k, extra) => match k {
            0 => {
                let robot = c.robots[0].clone();
                c.robots.resize(MAX_ROBOTS + extra, robot);
                "robots".into()
            }
            1 => {
                let t = c.targets[0].clone();
                c.targets.resize(MAX_TARGETS + extra, t);
                "targets".into()
            }
            2 => {
                let colour = c.chain[0].clone();
                c.chain.resize(MAX_TARGETS + extra, colour);
                "chain".into()
            }
            _ => {
                let o = Obstacle {
                    x: 1.5,
                    y: 1.0,
                    width: 0.01,
                    height: 0.01,
                    angle: 0.0,
                };
                c.obstacles.resize(MAX_OBSTACLES + extra, o);
                "obstacles".into()
            }
        },
        Break::TooManyRays(n) => {
            c.sensors.camera_rays_per_sector = *n;
            "sensors.camera_rays_per_sector".into()
        }
        Break::UnevenSubstep(k) => {
            c.timing.physics_dt = 1.0 / (*k as f32 + 0.5);
            "timing.physics_dt".into()
        }
        Break::TunnellingSubstep(k) => {
            c.timing.physics_dt = 1.0 / *k as f32;
            "timing.physics_dt".into()
        }
        Break::UnknownBrainRobot(name) => {
            c.brains.insert(name.clone(), BrainHost::Remote);
            format!("brains.{name}")
        }
        Break::BrainDt(dt) => {
            c.brain.dt_ms = *dt;
            let _ = r;
            "brain.dt_ms".into()
        }
    }
}

/// A change that keeps every rule.
#[derive(Debug, Clone)]
enum Keep {
    Seed(u64),
    Text(String, String),
    Heading(Index, f32),
    MoveRobot(Index, f32, f32),
    MoveTarget(Index, f32, f32, f32),
    GrowArena(f32, f32),
    Sensors(f32, f32, u32, f32, f32),
    Substep(u32),
    Body(f32, f32),
    Remote(Index),
    Obstacle(f32, f32, f32, f32, f32),
}

fn keeps() -> impl Strategy<Value = Keep> {
    prop_oneof![
        any::<u64>().prop_map(Keep::Seed),
        ("[A-Za-z0-9 ,()é-]{0,40}[A-Za-z]", any::<String>()).prop_map(|(n, d)| Keep::Text(n, d)),
        (any::<Index>(), -TAU..=TAU).prop_map(|(i, a)| Keep::Heading(i, a)),
        (any::<Index>(), 0.0f32..=1.0, 0.0f32..=1.0).prop_map(|(i, x, y)| Keep::MoveRobot(i, x, y)),
        (any::<Index>(), 0.0f32..=1.0, 0.0f32..=1.0, 0.02f32..0.3)
            .prop_map(|(i, x, y, r)| Keep::MoveTarget(i, x, y, r)),
        (1.0f32..=MAX_LENGTH / 3.0, 1.0f32..=MAX_LENGTH / 2.0)
            .prop_map(|(a, b)| Keep::GrowArena(a, b)),
        (
            0.0f32..=PI,
            0.01f32..TAU - 0.01,
            1u32..=1024,
            0.0f32..0.099,
            0.0f32..=std::f32::consts::FRAC_PI_2
        )
            .prop_map(|(a, fov, rays, m, h)| Keep::Sensors(a, fov, rays, m, h)),
        (13u32..=2000).prop_map(Keep::Substep),
        (0.01f32..=0.2, 0.001f32..=0.3).prop_map(|(wb, v)| Keep::Body(wb, v)),
        any::<Index>().prop_map(Keep::Remote),
        (
            0.2f32..2.8,
            0.2f32..1.8,
            0.01f32..0.3,
            0.01f32..0.3,
            -PI..PI
        )
            .prop_map(|(x, y, w, h, a)| Keep::Obstacle(x, y, w, h, a)),
    ]
}

/// Apply `k`; `false`, changing nothing, if the draw happens to break a rule (an overlap).
fn keep(c: &mut ScenarioConfig, k: &Keep) -> bool {
    let (w, h, r) = (c.arena.width, c.arena.height, c.body.radius);
    match k {
        Keep::Seed(s) => c.seed = *s,
        Keep::Text(n, d) => {
            c.name = n.clone();
            c.description = d.clone();
        }
        Keep::Heading(i, a) => {
            let i = i.index(c.robots.len());
            c.robots[i].heading = *a;
        }
        Keep::MoveRobot(i, fx, fy) => {
            let i = i.index(c.robots.len());
            let (x, y) = (r + fx * (w - 2.0 * r), r + fy * (h - 2.0 * r));
            let clear = c.robots.iter().enumerate().all(|(j, o)| {
                j == i || (o.x - x).powi(2) + (o.y - y).powi(2) >= (2.0 * r + 1e-4).powi(2)
            });
            if !clear || !c.obstacles.is_empty() {
                return false;
            }
            c.robots[i].x = x;
            c.robots[i].y = y;
        }
        Keep::MoveTarget(i, fx, fy, tr) => {
            let i = i.index(c.targets.len());
            let (x, y) = (tr + fx * (w - 2.0 * tr), tr + fy * (h - 2.0 * tr));
            let clear = c.targets.iter().enumerate().all(|(j, o)| {
                j == i || (o.x - x).powi(2) + (o.y - y).powi(2) >= (tr + o.radius + 1e-4).powi(2)
            });
            if !clear
                || !c.obstacles.is_empty()
                || x - tr < 0.0
                || x + tr > w
                || y - tr < 0.0
                || y + tr > h
            {
                return false;
            }
            let t = &mut c.targets[i];
            (t.x, t.y, t.radius) = (x, y, *tr);
        }
        Keep::GrowArena(a, b) => {
            c.arena.width = (w * a).min(MAX_LENGTH);
            c.arena.height = (h * b).min(MAX_LENGTH);
        }
        Keep::Sensors(angle, fov, rays, margin, head_on) => {
            let s = &mut c.sensors;
            s.distance_angle = *angle;
            s.camera_fov = *fov;
            s.camera_rays_per_sector = *rays;
            s.contact_margin = *margin;
            s.contact_head_on = *head_on;
        }
        Keep::Substep(k) => c.timing.physics_dt = 1.0 / *k as f32,
        Keep::Body(wheel_base, max_speed) => {
            c.body.wheel_base = *wheel_base;
            c.body.max_speed = *max_speed;
        }
        Keep::Remote(i) => {
            let id = c.robots[i.index(c.robots.len())].id.clone();
            c.brains.insert(id, BrainHost::Remote);
        }
        Keep::Obstacle(x, y, ow, oh, a) => {
            let o = Obstacle {
                x: *x,
                y: *y,
                width: *ow,
                height: *oh,
                angle: *a,
            };
            // Clear of every robot (with room) and of every target's disc.
            let reach = (ow * ow + oh * oh).sqrt() / 2.0;
            let clear_of = |px: f32, py: f32, pr: f32| {
                (px - x).powi(2) + (py - y).powi(2) > (reach + pr + 1e-3).powi(2)
            };
            // Inside the arena, whole (rotated box's bounding extent, with room).
            let (s, co) = a.sin_cos();
            let hx = (co.abs() * ow + s.abs() * oh) / 2.0 + 1e-3;
            let hy = (s.abs() * ow + co.abs() * oh) / 2.0 + 1e-3;
            let inside = *x - hx >= 0.0 && *x + hx <= w && *y - hy >= 0.0 && *y + hy <= h;
            if !inside
                || !c.robots.iter().all(|q| clear_of(q.x, q.y, r))
                || !c.targets.iter().all(|t| clear_of(t.x, t.y, 0.0))
            {
                return false;
            }
            c.obstacles.push(o);
        }
    }
    true
}

#[test]
fn the_preset_is_valid() {
    assert_eq!(validate(&base()), Ok(()));
}

proptest! {
    #[test]
    fn one_broken_rule_is_refused_naming_its_field(b in breaks()) {
        let mut c = base();
        let field = apply(&mut c, &b);
        let before = format!("{c:?}");
        match validate(&c) {
            Ok(()) => prop_assert!(false, "{:?} was accepted", b),
            Err(e) => {
                prop_assert_eq!(&e.field, &field, "{:?}: {}", b, e.message);
                prop_assert!(!e.message.is_empty());
            }
        }
        // Refused, not repaired: validation never changes the config (compared as text, NaN
        // being unequal to itself).
        prop_assert_eq!(format!("{c:?}"), before);
    }

    #[test]
    fn changes_that_keep_every_rule_are_accepted(ks in proptest::collection::vec(keeps(), 1..5)) {
        let mut c = base();
        // A draw that would overlap something is left out (`keep` changes nothing then).
        let applied = ks.iter().filter(|k| keep(&mut c, k)).count();
        prop_assume!(applied > 0);
        prop_assert_eq!(validate(&c), Ok(()), "{:?}", ks);
        // And the same config arrives whole through the decoder.
        let text = serde_json::to_vec(&c).expect("serialise");
        prop_assert_eq!(decode::scenario_config(&text), Ok(c));
    }

    /// JSON cannot spell infinity, and a number too large for an `f32` must not become one:
    /// refused at the field it was written in.
    #[test]
    fn overflowing_floats_are_refused_at_their_field(i: usize, huge in prop_oneof![Just("1e39"), Just("-3.5e38"), Just("1e300")]) {
        let mut c = base();
        let path = {
            let mut f = floats(&mut c);
            let n = f.len();
            let (path, x) = &mut f[i % n];
            **x = 12345.678;
            path.clone()
        };
        let text = serde_json::to_string(&c).expect("serialise").replacen("12345.678", huge, 1);
        match decode::scenario_config(text.as_bytes()) {
            // Refused by the parser (out of range for an `f32`) or by the rules (infinite).
            Err(DecodeError::Invalid { field, .. } | DecodeError::Syntax { field, .. }) => {
                prop_assert_eq!(field, path)
            }
            other => prop_assert!(false, "{} = {}: {:?}", path, huge, other),
        }
    }
}
