//! Request and response bodies of the API that are not wire types of `swarmstep-proto`, and the
//! error responses the routes share in the OpenAPI document.

use crate::hosting::{SeqEvent, SessionInfo, TickFrame, Until};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use swarmstep_proto::{NeuronSnapshot, ScenarioConfig, SynapseSnapshot};
use utoipa::openapi::extensions::Extensions;
use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Schema, Type};
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder};
use utoipa::{IntoParams, IntoResponses, PartialSchema, ToSchema};

/// One error response: `description`, with the `ErrorBody` shape as JSON.
pub fn error_response(description: &str) -> RefOr<Response> {
    let content = ContentBuilder::new()
        .schema(Some(Ref::from_schema_name("ErrorBody")))
        .build();
    RefOr::T(
        ResponseBuilder::new()
            .description(description)
            .content("application/json", content)
            .build(),
    )
}

fn error_responses(list: &[(&str, &str)]) -> BTreeMap<String, RefOr<Response>> {
    list.iter()
        .map(|(status, description)| (status.to_string(), error_response(description)))
        .collect()
}

const BAD_PATH: &str = "A path parameter is not valid UTF-8 (`bad_request`)";
const BAD_PATH_OR_QUERY: &str = "A path parameter is not valid UTF-8, or (on a route with query parameters) a query parameter is unknown or malformed (`bad_request`)";
const BAD_BODY: &str =
    "The body is not JSON (`invalid_json`), or a path parameter is not valid UTF-8 (`bad_request`)";
const NO_SESSION: &str = "No such session (or robot, neuron, file) (`not_found`)";
const BUSY: &str = "The session did not answer between two ticks in time (`busy`), or the server is stopping (`shutting_down`)";

/// The errors of a route that names a session and asks its thread: a bad path or query
/// parameter (400), no such session or part of it (404), no answer in time (503).
pub struct SessionErrors;

impl IntoResponses for SessionErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[
            ("400", BAD_PATH_OR_QUERY),
            ("404", NO_SESSION),
            ("503", BUSY),
        ])
    }
}

/// The errors of a route that names a session without asking its thread: 400 and 404.
pub struct LookupErrors;

impl IntoResponses for LookupErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[("400", BAD_PATH), ("404", NO_SESSION)])
    }
}

/// The errors of a route that sends a session a JSON body: [`SessionErrors`] and those of the
/// body (not JSON 400, too large 413, not sent as JSON 415, a field wrong 422).
pub struct BodyErrors;

impl IntoResponses for BodyErrors {
    fn responses() -> BTreeMap<String, RefOr<Response>> {
        error_responses(&[
            ("400", BAD_BODY),
            ("404", NO_SESSION),
            (
                "413",
                "The body is larger than the server's limit (`payload_too_large`)",
            ),
            (
                "415",
                "The body is not sent as `Content-Type: application/json` (`unsupported_media_type`)",
            ),
            (
                "422",
                "A field is missing, unknown or of the wrong type, or its value is out of range (`invalid_field`; the message starts with its name)",
            ),
            ("503", BUSY),
        ])
    }
}

/// `POST /v1/sessions`: exactly one of `preset` and `config`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"preset": "paper-sim1", "seed": 7}))]
pub struct CreateSession {
    /// A shipped scenario (`GET /v1/presets`).
    #[serde(default)]
    #[schema(example = "paper-sim1")]
    pub preset: Option<String>,
    /// A full scenario config (start from `GET /v1/presets/{name}`).
    #[serde(default)]
    pub config: Option<Box<ScenarioConfig>>,
    /// Seed of the run; default: the scenario's own.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Where robots' brains run, merged over the scenario's own `brains`:
    /// `{"r1": "remote"}` makes r1's brain attach over Zenoh (docs/PROTOCOL.md).
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub brains: Option<std::collections::BTreeMap<String, swarmstep_proto::config::BrainHost>>,
    /// Deadline policy of remote brains: `{"deadline": "wait" | "hold" | "fail", "timeout_ms": 1000}`.
    #[serde(default)]
    pub remote: Option<crate::hosting::RemoteOptions>,
}

/// `POST /v1/sessions/{id}/step`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"ticks": 50}))]
pub struct StepRequest {
    /// Ticks (robot steps) to advance, 1 to the server's limit (100000 by default).
    #[schema(minimum = 1)]
    pub ticks: u64,
}

/// `POST /v1/sessions/{id}/run`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"until": {"rewards": 40}, "max_ticks": 5000, "pace": 1.0}))]
pub struct RunRequest {
    /// `{"rewards": N}`, `{"ticks": N}` (total ticks) or `"division_of_labour"`.
    pub until: Until,
    /// Stop anyway at this total tick (a run whose condition never holds must end somewhere).
    #[serde(default)]
    pub max_ticks: Option<u64>,
    /// Real-time pacing: robot steps per `timing.step_seconds` of wall time — 1.0 is real time,
    /// 0.25 a quarter of it, 10 ten times it; any positive number. Absent or `null`: unpaced,
    /// as fast as the machine goes. Wall-clock only: it never changes what a tick computes.
    #[serde(default)]
    #[schema(exclusive_minimum = 0.0)]
    pub pace: Option<f64>,
}

