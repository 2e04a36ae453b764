//! Session hosting: the registry of live sessions and the dedicated driver thread that owns each
//! session's [`Experiment`](crate::session::Experiment).
//!
//! No lock is ever held around a world. Each session's thread owns its experiment outright and is
//! reached only through a command channel, which it reads between ticks, so a query or a pause is
//! answered within one tick while the session runs, and a slow session only ever slows itself.
//! CPU-bound stepping therefore never runs on the tokio workers that serve HTTP. What the API
//! needs without asking the thread (status, tick, rewards) is mirrored in a small per-session
//! [`SessionInfo`] the thread updates after every tick.

mod driver;
mod events;
mod journal;
pub mod priority;
mod registry;

pub use driver::{PublishedBrain, StepOutcome, TickFrame, frame_of};
pub(crate) use driver::{RemoteHost, RemoteSide};
pub use events::{EventLog, SeqEvent};
pub use registry::{Limits, Registry, SessionHandle};

use crate::session::StopCondition;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;
use utoipa::ToSchema;

/// The last tick a session may be asked to reach (run conditions, tick budgets, signals).
pub const MAX_TICK: u64 = 1_000_000_000;

/// Lifecycle of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Created, paused, or done with a step: waits for a request.
    Paused,
    /// Advancing, for a `run` or a `step` request.
    Running,
    /// A run reached its stop condition (`stopped_by` says which). It may go on with a step
    /// or a run to a condition that does not hold yet, or be reset.
    Finished,
    /// A tick failed (`error` says why). Reset to start again.
    Failed,
    /// A remote brain has not attached yet, has detached, or missed its deadline under the
    /// `wait` policy (`reason` says which): the session goes on once it answers.
    WaitingForBrains,
}

/// What a session does when a remote brain misses its deadline (or is detached).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Deadline {
    /// Strict lockstep: the tick waits (status `waiting_for_brains`) until the brain answers.
    #[default]
    Wait,
    /// Apply the brain's last command again (counted in `holds`).
    Hold,
    /// The session fails.
    Fail,
}

/// How a session treats its remote brains (`"remote"` in `POST /v1/sessions`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RemoteOptions {
    pub deadline: Deadline,
    /// How long the server waits for a motor command (ms) before the deadline policy applies.
    pub timeout_ms: u64,
}

impl Default for RemoteOptions {
    fn default() -> Self {
        RemoteOptions {
            deadline: Deadline::Wait,
            timeout_ms: 1000,
        }
    }
}

/// A remote robot's lease, attach state and counters, in `GET /v1/sessions/{id}`
/// (docs/PROTOCOL.md).
#[derive(Debug, Clone, PartialEq, Default, Serialize, ToSchema)]
pub struct BrainStatus {
    /// A brain holds the robot and serves it now: its token is there and it answered its lease
    /// query (a liveliness token alone does not attach).
    pub attached: bool,
    /// Tick from which the brain now attached serves frames.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attached_at_tick: Option<u64>,
    /// The id of the brain process that holds the robot (32 hex digits).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub brain: Option<String>,
    /// The epoch of its lease: it goes up with every new owner and every reset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epoch: Option<u64>,
    /// Commands applied.
    pub replies: u64,
    /// Frames not answered within the deadline (or with no brain to answer).
    pub timeouts: u64,
    /// The owner's answers refused: a signed refusal, a missing command, a wrong tick or
    /// protocol version, non-finite wheels, a digest that is not for the session's tick.
    pub rejects: u64,
    /// Signed answers under an epoch that is not the robot's lease now (a fenced owner, or a
    /// brain that has not taken a reset yet). Never applied.
    pub stale: u64,
    /// Messages that were not the owner's: unsigned, signed with another key, or error replies
    /// (an intruder, a brain given the wrong key). Never applied; they say nothing about the
    /// owner's health.
    pub foreign: u64,
    /// Signed claims for the robot that were refused (it was held by another brain).
    pub refused_claims: u64,
    /// Times the robot was taken over by another brain.
    pub replaced: u64,
    /// Ticks that applied the last command again (`hold` policy).
    pub holds: u64,
    /// Round trip of the brain's tick query over the last 1024 replies (ms).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtt_p50_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtt_p99_ms: Option<f64>,
    /// The last rejection or timeout, in words.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
}

