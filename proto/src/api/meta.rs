//! The HTTP API's answers about the server itself (health, `GET /v1/server` with its Zenoh side
//! and limits), the shipped presets in brief, and the one error body every refusal carries.

use serde::{Deserialize, Serialize};

/// The body of every error response.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorDetail {
    /// Stable code: `bad_request`, `invalid_json`, `unsupported_media_type`, `payload_too_large`,
    /// `invalid_field`, `not_found`, `method_not_allowed`, `unauthorized`, `wrong_state`,
    /// `too_many_sessions`, `too_many_subscribers`, `too_large`, `limit`, `busy`, `not_durable`,
    /// `shutting_down`, `session_failed`,
    /// `internal`.
    pub code: String,
    /// What went wrong and what to do about it; names the field at fault.
    pub message: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// A shipped scenario, in brief.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PresetInfo {
    pub name: String,
    pub description: String,
    pub robots: Vec<String>,
    /// The chain, in activation order.
    pub chain: Vec<String>,
    pub seed: u64,
}

/// `GET /healthz`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Health {
    /// `ok`; `degraded` when the data dir takes no writes or a session's journal cannot be
    /// written (`data_dir` says which); `shutting_down`.
    #[cfg_attr(feature = "openapi", schema(pattern = "^(ok|degraded|shutting_down)$"))]
    pub status: String,
    pub version: String,
    pub sessions: usize,
    /// With `--data-dir`: whether it takes writes now, and which sessions are not durable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data_dir: Option<DataDirState>,
}

/// The data dir as `GET /healthz` reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct DataDirState {
    /// A small file could just be written, flushed and removed there.
    pub writable: bool,
    /// Why not, when it could not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Sessions whose journal cannot be written now (`not_durable` in their status).
    pub not_durable: Vec<String>,
}

/// `GET /v1/server`: what a client needs to know of this server.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ServerView {
    pub version: String,
    /// Sessions hosted now.
    pub sessions: usize,
    /// Whether sessions are durable (`--data-dir`): kept as they go, restored after a restart.
    pub durable: bool,
    /// The embedded Zenoh peer remote brains attach to; `null` when the server has none
    /// (`--zenoh off`, or its endpoint could not be opened): sessions with remote brains are
    /// then refused.
    pub zenoh: Option<ZenohView>,
    pub limits: LimitsView,
}

/// The server's Zenoh side, as it was opened.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ZenohView {
    /// Endpoints the peer listens on (`--zenoh`), e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Zenoh routers the peer connects to (`--zenoh-connect`).
    pub connect: Vec<String>,
    /// The endpoint to give a brain (`swarmstep-brain --connect`): the first it listens on,
    /// else the first router. An unspecified host (`0.0.0.0`, `[::]`) stands for any address
    /// of this machine.
    pub brain_endpoint: String,
}

impl ZenohView {
    /// The Zenoh side of a server listening on `listen` and connected to `connect`.
    pub fn new(listen: Vec<String>, connect: Vec<String>) -> Option<ZenohView> {
        let brain_endpoint = listen.first().or(connect.first())?.clone();
        Some(ZenohView {
            listen,
            connect,
            brain_endpoint,
        })
    }
}

/// The limits of `swarmstep serve` a client may run into (docs/API.md, "Limits").
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LimitsView {
    pub max_sessions: usize,
    pub max_robots: usize,
    pub max_neurons_per_brain: usize,
    pub max_remote_brains: usize,
    pub max_subscribers: usize,
    pub max_step_ticks: u64,
    pub max_body_bytes: usize,
}
