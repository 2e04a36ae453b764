//! The chain: which robot reaches the active target during a tick, and when, by a swept test of
//! the target sensors' paths against the disc; the events and the reward that follow.
//!
//! Rule: over substep `k` (from `t_{k−1}` to `t_k`) a target sensor moves along the segment
//! between its positions at the two instants (the closed form's for a robot nothing touches,
//! rapier's for the others). The active target is reached at the earliest instant any sensor's
//! segment enters its disc; ties go to the lower robot index. The touched sensors are the one(s)
//! entering at that instant and any sensor inside the disc at `t_k`. The next target is active
//! from the next robot step on (docs/MODEL.md §6): at most one target is reached per robot step,
//! so every reach is sensed in a frame of its own and every completed chain is its own reward.

use super::drive::Heading;
use super::geometry::{in_disc, rotate, segment_disc_entry};
use super::motion::Membership;
use super::{SLACK, World};
use rapier3d::math::Vec2;
use swarmstep_proto::Event;

/// The first reach of a disc: substep `k`, fraction `u` of it, by `robot`.
#[derive(Debug, Clone, Copy)]
struct Hit {
    k: u64,
    u: f32,
    robot: usize,
    bits: [bool; 2],
}

impl World {
    /// The target sensors' positions `[left, right]` at a pose.
    fn sensors_at(&self, (p, h): (Vec2, Heading)) -> [Vec2; 2] {
        let fwd = h.forward();
        self.params.target_sensors.map(|s| p + rotate(s, fwd))
    }

    /// The earliest reach of chain target `target` during the tick just moved, if any.
    fn first_reach(&self, target: usize) -> Option<Hit> {
        let disc = &self.chain[target];
        let sc = &self.scratch;
        let prm = &self.params;
        let sensor_reach = prm.target_sensors[0].length();
        let mut best: Option<Hit> = None;
        for i in 0..self.pos.len() {
            // The sensors' segments lie within `bound` of `centre` (a disc is convex).
            let s = &sc.sweeps[i];
            let (centre, bound) = if sc.membership[i] != Membership::Free {
                (s.start, prm.group_reach)
            } else {
                (s.mid, s.half_len)
            };
            if (centre - disc.centre).length() > bound + sensor_reach + disc.radius + SLACK {
                continue;
            }
            let last = best.map_or(prm.substeps, |b| b.k);
            let mut prev = self.sensors_at(self.pose_at_substep(i, 0));
            for k in 1..=last {
                let now = self.sensors_at(self.pose_at_substep(i, k));
                let entry =
                    [0, 1].map(|j| segment_disc_entry(prev[j], now[j], disc.centre, disc.radius));
                if let Some(u) = entry.iter().flatten().copied().reduce(f32::min) {
                    let earlier = best.is_none_or(|b| (k, u) < (b.k, b.u));
                    if earlier {
                        let bits = [0, 1].map(|j| {
                            entry[j] == Some(u) || in_disc(now[j], disc.centre, disc.radius)
                        });
                        best = Some(Hit {
                            k,
                            u,
                            robot: i,
                            bits,
                        });
                    }
                    break;
                }
                prev = now;
            }
        }
        best
    }

    /// The reach of the tick just moved, if any: touch bits, events, chain and reward. The target
    /// activated by a reach can be reached from the next tick on.
    pub(super) fn check_reaches(&mut self, tick: u64, events: &mut Vec<Event>) {
        let k = self.position;
        let Some(hit) = self.first_reach(k) else {
            return;
        };
        let touch = &mut self.touch[hit.robot * self.colours.len() + k];
        touch[0] |= hit.bits[0];
        touch[1] |= hit.bits[1];
        events.push(Event::TargetReached {
            tick,
            robot: self.ids[hit.robot].clone(),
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
}