/// When a run stops (`StopCondition` on the wire): `{"rewards": N}`, `{"ticks": N}` (total ticks
/// since the start) or `"division_of_labour"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Until {
    Rewards(u32),
    Ticks(u64),
    DivisionOfLabour,
}

impl From<Until> for StopCondition {
    fn from(u: Until) -> StopCondition {
        match u {
            Until::Rewards(n) => StopCondition::Rewards(n),
            Until::Ticks(n) => StopCondition::Ticks(n),
            Until::DivisionOfLabour => StopCondition::DivisionOfLabour,
        }
    }
}

impl std::fmt::Display for Until {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Until::Rewards(n) => write!(f, "{n} rewards"),
            Until::Ticks(n) => write!(f, "tick {n}"),
            Until::DivisionOfLabour => write!(f, "a division of labour"),
        }
    }
}

/// A session as `GET /v1/sessions/{id}` shows it: readable at any time without asking the
/// session's thread.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SessionInfo {
    pub id: String,
    /// Preset name, or the `name` of the config the session was created from.
    pub preset: String,
    pub seed: u64,
    /// The session's attach key: a remote brain presents it (`swarmstep-brain --key`) to drive
    /// a robot (docs/PROTOCOL.md). Random, 128 bits in hex; not part of the ground state.
    pub attach_key: String,
    pub status: Status,
    /// Why the session is in its status, in words.
    pub reason: String,
    /// Ticks done so far (the next tick to run).
    pub tick: u64,
    /// Rewards delivered to the brains so far.
    pub rewards: u32,
    pub robots: Vec<String>,
    /// Colour order of biases and modules (the chain order).
    pub colours: Vec<String>,
    /// While running: the condition it runs to (a step runs to a tick).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub until: Option<Until>,
    /// While running: the tick budget of the run, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_ticks: Option<u64>,
    /// While a paced run runs: its pace, robot steps per `timing.step_seconds` of wall time
    /// (1.0 is real time). Absent: unpaced (as fast as the machine goes), or not running.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pace: Option<f64>,
    /// When finished: the condition that was reached.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_by: Option<Until>,
    /// When failed: what went wrong.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// With a data dir, when the session's journal cannot be written now (a full or read-only
    /// disk): why. Every mutating request is then refused with 503 `not_durable` until a write
    /// succeeds again.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_durable: Option<String>,
    /// Signals in the session's signal log.
    pub signals: usize,
    /// Whether a full division of labour holds now (MODEL.md §5).
    pub division_of_labour: bool,
    /// Remote brains by robot (empty when every brain is local).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub brains: BTreeMap<String, BrainStatus>,
    /// Deadline policy for remote brains (absent when every brain is local).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remote: Option<RemoteOptions>,
}

/// The data dir as `GET /healthz` reports it.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct DataDirState {
    /// A small file could just be written, flushed and removed there.
    pub writable: bool,
    /// Why not, when it could not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Sessions whose journal cannot be written now (`not_durable` in their status).
    pub not_durable: Vec<String>,
}

/// Why a hosting request was refused; the API maps each to a status code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HostError {
    #[error("no session {0:?}; GET /v1/sessions lists the sessions")]
    NoSession(String),
    /// The request does not fit the session's status (409).
    #[error("{0}")]
    WrongState(String),
    /// A field of the request is invalid (422).
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    #[error("{0} sessions exist, the most this server hosts; DELETE /v1/sessions/{{id}} one first")]
    TooManySessions(usize),
    /// A request asks for more than a limit of the server allows in one piece (413).
    #[error("{field}: {message}")]
    TooLarge { field: String, message: String },
    /// A limit across the server is reached for now (429).
    #[error("{0}")]
    Limit(String),
    #[error(
        "session {0:?} did not answer in time (it is inside a long tick, or restoring); the request was not applied: try again"
    )]
    Busy(String),
    /// The session's journal cannot be written (or the data dir cannot take a new one): the
    /// request was not applied (503).
    #[error("not durable: {0}")]
    NotDurable(String),
    #[error("the server is shutting down")]
    ShuttingDown,
    /// A tick failed: the session is now `failed`.
    #[error("session failed: {0}")]
    SessionFailed(String),
    #[error("internal error: {0}")]
    Internal(String),
}

/// What a session's live stream carries.
#[derive(Debug, Clone)]
pub enum StreamItem {
    Event(Arc<SeqEvent>),
    Frame(Arc<TickFrame>),
    Status(Arc<SessionInfo>),
}
