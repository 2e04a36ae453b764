//! Misbehaving remote brains against a real `swarmstep serve --zenoh` on loopback.
//!
//! The brains here are small stand-in peers written with the zenoh crate straight from
//! docs/PROTOCOL.md (a client session, multicast scouting off, a claim, the `…/lease`, `…/tick`
//! and `…/state` queryables, then the `…/alive` token, every answer signed with the attach key):
//! they answer for the wrong tick, robot, epoch or protocol version, answer garbage, refuse,
//! answer late, stall, or give bad digests. Each misdeed must be counted in `brains.<robot>` of
//! the session status and never applied, while the server and a local session next to it keep
//! running; `hold` and `fail` must do what PROTOCOL.md says. A brain with the wrong attach key,
//! and a peer without the key that answers another brain's frames, are refused, counted apart
//! from the owner's faults, and never applied.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

mod common;
use common::{Server, id_and_key, status};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::lease::KeyShare;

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
#[derive(Debug, Clone, Copy, PartialEq)]
enum Behaviour {
    /// A well-formed command for the frame's tick + 1.
    WrongTick,
    /// A payload that is not JSON.
    Garbage,
    /// A binary batch of commands (docs/PROTOCOL.md, "Binary tick messages") cut short in its
    /// session name.
    BinaryCutShort,
    /// A well-formed command for the frame's tick, in the name of another robot.
    WrongRobot,
    /// A well-formed command for the frame, of another protocol version.
    OtherVersion,
    /// A well-formed command under the epoch before the frame's (a fenced owner's answer).
    OldEpoch,
    /// A signed refusal of the frame.
    Refuse,
    /// Answers frames before this tick, then keeps every later query open without replying.
    StallFrom(u64),
    /// The right command, sent twice the deadline after the frame.
    Late,
    /// The right command at once, as fast as it can.
    Eager,
    /// The right commands, and digests for the tick before the one it answered last.
    DigestForAnotherTick,
    /// The right commands, and digests that are not SHA-256 hex.
    DigestNotHex,
    /// The right commands, and an error reply to every state query.
    DigestError,
    /// The right commands; every state query (digest, snapshot) is held open, never answered.
    HoldState,
}

/// Wheel speeds the stand-in brain answers with while it behaves.
const LEFT: f64 = 0.05;
const RIGHT: f64 = 0.03;

/// A stand-in brain peer: its own Zenoh client session on loopback.
struct FakeBrain {
    session: zenoh::Session,
    /// Its brain id.
    id: String,
    task: tokio::task::JoinHandle<()>,
}

async fn client(endpoint: &str) -> Result<zenoh::Session> {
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
    zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("open zenoh on {endpoint}: {e}"))
}

fn brain_id() -> String {
    use std::hash::{BuildHasher, Hasher};
    let h = |i: u64| {
        let mut s = std::collections::hash_map::RandomState::new().build_hasher();
        s.write_u64(i);
        s.finish()
    };
    format!("{:016x}{:016x}", h(1), h(2))
}

/// A fresh key share (its secret from the standard library's random hasher keys: enough for a
/// test peer).
fn key_share() -> KeyShare {
    let mut secret = [0u8; 32];
    for chunk in secret.chunks_mut(16) {
        chunk.copy_from_slice(
            &u128::from_str_radix(&brain_id(), 16)
                .unwrap_or(7)
                .to_le_bytes(),
        );
    }
    KeyShare::from_secret(secret)
}

/// Send claim `claim` of brain `id` signed with `attachment`; the reply's JSON, or the error
/// reply's text as an error.
async fn send_claim(
    z: &zenoh::Session,
    session: &str,
    claim: &str,
    attachment: String,
) -> Result<Value> {
    let replies = z
        .get(format!("swarmstep/{session}/claim"))
        .payload(claim.to_string())
        .attachment(attachment)
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| anyhow::anyhow!("claim: {e}"))?;
    let answer = replies
        .recv_async()
        .await
        .map_err(|e| anyhow::anyhow!("claim: no answer: {e}"))?;
    match answer.result() {
        Ok(sample) => Ok(serde_json::from_slice(&sample.payload().to_bytes())?),
        Err(e) => bail!(
            "claim refused: {}",
            e.payload().try_to_string().unwrap_or_default()
        ),
    }
}