/// `PATCH /v1/sessions/{id}`: what may change while a session runs.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"pace": 4.0}))]
pub struct SessionPatch {
    /// The pace of the run in progress (as in `POST …/run`); `null`: unpaced from now on.
    /// Required.
    #[serde(default, deserialize_with = "present")]
    #[schema(value_type = Option<f64>, exclusive_minimum = 0.0)]
    pub pace: Option<Option<f64>>,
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
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"seed": 7}))]
pub struct ResetRequest {
    /// Reset under this seed instead of the session's own (the session's seed becomes it).
    #[serde(default)]
    pub seed: Option<u64>,
}

/// `POST /v1/sessions/{id}/signals`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"value": -1.0, "robots": ["r1"]}))]
pub struct SignalRequest {
    /// In [-1, 1]: 1 is the paper's reward, -1 a punishment.
    #[schema(minimum = -1.0, maximum = 1.0)]
    pub value: f32,
    /// Robots that receive it; default: every robot (as in the paper).
    #[serde(default)]
    pub robots: Option<Vec<String>>,
    /// Tick whose frame carries it; default: the next tick. Not in the past.
    #[serde(default)]
    pub at_tick: Option<u64>,
}

/// A shipped scenario, in brief.
#[derive(Debug, Serialize, ToSchema)]
pub struct PresetInfo {
    pub name: String,
    pub description: String,
    pub robots: Vec<String>,
    /// The chain, in activation order.
    pub chain: Vec<String>,
    pub seed: u64,
}

/// `?module=&role=` of the neuron list.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct NeuronFilter {
    /// Only neurons of this colour's module (e.g. `blue`).
    pub module: Option<String>,
    /// Only neurons of this role (`contact`, `distance`, `target`, `vision`, `adaptation`,
    /// `interneuron`, `motor`).
    pub role: Option<String>,
}

/// A robot's neurons.
#[derive(Debug, Serialize, ToSchema)]
pub struct NeuronList {
    pub robot: String,
    /// Tick of the last step the brain processed (`null` before the first).
    pub tick: Option<u64>,
    /// Module bias per colour.
    pub bias: BTreeMap<String, f64>,
    pub neurons: Vec<NeuronSnapshot>,
}

/// A robot's synapses.
#[derive(Debug, Serialize, ToSchema)]
pub struct SynapseList {
    pub robot: String,
    pub tick: Option<u64>,
    pub synapses: Vec<SynapseSnapshot>,
}

/// A robot: its pose, its wheel speeds and its module biases.
#[derive(Debug, Serialize, ToSchema)]
pub struct RobotView {
    pub id: String,
    pub x: f32,
    pub y: f32,
    pub heading: f32,
    pub left: f32,
    pub right: f32,
    /// Module bias per colour.
    pub bias: BTreeMap<String, f64>,
    /// Colours whose bias is above I_ina.
    pub active_colours: Vec<String>,
}

/// Biases of every robot right after one reward.
#[derive(Debug, Serialize, ToSchema)]
pub struct RewardBias {
    /// Reward index, from 1.
    pub index: u32,
    pub tick: u64,
    /// `bias[robot][colour]`.
    pub bias: BTreeMap<String, BTreeMap<String, f64>>,
}

/// One target reached.
#[derive(Debug, Serialize, ToSchema)]
pub struct ReachView {
    pub tick: u64,
    pub robot: String,
    pub colour: String,
    /// Targets of this colour the robot has reached so far, this one included.
    pub count: u32,
}

/// Which entries of each series are kept: every one (1), or past the history limit every
/// `n`-th (the first, then evenly over the whole run).
#[derive(Debug, Serialize, ToSchema)]
pub struct KeptEvery {
    #[schema(minimum = 1)]
    pub rewards: u64,
    #[schema(minimum = 1)]
    pub reaches: u64,
    #[schema(minimum = 1)]
    pub cycle_lengths: u64,
}

/// What a session has recorded: the data behind the paper's figures.
#[derive(Debug, Serialize, ToSchema)]
pub struct HistoryView {
    /// The session's tick when this was read: the history holds every tick before it.
    pub tick: u64,
    /// Sequence number of the session's newest event when this was read: a client that follows
    /// the stream appends the events after it (a `reward` adds a row with the biases of the
    /// stream's frame of the tick after it, a `target_reached` a reach).
    pub last_seq: u64,
    pub robots: Vec<String>,
    pub colours: Vec<String>,
    /// Bias of every (robot, colour) after every reward (Fig. 5/7), or after every
    /// `kept_every.rewards`-th.
    pub rewards: Vec<RewardBias>,
    /// Targets reached so far, `[robot][colour]` (Fig. 8 totals; always exact).
    pub targets_reached: BTreeMap<String, BTreeMap<String, u32>>,
    /// Every target reached, in order, or every `kept_every.reaches`-th.
    pub reaches: Vec<ReachView>,
    /// Robot steps of every completed cycle, or of every `kept_every.cycle_lengths`-th.
    pub cycle_lengths: Vec<u64>,
    pub kept_every: KeptEvery,
    /// Cycles completed (always exact).
    pub cycles_completed: u64,
    /// Values each series keeps at most (`swarmstep serve --history-limit`).
    pub limit: usize,
}

