//! Remote brains over Zenoh on loopback: a real `swarmstep serve` with its embedded Zenoh peer
//! (multicast off, free ports) and real `swarmstep-brain` processes.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

mod common;
use common::{Server, free_port, id_and_key, python_brain, spawn_brain, status};
use std::time::{Duration, Instant};

/// Rewards of the runs compared here: 5 rather than the paper's 40 keeps this file well under a
/// minute on two shared cores; the invariant (same bits local or remote) does not depend on it.
const REWARDS: u32 = 5;

async fn run_local(server: &Server) -> Result<Value> {
    server.run_local(json!({ "rewards": REWARDS })).await
}

/// A brain process asks for its tick queries as JSON or in the binary layout (docs/PROTOCOL.md,
/// "Binary tick messages"), and gets what it asked for: here one robot each way. The run is the
/// all-local one to the bit, and the session says which encoding each robot's brain gets.
#[tokio::test(flavor = "multi_thread")]
async fn json_and_binary_tick_queries_give_the_all_local_run() -> Result<()> {
    let server = Server::start()?;
    let (s, id, key) = server.both_remote().await?;
    assert_eq!(status(&s), "waiting_for_brains", "{s}");
    let _json =
        common::spawn_brain_with(&server.zenoh, &id, &key, "r1", &["--tick-encoding", "json"])?;
    let _binary = spawn_brain(&server.zenoh, &id, &key, "r2")?;
    let ready = server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    assert_eq!(ready["brains"]["r1"]["tick_encoding"], "json", "{ready}");
    assert_eq!(ready["brains"]["r2"]["tick_encoding"], "binary", "{ready}");
    let done = server.run_until(&id, json!({"rewards": REWARDS})).await?;
    for r in ["r1", "r2"] {
        common::assert_no_rejects(&done["brains"][r]);
    }
    like_all_local(&server, &id).await?;
    Ok(())
}

/// Session `id`'s summary is the all-local run's: the same rewards, ticks, state hash and
/// robots. Returns the summary.
async fn like_all_local(server: &Server, id: &str) -> Result<Value> {
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    let local = run_local(server).await?;
    assert_eq!(remote["rewards"], REWARDS);
    assert_eq!(remote["ticks"], local["ticks"]);
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "remote {remote}\nlocal {local}"
    );
    assert_eq!(remote["robots"], local["robots"]);
    Ok(remote)
}

#[tokio::test(flavor = "multi_thread")]
async fn paper_sim1_with_both_brains_remote_hashes_like_all_local() -> Result<()> {
    let server = Server::start()?;
    let (s, id, key) = server.both_remote().await?;
    assert_eq!(key.len(), 32, "a 128-bit key in hex: {s}");
    assert_eq!(status(&s), "waiting_for_brains", "{s}");
    let b1 = server.brain(&id, &key, "r1")?;
    // One brain is not enough.
    let half = server
        .wait_for(&id, "r1 attached", |s| {
            s["brains"]["r1"]["attached"] == true
        })
        .await?;
    assert_eq!(status(&half), "waiting_for_brains", "{half}");
    let b2 = server.brain(&id, &key, "r2")?;
    let ready = server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    assert_eq!(ready["brains"]["r2"]["attached"], true, "{ready}");

    let done = server.run_until(&id, json!({"rewards": REWARDS})).await?;
    like_all_local(&server, &id).await?;

    // The overhead figures, for the report (no assertion on timing).
    for r in ["r1", "r2"] {
        let b = &done["brains"][r];
        common::assert_no_rejects(b);
        eprintln!(
            "{r}: {} replies, rtt p50 {} ms, p99 {} ms, {} ticks",
            b["replies"], b["rtt_p50_ms"], b["rtt_p99_ms"], done["tick"]
        );
    }
    let events = server.get(&format!("/v1/sessions/{id}/events")).await?;
    let text = events.to_string();
    assert!(text.contains("brain_attached"), "{text:.400}");

    // Neuron state of a remote brain through the same route as a local one.
    let neurons = server
        .get(&format!("/v1/sessions/{id}/robots/r1/neurons"))
        .await?;
    assert!(
        neurons["neurons"].as_array().is_some_and(|n| !n.is_empty()),
        "{neurons:.400}"
    );

    // The session going away ends both brains, cleanly.
    server
        .http
        .delete(format!("{}/v1/sessions/{id}", server.url))
        .send()
        .await?
        .error_for_status()?;
    for mut b in [b1, b2] {
        let start = Instant::now();
        let exit = loop {
            if let Some(exit) = b.0.try_wait()? {
                break exit;
            }
            if start.elapsed() > Duration::from_secs(20) {
                bail!("a brain did not exit when its session went away");
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        assert!(exit.success(), "the brain exited with {exit}");
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_brain_pauses_the_session_and_a_new_one_takes_over() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let mut first = server.brain(&id, &key, "r1")?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 100_000}}),
        )
        .await?;
    server
        .wait_for(&id, "tick 50", |s| s["tick"].as_u64() > Some(50))
        .await?;
    first.0.kill()?;
    first.0.wait()?;
    let waiting = server
        .wait_for(&id, "waiting", |s| {
            status(s) == "waiting_for_brains" && s["brains"]["r1"]["attached"] == false
        })
        .await?;
    assert!(
        waiting["reason"].as_str().is_some_and(|r| r.contains("r1")),
        "{waiting}"
    );
    let stuck = waiting["tick"].as_u64().context("tick")?;

    // The server, the API and other sessions go on meanwhile.
    let other = run_local(&server).await?;
    assert_eq!(other["rewards"], REWARDS);
    let still = server.get(&format!("/v1/sessions/{id}")).await?;
    assert_eq!(
        still["tick"].as_u64(),
        Some(stuck),
        "nothing applied for the dead brain"
    );

    let _second = server.brain(&id, &key, "r1")?;
    let moving = server
        .wait_for(&id, "running again", |s| {
            status(s) == "running" && s["tick"].as_u64() > Some(stuck + 10)
        })
        .await?;
    assert_eq!(
        moving["brains"]["r1"]["attached_at_tick"].as_u64(),
        Some(stuck),
        "{moving}"
    );
    let events = server
        .get(&format!("/v1/sessions/{id}/events"))
        .await?
        .to_string();
    assert!(events.contains("brain_detached"), "{events:.300}");
    Ok(())
}

