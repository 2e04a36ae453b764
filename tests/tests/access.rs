//! Access and limits of the real `swarmstep serve` binary: the bearer token (`--token` and
//! `SWARMSTEP_TOKEN`), the warning for a non-loopback address without one, and each size limit
//! answered with 413 or 429 and a message that names the field and the flag.

use anyhow::{Context, Result};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};
use swarmstep_tests::Kill;

/// A `swarmstep serve` child, killed when dropped.
struct Serve {
    child: Kill,
    url: String,
    http: reqwest::Client,
}

fn serve(args: &[&str], envs: &[(&str, &str)]) -> Result<Serve> {
    let mut cmd = swarmstep_tests::swarmstep();
    cmd.args(["serve", "--zenoh", "off"])
        .args(args)
        .env_remove("SWARMSTEP_TOKEN")
        .env("RUST_LOG", "warn")
        .stderr(Stdio::piped());
    for (k, v) in envs {
        cmd.env(k, v);
    }
    let (child, url) = swarmstep_tests::spawn_announced(cmd);
    Ok(Serve {
        child: Kill(child),
        url,
        http: reqwest::Client::builder().no_proxy().build()?,
    })
}

impl Serve {
    async fn send(&self, req: reqwest::RequestBuilder) -> Result<(StatusCode, Value)> {
        let res = req.send().await?;
        let status = res.status();
        let text = res.text().await?;
        Ok((
            status,
            serde_json::from_str(&text).unwrap_or(Value::String(text)),
        ))
    }
    fn get(&self, path: &str) -> reqwest::RequestBuilder {
        self.http.get(format!("{}{path}", self.url))
    }
    fn post(&self, path: &str, body: Value) -> reqwest::RequestBuilder {
        self.http.post(format!("{}{path}", self.url)).json(&body)
    }
}

fn code(v: &Value) -> &str {
    v["error"]["code"].as_str().unwrap_or_default()
}
fn field(v: &Value) -> &str {
    v["error"]["field"].as_str().unwrap_or_default()
}
fn message(v: &Value) -> &str {
    v["error"]["message"].as_str().unwrap_or_default()
}

#[tokio::test]
async fn a_token_guards_every_route_but_health_and_the_page() -> Result<()> {
    let s = serve(&["--http", "127.0.0.1:0", "--token", "s3cret"], &[])?;

    // Without a token: 401 with the API's error shape, naming what to send.
    for path in ["/v1/sessions", "/v1/presets", "/openapi.json"] {
        let (status, body) = s.send(s.get(path)).await?;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{path}: {body}");
        assert_eq!(code(&body), "unauthorized", "{body}");
        assert_eq!(field(&body), "authorization", "{body}");
        assert!(message(&body).contains("Bearer"), "{body}");
    }
    let (status, _) = s
        .send(s.post("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    let res = s.get("/v1/sessions").send().await?;
    assert_eq!(
        res.headers()
            .get("www-authenticate")
            .and_then(|v| v.to_str().ok()),
        Some("Bearer realm=\"swarmstep\"")
    );

    // A wrong token, or another scheme, is refused too.
    for auth in ["Bearer s3cre", "Bearer s3cret2", "Basic czNjcmV0", "s3cret"] {
        let (status, body) = s
            .send(s.get("/v1/sessions").header("authorization", auth))
            .await?;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{auth}: {body}");
    }

    // Health and the page's own files need none.
    assert_eq!(s.get("/healthz").send().await?.status(), StatusCode::OK);
    assert_eq!(s.get("/").send().await?.status(), StatusCode::OK);
    assert_eq!(s.get("/web/app.js").send().await?.status(), StatusCode::OK);

    // The right token opens everything, as a header or (for EventSource) a query parameter.
    let (status, body) = s
        .send(
            s.post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 3}))
                .bearer_auth("s3cret"),
        )
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    let (status, body) = s
        .send(s.get(&format!("/v1/sessions/{id}")).bearer_auth("s3cret"))
        .await?;
    assert_eq!(status, StatusCode::OK, "{body}");
    let res = s
        .get(&format!("/v1/sessions/{id}/stream?access_token=s3cret"))
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::OK);
    assert!(
        res.headers()["content-type"]
            .to_str()?
            .starts_with("text/event-stream")
    );
    drop(res);
    let res = s
        .get(&format!("/v1/sessions/{id}/stream?access_token=nope"))
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::UNAUTHORIZED);
    Ok(())
}

