//! Leases of remote brains (docs/PROTOCOL.md, version 4) against a real `swarmstep serve --zenoh`
//! on loopback and real `swarmstep-brain` processes: one owner per robot (a second brain is
//! refused, a take-over fences the first), reset as a protocol event, the summary of a stopped
//! session that never changes when its brains go, one process serving every robot in one
//! exchange, and a brain of protocol version 2 refused with a clear error.

use anyhow::{Context, Result};
use serde_json::{Value, json};

mod common;
use common::{Server, assert_no_rejects, exit_of, id_and_key, spawn_brain_with, status};

/// Both robots of `paper-sim1` remote: the session's id and attach key.
async fn both_remote(server: &Server) -> Result<(String, String)> {
    let s = server
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "brains": {"r1": "remote", "r2": "remote"}}),
        )
        .await?;
    id_and_key(&s)
}

async fn run_to(server: &Server, id: &str, ticks: u64) -> Result<Value> {
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": ticks}}),
        )
        .await?;
    server
        .wait_for(id, "finished", |s| status(s) == "finished")
        .await
}

async fn events(server: &Server, id: &str) -> Result<Vec<Value>> {
    let page = server.get(&format!("/v1/sessions/{id}/events")).await?;
    Ok(page["events"].as_array().cloned().unwrap_or_default())
}

fn of_kind<'a>(events: &'a [Value], kind: &str) -> Vec<&'a Value> {
    events.iter().filter(|e| e["type"] == kind).collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn one_brain_process_serves_both_robots_and_hashes_like_all_local() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = both_remote(&server).await?;
    let _brain = spawn_brain_with(&server.zenoh, &id, &key, "r1,r2", &[])?;
    let done = run_to(&server, &id, 300).await?;
    let (b1, b2) = (&done["brains"]["r1"], &done["brains"]["r2"]);
    assert_eq!(b1["brain"], b2["brain"], "one process holds both: {done}");
    assert_eq!(
        (&b1["epoch"], &b2["epoch"]),
        (&json!(1), &json!(1)),
        "{done}"
    );
    assert_no_rejects(b1);
    assert_no_rejects(b2);
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({"ticks": 300})).await?;
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "{remote}\n{local}"
    );
    assert_eq!(remote["state_hash_complete"], true, "{remote}");
    Ok(())
}

/// Finding 1: a reset used to send the frame of tick 0 to a brain that had processed tick 299,
/// which refused it, and the session waited for ever. Now the brain gets new leases with fresh
/// setups, and the session runs on from tick 0 exactly like a fresh all-local one.
#[tokio::test(flavor = "multi_thread")]
async fn a_reset_mid_run_with_both_brains_remote_runs_on_to_the_all_local_hash() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = both_remote(&server).await?;
    let _brain = spawn_brain_with(&server.zenoh, &id, &key, "r1,r2", &[])?;
    server
        .wait_for(&id, "attached", |s| status(s) == "paused")
        .await?;
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 100_000}}),
        )
        .await?;
    server
        .wait_for(&id, "tick 150", |s| s["tick"].as_u64() > Some(150))
        .await?;
    server
        .post(&format!("/v1/sessions/{id}/pause"), json!({}))
        .await?;
    let reset = server
        .post(&format!("/v1/sessions/{id}/reset"), json!({}))
        .await?;
    assert_eq!(reset["tick"], 0, "{reset}");
    let ready = server
        .wait_for(&id, "the brains took the reset", |s| {
            status(s) == "paused" && s["brains"]["r1"]["attached"] == true
        })
        .await?;
    assert_eq!(
        ready["brains"]["r1"]["epoch"], 2,
        "a reset is a new epoch: {ready}"
    );
    let stepped = server
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 300}))
        .await?;
    assert_eq!(stepped["tick"], 300, "{stepped:.300}");
    let summary = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({"ticks": 300})).await?;
    assert_eq!(
        summary["state_hash"], local["state_hash"],
        "{summary}\n{local}"
    );
    let after = server.get(&format!("/v1/sessions/{id}")).await?;
    for r in ["r1", "r2"] {
        assert_no_rejects(&after["brains"][r]);
        assert_eq!(after["brains"][r]["timeouts"], 0, "{after}");
    }
    let log = events(&server, &id).await?;
    let attached = of_kind(&log, "brain_attached");
    assert!(
        attached
            .iter()
            .any(|e| e["tick"] == 0 && e["robot"] == "r1"),
        "the brain attached again at tick 0 after the reset: {log:?}"
    );
    Ok(())
}

/// A reset to another seed: the brains rebuild with that seed's robot seeds, and the run hashes
/// like a fresh all-local run under it.
#[tokio::test(flavor = "multi_thread")]
async fn a_reset_to_another_seed_with_a_remote_brain_hashes_like_that_seed_locally() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let _brain = spawn_brain_with(&server.zenoh, &id, &key, "r1", &[])?;
    run_to(&server, &id, 50).await?;
    server
        .post(&format!("/v1/sessions/{id}/reset"), json!({"seed": 7}))
        .await?;
    server
        .wait_for(&id, "the brain took the reset", |s| {
            status(s) == "paused" && s["brains"]["r1"]["attached"] == true && s["seed"] == 7
        })
        .await?;
    run_to(&server, &id, 200).await?;
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 7}))
        .await?;
    let lid = local["id"].as_str().context("id")?.to_string();
    run_to(&server, &lid, 200).await?;
    let local = server.get(&format!("/v1/sessions/{lid}/summary")).await?;
    assert_eq!(remote["seed"], 7, "{remote}");
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "{remote}\n{local}"
    );
    Ok(())
}

