//! Nothing acknowledged is lost: the real `swarmstep serve --data-dir` is killed with SIGKILL
//! in the middle of its work and started again on the same directory; every session comes back
//! by deterministic replay with the `state_hash` it had at its last durable tick.

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};
use swarmstep_tests::Kill;

/// A `swarmstep serve` child; killed (SIGKILL) when dropped.
struct Serve {
    _child: Kill,
    url: String,
    http: reqwest::Client,
}

fn serve(data_dir: &Path) -> Result<Serve> {
    let mut cmd = swarmstep_tests::swarmstep();
    cmd.args([
        "serve",
        "--http",
        "127.0.0.1:0",
        "--zenoh",
        "off",
        "--data-dir",
    ])
    .arg(data_dir)
    .env("RUST_LOG", "warn");
    let (child, url) = swarmstep_tests::spawn_announced(cmd);
    Ok(Serve {
        _child: Kill(child),
        url,
        http: reqwest::Client::builder().no_proxy().build()?,
    })
}

impl Serve {
    async fn call(&self, req: reqwest::RequestBuilder) -> Result<Value> {
        let res = req.send().await?;
        let status = res.status();
        let text = res.text().await?;
        if !status.is_success() {
            bail!("{status}: {text}");
        }
        Ok(if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text)?
        })
    }
    async fn get(&self, path: &str) -> Result<Value> {
        self.call(self.http.get(format!("{}{path}", self.url)))
            .await
    }
    async fn post(&self, path: &str, body: Value) -> Result<Value> {
        self.call(self.http.post(format!("{}{path}", self.url)).json(&body))
            .await
    }
    async fn delete(&self, path: &str) -> Result<Value> {
        self.call(self.http.delete(format!("{}{path}", self.url)))
            .await
    }
    async fn create(&self, seed: u64) -> Result<String> {
        let s = self
            .post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "seed": seed}),
            )
            .await?;
        Ok(s["id"].as_str().context("id")?.to_string())
    }
    async fn hash(&self, id: &str) -> Result<String> {
        let s = self.get(&format!("/v1/sessions/{id}/summary")).await?;
        Ok(s["state_hash"].as_str().context("state_hash")?.to_string())
    }
    async fn session(&self, id: &str) -> Result<Value> {
        self.get(&format!("/v1/sessions/{id}")).await
    }
    /// Wait until `done` holds of the session (generous: a loaded machine is slow, not wrong).
    async fn wait(&self, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Result<Value> {
        let deadline = Instant::now() + Duration::from_secs(600);
        loop {
            let s = self.session(id).await?;
            if done(&s) {
                return Ok(s);
            }
            if Instant::now() > deadline {
                bail!("session {id} never {what}: {s}");
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    /// Step in pieces to `tick`.
    async fn step_to(&self, id: &str, tick: u64) -> Result<()> {
        let now = self.session(id).await?["tick"].as_u64().context("tick")?;
        if tick > now {
            self.post(
                &format!("/v1/sessions/{id}/step"),
                json!({"ticks": tick - now}),
            )
            .await?;
        }
        Ok(())
    }
}

fn tick_of(s: &Value) -> u64 {
    s["tick"].as_u64().unwrap_or_default()
}

fn restored(s: &Value) -> bool {
    !s["reason"]
        .as_str()
        .unwrap_or_default()
        .starts_with("restoring")
}

#[tokio::test]
async fn kill_9_and_restart_loses_nothing_acknowledged() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let first = serve(dir.path())?;

    // A: stepped, with a punishment scheduled ahead and one delivered.
    let a = first.create(11).await?;
    first.step_to(&a, 200).await?;
    first
        .post(
            &format!("/v1/sessions/{a}/signals"),
            json!({"value": -1.0, "at_tick": 250}),
        )
        .await?;
    first
        .post(&format!("/v1/sessions/{a}/signals"), json!({"value": 0.5}))
        .await?;
    first.step_to(&a, 300).await?;
    let hash_a = first.hash(&a).await?;

    // B: run to 3 rewards and finished.
    let b = first.create(12).await?;
    first
        .post(
            &format!("/v1/sessions/{b}/run"),
            json!({"until": {"rewards": 3}}),
        )
        .await?;
    first
        .wait(&b, "finished", |s| s["status"] == "finished")
        .await?;
    let hash_b = first.hash(&b).await?;
    let events_b = first.get(&format!("/v1/sessions/{b}/events")).await?;
    let history_b = first.get(&format!("/v1/sessions/{b}/history")).await?;

    // D: deleted.
    let d = first.create(14).await?;
    first.delete(&format!("/v1/sessions/{d}")).await?;

    // E: ran, then paused.
    let e = first.create(15).await?;
    first
        .post(
            &format!("/v1/sessions/{e}/run"),
            json!({"until": {"rewards": 1000}}),
        )
        .await?;
    first
        .wait(&e, "got a reward", |s| s["rewards"].as_u64() >= Some(1))
        .await?;
    let paused = first
        .post(&format!("/v1/sessions/{e}/pause"), json!({}))
        .await?;
    let hash_e = first.hash(&e).await?;

    // C: free-running when the server dies; durable at every reward.
    let c = first.create(13).await?;
    first
        .post(
            &format!("/v1/sessions/{c}/run"),
            json!({"until": {"rewards": 1000}}),
        )
        .await?;
    first
        .wait(&c, "got two rewards", |s| s["rewards"].as_u64() >= Some(2))
        .await?;
    // Every event a client has seen is durable, the chain completions among them.
    let seen = first.get(&format!("/v1/sessions/{c}/events")).await?;
    let last_reward = seen["events"]
        .as_array()
        .context("events")?
        .iter()
        .filter(|e| e["type"] == "reward")
        .filter_map(|e| e["tick"].as_u64())
        .max()
        .context("no reward event")?;
    drop(first); // SIGKILL

    let second = serve(dir.path())?;
    let list = second.get("/v1/sessions").await?;
    let ids: Vec<&str> = list
        .as_array()
        .context("list")?
        .iter()
        .filter_map(|s| s["id"].as_str())
        .collect();
    assert_eq!(ids, vec![a.as_str(), b.as_str(), e.as_str(), c.as_str()]);
    for id in &ids {
        second.wait(id, "restored", restored).await?;
    }

    // A: the tick and hash it had when its last step was answered.
    let sa = second.session(&a).await?;
    assert_eq!(tick_of(&sa), 300, "{sa}");
    assert_eq!(sa["signals"], 2, "{sa}");
    assert_eq!(sa["status"], "paused", "{sa}");
    assert_eq!(second.hash(&a).await?, hash_a);

    // B: finished, with every result.
    let sb = second.session(&b).await?;
    assert_eq!(sb["status"], "finished", "{sb}");
    assert_eq!(sb["stopped_by"], json!({"rewards": 3}), "{sb}");
    assert_eq!(second.hash(&b).await?, hash_b);
    assert_eq!(
        second.get(&format!("/v1/sessions/{b}/events")).await?,
        events_b
    );
    assert_eq!(
        second.get(&format!("/v1/sessions/{b}/history")).await?,
        history_b
    );

    // E: where the pause left it.
    let se = second.session(&e).await?;
    assert_eq!(tick_of(&se), tick_of(&paused), "{se}");
    assert_eq!(second.hash(&e).await?, hash_e);

    // C: at its last durable tick — at least past the last chain completion a client saw —
    // with the hash an uninterrupted run has there.
    let sc = second.session(&c).await?;
    assert_eq!(sc["status"], "paused", "{sc}");
    assert!(
        sc["reason"]
            .as_str()
            .unwrap_or_default()
            .contains("was running until"),
        "{sc}"
    );
    assert!(
        tick_of(&sc) > last_reward,
        "restored {sc}, but a reward was seen at tick {last_reward}"
    );
    let reference = second.create(13).await?;
    second.step_to(&reference, tick_of(&sc)).await?;
    assert_eq!(second.hash(&c).await?, second.hash(&reference).await?);

    // New sessions never reuse an id, and a restored session goes on like one never stopped.
    let fresh: u64 = reference.trim_start_matches('s').parse()?;
    let last: u64 = c.trim_start_matches('s').parse()?;
    assert!(fresh > last, "{reference} after {c}");
    second.step_to(&a, 400).await?;
    let again = second.create(11).await?;
    second.step_to(&again, 200).await?;
    second
        .post(
            &format!("/v1/sessions/{again}/signals"),
            json!({"value": -1.0, "at_tick": 250}),
        )
        .await?;
    second
        .post(
            &format!("/v1/sessions/{again}/signals"),
            json!({"value": 0.5}),
        )
        .await?;
    second.step_to(&again, 400).await?;
    assert_eq!(second.hash(&a).await?, second.hash(&again).await?);

    // A second crash right after the restore loses nothing either.
    let hash_a = second.hash(&a).await?;
    drop(second);
    let third = serve(dir.path())?;
    third.wait(&a, "restored", restored).await?;
    assert_eq!(tick_of(&third.session(&a).await?), 400);
    assert_eq!(third.hash(&a).await?, hash_a);
    assert!(third.session(&d).await.is_err(), "deleted {d} came back");
    Ok(())
}
