//! Moving the robots through one tick (docs/MODEL.md, "The arena's integration rule"): which
//! robots can touch something and go to rapier (the group), from which substep on, and the
//! closed form for everyone else.
//!
//! Invariant: a robot moved by the closed form is, over the whole tick, farther than the contact
//! margin from every box and from everywhere another robot can get to, so no contact is missed
//! and no contact bit is lost; the group's decision depends only on the state at the start of
//! the tick, never on the order robots are examined in.

use super::drive::{Drive, Heading, Sweep};
use super::geometry::rotate;
use super::{SLACK, World, map_robots, sensors};
use rapier3d::math::Vec2;

/// Why a robot is (or is not) moved by rapier this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(super) enum Membership {
    /// Its path keeps clear of everything: the closed form moves it.
    #[default]
    Free,
    /// Its path may come near a wall or obstacle, but near no robot.
    Blocks,
    /// Its path may come near another robot, or it may be pushed by one rapier moves.
    Robots,
}

/// Per-tick working memory, kept between ticks so a warm tick allocates little.
#[derive(Debug, Default)]
pub(super) struct Scratch {
    pub sweeps: Vec<Sweep>,
    pub membership: Vec<Membership>,
    /// The robots rapier moves this tick, in robot order.
    pub group: Vec<usize>,
    /// Where robot `i` sits in `group`.
    pub slot: Vec<usize>,
    /// Per member: the substep from whose end on rapier moves it (before it, the closed form).
    pub entry: Vec<u64>,
    /// Poses of the group at the end of every substep: `path[k * group.len() + m]`, `k = 0`
    /// the start of the tick; for `k < entry[m]` a placeholder (the closed form is used).
    pub path: Vec<(Vec2, Heading)>,
    /// Per member: the boxes and the other members it may touch this tick.
    near_blocks: Vec<Vec<usize>>,
    near_robots: Vec<Vec<usize>>,
    chord: Vec<(Vec2, f32)>,
}

impl World {
    /// Seconds from the start of the tick to the end of substep `k`.
    pub(super) fn substep_time(&self, k: u64) -> f64 {
        let (t, n) = (f64::from(self.params.step_seconds), self.params.substeps);
        if k == n { t } else { t * k as f64 / n as f64 }
    }

    /// Robot `i`'s pose at the end of substep `k` of the tick just moved (`k = 0`: its start).
    pub(super) fn pose_at_substep(&self, i: usize, k: u64) -> (Vec2, Heading) {
        let sc = &self.scratch;
        let s = &sc.sweeps[i];
        if sc.membership[i] != Membership::Free {
            let m = sc.slot[i];
            if k >= sc.entry[m] {
                return sc.path[k as usize * sc.group.len() + m];
            }
        }
        match k {
            0 => (s.start, s.start_heading),
            k if k == self.params.substeps => (s.end, s.end_heading),
            k => s
                .drive
                .pose_after(s.start, s.start_heading, self.substep_time(k)),
        }
    }

    /// Move every robot through the tick: the closed form for those that cannot touch
    /// anything, rapier for the rest (with their contact bits recorded after every substep).
    pub(super) fn move_robots(&mut self) {
        let n = self.pos.len();
        let prm = &self.params;
        let sweep = |i: usize| {
            let drive = Drive::of_wheels(self.wheels[i], prm.wheel_base);
            Sweep::new(self.pos[i], self.heading[i], drive, prm.step_seconds)
        };
        let mut sweeps = std::mem::take(&mut self.scratch.sweeps);
        map_robots(n, sweep, &mut sweeps);
        self.scratch.sweeps = sweeps;
        self.group();
        for i in 0..n {
            if self.physics.is_active(i) && self.scratch.membership[i] == Membership::Free {
                self.physics.deactivate(i);
            }
        }
        if !self.scratch.group.is_empty() {
            self.step_group();
        }
        for (i, s) in self.scratch.sweeps.iter().enumerate() {
            if self.scratch.membership[i] == Membership::Free {
                self.pos[i] = s.end;
                self.heading[i] = s.end_heading;
            }
        }
    }

