//! A session on the HTTP API: its status as `GET /v1/sessions/{id}` shows it (with the remote
//! brains' leases and counters), the bodies that create and drive it (create, step, run, pace,
//! reset, signal) and what a step answers.

use crate::ScenarioConfig;
use crate::config::BrainHost;
use crate::event::Event;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Lifecycle of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// How the holder's tick queries are encoded (`json` or `binary`, as its claim asked).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tick_encoding: Option<crate::wire::TickEncoding>,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Until {
    Rewards(u32),
    Ticks(u64),
    DivisionOfLabour,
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub brains: BTreeMap<String, BrainStatus>,
    /// Deadline policy for remote brains (absent when every brain is local).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remote: Option<RemoteOptions>,
}

/// A session as a client that must not break on another server version reads it: the fields of
/// a [`SessionInfo`] every version shows, typed, and every other field of the answer (`robots`,
/// `colours`, `stopped_by`, `brains`, …) kept as JSON in `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionHead {
    pub id: String,
    pub status: Status,
    /// Why the session is in its status, in words.
    #[serde(default)]
    pub reason: String,
    /// Ticks done so far (the next tick to run).
    pub tick: u64,
    /// Rewards delivered so far.
    pub rewards: u32,
    /// Preset name, or the `name` of the config.
    pub preset: String,
    pub seed: u64,
    /// The key a remote brain presents to drive a robot of this session (docs/PROTOCOL.md).
    #[serde(default)]
    pub attach_key: String,
    #[serde(flatten)]
    pub extra: serde_json::Map<String, serde_json::Value>,
}

/// An event with its sequence number in the session (1, 2, 3, … never reused, also not across a
/// reset), so that a client can ask for what it missed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SeqEvent {
    pub seq: u64,
    /// The event itself, its fields inlined next to `seq` (`type`, `tick`, …).
    #[serde(flatten)]
    pub event: Event,
}

/// The answer to `POST /v1/sessions/{id}/step`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct StepOutcome {
    /// The session's tick after the step.
    pub tick: u64,
    /// Ticks this request advanced (fewer than asked only if it was interrupted).
    pub ticks: u64,
    pub rewards: u32,
    /// Events of those ticks, in order.
    pub events: Vec<SeqEvent>,
    /// Why the step ended early (`paused`, `deleted`, `shutdown`), if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<String>,
    pub session: SessionInfo,
}

/// `POST /v1/sessions`: exactly one of `preset` and `config`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", schema(example = json!({"preset": "paper-sim1", "seed": 7})))]
pub struct CreateSession {
    /// A shipped scenario (`GET /v1/presets`). Left out or a name: `null` is refused.
    #[serde(
        default,
        deserialize_with = "given",
        skip_serializing_if = "Option::is_none"
    )]
    #[cfg_attr(feature = "openapi", schema(example = "paper-sim1"))]
    pub preset: Option<String>,
    /// A full scenario config (start from `GET /v1/presets/{name}`). Left out or a config:
    /// `null` is refused.
    #[serde(
        default,
        deserialize_with = "given",
        skip_serializing_if = "Option::is_none"
    )]
    pub config: Option<Box<ScenarioConfig>>,
    /// Seed of the run; default: the scenario's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Where robots' brains run, merged over the scenario's own `brains`:
    /// `{"r1": "remote"}` makes r1's brain attach over Zenoh (docs/PROTOCOL.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<Object>))]
    pub brains: Option<BTreeMap<String, BrainHost>>,
    /// Deadline policy of remote brains: `{"deadline": "wait" | "hold" | "fail", "timeout_ms": 1000}`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remote: Option<RemoteOptions>,
}

impl CreateSession {
    /// A session of a shipped preset.
    pub fn preset(name: impl Into<String>) -> CreateSession {
        CreateSession {
            preset: Some(name.into()),
            ..CreateSession::default()
        }
    }

    /// A session of a full scenario config.
    pub fn config(config: ScenarioConfig) -> CreateSession {
        CreateSession {
            config: Some(Box::new(config)),
            ..CreateSession::default()
        }
    }

    /// With this seed instead of the scenario's own.
    pub fn seed(mut self, seed: u64) -> CreateSession {
        self.seed = Some(seed);
        self
    }

    /// With `robot`'s brain hosted at `host`.
    pub fn brain(mut self, robot: impl Into<String>, host: BrainHost) -> CreateSession {
        self.brains
            .get_or_insert_with(BTreeMap::new)
            .insert(robot.into(), host);
        self
    }

    /// With this deadline policy for the remote brains.
    pub fn remote(mut self, options: RemoteOptions) -> CreateSession {
        self.remote = Some(options);
        self
    }
}

/// `POST /v1/sessions/{id}/step`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", schema(example = json!({"ticks": 50})))]
pub struct StepRequest {
    /// Ticks (robot steps) to advance, 1 to the server's limit (100000 by default).
    #[cfg_attr(feature = "openapi", schema(minimum = 1))]
    pub ticks: u64,
}

