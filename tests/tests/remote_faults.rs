//! Misbehaving remote brains against a real `swarmstep serve --zenoh` on loopback.
//!
//! The brains here are small stand-in peers written with the zenoh crate straight from
//! docs/PROTOCOL.md (a client session, multicast scouting off, the `…/tick` queryable, then the
//! `…/alive` token): they answer for the wrong tick, robot or protocol version, answer garbage,
//! answer late, or stall. Each misdeed must be counted in `brains.<robot>` of the session status
//! and never applied, while the server and a local session next to it keep running; `hold` and
//! `fail` must do what PROTOCOL.md says.

use anyhow::{Context, Result};
use serde_json::{Value, json};

mod common;
use common::{Server, status};
use std::time::Duration;

/// Deadline of the sessions here: short, so that stalls show within a test's few seconds.
const TIMEOUT_MS: u64 = 400;

impl Server {
    /// A session whose robot r1 has a remote brain under `deadline`; returns its id.
    async fn remote_session(&self, deadline: &str) -> Result<String> {
        let s = self
            .post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "brains": {"r1": "remote"},
                       "remote": {"deadline": deadline, "timeout_ms": TIMEOUT_MS}}),
            )
            .await?;
        Ok(s["id"].as_str().context("id")?.to_string())
    }

    async fn run(&self, id: &str, ticks: u64) -> Result<()> {
        self.post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": ticks}}),
        )
        .await?;
        Ok(())
    }

    /// An all-local session next to the misbehaving one runs to its end.
    async fn local_session_runs(&self) -> Result<()> {
        let s = self
            .post("/v1/sessions", json!({"preset": "paper-sim1"}))
            .await?;
        let id = s["id"].as_str().context("id")?.to_string();
        self.run(&id, 300).await?;
        let done = self
            .wait_for(&id, "finished", |s| status(s) == "finished")
            .await?;
        assert_eq!(done["tick"], 300, "{done}");
        Ok(())
    }
}

fn counter(s: &Value, robot: &str, name: &str) -> u64 {
    s["brains"][robot][name].as_u64().unwrap_or(0)
}

/// What the stand-in brain does with a frame.
#[derive(Debug, Clone, Copy)]
enum Behaviour {
    /// A well-formed command for the frame's tick + 1.
    WrongTick,
    /// A payload that is not JSON.
    Garbage,
    /// A well-formed command for the frame's tick, in the name of another robot.
    WrongRobot,
    /// A well-formed command for the frame, of another protocol version.
    OtherVersion,
    /// Answers frames before this tick, then keeps every later query open without replying.
    StallFrom(u64),
    /// The right command, sent twice the deadline after the frame.
    Late,
}

/// Wheel speeds the stand-in brain answers with while it behaves.
const LEFT: f64 = 0.05;
const RIGHT: f64 = 0.03;

/// A stand-in brain peer: its own Zenoh client session on loopback.
struct FakeBrain {
    session: zenoh::Session,
    task: tokio::task::JoinHandle<()>,
}

impl FakeBrain {
    async fn attach(endpoint: &str, session: &str, robot: &str, how: Behaviour) -> Result<Self> {
        let mut config = zenoh::Config::default();
        for (k, v) in [
            ("mode", "\"client\"".to_string()),
            ("connect/endpoints", json!([endpoint]).to_string()),
            ("scouting/multicast/enabled", "false".to_string()),
        ] {
            config
                .insert_json5(k, &v)
                .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))?;
        }
        let z = zenoh::open(config)
            .await
            .map_err(|e| anyhow::anyhow!("open zenoh on {endpoint}: {e}"))?;
        let ticks = z
            .declare_queryable(format!("swarmstep/{session}/{robot}/tick"))
            .await
            .map_err(|e| anyhow::anyhow!("declare tick queryable: {e}"))?;
        let token = z
            .liveliness()
            .declare_token(format!("swarmstep/{session}/{robot}/alive"))
            .await
            .map_err(|e| anyhow::anyhow!("declare liveliness: {e}"))?;
        let task = tokio::spawn(async move {
            let _token = token;
            // Stalled queries stay open here (never replied to) until the brain goes.
            let mut held = Vec::new();
            while let Ok(q) = ticks.recv_async().await {
                let frame: Value = q
                    .payload()
                    .and_then(|p| serde_json::from_slice(&p.to_bytes()).ok())
                    .unwrap_or(Value::Null);
                let tick = frame["tick"].as_u64().unwrap_or(0);
                let command = |tick: u64| {
                    json!({"protocol_version": frame["protocol_version"], "tick": tick,
                           "robot": frame["robot"], "left": LEFT, "right": RIGHT})
                    .to_string()
                };
                let payload = match how {
                    Behaviour::WrongTick => command(tick + 1),
                    Behaviour::Garbage => "{\"tick\": 0, \"left\": ".to_string(),
                    Behaviour::WrongRobot => {
                        let mut c: Value = serde_json::from_str(&command(tick)).unwrap_or_default();
                        c["robot"] = json!("r2");
                        c.to_string()
                    }
                    Behaviour::OtherVersion => {
                        let mut c: Value = serde_json::from_str(&command(tick)).unwrap_or_default();
                        c["protocol_version"] = json!(99);
                        c.to_string()
                    }
                    Behaviour::StallFrom(from) if tick >= from => {
                        held.push(q);
                        continue;
                    }
                    Behaviour::StallFrom(_) => command(tick),
                    Behaviour::Late => {
                        let text = command(tick);
                        tokio::spawn(async move {
                            tokio::time::sleep(Duration::from_millis(2 * TIMEOUT_MS)).await;
                            let _ = q.reply(q.key_expr().clone(), text).await;
                        });
                        continue;
                    }
                };
                let _ = q.reply(q.key_expr().clone(), payload).await;
            }
        });
        Ok(FakeBrain { session: z, task })
    }

    async fn detach(self) {
        self.task.abort();
        let _ = self.task.await;
        let _ = self.session.close().await;
    }
}

