//! Real-time pacing of a run (`"pace"` in `POST …/run`, `PATCH /v1/sessions/{id}`) against the
//! real `swarmstep serve`: a paced run ends on the unpaced run's `state_hash`, a pause or a
//! query during a slow paced run is answered at once (not after the tick's wait), the stream of
//! a paced run carries every tick, bad paces are refused naming the field — and one reward has
//! one tick in the events, the history and the `rewards` counter.
//!
//! Timing assertions are bounds a slow machine cannot break: a pace only ever slows a run down,
//! so "at most this many ticks" holds however slow the machine; "answered at once" is "well
//! before the wait it would otherwise have sat through".

mod common;

use anyhow::{Context, Result, bail};
use common::{Server, status};
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// `method path` with `body`, whatever the status: (status, JSON body).
async fn send(
    s: &Server,
    method: reqwest::Method,
    path: &str,
    body: Value,
) -> Result<(u16, Value)> {
    let r = s
        .http
        .request(method, format!("{}{path}", s.url))
        .json(&body)
        .send()
        .await?;
    let code = r.status().as_u16();
    Ok((code, r.json().await.unwrap_or(Value::Null)))
}

async fn create(s: &Server) -> Result<String> {
    let c = s
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 3}))
        .await?;
    Ok(c["id"].as_str().context("id")?.to_string())
}

async fn tick_of(s: &Server, id: &str) -> Result<u64> {
    s.get(&format!("/v1/sessions/{id}")).await?["tick"]
        .as_u64()
        .context("tick")
}

#[tokio::test(flavor = "multi_thread")]
async fn a_paced_run_ends_on_the_unpaced_state_hash_and_answers_commands_at_once() -> Result<()> {
    let s = Server::start()?;
    const END: u64 = 60;

    // The reference: the same ground state, unpaced.
    let free = create(&s).await?;
    s.post(
        &format!("/v1/sessions/{free}/run"),
        json!({"until": {"ticks": END}}),
    )
    .await?;
    s.wait_for(&free, "finished", |x| status(x) == "finished")
        .await?;
    let want = s.get(&format!("/v1/sessions/{free}/summary")).await?["state_hash"].clone();

    // Paced at 0.001: one robot step (1 s of robot time) per 1000 s of wall time. The first
    // tick runs at once, the next would come in a quarter of an hour.
    let id = create(&s).await?;
    let run = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": END}, "pace": 0.001}),
        )
        .await?;
    assert_eq!(run["pace"], json!(0.001), "{run}");
    s.wait_for(&id, "its first paced tick", |x| {
        x["tick"].as_u64() >= Some(1)
    })
    .await?;
    tokio::time::sleep(Duration::from_millis(600)).await;
    let t = tick_of(&s, &id).await?;
    assert_eq!(t, 1, "a pace of 0.001 ran {t} ticks in well under a second");

    // A query and a pause during the wait are answered now, not in 1000 s.
    let asked = Instant::now();
    let world = s.get(&format!("/v1/sessions/{id}/world")).await?;
    assert_eq!(world["tick"], json!(1), "{world}");
    let signals = s.get(&format!("/v1/sessions/{id}/signals")).await?;
    assert_eq!(signals, json!([]));
    let paused = s
        .post(&format!("/v1/sessions/{id}/pause"), json!(null))
        .await?;
    assert_eq!(status(&paused), "paused", "{paused}");
    assert_eq!(paused["tick"], json!(1), "{paused}");
    assert!(
        paused.get("pace").is_none(),
        "a paused session has no pace: {paused}"
    );
    assert!(
        asked.elapsed() < Duration::from_secs(30),
        "the thread answered only after {:?}",
        asked.elapsed()
    );

    // A pace is changed while running: from a crawl, to unpaced for a while, to fast-paced.
    let (code, body) = send(
        &s,
        reqwest::Method::PATCH,
        &format!("/v1/sessions/{id}"),
        json!({"pace": 2.0}),
    )
    .await?;
    assert_eq!(code, 409, "a paused session has no run to pace: {body}");
    assert_eq!(body["error"]["code"], "wrong_state", "{body}");
    s.post(
        &format!("/v1/sessions/{id}/run"),
        json!({"until": {"ticks": END}, "pace": 0.001}),
    )
    .await?;
    s.wait_for(&id, "its second paced tick", |x| {
        x["tick"].as_u64() >= Some(2)
    })
    .await?;
    // Pace 100: 10 ms a tick; the stream carries every one of them.
    let mut stream = s
        .http
        .get(format!("{}/v1/sessions/{id}/stream", s.url))
        .send()
        .await?;
    let (code, body) = send(
        &s,
        reqwest::Method::PATCH,
        &format!("/v1/sessions/{id}"),
        json!({"pace": 100}),
    )
    .await?;
    assert_eq!(code, 200, "{body}");
    assert_eq!(body["pace"], json!(100.0), "{body}");
    let from = body["tick"].as_u64().context("tick")?;
    const SEEN: u64 = 30;
    let mut ticks = frames_up_to(&mut stream, SEEN).await?;
    ticks.retain(|&t| t > from);
    ticks.dedup();
    let every: Vec<u64> = (from + 1..=SEEN).collect();
    assert_eq!(ticks, every, "the stream of a paced run skipped ticks");
    // Unpaced for the rest of the run (it may have finished already at 10 ms a tick).
    let (code, body) = send(
        &s,
        reqwest::Method::PATCH,
        &format!("/v1/sessions/{id}"),
        json!({"pace": null}),
    )
    .await?;
    match code {
        200 => assert!(body.get("pace").is_none(), "unpaced: {body}"),
        409 => assert_eq!(tick_of(&s, &id).await?, END, "{body}"),
        _ => bail!("PATCH pace null: {code} {body}"),
    }
    let done = s
        .wait_for(&id, "finished", |x| status(x) == "finished")
        .await?;
    assert_eq!(done["tick"], json!(END), "{done}");
    let got = s.get(&format!("/v1/sessions/{id}/summary")).await?["state_hash"].clone();
    assert_eq!(got, want, "pacing changed what the ticks computed");
    Ok(())
}

