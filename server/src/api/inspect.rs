//! Read-only routes over a session: world, robots, neurons, synapses, summary, history, events
//! and exports. Each is answered on the session's own thread, between two ticks.

use super::AppState;
use super::error::ApiError;
use super::extract::{Json, Path, Query};
use super::responses::{LookupErrors, SessionErrors};
use crate::export;
use crate::hosting::{EventLog, SessionHandle, SnapshotError, frame_of};
use crate::session::Experiment;
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use std::collections::{BTreeMap, BTreeSet};
use swarmstep_proto::api::{
    ErrorBody, EventsPage, EventsQuery, ExportFile, HistoryView, KeptEvery, NeuronFilter,
    NeuronList, ReachView, RewardBias, RobotView, SynapseList,
};
use swarmstep_proto::{NeuronSnapshot, RunSummary, WorldSnapshot};

/// Most events one `GET …/events` returns.
const MAX_EVENTS_PAGE: usize = 10_000;

fn no_robot(exp: &Experiment, robot: &str) -> ApiError {
    ApiError::not_found(format!(
        "no robot {robot:?} in this session; robots are {:?}",
        exp.world().robot_ids()
    ))
}

/// `robot`'s brain state; a remote brain is asked over Zenoh (awaited here, not on the
/// session's thread) and one that cannot answer is a 502.
async fn snapshot_of(
    session: &SessionHandle,
    robot: &str,
    trace_of: Option<&str>,
) -> Result<swarmstep_proto::BrainSnapshot, ApiError> {
    match session
        .brain_snapshot(robot.to_string(), trace_of.map(str::to_string))
        .await?
    {
        Ok(s) => Ok(s),
        Err(SnapshotError::NoRobot(why)) => Err(ApiError::not_found(why)),
        Err(SnapshotError::Unavailable(e)) => Err(ApiError::new(
            axum::http::StatusCode::BAD_GATEWAY,
            "brain_unavailable",
            e,
        )),
    }
}

fn bias_of(colours: &[String], bias: &[f64]) -> BTreeMap<String, f64> {
    colours.iter().cloned().zip(bias.iter().copied()).collect()
}

/// Tick, robots' poses and wheel speeds, targets (which is active), chain position.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/world",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, description = "World snapshot", body = WorldSnapshot), SessionErrors)
)]
pub async fn world(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<WorldSnapshot>, ApiError> {
    let session = app.registry.get(&id)?;
    if let Some(world) = session.published_world() {
        return Ok(Json(WorldSnapshot::clone(&world)));
    }
    Ok(Json(session.query(|exp, _| exp.world().snapshot()).await?))
}

fn robot_views(exp: &Experiment) -> Vec<RobotView> {
    let frame = frame_of(exp);
    frame
        .world
        .robots
        .into_iter()
        .map(|p| RobotView {
            bias: frame.bias.get(&p.id).cloned().unwrap_or_default(),
            active_colours: frame.active_colours.get(&p.id).cloned().unwrap_or_default(),
            id: p.id,
            x: p.x,
            y: p.y,
            heading: p.heading,
            left: p.left,
            right: p.right,
        })
        .collect()
}

/// Every robot: pose, wheel speeds, module biases and active colours.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/robots",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, body = [RobotView]), SessionErrors)
)]
pub async fn robots(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vec<RobotView>>, ApiError> {
    let session = app.registry.get(&id)?;
    Ok(Json(session.query(|exp, _| robot_views(exp)).await?))
}

/// One robot: pose, wheel speeds, module biases and active colours.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/robots/{robot}",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id"), ("robot" = String, Path, description = "Robot id")),
    responses((status = 200, body = RobotView), SessionErrors)
)]
pub async fn robot(
    State(app): State<AppState>,
    Path((id, robot)): Path<(String, String)>,
) -> Result<Json<RobotView>, ApiError> {
    let session = app.registry.get(&id)?;
    let view = session
        .query(move |exp, _| {
            robot_views(exp)
                .into_iter()
                .find(|r| r.id == robot)
                .ok_or_else(|| no_robot(exp, &robot))
        })
        .await??;
    Ok(Json(view))
}

