//! The closed form of differential drive: where a robot holding its wheel speeds is after a given
//! time when nothing touches it, the velocity that makes rapier's straight substep end on the
//! same arc, and the bounds of the path that decide whether a robot can touch anything in a tick.
//!
//! Invariant: every pose here is a function of `f32` inputs through `f64` arithmetic and `libm`
//! trig, rounded once to `f32`, so it has the same bits on every platform.

use super::geometry::{heading_of, rotate};
use rapier3d::math::{Rotation, Vec2};

/// A heading as the half-angle pair `(sin θ/2, cos θ/2)` of the robot's rotation about the
/// vertical: exactly what rapier stores (its quaternion is `(0, s, 0, c)`), so a pose passes to
/// rapier and back without trig and without rounding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Heading {
    pub s: f32,
    pub c: f32,
}

impl Heading {
    /// The counter-clockwise heading `angle` (rad); `libm` trig.
    pub fn from_angle(angle: f32) -> Heading {
        let half = 0.5 * angle;
        Heading {
            s: libm::sinf(half),
            c: libm::cosf(half),
        }
    }

    /// The heading of a rotation about +Y (rapier's X and Z rotations are locked, so its other
    /// components are zero).
    pub fn of_rotation(rotation: Rotation) -> Heading {
        Heading {
            s: rotation.y,
            c: rotation.w,
        }
    }

    /// The rotation about +Y that rapier stores for this heading.
    pub fn rotation(self) -> Rotation {
        Rotation::from_xyzw(0.0, self.s, 0.0, self.c)
    }

    /// Unit heading vector in the floor plane (+x rotated by θ), as rapier's rotation of +x
    /// computes it.
    pub fn forward(self) -> Vec2 {
        Vec2::new(1.0 - 2.0 * self.s * self.s, 2.0 * self.s * self.c)
    }

    /// Heading angle (rad, counter-clockwise from +x, in (−π, π]).
    pub fn angle(self) -> f32 {
        heading_of(self.forward())
    }
}

/// Forward speed and turn rate of a robot holding its wheel speeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Drive {
    /// m/s along the heading.
    pub v: f32,
    /// rad/s, counter-clockwise.
    pub omega: f32,
}

/// `sin h / h`, accurate near 0.
fn sinc(h: f64, sin_h: f64) -> f64 {
    if h.abs() < 1e-4 {
        1.0 - h * h / 6.0
    } else {
        sin_h / h
    }
}

impl Drive {
    /// The drive of wheel speeds `[left, right]` (m/s) on a wheel base (m).
    pub fn of_wheels(wheels: [f32; 2], wheel_base: f32) -> Drive {
        let [l, r] = wheels;
        Drive {
            v: 0.5 * (l + r),
            omega: (r - l) / wheel_base,
        }
    }

    /// The pose `t` seconds after `(p, h)`, nothing touching. With the half turn `η = ω t / 2`
    /// the centre moves along the chord of its arc — length `v t · sin η / η`, direction
    /// `θ + η` — and the heading turns by `2η`: one `sin` and one `cos`.
    pub fn pose_after(self, p: Vec2, h: Heading, t: f64) -> (Vec2, Heading) {
        let half = 0.5 * f64::from(self.omega) * t;
        let (sh, ch) = (libm::sin(half), libm::cos(half));
        let len = f64::from(self.v) * t * sinc(half, sh);
        let (s0, c0) = (f64::from(h.s), f64::from(h.c));
        let (fx, fy) = (1.0 - 2.0 * s0 * s0, 2.0 * s0 * c0);
        let (dx, dy) = (fx * ch - fy * sh, fy * ch + fx * sh);
        let p = Vec2::new(
            (f64::from(p.x) + len * dx) as f32,
            (f64::from(p.y) + len * dy) as f32,
        );
        let (s, c) = (s0 * ch + c0 * sh, c0 * ch - s0 * sh);
        let n = (s * s + c * c).sqrt();
        (
            p,
            Heading {
                s: (s / n) as f32,
                c: (c / n) as f32,
            },
        )
    }

    /// The velocity, in the body frame at the start of a substep of `dt` seconds, whose straight
    /// motion over the substep ends where the arc does (the chord over `dt`). Imposed on a robot
    /// that rapier moves, it keeps a robot that touches nothing on the closed-form arc.
    pub fn chord_velocity(self, dt: f32) -> Vec2 {
        let half = 0.5 * f64::from(self.omega) * f64::from(dt);
        let (sh, ch) = (libm::sin(half), libm::cos(half));
        let speed = f64::from(self.v) * sinc(half, sh);
        Vec2::new((speed * ch) as f32, (speed * sh) as f32)
    }
}

/// The path of a robot's centre over one tick if nothing touches it, and bounds of that path.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sweep {
    pub drive: Drive,
    pub start: Vec2,
    pub start_heading: Heading,
    pub mid: Vec2,
    pub end: Vec2,
    pub end_heading: Heading,
    /// Half the path's length: every point of the path lies within this of `mid`.
    pub half_len: f32,
    /// How far the path strays from the two chords start–mid and mid–end: the path lies in the
    /// box of its three points grown by this.
    pub bulge: f32,
}

