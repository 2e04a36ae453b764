//! The HTTP API's own wire shapes (docs/API.md): every body, query string and answer of
//! `swarmstep serve` that is not one of the scenario, snapshot, event, signal or summary types of
//! this crate's other modules. The server writes and reads exactly these types, the typed client
//! (`swarmstep_sdk::http`) reads and writes the same ones, and with feature `openapi` they
//! describe themselves to the server's OpenAPI document: one definition of each shape.
//!
//! By concern: `session` (a session and its status, the bodies that create and drive it, a
//! step's answer), `inspect` (the read-only routes' answers and query strings, the live stream's
//! frame), `meta` (health, the server, presets, the error body). Every type is re-exported here.

mod inspect;
mod meta;
mod session;

pub use inspect::{
    EventsPage, EventsQuery, ExportFile, HistoryView, KeptEvery, NeuronFilter, NeuronList,
    ReachView, RewardBias, RobotView, StreamQuery, SynapseList, TickFrame,
};
pub use meta::{
    DataDirState, ErrorBody, ErrorDetail, Health, LimitsView, PresetInfo, ServerView, ZenohView,
};
pub use session::{
    BrainStatus, CreateSession, Deadline, RemoteOptions, ResetRequest, RunRequest, SeqEvent,
    SessionHead, SessionInfo, SessionPatch, SignalRequest, Status, StepOutcome, StepRequest, Until,
};