/// The ticks of the `tick` frames of an SSE stream, up to the first at `last` or later.
async fn frames_up_to(stream: &mut reqwest::Response, last: u64) -> Result<Vec<u64>> {
    let start = Instant::now();
    let mut buf = String::new();
    let mut ticks = Vec::new();
    while start.elapsed() < Duration::from_secs(60) {
        let chunk = tokio::time::timeout(Duration::from_secs(30), stream.chunk())
            .await
            .context("the stream went quiet")??
            .context("the stream ended")?;
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let message: String = buf.drain(..end + 2).collect();
            let data: Value = serde_json::from_str(&field(&message, "data")).unwrap_or_default();
            match field(&message, "event").as_str() {
                "tick" => {
                    let t = data["tick"].as_u64().context("frame tick")?;
                    ticks.push(t);
                    if t >= last {
                        return Ok(ticks);
                    }
                }
                "lagged" => bail!("the test's own stream lagged: {message}"),
                _ => {}
            }
        }
    }
    bail!("no frame of tick {last} within a minute; frames {ticks:?}")
}

fn field(message: &str, name: &str) -> String {
    message
        .lines()
        .filter_map(|l| l.strip_prefix(name)?.strip_prefix(':'))
        .map(str::trim_start)
        .collect::<Vec<_>>()
        .join("\n")
}

