//! A run's replay bundle (`replay.json`): the ground state of a session — its config with the
//! seed it ran under, its signal log — and where it stood (tick, rewards, state hash), so that
//! `swarmstep replay replay.json` reproduces it bit for bit and says whether it did.

use crate::decode::{self, DecodeError};
use crate::{ScenarioConfig, SignalRecord};
use serde::{Deserialize, Serialize};

/// Version of the bundle's layout; a bundle of another version is refused.
pub const REPLAY_FORMAT: u32 = 1;

/// Everything that reproduces a run, and what the run reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct ReplayBundle {
    /// [`REPLAY_FORMAT`].
    pub format: u32,
    /// The `swarmstep` version that ran it (`swarmstep --version`). Bit-exact results are
    /// promised for the same version; another version's replay says so beside its result.
    pub swarmstep_version: String,
    /// The scenario as the session ran it, every override applied; its `seed` is `seed`.
    pub config: ScenarioConfig,
    /// The seed the run used.
    pub seed: u64,
    /// The injected signal log, in tick order (the automatic end-of-chain rewards are derived,
    /// so not in it).
    pub signals: Vec<SignalRecord>,
    /// Ticks (robot steps) the run had taken.
    pub ticks: u64,
    /// Rewards delivered by then.
    pub rewards: u32,
    /// The run's `state_hash` at `ticks`.
    pub state_hash: String,
    /// Whether `state_hash` covered every brain (a remote brain's digest can be missing); a
    /// replay can be checked against it only when it did.
    pub state_hash_complete: bool,
}

/// A replay bundle from JSON, checked: its format, its config (the same rules as any config),
/// its signal log (each signal's rules, in tick order) and the seed agreeing with the config's.
pub fn decode(bytes: &[u8]) -> Result<ReplayBundle, DecodeError> {
    let b: ReplayBundle = decode::json(bytes)?;
    let bad = |field: &str, message: String| DecodeError::Invalid {
        field: field.to_string(),
        message,
    };
    if b.format != REPLAY_FORMAT {
        return Err(bad(
            "format",
            format!(
                "{} is not a replay bundle format this swarmstep reads (it reads {REPLAY_FORMAT})",
                b.format
            ),
        ));
    }
    crate::validate(&b.config).map_err(|e| bad(&format!("config.{}", e.field), e.message))?;
    if b.config.seed != b.seed {
        return Err(bad(
            "config.seed",
            format!(
                "{} differs from the bundle's seed {}: the config of a replay bundle holds the seed the run used",
                b.config.seed, b.seed
            ),
        ));
    }
    let log = serde_json::to_vec(&b.signals).map_err(|e| bad("signals", e.to_string()))?;
    decode::signal_log(&log).map_err(|e| match e {
        DecodeError::Invalid { field, message } => bad(&format!("signals{field}"), message),
        other => other,
    })?;
    if !decode::is_digest(&b.state_hash) {
        return Err(bad(
            "state_hash",
            "must be 64 lowercase hex digits (a SHA-256)".to_string(),
        ));
    }
    Ok(b)
}
