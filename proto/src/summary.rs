//! The result of a run, as `swarmstep run --json` prints it and `GET /v1/sessions/{id}/summary`
//! returns it. Field names are a stable interface: scripts depend on them.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunSummary {
    pub preset: String,
    pub seed: u64,
    pub rewards: u32,
    pub ticks: u64,
    /// MODEL.md §5: every robot has a non-empty set of active colours, the sets are disjoint and
    /// cover every colour.
    pub division_of_labour: bool,
    /// Rewards delivered when the division of labour first held (`null` if it never did). It
    /// may have been lost again since: see `division_of_labour_held_from`.
    pub division_of_labour_first_at: Option<u32>,
    /// Rewards delivered when the division of labour began to hold without a break up to the
    /// end of the run; `null` when it does not hold at the end.
    pub division_of_labour_held_from: Option<u32>,
    /// Hex SHA-256 of the complete state: bodies, neurons, synapses, biases, chain.
    pub state_hash: String,
    /// Whether `state_hash` covers every brain. A remote brain's digest is taken when the
    /// session stops; where it could not be had, `state_hash` covers the world and the other
    /// brains only, and `state_hash_missing` names the robots left out.
    #[serde(default = "complete")]
    pub state_hash_complete: bool,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub state_hash_missing: Vec<String>,
    /// The split of the colours at the end: how many colours are active (bias above I_ina)
    /// for each robot, in robot order.
    #[serde(default)]
    pub split: Vec<u32>,
    /// Whether the split is even: no robot has more than one colour more than another (2 + 2
    /// of four colours; 3 + 1 is a division of labour, but not an even one).
    #[serde(default)]
    pub split_even: bool,
    pub robots: Vec<RobotSummary>,
    /// Team performance: robot steps per completed cycle.
    pub cycles: CycleStats,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotSummary {
    pub id: String,
    /// Colours whose bias is above I_ina.
    pub active_colours: Vec<String>,
    pub bias: BTreeMap<String, f64>,
    /// Reward index at which each colour's bias first fell to I_ina or below.
    pub inactivated_at: BTreeMap<String, u32>,
    pub targets_reached: BTreeMap<String, u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CycleStats {
    pub completed: u32,
    /// Mean robot steps per cycle over the first five and the last five completed cycles.
    pub first5_mean: Option<f64>,
    pub last5_mean: Option<f64>,
    /// Robot steps of every completed cycle, in order; past the server's history limit, of
    /// every `lengths_every`-th (the first, then evenly over the run).
    pub lengths: Vec<u64>,
    /// 1 unless `lengths` is decimated (then absent from older summaries, which kept all).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub lengths_every: u64,
    /// Where the steps of each completed cycle went, aligned with `lengths` (they add up to
    /// it): each tick is charged to the target active at its start and classified by the state
    /// of the robot that went on to reach it — `avoid` (its contact or distance sensors report
    /// an obstacle), else `travel` (the target is in its camera and its module for the colour
    /// is active), else `search`.
    #[serde(default)]
    pub search: Vec<u64>,
    #[serde(default)]
    pub travel: Vec<u64>,
    #[serde(default)]
    pub avoid: Vec<u64>,
}

impl Default for CycleStats {
    fn default() -> Self {
        CycleStats {
            completed: 0,
            first5_mean: None,
            last5_mean: None,
            lengths: Vec::new(),
            lengths_every: 1,
            search: Vec::new(),
            travel: Vec::new(),
            avoid: Vec::new(),
        }
    }
}

fn one() -> u64 {
    1
}

fn is_one(n: &u64) -> bool {
    *n == 1
}

fn complete() -> bool {
    true
}
