//! A session with a remote brain survives `kill -9` of the server: the restarted server replays
//! it with the commands its brain sent, to the same world, then waits for the brain, which
//! attaches again with the same key and takes over from the restored tick.

mod common;

use anyhow::{Context, Result};
use common::{Server, free_port, id_and_key, status};
use serde_json::{Value, json};

#[tokio::test]
async fn a_remote_session_is_replayed_from_its_commands_after_kill_9() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let data = dir.path().to_str().context("utf-8 path")?.to_string();
    let zenoh = format!("tcp/127.0.0.1:{}", free_port()?);
    let first = Server::start_with(&["--zenoh", &zenoh, "--data-dir", &data], &zenoh)?;
    let created = first
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "seed": 21, "brains": {"r1": "remote"}}),
        )
        .await?;
    let (id, key) = id_and_key(&created)?;
    let brain = first.brain(&id, &key, "r1")?;
    first
        .wait_for(&id, "attached", |s| s["brains"]["r1"]["attached"] == true)
        .await?;
    first
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 150}))
        .await?;
    let world = first.get(&format!("/v1/sessions/{id}/world")).await?;
    drop(first); // SIGKILL
    drop(brain);

    let zenoh = format!("tcp/127.0.0.1:{}", free_port()?);
    let second = Server::start_with(&["--zenoh", &zenoh, "--data-dir", &data], &zenoh)?;
    let s = second
        .wait_for(&id, "restored", |s| s["tick"] != 0 || status(s) == "failed")
        .await?;
    assert_eq!(status(&s), "waiting_for_brains", "{s}");
    assert_eq!(s["tick"], 150, "{s}");
    assert_eq!(s["attach_key"], key.as_str(), "{s}");
    assert_eq!(
        second.get(&format!("/v1/sessions/{id}/world")).await?,
        world,
        "the replayed world differs"
    );

    // The reference brain is the same code with the same seed, so an all-local session is the
    // same run: the restored world is the uninterrupted run's.
    let local = second
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 21}))
        .await?;
    let local = local["id"].as_str().context("id")?;
    second
        .post(&format!("/v1/sessions/{local}/step"), json!({"ticks": 150}))
        .await?;
    assert_eq!(
        second.get(&format!("/v1/sessions/{local}/world")).await?,
        world
    );

    // A brain attaches again with the same key and takes over from the restored tick.
    let _brain = second.brain(&id, &key, "r1")?;
    let s = second
        .wait_for(&id, "attached again", |s| {
            s["brains"]["r1"]["attached"] == true
        })
        .await?;
    assert_eq!(s["brains"]["r1"]["attached_at_tick"], 150, "{s}");
    let stepped = second
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 20}))
        .await?;
    assert_eq!(stepped["tick"], 170, "{stepped}");
    Ok(())
}

/// Which brain processes serve the two robots of the restart tests.
#[derive(Clone, Copy)]
enum Brains {
    /// `swarmstep-brain`, the reference brain: the run can be checked against an all-local one.
    Rust,
    /// The Python example (`swarmstep.serve`): checked against the same brains uninterrupted.
    Python,
}

fn spawn(server: &Server, how: Brains, id: &str, key: &str) -> Result<Vec<common::Kill>> {
    ["r1", "r2"]
        .iter()
        .map(|r| match how {
            Brains::Rust => server.brain(id, key, r),
            Brains::Python => common::python_brain(&server.zenoh, id, key, r),
        })
        .collect()
}

/// `kill -9` of the server in the middle of a run of `ticks` with both robots remote, then the
/// server started again on the same Zenoh endpoint and data dir: the same two brain processes
/// notice the server is back (no sample of the session's token need say so), claim again (a new
/// lease key: the new server knows neither), go on from the restored tick with the brains they
/// have, and the run finishes. Returns the finished run's summary, and the server to compare on.
async fn resumed_after_kill_9(how: Brains, ticks: u64) -> Result<(Value, Server)> {
    let dir = tempfile::tempdir()?;
    let data = dir.path().to_str().context("utf-8 path")?.to_string();
    let zenoh = format!("tcp/127.0.0.1:{}", free_port()?);
    let args = ["--zenoh", zenoh.as_str(), "--data-dir", data.as_str()];
    let first = Server::start_with(&args, &zenoh)?;
    let (_, id, key) = first.both_remote().await?;
    let mut brains = spawn(&first, how, &id, &key)?;
    first
        .wait_for(&id, "both attached", |s| status(s) == "paused")
        .await?;
    first
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": ticks}}),
        )
        .await?;
    let mid = first
        .wait_for(&id, "a third of the run", |s| {
            s["tick"].as_u64().is_some_and(|t| t >= ticks / 3)
        })
        .await?;
    assert_eq!(status(&mid), "running", "{mid}");
    drop(first); // SIGKILL, mid-run

    let second = Server::start_with(&args, &zenoh)?;
    let back = second
        .wait_for(&id, "both brains attached again", |s| {
            s["brains"]["r1"]["attached"] == true
                && s["brains"]["r2"]["attached"] == true
                && status(s) != "waiting_for_brains"
        })
        .await?;
    let restored = back["tick"].as_u64().context("tick")?;
    assert!(restored >= ticks / 3, "restored at tick {restored}: {back}");
    for b in &mut brains {
        assert!(
            b.0.try_wait()?.is_none(),
            "the brain processes are the same ones"
        );
    }
    let done = second.run_until(&id, json!({ "ticks": ticks })).await?;
    assert_eq!(done["tick"], ticks, "{done}");
    for r in ["r1", "r2"] {
        let b = &done["brains"][r];
        for fault in ["rejects", "stale", "timeouts"] {
            assert_eq!(b[fault], 0, "{r} {fault}: {done}");
        }
    }
    let summary = second.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert_eq!(summary["state_hash_complete"], true, "{summary}");
    drop(brains);
    Ok((summary, second))
}

#[tokio::test(flavor = "multi_thread")]
async fn the_same_rust_brains_finish_a_run_after_kill_9_with_the_all_local_hash() -> Result<()> {
    const TICKS: u64 = 1500;
    let (remote, server) = resumed_after_kill_9(Brains::Rust, TICKS).await?;
    let local = server.run_local(json!({ "ticks": TICKS })).await?;
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "the resumed run is the uninterrupted one\nremote {remote}\nlocal {local}"
    );
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn the_same_python_brains_finish_a_run_after_kill_9_as_if_uninterrupted() -> Result<()> {
    const TICKS: u64 = 600;
    let (resumed, server) = resumed_after_kill_9(Brains::Python, TICKS).await?;
    // The same brains, the same session config and seed, never interrupted.
    let (_, id, key) = server.both_remote().await?;
    let _brains = spawn(&server, Brains::Python, &id, &key)?;
    server
        .wait_for(&id, "both attached", |s| status(s) == "paused")
        .await?;
    server.run_until(&id, json!({ "ticks": TICKS })).await?;
    let straight = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert_eq!(
        resumed["state_hash"], straight["state_hash"],
        "the resumed run is the uninterrupted one\nresumed {resumed}\nstraight {straight}"
    );
    Ok(())
}