/// Under `wait`, a brain whose every reply is refused (or missing) keeps the session at its
/// tick: the misdeed is counted under `counted`, nothing is applied, and the server with a
/// local session next to it goes on.
async fn never_applied_under_wait(how: Behaviour, counted: &str, says: &str) -> Result<()> {
    let server = Server::start()?;
    let id = server.remote_session("wait").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, "r1", how).await?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    let before = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    server.run(&id, 1000).await?;
    let stuck = server
        .wait_for(&id, &format!("3 {counted}"), |s| {
            counter(s, "r1", counted) >= 3
        })
        .await?;
    assert_eq!(status(&stuck), "waiting_for_brains", "{stuck}");
    assert!(
        stuck["reason"].as_str().is_some_and(|r| r.contains("r1")),
        "the reason names the robot: {stuck}"
    );
    let last_error = stuck["brains"]["r1"]["last_error"].as_str().unwrap_or("");
    assert!(last_error.contains(says), "last_error {last_error:?}");

    // The server, the API and another session are unaffected meanwhile.
    server.local_session_runs().await?;

    // The frame is resent, and each bad answer counted again, never applied.
    let more = counter(&stuck, "r1", counted);
    let still = server
        .wait_for(&id, &format!("more {counted}"), |s| {
            counter(s, "r1", counted) > more
        })
        .await?;
    assert_eq!(
        still["tick"], 0,
        "no tick closed with a bad answer: {still}"
    );
    assert_eq!(counter(&still, "r1", "replies"), 0, "{still}");
    assert_eq!(status(&still), "waiting_for_brains", "{still}");
    let after = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    assert_eq!(
        (&after["x"], &after["y"], &after["left"]),
        (&before["x"], &before["y"], &before["left"]),
        "the robot did not move on a bad command"
    );
    brain.detach().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn a_brain_answering_for_the_wrong_tick_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::WrongTick, "rejects", "tick 1").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_brain_answering_garbage_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::Garbage, "rejects", "unparseable").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_command_in_the_name_of_another_robot_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::WrongRobot, "rejects", "\"r2\"").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_command_of_another_protocol_version_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::OtherVersion, "rejects", "protocol version 99").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_stalling_brain_times_out_and_the_tick_waits() -> Result<()> {
    never_applied_under_wait(Behaviour::StallFrom(0), "timeouts", "within").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_brain_answering_late_times_out_and_its_late_command_is_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::Late, "timeouts", "within").await
}

#[tokio::test(flavor = "multi_thread")]
async fn hold_applies_a_stalling_brains_last_command_and_counts_it() -> Result<()> {
    const GOOD: u64 = 5;
    let server = Server::start()?;
    let id = server.remote_session("hold").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, "r1", Behaviour::StallFrom(GOOD)).await?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server.run(&id, 1000).await?;
    let held = server
        .wait_for(&id, "3 holds", |s| counter(s, "r1", "holds") >= 3)
        .await?;
    assert_eq!(counter(&held, "r1", "replies"), GOOD, "{held}");
    assert!(counter(&held, "r1", "timeouts") >= 3, "{held}");
    let at = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    let tick = held["tick"].as_u64().context("tick")?;
    assert!(tick > GOOD + 2, "held ticks close: {held}");

    // Every held tick applies the last command: the wheels stay at its speeds and the robot
    // keeps moving.
    let later = server
        .wait_for(&id, "more held ticks", |s| {
            s["tick"].as_u64() > Some(tick + 3)
        })
        .await?;
    let moved = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    for (r, wheel, speed) in [
        (&at, "left", LEFT),
        (&moved, "left", LEFT),
        (&moved, "right", RIGHT),
    ] {
        let v = r[wheel].as_f64().context("wheel speed")?;
        assert!(
            (v - speed).abs() < 1e-6,
            "{wheel} {v} is not the held {speed}: {r}"
        );
    }
    assert!(
        at["x"] != moved["x"] || at["y"] != moved["y"],
        "the held command moves the robot: {at} then {moved}"
    );
    assert!(counter(&later, "r1", "holds") > counter(&held, "r1", "holds"));
    assert_eq!(counter(&later, "r1", "rejects"), 0, "{later}");
    server.local_session_runs().await?;
    brain.detach().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn fail_ends_the_session_naming_the_robot() -> Result<()> {
    let server = Server::start()?;
    let id = server.remote_session("fail").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, "r1", Behaviour::StallFrom(3)).await?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server.run(&id, 1000).await?;
    let failed = server
        .wait_for(&id, "failed", |s| status(s) == "failed")
        .await?;
    let error = failed["error"].as_str().unwrap_or("");
    assert!(
        error.contains("r1") && error.contains("deadline"),
        "the error names the robot and why: {failed}"
    );
    assert_eq!(
        failed["tick"], 3,
        "the failing tick is not applied: {failed}"
    );
    assert_eq!(counter(&failed, "r1", "timeouts"), 1, "{failed}");
    assert_eq!(counter(&failed, "r1", "holds"), 0, "{failed}");
    server.local_session_runs().await?;
    brain.detach().await;
    Ok(())
}