/// Every neuron of a robot's brain (name, role, module, v, u, bias, input, spikes), filtered by
/// `module` and `role`.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/robots/{robot}/neurons",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id"), ("robot" = String, Path, description = "Robot id"), NeuronFilter),
    responses(
        (status = 200, body = NeuronList),
        SessionErrors,
        (status = 422, description = "Unknown module or role (`invalid_field`)", body = ErrorBody),
        (status = 502, description = "A remote brain did not answer (`brain_unavailable`)", body = ErrorBody),
    )
)]
pub async fn neurons(
    State(app): State<AppState>,
    Path((id, robot)): Path<(String, String)>,
    Query(filter): Query<NeuronFilter>,
) -> Result<Response, ApiError> {
    // `?role=` (an empty value, as a form sends it) filters nothing, like no `role` at all.
    let filter = NeuronFilter {
        module: filter.module.filter(|m| !m.is_empty()),
        role: filter.role.filter(|r| !r.is_empty()),
    };
    let session = app.registry.get(&id)?;
    let list = match session.published_brain(&robot) {
        // The whole list, as most readers ask for it, is rendered once per publication.
        Some(p) if filter.module.is_none() && filter.role.is_none() => {
            let body = p.rendered(|snap| {
                // Plain data with string keys: serde_json cannot fail on it.
                serde_json::to_vec(&kept_neurons(snap, robot, &filter))
                    .expect("a neuron list serialises")
                    .into()
            });
            return Ok(([(header::CONTENT_TYPE, "application/json")], body).into_response());
        }
        Some(p) => neuron_list(&p.snapshot, robot, &filter)?,
        None => {
            let snap = snapshot_of(&session, &robot, None).await?;
            neuron_list(&snap, robot, &filter)?
        }
    };
    Ok(Json(list).into_response())
}

/// The neurons of `snap` that `filter` keeps; an unknown module or role is a 422.
fn neuron_list(
    snap: &swarmstep_proto::BrainSnapshot,
    robot: String,
    filter: &NeuronFilter,
) -> Result<NeuronList, ApiError> {
    if let Some(m) = &filter.module
        && !snap.colours.contains(m)
    {
        return Err(ApiError::invalid(
            "module",
            format!("no module {m:?}; modules are {:?}", snap.colours),
        ));
    }
    if let Some(r) = &filter.role {
        let roles: BTreeSet<&str> = snap.neurons.iter().map(|n| n.role.as_str()).collect();
        if !roles.contains(r.as_str()) {
            return Err(ApiError::invalid(
                "role",
                format!("no neuron has role {r:?}; roles are {roles:?}"),
            ));
        }
    }
    Ok(kept_neurons(snap, robot, filter))
}

/// The neurons of `snap` that `filter` keeps (an unknown module or role keeps none).
fn kept_neurons(
    snap: &swarmstep_proto::BrainSnapshot,
    robot: String,
    filter: &NeuronFilter,
) -> NeuronList {
    let keep = |n: &NeuronSnapshot| {
        filter
            .module
            .as_ref()
            .is_none_or(|m| n.module.as_ref() == Some(m))
            && filter.role.as_ref().is_none_or(|r| &n.role == r)
    };
    NeuronList {
        robot,
        tick: snap.tick,
        bias: bias_of(&snap.colours, &snap.bias),
        neurons: snap.neurons.iter().filter(|n| keep(n)).cloned().collect(),
    }
}

/// One neuron, with its membrane-potential trace over the last step.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/robots/{robot}/neurons/{name}",
    tag = "inspect",
    params(
        ("id" = String, Path, description = "Session id"),
        ("robot" = String, Path, description = "Robot id"),
        ("name" = String, Path, description = "Neuron name, e.g. `V1_blue`"),
    ),
    responses(
        (status = 200, description = "Neuron snapshot with `trace`", body = NeuronSnapshot),
        SessionErrors,
        (status = 502, description = "A remote brain did not answer (`brain_unavailable`)", body = ErrorBody),
    )
)]
pub async fn neuron(
    State(app): State<AppState>,
    Path((id, robot, name)): Path<(String, String, String)>,
) -> Result<Json<NeuronSnapshot>, ApiError> {
    let session = app.registry.get(&id)?;
    let snap = snapshot_of(&session, &robot, Some(&name)).await?;
    let names: Vec<&str> = snap.neurons.iter().map(|n| n.name.as_str()).collect();
    let unknown = || {
        ApiError::not_found(format!(
            "robot {robot:?} has no neuron {name:?}; neurons are {names:?}"
        ))
    };
    let neuron = snap
        .neurons
        .iter()
        .find(|n| n.name == name)
        .cloned()
        .ok_or_else(unknown)?;
    Ok(Json(neuron))
}

/// Every synapse of a robot's brain, with its weight.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/robots/{robot}/synapses",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id"), ("robot" = String, Path, description = "Robot id")),
    responses(
        (status = 200, body = SynapseList),
        SessionErrors,
        (status = 502, description = "A remote brain did not answer (`brain_unavailable`)", body = ErrorBody),
    )
)]
pub async fn synapses(
    State(app): State<AppState>,
    Path((id, robot)): Path<(String, String)>,
) -> Result<Json<SynapseList>, ApiError> {
    let session = app.registry.get(&id)?;
    let list = match session.published_brain(&robot) {
        Some(p) => SynapseList {
            robot,
            tick: p.snapshot.tick,
            synapses: p.snapshot.synapses.clone(),
        },
        None => {
            let snap = snapshot_of(&session, &robot, None).await?;
            SynapseList {
                robot,
                tick: snap.tick,
                synapses: snap.synapses,
            }
        }
    };
    Ok(Json(list))
}

