//! Validation of a scenario config: every rule a config must satisfy, with errors that name the
//! field and say what to fix.
//!
//! Decisions where the brief left a choice:
//! - every target must appear in the chain exactly once, and the chain names only targets: a
//!   target outside the chain would never be activated and have no colour module, which is
//!   almost certainly a typo;
//! - a chain needs at least two colours: with one, the robot that completes it still stands on
//!   the re-activated target and would be rewarded every physics substep;
//! - target discs must not overlap, and no target centre may lie inside an obstacle, so that each
//!   target can be reached and a reach never completes two targets at once.

use crate::ScenarioConfig;
use crate::config::Obstacle;
use std::collections::{BTreeMap, BTreeSet};
use std::f32::consts::{FRAC_PI_2, PI, TAU};

pub use crate::error::ConfigError;

/// Longest robot id or colour name.
pub const MAX_NAME_LEN: usize = 64;
/// Longest scenario name (it labels sessions and summaries).
pub const MAX_TITLE_LEN: usize = 256;
/// Largest arena side, wall thickness, obstacle extent and sensor range (m). At 1 km an `f32`
/// coordinate still resolves 0.1 mm, well below what a robot moves in one physics substep;
/// much farther out, positions lose the precision the physics needs.
pub const MAX_LENGTH: f32 = 1000.0;
/// Most robots in one scenario (the largest benchmarked swarm is 50,000; a server caps its
/// sessions lower, `--max-robots`).
pub const MAX_ROBOTS: usize = 65_536;
/// Most targets (and so colours, and brain modules per robot) in one scenario.
pub const MAX_TARGETS: usize = 256;
/// Most obstacles in one scenario.
pub const MAX_OBSTACLES: usize = 4096;
/// Most camera rays per sector: more buys no precision and costs time every tick.
pub const MAX_RAYS_PER_SECTOR: u32 = 1024;
/// Most physics substeps per robot step.
pub const MAX_SUBSTEPS: u64 = 100_000;

/// Check every rule; returns the first broken one.
pub fn validate(config: &ScenarioConfig) -> Result<(), ConfigError> {
    check_counts(config)?;
    check_title(config)?;
    check_body(config)?;
    check_arena(config)?;
    check_sensors(config)?;
    check_timing(config)?;
    check_obstacles(config)?;
    check_targets(config)?;
    check_chain(config)?;
    check_robots(config)?;
    check_brains(config)?;
    config.brain.validate()?;
    check_brain_in_scenario(config)
}

/// Physics substeps per robot step for a config that passed [`validate`].
pub fn substeps(step_seconds: f32, physics_dt: f32) -> u64 {
    let ratio = f64::from(step_seconds) / f64::from(physics_dt);
    // Saturating cast: validation bounds the ratio; NaN becomes 0.
    ratio.round() as u64
}

pub(crate) fn err(field: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.into(),
        message: message.into(),
    }
}

/// The path of a field a check names when it fails: a `&str`, or a closure that builds it, so
/// that the decoders on a tick's path (hundreds of frames a tick) format no path that passes.
pub(crate) trait Field {
    fn path(self) -> String;
}

impl Field for &str {
    fn path(self) -> String {
        self.to_string()
    }
}

impl Field for &String {
    fn path(self) -> String {
        self.clone()
    }
}

impl<F: FnOnce() -> String> Field for F {
    fn path(self) -> String {
        self()
    }
}

pub(crate) fn finite(field: impl Field, value: f32) -> Result<(), ConfigError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(err(
            field.path(),
            format!("must be a finite number, got {value}"),
        ))
    }
}

fn positive(field: &str, value: f32, unit: &str) -> Result<(), ConfigError> {
    finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(err(
            field,
            format!("must be greater than 0 ({unit}), got {value}"),
        ))
    }
}

pub(crate) fn in_range(
    field: impl Field,
    value: f32,
    lo: f32,
    hi: f32,
    what: &str,
) -> Result<(), ConfigError> {
    if !value.is_finite() {
        return finite(field, value);
    }
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(err(field.path(), format!("must be in {what}, got {value}")))
    }
}

pub(crate) fn name(field: impl Field, value: &str, what: &str) -> Result<(), ConfigError> {
    let message = if value.is_empty() {
        format!("{what} must not be empty")
    } else if value.len() > MAX_NAME_LEN {
        format!("{what} {value:?} is longer than {MAX_NAME_LEN} characters: shorten it")
    } else if !value
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        format!("{what} {value:?} may only use letters, digits, '_' and '-'")
    } else {
        return Ok(());
    };
    Err(err(field.path(), message))
}

