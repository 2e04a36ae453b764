//! Zenoh key expressions and the messages of remote brains (docs/PROTOCOL.md, version 4): a brain
//! process (named by its brain id) claims robots, holds each by a lease (an epoch), gets one
//! batched query per tick with the frames of every robot it holds, and answers lease and state
//! queries. A claim and its reply are signed with the session's attach key ([`crate::attach`]),
//! every other message with the brain's lease key ([`crate::lease`]), over
//! `<session>/<brain>`.

use crate::brain::BrainParams;
use crate::{BrainSnapshot, MotorCommand, SensorFrame};
use serde::{Deserialize, Serialize};

/// Root of every key of session `session`.
pub fn session_prefix(session: &str) -> String {
    format!("swarmstep/{session}")
}

/// Queryable of the server: a brain's [`Claim`] → [`ClaimReply`].
pub fn claim_key(session: &str) -> String {
    format!("swarmstep/{session}/claim")
}

/// Root of the keys of brain `brain` in session `session`.
pub fn brain_prefix(session: &str, brain: &str) -> String {
    format!("swarmstep/{session}/brain/{brain}")
}

/// Liveliness token a brain declares while it serves (attach = put, detach = delete).
pub fn alive_key(session: &str, brain: &str) -> String {
    format!("{}/alive", brain_prefix(session, brain))
}

/// Queryable of the brain: [`LeaseQuery`] → [`LeaseAnswer`].
pub fn lease_key(session: &str, brain: &str) -> String {
    format!("{}/lease", brain_prefix(session, brain))
}

/// Queryable of the brain: [`FrameBatch`] → [`CommandBatch`].
pub fn tick_key(session: &str, brain: &str) -> String {
    format!("{}/tick", brain_prefix(session, brain))
}

/// Queryable of the brain: `?what=digest` → [`DigestBatch`], `?what=snapshot;robot=R[;trace=N]`
/// → [`SnapshotReply`].
pub fn state_key(session: &str, brain: &str) -> String {
    format!("{}/state", brain_prefix(session, brain))
}

/// Where the server puts a [`Rejection`] for the brain: the replies of a tick it refused, and
/// why (a brain subscribes to it to tell its user at once).
pub fn rejected_key(session: &str, brain: &str) -> String {
    format!("{}/rejected", brain_prefix(session, brain))
}

/// Liveliness token the server holds while the session exists.
pub fn session_alive_key(session: &str) -> String {
    format!("swarmstep/{session}/session")
}

/// Protocol version 2's per-robot setup key, still answered (with an error naming version 3) so
/// that an old brain stops with a clear message instead of waiting for ever.
pub fn old_setup_keys(session: &str) -> String {
    format!("swarmstep/{session}/*/setup")
}

/// Brain id named by a key under `swarmstep/<session>/brain/<brain>/…`.
pub fn brain_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some("swarmstep"), Some(_), Some("brain"), Some(brain)) if !brain.is_empty() => {
            Some(brain)
        }
        _ => None,
    }
}

/// Whether `id` is a well-formed brain id: 32 lowercase hex digits.
pub fn is_brain_id(id: &str) -> bool {
    id.len() == 32
        && id
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// A brain's claim of robots (signed as [`crate::attach::Kind::Claim`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    /// The robots to serve (empty with `all`).
    #[serde(default)]
    pub robots: Vec<String>,
    /// Every remote robot of the session.
    #[serde(default)]
    pub all: bool,
    /// Replace the current owners of held robots.
    #[serde(default)]
    pub take_over: bool,
    /// How this brain wants its tick queries and replies encoded (absent: JSON).
    #[serde(default, skip_serializing_if = "TickEncoding::is_json")]
    pub tick_encoding: TickEncoding,
    /// The brain's X25519 public key for this claim, 64 lowercase hex digits
    /// ([`crate::lease`]).
    pub key_share: String,
}

/// The server's answer to a [`Claim`] (signed as [`crate::attach::Kind::ClaimReply`]): one setup
/// per robot, or why not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimReply {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    #[serde(default)]
    pub setups: Vec<BrainSetup>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<Refusal>,
    /// How the server will encode this brain's tick queries (absent: JSON). A brain replies in
    /// the encoding of each query.
    #[serde(default, skip_serializing_if = "TickEncoding::is_json")]
    pub tick_encoding: TickEncoding,
    /// The server's X25519 public key when this reply agrees a new lease key with the brain
    /// ([`crate::lease`]); absent when the brain keeps the one it has, or the claim is refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_share: Option<String>,
}

/// Why a claim was refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Refusal {
    /// `held`, `not_remote` or `bad_claim`.
    pub code: String,
    pub message: String,
}

/// What a brain needs to build the brain of one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrainSetup {
    pub robot: String,
    /// Index of the robot in the session (frames and seeds are in this order).
    pub index: usize,
    /// Seed of this robot's brain (derived from the session seed), for brains that draw noise.
    pub seed: u64,
    /// The session's colour order: of `colours` in frames and of `bias` in commands.
    pub colours: Vec<String>,
    /// Parameters of the reference spiking brain.
    pub brain: BrainParams,
    /// The tick the brain's first frame will carry (the session's tick when this was sent).
    pub tick: u64,
}

