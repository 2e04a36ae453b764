//! What a session records as it runs: the data behind the paper's figures (biases per reward,
//! targets reached, trajectories per cycle, cycle lengths).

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
    rewards: Vec<RewardRow>,
    reaches: Vec<Reach>,
    /// `[robot][colour]` targets reached.
    reached: Vec<Vec<u32>>,
    /// `[robot][colour]` reward index of the first fall to I_ina or below.
    inactivated: Vec<Vec<Option<u32>>>,
    cycle_lengths: Vec<u64>,
    cycle_phases: Vec<CyclePhases>,
    /// Per robot: its phases since the active target was activated.
    segment: Vec<CyclePhases>,
    /// The phases of the cycle running now, from the targets already reached in it.
    running: CyclePhases,
    i_ina: f64,
    poses: Vec<PosePoint>,
    /// Poses are kept until this many points, then no more (a long session must not grow
    /// without bound); `poses_truncated` tells.
    pose_limit: usize,
    poses_truncated: bool,
}

/// Default cap on recorded pose points (about 24 MB).
pub const DEFAULT_POSE_LIMIT: usize = 1_000_000;

impl History {
    pub fn new(config: &ScenarioConfig, world: &World) -> History {
        let nr = world.robot_ids().len();
        let nc = world.colours().len();
        History {
            robots: world.robot_ids().to_vec(),
            colours: world.colours().to_vec(),
            rewards: Vec::new(),
            reaches: Vec::new(),
            reached: vec![vec![0; nc]; nr],
            inactivated: vec![vec![None; nc]; nr],
            cycle_lengths: Vec::new(),
            cycle_phases: Vec::new(),
            segment: vec![CyclePhases::default(); nr],
            running: CyclePhases::default(),
            i_ina: config.brain.i_ina,
            poses: Vec::new(),
            pose_limit: DEFAULT_POSE_LIMIT,
            poses_truncated: false,
        }
    }

    pub fn robots(&self) -> &[String] {
        &self.robots
    }
    pub fn colours(&self) -> &[String] {
        &self.colours
    }
    pub fn rewards(&self) -> &[RewardRow] {
        &self.rewards
    }
    pub fn reaches(&self) -> &[Reach] {
        &self.reaches
    }
    pub fn poses(&self) -> &[PosePoint] {
        &self.poses
    }
    pub fn poses_truncated(&self) -> bool {
        self.poses_truncated
    }
    pub fn cycle_lengths(&self) -> &[u64] {
        &self.cycle_lengths
    }
    /// Where the steps of every completed cycle went, aligned with `cycle_lengths`.
    pub fn cycle_phases(&self) -> &[CyclePhases] {
        &self.cycle_phases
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
                self.cycle_phases.push(std::mem::take(&mut self.running));
            }
            _ => {}
        }
    }

    /// Record every robot's pose at the end of tick `tick`, a tick of cycle `cycle`.
    pub(crate) fn record_pose(&mut self, world: &World, tick: u64, cycle: u32) {
        let poses = world.poses();
        if self.poses.len() + poses.len() > self.pose_limit {
            self.poses_truncated = true;
            return;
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
