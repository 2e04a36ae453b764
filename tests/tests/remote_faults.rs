//! Misbehaving remote brains against a real `swarmstep serve --zenoh` on loopback.
//!
//! The brains here are small stand-in peers written with the zenoh crate straight from
//! docs/PROTOCOL.md (a client session, multicast scouting off, the `…/tick` and `…/attach`
//! queryables, then the `…/alive` token, every answer signed with the attach key): they answer
//! for the wrong tick, robot or protocol version, answer garbage, answer late, or stall. Each
//! misdeed must be counted in `brains.<robot>` of the session status and never applied, while the
//! server and a local session next to it keep running; `hold` and `fail` must do what
//! PROTOCOL.md says. A brain with the wrong attach key, and a peer without the key that declares
//! a robot's liveliness token and answers its frames, are refused, counted and never applied.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

mod common;
use common::{Server, id_and_key, status};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{AttachAnswer, AttachCheck};

/// Deadline of the sessions here: short, so that stalls show within a test's few seconds.
const TIMEOUT_MS: u64 = 400;

impl Server {
    /// A session whose robot r1 has a remote brain under `deadline`; returns its id and key.
    async fn remote_session(&self, deadline: &str) -> Result<(String, String)> {
        let s = self
            .post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "brains": {"r1": "remote"},
                       "remote": {"deadline": deadline, "timeout_ms": TIMEOUT_MS}}),
            )
            .await?;
        id_and_key(&s)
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
    /// The right command at once, as fast as it can (signed with whatever key it holds).
    Eager,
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
    /// A stand-in brain holding attach key `key`: it answers the attach check and signs its
    /// commands with it, without any setup query.
    async fn attach(
        endpoint: &str,
        session: &str,
        key: &str,
        robot: &str,
        how: Behaviour,
    ) -> Result<Self> {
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
        let checks = z
            .declare_queryable(format!("swarmstep/{session}/{robot}/attach"))
            .await
            .map_err(|e| anyhow::anyhow!("declare attach queryable: {e}"))?;
        let token = z
            .liveliness()
            .declare_token(format!("swarmstep/{session}/{robot}/alive"))
            .await
            .map_err(|e| anyhow::anyhow!("declare liveliness: {e}"))?;
        let (key, session, robot) = (key.to_string(), session.to_string(), robot.to_string());
        let sign = move |kind: Kind, text: &str| {
            attach::sign(&key, kind, &session, &robot, text.as_bytes())
        };
        let task = tokio::spawn(async move {
            let _token = token;
            // Stalled queries stay open here (never replied to) until the brain goes.
            let mut held = Vec::new();
            loop {
                let q = tokio::select! {
                    q = ticks.recv_async() => q,
                    c = checks.recv_async() => {
                        let Ok(c) = c else { break };
                        let check: Option<AttachCheck> = c
                            .payload()
                            .and_then(|p| serde_json::from_slice(&p.to_bytes()).ok());
                        if let Some(check) = check {
                            let answer = json!(AttachAnswer {
                                protocol_version: check.protocol_version,
                                session: check.session,
                                robot: check.robot,
                                answer: check.challenge,
                            })
                            .to_string();
                            let sig = sign(Kind::AttachReply, &answer);
                            let _ = c.reply(c.key_expr().clone(), answer).attachment(sig).await;
                        }
                        continue;
                    }
                };
                let Ok(q) = q else { break };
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
                    Behaviour::StallFrom(_) | Behaviour::Eager => command(tick),
                    Behaviour::Late => {
                        let text = command(tick);
                        let sig = sign(Kind::Command, &text);
                        tokio::spawn(async move {
                            tokio::time::sleep(Duration::from_millis(2 * TIMEOUT_MS)).await;
                            let _ = q.reply(q.key_expr().clone(), text).attachment(sig).await;
                        });
                        continue;
                    }
                };
                let sig = sign(Kind::Command, &payload);
                let _ = q.reply(q.key_expr().clone(), payload).attachment(sig).await;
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
    let (id, key) = server.remote_session("wait").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, &key, "r1", how).await?;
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
    never_applied_under_wait(Behaviour::Garbage, "rejects", "not valid JSON").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_command_in_the_name_of_another_robot_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::WrongRobot, "rejects", "\"r2\"").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_command_of_another_protocol_version_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(
        Behaviour::OtherVersion,
        "rejects",
        "protocol_version: is 99",
    )
    .await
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
    let (id, key) = server.remote_session("hold").await?;
    let brain =
        FakeBrain::attach(&server.zenoh, &id, &key, "r1", Behaviour::StallFrom(GOOD)).await?;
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
    let (id, key) = server.remote_session("fail").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, &key, "r1", Behaviour::StallFrom(3)).await?;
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

