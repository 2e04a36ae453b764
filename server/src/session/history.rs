//! What a session records as it runs: the data behind the paper's figures (biases per reward,
//! targets reached, trajectories per cycle, cycle lengths).
//!
//! *Invariant*: memory is bounded whatever the length of the run. Each series keeps at most
//! [`History::limit`] values: past it, biases per reward, reaches and cycle lengths are
//! decimated (every second entry kept is dropped and from then on only every `2^k`-th entry is
//! recorded, so the kept entries span the whole run evenly, the first always among them), and
//! poses keep the first half of the limit and the latest points. Totals (targets reached per
//! robot and colour, cycles completed, the first and last five cycle lengths) stay exact. What
//! is kept depends only on the order of what happened, so a replay keeps the same.

use std::collections::BTreeMap;
use swarmstep_proto::{Event, ScenarioConfig};

use crate::sim::World;

/// Biases of every (robot, colour) right after reward `index` was applied.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardRow {
    pub index: u32,
    pub tick: u64,
    /// `[robot][colour]`.
    pub bias: Vec<Vec<f64>>,
}

/// One target reached.
#[derive(Debug, Clone, PartialEq)]
pub struct Reach {
    pub tick: u64,
    pub robot: usize,
    pub colour: usize,
    /// Targets of this colour the robot has reached so far, this one included.
    pub count: u32,
}

/// One recorded pose: robot `robot` at the end of tick `tick`, a tick of cycle `cycle`.
///
/// Ticks are numbered as events are: tick N is robot step N, counted from 0, and what happens
/// during its physics (a reach, a reward) carries N. A cycle is counted as `Event::Reward`
/// counts its `cycle_ticks`: cycle c (from 0) holds the ticks from the one after the c-th
/// completed chain up to and including the tick that completes the next one. The start pose
/// (before tick 0) is the config's and is not recorded here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePoint {
    pub tick: u64,
    pub cycle: u32,
    pub robot: u32,
    pub x: f32,
    pub y: f32,
    pub heading: f32,
}

/// A series that keeps at most `limit` entries by decimation: it keeps the entries whose index
/// is a multiple of `every`, and doubles `every` (dropping every second entry it holds) when
/// it would hold more.
#[derive(Debug, Clone)]
struct Sampled<T> {
    kept: Vec<T>,
    every: u64,
    seen: u64,
    limit: usize,
}

impl<T> Sampled<T> {
    fn new(limit: usize) -> Sampled<T> {
        Sampled {
            kept: Vec::new(),
            every: 1,
            seen: 0,
            limit: limit.max(2),
        }
    }

    fn push(&mut self, value: T) {
        if self.seen.is_multiple_of(self.every) {
            self.kept.push(value);
            while self.kept.len() > self.limit {
                let mut i = 0usize;
                self.kept.retain(|_| {
                    i += 1;
                    i % 2 == 1
                });
                self.every *= 2;
            }
        }
        self.seen += 1;
    }

    fn set_limit(&mut self, limit: usize) {
        self.limit = limit.max(2);
    }
}

/// Where the robot steps of one completed cycle went (MODEL.md §5). Each tick of a cycle is
/// charged to the target that was active at its start and classified by the state, in that
/// tick's frame, of the robot that went on to reach that target: `avoid` when its contact or
/// distance sensors report an obstacle, else `travel` when the target is in its camera and its
/// module for that colour is active (bias above I_ina, so its vision responds), else `search`.
/// The three add up to the cycle's length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CyclePhases {
    pub search: u64,
    pub travel: u64,
    pub avoid: u64,
}

/// Recorded history of one session.
#[derive(Debug, Clone)]
pub struct History {
    robots: Vec<String>,
    colours: Vec<String>,
    rewards: Sampled<RewardRow>,
    reaches: Sampled<Reach>,
    /// `[robot][colour]` targets reached.
    reached: Vec<Vec<u32>>,
    /// `[robot][colour]` reward index of the first fall to I_ina or below.
    inactivated: Vec<Vec<Option<u32>>>,
    cycle_lengths: Sampled<u64>,
    /// Aligned with `cycle_lengths` (decimated with it).
    cycle_phases: Sampled<CyclePhases>,
    /// The first five and the last five cycle lengths, whatever the decimation.
    first_cycles: Vec<u64>,
    last_cycles: std::collections::VecDeque<u64>,
    /// Per robot: its phases since the active target was activated.
    segment: Vec<CyclePhases>,
    /// The phases of the cycle running now, from the targets already reached in it.
    running: CyclePhases,
    i_ina: f64,
    /// The first points up to half the limit, then the latest ones.
    poses: Vec<PosePoint>,
    limit: usize,
    poses_truncated: bool,
}

