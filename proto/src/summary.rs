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
    /// Reward index after which the division of labour first held (if it ever did).
    pub division_of_labour_at: Option<u32>,
    /// Hex SHA-256 of the complete state: bodies, neurons, synapses, biases, chain.
    pub state_hash: String,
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
}

impl Default for CycleStats {
    fn default() -> Self {
        CycleStats {
            completed: 0,
            first5_mean: None,
            last5_mean: None,
            lengths: Vec::new(),
            lengths_every: 1,
        }
    }
}

fn one() -> u64 {
    1
}

fn is_one(n: &u64) -> bool {
    *n == 1
}