impl FakeBrain {
    /// A stand-in brain holding attach key `key` for `robot`: it claims the robot, answers its
    /// lease queries, and answers frames as `how` says, signing everything with `key`.
    async fn attach(
        endpoint: &str,
        session: &str,
        key: &str,
        robot: &str,
        how: Behaviour,
    ) -> Result<Self> {
        let z = client(endpoint).await?;
        let id = brain_id();
        let share = key_share();
        let claim = json!({"protocol_version": 4, "session": session, "brain": id,
                           "robots": [robot], "take_over": false,
                           "key_share": share.public()})
        .to_string();
        let signed = attach::sign(key, Kind::Claim, session, &id, claim.as_bytes());
        let reply = send_claim(&z, session, &claim, signed).await?;
        let theirs = reply["key_share"]
            .as_str()
            .with_context(|| format!("the claim reply has no key_share: {reply}"))?;
        let lease_key = share.agree(theirs, key, session, &id, share.public(), theirs)?;
        // Everything after the claim is signed with the lease key.
        let sign = {
            let (key, session, id) = (lease_key, session.to_string(), id.clone());
            move |kind: Kind, text: &str| attach::sign(&key, kind, &session, &id, text.as_bytes())
        };
        let prefix = format!("swarmstep/{session}/brain/{id}");
        let ticks = z
            .declare_queryable(format!("{prefix}/tick"))
            .await
            .map_err(|e| anyhow::anyhow!("declare tick queryable: {e}"))?;
        let leases = z
            .declare_queryable(format!("{prefix}/lease"))
            .await
            .map_err(|e| anyhow::anyhow!("declare lease queryable: {e}"))?;
        let states = z
            .declare_queryable(format!("{prefix}/state"))
            .await
            .map_err(|e| anyhow::anyhow!("declare state queryable: {e}"))?;
        let token = z
            .liveliness()
            .declare_token(format!("{prefix}/alive"))
            .await
            .map_err(|e| anyhow::anyhow!("declare liveliness: {e}"))?;
        let (session, brain) = (session.to_string(), id.clone());
        let task = tokio::spawn(async move {
            let _token = token;
            let mut epoch = 0u64;
            let mut last: Option<u64> = None;
            // Stalled queries stay open here (never replied to) until the brain goes.
            let mut held = Vec::new();
            loop {
                let q = tokio::select! {
                    q = ticks.recv_async() => q,
                    l = leases.recv_async() => {
                        let Ok(l) = l else { break };
                        let query: Value = l
                            .payload()
                            .and_then(|p| serde_json::from_slice(&p.to_bytes()).ok())
                            .unwrap_or(Value::Null);
                        epoch = query["leases"][0]["epoch"].as_u64().unwrap_or(epoch);
                        let robots: Vec<Value> = query["leases"]
                            .as_array()
                            .map(|a| a.iter().map(|l| l["robot"].clone()).collect())
                            .unwrap_or_default();
                        let answer = json!({"protocol_version": 4, "session": session,
                            "brain": brain, "answer": query["challenge"], "robots": robots})
                        .to_string();
                        let sig = sign(Kind::LeaseReply, &answer);
                        let _ = l.reply(l.key_expr().clone(), answer).attachment(sig).await;
                        continue;
                    }
                    q = states.recv_async() => {
                        let Ok(q) = q else { break };
                        if how == Behaviour::HoldState {
                            held.push(q);
                            continue;
                        }
                        let digest = |d: &str, tick: Option<u64>| json!({
                            "protocol_version": 4, "session": session, "brain": brain,
                            "digests": [{"robot": "r1", "epoch": epoch, "tick": tick,
                                         "digest": d}]}).to_string();
                        let text = match how {
                            Behaviour::DigestError => {
                                let _ = q.reply_err("no digests here").await;
                                continue;
                            }
                            Behaviour::DigestNotHex => digest("not a digest", last),
                            Behaviour::DigestForAnotherTick => {
                                digest(&"ab".repeat(32), last.map(|t| t.saturating_sub(1)))
                            }
                            _ => digest(&"cd".repeat(32), last),
                        };
                        let sig = sign(Kind::StateReply, &text);
                        let _ = q.reply(q.key_expr().clone(), text).attachment(sig).await;
                        continue;
                    }
                };
                let Ok(q) = q else { break };
                let batch: Value = q
                    .payload()
                    .and_then(|p| serde_json::from_slice(&p.to_bytes()).ok())
                    .unwrap_or(Value::Null);
                let frame = &batch["frames"][0];
                let tick = batch["tick"].as_u64().unwrap_or(0);
                let reply = |commands: Value, refused: Value| {
                    json!({"protocol_version": 4, "session": session, "brain": brain,
                           "tick": tick, "commands": commands, "refused": refused})
                    .to_string()
                };
                let command = |tick: u64| {
                    json!({"protocol_version": frame["protocol_version"], "tick": tick,
                           "robot": frame["robot"], "epoch": frame["epoch"],
                           "left": LEFT, "right": RIGHT})
                };
                let with = |edit: &dyn Fn(&mut Value)| {
                    let mut c = command(tick);
                    edit(&mut c);
                    reply(json!([c]), json!([]))
                };
                let payload = match how {
                    Behaviour::WrongTick => reply(json!([command(tick + 1)]), json!([])),
                    Behaviour::Garbage => "{\"tick\": 0, \"commands\": [{\"left\": ".to_string(),
                    // The mark, protocol version 4, then a session name of 2 bytes with 1 sent.
                    Behaviour::BinaryCutShort => "SSC1\u{4}\0\0\0\u{2}\0\0\0s".to_string(),
                    Behaviour::WrongRobot => with(&|c| c["robot"] = json!("r2")),
                    Behaviour::OtherVersion => with(&|c| c["protocol_version"] = json!(99)),
                    Behaviour::OldEpoch => with(&|c| {
                        c["epoch"] = json!(c["epoch"].as_u64().unwrap_or(1).saturating_sub(1))
                    }),
                    Behaviour::Refuse => reply(
                        json!([]),
                        json!([{"robot": frame["robot"], "epoch": frame["epoch"],
                                "tick": tick, "message": "this brain refuses every frame"}]),
                    ),
                    Behaviour::StallFrom(from) if tick >= from => {
                        held.push(q);
                        continue;
                    }
                    Behaviour::Late => {
                        let text = reply(json!([command(tick)]), json!([]));
                        let sig = sign(Kind::Command, &text);
                        tokio::spawn(async move {
                            tokio::time::sleep(Duration::from_millis(2 * TIMEOUT_MS)).await;
                            let _ = q.reply(q.key_expr().clone(), text).attachment(sig).await;
                        });
                        continue;
                    }
                    _ => {
                        last = Some(tick);
                        reply(json!([command(tick)]), json!([]))
                    }
                };
                let sig = sign(Kind::Command, &payload);
                let _ = q.reply(q.key_expr().clone(), payload).attachment(sig).await;
            }
        });
        Ok(FakeBrain {
            session: z,
            id,
            task,
        })
    }