/// Values kept per recorded series by default: about 8 MB of pose points, and as much again for
/// the other series together, at most.
pub const DEFAULT_HISTORY_LIMIT: usize = 250_000;

impl History {
    pub fn new(config: &ScenarioConfig, world: &World) -> History {
        let nr = world.robot_ids().len();
        let nc = world.colours().len();
        let mut h = History {
            robots: world.robot_ids().to_vec(),
            colours: world.colours().to_vec(),
            rewards: Sampled::new(2),
            reaches: Sampled::new(2),
            reached: vec![vec![0; nc]; nr],
            inactivated: vec![vec![None; nc]; nr],
            cycle_lengths: Sampled::new(2),
            cycle_phases: Sampled::new(2),
            first_cycles: Vec::new(),
            last_cycles: std::collections::VecDeque::new(),
            segment: vec![CyclePhases::default(); nr],
            running: CyclePhases::default(),
            i_ina: config.brain.i_ina,
            poses: Vec::new(),
            limit: 0,
            poses_truncated: false,
        };
        h.set_limit(DEFAULT_HISTORY_LIMIT);
        h
    }

    /// Keep at most `limit` values per series from now on (bias values for the biases per
    /// reward, points for the poses, at least two ticks' worth). Set before the first tick.
    pub fn set_limit(&mut self, limit: usize) {
        let cells = (self.robots.len() * self.colours.len()).max(1);
        self.limit = limit.max(2 * self.robots.len()).max(2);
        self.rewards.set_limit(limit / cells);
        self.reaches.set_limit(limit);
        self.cycle_lengths.set_limit(limit);
        self.cycle_phases.set_limit(limit);
    }

    /// Values kept per series at most.
    pub fn limit(&self) -> usize {
        self.limit
    }

    pub fn robots(&self) -> &[String] {
        &self.robots
    }
    pub fn colours(&self) -> &[String] {
        &self.colours
    }
    /// Biases after every reward, or after every `rewards_every()`-th past the limit.
    pub fn rewards(&self) -> &[RewardRow] {
        &self.rewards.kept
    }
    pub fn rewards_every(&self) -> u64 {
        self.rewards.every
    }
    /// Every target reached, or every `reaches_every()`-th past the limit.
    pub fn reaches(&self) -> &[Reach] {
        &self.reaches.kept
    }
    pub fn reaches_every(&self) -> u64 {
        self.reaches.every
    }
    pub fn poses(&self) -> &[PosePoint] {
        &self.poses
    }
    pub fn poses_truncated(&self) -> bool {
        self.poses_truncated
    }
    /// Every completed cycle's length, or every `cycle_lengths_every()`-th past the limit.
    pub fn cycle_lengths(&self) -> &[u64] {
        &self.cycle_lengths.kept
    }
    pub fn cycle_lengths_every(&self) -> u64 {
        self.cycle_lengths.every
    }
    /// Cycles completed.
    pub fn cycles_completed(&self) -> u64 {
        self.cycle_lengths.seen
    }
    /// The lengths of the first five completed cycles and of the last five.
    pub fn first_and_last_cycles(&self) -> (&[u64], Vec<u64>) {
        (
            &self.first_cycles,
            self.last_cycles.iter().copied().collect(),
        )
    }
    /// Where the steps of every completed cycle went, aligned with `cycle_lengths`.
    pub fn cycle_phases(&self) -> &[CyclePhases] {
        &self.cycle_phases.kept
    }

    /// Classify this tick for every robot from its frame (taken at the tick's start), the
    /// chain position `active` at that start and the biases the brains held then.
    pub(crate) fn record_senses(
        &mut self,
        frames: &[swarmstep_proto::SensorFrame],
        active: usize,
        bias: &[Vec<f64>],
    ) {
        for (r, f) in frames.iter().enumerate() {
            let Some(seg) = self.segment.get_mut(r) else {
                continue;
            };
            let obstacle = f.contact.iter().any(|&c| c) || f.distance.iter().any(|&d| d > 0.0);
            let in_view = f
                .colours
                .get(active)
                .is_some_and(|c| c.vision.iter().any(|&v| v > 0.0));
            let able = bias
                .get(r)
                .and_then(|b| b.get(active))
                .is_some_and(|&b| b > self.i_ina);
            if obstacle {
                seg.avoid += 1;
            } else if in_view && able {
                seg.travel += 1;
            } else {
                seg.search += 1;
            }
        }
    }
    pub fn reached(&self, robot: usize, colour: usize) -> u32 {
        self.reached[robot][colour]
    }