    /// Decide which robots rapier moves this tick (`membership`, `group`): those whose path
    /// may come within the contact margin of a box or of another robot's path, and,
    /// repeatedly, those whose path may come within it of where a robot rapier moves can get to
    /// (`group_reach` from its start).
    fn group(&mut self) {
        let sweeps = &self.scratch.sweeps;
        let n = sweeps.len();
        let prm = &self.params;
        let clear = prm.radius + prm.contact_margin + SLACK;
        let pair = 2.0 * prm.radius + prm.contact_margin + SLACK;
        let travel = prm.max_speed * prm.step_seconds;
        let (blocks, grid) = (&self.blocks, &self.grid);
        let seed = |i: usize| {
            let s = &sweeps[i];
            // |start_i − start_j| ≤ |mid_i − mid_j| + half_len_i + half_len_j.
            let q = Vec2::splat(2.0 * travel + pair);
            let mut near_robot = false;
            grid.for_each_in(s.start - q, s.start + q, |j| {
                let o = &sweeps[j];
                near_robot |= j != i && (s.mid - o.mid).length() < s.half_len + o.half_len + pair;
            });
            if near_robot {
                return Membership::Robots;
            }
            let near_block = blocks.iter().any(|b| {
                let (lo, hi) = s.bounds_in(b.centre, b.ux, clear);
                b.overlaps_local(lo, hi, 0.0)
            });
            if near_block {
                Membership::Blocks
            } else {
                Membership::Free
            }
        };
        #[cfg(test)]
        let seed = |i: usize| {
            if self.all_in_rapier {
                Membership::Robots
            } else {
                seed(i)
            }
        };
        let mut membership = std::mem::take(&mut self.scratch.membership);
        map_robots(n, seed, &mut membership);
        let mut queue: Vec<usize> = (0..n)
            .filter(|&i| membership[i] != Membership::Free)
            .collect();
        let q = Vec2::splat(travel + prm.group_reach + pair);
        while let Some(j) = queue.pop() {
            let start = sweeps[j].start;
            grid.for_each_in(start - q, start + q, |i| {
                let s = &sweeps[i];
                if membership[i] != Membership::Robots
                    && i != j
                    && (s.mid - start).length() < s.half_len + prm.group_reach + pair
                {
                    if membership[i] == Membership::Free {
                        queue.push(i);
                    }
                    membership[i] = Membership::Robots;
                }
            });
        }
        self.scratch.group.clear();
        self.scratch
            .group
            .extend((0..n).filter(|&i| membership[i] != Membership::Free));
        self.scratch.membership = membership;
    }