/// A key of the right shape that is not the session's.
fn wrong_key(key: &str) -> String {
    key.chars()
        .map(|c| if c == '0' { '1' } else { '0' })
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_brain_with_the_wrong_key_is_refused_and_counted_and_the_right_one_drives() -> Result<()>
{
    const TICKS: u64 = 300;
    let server = Server::start()?;
    let (id, key) = server.remote_session("wait").await?;
    let wrong = wrong_key(&key);

    // The reference brain with the wrong key: refused at setup, says why, exits.
    let mut refused = std::process::Command::new(common::brain_bin()?)
        .args([
            "--connect",
            &server.zenoh,
            "--session",
            &id,
            "--robot",
            "r1",
        ])
        .args(["--key", &wrong])
        .env("RUST_LOG", "error")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .context("spawn swarmstep-brain")?;
    let start = Instant::now();
    let exit = loop {
        if let Some(exit) = refused.try_wait()? {
            break exit;
        }
        if start.elapsed() > Duration::from_secs(30) {
            let _ = refused.kill();
            bail!("a brain with the wrong key did not give up");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut refused.stderr.take().context("stderr")?, &mut stderr)?;
    assert!(!exit.success(), "{exit}: {stderr}");
    assert!(
        stderr.contains(&format!("wrong attach key for session {id}")),
        "{stderr}"
    );
    let after_setup = server
        .wait_for(&id, "the refused setup counted", |s| {
            counter(s, "r1", "rejected_key") >= 1
        })
        .await?;
    assert_eq!(
        after_setup["brains"]["r1"]["attached"], false,
        "{after_setup}"
    );
    let last_error = after_setup["brains"]["r1"]["last_error"]
        .as_str()
        .unwrap_or("");
    assert!(last_error.contains("wrong attach key"), "{after_setup}");

    // A peer without the key that declares the robot's liveliness token and answers its
    // frames at once: its token does not attach it, its answers are refused and counted.
    let intruder = FakeBrain::attach(&server.zenoh, &id, &wrong, "r1", Behaviour::Eager).await?;
    server.run(&id, TICKS).await?;
    let seen = counter(&after_setup, "r1", "rejected_key");
    let held_off = server
        .wait_for(&id, "the intruder's attach answers counted", |s| {
            counter(s, "r1", "rejected_key") >= seen + 2
        })
        .await?;
    assert_eq!(held_off["brains"]["r1"]["attached"], false, "{held_off}");
    assert_eq!(status(&held_off), "waiting_for_brains", "{held_off}");
    assert_eq!(
        held_off["tick"], 0,
        "no tick without a keyed brain: {held_off}"
    );
    assert_eq!(counter(&held_off, "r1", "replies"), 0, "{held_off}");

    // The right brain attaches next to the intruder, which goes on answering every frame.
    let _brain = server.brain(&id, &key, "r1")?;
    let done = server
        .wait_for(&id, "finished", |s| status(s) == "finished")
        .await?;
    let b = &done["brains"]["r1"];
    assert_eq!(b["attached"], true, "{done}");
    assert_eq!(counter(&done, "r1", "replies"), TICKS, "{done}");
    assert_eq!(counter(&done, "r1", "rejects"), 0, "{done}");
    assert!(
        counter(&done, "r1", "rejected_key") > counter(&held_off, "r1", "rejected_key"),
        "the intruder's commands were refused and counted too: {done}"
    );
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({ "ticks": TICKS })).await?;
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "nothing of the intruder was applied\nremote {remote}\nlocal {local}"
    );
    intruder.detach().await;

    // The OpenAPI document describes the key and its counter.
    let doc = server.get("/openapi.json").await?;
    let schemas = &doc["components"]["schemas"];
    assert!(
        schemas["SessionInfo"]["properties"]["attach_key"].is_object(),
        "{:.300}",
        schemas["SessionInfo"]
    );
    assert!(
        schemas["BrainStatus"]["properties"]["rejected_key"].is_object(),
        "{:.300}",
        schemas["BrainStatus"]
    );
    Ok(())
}