    pub fn inactivated_at(&self, robot: usize, colours: &[String]) -> BTreeMap<String, u32> {
        colours
            .iter()
            .zip(&self.inactivated[robot])
            .filter_map(|(c, at)| at.map(|i| (c.clone(), i)))
            .collect()
    }

    pub(crate) fn record_reward(&mut self, index: u32, tick: u64, bias: &[Vec<f64>]) {
        self.rewards.push(RewardRow {
            index,
            tick,
            bias: bias.to_vec(),
        });
    }

    pub(crate) fn record_inactivation(&mut self, robot: usize, colour: usize, reward: u32) {
        let slot = &mut self.inactivated[robot][colour];
        if slot.is_none() {
            *slot = Some(reward);
        }
    }

    pub(crate) fn record_event(&mut self, ev: &Event) {
        match ev {
            Event::TargetReached {
                tick,
                robot,
                colour,
                ..
            } => {
                let r = self.robots.iter().position(|x| x == robot);
                let k = self.colours.iter().position(|x| x == colour);
                if let (Some(r), Some(k)) = (r, k) {
                    self.reached[r][k] += 1;
                    self.reaches.push(Reach {
                        tick: *tick,
                        robot: r,
                        colour: k,
                        count: self.reached[r][k],
                    });
                    // The reacher's segment is the target's; every robot starts a new one.
                    let seg = self.segment[r];
                    self.running.search += seg.search;
                    self.running.travel += seg.travel;
                    self.running.avoid += seg.avoid;
                    self.segment
                        .iter_mut()
                        .for_each(|s| *s = CyclePhases::default());
                }
            }
            Event::Reward { cycle_ticks, .. } => {
                self.cycle_lengths.push(*cycle_ticks);
                if self.first_cycles.len() < 5 {
                    self.first_cycles.push(*cycle_ticks);
                }
                if self.last_cycles.len() == 5 {
                    self.last_cycles.pop_front();
                }
                self.last_cycles.push_back(*cycle_ticks);
                self.cycle_phases.push(std::mem::take(&mut self.running));
            }
            _ => {}
        }
    }

    /// Record every robot's pose at the end of tick `tick`, a tick of cycle `cycle`; past the
    /// limit, the oldest half of the points after the first half of the limit make room (whole
    /// ticks).
    pub(crate) fn record_pose(&mut self, world: &World, tick: u64, cycle: u32) {
        let poses = world.poses();
        let n = self.robots.len().max(1);
        if self.poses.len() + n > self.limit {
            self.poses_truncated = true;
            let head = (self.limit / 2) / n * n;
            let tail = self.poses.len().saturating_sub(head);
            let drop = (tail / 2).div_ceil(n).max(1) * n;
            let end = (head + drop).min(self.poses.len());
            self.poses.drain(head..end);
        }
        for (i, (x, y, heading)) in poses.enumerate() {
            self.poses.push(PosePoint {
                tick,
                cycle,
                robot: i as u32,
                x,
                y,
                heading,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sampled_series_keeps_an_even_spread_of_at_most_its_limit() {
        let mut s = Sampled::new(10);
        for i in 0..1000u64 {
            s.push(i);
            assert!(s.kept.len() <= 10);
            assert!(s.kept.iter().all(|v| v % s.every == 0), "{:?}", s.kept);
            assert_eq!(
                s.kept.len() as u64,
                i / s.every + 1,
                "every multiple up to {i}"
            );
        }
        assert_eq!(s.kept[0], 0);
        assert_eq!(s.every, 128);
        assert_eq!(s.seen, 1000);
    }

    #[test]
    fn poses_keep_the_first_half_and_the_latest_within_the_limit() {
        let config = crate::presets::get("paper-sim1").expect("preset");
        let mut exp = crate::session::Experiment::new(config, 1).expect("build");
        exp.limit_history(100);
        for _ in 0..500 {
            exp.step().expect("step");
        }
        let h = exp.history();
        let poses = h.poses();
        assert!(poses.len() <= 100, "{}", poses.len());
        assert!(h.poses_truncated());
        assert_eq!(poses[0].tick, 0, "the start is kept");
        // A pose is numbered by the tick it ends (0-based: the 500th tick is tick 499).
        assert_eq!(
            poses.last().map(|p| p.tick),
            Some(exp.tick() - 1),
            "so is the latest"
        );
        assert!(poses.windows(2).all(|w| w[0].tick <= w[1].tick));
        // Totals stay exact whatever is kept.
        let reached: u32 = (0..2)
            .flat_map(|r| (0..4).map(move |k| (r, k)))
            .map(|(r, k)| h.reached(r, k))
            .sum();
        assert!(reached as usize >= h.reaches().len());
    }
}
