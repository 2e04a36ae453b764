//! Request and response bodies of the API that are not wire types of `swarmstep-proto`.

use crate::hosting::{SeqEvent, Until};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use swarmstep_proto::{NeuronSnapshot, ScenarioConfig, SynapseSnapshot};
use utoipa::{IntoParams, ToSchema};

/// `POST /v1/sessions`: exactly one of `preset` and `config`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateSession {
    /// A shipped scenario (`GET /v1/presets`).
    #[serde(default)]
    pub preset: Option<String>,
    /// A full scenario config (start from `GET /v1/presets/{name}`).
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub config: Option<Box<ScenarioConfig>>,
    /// Seed of the run; default: the scenario's own.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Where robots' brains run, merged over the scenario's own `brains`:
    /// `{"r1": "remote"}` makes r1's brain attach over Zenoh (docs/PROTOCOL.md).
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub brains: Option<std::collections::BTreeMap<String, swarmstep_proto::config::BrainHost>>,
    /// Deadline policy of remote brains: `{"deadline": "wait" | "hold" | "fail", "timeout_ms": 1000}`.
    #[serde(default)]
    pub remote: Option<crate::hosting::RemoteOptions>,
}

/// `POST /v1/sessions/{id}/step`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StepRequest {
    /// Ticks (robot steps) to advance, 1 to the server's limit (100000 by default).
    pub ticks: u64,
}

/// `POST /v1/sessions/{id}/run`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RunRequest {
    /// `{"rewards": N}`, `{"ticks": N}` (total ticks) or `"division_of_labour"`.
    pub until: Until,
    /// Stop anyway at this total tick (a run whose condition never holds must end somewhere).
    #[serde(default)]
    pub max_ticks: Option<u64>,
}

/// `POST /v1/sessions/{id}/signals`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SignalRequest {
    /// In [-1, 1]: 1 is the paper's reward, -1 a punishment.
    pub value: f32,
    /// Robots that receive it; default: every robot (as in the paper).
    #[serde(default)]
    pub robots: Option<Vec<String>>,
    /// Tick whose frame carries it; default: the next tick. Not in the past.
    #[serde(default)]
    pub at_tick: Option<u64>,
}

/// A shipped scenario, in brief.
#[derive(Debug, Serialize, ToSchema)]
pub struct PresetInfo {
    pub name: String,
    pub description: String,
    pub robots: Vec<String>,
    /// The chain, in activation order.
    pub chain: Vec<String>,
    pub seed: u64,
}

/// `?module=&role=` of the neuron list.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct NeuronFilter {
    /// Only neurons of this colour's module (e.g. `blue`).
    pub module: Option<String>,
    /// Only neurons of this role (`contact`, `distance`, `target`, `vision`, `adaptation`,
    /// `interneuron`, `motor`).
    pub role: Option<String>,
}

/// A robot's neurons.
#[derive(Debug, Serialize, ToSchema)]
pub struct NeuronList {
    pub robot: String,
    /// Tick of the last step the brain processed (`null` before the first).
    pub tick: Option<u64>,
    /// Module bias per colour.
    pub bias: BTreeMap<String, f64>,
    #[schema(value_type = Vec<Object>)]
    pub neurons: Vec<NeuronSnapshot>,
}

/// A robot's synapses.
#[derive(Debug, Serialize, ToSchema)]
pub struct SynapseList {
    pub robot: String,
    pub tick: Option<u64>,
    #[schema(value_type = Vec<Object>)]
    pub synapses: Vec<SynapseSnapshot>,
}

/// A robot: its pose, its wheel speeds and its module biases.
#[derive(Debug, Serialize, ToSchema)]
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
#[derive(Debug, Serialize, ToSchema)]
pub struct RewardBias {
    /// Reward index, from 1.
    pub index: u32,
    pub tick: u64,
    /// `bias[robot][colour]`.
    pub bias: BTreeMap<String, BTreeMap<String, f64>>,
}

/// One target reached.
#[derive(Debug, Serialize, ToSchema)]
pub struct ReachView {
    pub tick: u64,
    pub robot: String,
    pub colour: String,
}

/// What a session has recorded: the data behind the paper's figures.
#[derive(Debug, Serialize, ToSchema)]
pub struct HistoryView {
    pub robots: Vec<String>,
    pub colours: Vec<String>,
    /// Bias of every (robot, colour) after every reward (Fig. 5/7).
    pub rewards: Vec<RewardBias>,
    /// Targets reached so far, `[robot][colour]` (Fig. 8 totals).
    pub targets_reached: BTreeMap<String, BTreeMap<String, u32>>,
    /// Every target reached, in order.
    pub reaches: Vec<ReachView>,
    /// Robot steps of every completed cycle.
    pub cycle_lengths: Vec<u64>,
}

/// `?since=&limit=` of the event log.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Only events with a sequence number above this (default 0: from the oldest kept).
    pub since: Option<u64>,
    /// At most this many (default and maximum 10000).
    pub limit: Option<usize>,
}

/// A page of the event log.
#[derive(Debug, Serialize, ToSchema)]
pub struct EventsPage {
    pub events: Vec<SeqEvent>,
    /// Sequence number of the newest event of the session: ask `since` this next time.
    pub last_seq: u64,
}

/// `?since=` of the live stream (or the `Last-Event-ID` header).
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StreamQuery {
    /// Replay the kept events with a sequence number above this before the live ones.
    pub since: Option<u64>,
}

/// One file of an export.
#[derive(Debug, Serialize, ToSchema)]
pub struct ExportFile {
    pub file: String,
    pub contents: String,
    pub url: String,
}

/// `GET /healthz`.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`, or `shutting_down`.
    pub status: String,
    pub version: String,
    pub sessions: usize,
}
