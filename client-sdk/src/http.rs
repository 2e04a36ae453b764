//! A typed async client of the `swarmstep serve` HTTP API (docs/API.md), on reqwest.
//!
//! Every method maps to one route and returns the route's JSON as a typed value; a refusal by the
//! server comes back as [`Error::Api`] with the status and the server's `{"error": {…}}` body.
//! Bodies and answers are `swarmstep_proto::api`'s types — the ones the server writes and the
//! OpenAPI document describes; this module defines no HTTP shape of its own.
//!
//! ```no_run
//! # async fn demo() -> Result<(), swarmstep_sdk::http::Error> {
//! use swarmstep_sdk::http::{Client, CreateSession, Until};
//! let client = Client::new("http://127.0.0.1:8080");
//! let s = client.create_session(&CreateSession::preset("paper-sim1").seed(7)).await?;
//! client.run(&s.id, Until::Rewards(3)).await?;
//! let done = client.wait_until_finished(&s.id, std::time::Duration::from_millis(50)).await?;
//! println!("{} rewards at tick {}", done.rewards, done.tick);
//! println!("{}", client.summary(&s.id).await?.state_hash);
//! # Ok(()) }
//! ```

use serde::Serialize;
use serde::de::DeserializeOwned;
use std::time::Duration;
use swarmstep_proto::api::{ErrorBody, EventsQuery, RunRequest, SignalRequest, StepRequest};
use swarmstep_proto::{NeuronSnapshot, RunSummary, ScenarioConfig, SignalRecord, WorldSnapshot};

// The shapes a caller of this client names.
pub use swarmstep_proto::api::{
    CreateSession, ErrorDetail, EventsPage, Health, NeuronList, PresetInfo, SeqEvent,
    SessionHead as Session, Status, StepOutcome, SynapseList, Until,
};

/// What a request can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The request did not get an answer (connection refused, timeout, …).
    #[error("transport: {0}")]
    Transport(#[from] reqwest::Error),
    /// The server answered with an error status and its error body.
    #[error("{status} {}: {}", .error.code, .error.message)]
    Api { status: u16, error: ErrorDetail },
    /// The server answered with a success status but a body this client does not understand.
    #[error("cannot decode the answer ({status}): {message}; body: {body}")]
    Decode {
        status: u16,
        message: String,
        body: String,
    },
}

impl Error {
    /// The server's error, if the server refused the request.
    pub fn api(&self) -> Option<&ErrorDetail> {
        match self {
            Error::Api { error, .. } => Some(error),
            _ => None,
        }
    }

    /// The HTTP status, if the server answered.
    pub fn status(&self) -> Option<u16> {
        match self {
            Error::Api { status, .. } | Error::Decode { status, .. } => Some(*status),
            Error::Transport(e) => e.status().map(|s| s.as_u16()),
        }
    }
}

/// What [`Client::run_with_budget`] sends: a [`RunRequest`] without a pace.
struct RunBody {
    until: Until,
    max_ticks: Option<u64>,
}

impl Serialize for RunBody {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let body = RunRequest {
            until: self.until,
            max_ticks: self.max_ticks,
            pace: None,
        };
        body.serialize(s)
    }
}

/// A client of one server.
#[derive(Debug, Clone)]
pub struct Client {
    base: String,
    http: reqwest::Client,
}