/// The run's result: the same JSON object as `swarmstep run --json` prints.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/summary",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, description = "Run summary, with `state_hash`", body = RunSummary), SessionErrors)
)]
pub async fn summary(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<RunSummary>, ApiError> {
    let session = app.registry.get(&id)?;
    Ok(Json(session.query(|exp, _| exp.summary()).await?))
}

fn history_of(exp: &Experiment, log: &EventLog) -> HistoryView {
    let h = exp.history();
    let robots = h.robots();
    let colours = h.colours();
    let rewards = h
        .rewards()
        .iter()
        .map(|row| RewardBias {
            index: row.index,
            tick: row.tick,
            bias: robots
                .iter()
                .cloned()
                .zip(row.bias.iter().map(|b| bias_of(colours, b)))
                .collect(),
        })
        .collect();
    let targets_reached = robots
        .iter()
        .enumerate()
        .map(|(r, id)| {
            let per: BTreeMap<String, u32> = colours
                .iter()
                .enumerate()
                .map(|(k, c)| (c.clone(), h.reached(r, k)))
                .collect();
            (id.clone(), per)
        })
        .collect();
    let reaches = h
        .reaches()
        .iter()
        .map(|x| ReachView {
            tick: x.tick,
            robot: robots[x.robot].clone(),
            colour: colours[x.colour].clone(),
            count: x.count,
        })
        .collect();
    HistoryView {
        tick: exp.tick(),
        last_seq: log.last_seq(),
        robots: robots.to_vec(),
        colours: colours.to_vec(),
        rewards,
        targets_reached,
        reaches,
        cycle_lengths: h.cycle_lengths().to_vec(),
        kept_every: KeptEvery {
            rewards: h.rewards_every(),
            reaches: h.reaches_every(),
            cycle_lengths: h.cycle_lengths_every(),
        },
        cycles_completed: h.cycles_completed(),
        limit: h.limit(),
    }
}

/// Bias per reward, targets reached and cycle lengths: the data behind the paper's figures.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/history",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, body = HistoryView), SessionErrors)
)]
pub async fn history(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<HistoryView>, ApiError> {
    let session = app.registry.get(&id)?;
    Ok(Json(session.query(history_of).await?))
}

/// The session's numbered events since `since` (the live stream's replay, for polling clients).
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/events",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id"), EventsQuery),
    responses(
        (status = 200, body = EventsPage),
        SessionErrors,
        (status = 422, description = "`limit` out of range (`invalid_field`)", body = ErrorBody),
    )
)]
pub async fn events(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<EventsQuery>,
) -> Result<Json<EventsPage>, ApiError> {
    let limit = q.limit.unwrap_or(MAX_EVENTS_PAGE);
    if limit == 0 || limit > MAX_EVENTS_PAGE {
        return Err(ApiError::invalid(
            "limit",
            format!("must be between 1 and {MAX_EVENTS_PAGE}, got {limit}"),
        ));
    }
    let since = q.since.unwrap_or(0);
    let session = app.registry.get(&id)?;
    let page = session
        .query(move |_, log| EventsPage {
            events: log.since(since, limit),
            last_seq: log.last_seq(),
        })
        .await?;
    Ok(Json(page))
}

/// The files `swarmstep run --out DIR` writes, each with its URL.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/export",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id")),
    responses((status = 200, body = [ExportFile]), LookupErrors)
)]
pub async fn export_list(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vec<ExportFile>>, ApiError> {
    let session = app.registry.get(&id)?;
    let contents = |f: &str| {
        export::FILES
            .iter()
            .find(|(n, _)| *n == f)
            .map_or("what each file holds, and the run's identity", |(_, c)| *c)
    };
    let files = export::file_names()
        .map(|f| ExportFile {
            file: f.to_string(),
            contents: contents(f).to_string(),
            url: format!("/v1/sessions/{}/export/{f}", session.id()),
        })
        .collect();
    Ok(Json(files))
}

/// One export file (CSV, JSON or SVG), rendered now by the same code as `swarmstep run --out`.
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/export/{file}",
    tag = "inspect",
    params(("id" = String, Path, description = "Session id"), ("file" = String, Path, description = "File name, e.g. `bias.csv`")),
    responses(
        (status = 200, description = "The file, typed by its extension: `.csv` as CSV, `.svg` as SVG, `.json` as JSON (an object; `signals.json` is a list)",
            content(
                (String = "text/csv"),
                (String = "image/svg+xml"),
                (serde_json::Value = "application/json"),
            )
        ),
        SessionErrors,
        (status = 500, description = "The file could not be rendered (`internal`)", body = ErrorBody),
    )
)]
pub async fn export_file(
    State(app): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    if !export::file_names().any(|f| f == file) {
        return Err(ApiError::not_found(
            export::OutputError::UnknownFile(file).to_string(),
        ));
    }
    let content_type = export::content_type(&file);
    let bytes = session
        .query(move |exp, _| export::render(exp, &exp.summary(), &file))
        .await?
        .map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, content_type)], bytes).into_response())
}
