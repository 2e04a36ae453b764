//! Session lifecycle routes: create, list, get, change (pace), delete, step, run, pause, reset,
//! signals, config.

use super::AppState;
use super::error::ApiError;
use super::extract::{Json, OptionalJson, Path};
use super::presets::unknown_preset;
use super::responses::{BodyErrors, LookupErrors, SessionErrors};
use crate::hosting::{MAX_TICK, SessionInfo, StepOutcome, Until};
use crate::presets;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use swarmstep_proto::api::{
    CreateSession, ErrorBody, ResetRequest, RunRequest, SessionPatch, SignalRequest, StepRequest,
};
use swarmstep_proto::{ScenarioConfig, SignalRecord};

/// Every session, oldest first.
#[utoipa::path(get, path = "/v1/sessions", tag = "sessions", responses((status = 200, body = [SessionInfo])))]
pub async fn list_sessions(State(app): State<AppState>) -> Json<Vec<SessionInfo>> {
    Json(app.registry.list())
}

/// Create a session from a preset or a full config, paused at tick 0.
#[utoipa::path(
    post,
    path = "/v1/sessions",
    tag = "sessions",
    request_body = CreateSession,
    responses(
        (status = 201, description = "Created; `Location` names it", body = SessionInfo),
        (status = 400, description = "Neither or both of `preset` and `config`, or bad JSON", body = ErrorBody),
        (status = 413, description = "Body too large, or more robots or neurons than the server allows", body = ErrorBody),
        (status = 415, body = ErrorBody),
        (status = 422, description = "Unknown preset or invalid config (the message names the field)", body = ErrorBody),
        (status = 429, description = "The server hosts its maximum of sessions or of remote brains", body = ErrorBody),
        (status = 503, description = "The server is stopping (`shutting_down`)", body = ErrorBody),
    )
)]
pub async fn create_session(
    State(app): State<AppState>,
    Json(req): Json<CreateSession>,
) -> Result<Response, ApiError> {
    let (mut config, label) = match (req.preset, req.config) {
        (Some(_), Some(_)) => {
            return Err(ApiError::bad_request(
                "give either \"preset\" or \"config\", not both (to change a preset, GET /v1/presets/{name}, edit it and send it as \"config\")",
            ));
        }
        (None, None) => {
            return Err(ApiError::bad_request(
                "give \"preset\": NAME (GET /v1/presets lists them) or \"config\": {…} (a full scenario config)",
            ));
        }
        (Some(name), None) => match presets::get(&name) {
            Some(config) => (config, name),
            None => return Err(unknown_preset(&name, Some("preset"))),
        },
        (None, Some(config)) => {
            swarmstep_proto::validate(&config)
                .map_err(|e| ApiError::invalid(format!("config.{}", e.field), e.message))?;
            let label = config.name.clone();
            (*config, label)
        }
    };
    if let Some(brains) = req.brains {
        config.brains.extend(brains);
        swarmstep_proto::validate(&config).map_err(|e| ApiError::invalid(e.field, e.message))?;
    }
    let seed = req.seed.unwrap_or(config.seed);
    let remote = req.remote.unwrap_or_default();
    if !(1..=MAX_TIMEOUT_MS).contains(&remote.timeout_ms) {
        return Err(ApiError::invalid(
            "remote.timeout_ms",
            format!(
                "must be between 1 and {MAX_TIMEOUT_MS} ms, got {}",
                remote.timeout_ms
            ),
        ));
    }
    let info = app.registry.create(config, seed, label, remote).await?;
    let location = format!("/v1/sessions/{}", info.id);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(info),
    )
        .into_response())
}