/// Finding 2: the `state_hash` of a finished session used to change when its brain exited.
#[tokio::test(flavor = "multi_thread")]
async fn a_finished_sessions_summary_does_not_change_when_its_brain_exits() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let mut brain = spawn_brain_with(&server.zenoh, &id, &key, "r1", &[])?;
    run_to(&server, &id, 200).await?;
    let before = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert_eq!(before["state_hash_complete"], true, "{before}");
    let local = server.run_local(json!({"ticks": 200})).await?;
    assert_eq!(before["state_hash"], local["state_hash"]);

    brain.0.kill()?;
    brain.0.wait()?;
    server
        .wait_for(&id, "detached", |s| s["brains"]["r1"]["attached"] == false)
        .await?;
    let after = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert_eq!(after["state_hash"], before["state_hash"], "{after}");
    assert_eq!(after["state_hash_complete"], true, "{after}");
    let exported: Value = server
        .http
        .get(format!(
            "{}/v1/sessions/{id}/export/summary.json",
            server.url
        ))
        .send()
        .await?
        .json()
        .await?;
    assert_eq!(exported["state_hash"], before["state_hash"], "{exported}");
    Ok(())
}

/// Finding 3: a second brain holding the key for a robot used to be accepted next to the first,
/// their commands interleaving. Now it is refused with a clear error; with `--take-over` it
/// replaces the first, which is fenced and told, and `brain_replaced` is recorded.
#[tokio::test(flavor = "multi_thread")]
async fn a_second_brain_is_refused_and_a_take_over_fences_the_first() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let mut first = spawn_brain_with(&server.zenoh, &id, &key, "r1", &[])?;
    let attached = server
        .wait_for(&id, "attached", |s| status(s) == "paused")
        .await?;
    let owner = attached["brains"]["r1"]["brain"].clone();

    let mut second = spawn_brain_with(&server.zenoh, &id, &key, "r1", &[])?;
    let (exit, stderr) = exit_of(&mut second.0).await?;
    assert!(!exit.success(), "{exit}: {stderr}");
    assert!(
        stderr.contains("held by brain") && stderr.contains("--take-over"),
        "the refusal says who holds the robot and how to replace it: {stderr}"
    );
    let refused = server.get(&format!("/v1/sessions/{id}")).await?;
    assert_eq!(refused["brains"]["r1"]["refused_claims"], 1, "{refused}");
    assert_eq!(refused["brains"]["r1"]["brain"], owner, "{refused}");
    assert_eq!(
        of_kind(&events(&server, &id).await?, "brain_attached").len(),
        1,
        "one brain attached"
    );

    let _third = spawn_brain_with(&server.zenoh, &id, &key, "r1", &["--take-over"])?;
    let replaced = server
        .wait_for(&id, "replaced", |s| {
            s["brains"]["r1"]["replaced"] == 1 && s["brains"]["r1"]["attached"] == true
        })
        .await?;
    assert_ne!(replaced["brains"]["r1"]["brain"], owner, "{replaced}");
    assert_eq!(replaced["brains"]["r1"]["epoch"], 2, "{replaced}");
    let (exit, stderr) = exit_of(&mut first.0).await?;
    assert!(
        exit.success(),
        "the fenced brain ends cleanly: {exit}: {stderr}"
    );
    assert!(stderr.contains("took over"), "{stderr}");
    let log = events(&server, &id).await?;
    let r = of_kind(&log, "brain_replaced");
    assert_eq!(r.len(), 1, "{log:?}");
    assert_eq!(r[0]["previous"], owner, "{log:?}");

    // The new owner drives; it took over at tick 0 with a fresh brain, so the run is the
    // all-local one.
    let done = run_to(&server, &id, 200).await?;
    assert_no_rejects(&done["brains"]["r1"]);
    let summary = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({"ticks": 200})).await?;
    assert_eq!(summary["state_hash"], local["state_hash"]);
    Ok(())
}

/// A brain of protocol version 2 asks for its setup on the old key: it gets an error that names
/// the current version instead of waiting for ever.
#[tokio::test(flavor = "multi_thread")]
async fn a_version_2_brain_is_told_to_upgrade() -> Result<()> {
    let server = Server::start()?;
    let (id, _) = server.r1_remote().await?;
    let mut config = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"client\"".to_string()),
        ("connect/endpoints", json!([server.zenoh]).to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        config
            .insert_json5(k, &v)
            .map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))?;
    }
    let z = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("open: {e}"))?;
    let replies = z
        .get(format!("swarmstep/{id}/r1/setup"))
        .payload(r#"{"protocol_version": 2, "session": "s1", "robot": "r1"}"#)
        .timeout(std::time::Duration::from_secs(5))
        .await
        .map_err(|e| anyhow::anyhow!("get: {e}"))?;
    let reply = replies
        .recv_async()
        .await
        .map_err(|e| anyhow::anyhow!("no reply: {e}"))?;
    let why = match reply.result() {
        Ok(_) => anyhow::bail!("a version 2 setup query was answered"),
        Err(e) => e.payload().try_to_string().unwrap_or_default().into_owned(),
    };
    assert!(why.contains("protocol version 4"), "{why}");
    let _ = z.close().await;
    Ok(())
}