/// Percent-encodes one path segment (ids, robot and neuron names).
fn seg(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

impl Client {
    /// A client of the server at `base_url` (e.g. `http://127.0.0.1:8080`).
    pub fn new(base_url: impl Into<String>) -> Client {
        Client::with_http(base_url, reqwest::Client::new())
    }

    /// A client that sends its requests with `http` (for timeouts, proxies, …).
    pub fn with_http(base_url: impl Into<String>, http: reqwest::Client) -> Client {
        let base = base_url.into().trim_end_matches('/').to_string();
        Client { base, http }
    }

    /// The base URL requests go to.
    pub fn base_url(&self) -> &str {
        &self.base
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    fn session_url(&self, id: &str, rest: &str) -> String {
        self.url(&format!("/v1/sessions/{}{rest}", seg(id)))
    }

    /// Sends `req`; an error status becomes [`Error::Api`], and the body of a success is
    /// returned as text.
    async fn send_raw(req: reqwest::RequestBuilder) -> Result<(u16, String), Error> {
        let res = req.send().await?;
        let status = res.status().as_u16();
        let text = res.text().await?;
        if (200..300).contains(&status) {
            return Ok((status, text));
        }
        let error = match serde_json::from_str::<ErrorBody>(&text) {
            Ok(body) => body.error,
            Err(_) => ErrorDetail {
                code: "unknown".to_string(),
                message: text,
                field: None,
            },
        };
        Err(Error::Api { status, error })
    }

    async fn send<T: DeserializeOwned>(req: reqwest::RequestBuilder) -> Result<T, Error> {
        let (status, text) = Client::send_raw(req).await?;
        serde_json::from_str(&text).map_err(|e| Error::Decode {
            status,
            message: e.to_string(),
            body: text,
        })
    }

    async fn get<T: DeserializeOwned>(&self, url: String) -> Result<T, Error> {
        Client::send(self.http.get(url)).await
    }

    /// `GET /healthz`.
    pub async fn health(&self) -> Result<Health, Error> {
        self.get(self.url("/healthz")).await
    }

    /// `GET /v1/presets`: the shipped scenarios.
    pub async fn presets(&self) -> Result<Vec<PresetInfo>, Error> {
        self.get(self.url("/v1/presets")).await
    }

    /// `GET /v1/presets/{name}`: a preset's full config.
    pub async fn preset(&self, name: &str) -> Result<ScenarioConfig, Error> {
        self.get(self.url(&format!("/v1/presets/{}", seg(name))))
            .await
    }

    /// `POST /v1/sessions`: a new session, paused at tick 0.
    pub async fn create_session(&self, req: &CreateSession) -> Result<Session, Error> {
        Client::send(self.http.post(self.url("/v1/sessions")).json(req)).await
    }

    /// `GET /v1/sessions/{id}`.
    pub async fn session(&self, id: &str) -> Result<Session, Error> {
        self.get(self.session_url(id, "")).await
    }

    /// `GET /v1/sessions`: every session, oldest first.
    pub async fn sessions(&self) -> Result<Vec<Session>, Error> {
        self.get(self.url("/v1/sessions")).await
    }

    /// `DELETE /v1/sessions/{id}`.
    pub async fn delete_session(&self, id: &str) -> Result<(), Error> {
        Client::send_raw(self.http.delete(self.session_url(id, "")))
            .await
            .map(|_| ())
    }

    /// `POST /v1/sessions/{id}/step`: advance `ticks` ticks (1 to 100000); answers when done.
    pub async fn step(&self, id: &str, ticks: u64) -> Result<StepOutcome, Error> {
        let body = StepRequest { ticks };
        Client::send(self.http.post(self.session_url(id, "/step")).json(&body)).await
    }

    /// `POST /v1/sessions/{id}/run`: run in the background until `until` holds.
    pub async fn run(&self, id: &str, until: Until) -> Result<Session, Error> {
        self.run_with_budget(id, until, None).await
    }

    /// [`Client::run`] that also stops at the total tick `max_ticks`.
    pub async fn run_with_budget(
        &self,
        id: &str,
        until: Until,
        max_ticks: Option<u64>,
    ) -> Result<Session, Error> {
        let body = RunBody { until, max_ticks };
        Client::send(self.http.post(self.session_url(id, "/run")).json(&body)).await
    }

    /// `POST /v1/sessions/{id}/pause`.
    pub async fn pause(&self, id: &str) -> Result<Session, Error> {
        Client::send(self.http.post(self.session_url(id, "/pause"))).await
    }

    /// `POST /v1/sessions/{id}/reset`: back to tick 0.
    pub async fn reset(&self, id: &str) -> Result<Session, Error> {
        Client::send(self.http.post(self.session_url(id, "/reset"))).await
    }

    /// `POST /v1/sessions/{id}/signals`: a reward (+) or punishment (−) in [−1, 1], to `robots`
    /// (default: every robot) at `at_tick` (default: the next tick).
    pub async fn signal(
        &self,
        id: &str,
        value: f32,
        robots: Option<&[String]>,
        at_tick: Option<u64>,
    ) -> Result<SignalRecord, Error> {
        let body = SignalRequest {
            value,
            robots: robots.map(<[String]>::to_vec),
            at_tick,
        };
        Client::send(self.http.post(self.session_url(id, "/signals")).json(&body)).await
    }

    /// `GET /v1/sessions/{id}/signals`: the signal log.
    pub async fn signals(&self, id: &str) -> Result<Vec<SignalRecord>, Error> {
        self.get(self.session_url(id, "/signals")).await
    }

    /// `GET /v1/sessions/{id}/config`.
    pub async fn config(&self, id: &str) -> Result<ScenarioConfig, Error> {
        self.get(self.session_url(id, "/config")).await
    }

    /// `GET /v1/sessions/{id}/world`.
    pub async fn world(&self, id: &str) -> Result<WorldSnapshot, Error> {
        self.get(self.session_url(id, "/world")).await
    }

    /// `GET /v1/sessions/{id}/robots/{robot}/neurons`.
    pub async fn neurons(&self, id: &str, robot: &str) -> Result<NeuronList, Error> {
        self.get(self.session_url(id, &format!("/robots/{}/neurons", seg(robot))))
            .await
    }

    /// `GET /v1/sessions/{id}/robots/{robot}/neurons/{name}`, with its trace.
    pub async fn neuron(&self, id: &str, robot: &str, name: &str) -> Result<NeuronSnapshot, Error> {
        let rest = format!("/robots/{}/neurons/{}", seg(robot), seg(name));
        self.get(self.session_url(id, &rest)).await
    }

    /// `GET /v1/sessions/{id}/robots/{robot}/synapses`.
    pub async fn synapses(&self, id: &str, robot: &str) -> Result<SynapseList, Error> {
        self.get(self.session_url(id, &format!("/robots/{}/synapses", seg(robot))))
            .await
    }

    /// `GET /v1/sessions/{id}/events?since=&limit=`.
    pub async fn events(
        &self,
        id: &str,
        since: Option<u64>,
        limit: Option<usize>,
    ) -> Result<EventsPage, Error> {
        let query = EventsQuery { since, limit };
        Client::send(self.http.get(self.session_url(id, "/events")).query(&query)).await
    }

    /// `GET /v1/sessions/{id}/summary`: what `swarmstep run --json` prints.
    pub async fn summary(&self, id: &str) -> Result<RunSummary, Error> {
        self.get(self.session_url(id, "/summary")).await
    }

    /// Polls the session every `poll` until it is no longer running (or waiting for brains), and
    /// returns it.
    pub async fn wait_until_finished(&self, id: &str, poll: Duration) -> Result<Session, Error> {
        loop {
            let s = self.session(id).await?;
            if !matches!(s.status, Status::Running | Status::WaitingForBrains) {
                return Ok(s);
            }
            tokio::time::sleep(poll).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn until_is_serialised_as_the_api_expects() {
        let s = |u| {
            serde_json::to_string(&RunBody {
                until: u,
                max_ticks: None,
            })
            .unwrap()
        };
        assert_eq!(s(Until::Rewards(3)), r#"{"until":{"rewards":3}}"#);
        assert_eq!(s(Until::Ticks(10)), r#"{"until":{"ticks":10}}"#);
        assert_eq!(
            s(Until::DivisionOfLabour),
            r#"{"until":"division_of_labour"}"#
        );
    }

    #[test]
    fn create_session_sends_only_what_is_set() {
        let body = serde_json::to_value(CreateSession::preset("paper-sim1").seed(7)).unwrap();
        assert_eq!(body, serde_json::json!({"preset": "paper-sim1", "seed": 7}));
    }

    #[test]
    fn a_session_keeps_unknown_fields() {
        let s: Session = serde_json::from_value(serde_json::json!({
            "id": "s1", "preset": "paper-sim1", "seed": 7, "status": "paused",
            "reason": "created", "tick": 0, "rewards": 0, "robots": ["r1", "r2"],
            "division_of_labour": false,
        }))
        .unwrap();
        assert_eq!(s.status, Status::Paused);
        assert_eq!(s.extra["robots"], serde_json::json!(["r1", "r2"]));
        assert!(!s.extra.contains_key("tick"));
    }

    #[test]
    fn step_events_keep_their_sequence_number() {
        let e: SeqEvent = serde_json::from_str(
            r#"{"seq":1,"type":"target_reached","tick":1,"robot":"r2","colour":"blue","chain_index":0}"#,
        )
        .unwrap();
        assert_eq!(e.seq, 1);
        assert_eq!(e.event.tick(), 1);
    }

    #[test]
    fn path_segments_are_encoded() {
        assert_eq!(seg("V1_blue"), "V1_blue");
        assert_eq!(seg("a b/c"), "a%20b%2Fc");
    }
}
