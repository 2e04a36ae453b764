//! The arena: robots, sensors, targets, the chain and the reward, with rapier3d resolving
//! contacts. Sans-IO and deterministic: no clock, no socket, no unseeded randomness.
//!
//! One [`World::advance`] is one robot step: the wheel speeds of every robot are held for
//! `timing.step_seconds`, a tick of `substeps` physics substeps of `timing.physics_dt`. The
//! integration rule (docs/MODEL.md, "The arena's integration rule"):
//! - a robot whose path over the tick cannot come within the contact margin of a wall, an
//!   obstacle or another robot is moved by the closed form of differential drive (`drive`);
//! - every other robot (and every robot that could be pushed into it) is moved by rapier, one
//!   step per substep, with the velocity that keeps it on the same arc until something stops it
//!   (`physics`);
//! - a target is reached at the first instant a target sensor's path enters the active disc,
//!   the path over a substep being the segment between the sensor's positions at the substep's
//!   ends (`reach`), so no reach falls between two samples.
//!
//! [`World::sense`] reads the sensors from the poses the last advance left (or the start poses).
//!
//! Physics: zero gravity, no floor; walls and obstacles are fixed boxes, robots balls (the
//! floor-plane section is the robot's disc) with Y translation and X/Z rotation locked, whose
//! velocity is overwritten every substep from the wheel speeds (so contacts can stop them but
//! never spin them up). Targets are floor discs tested geometrically: they never block anything.

mod drive;
mod geometry;
mod motion;
mod physics;
mod reach;
mod sensors;
mod space;
#[cfg(test)]
mod tests;

use drive::Heading;
use geometry::{Block, unit};
use motion::Scratch;
use physics::Physics;
use rapier3d::math::Vec2;
use rayon::prelude::*;
use space::Grid;
use swarmstep_proto::snapshot::{RobotPose, TargetState};
use swarmstep_proto::{
    ConfigError, Event, MotorCommand, ScenarioConfig, SensorFrame, WorldSnapshot,
};
use swarmstep_sdk::StateHasher;

/// Rounding allowance (m) added to every clearance the closed form relies on.
const SLACK: f32 = 1e-3;

/// How much farther than its own top speed for a tick a robot that rapier moves may end up
/// (m): contacts push at most at the pusher's speed, and rapier's penetration correction adds
/// no more than the few millimetres it removes.
const PUSH_SLACK: f32 = 0.02;

/// Below this many robots the per-robot work of a tick runs on the calling thread (rayon's
/// fan-out costs more than it saves); the results are the same either way.
const PARALLEL_FROM: usize = 64;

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

/// Everything derived once from the config that the per-substep and per-tick code reads.
#[derive(Debug, Clone)]
struct Params {
    radius: f32,
    wheel_base: f32,
    max_speed: f32,
    step_seconds: f32,
    physics_dt: f32,
    substeps: u64,
    /// Distance ray directions `[left, right]` in the body frame (+x = heading).
    distance_dirs: [Vec2; 2],
    distance_range: f32,
    /// Camera ray directions in the body frame, sector-major: left, centre, right.
    camera_dirs: Vec<Vec2>,
    rays_per_sector: usize,
    camera_range: f32,
    /// Target sensors `[left, right]` in the body frame.
    target_sensors: [Vec2; 2],
    /// What is closer than this to the body surface touches it.
    contact_margin: f32,
    /// sin of `contact_head_on`: a contact whose lateral share is below it is head-on.
    head_on_sin: f32,
    /// A robot that rapier moves stays within this of where it started the tick.
    group_reach: f32,
}

/// The arena: physics, robots, targets, chain and reward counter.
pub struct World {
    physics: Physics,
    params: Params,
    /// Walls (left, right, bottom, top) then obstacles in config order.
    blocks: Vec<Block>,
    /// Robot centres bucketed by cell, for the poses the world holds now.
    grid: Grid,
    ids: Vec<String>,
    pos: Vec<Vec2>,
    heading: Vec<Heading>,
    /// Wheel speeds applied during the last tick (m/s), clamped.
    wheels: Vec<[f32; 2]>,
    /// Contact `[left, right]` during the last tick (any substep end).
    contact: Vec<[bool; 2]>,
    /// `touch[i * colours + k]`: target sensors `[left, right]` of robot `i` on target `k`,
    /// which it reached during the last tick.
    touch: Vec<[bool; 2]>,
    colours: Vec<String>,
    /// Chain order.
    chain: Vec<Disc>,
    /// For each config target, its chain index (snapshot order = config order).
    target_order: Vec<usize>,
    tick: u64,
    rewards: u32,
    position: usize,
    cycle_start: u64,
    scratch: Scratch,
    /// Times a robot that rapier moved ended a substep farther from its start than
    /// `group_reach` (the closed form's safety assumption); never expected.
    escapes: u64,
    /// Tests: rapier moves every robot, as if each could touch something.
    #[cfg(test)]
    all_in_rapier: bool,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("tick", &self.tick)
            .field("rewards", &self.rewards)
            .field("chain_position", &self.position)
            .field("robots", &self.ids)
            .finish_non_exhaustive()
    }
}