/// The point (px, py) in the frame of the obstacle: (along its width, along its height).
fn obstacle_local(o: &Obstacle, px: f32, py: f32) -> (f32, f32) {
    // Validation only decides yes/no and never feeds the simulation, so std trig is fine here.
    let (s, c) = o.angle.sin_cos();
    let (dx, dy) = (px - o.x, py - o.y);
    (dx * c + dy * s, -dx * s + dy * c)
}

fn obstacle_contains(o: &Obstacle, px: f32, py: f32) -> bool {
    let (lx, ly) = obstacle_local(o, px, py);
    lx.abs() <= o.width / 2.0 && ly.abs() <= o.height / 2.0
}

fn obstacle_hits_disc(o: &Obstacle, px: f32, py: f32, r: f32) -> bool {
    let (lx, ly) = obstacle_local(o, px, py);
    let cx = lx.clamp(-o.width / 2.0, o.width / 2.0);
    let cy = ly.clamp(-o.height / 2.0, o.height / 2.0);
    (lx - cx).powi(2) + (ly - cy).powi(2) < r * r
}

/// A length that must be positive and at most [`MAX_LENGTH`].
fn length(field: &str, value: f32) -> Result<(), ConfigError> {
    positive(field, value, "m")?;
    if value > MAX_LENGTH {
        return Err(err(
            field,
            format!("{value} m is more than {MAX_LENGTH} m, beyond what the simulation resolves"),
        ));
    }
    Ok(())
}

/// Counts first: every later rule walks the lists, some of them pairwise.
fn check_counts(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let counts = [
        ("robots", c.robots.len(), MAX_ROBOTS),
        ("targets", c.targets.len(), MAX_TARGETS),
        ("chain", c.chain.len(), MAX_TARGETS),
        ("obstacles", c.obstacles.len(), MAX_OBSTACLES),
        ("brains", c.brains.len(), MAX_ROBOTS),
    ];
    for (field, n, max) in counts {
        if n > max {
            return Err(err(
                field,
                format!("{n} entries, more than the {max} a scenario may have: remove some"),
            ));
        }
    }
    Ok(())
}

fn check_title(c: &ScenarioConfig) -> Result<(), ConfigError> {
    if c.name.trim().is_empty() {
        return Err(err(
            "name",
            "must not be empty: name the scenario (it labels sessions and summaries)",
        ));
    }
    if c.name.chars().count() > MAX_TITLE_LEN {
        return Err(err(
            "name",
            format!("is longer than {MAX_TITLE_LEN} characters: shorten it"),
        ));
    }
    if c.name.chars().any(char::is_control) {
        return Err(err(
            "name",
            "must not contain control characters (newlines, tabs, ...)",
        ));
    }
    Ok(())
}

fn check_body(c: &ScenarioConfig) -> Result<(), ConfigError> {
    positive("body.radius", c.body.radius, "m")?;
    positive("body.wheel_base", c.body.wheel_base, "m")?;
    if c.body.wheel_base > 2.0 * c.body.radius {
        return Err(err(
            "body.wheel_base",
            format!(
                "{} m is wider than the body (2 × body.radius = {} m): the wheels sit on the body",
                c.body.wheel_base,
                2.0 * c.body.radius
            ),
        ));
    }
    positive("body.max_speed", c.body.max_speed, "m/s")
}

fn check_arena(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let a = &c.arena;
    length("arena.width", a.width)?;
    length("arena.height", a.height)?;
    length("arena.wall_thickness", a.wall_thickness)?;
    // Two body diameters: room for a robot to turn and for another to pass it.
    let min = 4.0 * c.body.radius;
    for (field, v) in [("arena.width", a.width), ("arena.height", a.height)] {
        if v < min {
            return Err(err(
                field,
                format!("arena is too small: {v} m, need at least 4 body radii ({min} m)"),
            ));
        }
    }
    Ok(())
}

