//! A session with a remote brain survives `kill -9` of the server: the restarted server replays
//! it with the commands its brain sent, to the same world, then waits for the brain, which
//! attaches again with the same key and takes over from the restored tick.

mod common;

use anyhow::{Context, Result};
use common::{Server, free_port, id_and_key, status};
use serde_json::json;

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
