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

/// One recorded pose: robot `robot` at the end of tick `tick`, during cycle `cycle`
/// (cycle 0 is the one before the first reward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePoint {
    pub tick: u64,
    pub cycle: u32,
    pub robot: u32,
    pub x: f32,
    pub y: f32,
    pub heading: f32,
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
    poses: Vec<PosePoint>,
    /// Poses are kept until this many points, then no more (a long session must not grow
    /// without bound); `poses_truncated` tells.
    pose_limit: usize,
    poses_truncated: bool,
}

/// Default cap on recorded pose points (about 24 MB).
pub const DEFAULT_POSE_LIMIT: usize = 1_000_000;

impl History {
    pub fn new(_config: &ScenarioConfig, world: &World) -> History {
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
                }
            }
            Event::Reward { cycle_ticks, .. } => self.cycle_lengths.push(*cycle_ticks),
            _ => {}
        }
    }

    /// Record every robot's pose at the end of the current tick.
    pub(crate) fn record_pose(&mut self, world: &World, cycle: u32) {
        let poses = world.poses();
        if self.poses.len() + poses.len() > self.pose_limit {
            self.poses_truncated = true;
            return;
        }
        let tick = world.tick();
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