fn check_sensors(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let s = &c.sensors;
    in_range(
        "sensors.distance_angle",
        s.distance_angle,
        0.0,
        PI,
        "[0, π] rad",
    )?;
    length("sensors.distance_range", s.distance_range)?;
    positive("sensors.camera_fov", s.camera_fov, "rad")?;
    if s.camera_fov >= TAU {
        return Err(err(
            "sensors.camera_fov",
            format!("must be below 2π rad (a full circle), got {}", s.camera_fov),
        ));
    }
    length("sensors.camera_range", s.camera_range)?;
    if s.camera_rays_per_sector == 0 || s.camera_rays_per_sector > MAX_RAYS_PER_SECTOR {
        return Err(err(
            "sensors.camera_rays_per_sector",
            format!(
                "must be in 1..={MAX_RAYS_PER_SECTOR}, got {}",
                s.camera_rays_per_sector
            ),
        ));
    }
    // The target sensors look at the floor under the body: they must lie on it.
    let r = c.body.radius;
    in_range(
        "sensors.target_sensor_forward",
        s.target_sensor_forward,
        -r,
        r,
        &format!(
            "[-body.radius, body.radius] = [{}, {r}] m (on the body)",
            -r
        ),
    )?;
    let room = (r * r - s.target_sensor_forward * s.target_sensor_forward)
        .max(0.0)
        .sqrt();
    in_range(
        "sensors.target_sensor_lateral",
        s.target_sensor_lateral,
        0.0,
        room,
        &format!(
            "[0, {room}] m, so that both target sensors lie on the body (radius {r} m, {} m ahead)",
            s.target_sensor_forward
        ),
    )?;
    finite("sensors.contact_margin", s.contact_margin)?;
    if s.contact_margin < 0.0 || s.contact_margin >= c.body.radius {
        return Err(err(
            "sensors.contact_margin",
            format!(
                "must be in [0, body.radius = {}) m, got {}",
                c.body.radius, s.contact_margin
            ),
        ));
    }
    in_range(
        "sensors.contact_head_on",
        s.contact_head_on,
        0.0,
        FRAC_PI_2,
        "[0, π/2] rad",
    )
}

fn check_timing(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let t = &c.timing;
    positive("timing.step_seconds", t.step_seconds, "s")?;
    positive("timing.physics_dt", t.physics_dt, "s")?;
    let ratio = f64::from(t.step_seconds) / f64::from(t.physics_dt);
    if ratio > MAX_SUBSTEPS as f64 + 0.5 {
        return Err(err(
            "timing.physics_dt",
            format!("{ratio:.0} substeps per step is more than {MAX_SUBSTEPS}: raise physics_dt"),
        ));
    }
    let n = substeps(t.step_seconds, t.physics_dt);
    let rebuilt = n as f64 * f64::from(t.physics_dt);
    if n == 0 || (rebuilt - f64::from(t.step_seconds)).abs() > 1e-6 * f64::from(t.step_seconds) {
        return Err(err(
            "timing.physics_dt",
            format!(
                "step_seconds ({}) must be a whole multiple of physics_dt ({}): choose a \
                 physics_dt that divides it",
                t.step_seconds, t.physics_dt
            ),
        ));
    }
    let per_substep = c.body.max_speed * t.physics_dt;
    if per_substep > c.body.radius / 4.0 {
        return Err(err(
            "timing.physics_dt",
            format!(
                "a robot at top speed moves {per_substep} m per substep, more than a quarter of \
                 its radius ({} m): lower physics_dt so nothing tunnels",
                c.body.radius / 4.0
            ),
        ));
    }
    Ok(())
}

fn check_obstacles(c: &ScenarioConfig) -> Result<(), ConfigError> {
    for (i, o) in c.obstacles.iter().enumerate() {
        let f = |k: &str| format!("obstacles[{i}].{k}");
        finite(&f("x"), o.x)?;
        finite(&f("y"), o.y)?;
        length(&f("width"), o.width)?;
        length(&f("height"), o.height)?;
        finite(&f("angle"), o.angle)?;
        if !(0.0..=c.arena.width).contains(&o.x) {
            return Err(err(
                f("x"),
                format!(
                    "centre {} lies outside the arena [0, {}]",
                    o.x, c.arena.width
                ),
            ));
        }
        if !(0.0..=c.arena.height).contains(&o.y) {
            return Err(err(
                f("y"),
                format!(
                    "centre {} lies outside the arena [0, {}]",
                    o.y, c.arena.height
                ),
            ));
        }
        // The whole box, rotated, must lie inside the arena's inner area: a box that pokes
        // through a wall (or is larger than the arena) is a mistake, not a wall.
        let (s, co) = o.angle.sin_cos();
        let half_x = (co.abs() * o.width + s.abs() * o.height) / 2.0;
        let half_y = (s.abs() * o.width + co.abs() * o.height) / 2.0;
        let slack = 1e-4;
        let (x0, x1, y0, y1) = (o.x - half_x, o.x + half_x, o.y - half_y, o.y + half_y);
        if x0 < -slack || y0 < -slack || x1 > c.arena.width + slack || y1 > c.arena.height + slack {
            return Err(err(
                format!("obstacles[{i}]"),
                format!(
                    "the box spans x in [{x0}, {x1}] and y in [{y0}, {y1}], beyond the arena [0, {}] x [0, {}]: move it or make it smaller",
                    c.arena.width, c.arena.height
                ),
            ));
        }
    }
    Ok(())
}

