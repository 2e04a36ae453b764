//! The robot's senses, read from the physics world: contact, distance rays, the three-sector
//! camera and the target sensors' memory.
//!
//! Rays are cast through rapier's query pipeline, which answers from the broad phase as the last
//! step (or `detect_collisions` at construction) left it. Targets have no colliders: the camera
//! meets the active disc with a 2-D ray–circle test and asks rapier only whether a wall, obstacle
//! or robot lies in front of it.

use super::geometry::{left_of, ray_disc, rotate, to_2d, to_3d};
use super::{Params, World};
use rapier3d::math::Pose;
use rapier3d::parry::query::Ray;
use rapier3d::prelude::{PhysicsWorld, QueryFilter, RigidBodyHandle};
use swarmstep_proto::{ColourSense, PROTOCOL_VERSION, SensorFrame};

/// What touches the robot's front now: `[left, right]` relative to its heading; head-on sets
/// both. The contact sensors are front bumpers: a contact on the rear half of the body is not
/// sensed (a robot backing into a wall must not read it as an obstacle ahead, or its avoidance
/// reflex — back up — would pin it there).
pub(super) fn contact(physics: &PhysicsWorld, params: &Params, body: RigidBodyHandle) -> [bool; 2] {
    let Some(rb) = physics.bodies.get(body) else {
        return [false; 2];
    };
    let centre3 = rb.translation();
    let centre = to_2d(centre3);
    let fwd = super::geometry::forward(*rb.rotation());
    let left = left_of(fwd);
    let filter = QueryFilter::default()
        .exclude_sensors()
        .exclude_rigid_body(body);
    let query = physics.query_pipeline_with_filter(filter);
    let mut bits = [false; 2];
    for (_, co) in query.intersect_shape(Pose::from_translation(centre3), &params.contact_probe) {
        let proj = co.shape().project_point(co.position(), centre3, true);
        let d = to_2d(proj.point) - centre;
        let len = d.length();
        if proj.is_inside || len <= f32::EPSILON {
            return [true; 2];
        }
        if d.dot(fwd) < 0.0 {
            continue;
        }
        let lateral = d.dot(left);
        if lateral.abs() <= len * params.head_on_sin {
            bits = [true; 2];
        } else if lateral > 0.0 {
            bits[0] = true;
        } else {
            bits[1] = true;
        }
    }
    bits
}

impl World {
    /// The frame of robot `i` for the current tick.
    pub(super) fn frame(&self, i: usize) -> SensorFrame {
        let robot = &self.robots[i];
        let (p, fwd) = self.pose2(robot.body);
        let filter = QueryFilter::default()
            .exclude_sensors()
            .exclude_rigid_body(robot.body);
        let query = self.physics.query_pipeline_with_filter(filter);
        let prm = &self.params;

        // Distance rays from the body surface; a ray that starts inside something reads 1.
        let distance = prm.distance_dirs.map(|rel| {
            let dir = rotate(rel, fwd);
            let ray = Ray::new(to_3d(p + dir * prm.radius), to_3d(dir));
            match query.cast_ray(&ray, prm.distance_range, true) {
                Some((_, toi)) => (1.0 - toi / prm.distance_range).clamp(0.0, 1.0),
                None => 0.0,
            }
        });

        // Camera on the front surface. A ray counts if it meets the active disc within range
        // and nothing solid comes first.
        let disc = &self.chain[self.position];
        let eye = p + fwd * prm.radius;
        let mut vision = [0.0f32; 3];
        for (sector, v) in vision.iter_mut().enumerate() {
            let rays = &prm.camera_dirs[sector * prm.rays_per_sector..][..prm.rays_per_sector];
            let hits = rays
                .iter()
                .filter(|rel| {
                    let dir = rotate(**rel, fwd);
                    match ray_disc(eye, dir, disc.centre, disc.radius) {
                        Some(t) if t <= prm.camera_range => {
                            let ray = Ray::new(to_3d(eye), to_3d(dir));
                            query.cast_ray(&ray, t, true).is_none()
                        }
                        _ => false,
                    }
                })
                .count();
            *v = hits as f32 / prm.rays_per_sector as f32;
        }

        let colours = self
            .colours
            .iter()
            .enumerate()
            .map(|(k, colour)| ColourSense {
                colour: colour.clone(),
                vision: if k == self.position { vision } else { [0.0; 3] },
                touch: robot.touch[k],
            })
            .collect();

        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: self.tick,
            robot: robot.id.clone(),
            epoch: 0,
            contact: robot.contact,
            distance,
            colours,
            signals: Vec::new(),
        }
    }
}
