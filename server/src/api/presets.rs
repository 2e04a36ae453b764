//! `GET /v1/presets` and `GET /v1/presets/{name}`: the shipped scenarios.

use super::error::ApiError;
use super::extract::{Json, Path};
use crate::presets;
use swarmstep_proto::ScenarioConfig;
use swarmstep_proto::api::{ErrorBody, PresetInfo};

/// The shipped scenarios, in brief.
#[utoipa::path(get, path = "/v1/presets", tag = "presets", responses((status = 200, body = [PresetInfo])))]
pub async fn list_presets() -> Json<Vec<PresetInfo>> {
    let list = presets::names()
        .iter()
        .filter_map(|name| presets::get(name))
        .map(|c| PresetInfo {
            name: c.name.clone(),
            description: c.description.clone(),
            robots: c.robots.iter().map(|r| r.id.clone()).collect(),
            chain: c.chain.clone(),
            seed: c.seed,
        })
        .collect();
    Json(list)
}

/// A preset's full config: copy it, edit it, and create a session with `{"config": …}`.
#[utoipa::path(
    get,
    path = "/v1/presets/{name}",
    tag = "presets",
    params(("name" = String, Path, description = "Preset name, e.g. `paper-sim1`")),
    responses(
        (status = 200, description = "The scenario config", body = Object),
        (status = 400, description = "The name is not valid UTF-8 (`bad_request`)", body = ErrorBody),
        (status = 404, description = "No such preset (`not_found`)", body = ErrorBody),
    )
)]
pub async fn get_preset(Path(name): Path<String>) -> Result<Json<ScenarioConfig>, ApiError> {
    presets::get(&name)
        .map(Json)
        .ok_or_else(|| unknown_preset(&name, None))
}

/// The error for a preset name that is not shipped; `field` makes it a 422 on a request body.
pub fn unknown_preset(name: &str, field: Option<&str>) -> ApiError {
    let known = presets::names()
        .iter()
        .map(|n| n.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let message = format!("unknown preset {name:?}; known presets: {known}");
    match field {
        Some(f) => ApiError::invalid(f, message),
        None => ApiError::not_found(message),
    }
}