/// `?since=&limit=` of the event log.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct EventsQuery {
    /// Only events with a sequence number above this (default 0: from the oldest kept).
    pub since: Option<u64>,
    /// At most this many (default and maximum 10000).
    #[param(minimum = 1, maximum = 10000)]
    pub limit: Option<usize>,
}

/// A page of the event log.
#[derive(Debug, Serialize, ToSchema)]
pub struct EventsPage {
    pub events: Vec<SeqEvent>,
    /// Sequence number of the newest event of the session: ask `since` this next time.
    pub last_seq: u64,
}

/// `?since=` of the live stream (or the `Last-Event-ID` header).
#[derive(Debug, Default, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct StreamQuery {
    /// Replay the kept events with a sequence number above this before the live ones.
    pub since: Option<u64>,
}

/// One file of an export.
#[derive(Debug, Serialize, ToSchema)]
pub struct ExportFile {
    pub file: String,
    pub contents: String,
    pub url: String,
}

/// `GET /healthz`.
#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`; `degraded` when the data dir takes no writes or a session's journal cannot be
    /// written (`data_dir` says which); `shutting_down`.
    #[schema(pattern = "^(ok|degraded|shutting_down)$")]
    pub status: String,
    pub version: String,
    pub sessions: usize,
    /// With `--data-dir`: whether it takes writes now, and which sessions are not durable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data_dir: Option<crate::hosting::DataDirState>,
}

/// `GET /v1/server`: what a client needs to know of this server.
#[derive(Debug, Serialize, ToSchema)]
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
#[derive(Debug, Clone, Serialize, ToSchema)]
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
#[derive(Debug, Serialize, ToSchema)]
pub struct LimitsView {
    pub max_sessions: usize,
    pub max_robots: usize,
    pub max_neurons_per_brain: usize,
    pub max_remote_brains: usize,
    pub max_subscribers: usize,
    pub max_step_ticks: u64,
    pub max_body_bytes: usize,
}

/// One message of the live stream as an SSE client reads it: its `event` type, its `data`, and
/// for an `event` its `id` (the sequence number). `data` is JSON for `status` (a session), `tick`
/// (a frame) and `event` (a numbered event), and a count for `lagged`; the JSON's schema is the
/// `contentSchema` of `data` (JSON Schema 2020-12, as OpenAPI 3.1 describes a string's content).
pub struct StreamMessage;

/// The string property `data`, holding JSON of the schema `name`.
fn json_data(name: &str) -> Schema {
    let mut content = Extensions::default();
    content.insert(
        "contentSchema".into(),
        serde_json::json!({"$ref": format!("#/components/schemas/{name}")}),
    );
    ObjectBuilder::new()
        .schema_type(Type::String)
        .content_media_type("application/json")
        .extensions(Some(content))
        .into()
}

fn message(kind: &str, description: &str, data: Schema, with_id: bool) -> Schema {
    let event = ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some([kind]));
    let mut m = ObjectBuilder::new()
        .description(Some(description))
        .property("event", event)
        .required("event")
        .property("data", data)
        .required("data");
    if with_id {
        let id = ObjectBuilder::new()
            .schema_type(Type::String)
            .pattern(Some("^[0-9]+$"));
        m = m.property("id", id).required("id");
    }
    m.into()
}

impl PartialSchema for StreamMessage {
    fn schema() -> RefOr<Schema> {
        let count = ObjectBuilder::new()
            .schema_type(Type::String)
            .pattern(Some("^[0-9]+$"))
            .into();
        OneOfBuilder::new()
            .item(message(
                "status",
                "The session, on connect and on every change of status",
                json_data(&SessionInfo::name()),
                false,
            ))
            .item(message(
                "tick",
                "A frame: the world and every robot's biases",
                json_data(&TickFrame::name()),
                false,
            ))
            .item(message(
                "event",
                "A numbered event; `id` is its sequence number",
                json_data(&SeqEvent::name()),
                true,
            ))
            .item(message(
                "lagged",
                "How many messages this client was too slow to get",
                count,
                false,
            ))
            .into()
    }
}

impl ToSchema for StreamMessage {
    fn name() -> Cow<'static, str> {
        Cow::Borrowed("StreamMessage")
    }

    fn schemas(schemas: &mut Vec<(String, RefOr<Schema>)>) {
        schemas.push((SessionInfo::name().into(), SessionInfo::schema()));
        SessionInfo::schemas(schemas);
        schemas.push((TickFrame::name().into(), TickFrame::schema()));
        TickFrame::schemas(schemas);
        schemas.push((SeqEvent::name().into(), SeqEvent::schema()));
        SeqEvent::schemas(schemas);
    }
}