#[tokio::test(flavor = "multi_thread")]
async fn the_python_braitenberg_example_drives_a_robot() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let mut brain = python_brain(&server.zenoh, &id, &key, "r1")?;
    server
        .wait_for(&id, "the Python brain attached", |s| status(s) == "paused")
        .await?;
    let before = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    let stepped = server
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 20}))
        .await?;
    assert_eq!(stepped["tick"], 20, "{stepped:.400}");
    let after_step = server.get(&format!("/v1/sessions/{id}")).await?;
    let b = &after_step["brains"]["r1"];
    assert_eq!(b["replies"], 20, "{after_step}");
    assert_eq!(b["rejects"], 0, "{after_step}");
    assert_eq!(b["stale"], 0, "{after_step}");
    assert_eq!(b["foreign"], 0, "{after_step}");
    assert_eq!(b["timeouts"], 0, "{after_step}");
    let after = server.get(&format!("/v1/sessions/{id}/robots/r1")).await?;
    let dist = |a: &Value, b: &Value| -> Option<f64> {
        let dx = a["x"].as_f64()? - b["x"].as_f64()?;
        let dy = a["y"].as_f64()? - b["y"].as_f64()?;
        Some(dx.hypot(dy))
    };
    let moved = dist(&before, &after).context("robot poses")?;
    assert!(
        moved > 0.01,
        "the robot moved {moved} m: {before} then {after}"
    );

    // A brain without neurons says so through the neuron route; its digest feeds the summary.
    let neurons = server
        .get_any(&format!("/v1/sessions/{id}/robots/r1/neurons"))
        .await?;
    assert_eq!(neurons["error"]["code"], "brain_unavailable", "{neurons}");
    assert!(
        neurons["error"]["message"]
            .as_str()
            .is_some_and(|m| m.contains("no neurons")),
        "the brain took the signed state query and answered it itself: {neurons}"
    );
    let summary = server.get(&format!("/v1/sessions/{id}/summary")).await?;
    assert!(summary["state_hash"].is_string(), "{summary:.400}");

    // The session going away ends the brain, cleanly.
    server
        .http
        .delete(format!("{}/v1/sessions/{id}", server.url))
        .send()
        .await?
        .error_for_status()?;
    let start = Instant::now();
    let exit = loop {
        if let Some(exit) = brain.0.try_wait()? {
            break exit;
        }
        if start.elapsed() > Duration::from_secs(15) {
            bail!("the Python brain did not exit when its session went away");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(exit.success(), "the Python brain exited with {exit}");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut brain.0.stdout.take().context("stdout")?, &mut out)?;
    assert!(out.contains("detached after 20 frames"), "{out}");
    Ok(())
}

/// A TCP forwarder on `port` to `to`: the brain's link to the server, cut and restored at will
/// (as a router restart would do).
struct Relay {
    accept: tokio::task::JoinHandle<()>,
    links: std::sync::Arc<std::sync::Mutex<tokio::task::JoinSet<()>>>,
}

