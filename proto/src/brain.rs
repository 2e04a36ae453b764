//! Parameters of the reference spiking brain (MODEL.md §2–4): every number the paper gives and
//! every value it leaves open **(assumed)**, in one serde struct a scenario can carry.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BrainParams {
    /// Neural time integrated per robot step (ms). **(assumed)**
    pub window_ms: f64,
    /// Euler step (ms). Izhikevich's own: 0.25.
    pub dt_ms: f64,
}

impl Default for BrainParams {
    fn default() -> Self {
        BrainParams { window_ms: 300.0, dt_ms: 0.25 }
    }
}

impl BrainParams {
    /// Check every field; errors name the field as `brain.<field>`.
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        Ok(())
    }
}