/// One robot a brain holds, in a [`LeaseQuery`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lease {
    pub robot: String,
    pub epoch: u64,
    /// Build the robot's brain afresh from this setup (after a reset); `None`: keep it.
    pub setup: Option<BrainSetup>,
}

/// The server's lease query (signed as [`crate::attach::Kind::Lease`]): prove you hold the key,
/// and serve exactly these robots from now on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaseQuery {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    /// Random hex, new for every query.
    pub challenge: String,
    /// `attach`, `reset` or `revoke`, for people; act on `leases`.
    pub reason: String,
    pub leases: Vec<Lease>,
}

/// A brain's answer to a [`LeaseQuery`] (signed as [`crate::attach::Kind::LeaseReply`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaseAnswer {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    /// The query's `challenge`.
    pub answer: String,
    /// The robots the brain now serves: the query's leases.
    pub robots: Vec<String>,
}

/// The frames of one tick for the robots a brain holds (signed as
/// [`crate::attach::Kind::Frame`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameBatch {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    pub tick: u64,
    pub frames: Vec<SensorFrame>,
}

/// A brain's answer to a [`FrameBatch`] (signed as [`crate::attach::Kind::Command`]): a command
/// or a refusal for every frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandBatch {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    pub tick: u64,
    #[serde(default)]
    pub commands: Vec<MotorCommand>,
    #[serde(default)]
    pub refused: Vec<Refused>,
}

/// A brain's refusal of one robot's frame, digest or snapshot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Refused {
    pub robot: String,
    pub epoch: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick: Option<u64>,
    pub message: String,
}

/// Server → brain, put on [`rejected_key`] (signed as `rejection`): the server refused the
/// brain's reply for these robots of `tick` — a refusal of its own, a missing entry, a command
/// that breaks a rule, or a reply it cannot read — and says why in each `message`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rejection {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    pub tick: u64,
    pub rejected: Vec<Refused>,
}

/// One robot's brain digest: SHA-256 (hex) over every bit of its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateDigest {
    pub robot: String,
    pub epoch: u64,
    /// Last tick the brain processed, if any since its setup.
    pub tick: Option<u64>,
    pub digest: String,
}

/// A brain's answer to `?what=digest` (signed as [`crate::attach::Kind::StateReply`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DigestBatch {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    #[serde(default)]
    pub digests: Vec<StateDigest>,
    #[serde(default)]
    pub refused: Vec<Refused>,
}

/// A brain's answer to `?what=snapshot;robot=R` (signed as
/// [`crate::attach::Kind::StateReply`]): the snapshot, or why not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SnapshotReply {
    pub protocol_version: u32,
    pub session: String,
    pub brain: String,
    pub robot: String,
    pub epoch: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snapshot: Option<BrainSnapshot>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

/// The value of parameter `name` in a query's parameters (`a=1;b=2` or `a=1&b=2`).
pub fn parameter<'a>(parameters: &'a str, name: &str) -> Option<&'a str> {
    parameters
        .split([';', '&'])
        .filter_map(|kv| kv.split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// How a brain process's tick queries and their replies are encoded. A brain asks for one in its
/// claim; the server's claim reply says which it will send. Every other message is JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum TickEncoding {
    /// JSON text, as every other message: what a brain that does not ask gets.
    #[default]
    Json,
    /// The layout of [`crate::wire`].
    Binary,
}

impl TickEncoding {
    /// Whether this is the default (for `skip_serializing_if`).
    pub fn is_json(&self) -> bool {
        *self == TickEncoding::Json
    }

    /// The name used on the wire and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            TickEncoding::Json => "json",
            TickEncoding::Binary => "binary",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_name_their_brain() {
        let b = "5d41402abc4b2a76b9719d911017c592";
        assert!(is_brain_id(b));
        assert!(!is_brain_id("5D41402ABC4B2A76B9719D911017C592"));
        assert!(!is_brain_id("r1"));
        assert_eq!(brain_of_key(&alive_key("s1", b)), Some(b));
        assert_eq!(brain_of_key(&tick_key("s1", b)), Some(b));
        assert_eq!(brain_of_key("swarmstep/s1/claim"), None);
        assert_eq!(brain_of_key("other/s1/brain/x/tick"), None);
        assert_eq!(
            parameter("what=snapshot;robot=r1;trace=V1", "robot"),
            Some("r1")
        );
        assert_eq!(parameter("what=digest", "robot"), None);
    }

    #[test]
    fn a_claim_reply_round_trips() {
        let setup = BrainSetup {
            robot: "r1".into(),
            index: 0,
            seed: 7,
            colours: vec!["blue".into(), "red".into()],
            brain: BrainParams::default(),
            tick: 3,
        };
        let reply = ClaimReply {
            protocol_version: crate::PROTOCOL_VERSION,
            session: "s1".into(),
            brain: "5d41402abc4b2a76b9719d911017c592".into(),
            setups: vec![setup],
            refused: None,
            tick_encoding: TickEncoding::Binary,
            key_share: None,
        };
        let text = serde_json::to_string(&reply).expect("serialise");
        let back: ClaimReply = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, reply);
    }
}