/// A session's status, tick and rewards (answered without waiting for its thread).
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id, e.g. `s1`")),
    responses((status = 200, body = SessionInfo), LookupErrors)
)]
pub async fn get_session(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SessionInfo>, ApiError> {
    Ok(Json(app.registry.get(&id)?.info()))
}

/// Delete a session (a running one stops after its tick in flight).
#[utoipa::path(
    delete,
    path = "/v1/sessions/{id}",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 204, description = "Deleted"), LookupErrors)
)]
pub async fn delete_session(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    app.registry.delete(&id)?;
    Ok(StatusCode::NO_CONTENT)
}

/// Advance a paused session by `ticks` ticks; answers when they are done, with their events.
#[utoipa::path(
    post,
    path = "/v1/sessions/{id}/step",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    request_body = StepRequest,
    responses(
        (status = 200, body = StepOutcome),
        BodyErrors,
        (status = 409, description = "Running, or failed: reset it (`wrong_state`)", body = ErrorBody),
        (status = 500, description = "A tick failed; the session is now `failed` (`session_failed`)", body = ErrorBody),
    )
)]
pub async fn step(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Json(req): Json<StepRequest>,
) -> Result<Json<StepOutcome>, ApiError> {
    let max = app.registry.limits().max_step_ticks;
    if req.ticks == 0 || req.ticks > max {
        return Err(ApiError::invalid(
            "ticks",
            format!(
                "must be between 1 and {max}, got {}; for longer runs POST /v1/sessions/{id}/run",
                req.ticks
            ),
        ));
    }
    let session = app.registry.get(&id)?;
    Ok(Json(session.step(req.ticks).await?))
}

/// Run a paused session in the background until a condition holds; poll `GET /v1/sessions/{id}`.
#[utoipa::path(
    post,
    path = "/v1/sessions/{id}/run",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    request_body = RunRequest,
    responses(
        (status = 202, description = "Running", body = SessionInfo),
        BodyErrors,
        (status = 409, description = "Running, failed, or the condition (or `max_ticks`) already reached (`wrong_state`)", body = ErrorBody),
    )
)]
pub async fn run(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Json(req): Json<RunRequest>,
) -> Result<(StatusCode, Json<SessionInfo>), ApiError> {
    if let Until::Ticks(t) = req.until {
        horizon("until.ticks", t)?;
    }
    if let Some(t) = req.max_ticks {
        horizon("max_ticks", t)?;
    }
    let pace = req.pace.map(checked_pace).transpose()?;
    let session = app.registry.get(&id)?;
    let info = session.run(req.until, req.max_ticks, pace).await?;
    Ok((StatusCode::ACCEPTED, Json(info)))
}

/// Change a running session: `{"pace": F}` paces the run in progress at F robot steps per
/// `timing.step_seconds` of wall time from its next tick on, `{"pace": null}` unpaces it.
#[utoipa::path(
    patch,
    path = "/v1/sessions/{id}",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    request_body = SessionPatch,
    responses(
        (status = 200, description = "Changed; `pace` is the run's pace now", body = SessionInfo),
        BodyErrors,
        (status = 409, description = "Not running a run (a step has no pace) (`wrong_state`)", body = ErrorBody),
    )
)]
pub async fn patch_session(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Json(req): Json<SessionPatch>,
) -> Result<Json<SessionInfo>, ApiError> {
    let Some(pace) = req.pace else {
        return Err(ApiError::invalid(
            "pace",
            "missing: give a positive number (robot steps per step_seconds of wall time), or null for unpaced",
        ));
    };
    let pace = pace.map(checked_pace).transpose()?;
    let session = app.registry.get(&id)?;
    Ok(Json(session.set_pace(pace).await?))
}

/// A pace must be a positive, finite factor.
fn checked_pace(pace: f64) -> Result<f64, ApiError> {
    if pace.is_finite() && pace > 0.0 {
        Ok(pace)
    } else {
        Err(ApiError::invalid(
            "pace",
            format!(
                "must be a positive number of robot steps per step_seconds of wall time (1.0 is real time), or null for unpaced; got {pace}"
            ),
        ))
    }
}