    /// A peer without the session's key that declares a queryable on brain `victim`'s tick key
    /// and answers every frame at once, signed with `key` (not the session's).
    async fn intrude(endpoint: &str, session: &str, key: &str, victim: &str) -> Result<Self> {
        let z = client(endpoint).await?;
        let ticks = z
            .declare_queryable(format!("swarmstep/{session}/brain/{victim}/tick"))
            .await
            .map_err(|e| anyhow::anyhow!("declare tick queryable: {e}"))?;
        let (key, session, victim) = (key.to_string(), session.to_string(), victim.to_string());
        let id = victim.clone();
        let task = tokio::spawn(async move {
            while let Ok(q) = ticks.recv_async().await {
                let batch: Value = q
                    .payload()
                    .and_then(|p| serde_json::from_slice(&p.to_bytes()).ok())
                    .unwrap_or(Value::Null);
                let f = &batch["frames"][0];
                let text = json!({"protocol_version": 4, "session": session, "brain": victim,
                    "tick": batch["tick"], "commands": [{"protocol_version": 4,
                    "tick": batch["tick"], "robot": f["robot"], "epoch": f["epoch"],
                    "left": -0.2, "right": 0.2}]})
                .to_string();
                let sig = attach::sign(&key, Kind::Command, &session, &victim, text.as_bytes());
                let _ = q.reply(q.key_expr().clone(), text).attachment(sig).await;
                let _ = q.reply_err("and an error for good measure").await;
            }
        });
        Ok(FakeBrain {
            session: z,
            id,
            task,
        })
    }

    async fn detach(self) {
        self.task.abort();
        let _ = self.task.await;
        let _ = self.session.close().await;
    }
}