fn check_targets(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let mut seen = BTreeSet::new();
    for (i, t) in c.targets.iter().enumerate() {
        let f = |k: &str| format!("targets[{i}].{k}");
        name(&f("colour"), &t.colour, "colour")?;
        if !seen.insert(t.colour.as_str()) {
            return Err(err(
                f("colour"),
                format!(
                    "colour {:?} is used by an earlier target: one target per colour",
                    t.colour
                ),
            ));
        }
        finite(&f("x"), t.x)?;
        finite(&f("y"), t.y)?;
        positive(&f("radius"), t.radius, "m")?;
        for (k, v, size) in [("x", t.x, c.arena.width), ("y", t.y, c.arena.height)] {
            if v - t.radius < 0.0 || v + t.radius > size {
                return Err(err(
                    f(k),
                    format!(
                        "the disc ({k} = {v}, radius {}) must fit inside the arena [0, {size}]",
                        t.radius
                    ),
                ));
            }
        }
        for (j, u) in c.targets[..i].iter().enumerate() {
            let d2 = (t.x - u.x).powi(2) + (t.y - u.y).powi(2);
            if d2 < (t.radius + u.radius).powi(2) {
                return Err(err(
                    format!("targets[{i}]"),
                    format!("overlaps targets[{j}] ({}): move them apart", u.colour),
                ));
            }
        }
        if let Some(k) = c
            .obstacles
            .iter()
            .position(|o| obstacle_contains(o, t.x, t.y))
        {
            return Err(err(
                format!("targets[{i}]"),
                format!("centre lies inside obstacles[{k}] and could never be reached"),
            ));
        }
    }
    Ok(())
}

fn check_chain(c: &ScenarioConfig) -> Result<(), ConfigError> {
    if c.chain.is_empty() {
        return Err(err(
            "chain",
            "the chain is empty: list the target colours in activation order",
        ));
    }
    if c.chain.len() < 2 {
        return Err(err(
            "chain",
            "the chain needs at least two colours: with one, the robot on the re-activated \
             target would be rewarded again at once",
        ));
    }
    for (i, colour) in c.chain.iter().enumerate() {
        if !c.targets.iter().any(|t| &t.colour == colour) {
            return Err(err(
                format!("chain[{i}]"),
                format!("no target has colour {colour:?}: add one or remove it from the chain"),
            ));
        }
        if c.chain[..i].contains(colour) {
            return Err(err(
                format!("chain[{i}]"),
                format!("colour {colour:?} appears twice in the chain"),
            ));
        }
    }
    for (i, t) in c.targets.iter().enumerate() {
        if !c.chain.contains(&t.colour) {
            return Err(err(
                format!("targets[{i}].colour"),
                format!(
                    "colour {:?} is not in the chain, so the target would never be active: add \
                     it to `chain` or remove the target",
                    t.colour
                ),
            ));
        }
    }
    Ok(())
}

fn check_robots(c: &ScenarioConfig) -> Result<(), ConfigError> {
    if c.robots.is_empty() {
        return Err(err("robots", "there are no robots: add at least one"));
    }
    let r = c.body.radius;
    // Ids and start discs seen so far, so that each robot is checked against the earlier ones in
    // O(log n): the first id of each name, and the robots by cell of side 2r (two discs overlap
    // only if their centres lie in the same or neighbouring cells).
    let mut ids: BTreeMap<&str, usize> = BTreeMap::new();
    let mut cells: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    let cell = |x: f32, y: f32| {
        let side = f64::from(2.0 * r);
        (
            (f64::from(x) / side).floor() as i64,
            (f64::from(y) / side).floor() as i64,
        )
    };
    for (i, robot) in c.robots.iter().enumerate() {
        let f = |k: &str| format!("robots[{i}].{k}");
        name(&f("id"), &robot.id, "robot id")?;
        if ids.insert(&robot.id, i).is_some() {
            return Err(err(
                f("id"),
                format!("robot id {:?} is used twice", robot.id),
            ));
        }
        finite(&f("x"), robot.x)?;
        finite(&f("y"), robot.y)?;
        finite(&f("heading"), robot.heading)?;
        for (k, v, size) in [
            ("x", robot.x, c.arena.width),
            ("y", robot.y, c.arena.height),
        ] {
            if v - r < 0.0 || v + r > size {
                return Err(err(
                    f(k),
                    format!(
                        "the body ({k} = {v}, radius {r}) must fit inside the arena [0, {size}]"
                    ),
                ));
            }
        }
        let (cx, cy) = cell(robot.x, robot.y);
        let overlapping = (cx - 1..=cx + 1)
            .flat_map(|x| (cy - 1..=cy + 1).map(move |y| (x, y)))
            .filter_map(|key| cells.get(&key))
            .flatten()
            .copied()
            .filter(|&j| {
                let other = &c.robots[j];
                let d2 = (robot.x - other.x).powi(2) + (robot.y - other.y).powi(2);
                d2 < (2.0 * r).powi(2)
            })
            .min();
        if let Some(j) = overlapping {
            return Err(err(
                format!("robots[{i}]"),
                format!(
                    "start pose overlaps robots[{j}] ({}): move them apart",
                    c.robots[j].id
                ),
            ));
        }
        cells.entry((cx, cy)).or_default().push(i);
        if let Some(k) = c
            .obstacles
            .iter()
            .position(|o| obstacle_hits_disc(o, robot.x, robot.y, r))
        {
            return Err(err(
                format!("robots[{i}]"),
                format!("start pose intersects obstacles[{k}]: move the robot clear of it"),
            ));
        }
    }
    Ok(())
}

