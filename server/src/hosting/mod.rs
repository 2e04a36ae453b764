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
mod limits;
pub mod priority;
mod registry;

pub use driver::{PublishedBrain, frame_of};
pub(crate) use driver::{RemoteHost, RemoteSide};
pub use events::EventLog;
pub use limits::Limits;
pub use registry::{Registry, SessionHandle, SnapshotError};
// The session's wire shapes, which the threads here fill and the API answers with.
pub use swarmstep_proto::api::{
    BrainStatus, DataDirState, Deadline, RemoteOptions, SeqEvent, SessionInfo, Status, StepOutcome,
    TickFrame, Until,
};

use crate::session::StopCondition;
use std::sync::Arc;

/// The last tick a session may be asked to reach (run conditions, tick budgets, signals).
pub const MAX_TICK: u64 = 1_000_000_000;

impl From<Until> for StopCondition {
    fn from(u: Until) -> StopCondition {
        match u {
            Until::Rewards(n) => StopCondition::Rewards(n),
            Until::Ticks(n) => StopCondition::Ticks(n),
            Until::DivisionOfLabour => StopCondition::DivisionOfLabour,
        }
    }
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
