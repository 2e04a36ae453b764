//! `GET /healthz` and `GET /openapi.json`.

use super::AppState;
use super::extract::Json;
use super::types::Health;
use axum::extract::State;
use std::sync::Arc;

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

/// This server's OpenAPI 3.1 document: every route, its parameters and bodies, with this
/// server's limits as bounds.
#[utoipa::path(get, path = "/openapi.json", tag = "meta", responses((status = 200, description = "OpenAPI document", body = Object)))]
pub async fn openapi_json(
    axum::Extension(doc): axum::Extension<Arc<serde_json::Value>>,
) -> Json<serde_json::Value> {
    Json(serde_json::Value::clone(&doc))
}