impl World {
    /// Build the arena from a config; runs [`swarmstep_proto::validate`] first.
    pub fn new(config: &ScenarioConfig) -> Result<World, ConfigError> {
        swarmstep_proto::validate(config)?;
        let params = params(config);

        let (w, h, t) = (
            config.arena.width,
            config.arena.height,
            config.arena.wall_thickness,
        );
        let mut blocks = vec![
            Block::new(
                Vec2::new(-t / 2.0, h / 2.0),
                Vec2::new(t / 2.0, h / 2.0 + t),
                0.0,
            ),
            Block::new(
                Vec2::new(w + t / 2.0, h / 2.0),
                Vec2::new(t / 2.0, h / 2.0 + t),
                0.0,
            ),
            Block::new(
                Vec2::new(w / 2.0, -t / 2.0),
                Vec2::new(w / 2.0 + t, t / 2.0),
                0.0,
            ),
            Block::new(
                Vec2::new(w / 2.0, h + t / 2.0),
                Vec2::new(w / 2.0 + t, t / 2.0),
                0.0,
            ),
        ];
        blocks.extend(config.obstacles.iter().map(|o| {
            Block::new(
                Vec2::new(o.x, o.y),
                Vec2::new(o.width, o.height) / 2.0,
                o.angle,
            )
        }));
        let n = config.robots.len();
        let physics = Physics::new(&blocks, n, params.radius, params.physics_dt);
        let pos: Vec<Vec2> = config.robots.iter().map(|r| Vec2::new(r.x, r.y)).collect();
        // A cell holds every robot a grouping query of one robot needs (see `group`).
        let cell = (params.max_speed * params.step_seconds
            + params.group_reach
            + 2.0 * params.radius
            + params.contact_margin)
            .max(4.0 * params.radius);
        let mut grid = Grid::new(Vec2::new(-t, -t), Vec2::new(w + t, h + t), cell);
        grid.rebuild(&pos);

        let colours = config.chain.clone();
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
            blocks,
            grid,
            ids: config.robots.iter().map(|r| r.id.clone()).collect(),
            pos,
            heading: config
                .robots
                .iter()
                .map(|r| Heading::from_angle(r.heading))
                .collect(),
            wheels: vec![[0.0; 2]; n],
            contact: vec![[false; 2]; n],
            touch: vec![[false; 2]; n * colours.len()],
            colours,
            chain,
            target_order,
            tick: 0,
            rewards: 0,
            position: 0,
            cycle_start: 0,
            scratch: Scratch::default(),
            escapes: 0,
            #[cfg(test)]
            all_in_rapier: false,
        };
        // A robot that starts against a wall feels it in its first frame.
        world.contact = (0..n).map(|i| world.contact_now(i)).collect();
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
        &self.ids
    }

    /// Tick at which the current cycle (chain round) began.
    pub fn cycle_start_tick(&self) -> u64 {
        self.cycle_start
    }

    /// Index in the chain of the active target.
    pub fn chain_position(&self) -> usize {
        self.position
    }

    /// Rapier steps taken so far (one per substep of a tick in which some robot could touch
    /// something; none in a tick in which no robot can).
    pub fn physics_steps(&self) -> u64 {
        self.physics.steps()
    }

    /// The frames of the current tick, one per robot in robot order. `signals` is left empty
    /// for the session to fill.
    pub fn sense(&self) -> Vec<SensorFrame> {
        let mut frames = Vec::new();
        map_robots(self.pos.len(), |i| self.frame(i), &mut frames);
        frames
    }

    /// Apply one command per robot (in robot order) for one robot step: clamp the wheel speeds
    /// to ±`body.max_speed` (NaN → 0, reported by [`SimError::NanCommand`] after the step),
    /// move the robots, record contacts and target reaches, update the chain and push the
    /// events of this tick (they carry the tick being advanced). A count or order mismatch is
    /// refused before anything changes.
    pub fn advance(
        &mut self,
        commands: &[MotorCommand],
        events: &mut Vec<Event>,
    ) -> Result<(), SimError> {
        if commands.len() != self.ids.len() {
            return Err(SimError::CommandCount {
                expected: self.ids.len(),
                got: commands.len(),
            });
        }
        if let Some((index, (cmd, id))) = commands
            .iter()
            .zip(&self.ids)
            .enumerate()
            .find(|(_, (c, id))| &c.robot != *id)
        {
            return Err(SimError::CommandOrder {
                index,
                expected: id.clone(),
                got: cmd.robot.clone(),
            });
        }
        let max = self.params.max_speed;
        let mut nan = Vec::new();
        for (i, cmd) in commands.iter().enumerate() {
            if cmd.left.is_nan() || cmd.right.is_nan() {
                nan.push(self.ids[i].clone());
            }
            self.wheels[i] = [clamp_wheel(cmd.left, max), clamp_wheel(cmd.right, max)];
        }
        self.contact.iter_mut().for_each(|c| *c = [false; 2]);
        self.touch.iter_mut().for_each(|t| *t = [false; 2]);

        let tick = self.tick;
        self.move_robots();
        self.check_reaches(tick, events);
        self.grid.rebuild(&self.pos);
        self.tick += 1;
        if nan.is_empty() {
            Ok(())
        } else {
            Err(SimError::NanCommand { tick, robots: nan })
        }
    }

    /// Every robot's `(x, y, heading)` in robot order, without building a snapshot (the session
    /// records poses every tick).
    pub fn poses(&self) -> impl ExactSizeIterator<Item = (f32, f32, f32)> + '_ {
        self.pos
            .iter()
            .zip(&self.heading)
            .map(|(p, h)| (p.x, p.y, h.angle()))
    }

    /// The arena now: poses, wheel speeds, targets and chain state.
    pub fn snapshot(&self) -> WorldSnapshot {
        let robots = self
            .ids
            .iter()
            .zip(self.poses())
            .zip(&self.wheels)
            .map(|((id, (x, y, heading)), w)| RobotPose {
                id: id.clone(),
                x,
                y,
                heading,
                left: w[0],
                right: w[1],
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

    /// Feed every bit of the arena state that the future depends on: counters, chain, and per
    /// robot its pose, wheel speeds, the contact and touch bits its next frame will carry, and
    /// whether rapier holds its body. (Rapier's internal warm-start caches are not reachable;
    /// they are a function of the same history.)
    pub fn hash_state(&self, h: &mut StateHasher) {
        h.str("world");
        h.u64(self.tick);
        h.u64(u64::from(self.rewards));
        h.u64(self.position as u64);
        h.u64(self.cycle_start);
        let nc = self.colours.len();
        for i in 0..self.ids.len() {
            h.str(&self.ids[i]);
            h.f32(self.pos[i].x);
            h.f32(self.pos[i].y);
            h.f32(self.heading[i].s);
            h.f32(self.heading[i].c);
            h.f32(self.wheels[i][0]);
            h.f32(self.wheels[i][1]);
            h.bool(self.contact[i][0]);
            h.bool(self.contact[i][1]);
            for t in &self.touch[i * nc..(i + 1) * nc] {
                h.bool(t[0]);
                h.bool(t[1]);
            }
            h.bool(self.physics.is_active(i));
        }
    }
}

/// `out = (0..n).map(f)`, spread over rayon's pool from [`PARALLEL_FROM`] robots on: the same
/// values in the same order either way.
fn map_robots<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync + Send, out: &mut Vec<T>) {
    out.clear();
    if n >= PARALLEL_FROM {
        (0..n).into_par_iter().map(f).collect_into_vec(out);
    } else {
        out.extend((0..n).map(f));
    }
}

fn clamp_wheel(v: f32, max: f32) -> f32 {
    if v.is_nan() { 0.0 } else { v.clamp(-max, max) }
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
    let (f, l) = (s.target_sensor_forward, s.target_sensor_lateral);
    Params {
        radius: c.body.radius,
        wheel_base: c.body.wheel_base,
        max_speed: c.body.max_speed,
        step_seconds: c.timing.step_seconds,
        physics_dt: c.timing.physics_dt,
        substeps: swarmstep_proto::validate::substeps(c.timing.step_seconds, c.timing.physics_dt),
        distance_dirs: [unit(s.distance_angle), unit(-s.distance_angle)],
        distance_range: s.distance_range,
        camera_dirs,
        rays_per_sector: n,
        camera_range: s.camera_range,
        target_sensors: [Vec2::new(f, l), Vec2::new(f, -l)],
        contact_margin: s.contact_margin,
        head_on_sin: libm::sinf(s.contact_head_on),
        group_reach: c.body.max_speed * c.timing.step_seconds + PUSH_SLACK,
    }
}
