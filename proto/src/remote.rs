//! Zenoh key expressions and the messages of remote brains (docs/PROTOCOL.md): where a brain
//! attaches, receives frames, answers state queries, and what the server tells it at attach.
//! Every message is signed with the session's attach key ([`crate::attach`]).

use crate::brain::BrainParams;
use serde::{Deserialize, Serialize};

/// Root of every key of session `session`.
pub fn session_prefix(session: &str) -> String {
    format!("swarmstep/{session}")
}

/// Liveliness token a brain declares while it serves `robot` (attach = put, detach = delete).
pub fn alive_key(session: &str, robot: &str) -> String {
    format!("swarmstep/{session}/{robot}/alive")
}

/// Queryable of the brain: the query payload is a `SensorFrame`, the reply a `MotorCommand`.
pub fn tick_key(session: &str, robot: &str) -> String {
    format!("swarmstep/{session}/{robot}/tick")
}

/// Queryable of the brain: its state (`?what=digest` → [`StateDigest`], `?what=snapshot[;trace=NAME]`
/// → `BrainSnapshot`).
pub fn state_key(session: &str, robot: &str) -> String {
    format!("swarmstep/{session}/{robot}/state")
}

/// Queryable of the server: the [`BrainSetup`] of `robot`.
pub fn setup_key(session: &str, robot: &str) -> String {
    format!("swarmstep/{session}/{robot}/setup")
}

/// Queryable of the brain: the server's attach check ([`AttachCheck`] → [`AttachAnswer`]), by
/// which a brain proves it holds the attach key before it counts as attached.
pub fn attach_key(session: &str, robot: &str) -> String {
    format!("swarmstep/{session}/{robot}/attach")
}

/// Liveliness token the server holds while the session exists.
pub fn session_alive_key(session: &str) -> String {
    format!("swarmstep/{session}/session")
}

/// Robot named by a key under `swarmstep/<session>/<robot>/…`.
pub fn robot_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    match (parts.next(), parts.next(), parts.next()) {
        (Some("swarmstep"), Some(_), Some(robot)) if !robot.is_empty() => Some(robot),
        _ => None,
    }
}

/// The payload of a brain's setup query (signed as [`crate::attach::Kind::Setup`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetupRequest {
    pub protocol_version: u32,
    pub session: String,
    pub robot: String,
}

/// The server's attach check (signed as [`crate::attach::Kind::Attach`]): a fresh challenge a
/// brain answers to prove it holds the session's attach key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttachCheck {
    pub protocol_version: u32,
    pub session: String,
    pub robot: String,
    /// Random hex, new for every check.
    pub challenge: String,
}

/// A brain's answer to an [`AttachCheck`] (signed as [`crate::attach::Kind::AttachReply`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttachAnswer {
    pub protocol_version: u32,
    pub session: String,
    pub robot: String,
    /// The check's `challenge`.
    pub answer: String,
}

/// What the server tells a brain about its robot before the first frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BrainSetup {
    pub protocol_version: u32,
    pub session: String,
    pub robot: String,
    /// Index of the robot in the session (frames and seeds are in this order).
    pub index: usize,
    /// Seed of this robot's brain (derived from the session seed), for brains that draw noise.
    pub seed: u64,
    /// The session's colour order: of `colours` in frames and of `bias` in commands.
    pub colours: Vec<String>,
    /// Parameters of the reference spiking brain.
    pub brain: BrainParams,
    /// The tick the brain's first frame will carry.
    pub tick: u64,
}

/// A brain's answer to `?what=digest`: SHA-256 (hex) over every bit of its state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateDigest {
    pub protocol_version: u32,
    pub robot: String,
    /// Last tick the brain processed, if any.
    pub tick: Option<u64>,
    pub digest: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_name_their_robot() {
        assert_eq!(robot_of_key(&alive_key("s1", "r2")), Some("r2"));
        assert_eq!(robot_of_key(&attach_key("s1", "r2")), Some("r2"));
        assert_eq!(robot_of_key("other/s1/r2"), None);
        let setup = BrainSetup {
            protocol_version: crate::PROTOCOL_VERSION,
            session: "s1".into(),
            robot: "r1".into(),
            index: 0,
            seed: 7,
            colours: vec!["blue".into(), "red".into()],
            brain: BrainParams::default(),
            tick: 3,
        };
        let text = serde_json::to_string(&setup).expect("serialise");
        let back: BrainSetup = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, setup);
    }
}
