//! Plane geometry of the arena — rays, discs, segments and the fixed boxes — and its mapping onto
//! rapier's 3-D space.
//!
//! The config is top-down 2-D: `x` right, `y` up, headings counter-clockwise from +x. Rapier is
//! Y-up, so the floor plane is XZ and a 2-D point (x, y) lives at (x, 0, −y). With that mapping a
//! rotation by `a` about +Y turns +x towards 2-D +y, i.e. it *is* the counter-clockwise heading
//! `a`, and a positive angular velocity about +Y turns the robot left.

use rapier3d::math::{Rotation, Vec2, Vec3};

/// 2-D floor point → rapier position on the floor plane.
pub(crate) fn to_3d(p: Vec2) -> Vec3 {
    Vec3::new(p.x, 0.0, -p.y)
}

/// Rapier vector → its 2-D floor projection.
pub(crate) fn to_2d(v: Vec3) -> Vec2 {
    Vec2::new(v.x, -v.z)
}

/// Rotation about +Y by the counter-clockwise heading `angle` (rad). `libm` trig, so that the
/// bits are the same on every platform.
pub(crate) fn yaw(angle: f32) -> Rotation {
    let half = 0.5 * angle;
    Rotation::from_xyzw(0.0, libm::sinf(half), 0.0, libm::cosf(half))
}

/// Heading angle (rad, counter-clockwise from +x, in (−π, π]) of a 2-D direction.
pub(crate) fn heading_of(dir: Vec2) -> f32 {
    libm::atan2f(dir.y, dir.x)
}

/// The unit vector at `angle` (rad) counter-clockwise from +x.
pub(crate) fn unit(angle: f32) -> Vec2 {
    Vec2::new(libm::cosf(angle), libm::sinf(angle))
}

/// Left-hand normal of a direction (90° counter-clockwise).
pub(crate) fn left_of(dir: Vec2) -> Vec2 {
    Vec2::new(-dir.y, dir.x)
}

/// `rel` given in a body frame whose +x is `fwd`, expressed in the world.
pub(crate) fn rotate(rel: Vec2, fwd: Vec2) -> Vec2 {
    Vec2::new(fwd.x * rel.x - fwd.y * rel.y, fwd.y * rel.x + fwd.x * rel.y)
}

/// Distance along the ray `origin + t·dir` (`dir` a unit vector) to the first point of the disc
/// (`centre`, `radius`); 0 if the origin is inside it, `None` if the ray misses it.
pub(crate) fn ray_disc(origin: Vec2, dir: Vec2, centre: Vec2, radius: f32) -> Option<f32> {
    let m = origin - centre;
    let c = m.length_squared() - radius * radius;
    if c <= 0.0 {
        return Some(0.0);
    }
    let b = m.dot(dir);
    if b >= 0.0 {
        return None; // outside and pointing away
    }
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    // `sqrt` is correctly rounded by IEEE-754, hence deterministic.
    Some(-b - disc.sqrt())
}

/// Whether `p` lies in the closed disc.
pub(crate) fn in_disc(p: Vec2, centre: Vec2, radius: f32) -> bool {
    (p - centre).length_squared() <= radius * radius
}

/// The first parameter `u` in [0, 1] at which the segment `a + u (b − a)` lies in the closed
/// disc, `None` if it never does: the swept form of [`in_disc`], so a point that crosses the disc
/// between `a` and `b` is not missed. Agrees with `in_disc` at both ends.
pub(crate) fn segment_disc_entry(a: Vec2, b: Vec2, centre: Vec2, radius: f32) -> Option<f32> {
    if in_disc(a, centre, radius) {
        return Some(0.0);
    }
    let d = b - a;
    let m = a - centre;
    let dd = d.length_squared();
    let md = m.dot(d);
    if dd > 0.0 && md < 0.0 {
        let c = m.length_squared() - radius * radius;
        let disc = md * md - dd * c;
        if disc >= 0.0 {
            let u = (-md - disc.sqrt()) / dd;
            if u <= 1.0 {
                return Some(u.max(0.0));
            }
        }
    }
    in_disc(b, centre, radius).then_some(1.0)
}

/// A fixed box of the arena (a wall or an obstacle) as the floor plane cuts it: centre, half
/// extents along its own axes, its angle (rad, counter-clockwise) and its +x axis `ux` (the unit
/// vector at that angle; +y is `left_of(ux)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Block {
    pub centre: Vec2,
    pub half: Vec2,
    pub angle: f32,
    pub ux: Vec2,
}

impl Block {
    pub fn new(centre: Vec2, half: Vec2, angle: f32) -> Block {
        Block {
            centre,
            half,
            angle,
            ux: unit(angle),
        }
    }

    /// `v` (a vector from the centre) in the block's own axes.
    fn in_frame(&self, v: Vec2) -> Vec2 {
        Vec2::new(v.dot(self.ux), v.dot(left_of(self.ux)))
    }

    /// The closest point of the solid box to `p`, and whether `p` is inside it (closed).
    pub fn project(&self, p: Vec2) -> (Vec2, bool) {
        let q = self.in_frame(p - self.centre);
        let c = q.clamp(-self.half, self.half);
        (self.centre + rotate(c, self.ux), c == q)
    }