#[tokio::test]
async fn the_token_can_come_from_the_environment() -> Result<()> {
    let s = serve(
        &["--http", "127.0.0.1:0"],
        &[("SWARMSTEP_TOKEN", "from-env")],
    )?;
    assert_eq!(
        s.get("/v1/sessions").send().await?.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(
        s.get("/v1/sessions")
            .bearer_auth("from-env")
            .send()
            .await?
            .status(),
        StatusCode::OK
    );
    Ok(())
}

#[tokio::test]
async fn a_server_without_a_token_ignores_one_presented() -> Result<()> {
    let s = serve(&["--http", "127.0.0.1:0"], &[])?;
    let (status, body) = s
        .send(s.post("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    // Routes whose query parameters are checked strictly do not see `access_token` either.
    for path in [
        format!("/v1/sessions/{id}/events?access_token=x&limit=1"),
        format!("/v1/sessions/{id}/robots/r1/neurons?access_token=x"),
    ] {
        let (status, body) = s.send(s.get(&path).bearer_auth("x")).await?;
        assert_eq!(status, StatusCode::OK, "{path}: {body}");
    }
    let res = s
        .get(&format!("/v1/sessions/{id}/stream?access_token=x"))
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::OK);
    Ok(())
}

/// Everything the server wrote to stderr, once it is stopped.
fn stderr_of(mut s: Serve) -> Result<String> {
    let _ = s.child.0.kill();
    let _ = s.child.0.wait();
    let mut text = String::new();
    s.child
        .0
        .stderr
        .take()
        .context("stderr")?
        .read_to_string(&mut text)?;
    Ok(text)
}

#[tokio::test]
async fn a_public_address_without_a_token_warns() -> Result<()> {
    let open = serve(&["--http", "0.0.0.0:0"], &[])?;
    let text = stderr_of(open)?;
    assert!(
        text.contains("without a token") && text.contains("--token"),
        "no warning in: {text}"
    );

    let guarded = serve(&["--http", "0.0.0.0:0", "--token", "t"], &[])?;
    assert!(!stderr_of(guarded)?.contains("without a token"));
    let local = serve(&["--http", "127.0.0.1:0"], &[])?;
    assert!(!stderr_of(local)?.contains("without a token"));
    Ok(())
}

#[tokio::test]
async fn sizes_beyond_the_limits_are_refused_with_413_or_429() -> Result<()> {
    let s = serve(
        &[
            "--http",
            "127.0.0.1:0",
            "--max-robots",
            "5",
            "--max-remote-brains",
            "1",
            "--max-subscribers",
            "1",
            "--max-step-ticks",
            "50",
        ],
        &[],
    )?;
    // Six robots, five allowed.
    let (status, body) = s
        .send(s.post("/v1/sessions", json!({"preset": "swarm-6x6"})))
        .await?;
    assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE, "{body}");
    assert_eq!(code(&body), "too_large");
    assert_eq!(field(&body), "config.robots");
    assert!(message(&body).contains("--max-robots"), "{body}");

    // Two remote brains, one allowed across the server.
    let (status, body) = s
        .send(s.post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "brains": {"r1": "remote", "r2": "remote"}}),
        ))
        .await?;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    assert_eq!(code(&body), "limit");
    assert!(message(&body).contains("--max-remote-brains"), "{body}");

    // A step longer than the step limit names `ticks`.
    let (status, body) = s
        .send(s.post("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    let (status, body) = s
        .send(s.post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 51})))
        .await?;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(field(&body), "ticks", "{body}");

    // One live stream per session: a second is refused while the first is open, and the place
    // frees up once it closes.
    let first = s.get(&format!("/v1/sessions/{id}/stream")).send().await?;
    assert_eq!(first.status(), StatusCode::OK);
    let (status, body) = s.send(s.get(&format!("/v1/sessions/{id}/stream"))).await?;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    assert_eq!(code(&body), "too_many_subscribers");
    drop(first);
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        // The server notices a closed stream when it next writes to it (a frame or a
        // keep-alive): a step makes it write.
        s.send(s.post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 1})))
            .await?;
        let res = s.get(&format!("/v1/sessions/{id}/stream")).send().await?;
        if res.status() == StatusCode::OK {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the closed stream still counts after 60 s"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    // Neurons per brain: the paper's brain is too large for a server that allows fewer.
    let neurons = swarmstep_sdk::network::neuron_count(4);
    let small = serve(
        &[
            "--http",
            "127.0.0.1:0",
            "--max-neurons",
            &(neurons - 1).to_string(),
        ],
        &[],
    )?;
    let (status, body) = small
        .send(small.post("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE, "{body}");
    assert_eq!(field(&body), "config.chain");
    assert!(
        message(&body).contains(&format!("{neurons} neurons")),
        "{body}"
    );
    Ok(())
}

#[tokio::test]
async fn ticks_past_the_horizon_and_zero_timeouts_are_refused() -> Result<()> {
    let s = serve(&["--http", "127.0.0.1:0"], &[])?;
    let (status, body) = s
        .send(s.post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "remote": {"deadline": "hold", "timeout_ms": 0}}),
        ))
        .await?;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(field(&body), "remote.timeout_ms", "{body}");

    let (_, body) = s
        .send(s.post("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    let id = body["id"].as_str().context("id")?.to_string();
    let huge = 1_000_000_000_000u64;
    for (path, req, name) in [
        ("run", json!({"until": {"ticks": huge}}), "until.ticks"),
        (
            "run",
            json!({"until": {"rewards": 3}, "max_ticks": huge}),
            "max_ticks",
        ),
        ("signals", json!({"value": 1.0, "at_tick": huge}), "at_tick"),
    ] {
        let (status, body) = s
            .send(s.post(&format!("/v1/sessions/{id}/{path}"), req))
            .await?;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{path}: {body}");
        assert_eq!(field(&body), name, "{body}");
    }
    // Nothing was applied: the session is as created.
    let (_, info) = s.send(s.get(&format!("/v1/sessions/{id}"))).await?;
    assert_eq!(info["status"], "paused", "{info}");
    assert_eq!(info["signals"], 0, "{info}");
    Ok(())
}
