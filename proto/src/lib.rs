//! Wire types of swarmstep: everything that crosses a process boundary, as plain serde types.
//!
//! This crate does no IO and knows nothing of physics, tokio or HTTP libraries; [`api`] holds the
//! HTTP API's bodies as plain shapes. The server, the SDK and any brain written in another
//! language agree on these shapes; `PROTOCOL_VERSION` names them.

pub mod api;
pub mod attach;
pub mod brain;
pub mod config;
pub mod decode;
pub mod error;
pub mod event;
pub mod frame;
pub mod lease;
pub mod remote;
pub mod replay;
pub mod snapshot;
pub mod summary;
pub mod validate;
pub mod wire;

pub use brain::BrainParams;
pub use config::ScenarioConfig;
pub use error::{ConfigError, DecodeError};
pub use event::Event;
pub use frame::{ColourSense, MotorCommand, SensorFrame, SignalRecord};
pub use snapshot::{BrainSnapshot, NeuronSnapshot, SynapseSnapshot, WorldSnapshot};
pub use summary::{RobotSummary, RunSummary};
pub use validate::validate;

/// Version of the wire protocol. Every frame and command carries it; a peer of another version
/// is refused. Version 2: every remote-brain message is signed with the session's attach key.
/// Version 3: brain processes by id, leases (epochs), one batched tick query per brain, reset and
/// take-over as lease queries. Version 4: every message after the claim signed with the brain's
/// lease key, agreed in the claim ([`lease`]; docs/PROTOCOL.md).
pub const PROTOCOL_VERSION: u32 = 4;
