//! `GET /v1/sessions/{id}/stream`: a session live, as server-sent events — numbered `event`s,
//! `tick` frames (at most about 20 a second), `status` changes — ending when the server shuts
//! down (an open stream would otherwise hold graceful shutdown forever) or the session goes.

use super::AppState;
use super::error::ApiError;
use super::extract::{Path, Query};
use super::responses::StreamMessage;
use crate::hosting::{SeqEvent, StreamItem, frame_of};
use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use futures_util::stream::{self, Stream, StreamExt};
use std::convert::Infallible;
use swarmstep_proto::api::{ErrorBody, StreamQuery};
use tokio::sync::{broadcast, watch};

/// Events replayed at most when a client resumes with `since` / `Last-Event-ID`.
const MAX_REPLAY: usize = 10_000;

fn event_sse(e: &SeqEvent) -> SseEvent {
    sse_json("event", e).id(e.seq.to_string())
}

fn sse_json(kind: &str, value: &impl serde::Serialize) -> SseEvent {
    // Serialising our own plain data cannot fail; should it, the client still gets a frame.
    let data = serde_json::to_string(value).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"));
    SseEvent::default().event(kind).data(data)
}

fn item_sse(item: &StreamItem) -> SseEvent {
    match item {
        StreamItem::Event(e) => event_sse(e),
        StreamItem::Frame(f) => sse_json("tick", &**f),
        StreamItem::Status(s) => sse_json("status", &**s),
    }
}

/// Live stream of a session. SSE event types: `status` (the session, on connect and on every
/// change), `tick` (world snapshot and biases, about 20 Hz while running, and on connect),
/// `event` (each numbered event; `id:` is its sequence number, so `Last-Event-ID` resumes),
/// `lagged` (how many messages a slow client missed).
#[utoipa::path(
    get,
    path = "/v1/sessions/{id}/stream",
    tag = "stream",
    params(
        ("id" = String, Path, description = "Session id"),
        StreamQuery,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event sequence number"),
    ),
    responses(
        (status = 200, description = "text/event-stream of `status`, `tick`, `event`, `lagged` messages", content_type = "text/event-stream", body = StreamMessage),
        (status = 400, description = "`Last-Event-ID` or `since` is not a sequence number, or a query parameter is unknown (`bad_request`)", body = ErrorBody),
        (status = 404, description = "No such session (`not_found`)", body = ErrorBody),
        (status = 429, description = "Too many live streams on this session", body = ErrorBody),
        (status = 503, description = "The session did not answer in time (`busy`), or the server is stopping (`shutting_down`)", body = ErrorBody),
    )
)]
pub async fn stream(
    State(app): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<StreamQuery>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<SseEvent, Infallible>>>, ApiError> {
    let session = app.registry.get(&id)?;
    let max = app.registry.limits().max_subscribers;
    if session.subscribers() >= max {
        return Err(ApiError::new(
            axum::http::StatusCode::TOO_MANY_REQUESTS,
            "too_many_subscribers",
            format!(
                "session {id} has {max} live streams open, the most this server allows (swarmstep serve --max-subscribers); close one first"
            ),
        ));
    }
    let resume = match headers.get("last-event-id") {
        Some(v) => Some(
            v.to_str()
                .ok()
                .and_then(|s| s.trim().parse::<u64>().ok())
                .ok_or_else(|| {
                    ApiError::bad_request("Last-Event-ID: must be an event sequence number")
                })?,
        ),
        None => q.since,
    };
    // Subscribe before reading the backlog, so nothing falls between the two; duplicates are
    // dropped by sequence number below.
    let live = session.subscribe();
    let status = session.info();
    let (frame, backlog) = session
        .query(move |exp, log| {
            let backlog = resume
                .map(|since| log.since(since, MAX_REPLAY))
                .unwrap_or_default();
            (frame_of(exp), backlog)
        })
        .await?;
    let last_replayed = backlog.last().map(|e| e.seq);
    let mut first = vec![sse_json("status", &status), sse_json("tick", &frame)];
    first.extend(backlog.iter().map(event_sse));
    let head = stream::iter(first.into_iter().map(Ok));
    let tail = live_stream(
        live,
        app.registry.shutdown_signal(),
        last_replayed.unwrap_or(0),
    );
    Ok(Sse::new(head.chain(tail)).keep_alive(KeepAlive::default()))
}

fn live_stream(
    live: broadcast::Receiver<StreamItem>,
    shutdown: watch::Receiver<bool>,
    replayed_up_to: u64,
) -> impl Stream<Item = Result<SseEvent, Infallible>> {
    stream::unfold(
        (live, shutdown),
        move |(mut live, mut shutdown)| async move {
            loop {
                let msg = tokio::select! {
                    // Err: the registry is gone, which is a shutdown too.
                    _ = shutdown.wait_for(|stopping| *stopping) => return None,
                    msg = live.recv() => msg,
                };
                match msg {
                    Ok(StreamItem::Event(e)) if e.seq <= replayed_up_to => continue,
                    Ok(item) => return Some((Ok(item_sse(&item)), (live, shutdown))),
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        let ev = SseEvent::default().event("lagged").data(n.to_string());
                        return Some((Ok(ev), (live, shutdown)));
                    }
                    Err(broadcast::error::RecvError::Closed) => return None,
                }
            }
        },
    )
}
