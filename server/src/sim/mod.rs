//! The arena on rapier3d: robots, sensors, targets, the chain and the reward. Sans-IO and
//! deterministic: no clock, no socket, no unseeded randomness.
//!
//! One [`World::advance`] is one robot step: the wheel speeds of every robot are held for
//! `timing.step_seconds`, integrated in physics substeps of `timing.physics_dt`. After every
//! substep the world records contacts and checks whether a robot reached the active target, so a
//! fast robot cannot skip a target between two robot steps. [`World::sense`] reads the sensors
//! from the state the last advance left (or the start poses).
//!
//! Physics: zero gravity, no floor; walls and obstacles are fixed cuboids, robots dynamic
//! balls (the floor-plane section is the robot's disc) with Y translation and X/Z rotation locked, whose linear and angular velocity are
//! overwritten every substep from the wheel speeds (so contacts can stop them but never spin them
//! up). Targets are floor discs tested geometrically: they never block anything.

mod geometry;
mod sensors;
#[cfg(test)]
mod tests;

use geometry::{forward, left_of, to_2d, to_3d, unit, yaw};
use rapier3d::geometry::Ball;
use rapier3d::math::{Pose, Vec2, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, LockedAxes, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};
use swarmstep_proto::snapshot::{RobotPose, TargetState};
use swarmstep_proto::{ConfigError, Event, MotorCommand, ScenarioConfig, WorldSnapshot};
use swarmstep_sdk::StateHasher;

/// Half height of walls and obstacles (m): above the robots' radius, so a robot ball meets their
/// sides, never an edge. Nothing is vertical in this world.
const WALL_HALF_HEIGHT: f32 = 0.5;

/// Why [`World::advance`] refused or flagged its commands.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// Nothing was applied: commands come one per robot, in robot order.
    #[error("expected {expected} motor commands (one per robot, in robot order), got {got}")]
    CommandCount { expected: usize, got: usize },
    /// Nothing was applied: command `index` names another robot.
    #[error("motor command {index} is for robot {got:?}, expected {expected:?} (robot order)")]
    CommandOrder {
        index: usize,
        expected: String,
        got: String,
    },
    /// The tick **was** applied, with 0 m/s for every NaN wheel speed: the world is consistent
    /// and has advanced; this reports a brain that produced NaN.
    #[error("tick {tick}: NaN wheel speed from {robots:?}, applied as 0 m/s")]
    NanCommand { tick: u64, robots: Vec<String> },
}

impl SimError {
    /// Whether the world advanced despite the error (only [`SimError::NanCommand`]).
    pub fn applied(&self) -> bool {
        matches!(self, SimError::NanCommand { .. })
    }
}

/// A target of the chain, in chain order (index = colour index).
#[derive(Debug, Clone)]
struct Disc {
    colour: String,
    centre: Vec2,
    radius: f32,
}

#[derive(Debug, Clone)]
struct Robot {
    id: String,
    body: RigidBodyHandle,
    /// Wheel speeds applied during the last tick (m/s), clamped.
    wheels: [f32; 2],
    /// Contact `[left, right]` during the last tick (any substep).
    contact: [bool; 2],
    /// Per colour: target sensors `[left, right]` on the target this robot reached during the
    /// last tick.
    touch: Vec<[bool; 2]>,
}

/// Everything derived once from the config that the per-substep and per-tick code reads.
#[derive(Debug, Clone)]
struct Params {
    radius: f32,
    wheel_base: f32,
    max_speed: f32,
    substeps: u64,
    /// Distance ray directions `[left, right]` in the body frame (+x = heading).
    distance_dirs: [Vec2; 2],
    distance_range: f32,
    /// Camera ray directions in the body frame, sector-major: left, centre, right.
    camera_dirs: Vec<Vec2>,
    rays_per_sector: usize,
    camera_range: f32,
    sensor_forward: f32,
    sensor_lateral: f32,
    /// Ball of radius `radius + contact_margin` around the robot: what overlaps it touches.
    contact_probe: Ball,
    /// sin of `contact_head_on`: a contact whose lateral share is below it is head-on.
    head_on_sin: f32,
}

/// The arena: physics, robots, targets, chain and reward counter.
pub struct World {
    physics: PhysicsWorld,
    params: Params,
    robots: Vec<Robot>,
    robot_ids: Vec<String>,
    colours: Vec<String>,
    /// Chain order.
    chain: Vec<Disc>,
    /// For each config target, its chain index (snapshot order = config order).
    target_order: Vec<usize>,
    tick: u64,
    rewards: u32,
    position: usize,
    cycle_start: u64,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("tick", &self.tick)
            .field("rewards", &self.rewards)
            .field("chain_position", &self.position)
            .field("robots", &self.robot_ids)
            .finish_non_exhaustive()
    }
}

