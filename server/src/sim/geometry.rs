//! Plane geometry of the arena and its mapping onto rapier's 3-D space.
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

/// Unit heading vector of a body's rotation, in 2-D. No trig: rotate +x.
pub(crate) fn forward(rotation: Rotation) -> Vec2 {
    to_2d(rotation * Vec3::X)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_turns_x_towards_2d_y() {
        let f = forward(yaw(std::f32::consts::FRAC_PI_2));
        assert!((f.x).abs() < 1e-6 && (f.y - 1.0).abs() < 1e-6, "{f:?}");
        let h = heading_of(forward(yaw(0.7)));
        assert!((h - 0.7).abs() < 1e-6);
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
