//! What the HTTP API's read-only routes answer over a session (robots, neurons, synapses,
//! history, the event log, exports) with their query strings, and the frame of the live stream.

use super::SeqEvent;
use crate::snapshot::{NeuronSnapshot, SynapseSnapshot, WorldSnapshot};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `?module=&role=` of the neuron list.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::IntoParams))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", into_params(parameter_in = Query))]
pub struct NeuronFilter {
    /// Only neurons of this colour's module (e.g. `blue`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub module: Option<String>,
    /// Only neurons of this role (`contact`, `distance`, `target`, `vision`, `adaptation`,
    /// `interneuron`, `motor`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub role: Option<String>,
}

/// A robot's neurons.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NeuronList {
    pub robot: String,
    /// Tick of the last step the brain processed (`null` before the first).
    pub tick: Option<u64>,
    /// Module bias per colour.
    pub bias: BTreeMap<String, f64>,
    pub neurons: Vec<NeuronSnapshot>,
}

/// A robot's synapses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SynapseList {
    pub robot: String,
    pub tick: Option<u64>,
    pub synapses: Vec<SynapseSnapshot>,
}

/// A robot: its pose, its wheel speeds and its module biases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotView {
    pub id: String,
    pub x: f32,
    pub y: f32,
    pub heading: f32,
    pub left: f32,
    pub right: f32,
    /// Module bias per colour.
    pub bias: BTreeMap<String, f64>,
    /// Colours whose bias is above I_ina.
    pub active_colours: Vec<String>,
}

/// Biases of every robot right after one reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RewardBias {
    /// Reward index, from 1.
    pub index: u32,
    pub tick: u64,
    /// `bias[robot][colour]`.
    pub bias: BTreeMap<String, BTreeMap<String, f64>>,
}

/// One target reached.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ReachView {
    pub tick: u64,
    pub robot: String,
    pub colour: String,
    /// Targets of this colour the robot has reached so far, this one included.
    pub count: u32,
}

/// Which entries of each series are kept: every one (1), or past the history limit every
/// `n`-th (the first, then evenly over the whole run).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct KeptEvery {
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub rewards: u64,
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub reaches: u64,
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub cycle_lengths: u64,
}

/// What a session has recorded: the data behind the paper's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct HistoryView {
    /// The session's tick when this was read: the history holds every tick before it.
    pub tick: u64,
    /// Sequence number of the session's newest event when this was read: a client that follows
    /// the stream appends the events after it (a `reward` adds a row with the biases of the
    /// stream's frame of the tick after it, a `target_reached` a reach).
    pub last_seq: u64,
    pub robots: Vec<String>,
    pub colours: Vec<String>,
    /// Bias of every (robot, colour) after every reward (Fig. 5/7), or after every
    /// `kept_every.rewards`-th.
    pub rewards: Vec<RewardBias>,
    /// Targets reached so far, `[robot][colour]` (Fig. 8 totals; always exact).
    pub targets_reached: BTreeMap<String, BTreeMap<String, u32>>,
    /// Every target reached, in order, or every `kept_every.reaches`-th.
    pub reaches: Vec<ReachView>,
    /// Robot steps of every completed cycle, or of every `kept_every.cycle_lengths`-th.
    pub cycle_lengths: Vec<u64>,
    pub kept_every: KeptEvery,
    /// Cycles completed (always exact).
    pub cycles_completed: u64,
    /// Values each series keeps at most (`swarmstep serve --history-limit`).
    pub limit: usize,
}

/// `?since=&limit=` of the event log.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::IntoParams))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", into_params(parameter_in = Query))]
pub struct EventsQuery {
    /// Only events with a sequence number above this (default 0: from the oldest kept).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub since: Option<u64>,
    /// At most this many (default and maximum 10000).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", param(minimum = 1, maximum = 10000))]
    pub limit: Option<usize>,
}

/// A page of the event log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct EventsPage {
    pub events: Vec<SeqEvent>,
    /// Sequence number of the newest event of the session: ask `since` this next time.
    pub last_seq: u64,
}

/// `?since=` of the live stream (or the `Last-Event-ID` header).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::IntoParams))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", into_params(parameter_in = Query))]
pub struct StreamQuery {
    /// Replay the kept events with a sequence number above this before the live ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub since: Option<u64>,
}

/// One frame of the live stream: the world after a tick and every robot's module biases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TickFrame {
    pub tick: u64,
    pub rewards: u32,
    pub world: WorldSnapshot,
    /// `bias[robot][colour]`.
    pub bias: BTreeMap<String, BTreeMap<String, f64>>,
    /// Colours above I_ina, per robot.
    pub active_colours: BTreeMap<String, Vec<String>>,
}

/// One file of an export.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ExportFile {
    pub file: String,
    pub contents: String,
    pub url: String,
}
