//! A server that cannot be wedged: SIGTERM or SIGINT stops the real `swarmstep serve` in any
//! state — sessions paused, running, waiting for their remote brains, or a journal in the middle
//! of its replay — and a replay that was stopped writes nothing, so the next start replays the
//! same journal. While a journal is replayed the session shows how far it is, and a step is
//! refused at once with 503 `busy` and `Retry-After` instead of waiting for the whole replay.

mod common;

use anyhow::{Context, Result, bail};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};
use swarmstep_tests::Serve;

/// A server on `data_dir`, its Zenoh peer on `zenoh` (or off); killed (SIGKILL) when dropped.
fn serve(data_dir: &Path, zenoh: Option<&str>) -> Result<Serve> {
    let server = Serve::builder().data_dir(data_dir);
    match zenoh {
        Some(endpoint) => server.zenoh(endpoint),
        None => server,
    }
    .start()
}

/// Send `req`: the status, the JSON body and the `Retry-After` header.
async fn send_reading_retry_after(
    req: reqwest::RequestBuilder,
) -> Result<(StatusCode, Value, Option<String>)> {
    let res = req.send().await?;
    let status = res.status();
    let retry = res
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let text = res.text().await?;
    Ok((
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
        retry,
    ))
}

/// Poll the session until `done` holds (for at most a minute, then fail naming `what`).
async fn wait(s: &Serve, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Result<Value> {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let v = s.get(&format!("/v1/sessions/{id}")).await?;
        if done(&v) {
            return Ok(v);
        }
        if Instant::now() > deadline {
            bail!("session {id} never was {what}: {v}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Send `signal` (TERM or INT) and wait for the process to exit; returns how long it took.
async fn stop_with(mut s: Serve, signal: &str, state: &str) -> Result<Duration> {
    let sent = Instant::now();
    s.signal(signal)?;
    // A bound on waiting, not on speed: a server that never exits fails here.
    let limit = Duration::from_secs(30);
    loop {
        if let Some(status) = s.child().try_wait()? {
            let took = sent.elapsed();
            eprintln!("SIG{signal} while {state}: exited ({status}) after {took:?}");
            return Ok(took);
        }
        if sent.elapsed() > limit {
            bail!("SIG{signal} while {state}: the server did not exit in {limit:?}");
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

fn reason(s: &Value) -> &str {
    s["reason"].as_str().unwrap_or_default()
}

#[tokio::test]
async fn sigterm_stops_a_server_whose_sessions_are_paused_running_or_waiting_for_brains()
-> Result<()> {
    let dir = tempfile::tempdir()?;
    let zenoh = format!("tcp/127.0.0.1:{}", common::free_port()?);
    let s = serve(dir.path(), Some(&zenoh))?;
    let paused = s
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 1}))
        .await?;
    s.post(
        &format!("/v1/sessions/{}/step", paused["id"].as_str().context("id")?),
        json!({"ticks": 5}),
    )
    .await?;
    let running = s
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 2}))
        .await?;
    let running = running["id"].as_str().context("id")?.to_string();
    s.post(
        &format!("/v1/sessions/{running}/run"),
        json!({"until": {"ticks": 1_000_000_000u64}}),
    )
    .await?;
    let waiting = s
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "seed": 3, "brains": {"r1": "remote"}}),
        )
        .await?;
    let waiting = waiting["id"].as_str().context("id")?.to_string();
    s.post(
        &format!("/v1/sessions/{waiting}/run"),
        json!({"until": {"ticks": 1000}}),
    )
    .await?;
    wait(&s, &running, "running past tick 0", |v| {
        v["status"] == "running" && v["tick"].as_u64().unwrap_or(0) > 0
    })
    .await?;
    wait(&s, &waiting, "waiting for brains", |v| {
        v["status"] == "waiting_for_brains"
    })
    .await?;
    stop_with(s, "TERM", "paused, running and waiting for brains").await?;

    // Everything comes back: the running session paused at its last durable tick.
    let again = serve(dir.path(), None)?;
    let r = wait(&again, &running, "restored", |v| {
        !reason(v).starts_with("restoring")
    })
    .await?;
    assert_eq!(r["status"], "paused", "{r}");
    assert!(r["tick"].as_u64().unwrap_or(0) > 0, "{r}");
    stop_with(again, "INT", "paused").await?;
    Ok(())
}