/// `POST /v1/sessions/{id}/run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(
    feature = "openapi",
    schema(example = json!({"until": {"rewards": 40}, "max_ticks": 5000, "pace": 1.0}))
)]
pub struct RunRequest {
    /// `{"rewards": N}`, `{"ticks": N}` (total ticks) or `"division_of_labour"`.
    pub until: Until,
    /// Stop anyway at this total tick (a run whose condition never holds must end somewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_ticks: Option<u64>,
    /// Real-time pacing: robot steps per `timing.step_seconds` of wall time — 1.0 is real time,
    /// 0.25 a quarter of it, 10 ten times it; any positive number. Absent or `null`: unpaced,
    /// as fast as the machine goes. Wall-clock only: it never changes what a tick computes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub pace: Option<f64>,
}

/// `PATCH /v1/sessions/{id}`: what may change while a session runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", schema(example = json!({"pace": 4.0})))]
pub struct SessionPatch {
    /// The pace of the run in progress (as in `POST …/run`); `null`: unpaced from now on.
    /// Required.
    #[serde(
        default,
        deserialize_with = "present",
        skip_serializing_if = "Option::is_none"
    )]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<f64>, exclusive_minimum = 0.0))]
    pub pace: Option<Option<f64>>,
}

/// A field that may be left out but not given as `null`.
fn given<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    T::deserialize(d).map(Some)
}

/// A field that may be `null`: `Some(None)` when given as `null`, `None` when left out.
fn present<'de, D, T>(d: D) -> Result<Option<Option<T>>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<T>::deserialize(d).map(Some)
}

/// `POST /v1/sessions/{id}/reset` (the body may be left out).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", schema(example = json!({"seed": 7})))]
pub struct ResetRequest {
    /// Reset under this seed instead of the session's own (the session's seed becomes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

/// `POST /v1/sessions/{id}/signals`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
#[cfg_attr(feature = "openapi", schema(example = json!({"value": -1.0, "robots": ["r1"]})))]
pub struct SignalRequest {
    /// In [-1, 1]: 1 is the paper's reward, -1 a punishment.
    #[cfg_attr(feature = "openapi", schema(minimum = -1.0, maximum = 1.0))]
    pub value: f32,
    /// Robots that receive it; default: every robot (as in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<Vec<String>>,
    /// Tick whose frame carries it; default: the next tick. Not in the past.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at_tick: Option<u64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finished session as the server writes it.
    fn info() -> SessionInfo {
        serde_json::from_value(serde_json::json!({
            "id": "s1", "preset": "paper-sim1", "seed": 7, "attach_key": "00".repeat(16),
            "status": "finished", "reason": "reached 3 rewards", "tick": 812, "rewards": 3,
            "robots": ["r1", "r2"], "colours": ["blue", "red"], "stopped_by": {"rewards": 3},
            "signals": 0, "division_of_labour": false,
        }))
        .unwrap()
    }

    #[test]
    fn a_session_reads_back_as_written_and_as_its_head() {
        let info = info();
        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(
            serde_json::from_value::<SessionInfo>(json.clone()).unwrap(),
            info
        );
        let head: SessionHead = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(
            (&head.id, head.status, &head.reason, head.tick, head.rewards),
            (&info.id, info.status, &info.reason, info.tick, info.rewards)
        );
        assert_eq!(
            (&head.preset, head.seed, &head.attach_key),
            (&info.preset, info.seed, &info.attach_key)
        );
        // What the head does not type is kept, and nothing is kept twice.
        let mut rest = json.as_object().unwrap().clone();
        for typed in [
            "id",
            "status",
            "reason",
            "tick",
            "rewards",
            "preset",
            "seed",
            "attach_key",
        ] {
            rest.remove(typed);
        }
        assert_eq!(head.extra, rest);
        assert_eq!(head.extra["stopped_by"], serde_json::json!({"rewards": 3}));
    }

    #[test]
    fn request_bodies_leave_out_what_is_not_set() {
        let run = RunRequest {
            until: Until::Ticks(10),
            max_ticks: None,
            pace: None,
        };
        assert_eq!(
            serde_json::to_string(&run).unwrap(),
            r#"{"until":{"ticks":10}}"#
        );
        let create = CreateSession::preset("paper-sim1").brain("r1", BrainHost::Remote);
        assert_eq!(
            serde_json::to_value(&create).unwrap(),
            serde_json::json!({"preset": "paper-sim1", "brains": {"r1": "remote"}})
        );
        // `null` and absent are two answers to a patch: unpaced from now on, and no change.
        let unpaced: SessionPatch = serde_json::from_str(r#"{"pace":null}"#).unwrap();
        assert_eq!(unpaced.pace, Some(None));
        assert_eq!(serde_json::to_string(&unpaced).unwrap(), r#"{"pace":null}"#);
        let absent: SessionPatch = serde_json::from_str("{}").unwrap();
        assert_eq!(absent.pace, None);
    }
}