/// Pause a running session after its tick in flight (a step in progress answers early).
#[utoipa::path(
    post,
    path = "/v1/sessions/{id}/pause",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    responses(
        (status = 200, body = SessionInfo),
        SessionErrors,
        (status = 409, description = "Not running (`wrong_state`)", body = ErrorBody),
    )
)]
pub async fn pause(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SessionInfo>, ApiError> {
    Ok(Json(app.registry.get(&id)?.pause().await?))
}

/// Back to tick 0 with the same config and an empty signal log, under the same seed or, with
/// `{"seed": N}`, under another one. Remote brains get new leases and start afresh.
#[utoipa::path(
    post,
    path = "/v1/sessions/{id}/reset",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    request_body(content = Option<ResetRequest>, description = "Optional: `{\"seed\": N}` to reset under another seed"),
    responses(
        (status = 200, body = SessionInfo),
        BodyErrors,
        (status = 409, description = "Running: pause first (`wrong_state`)", body = ErrorBody),
    )
)]
pub async fn reset(
    State(app): State<AppState>,
    Path(id): Path<String>,
    OptionalJson(req): OptionalJson<ResetRequest>,
) -> Result<Json<SessionInfo>, ApiError> {
    let seed = req.and_then(|r| r.seed);
    Ok(Json(app.registry.get(&id)?.reset(seed).await?))
}

/// Inject a reward (+) or punishment (−), recorded in the session's signal log.
#[utoipa::path(
    post,
    path = "/v1/sessions/{id}/signals",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    request_body = SignalRequest,
    responses(
        (status = 201, description = "Scheduled", body = SignalRecord),
        BodyErrors,
        (status = 409, description = "Failed: reset it (`wrong_state`)", body = ErrorBody),
    )
)]
pub async fn post_signal(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Json(req): Json<SignalRequest>,
) -> Result<(StatusCode, Json<SignalRecord>), ApiError> {
    if let Some(t) = req.at_tick {
        horizon("at_tick", t)?;
    }
    if let Some(robots) = &req.robots {
        if robots.is_empty() {
            return Err(ApiError::invalid(
                "robots",
                "names no robot; omit `robots` to reach every robot",
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        if let Some(twice) = robots.iter().find(|r| !seen.insert(r.as_str())) {
            return Err(ApiError::invalid(
                "robots",
                format!("names {twice:?} twice; name each robot once"),
            ));
        }
    }
    let session = app.registry.get(&id)?;
    let record = session
        .signal(req.value, req.robots.unwrap_or_default(), req.at_tick)
        .await?;
    Ok((StatusCode::CREATED, Json(record)))
}

/// The session's signal log: the JSON list `swarmstep run --signals FILE` replays.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/signals",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, description = "Signal log, ordered by tick", body = [SignalRecord]), SessionErrors)
)]
pub async fn list_signals(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vec<SignalRecord>>, ApiError> {
    let session = app.registry.get(&id)?;
    Ok(Json(session.query(|exp, _| exp.signals().to_vec()).await?))
}

/// The scenario config the session runs.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/config",
    tag = "sessions",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, description = "Scenario config", body = Object), SessionErrors)
)]
pub async fn get_config(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<ScenarioConfig>, ApiError> {
    let session = app.registry.get(&id)?;
    Ok(Json(session.query(|exp, _| exp.config().clone()).await?))
}

/// The longest `remote.timeout_ms` (ten minutes): a brain slower than that is not answering.
pub(super) const MAX_TIMEOUT_MS: u64 = 600_000;

/// Ticks past [`MAX_TICK`] are refused: at 0.3 s a tick that is over nine years of robot time,
/// so a larger number is a mistake, not an experiment.
fn horizon(field: &str, tick: u64) -> Result<(), ApiError> {
    if tick > MAX_TICK {
        return Err(ApiError::invalid(
            field,
            format!("{tick} is past the last tick a session may reach, {MAX_TICK}"),
        ));
    }
    Ok(())
}