impl World {
    /// Build the arena from a config; runs [`swarmstep_proto::validate`] first.
    pub fn new(config: &ScenarioConfig) -> Result<World, ConfigError> {
        swarmstep_proto::validate(config)?;
        let params = params(config);

        let mut physics = PhysicsWorld {
            gravity: Vec3::ZERO,
            ..PhysicsWorld::default()
        };
        physics.integration_parameters.dt = config.timing.physics_dt;

        // Insertion order is part of determinism: walls, obstacles, robots in config order.
        let (w, h, t) = (
            config.arena.width,
            config.arena.height,
            config.arena.wall_thickness,
        );
        let walls = [
            (
                Vec2::new(-t / 2.0, h / 2.0),
                Vec2::new(t / 2.0, h / 2.0 + t),
            ),
            (
                Vec2::new(w + t / 2.0, h / 2.0),
                Vec2::new(t / 2.0, h / 2.0 + t),
            ),
            (
                Vec2::new(w / 2.0, -t / 2.0),
                Vec2::new(w / 2.0 + t, t / 2.0),
            ),
            (
                Vec2::new(w / 2.0, h + t / 2.0),
                Vec2::new(w / 2.0 + t, t / 2.0),
            ),
        ];
        for (centre, half) in walls {
            insert_box(&mut physics, centre, half, 0.0);
        }
        for o in &config.obstacles {
            insert_box(
                &mut physics,
                Vec2::new(o.x, o.y),
                Vec2::new(o.width, o.height) / 2.0,
                o.angle,
            );
        }
        let colours = config.chain.clone();
        let mut robots = Vec::with_capacity(config.robots.len());
        for r in &config.robots {
            let body = RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(to_3d(Vec2::new(r.x, r.y)), yaw(r.heading)))
                .locked_axes(
                    LockedAxes::TRANSLATION_LOCKED_Y
                        | LockedAxes::ROTATION_LOCKED_X
                        | LockedAxes::ROTATION_LOCKED_Z,
                )
                .can_sleep(false);
            // A ball, not a cylinder: its section by the floor plane is the same disc, but its
            // contacts are analytic with normals through the centre, so a wall exerts no torque
            // and a head-on push no sideways slide (a cylinder's approximated contacts did
            // both). No friction or bounce: a robot slides along what stops it instead of being
            // spun or thrown back; its own drive is re-imposed every substep anyway.
            let collider = ColliderBuilder::ball(params.radius)
                .friction(0.0)
                .restitution(0.0);
            let (body, _) = physics.insert(body, collider);
            robots.push(Robot {
                id: r.id.clone(),
                body,
                wheels: [0.0; 2],
                contact: [false; 2],
                touch: vec![[false; 2]; colours.len()],
            });
        }
        // Fill the broad phase so that sensors work before the first step.
        physics.detect_collisions(&(), &());

        let chain: Vec<Disc> = config
            .chain
            .iter()
            .filter_map(|c| config.targets.iter().find(|t| &t.colour == c))
            .map(|t| Disc {
                colour: t.colour.clone(),
                centre: Vec2::new(t.x, t.y),
                radius: t.radius,
            })
            .collect();
        let target_order = config
            .targets
            .iter()
            .map(|t| {
                config
                    .chain
                    .iter()
                    .position(|c| c == &t.colour)
                    .unwrap_or(0)
            })
            .collect();