impl Relay {
    async fn start(port: u16, to: String) -> Result<Relay> {
        let listener = tokio::net::TcpListener::bind(("127.0.0.1", port)).await?;
        let links = std::sync::Arc::new(std::sync::Mutex::new(tokio::task::JoinSet::new()));
        let set = links.clone();
        let accept = tokio::spawn(async move {
            while let Ok((mut inbound, _)) = listener.accept().await {
                let to = to.clone();
                set.lock().expect("links").spawn(async move {
                    if let Ok(mut outbound) = tokio::net::TcpStream::connect(to).await {
                        let _ = tokio::io::copy_bidirectional(&mut inbound, &mut outbound).await;
                    }
                });
            }
        });
        Ok(Relay { accept, links })
    }

    /// Cut every link and stop listening.
    async fn cut(self) {
        self.accept.abort();
        let _ = self.accept.await;
        let mut set = std::mem::take(&mut *self.links.lock().expect("links"));
        set.shutdown().await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_brain_whose_connection_drops_and_comes_back_continues_the_run() -> Result<()> {
    const TICKS: u64 = 400;
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let port = free_port()?;
    let server_addr = server
        .zenoh
        .strip_prefix("tcp/")
        .context("tcp endpoint")?
        .to_string();
    let relay = Relay::start(port, server_addr.clone()).await?;
    let _brain = spawn_brain(&format!("tcp/127.0.0.1:{port}"), &id, &key, "r1")?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": TICKS}}),
        )
        .await?;
    server
        .wait_for(&id, "tick 50", |s| s["tick"].as_u64() > Some(50))
        .await?;
    relay.cut().await;
    let cut = server
        .wait_for(&id, "r1 detached", |s| {
            status(s) == "waiting_for_brains" && s["brains"]["r1"]["attached"] == false
        })
        .await?;
    let relay = Relay::start(port, server_addr).await?;
    let done = server
        .wait_for(&id, "finished", |s| status(s) == "finished")
        .await?;
    assert!(
        cut["tick"].as_u64() < Some(TICKS),
        "the cut came before the end: {cut}"
    );
    let remote = server.get(&format!("/v1/sessions/{id}/summary")).await?;

    let s = server
        .post("/v1/sessions", json!({"preset": "paper-sim1"}))
        .await?;
    let local_id = s["id"].as_str().context("id")?.to_string();
    server
        .post(
            &format!("/v1/sessions/{local_id}/run"),
            json!({"until": {"ticks": TICKS}}),
        )
        .await?;
    server
        .wait_for(&local_id, "finished", |s| status(s) == "finished")
        .await?;
    let local = server
        .get(&format!("/v1/sessions/{local_id}/summary"))
        .await?;
    assert_eq!(remote["ticks"], TICKS, "{remote}");
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "the interrupted run ends like an uninterrupted one\nremote {remote}\nlocal {local}"
    );
    assert_eq!(done["brains"]["r1"]["rejects"], 0, "{done}");
    let events = server
        .get(&format!("/v1/sessions/{id}/events"))
        .await?
        .to_string();
    assert_eq!(
        (
            events.matches("brain_attached").count(),
            events.matches("brain_detached").count()
        ),
        (2, 1),
        "attached, detached at the cut, attached again: {events:.600}"
    );
    relay.cut().await;
    Ok(())
}

/// A remote brain of a `team` session is given the resolved rule (the paper's, with the loss
/// the team stands for) and runs exactly like the in-process brain: a `swarmstep-brain` would
/// refuse an unresolved `team`.
#[tokio::test(flavor = "multi_thread")]
async fn a_remote_brain_of_a_team_session_gets_the_resolved_rule_and_hashes_like_local()
-> Result<()> {
    let server = Server::start()?;
    let run = |brains: Value| {
        let server = &server;
        async move {
            let s = server
                .post(
                    "/v1/sessions",
                    json!({"preset": "swarm-4x4", "brains": brains}),
                )
                .await?;
            let id = s["id"].as_str().context("id")?.to_string();
            Ok::<_, anyhow::Error>((id, s))
        }
    };
    let (id, s) = run(json!({"r2": "remote"})).await?;
    let (_, key) = id_and_key(&s)?;
    let _brain = server.brain(&id, &key, "r2")?;
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    let mut summaries = Vec::new();
    for id in [id, run(json!({})).await?.0] {
        let done = server.run_until(&id, json!({"rewards": REWARDS})).await?;
        if let Some(b) = done["brains"].get("r2") {
            common::assert_no_rejects(b);
        }
        summaries.push(server.get(&format!("/v1/sessions/{id}/summary")).await?);
    }
    let (remote, local) = (&summaries[0], &summaries[1]);
    assert_eq!(remote["ticks"], local["ticks"]);
    assert_eq!(
        remote["state_hash"], local["state_hash"],
        "{remote}\n{local}"
    );
    assert_eq!(remote["robots"], local["robots"]);
    Ok(())
}
