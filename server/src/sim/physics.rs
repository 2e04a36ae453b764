//! Rapier's share of the arena: the fixed boxes and, for each robot that may touch something
//! during a tick, its rigid body. A robot that cannot touch anything is moved by the closed form
//! (`drive`) and its body is disabled, so rapier neither integrates it nor sees it.
//!
//! Invariant: an active body holds exactly the robot's pose (the world reads it back after every
//! substep and activates a body only with the pose the world holds); insertion order is fixed —
//! walls, obstacles, then robots in config order.

use super::drive::Heading;
use super::geometry::{Block, to_2d, to_3d, yaw};
use rapier3d::math::{Pose, Vec2, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, LockedAxes, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
};

/// Half height of walls and obstacles (m): above the robots' radius, so a robot ball meets their
/// sides, never an edge. Nothing is vertical in this world.
const WALL_HALF_HEIGHT: f32 = 0.5;

pub(crate) struct Physics {
    world: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    active: Vec<bool>,
    /// Rapier steps taken so far (all robots' substeps share one step).
    steps: u64,
}

impl Physics {
    /// Zero gravity, no floor; `blocks` as fixed cuboids; one dynamic ball of `radius` per
    /// robot start, disabled until activated.
    pub fn new(blocks: &[Block], robots: usize, radius: f32, dt: f32) -> Physics {
        let mut world = PhysicsWorld {
            gravity: Vec3::ZERO,
            ..PhysicsWorld::default()
        };
        world.integration_parameters.dt = dt;
        for b in blocks {
            let collider = ColliderBuilder::cuboid(b.half.x, WALL_HALF_HEIGHT, b.half.y)
                .position(Pose::from_parts(to_3d(b.centre), yaw(b.angle)))
                .friction(0.0)
                .restitution(0.0);
            world.insert_collider(collider, None);
        }
        let bodies = (0..robots)
            .map(|_| {
                let body = RigidBodyBuilder::dynamic()
                    .locked_axes(
                        LockedAxes::TRANSLATION_LOCKED_Y
                            | LockedAxes::ROTATION_LOCKED_X
                            | LockedAxes::ROTATION_LOCKED_Z,
                    )
                    .can_sleep(false)
                    .enabled(false);
                // A ball, not a cylinder: its section by the floor plane is the same disc, but
                // its contacts are analytic with normals through the centre, so a wall exerts no
                // torque and a head-on push no sideways slide (a cylinder's approximated contacts
                // did both). No friction or bounce: a robot slides along what stops it instead of
                // being spun or thrown back; its own drive is re-imposed every substep anyway.
                let collider = ColliderBuilder::ball(radius).friction(0.0).restitution(0.0);
                world.insert(body, collider).0
            })
            .collect();
        Physics {
            world,
            bodies,
            active: vec![false; robots],
            steps: 0,
        }
    }

    /// Whether robot `i`'s body is in rapier's world (and holds its pose).
    pub fn is_active(&self, i: usize) -> bool {
        self.active[i]
    }

    /// Put robot `i` into rapier's world at `(p, h)`; a body already active keeps the pose
    /// rapier gave it (which is the world's).
    pub fn activate(&mut self, i: usize, p: Vec2, h: Heading) {
        if self.active[i] {
            return;
        }
        if let Some(rb) = self.world.bodies.get_mut(self.bodies[i]) {
            rb.set_position(Pose::from_parts(to_3d(p), h.rotation()), true);
            rb.set_enabled(true);
        }
        self.active[i] = true;
    }

    /// Take robot `i` out of rapier's world: it is moved by the closed form until it is
    /// activated again.
    pub fn deactivate(&mut self, i: usize) {
        if !self.active[i] {
            return;
        }
        if let Some(rb) = self.world.bodies.get_mut(self.bodies[i]) {
            rb.set_enabled(false);
        }
        self.active[i] = false;
    }

    /// Impose a velocity (world frame, m/s) and turn rate (rad/s) on robot `i` for the coming
    /// substep.
    pub fn drive(&mut self, i: usize, velocity: Vec2, omega: f32) {
        if let Some(rb) = self.world.bodies.get_mut(self.bodies[i]) {
            rb.set_linvel(to_3d(velocity), true);
            rb.set_angvel(Vec3::new(0.0, omega, 0.0), true);
        }
    }

    /// One substep of every active body.
    pub fn step(&mut self) {
        self.world.step();
        self.steps += 1;
    }

    /// Robot `i`'s pose as rapier holds it.
    pub fn pose(&self, i: usize) -> (Vec2, Heading) {
        match self.world.bodies.get(self.bodies[i]) {
            Some(rb) => (
                to_2d(rb.translation()),
                Heading::of_rotation(*rb.rotation()),
            ),
            // Bodies are never removed; keep a harmless answer rather than panic.
            None => (Vec2::ZERO, Heading { s: 0.0, c: 1.0 }),
        }
    }

    /// Rapier steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }
}