        let mut world = World {
            physics,
            params,
            robot_ids: robots.iter().map(|r| r.id.clone()).collect(),
            robots,
            colours,
            chain,
            target_order,
            tick: 0,
            rewards: 0,
            position: 0,
            cycle_start: 0,
        };
        // A robot that starts against a wall feels it in its first frame.
        world.record_contacts();
        Ok(world)
    }

    /// Ticks advanced so far.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Completed chains.
    pub fn rewards(&self) -> u32 {
        self.rewards
    }

    /// Colour order of modules and frames: the chain order.
    pub fn colours(&self) -> &[String] {
        &self.colours
    }

    /// Robot ids in config order: the order of frames and commands.
    pub fn robot_ids(&self) -> &[String] {
        &self.robot_ids
    }

    /// Tick at which the current cycle (chain round) began.
    pub fn cycle_start_tick(&self) -> u64 {
        self.cycle_start
    }

    /// Index in the chain of the active target.
    pub fn chain_position(&self) -> usize {
        self.position
    }

    /// The frames of the current tick, one per robot in robot order. `signals` is left empty
    /// for the session to fill.
    pub fn sense(&self) -> Vec<SensorFrame> {
        (0..self.robots.len()).map(|i| self.frame(i)).collect()
    }

    /// Apply one command per robot (in robot order) for one robot step: clamp the wheel speeds
    /// to ±`body.max_speed` (NaN → 0, reported by [`SimError::NanCommand`] after the step),
    /// integrate the physics substeps, record contacts and target reaches, update the chain and
    /// push the events of this tick (they carry the tick being advanced). A count or order
    /// mismatch is refused before anything changes.
    pub fn advance(
        &mut self,
        commands: &[MotorCommand],
        events: &mut Vec<Event>,
    ) -> Result<(), SimError> {
        if commands.len() != self.robots.len() {
            return Err(SimError::CommandCount {
                expected: self.robots.len(),
                got: commands.len(),
            });
        }
        if let Some((index, (cmd, robot))) = commands
            .iter()
            .zip(&self.robots)
            .enumerate()
            .find(|(_, (c, r))| c.robot != r.id)
        {
            return Err(SimError::CommandOrder {
                index,
                expected: robot.id.clone(),
                got: cmd.robot.clone(),
            });
        }
        let max = self.params.max_speed;
        let mut nan = Vec::new();
        for (cmd, robot) in commands.iter().zip(&mut self.robots) {
            if cmd.left.is_nan() || cmd.right.is_nan() {
                nan.push(robot.id.clone());
            }
            robot.wheels = [clamp_wheel(cmd.left, max), clamp_wheel(cmd.right, max)];
            robot.contact = [false; 2];
            robot.touch.iter_mut().for_each(|t| *t = [false; 2]);
        }

        let tick = self.tick;
        for _ in 0..self.params.substeps {
            self.drive();
            self.physics.step();
            self.record_contacts();
            self.check_reach(tick, events);
        }
        self.tick += 1;
        if nan.is_empty() {
            Ok(())
        } else {
            Err(SimError::NanCommand { tick, robots: nan })
        }
    }

    /// The arena now: poses, wheel speeds, targets and chain state.
    /// Every robot's `(x, y, heading)` in robot order, without building a snapshot (the session
    /// records poses every tick).
    pub fn poses(&self) -> impl ExactSizeIterator<Item = (f32, f32, f32)> + '_ {
        self.robots.iter().map(|r| {
            let (p, fwd) = self.pose2(r.body);
            (p.x, p.y, geometry::heading_of(fwd))
        })
    }

    pub fn snapshot(&self) -> WorldSnapshot {
        let robots = self
            .robots
            .iter()
            .zip(self.poses())
            .map(|(r, (x, y, heading))| RobotPose {
                id: r.id.clone(),
                x,
                y,
                heading,
                left: r.wheels[0],
                right: r.wheels[1],
            })
            .collect();
        let targets = self
            .target_order
            .iter()
            .map(|&k| {
                let d = &self.chain[k];
                TargetState {
                    colour: d.colour.clone(),
                    x: d.centre.x,
                    y: d.centre.y,
                    radius: d.radius,
                    active: k == self.position,
                    chain_index: k,
                }
            })
            .collect();
        WorldSnapshot {
            tick: self.tick,
            rewards: self.rewards,
            chain_position: self.position,
            active_colour: self.chain[self.position].colour.clone(),
            robots,
            targets,
        }
    }

    /// Feed every bit of the arena state that the future depends on and that rapier exposes:
    /// counters, chain, and per robot its pose and velocities, wheel speeds and the contact and
    /// touch bits its next frame will carry. (Rapier's internal warm-start caches are not
    /// reachable; they are a function of the same history.)
    pub fn hash_state(&self, h: &mut StateHasher) {
        h.str("world");
        h.u64(self.tick);
        h.u64(u64::from(self.rewards));
        h.u64(self.position as u64);
        h.u64(self.cycle_start);
        for r in &self.robots {
            h.str(&r.id);
            if let Some(rb) = self.physics.bodies.get(r.body) {
                let pos = rb.position();
                for x in pos.translation.to_array() {
                    h.f32(x);
                }
                for x in pos.rotation.to_array() {
                    h.f32(x);
                }
                for x in rb.linvel().to_array() {
                    h.f32(x);
                }
                for x in rb.angvel().to_array() {
                    h.f32(x);
                }
            }
            h.f32(r.wheels[0]);
            h.f32(r.wheels[1]);
            h.bool(r.contact[0]);
            h.bool(r.contact[1]);
            for t in &r.touch {
                h.bool(t[0]);
                h.bool(t[1]);
            }
        }
    }

    /// 2-D centre and unit heading of a robot body.
    fn pose2(&self, body: RigidBodyHandle) -> (Vec2, Vec2) {
        match self.physics.bodies.get(body) {
            Some(rb) => (to_2d(rb.translation()), forward(*rb.rotation())),
            // Bodies are never removed; keep a harmless answer rather than panic.
            None => (Vec2::ZERO, Vec2::X),
        }
    }

    /// Impose the differential drive on every robot for the coming substep.
    fn drive(&mut self) {
        let wheel_base = self.params.wheel_base;
        for r in &self.robots {
            if let Some(rb) = self.physics.bodies.get_mut(r.body) {
                let [l, rr] = r.wheels;
                let fwd = forward(*rb.rotation());
                rb.set_linvel(to_3d(fwd * (0.5 * (l + rr))), true);
                rb.set_angvel(Vec3::new(0.0, (rr - l) / wheel_base, 0.0), true);
            }
        }
    }

    /// OR this substep's contacts into every robot's contact bits.
    fn record_contacts(&mut self) {
        for i in 0..self.robots.len() {
            let bits = sensors::contact(&self.physics, &self.params, self.robots[i].body);
            let c = &mut self.robots[i].contact;
            c[0] |= bits[0];
            c[1] |= bits[1];
        }
    }

    /// Did a robot reach the active target in this substep? At most one reach per substep: the
    /// first robot in robot order whose target sensor lies in the disc wins; the next target can
    /// be reached from the next substep on.
    fn check_reach(&mut self, tick: u64, events: &mut Vec<Event>) {
        let disc = &self.chain[self.position];
        let reach = self.robots.iter().enumerate().find_map(|(i, r)| {
            let bits = self
                .target_sensors(r.body)
                .map(|p| geometry::in_disc(p, disc.centre, disc.radius));
            (bits[0] || bits[1]).then_some((i, bits))
        });
        let Some((winner, bits)) = reach else { return };

        let k = self.position;
        let touch = &mut self.robots[winner].touch[k];
        touch[0] |= bits[0];
        touch[1] |= bits[1];
        events.push(Event::TargetReached {
            tick,
            robot: self.robots[winner].id.clone(),
            colour: self.chain[k].colour.clone(),
            chain_index: k,
        });
        self.position += 1;
        if self.position == self.chain.len() {
            self.rewards += 1;
            // The cycle began at tick `cycle_start` and ends in tick `tick`, both counted.
            let cycle_ticks = (tick + 1).saturating_sub(self.cycle_start);
            events.push(Event::Reward {
                tick,
                index: self.rewards,
                cycle_ticks,
            });
            self.cycle_start = tick + 1;
            self.position = 0;
        }
        events.push(Event::TargetActivated {
            tick,
            colour: self.chain[self.position].colour.clone(),
            chain_index: self.position,
        });
    }

    /// World positions of a robot's target sensors `[left, right]`.
    fn target_sensors(&self, body: RigidBodyHandle) -> [Vec2; 2] {
        let (p, fwd) = self.pose2(body);
        let left = left_of(fwd);
        let base = p + fwd * self.params.sensor_forward;
        [
            base + left * self.params.sensor_lateral,
            base - left * self.params.sensor_lateral,
        ]
    }
}