    /// Distance along the ray `origin + t·dir` (`dir` a unit vector) to the solid box, 0 if the
    /// origin is inside it, `None` if it misses it within `max`.
    pub fn ray(&self, origin: Vec2, dir: Vec2, max: f32) -> Option<f32> {
        let o = self.in_frame(origin - self.centre);
        let d = self.in_frame(dir);
        let (mut lo, mut hi) = (0.0f32, max);
        for (o, d, h) in [(o.x, d.x, self.half.x), (o.y, d.y, self.half.y)] {
            if d == 0.0 {
                if o.abs() > h {
                    return None;
                }
            } else {
                let (t1, t2) = ((-h - o) / d, (h - o) / d);
                lo = lo.max(t1.min(t2));
                hi = hi.min(t1.max(t2));
                if lo > hi {
                    return None;
                }
            }
        }
        Some(lo)
    }

    /// Whether the box, grown by `pad`, overlaps the box `(min, max)` given in this box's frame.
    pub fn overlaps_local(&self, min: Vec2, max: Vec2, pad: f32) -> bool {
        let h = self.half + Vec2::splat(pad);
        min.x <= h.x && max.x >= -h.x && min.y <= h.y && max.y >= -h.y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_turns_x_towards_2d_y() {
        let f = to_2d(yaw(std::f32::consts::FRAC_PI_2) * Vec3::X);
        assert!((f.x).abs() < 1e-6 && (f.y - 1.0).abs() < 1e-6, "{f:?}");
        let h = heading_of(to_2d(yaw(0.7) * Vec3::X));
        assert!((h - 0.7).abs() < 1e-6);
    }

    #[test]
    fn a_segment_that_crosses_a_disc_enters_it() {
        let c = Vec2::new(1.0, 0.0);
        // Both ends outside, the middle inside: sampling the ends misses it.
        let (a, b) = (Vec2::new(0.0, 0.09), Vec2::new(2.0, 0.09));
        assert!(!in_disc(a, c, 0.1) && !in_disc(b, c, 0.1));
        let u = segment_disc_entry(a, b, c, 0.1).expect("crosses");
        let x = 2.0 * u;
        assert!((x - (1.0 - (0.01f32 - 0.0081).sqrt())).abs() < 1e-5, "{x}");
        assert_eq!(
            segment_disc_entry(Vec2::new(0.95, 0.0), b, c, 0.1),
            Some(0.0)
        );
        assert_eq!(
            segment_disc_entry(a, Vec2::new(0.95, 0.0), c, 0.1).map(|u| u > 0.0),
            Some(true)
        );
        assert_eq!(
            segment_disc_entry(Vec2::new(0.0, 0.2), Vec2::new(2.0, 0.2), c, 0.1),
            None
        );
        assert_eq!(
            segment_disc_entry(b, Vec2::new(3.0, 0.0), c, 0.1),
            None,
            "moving away"
        );
        assert_eq!(
            segment_disc_entry(Vec2::new(0.5, 0.0), Vec2::new(0.5, 0.0), c, 0.1),
            None
        );
    }

    #[test]
    fn blocks_project_and_stop_rays() {
        let b = Block::new(Vec2::new(1.0, 1.0), Vec2::new(0.5, 0.1), 0.0);
        assert_eq!(
            b.project(Vec2::new(1.2, 1.05)),
            (Vec2::new(1.2, 1.05), true)
        );
        assert_eq!(b.project(Vec2::new(2.0, 2.0)), (Vec2::new(1.5, 1.1), false));
        assert_eq!(b.ray(Vec2::new(1.0, 0.0), Vec2::Y, 2.0), Some(0.9));
        assert_eq!(b.ray(Vec2::new(1.0, 0.0), Vec2::Y, 0.5), None);
        assert_eq!(b.ray(Vec2::new(1.0, 0.0), -Vec2::Y, 2.0), None);
        assert_eq!(b.ray(Vec2::new(1.0, 1.0), Vec2::X, 2.0), Some(0.0));
        assert_eq!(b.ray(Vec2::new(0.0, 1.2), Vec2::X, 5.0), None);
        // Turned by 90°, the long side is vertical.
        let t = Block::new(
            Vec2::new(1.0, 1.0),
            Vec2::new(0.5, 0.1),
            std::f32::consts::FRAC_PI_2,
        );
        let hit = t
            .ray(Vec2::new(0.0, 1.4), Vec2::X, 5.0)
            .expect("hits the long side");
        assert!((hit - 0.9).abs() < 1e-6, "{hit}");
        let (p, inside) = t.project(Vec2::new(1.0, 2.0));
        assert!(
            !inside && (p - Vec2::new(1.0, 1.5)).length() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn ray_disc_cases() {
        let o = Vec2::ZERO;
        let t = ray_disc(o, Vec2::X, Vec2::new(2.0, 0.0), 0.5).expect("hit");
        assert!((t - 1.5).abs() < 1e-6);
        assert_eq!(ray_disc(o, -Vec2::X, Vec2::new(2.0, 0.0), 0.5), None);
        assert_eq!(ray_disc(o, Vec2::Y, Vec2::new(2.0, 0.0), 0.5), None);
        assert_eq!(ray_disc(o, Vec2::Y, Vec2::new(0.1, 0.0), 0.5), Some(0.0));
    }

    #[test]
    fn rotate_is_a_frame_change() {
        let fwd = unit(std::f32::consts::FRAC_PI_2);
        let w = rotate(Vec2::new(1.0, 1.0), fwd);
        assert!(
            (w.x + 1.0).abs() < 1e-6 && (w.y - 1.0).abs() < 1e-6,
            "{w:?}"
        );
        assert_eq!(left_of(Vec2::X), Vec2::Y);
    }
}
