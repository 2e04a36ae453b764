//! Remote brains through a Zenoh router: a real `swarmstep serve --zenoh-connect ROUTER` (no
//! listening of its own), real `swarmstep-brain` processes connected to the same router, and the
//! router itself a separate process (`zenoh-router`, zenoh's own router in a session of mode
//! `router`) on a free loopback port, multicast scouting off. The router is killed and restarted
//! mid-run; the run must go on by itself and end with the uninterrupted run's state_hash.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

mod common;
use common::{Kill, Server, assert_no_rejects, free_port, python_brain, python_brain_with, status};

/// Rewards of the compared runs: the count the other remote test files use (see remote.rs).
const REWARDS: u32 = 5;

/// The test-only router process, listening on `endpoint`.
fn router(endpoint: &str) -> Result<Kill> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_zenoh-router"))
        .arg(endpoint)
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .spawn()
        .context("spawn zenoh-router")?;
    let stdout = child.stdout.take().context("stdout")?;
    let child = Kill(child);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    if !line.starts_with("routing on") {
        bail!("zenoh-router did not start on {endpoint}: {line:?}");
    }
    Ok(child)
}

/// A router on a free port, and a server connected to it (and to nothing else).
fn server_behind_router() -> Result<(Kill, Server, String)> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let r = router(&endpoint)?;
    let server = Server::start_with(&["--zenoh-connect", &endpoint], &endpoint)?;
    Ok((r, server, endpoint))
}

/// A paper-sim1 session with both brains remote, both attached through the router; returns its
/// id once it is paused and ready.
async fn both_brains_attached(server: &Server) -> Result<(String, Vec<Kill>)> {
    let (s, id, key) = server.both_remote().await?;
    assert_eq!(status(&s), "waiting_for_brains", "{s}");
    let brains = vec![
        server.brain(&id, &key, "r1")?,
        server.brain(&id, &key, "r2")?,
    ];
    let ready = server
        .wait_for(&id, "both brains attached", |s| status(s) == "paused")
        .await?;
    for r in ["r1", "r2"] {
        assert_eq!(ready["brains"][r]["attached"], true, "{ready}");
    }
    Ok((id, brains))
}

fn count(events: &str, what: &str) -> usize {
    events.matches(what).count()
}

#[tokio::test(flavor = "multi_thread")]
async fn both_brains_through_a_router_hash_like_all_local() -> Result<()> {
    let (_router, server, _) = server_behind_router()?;
    let (id, _brains) = both_brains_attached(&server).await?;
    let done = server.run_until(&id, json!({"rewards": REWARDS})).await?;
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({ "rewards": REWARDS })).await?;
    assert_eq!(remote["rewards"], REWARDS, "{remote}");
    assert_eq!(remote["ticks"], local["ticks"]);
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "through a router, the same bits as in-process\nremote {remote}\nlocal {local}"
    );
    for r in ["r1", "r2"] {
        let b = &done["brains"][r];
        assert_no_rejects(b);
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn a_router_killed_and_restarted_mid_run_the_run_goes_on_to_the_same_hash() -> Result<()> {
    const TICKS: u64 = 600;
    let (router_process, server, endpoint) = server_behind_router()?;
    let (id, _brains) = both_brains_attached(&server).await?;
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": TICKS}}),
        )
        .await?;
    server
        .wait_for(&id, "tick 50", |s| s["tick"].as_u64() > Some(50))
        .await?;

    // kill -9: no goodbye to anyone; every link through the router drops at once.
    let mut router_process = router_process;
    router_process.0.kill()?;
    router_process.0.wait()?;
    // The reason names the robots whose command for the stuck tick is missing (one of the two
    // may have answered that tick before the router went away) and, once the detach is seen,
    // says why.
    let cut = server
        .wait_for(&id, "both brains detached, and the reason says so", |s| {
            status(s) == "waiting_for_brains"
                && s["brains"]["r1"]["attached"] == false
                && s["brains"]["r2"]["attached"] == false
                && s["reason"].as_str().is_some_and(|r| {
                    r.contains(&format!("tick {} waits for the brain of r", s["tick"]))
                        && r.contains("brain detached")
                })
        })
        .await?;
    let stuck = cut["tick"].as_u64().context("tick")?;
    assert!(stuck < TICKS, "the cut came before the end: {cut}");

    // Nothing moves while the router is away (polled, not slept: the status must stay).
    let still = server.get(&format!("/v1/sessions/{id}")).await?;
    assert_eq!(still["tick"].as_u64(), Some(stuck), "{still}");

    // The same router, same port: the server and both brains reconnect by themselves.
    let _router_again = router(&endpoint)?;
    let done = server
        .wait_for(&id, "finished", |s| status(s) == "finished")
        .await?;
    assert_eq!(done["tick"], TICKS, "{done}");
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = server.run_local(json!({ "ticks": TICKS })).await?;
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "the interrupted run ends like an uninterrupted one\nremote {remote}\nlocal {local}"
    );
    for r in ["r1", "r2"] {
        let b: &Value = &done["brains"][r];
        assert_eq!(b["attached"], true, "{b}");
        assert_no_rejects(b);
        assert!(
            b["attached_at_tick"].as_u64() >= Some(stuck),
            "attached again after the restart: {b}"
        );
    }
    let events = server
        .get(&format!("/v1/sessions/{id}/events"))
        .await?
        .to_string();
    assert_eq!(
        (
            count(&events, "brain_attached"),
            count(&events, "brain_detached")
        ),
        (4, 2),
        "each brain attached, detached at the kill, attached again: {events:.800}"
    );
    Ok(())
}

