//! Read-only views of state: a brain's neurons and synapses, the arena's bodies and targets.

use serde::{Deserialize, Serialize};

/// Every neuron and plastic synapse of one brain, plus its module biases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrainSnapshot {
    /// Tick of the last step the brain processed (`None` before the first).
    pub tick: Option<u64>,
    /// Colour order of `bias` and of the modules.
    pub colours: Vec<String>,
    /// Module bias `B_k = g_A · V_thresh,k` per colour.
    pub bias: Vec<f64>,
    pub neurons: Vec<NeuronSnapshot>,
    pub synapses: Vec<SynapseSnapshot>,
}

/// One neuron's state at the end of the last step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct NeuronSnapshot {
    /// Stable human-readable name, e.g. `V1_blue`, `MLN`.
    pub name: String,
    /// `contact`, `distance`, `target`, `vision`, `adaptation`, `interneuron`, `motor`.
    pub role: String,
    /// Colour of the S&SM the neuron belongs to, if any.
    pub module: Option<String>,
    /// Membrane potential (mV); for the adaptation neuron T_aN, its eligibility trace.
    pub v: f64,
    /// Recovery variable.
    pub u: f64,
    /// Bias current.
    pub bias: f64,
    /// Input current (sensor + synaptic) at the last integration step.
    pub input: f64,
    pub spikes_last_step: u32,
    pub spikes_total: u64,
    /// Spike times within the last step, in ms from its start.
    #[serde(default)]
    pub spike_times_ms: Vec<f32>,
    /// Membrane potential over the last step, one sample per `trace_dt_ms`; only filled when
    /// one neuron is asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<Vec<f32>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace_dt_ms: Option<f32>,
}

/// One synapse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SynapseSnapshot {
    pub pre: String,
    pub post: String,
    pub weight: f64,
    /// Whether STDP changes it.
    pub plastic: bool,
}

/// The arena at the end of a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct WorldSnapshot {
    pub tick: u64,
    pub rewards: u32,
    /// Index in the chain of the active target.
    pub chain_position: usize,
    pub active_colour: String,
    pub robots: Vec<RobotPose>,
    pub targets: Vec<TargetState>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotPose {
    pub id: String,
    pub x: f32,
    pub y: f32,
    /// Radians, counter-clockwise from +x.
    pub heading: f32,
    /// Wheel speeds applied during the last tick (m/s).
    pub left: f32,
    pub right: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TargetState {
    pub colour: String,
    pub x: f32,
    pub y: f32,
    pub radius: f32,
    pub active: bool,
    /// Place in the chain.
    pub chain_index: usize,
}