/// Turn a journal of checksummed records into one written before records had checksums (each
/// line's JSON alone), then append a valid entry that takes the replay a very long time.
fn long_replay(journal: &Path) -> Result<Vec<u8>> {
    let text = std::fs::read_to_string(journal)?;
    let mut out = String::new();
    for line in text.lines() {
        let (_, json) = line.split_once(' ').context("a record")?;
        out.push_str(json);
        out.push('\n');
    }
    out.push_str("{\"op\":\"advanced\",\"tick\":1000000000}\n");
    std::fs::write(journal, &out)?;
    Ok(out.into_bytes())
}

/// A `paper-sim1` session of `seed` in `dir`, stepped 3 ticks, its server stopped, then its
/// journal made to end at tick 10^9 ([`long_replay`]): its id and the journal's bytes.
async fn a_session_with_a_long_journal(dir: &Path, seed: u64) -> Result<(String, Vec<u8>)> {
    let first = serve(dir, None)?;
    let created = first
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "seed": seed}),
        )
        .await?;
    let id = created["id"].as_str().context("id")?.to_string();
    first
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 3}))
        .await?;
    stop_with(first, "TERM", "paused").await?;
    let journal = dir.join("sessions").join(&id).join("journal.jsonl");
    let bytes = long_replay(&journal)?;
    Ok((id, bytes))
}

#[tokio::test]
async fn a_long_restore_shows_its_progress_refuses_steps_as_busy_and_stops_at_once() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let (id, bytes) = a_session_with_a_long_journal(dir.path(), 5).await?;
    let journal = dir.path().join("sessions").join(&id).join("journal.jsonl");

    let second = serve(dir.path(), None)?;
    let s = wait(&second, &id, "showing its restore's progress", |v| {
        reason(v).starts_with("restoring") && reason(v).contains("at tick")
    })
    .await?;
    assert_eq!(s["status"], "paused", "{s}");
    assert!(reason(&s).ends_with("of 1000000000"), "{s}");
    let (status, body, retry) = send_reading_retry_after(
        second.post_req(&format!("/v1/sessions/{id}/step"), json!({"ticks": 1})),
    )
    .await?;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["error"]["code"], "busy", "{body}");
    assert_eq!(retry.as_deref(), Some("1"), "Retry-After");
    stop_with(second, "TERM", "restoring").await?;
    assert!(
        std::fs::read(&journal)? == bytes,
        "a replay that was stopped wrote to its journal"
    );

    // The next start replays the same journal again (and SIGINT stops it too).
    let third = serve(dir.path(), None)?;
    wait(&third, &id, "restoring again", |v| {
        reason(v).starts_with("restoring")
    })
    .await?;
    stop_with(third, "INT", "restoring").await?;
    assert!(std::fs::read(&journal)? == bytes);
    Ok(())
}

#[tokio::test]
async fn a_long_restore_deleted_stops_at_once_and_leaves_nothing() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let (id, _) = a_session_with_a_long_journal(dir.path(), 6).await?;
    let session_dir = dir.path().join("sessions").join(&id);

    let second = serve(dir.path(), None)?;
    wait(&second, &id, "showing its restore's progress", |v| {
        reason(v).starts_with("restoring") && reason(v).contains("at tick")
    })
    .await?;
    // The delete is taken between two ticks of the replay, not after a billion of them.
    let (status, body, _) = tokio::time::timeout(
        Duration::from_secs(30),
        send_reading_retry_after(
            second
                .http
                .delete(format!("{}/v1/sessions/{id}", second.url)),
        ),
    )
    .await
    .context("the delete waited for the replay")??;
    assert!(status.is_success(), "{status} {body}");
    let (status, body, _) =
        send_reading_retry_after(second.http.get(format!("{}/v1/sessions/{id}", second.url)))
            .await?;
    assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
    assert!(
        !session_dir.exists(),
        "the deleted session's journal is still there"
    );
    // And it stays gone.
    stop_with(second, "TERM", "deleted while restoring").await?;
    let third = serve(dir.path(), None)?;
    let (status, body, _) =
        send_reading_retry_after(third.http.get(format!("{}/v1/sessions/{id}", third.url))).await?;
    assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
    Ok(())
}