    /// Rapier moves the group through the substeps: each member's velocity set to the chord of
    /// its arc before a substep, its pose and contact bits read after it. A member that may
    /// touch only boxes joins at the last substep end its clearance to them cannot have closed
    /// by (clearance ÷ speed); the closed form moves it until then.
    fn step_group(&mut self) {
        let prm = self.params.clone();
        let mut sc = std::mem::take(&mut self.scratch);
        let g = sc.group.len();
        let substeps = prm.substeps;
        sc.slot.resize(self.pos.len(), usize::MAX);
        for (m, &i) in sc.group.iter().enumerate() {
            sc.slot[i] = m;
        }
        // What each member may touch this tick: boxes within its reach, members within twice.
        let reach = prm.group_reach + prm.radius + prm.contact_margin + SLACK;
        sc.near_blocks.resize_with(g, Vec::new);
        sc.near_robots.resize_with(g, Vec::new);
        sc.entry.clear();
        sc.chord.clear();
        for (m, &i) in sc.group.iter().enumerate() {
            let p = self.pos[i];
            let mut gap = f32::INFINITY;
            sc.near_blocks[m].clear();
            for (b, block) in self.blocks.iter().enumerate() {
                let (q, inside) = block.project(p);
                let d = if inside { 0.0 } else { (q - p).length() };
                if d <= reach {
                    sc.near_blocks[m].push(b);
                    gap = gap.min(d);
                }
            }
            let r = Vec2::splat(2.0 * reach);
            sc.near_robots[m].clear();
            let (near, slot, membership) = (&mut sc.near_robots[m], &sc.slot, &sc.membership);
            self.grid.for_each_in(p - r, p + r, |j| {
                if j != i
                    && membership[j] != Membership::Free
                    && (self.pos[j] - p).length() <= 2.0 * reach
                {
                    near.push(slot[j]);
                }
            });
            let drive = sc.sweeps[i].drive;
            let entry = if sc.membership[i] == Membership::Blocks && near.is_empty() {
                let gap = gap - (prm.radius + prm.contact_margin + SLACK);
                let speed = f64::from(drive.v.abs());
                if gap <= 0.0 {
                    0
                } else if speed == 0.0 {
                    substeps
                } else {
                    let t = f64::from(gap) / speed;
                    let k = (t / f64::from(prm.step_seconds) * substeps as f64).floor();
                    (k as u64).min(substeps)
                }
            } else {
                0
            };
            sc.entry.push(entry);
            sc.chord
                .push((drive.chord_velocity(prm.physics_dt), drive.omega));
            if entry == 0 {
                self.physics.activate(i, p, self.heading[i]);
            } else {
                // It joins later, at its closed-form pose then.
                self.physics.deactivate(i);
            }
        }
        let first = sc.entry.iter().copied().min().unwrap_or(substeps);

        sc.path.clear();
        sc.path
            .extend(sc.group.iter().map(|&i| (self.pos[i], self.heading[i])));
        let touch_reach = prm.radius + prm.contact_margin;
        for k in 1..=substeps {
            // Members joining at the end of substep k − 1.
            for (m, &i) in sc.group.iter().enumerate() {
                if sc.entry[m] == k - 1 && k > 1 {
                    let (p, h) = sc.path[(k as usize - 1) * g + m];
                    self.physics.activate(i, p, h);
                }
            }
            if k > first {
                for (m, &i) in sc.group.iter().enumerate() {
                    if sc.entry[m] < k {
                        let (_, h) = sc.path[(k as usize - 1) * g + m];
                        let (u, omega) = sc.chord[m];
                        self.physics.drive(i, rotate(u, h.forward()), omega);
                    }
                }
                self.physics.step();
            }
            for (m, &i) in sc.group.iter().enumerate() {
                let pose = match sc.entry[m] {
                    e if e < k => self.physics.pose(i),
                    e if e == k => {
                        let s = &sc.sweeps[i];
                        s.drive
                            .pose_after(s.start, s.start_heading, self.substep_time(k))
                    }
                    _ => sc.path[m],
                };
                sc.path.push(pose);
            }
            let now = &sc.path[k as usize * g..];
            for (m, &i) in sc.group.iter().enumerate() {
                if sc.entry[m] >= k {
                    continue;
                }
                let (p, h) = now[m];
                if (p - sc.sweeps[i].start).length() > prm.group_reach {
                    self.escapes += 1;
                }
                let blocks = sc.near_blocks[m].iter().map(|&b| self.blocks[b].project(p));
                let robots = sc.near_robots[m]
                    .iter()
                    .map(|&o| sensors::nearest_on_ball(p, now[o].0, prm.radius));
                let bits = sensors::contact_bits(
                    p,
                    h.forward(),
                    touch_reach,
                    prm.head_on_sin,
                    blocks.chain(robots),
                );
                let c = &mut self.contact[i];
                c[0] |= bits[0];
                c[1] |= bits[1];
            }
        }
        let last = &sc.path[substeps as usize * g..];
        for (m, &i) in sc.group.iter().enumerate() {
            (self.pos[i], self.heading[i]) = last[m];
            if sc.entry[m] == substeps {
                // Never joined: the closed form moved it all the tick.
                self.physics.deactivate(i);
            }
        }
        self.scratch = sc;
    }
}