impl Sweep {
    /// The tick of `step` seconds from `(p, h)` under `drive`.
    pub fn new(p: Vec2, h: Heading, drive: Drive, step: f32) -> Sweep {
        let t = f64::from(step);
        let (mid, _) = drive.pose_after(p, h, 0.5 * t);
        let (end, end_heading) = drive.pose_after(p, h, t);
        let half_len = 0.5 * drive.v.abs() * step;
        // Each half is an arc of length s = half_len turning by α; its sagitta
        // (s/α)(1 − cos(α/2)) is at most s·α/8 for α ≤ π, and any curve of length s lies within
        // s/2 of one of its ends.
        let alpha = 0.5 * drive.omega.abs() * step;
        let bulge = if alpha <= std::f32::consts::PI {
            half_len * (alpha / 8.0).min(0.5)
        } else {
            0.5 * half_len
        };
        Sweep {
            drive,
            start: p,
            start_heading: h,
            mid,
            end,
            end_heading,
            half_len,
            bulge,
        }
    }

    /// The box `(min, max)` of the path in a frame with origin `origin` and +x axis `ux` (a unit
    /// vector), grown by `pad`.
    pub fn bounds_in(&self, origin: Vec2, ux: Vec2, pad: f32) -> (Vec2, Vec2) {
        let to_local = |p: Vec2| rotate(p - origin, Vec2::new(ux.x, -ux.y));
        let (a, b, c) = (to_local(self.start), to_local(self.mid), to_local(self.end));
        let grow = Vec2::splat(self.bulge + pad);
        (a.min(b).min(c) - grow, a.max(b).max(c) + grow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_turning_closed_forms() {
        let h = Heading::from_angle(0.0);
        let (p, h1) = Drive { v: 0.2, omega: 0.0 }.pose_after(Vec2::ZERO, h, 1.5);
        assert_eq!((p.x, p.y), (0.3, 0.0));
        assert_eq!(h1, h);
        // A quarter circle of radius 0.5 m: from (0, 0) heading +x to (0.5, 0.5) heading +y.
        let omega = std::f32::consts::FRAC_PI_2;
        let (p, h1) = Drive {
            v: 0.5 * omega,
            omega,
        }
        .pose_after(Vec2::ZERO, h, 1.0);
        assert!(
            (p.x - 0.5).abs() < 1e-6 && (p.y - 0.5).abs() < 1e-6,
            "{p:?}"
        );
        assert!((h1.angle() - omega).abs() < 1e-6);
        // Turning on the spot moves nothing.
        let (p, h1) = Drive { v: 0.0, omega: 2.0 }.pose_after(Vec2::new(1.0, 2.0), h, 1.0);
        assert_eq!((p.x, p.y), (1.0, 2.0));
        assert!((h1.angle() - 2.0).abs() < 1e-6);
    }

    #[test]
    fn two_half_steps_make_one_step() {
        let d = Drive {
            v: 0.17,
            omega: -1.3,
        };
        let (p0, h0) = (Vec2::new(0.4, 1.1), Heading::from_angle(2.5));
        let (p1, h1) = d.pose_after(p0, h0, 1.0);
        let (pm, hm) = d.pose_after(p0, h0, 0.5);
        let (p2, h2) = d.pose_after(pm, hm, 0.5);
        assert!((p1 - p2).length() < 1e-6, "{p1:?} {p2:?}");
        assert!((h1.angle() - h2.angle()).abs() < 1e-6);
    }

    #[test]
    fn the_chord_velocity_ends_on_the_arc() {
        let d = Drive {
            v: 0.25,
            omega: 3.0,
        };
        let (p0, h0) = (Vec2::new(1.0, 1.0), Heading::from_angle(-0.7));
        let dt = 0.02;
        let (p1, _) = d.pose_after(p0, h0, f64::from(dt));
        let step = rotate(d.chord_velocity(dt), h0.forward()) * dt;
        assert!((p0 + step - p1).length() < 1e-6);
    }

    #[test]
    fn the_path_lies_in_its_bounds() {
        for (v, omega) in [
            (0.3, 0.0),
            (0.2, 1.0),
            (-0.3, 3.3),
            (0.05, -3.3),
            (0.3, 0.01),
        ] {
            let d = Drive { v, omega };
            let (p0, h0) = (Vec2::new(1.0, 0.5), Heading::from_angle(0.9));
            let s = Sweep::new(p0, h0, d, 1.0);
            let ux = Vec2::new(0.6, 0.8);
            let (lo, hi) = s.bounds_in(Vec2::new(0.2, 0.1), ux, 0.0);
            for k in 0..=100 {
                let (p, _) = d.pose_after(p0, h0, f64::from(k) / 100.0);
                assert!((p - s.mid).length() <= s.half_len + 1e-6, "{v} {omega} {k}");
                let q = rotate(p - Vec2::new(0.2, 0.1), Vec2::new(ux.x, -ux.y));
                assert!(
                    q.x >= lo.x - 1e-6
                        && q.y >= lo.y - 1e-6
                        && q.x <= hi.x + 1e-6
                        && q.y <= hi.y + 1e-6,
                    "{v} {omega} {k}: {q:?} outside {lo:?} {hi:?}"
                );
            }
        }
    }
}