/// Run session `id` for `ticks` beside an intruder on brain `victim`'s tick key and check the
/// outcome: the owner stayed attached and answered every tick with no fault of its own, nobody
/// took the robot over, the intruder's answers were counted as foreign (more than `before`
/// had), and nothing of them was applied: the run's hash is the all-local one.
async fn the_owner_ran_clean_beside_an_intruder(
    server: &Server,
    id: &str,
    victim: &str,
    ticks: u64,
    before: &Value,
) -> Result<()> {
    server.run(id, ticks).await?;
    let done = server
        .wait_for(id, "finished", |s| status(s) == "finished")
        .await?;
    let b = &done["brains"]["r1"];
    assert_eq!(
        (&b["attached"], &b["brain"]),
        (&json!(true), &json!(victim)),
        "{done}"
    );
    assert_eq!(counter(&done, "r1", "replies"), ticks, "{done}");
    for owner_fault in ["rejects", "stale", "timeouts", "replaced"] {
        assert_eq!(
            counter(&done, "r1", owner_fault),
            0,
            "{owner_fault}: {done}"
        );
    }
    assert!(
        counter(&done, "r1", "foreign") > counter(before, "r1", "foreign"),
        "the intruder's answers were refused and counted as foreign: {done}"
    );
    let events = server.get(&format!("/v1/sessions/{id}/events")).await?;
    assert!(
        !events.to_string().contains("brain_replaced"),
        "nobody took the robot over: {events}"
    );
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({ "ticks": ticks })).await?;
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "nothing of the intruder was applied\nremote {remote}\nlocal {local}"
    );
    Ok(())
}

