//! Events a session emits as it advances: what a user, a recorder or the web page reacts to.

use serde::{Deserialize, Serialize};

/// Something observable that happened at a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// `robot` reached the active target; `chain_index` is its place in the chain.
    TargetReached {
        tick: u64,
        robot: String,
        colour: String,
        chain_index: usize,
    },
    /// The target of `colour` became active.
    TargetActivated {
        tick: u64,
        colour: String,
        chain_index: usize,
    },
    /// The global reward (+1) was delivered to every robot at `tick`: the chain was completed
    /// during the tick before, and the brains get the reward in this tick's frames. `index`
    /// counts rewards from 1 (the session's `rewards` counter is `index` from the next tick on,
    /// and `index` names the reward's row in the history); `cycle_ticks` is the length of the
    /// cycle in robot steps.
    Reward {
        tick: u64,
        index: u32,
        cycle_ticks: u64,
    },
    /// An injected signal was delivered.
    Signal {
        tick: u64,
        value: f32,
        robots: Vec<String>,
    },
    /// A module bias crossed the inactivation current I_ina (`below` = it is now at or under it).
    BiasCrossed {
        tick: u64,
        robot: String,
        colour: String,
        reward_index: u32,
        bias: f64,
        below: bool,
    },
    /// Remote brain `brain` (a brain process's id) attached to `robot`: it answered its lease
    /// query and serves frames from `tick` on.
    BrainAttached {
        tick: u64,
        robot: String,
        #[serde(default)]
        brain: String,
    },
    /// The remote brain `brain` of `robot` detached (closed, killed or lost) at `tick`.
    BrainDetached {
        tick: u64,
        robot: String,
        #[serde(default)]
        brain: String,
    },
    /// Brain `brain` took `robot` over from brain `previous` at `tick`; `previous` is fenced.
    BrainReplaced {
        tick: u64,
        robot: String,
        brain: String,
        previous: String,
    },
}

impl Event {
    /// The tick the event belongs to.
    pub fn tick(&self) -> u64 {
        match self {
            Event::TargetReached { tick, .. }
            | Event::TargetActivated { tick, .. }
            | Event::Reward { tick, .. }
            | Event::Signal { tick, .. }
            | Event::BiasCrossed { tick, .. }
            | Event::BrainAttached { tick, .. }
            | Event::BrainDetached { tick, .. }
            | Event::BrainReplaced { tick, .. } => *tick,
        }
    }
}