#[tokio::test(flavor = "multi_thread")]
async fn a_pace_must_be_a_positive_number_and_names_its_field() -> Result<()> {
    let s = Server::start()?;
    let id = create(&s).await?;
    let run = format!("/v1/sessions/{id}/run");
    for bad in [json!(0), json!(-1.5), json!("fast"), json!(true)] {
        let (code, body) = send(
            &s,
            reqwest::Method::POST,
            &run,
            json!({"until": {"ticks": 5}, "pace": bad}),
        )
        .await?;
        assert_eq!(code, 422, "pace {bad}: {body}");
        assert!(
            body["error"]["message"]
                .as_str()
                .is_some_and(|m| m.contains("pace")),
            "pace {bad}: {body}"
        );
    }
    let patch = format!("/v1/sessions/{id}");
    for (bad, why) in [
        (json!({}), "pace: missing"),
        (json!({"pace": 0}), "pace: must be"),
        (json!({"speed": 2}), "unknown field"),
    ] {
        let (code, body) = send(&s, reqwest::Method::PATCH, &patch, bad.clone()).await?;
        assert_eq!(code, 422, "{bad}: {body}");
        let m = body["error"]["message"].as_str().unwrap_or_default();
        assert!(m.contains(why), "{bad}: {body}");
    }
    // Nothing was started by the refused requests.
    assert_eq!(tick_of(&s, &id).await?, 0);
    // No such session: 404, as for every route that names one.
    let (code, _) = send(
        &s,
        reqwest::Method::PATCH,
        "/v1/sessions/s99",
        json!({"pace": 1}),
    )
    .await?;
    assert_eq!(code, 404);
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn one_reward_has_one_tick_in_the_events_the_history_and_the_counter() -> Result<()> {
    let s = Server::start()?;
    let id = create(&s).await?;
    s.post(
        &format!("/v1/sessions/{id}/run"),
        json!({"until": {"rewards": 3}}),
    )
    .await?;
    let done = s
        .wait_for(&id, "finished", |x| status(x) == "finished")
        .await?;
    let events = s
        .get(&format!("/v1/sessions/{id}/events?limit=10000"))
        .await?;
    let events = events["events"].as_array().context("events")?.clone();
    let rewards: Vec<(u64, u64)> = events
        .iter()
        .filter(|e| e["type"] == "reward")
        .map(|e| {
            (
                e["index"].as_u64().unwrap_or(0),
                e["tick"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    let history = s.get(&format!("/v1/sessions/{id}/history")).await?;
    let rows: Vec<(u64, u64)> = history["rewards"]
        .as_array()
        .context("rewards")?
        .iter()
        .map(|r| {
            (
                r["index"].as_u64().unwrap_or(0),
                r["tick"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    assert_eq!(rewards.len(), 3, "{events:?}");
    assert_eq!(
        rewards, rows,
        "the events and the history disagree on the rewards' ticks"
    );
    // The run stopped at the tick that delivered reward 3: that reward is its last tick's, and
    // the counter says 3 from then on.
    let (last_index, last_tick) = rewards[2];
    assert_eq!(done["rewards"], json!(last_index), "{done}");
    assert_eq!(done["tick"], json!(last_tick + 1), "{done}");
    // Each reward is the event of a tick whose counter already says so: step over a reward
    // one tick at a time and watch the counter and the event come together.
    let mut before = done["rewards"].as_u64().context("rewards")?;
    for _ in 0..400 {
        let out = s
            .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 1}))
            .await?;
        let now = out["rewards"].as_u64().context("rewards")?;
        let reward_events: Vec<&Value> = out["events"]
            .as_array()
            .context("events")?
            .iter()
            .filter(|e| e["type"] == "reward")
            .collect();
        if now != before {
            assert_eq!(reward_events.len(), 1, "{out}");
            assert_eq!(reward_events[0]["index"], json!(now), "{out}");
            assert_eq!(
                reward_events[0]["tick"].as_u64(),
                Some(out["tick"].as_u64().unwrap_or(0) - 1)
            );
            return Ok(());
        }
        assert!(
            reward_events.is_empty(),
            "a reward event with no reward counted: {out}"
        );
        before = now;
    }
    bail!("no fourth reward within 400 ticks")
}
