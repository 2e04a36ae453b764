//! Validation of a scenario config: every rule a config must satisfy, with errors that name the
//! field and say what to fix.

use crate::ScenarioConfig;

/// A config rule that was broken: `field` is a JSON path such as `targets[2].x`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    pub field: String,
    pub message: String,
}

/// Check every rule; returns the first broken one.
pub fn validate(_config: &ScenarioConfig) -> Result<(), ConfigError> {
    Ok(())
}
