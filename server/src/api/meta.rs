//! `GET /healthz`, `GET /v1/server`, `GET /metrics` and `GET /openapi.json`.

use super::AppState;
use super::extract::Json;
use axum::extract::State;
use std::sync::Arc;
use swarmstep_proto::api::{Health, ServerView};

/// Liveness, the version, how many sessions are hosted, and whether the data dir takes writes.
#[utoipa::path(get, path = "/healthz", tag = "meta", responses((status = 200, body = Health)))]
pub async fn healthz(State(app): State<AppState>) -> Json<Health> {
    let data_dir = app.registry.data_dir_state().await;
    let degraded = data_dir
        .as_ref()
        .is_some_and(|d| !d.writable || !d.not_durable.is_empty());
    let status = if app.registry.is_shutting_down() {
        "shutting_down"
    } else if degraded {
        "degraded"
    } else {
        "ok"
    };
    Json(Health {
        status: status.into(),
        version: env!("CARGO_PKG_VERSION").into(),
        sessions: app.registry.len(),
        data_dir,
    })
}

/// This server: its version, whether sessions are durable, its Zenoh endpoints (what a remote
/// brain connects to) and its limits.
#[utoipa::path(get, path = "/v1/server", tag = "meta", responses((status = 200, body = ServerView)))]
pub async fn server(State(app): State<AppState>) -> Json<ServerView> {
    let l = app.registry.limits();
    Json(ServerView {
        version: env!("CARGO_PKG_VERSION").into(),
        sessions: app.registry.len(),
        durable: app.registry.is_durable(),
        zenoh: app.zenoh.as_deref().cloned(),
        limits: l.view(),
    })
}

/// The server's metrics in the Prometheus text format (docs/API.md, "Metrics"): sessions by
/// status, ticks and their duration, remote brains' replies, timeouts, rejects and stale
/// answers, journal write and fsync latency, HTTP requests by route and status, connections.
#[utoipa::path(
    get,
    path = "/metrics",
    tag = "meta",
    responses(
        (status = 200, description = "The metrics in the OpenMetrics text format (Prometheus scrapes it as it is)", content_type = "application/openmetrics-text", body = String),
        (status = 401, description = "The server has a token and the request did not present it (`unauthorized`)", body = swarmstep_proto::api::ErrorBody),
    )
)]
pub async fn metrics(State(app): State<AppState>) -> axum::response::Response {
    use crate::hosting::Status;
    use crate::metrics::{BrainLabels, Scrape};
    use axum::response::IntoResponse;
    let sessions = app.registry.list();
    let mut scrape = Scrape::default();
    for status in [
        Status::Paused,
        Status::Running,
        Status::Finished,
        Status::Failed,
        Status::WaitingForBrains,
    ] {
        let n = sessions.iter().filter(|s| s.status == status).count();
        let word = serde_json::to_value(status)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        scrape.sessions.push((word, n as i64));
    }
    for s in &sessions {
        for (robot, b) in &s.brains {
            scrape.brains.push((
                BrainLabels {
                    session: s.id.clone(),
                    robot: robot.clone(),
                },
                [b.replies, b.timeouts, b.rejects, b.stale],
            ));
        }
    }
    if let Some(c) = &app.connections {
        scrape.open_connections = c.open() as i64;
        scrape.refused_connections = c.refused.load(std::sync::atomic::Ordering::Relaxed);
        scrape.evicted_connections = c.evicted.load(std::sync::atomic::Ordering::Relaxed);
    }
    (
        [(
            axum::http::header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        crate::metrics::render(scrape),
    )
        .into_response()
}

/// This server's OpenAPI 3.1 document: every route, its parameters and bodies, with this
/// server's limits as bounds.
#[utoipa::path(get, path = "/openapi.json", tag = "meta", responses((status = 200, description = "OpenAPI document", body = Object)))]
pub async fn openapi_json(
    axum::Extension(doc): axum::Extension<Arc<serde_json::Value>>,
) -> Json<serde_json::Value> {
    Json(serde_json::Value::clone(&doc))
}
