//! The robot's senses, read from the arena's plane geometry: contact, distance rays, the
//! three-sector camera and the target sensors' memory.
//!
//! Rays meet the fixed boxes and the other robots' discs (`space`); targets are floor discs that
//! block nothing: the camera meets the active disc with a ray–circle test and asks only whether a
//! wall, obstacle or robot lies in front of it. Everything is 2-D: the world is flat, walls are
//! taller than robots and rays run in the floor plane.

use super::World;
use super::geometry::{left_of, ray_disc, rotate};
use super::space::Scene;
use rapier3d::math::Vec2;
use swarmstep_proto::{ColourSense, PROTOCOL_VERSION, SensorFrame};

/// What touches a robot's front: `[left, right]` relative to its heading; head-on sets both. The
/// contact sensors are front bumpers: a contact on the rear half of the body is not sensed (a
/// robot backing into a wall must not read it as an obstacle ahead, or its avoidance reflex —
/// back up — would pin it there). `nearest` gives, for each thing near the robot, its point
/// closest to the robot's centre and whether the centre is inside it.
pub(super) fn contact_bits(
    centre: Vec2,
    fwd: Vec2,
    reach: f32,
    head_on_sin: f32,
    nearest: impl IntoIterator<Item = (Vec2, bool)>,
) -> [bool; 2] {
    let left = left_of(fwd);
    let mut bits = [false; 2];
    for (point, inside) in nearest {
        let d = point - centre;
        let len = d.length();
        if len > reach {
            continue;
        }
        if inside || len <= f32::EPSILON {
            return [true; 2];
        }
        if d.dot(fwd) < 0.0 {
            continue;
        }
        let lateral = d.dot(left);
        if lateral.abs() <= len * head_on_sin {
            bits = [true; 2];
        } else if lateral > 0.0 {
            bits[0] = true;
        } else {
            bits[1] = true;
        }
    }
    bits
}

/// The point of the ball at `other` (radius `radius`) closest to `centre`, and whether `centre`
/// is inside it.
pub(super) fn nearest_on_ball(centre: Vec2, other: Vec2, radius: f32) -> (Vec2, bool) {
    let d = other - centre;
    let dist = d.length();
    if dist <= radius {
        return (centre, true);
    }
    (other - d * (radius / dist), false)
}

impl World {
    fn scene(&self) -> Scene<'_> {
        Scene {
            blocks: &self.blocks,
            grid: &self.grid,
            centres: &self.pos,
            radius: self.params.radius,
        }
    }

    /// Contact bits of robot `i` at the poses the world holds now (against every box and the
    /// robots near it).
    pub(super) fn contact_now(&self, i: usize) -> [bool; 2] {
        let prm = &self.params;
        let scene = self.scene();
        let p = self.pos[i];
        let reach = prm.radius + prm.contact_margin;
        let mut near = Vec::new();
        scene.robots_near(p - Vec2::splat(reach), p + Vec2::splat(reach), i, &mut near);
        let blocks = self.blocks.iter().map(|b| b.project(p));
        let robots = near
            .iter()
            .map(|&j| nearest_on_ball(p, self.pos[j], prm.radius));
        contact_bits(
            p,
            self.heading[i].forward(),
            reach,
            prm.head_on_sin,
            blocks.chain(robots),
        )
    }

    /// The frame of robot `i` for the current tick.
    pub(super) fn frame(&self, i: usize) -> SensorFrame {
        let prm = &self.params;
        let scene = self.scene();
        let (p, fwd) = (self.pos[i], self.heading[i].forward());
        let mut near = Vec::new();

        // Distance rays from the body surface; a ray that starts inside something reads 1.
        let reach = Vec2::splat(prm.radius + prm.distance_range);
        scene.robots_near(p - reach, p + reach, i, &mut near);
        let distance = prm.distance_dirs.map(|rel| {
            let dir = rotate(rel, fwd);
            match scene.cast(p + dir * prm.radius, dir, prm.distance_range, &near) {
                Some(toi) => (1.0 - toi / prm.distance_range).clamp(0.0, 1.0),
                None => 0.0,
            }
        });

        // Camera on the front surface. A ray counts if it meets the active disc within range
        // and nothing solid comes first. The first pass finds the box the rays that meet the
        // disc span, so that the robots which could stand in their way are gathered once.
        let disc = &self.chain[self.position];
        let eye = p + fwd * prm.radius;
        let sees = |rel: &Vec2| {
            let dir = rotate(*rel, fwd);
            ray_disc(eye, dir, disc.centre, disc.radius)
                .filter(|&t| t <= prm.camera_range)
                .map(|t| (dir, t))
        };
        let (mut lo, mut hi, mut any) = (eye, eye, false);
        for (dir, t) in prm.camera_dirs.iter().filter_map(sees) {
            let end = eye + dir * t;
            (lo, hi, any) = (lo.min(end), hi.max(end), true);
        }
        let mut vision = [0.0f32; 3];
        if any {
            scene.robots_near(lo, hi, i, &mut near);
            for (sector, v) in vision.iter_mut().enumerate() {
                let rays = &prm.camera_dirs[sector * prm.rays_per_sector..][..prm.rays_per_sector];
                let clear = rays
                    .iter()
                    .filter_map(sees)
                    .filter(|&(dir, t)| !scene.blocked(eye, dir, t, &near))
                    .count();
                *v = clear as f32 / prm.rays_per_sector as f32;
            }
        }

        let colours = self
            .colours
            .iter()
            .enumerate()
            .map(|(k, colour)| ColourSense {
                colour: colour.clone(),
                vision: if k == self.position { vision } else { [0.0; 3] },
                touch: self.touch[i * self.colours.len() + k],
            })
            .collect();

        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: self.tick,
            robot: self.ids[i].clone(),
            epoch: 0,
            contact: self.contact[i],
            distance,
            colours,
            signals: Vec::new(),
        }
    }
}