/// What of the brain's parameters depends on the rest of the scenario (`BrainParams::validate`
/// checks the parameters alone).
fn check_brain_in_scenario(c: &ScenarioConfig) -> Result<(), ConfigError> {
    if c.brain.adaptation_rule == crate::brain::AdaptationRule::Team
        && c.robots.len() > c.chain.len()
    {
        return Err(err(
            "brain.adaptation_rule",
            format!(
                "`team` chooses the loss for a division of labour, which gives every robot at least one colour: {} robots and {} colours have none; use `paper` or `balanced`",
                c.robots.len(),
                c.chain.len()
            ),
        ));
    }
    Ok(())
}

fn check_brains(c: &ScenarioConfig) -> Result<(), ConfigError> {
    let ids: BTreeSet<&str> = c.robots.iter().map(|r| r.id.as_str()).collect();
    for key in c.brains.keys() {
        if !ids.contains(key.as_str()) {
            return Err(err(
                format!("brains.{key}"),
                format!("names robot {key:?}, which is not in `robots`"),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{BrainHost, RobotStart, Target};

    fn base() -> ScenarioConfig {
        serde_json::from_str(
            r#"{
                "name": "t",
                "targets": [
                    {"colour": "blue", "x": 1.0, "y": 1.0},
                    {"colour": "red", "x": 2.0, "y": 1.0}
                ],
                "chain": ["blue", "red"],
                "robots": [
                    {"id": "r1", "x": 0.5, "y": 0.5},
                    {"id": "r2", "x": 0.5, "y": 1.5}
                ]
            }"#,
        )
        .expect("base config parses")
    }

    fn fails(c: &ScenarioConfig, field: &str) {
        match validate(c) {
            Ok(()) => panic!("expected an error on {field}, config was accepted"),
            Err(e) => {
                assert_eq!(e.field, field, "wrong field, message: {}", e.message);
                assert!(!e.message.is_empty());
            }
        }
    }

    #[test]
    fn the_team_rule_takes_its_loss_from_the_team_and_needs_a_colour_per_robot() {
        use crate::brain::AdaptationRule;
        let mut c = base();
        c.brain.adaptation_rule = AdaptationRule::Team;
        c.brain.delta_vh = 5.0; // not used
        assert_eq!(validate(&c), Ok(()));
        // Two robots, two colours: one colour each, ΔV_H = −ΔV_D.
        let p = c.brain_params();
        assert_eq!(p.adaptation_rule, AdaptationRule::Paper);
        assert_eq!(p.delta_vh, -1.8);
        // The paper's team (2 robots, 4 colours) gets the paper's −0.6 exactly; 2 robots and
        // 3 colours the balanced rule's −ΔV_D/(n − 1) = −0.9, bit for bit.
        for (colours, want) in [(4, -0.6), (3, -1.8 / 2.0), (6, -1.8 / 5.0)] {
            c.chain = (0..colours).map(|i| format!("c{i}")).collect();
            assert_eq!(
                c.brain_params().delta_vh.to_bits(),
                f64::to_bits(want),
                "{colours}"
            );
        }
        // Other rules pass through untouched.
        c.brain.adaptation_rule = AdaptationRule::Balanced;
        assert_eq!(c.brain_params(), c.brain);
        // More robots than colours: no division of labour to tune for.
        let mut c = base();
        c.brain.adaptation_rule = AdaptationRule::Team;
        let mut r3 = c.robots[0].clone();
        (r3.id, r3.x) = ("r3".into(), 2.5);
        c.robots.push(r3);
        fails(&c, "brain.adaptation_rule");
        c.brain.adaptation_rule = AdaptationRule::Paper;
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn base_is_valid() {
        assert_eq!(validate(&base()), Ok(()));
    }

    #[test]
    fn non_finite_numbers() {
        let mut c = base();
        c.arena.width = f32::NAN;
        fails(&c, "arena.width");
        let mut c = base();
        c.targets[1].x = f32::INFINITY;
        fails(&c, "targets[1].x");
        let mut c = base();
        c.robots[0].heading = f32::NAN;
        fails(&c, "robots[0].heading");
        let mut c = base();
        c.sensors.target_sensor_forward = f32::NAN;
        fails(&c, "sensors.target_sensor_forward");
        let mut c = base();
        c.obstacles.push(Obstacle {
            x: 1.5,
            y: 1.5,
            width: 0.1,
            height: 0.1,
            angle: f32::NAN,
        });
        fails(&c, "obstacles[0].angle");
    }

    #[test]
    fn non_positive_sizes() {
        type Edit = fn(&mut ScenarioConfig);
        let cases: [(&str, Edit); 12] = [
            ("body.radius", |c| c.body.radius = 0.0),
            ("body.wheel_base", |c| c.body.wheel_base = -0.1),
            ("body.max_speed", |c| c.body.max_speed = 0.0),
            ("arena.height", |c| c.arena.height = -2.0),
            ("arena.wall_thickness", |c| c.arena.wall_thickness = 0.0),
            ("sensors.distance_range", |c| c.sensors.distance_range = 0.0),
            ("sensors.camera_fov", |c| c.sensors.camera_fov = 0.0),
            ("sensors.camera_range", |c| c.sensors.camera_range = -1.0),
            ("timing.step_seconds", |c| c.timing.step_seconds = 0.0),
            ("timing.physics_dt", |c| c.timing.physics_dt = 0.0),
            ("targets[0].radius", |c| c.targets[0].radius = 0.0),
            ("obstacles[0].width", |c| {
                c.obstacles.push(Obstacle {
                    x: 1.5,
                    y: 1.5,
                    width: 0.0,
                    height: 0.1,
                    angle: 0.0,
                })
            }),
        ];
        for (field, edit) in cases {
            let mut c = base();
            edit(&mut c);
            fails(&c, field);
        }
    }

    #[test]
    fn sensor_ranges() {
        let mut c = base();
        c.sensors.distance_angle = 4.0;
        fails(&c, "sensors.distance_angle");
        let mut c = base();
        c.sensors.camera_fov = 7.0;
        fails(&c, "sensors.camera_fov");
        let mut c = base();
        c.sensors.target_sensor_lateral = -0.01;
        fails(&c, "sensors.target_sensor_lateral");
        let mut c = base();
        c.sensors.contact_margin = 0.2;
        fails(&c, "sensors.contact_margin");
        let mut c = base();
        c.sensors.contact_head_on = 2.0;
        fails(&c, "sensors.contact_head_on");
    }

    #[test]
    fn arena_too_small() {
        let mut c = base();
        c.arena.height = 0.3;
        fails(&c, "arena.height");
    }

    #[test]
    fn rays_per_sector() {
        let mut c = base();
        c.sensors.camera_rays_per_sector = 0;
        fails(&c, "sensors.camera_rays_per_sector");
        c.sensors.camera_rays_per_sector = 1025;
        fails(&c, "sensors.camera_rays_per_sector");
        c.sensors.camera_rays_per_sector = 1024;
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn step_must_be_whole_multiple_of_dt() {
        let mut c = base();
        c.timing.physics_dt = 0.03;
        fails(&c, "timing.physics_dt");
        c.timing.physics_dt = 0.01;
        assert_eq!(validate(&c), Ok(()));
        assert_eq!(substeps(c.timing.step_seconds, c.timing.physics_dt), 100);
    }

    #[test]
    fn too_many_substeps() {
        let mut c = base();
        c.timing.physics_dt = 1e-6;
        fails(&c, "timing.physics_dt");
    }

    #[test]
    fn tunnelling_substep() {
        let mut c = base();
        c.timing.physics_dt = 0.1; // 0.03 m per substep > 0.025
        fails(&c, "timing.physics_dt");
    }

    #[test]
    fn obstacle_outside_arena() {
        let mut c = base();
        c.obstacles.push(Obstacle {
            x: 5.0,
            y: 1.0,
            width: 0.2,
            height: 0.2,
            angle: 0.0,
        });
        fails(&c, "obstacles[0].x");
    }

    #[test]
    fn obstacle_must_fit_whole() {
        // Centre inside, box far larger than the arena.
        let mut c = base();
        c.obstacles.push(Obstacle {
            x: 1.5,
            y: 1.0,
            width: 5.0,
            height: 0.2,
            angle: 0.0,
        });
        fails(&c, "obstacles[0]");
        // Fits unrotated against the wall, not once rotated.
        let mut c = base();
        let bar = Obstacle {
            x: 1.5,
            y: 0.1,
            width: 1.0,
            height: 0.2,
            angle: 0.0,
        };
        c.obstacles.push(bar.clone());
        assert_eq!(validate(&c), Ok(()));
        c.obstacles[0].angle = 0.5;
        fails(&c, "obstacles[0]");
    }

    #[test]
    fn target_outside_arena() {
        let mut c = base();
        c.targets[1].x = 2.95; // radius 0.12 sticks out of the 3 m arena
        fails(&c, "targets[1].x");
        let mut c = base();
        c.targets[0].y = 0.05;
        fails(&c, "targets[0].y");
    }

    #[test]
    fn target_names_and_duplicates() {
        let mut c = base();
        c.targets[1].colour = "blue".into();
        fails(&c, "targets[1].colour");
        let mut c = base();
        c.targets[0].colour = "bl ue".into();
        fails(&c, "targets[0].colour");
        let mut c = base();
        c.targets[0].colour = String::new();
        fails(&c, "targets[0].colour");
        let mut c = base();
        c.targets[0].colour = "x".repeat(65);
        fails(&c, "targets[0].colour");
    }

    #[test]
    fn overlapping_targets() {
        let mut c = base();
        c.targets[1].x = 1.2;
        fails(&c, "targets[1]");
    }

    #[test]
    fn target_inside_obstacle() {
        let mut c = base();
        c.obstacles.push(Obstacle {
            x: 2.0,
            y: 1.0,
            width: 0.3,
            height: 0.3,
            angle: 0.7,
        });
        fails(&c, "targets[1]");
    }

    #[test]
    fn chain_rules() {
        let mut c = base();
        c.chain.clear();
        fails(&c, "chain");
        let mut c = base();
        c.chain = vec!["blue".into()];
        fails(&c, "chain");
        let mut c = base();
        c.chain[1] = "green".into();
        fails(&c, "chain[1]");
        let mut c = base();
        c.chain = vec!["blue".into(), "red".into(), "blue".into()];
        fails(&c, "chain[2]");
    }

    #[test]
    fn target_not_in_chain_is_refused() {
        let mut c = base();
        c.targets.push(Target {
            colour: "green".into(),
            x: 2.5,
            y: 1.5,
            radius: 0.1,
        });
        fails(&c, "targets[2].colour");
    }

    #[test]
    fn robot_rules() {
        let mut c = base();
        c.robots.clear();
        fails(&c, "robots");
        let mut c = base();
        c.robots[1].id = "r1".into();
        fails(&c, "robots[1].id");
        let mut c = base();
        c.robots[0].id = "r/1".into();
        fails(&c, "robots[0].id");
        let mut c = base();
        c.robots[0].id = String::new();
        fails(&c, "robots[0].id");
        let mut c = base();
        c.robots[1].id = "r".repeat(65);
        fails(&c, "robots[1].id");
    }

    #[test]
    fn robot_outside_arena() {
        let mut c = base();
        c.robots[0].x = 0.05;
        fails(&c, "robots[0].x");
        let mut c = base();
        c.robots[1].y = 1.95;
        fails(&c, "robots[1].y");
    }

    #[test]
    fn overlapping_robots() {
        let mut c = base();
        c.robots.push(RobotStart {
            id: "r3".into(),
            x: 0.6,
            y: 0.6,
            heading: 0.0,
        });
        fails(&c, "robots[2]");
    }

    #[test]
    fn an_overlap_names_the_first_earlier_robot_across_cells() {
        // r3 overlaps r1 (0.19 m apart, their centres in neighbouring cells of side 2r) and r4
        // (the same point): the error is at the first robot that overlaps an earlier one, and
        // names the first of those.
        let mut c = base();
        for (id, x, y) in [("r3", 0.69, 0.5), ("r4", 0.69, 0.5)] {
            c.robots.push(RobotStart {
                id: id.into(),
                x,
                y,
                heading: 0.0,
            });
        }
        let e = validate(&c).expect_err("r3 overlaps r1");
        assert_eq!(e.field, "robots[2]");
        assert!(e.message.contains("robots[0] (r1)"), "{}", e.message);
        // Nearly touching is not overlapping.
        c.robots.truncate(2);
        c.robots.push(RobotStart {
            id: "r3".into(),
            x: 0.5,
            y: 0.5 + 2.01 * c.body.radius,
            heading: 0.0,
        });
        assert_eq!(validate(&c), Ok(()));
        // A swarm at the scale the benchmark runs validates (in O(n log n)).
        c.arena.width = 400.0;
        c.arena.height = 300.0;
        c.robots = (0..50_000)
            .map(|i| RobotStart {
                id: format!("r{i}"),
                x: 1.0 + (i % 250) as f32 * 1.5,
                y: 1.0 + (i / 250) as f32 * 1.4,
                heading: 0.0,
            })
            .collect();
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn robot_inside_obstacle() {
        let mut c = base();
        // The box edge is 0.05 m from r1's centre: closer than its radius.
        c.obstacles.push(Obstacle {
            x: 0.75,
            y: 0.5,
            width: 0.4,
            height: 0.2,
            angle: 0.0,
        });
        fails(&c, "robots[0]");
    }

    #[test]
    fn brains_must_name_robots() {
        let mut c = base();
        c.brains.insert("r2".into(), BrainHost::Remote);
        assert_eq!(validate(&c), Ok(()));
        c.brains.insert("r9".into(), BrainHost::Remote);
        fails(&c, "brains.r9");
    }

    #[test]
    fn scenario_name() {
        let mut c = base();
        c.name = "  ".into();
        fails(&c, "name");
        c.name = "n".repeat(MAX_TITLE_LEN + 1);
        fails(&c, "name");
        c.name = "two\nlines".into();
        fails(&c, "name");
        c.name = "Paper, simulation 1 (é)".into();
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn huge_counts_are_refused_before_anything_else() {
        let mut c = base();
        let r = c.robots[0].clone();
        c.robots = vec![r; MAX_ROBOTS + 1];
        fails(&c, "robots");
        let mut c = base();
        c.chain = vec!["blue".into(); MAX_TARGETS + 1];
        fails(&c, "chain");
        let mut c = base();
        let t = c.targets[0].clone();
        c.targets = vec![t; MAX_TARGETS + 1];
        fails(&c, "targets");
        let mut c = base();
        let o = Obstacle {
            x: 1.5,
            y: 1.5,
            width: 0.1,
            height: 0.1,
            angle: 0.0,
        };
        c.obstacles = vec![o; MAX_OBSTACLES + 1];
        fails(&c, "obstacles");
        let mut c = base();
        c.brains = (0..=MAX_ROBOTS)
            .map(|i| (format!("r{i}"), BrainHost::Remote))
            .collect();
        fails(&c, "brains");
    }

    #[test]
    fn lengths_beyond_what_f32_resolves() {
        type Edit = fn(&mut ScenarioConfig);
        let cases: [(&str, Edit); 6] = [
            ("arena.width", |c| c.arena.width = 1.0e6),
            ("arena.height", |c| c.arena.height = 1.0e30),
            ("arena.wall_thickness", |c| c.arena.wall_thickness = 2.0e3),
            ("sensors.camera_range", |c| c.sensors.camera_range = 1.0e38),
            ("sensors.distance_range", |c| {
                c.sensors.distance_range = 1.0e4
            }),
            ("obstacles[0].height", |c| {
                c.obstacles.push(Obstacle {
                    x: 1.5,
                    y: 1.5,
                    width: 0.1,
                    height: 3.0e38,
                    angle: 0.0,
                })
            }),
        ];
        for (field, edit) in cases {
            let mut c = base();
            edit(&mut c);
            fails(&c, field);
        }
        let mut c = base();
        c.arena.width = MAX_LENGTH;
        c.arena.height = MAX_LENGTH;
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn wheels_sit_on_the_body() {
        let mut c = base();
        c.body.wheel_base = 0.25;
        fails(&c, "body.wheel_base");
        c.body.wheel_base = 0.2;
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn target_sensors_lie_on_the_body() {
        let mut c = base();
        c.sensors.target_sensor_forward = 0.5;
        fails(&c, "sensors.target_sensor_forward");
        let mut c = base();
        c.sensors.target_sensor_forward = -1.0e30;
        fails(&c, "sensors.target_sensor_forward");
        let mut c = base();
        c.sensors.target_sensor_lateral = 0.07; // 0.08² + 0.07² > 0.1²
        fails(&c, "sensors.target_sensor_lateral");
        let mut c = base();
        c.sensors.target_sensor_forward = -0.05;
        c.sensors.target_sensor_lateral = 0.08;
        assert_eq!(validate(&c), Ok(()));
    }

    #[test]
    fn error_display_names_the_field() {
        let mut c = base();
        c.targets[1].x = 2.95;
        let e = validate(&c).expect_err("invalid");
        assert!(e.to_string().starts_with("targets[1].x: "));
    }
}