use swarmstep_proto::SensorFrame;

fn clamp_wheel(v: f32, max: f32) -> f32 {
    if v.is_nan() { 0.0 } else { v.clamp(-max, max) }
}

fn insert_box(physics: &mut PhysicsWorld, centre: Vec2, half: Vec2, angle: f32) {
    let collider = ColliderBuilder::cuboid(half.x, WALL_HALF_HEIGHT, half.y)
        .position(Pose::from_parts(to_3d(centre), yaw(angle)))
        .friction(0.0)
        .restitution(0.0);
    physics.insert_collider(collider, None);
}

fn params(c: &ScenarioConfig) -> Params {
    let s = &c.sensors;
    let n = s.camera_rays_per_sector as usize;
    let sector = s.camera_fov / 3.0;
    // Sector 0 (left) spans [fov/6, fov/2] counter-clockwise of the heading, 1 (centre)
    // [−fov/6, fov/6], 2 (right) [−fov/2, −fov/6]; rays sit at the centres of n equal slices.
    let mut camera_dirs = Vec::with_capacity(3 * n);
    for sec in 0..3 {
        let hi = s.camera_fov / 2.0 - sec as f32 * sector;
        for k in 0..n {
            camera_dirs.push(unit(hi - (k as f32 + 0.5) * sector / n as f32));
        }
    }
    Params {
        radius: c.body.radius,
        wheel_base: c.body.wheel_base,
        max_speed: c.body.max_speed,
        substeps: swarmstep_proto::validate::substeps(c.timing.step_seconds, c.timing.physics_dt),
        distance_dirs: [unit(s.distance_angle), unit(-s.distance_angle)],
        distance_range: s.distance_range,
        camera_dirs,
        rays_per_sector: n,
        camera_range: s.camera_range,
        sensor_forward: s.target_sensor_forward,
        sensor_lateral: s.target_sensor_lateral,
        contact_probe: Ball::new(c.body.radius + s.contact_margin),
        head_on_sin: libm::sinf(s.contact_head_on),
    }
}