/// Wait until the server's peer routes queries on brain `victim`'s tick key to an intruder's
/// queryable: a probe from another client gets an answer that is not an error (the real brain
/// refuses the unsigned probe with one; the intruder answers everything).
async fn routed_to_intruder(endpoint: &str, session: &str, victim: &str) -> Result<()> {
    let z = client(endpoint).await?;
    let key = format!("swarmstep/{session}/brain/{victim}/tick");
    let start = Instant::now();
    let routed = loop {
        let replies = z
            .get(&key)
            .payload("{}")
            .timeout(Duration::from_secs(1))
            .await
            .map_err(|e| anyhow::anyhow!("probe: {e}"))?;
        let mut answered = false;
        while let Ok(r) = replies.recv_async().await {
            answered |= r.result().is_ok();
        }
        if answered {
            break true;
        }
        if start.elapsed() > Duration::from_secs(20) {
            break false;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let _ = z.close().await;
    if !routed {
        bail!("the intruder's queryable on {key} was never routed to within 20 s");
    }
    Ok(())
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
async fn a_brain_answering_a_cut_binary_batch_is_rejected_and_never_applied() -> Result<()> {
    never_applied_under_wait(
        Behaviour::BinaryCutShort,
        "rejects",
        "not a valid binary message at session: text of 2 bytes at byte 8, but only 1 bytes follow",
    )
    .await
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
async fn a_command_under_an_old_epoch_is_stale_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::OldEpoch, "stale", "epoch 0").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_signed_refusal_is_the_owners_reject_and_never_applied() -> Result<()> {
    never_applied_under_wait(Behaviour::Refuse, "rejects", "refuses every frame").await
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
    let after_claim = server
        .wait_for(&id, "the refused claim counted", |s| {
            counter(s, "r1", "foreign") >= 1
        })
        .await?;
    assert_eq!(
        after_claim["brains"]["r1"]["attached"], false,
        "{after_claim}"
    );
    let last_error = after_claim["brains"]["r1"]["last_error"]
        .as_str()
        .unwrap_or("");
    assert!(last_error.contains("wrong attach key"), "{after_claim}");
    // A stand-in brain with the wrong key cannot claim either.
    assert!(
        FakeBrain::attach(&server.zenoh, &id, &wrong, "r1", Behaviour::Eager)
            .await
            .is_err()
    );

    // The right brain attaches; a peer without the key answers that brain's frames at once
    // (and with an error reply as well). Its answers are foreign: never applied, and not the
    // owner's faults.
    let _brain = server.brain(&id, &key, "r1")?;
    let attached = server
        .wait_for(&id, "attached", |s| s["brains"]["r1"]["attached"] == true)
        .await?;
    let victim = attached["brains"]["r1"]["brain"]
        .as_str()
        .context("the holder's brain id")?
        .to_string();
    // A claim with the wrong key now: refused, and the owner's counters and last error are
    // not an intruder's to touch.
    assert!(
        FakeBrain::attach(&server.zenoh, &id, &wrong, "r1", Behaviour::Eager)
            .await
            .is_err()
    );
    let owner = server.get(&format!("/v1/sessions/{id}")).await?;
    assert_eq!(
        (
            &owner["brains"]["r1"]["foreign"],
            &owner["brains"]["r1"]["last_error"]
        ),
        (
            &attached["brains"]["r1"]["foreign"],
            &attached["brains"]["r1"]["last_error"]
        ),
        "{owner}"
    );
    let intruder = FakeBrain::intrude(&server.zenoh, &id, &wrong, &victim).await?;
    routed_to_intruder(&server.zenoh, &id, &victim).await?;
    the_owner_ran_clean_beside_an_intruder(&server, &id, &victim, TICKS, &after_claim).await?;
    assert_eq!(intruder.id, victim);
    intruder.detach().await;

    // The OpenAPI document describes the key and the counters.
    let doc = server.get("/openapi.json").await?;
    let schemas = &doc["components"]["schemas"];
    assert!(
        schemas["SessionInfo"]["properties"]["attach_key"].is_object(),
        "{:.300}",
        schemas["SessionInfo"]
    );
    for field in [
        "foreign",
        "stale",
        "rejects",
        "refused_claims",
        "replaced",
        "epoch",
        "brain",
    ] {
        assert!(
            schemas["BrainStatus"]["properties"][field].is_object(),
            "{field}: {:.300}",
            schemas["BrainStatus"]
        );
    }
    Ok(())
}

/// Protocol 4's lease keys: a peer that holds the session's attach key (a fenced former owner,
/// a second process given the key) but not the brain's lease sees every tick query of the brain
/// and answers each at once, signed with the attach key. None of it is applied — every answer is
/// `foreign`, the run's hash is the all-local one — and it cannot take the brain's key over by
/// claiming under the brain's id either: that claim is refused, and names why.
#[tokio::test(flavor = "multi_thread")]
async fn a_peer_holding_the_attach_key_cannot_answer_for_a_brain() -> Result<()> {
    const TICKS: u64 = 1000;
    let server = Server::start()?;
    let (id, key) = server.remote_session("wait").await?;
    let _brain = server.brain(&id, &key, "r1")?;
    let attached = server
        .wait_for(&id, "attached", |s| s["brains"]["r1"]["attached"] == true)
        .await?;
    let victim = attached["brains"]["r1"]["brain"]
        .as_str()
        .context("the holder's brain id")?
        .to_string();

    // A claim under the victim's id, signed with the attach key alone: refused, signed.
    let z = client(&server.zenoh).await?;
    let share = key_share();
    let claim = json!({"protocol_version": 4, "session": id, "brain": victim,
                       "robots": ["r1"], "take_over": true, "key_share": share.public()})
    .to_string();
    let signed = attach::sign(&key, Kind::Claim, &id, &victim, claim.as_bytes());
    let refused = send_claim(&z, &id, &claim, signed).await?;
    assert_eq!(refused["refused"]["code"], "bad_claim", "{refused}");
    assert!(
        refused["refused"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("already holds a lease key")),
        "{refused}"
    );
    assert!(refused.get("key_share").is_none(), "{refused}");
    // With a second signature that is not the lease key's: refused the same way.
    let forged = format!(
        "{} {}",
        attach::sign(&key, Kind::Claim, &id, &victim, claim.as_bytes()),
        attach::sign(&key, Kind::Claim, &id, &victim, claim.as_bytes())
    );
    let refused = send_claim(&z, &id, &claim, forged).await?;
    assert_eq!(refused["refused"]["code"], "bad_claim", "{refused}");
    let _ = z.close().await;

    let intruder = FakeBrain::intrude(&server.zenoh, &id, &key, &victim).await?;
    routed_to_intruder(&server.zenoh, &id, &victim).await?;
    the_owner_ran_clean_beside_an_intruder(&server, &id, &victim, TICKS, &attached).await?;
    intruder.detach().await;
    Ok(())
}

/// A brain whose digest is not for the session's tick, not a SHA-256, or refused: the summary
/// of the stopped session says the hash is incomplete and names the robot, instead of hashing
/// something else.
async fn a_bad_digest_leaves_the_hash_incomplete(how: Behaviour, says: &str) -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.remote_session("wait").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, &key, "r1", how).await?;
    server
        .wait_for(&id, "attached", |s| s["brains"]["r1"]["attached"] == true)
        .await?;
    server.run(&id, 20).await?;
    let done = server
        .wait_for(&id, "finished", |s| status(s) == "finished")
        .await?;
    let summary = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert_eq!(summary["state_hash_complete"], false, "{summary}");
    assert_eq!(summary["state_hash_missing"], json!(["r1"]), "{summary}");
    let last_error = done["brains"]["r1"]["last_error"].as_str().unwrap_or("");
    assert!(last_error.contains(says), "{last_error:?}: {done}");
    brain.detach().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn a_digest_for_another_tick_is_refused_and_the_summary_says_so() -> Result<()> {
    a_bad_digest_leaves_the_hash_incomplete(Behaviour::DigestForAnotherTick, "is for tick 18").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_digest_that_is_not_sha256_is_refused_and_the_summary_says_so() -> Result<()> {
    a_bad_digest_leaves_the_hash_incomplete(Behaviour::DigestNotHex, "64 lowercase hex").await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_digest_query_answered_with_an_error_leaves_the_hash_incomplete() -> Result<()> {
    a_bad_digest_leaves_the_hash_incomplete(Behaviour::DigestError, "error reply").await
}

/// A brain that holds every state query open stalls neither its session nor the readers of
/// it: each neuron read of its robot is a 502 that says what it waited for, and meanwhile the
/// session runs on and answers signals, summaries and a pause.
#[tokio::test(flavor = "multi_thread")]
async fn a_brain_holding_state_queries_stalls_nothing() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.remote_session("wait").await?;
    let brain = FakeBrain::attach(&server.zenoh, &id, &key, "r1", Behaviour::HoldState).await?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server.run(&id, 1_000_000).await?;
    server
        .wait_for(&id, "tick 5", |s| s["tick"].as_u64() >= Some(5))
        .await?;
    let reads: Vec<_> = (0..20)
        .map(|_| {
            let http = server.http.clone();
            let url = format!("{}/v1/sessions/{id}/robots/r1/neurons", server.url);
            tokio::spawn(async move {
                let r = http.get(url).send().await?;
                let code = r.status().as_u16();
                let body: Value = r.json().await?;
                anyhow::Ok((code, body))
            })
        })
        .collect();
    let others = async {
        let signal = server
            .post(
                &format!("/v1/sessions/{id}/signals"),
                json!({"value": 1.0, "robots": ["r2"]}),
            )
            .await?;
        let summary = server.get(&format!("/v1/sessions/{id}/summary")).await?;
        let world = server.get(&format!("/v1/sessions/{id}/world")).await?;
        anyhow::Ok((signal, summary, world))
    };
    let (signal, summary, world) = others.await?;
    // While the reads wait: how long the session's other routes take (printed, not judged: a
    // slow machine must not fail the test; docs in the note come from this line).
    let mut took = Vec::new();
    let since = Instant::now();
    while since.elapsed() < Duration::from_secs(3) {
        for route in ["summary", "world"] {
            let t = Instant::now();
            server.get(&format!("/v1/sessions/{id}/{route}")).await?;
            took.push(t.elapsed());
        }
        let t = Instant::now();
        server
            .post(
                &format!("/v1/sessions/{id}/signals"),
                json!({"value": 0.5, "robots": ["r2"]}),
            )
            .await?;
        took.push(t.elapsed());
    }
    took.sort();
    let at = |q: f64| took[((took.len() - 1) as f64 * q) as usize];
    eprintln!(
        "signal/summary/world while the held robot's reads wait: {} calls, p50 {:?}, p99 {:?}, max {:?}",
        took.len(),
        at(0.5),
        at(0.99),
        at(1.0)
    );
    assert!(signal["tick"].is_u64(), "{signal}");
    assert!(summary["state_hash"].is_string(), "{summary}");
    assert!(world["tick"].is_u64(), "{world}");
    let mut timed_out = 0;
    for read in reads {
        let (code, body) = read.await??;
        assert_eq!(
            code, 502,
            "every read of the held robot is the brain's 502: {body}"
        );
        assert_eq!(body["error"]["code"], "brain_unavailable", "{body}");
        let m = body["error"]["message"].as_str().unwrap_or("");
        assert!(
            m.contains("state quer"),
            "the 502 says what it waited for: {m}"
        );
        timed_out += usize::from(m.contains("did not answer the state query"));
    }
    // As many as a brain may hold open waited for it; the others were answered at once.
    assert_eq!(timed_out, swarmstep_server::remote::MAX_OPEN_SNAPSHOTS);
    let paused = server
        .post(&format!("/v1/sessions/{id}/pause"), json!({}))
        .await?;
    assert_eq!(status(&paused), "paused", "{paused}");
    assert!(
        paused["tick"].as_u64() > Some(5),
        "the session ran on: {paused}"
    );
    brain.detach().await;
    Ok(())
}