/// The Python example rides out a router restart as `swarmstep-brain` does: the session's token
/// vanishing with the router does not end it; it reconnects, attaches again and drives on.
#[tokio::test(flavor = "multi_thread")]
async fn the_python_example_rides_out_a_router_restart() -> Result<()> {
    let (router_process, server, endpoint) = server_behind_router()?;
    let (id, key) = server.r1_remote().await?;
    let mut brain = python_brain(&endpoint, &id, &key, "r1")?;
    server
        .wait_for(&id, "the Python brain attached", |s| status(s) == "paused")
        .await?;
    let stepped = server
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 10}))
        .await?;
    assert_eq!(stepped["tick"], 10, "{stepped:.300}");

    let mut router_process = router_process;
    router_process.0.kill()?;
    router_process.0.wait()?;
    server
        .wait_for(&id, "the brain detached", |s| {
            s["brains"]["r1"]["attached"] == false
        })
        .await?;
    let _router_again = router(&endpoint)?;
    let back = server
        .wait_for(&id, "the Python brain attached again", |s| {
            s["brains"]["r1"]["attached"] == true
        })
        .await?;
    assert!(
        back["brains"]["r1"]["attached_at_tick"].as_u64() >= Some(10),
        "{back}"
    );
    assert!(
        brain.0.try_wait()?.is_none(),
        "the Python brain is still the same process"
    );
    let stepped = server
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 10}))
        .await?;
    assert_eq!(stepped["tick"], 20, "{stepped:.300}");
    let b = &server.get(&format!("/v1/sessions/{id}")).await?["brains"]["r1"];
    assert_eq!(b["replies"], 20, "{b}");
    assert_no_rejects(b);
    Ok(())
}

/// Only the server's link drops: it is killed and restarted on its data dir behind the same
/// router. The Python brain, still connected to the router, sees the session's token go, waits
/// (`--session-grace`), and serves the restored session from the tick it was restored to.
#[tokio::test(flavor = "multi_thread")]
async fn the_python_example_waits_for_a_server_restarted_on_its_data_dir() -> Result<()> {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let _router = router(&endpoint)?;
    let dir = tempfile::tempdir()?;
    let data = dir.path().to_str().context("utf-8 path")?.to_string();
    let args = [
        "--zenoh-connect",
        endpoint.as_str(),
        "--data-dir",
        data.as_str(),
    ];
    let first = Server::start_with(&args, &endpoint)?;
    let (id, key) = first.r1_remote().await?;
    // A grace far above a restart's second or two, so that a slow machine cannot make it flaky.
    let mut brain = python_brain_with(&endpoint, &id, &key, "r1", &["--session-grace", "60"])?;
    first
        .wait_for(&id, "the Python brain attached", |s| status(s) == "paused")
        .await?;
    first
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 10}))
        .await?;
    drop(first); // SIGKILL: the router stays, and tells the brain the session's token is gone.

    let second = Server::start_with(&args, &endpoint)?;
    let back = second
        .wait_for(&id, "the Python brain attached again", |s| {
            s["brains"]["r1"]["attached"] == true && status(s) == "paused"
        })
        .await?;
    assert_eq!(
        back["tick"], 10,
        "restored to the acknowledged tick: {back}"
    );
    assert!(
        brain.0.try_wait()?.is_none(),
        "the Python brain is still the same process"
    );
    let stepped = second
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 10}))
        .await?;
    assert_eq!(stepped["tick"], 20, "{stepped:.300}");
    let b = &second.get(&format!("/v1/sessions/{id}")).await?["brains"]["r1"];
    assert_no_rejects(b);
    Ok(())
}
