//! Access and limits of the real `swarmstep serve` binary: the bearer token (`--token` and
//! `SWARMSTEP_TOKEN`, `access_token` on the live stream only), the warning for a non-loopback
//! address without one, each size limit answered with 413 or 429 naming the field and the flag,
//! the edges of the HTTP surface (exact request shapes, unknown query parameters, raw-protocol
//! errors with a JSON body, stalled clients dropped, `--web-dir` confinement) and the bounded
//! history of a long session.

use anyhow::{Context, Result};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::process::Stdio;
use std::time::{Duration, Instant};
use swarmstep_tests::Serve;

/// A server on 127.0.0.1:0 with `args` and the environment `envs`, its stderr piped (for
/// [`Serve::into_stderr`]).
fn serve(args: &[&str], envs: &[(&str, &str)]) -> Result<Serve> {
    envs.iter()
        .fold(Serve::builder().args(args).stderr_piped(), |b, (k, v)| {
            b.env(k, v)
        })
        .start()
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
    let s = serve(&["--token", "s3cret"], &[])?;

    // Without a token: 401 with the API's error shape, naming what to send.
    for path in ["/v1/sessions", "/v1/presets", "/openapi.json"] {
        let (status, body) = s.send(s.get_req(path)).await?;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{path}: {body}");
        assert_eq!(code(&body), "unauthorized", "{body}");
        assert_eq!(field(&body), "authorization", "{body}");
        assert!(message(&body).contains("Bearer"), "{body}");
    }
    let (status, _) = s
        .send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    let res = s.get_req("/v1/sessions").send().await?;
    assert_eq!(
        res.headers()
            .get("www-authenticate")
            .and_then(|v| v.to_str().ok()),
        Some("Bearer realm=\"swarmstep\"")
    );

    // A wrong token, or another scheme, is refused too.
    for auth in ["Bearer s3cre", "Bearer s3cret2", "Basic czNjcmV0", "s3cret"] {
        let (status, body) = s
            .send(s.get_req("/v1/sessions").header("authorization", auth))
            .await?;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{auth}: {body}");
    }

    // Health and the page's own files need none.
    assert_eq!(s.get_req("/healthz").send().await?.status(), StatusCode::OK);
    assert_eq!(s.get_req("/").send().await?.status(), StatusCode::OK);
    assert_eq!(
        s.get_req("/web/app.js").send().await?.status(),
        StatusCode::OK
    );

    // The right token opens everything, as a header or (for EventSource) a query parameter.
    let (status, body) = s
        .send(
            s.post_req("/v1/sessions", json!({"preset": "paper-sim1", "seed": 3}))
                .bearer_auth("s3cret"),
        )
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    let (status, body) = s
        .send(
            s.get_req(&format!("/v1/sessions/{id}"))
                .bearer_auth("s3cret"),
        )
        .await?;
    assert_eq!(status, StatusCode::OK, "{body}");
    let res = s
        .get_req(&format!("/v1/sessions/{id}/stream?access_token=s3cret"))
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
        .get_req(&format!("/v1/sessions/{id}/stream?access_token=nope"))
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::UNAUTHORIZED);
    Ok(())
}

#[tokio::test]
async fn the_token_can_come_from_the_environment() -> Result<()> {
    let s = serve(&[], &[("SWARMSTEP_TOKEN", "from-env")])?;
    assert_eq!(
        s.get_req("/v1/sessions").send().await?.status(),
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(
        s.get_req("/v1/sessions")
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
    let s = serve(&[], &[])?;
    let (status, body) = s
        .send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    // A bearer token is ignored; `access_token` belongs to the live stream only, so elsewhere
    // it is an unknown query parameter, as on a server with a token.
    for path in [
        format!("/v1/sessions/{id}/events?limit=1"),
        format!("/v1/sessions/{id}/robots/r1/neurons"),
    ] {
        let (status, body) = s.send(s.get_req(&path).bearer_auth("x")).await?;
        assert_eq!(status, StatusCode::OK, "{path}: {body}");
        let (status, body) = s
            .send(s.get_req(&format!(
                "{path}{}access_token=x",
                if path.contains('?') { '&' } else { '?' }
            )))
            .await?;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{path}: {body}");
        assert_eq!(field(&body), "access_token", "{body}");
    }
    let res = s
        .get_req(&format!("/v1/sessions/{id}/stream?access_token=x"))
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::OK);
    Ok(())
}

/// An empty token (`--token ''`, or `SWARMSTEP_TOKEN` set to nothing) would mean no
/// authentication at all: the server refuses to start, saying so.
#[test]
fn an_empty_token_is_refused_at_start() -> Result<()> {
    for (args, envs) in [
        (vec!["--token", ""], vec![]),
        (vec!["--token", " "], vec![]),
        (vec![], vec![("SWARMSTEP_TOKEN", "")]),
    ] {
        let mut cmd = swarmstep_tests::swarmstep();
        cmd.args(["serve", "--zenoh", "off", "--http", "127.0.0.1:0"])
            .args(&args)
            .env_remove("SWARMSTEP_TOKEN");
        for (k, v) in &envs {
            cmd.env(k, v);
        }
        let out = cmd.stdin(Stdio::null()).output()?;
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} {envs:?}: started");
        assert!(
            stderr.contains("token is empty") && stderr.contains("SWARMSTEP_TOKEN"),
            "{args:?} {envs:?}: {stderr}"
        );
        assert!(
            !String::from_utf8_lossy(&out.stdout).contains("listening on"),
            "{args:?}: listened"
        );
    }
    Ok(())
}

#[tokio::test]
async fn a_public_address_without_a_token_warns() -> Result<()> {
    let public = || Serve::builder().http("0.0.0.0:0").stderr_piped();
    let open = public().start()?;
    let text = open.into_stderr()?;
    assert!(
        text.contains("without a token") && text.contains("--token"),
        "no warning in: {text}"
    );

    let guarded = public().args(["--token", "t"]).start()?;
    assert!(!guarded.into_stderr()?.contains("without a token"));
    let local = serve(&[], &[])?;
    assert!(!local.into_stderr()?.contains("without a token"));
    Ok(())
}

#[tokio::test]
async fn sizes_beyond_the_limits_are_refused_with_413_or_429() -> Result<()> {
    let s = serve(
        &[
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
        .send(s.post_req("/v1/sessions", json!({"preset": "swarm-6x6"})))
        .await?;
    assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE, "{body}");
    assert_eq!(code(&body), "too_large");
    assert_eq!(field(&body), "config.robots");
    assert!(message(&body).contains("--max-robots"), "{body}");

    // Two remote brains, one allowed across the server.
    let (status, body) = s
        .send(s.post_req(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "brains": {"r1": "remote", "r2": "remote"}}),
        ))
        .await?;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    assert_eq!(code(&body), "limit");
    assert!(message(&body).contains("--max-remote-brains"), "{body}");

    // A step longer than the step limit names `ticks`.
    let (status, body) = s
        .send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().context("id")?.to_string();
    let (status, body) = s
        .send(s.post_req(&format!("/v1/sessions/{id}/step"), json!({"ticks": 51})))
        .await?;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(field(&body), "ticks", "{body}");

    // One live stream per session: a second is refused while the first is open, and the place
    // frees up once it closes.
    let first = s
        .get_req(&format!("/v1/sessions/{id}/stream"))
        .send()
        .await?;
    assert_eq!(first.status(), StatusCode::OK);
    let (status, body) = s
        .send(s.get_req(&format!("/v1/sessions/{id}/stream")))
        .await?;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    assert_eq!(code(&body), "too_many_subscribers");
    drop(first);
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        // The server notices a closed stream when it next writes to it (a frame or a
        // keep-alive): a step makes it write.
        s.send(s.post_req(&format!("/v1/sessions/{id}/step"), json!({"ticks": 1})))
            .await?;
        let res = s
            .get_req(&format!("/v1/sessions/{id}/stream"))
            .send()
            .await?;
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
    let small = serve(&["--max-neurons", &(neurons - 1).to_string()], &[])?;
    let (status, body) = small
        .send(small.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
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
    let s = serve(&[], &[])?;
    let (status, body) = s
        .send(s.post_req(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "remote": {"deadline": "hold", "timeout_ms": 0}}),
        ))
        .await?;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(field(&body), "remote.timeout_ms", "{body}");

    let (_, body) = s
        .send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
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
            .send(s.post_req(&format!("/v1/sessions/{id}/{path}"), req))
            .await?;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{path}: {body}");
        assert_eq!(field(&body), name, "{body}");
    }
    // Nothing was applied: the session is as created.
    let (_, info) = s.send(s.get_req(&format!("/v1/sessions/{id}"))).await?;
    assert_eq!(info["status"], "paused", "{info}");
    assert_eq!(info["signals"], 0, "{info}");
    Ok(())
}

/// Send `raw` bytes on a fresh connection and read what comes back until the server closes it
/// or `wait` passes; returns the bytes and whether the server closed the connection.
async fn raw(url: &str, raw: &[u8], wait: Duration) -> Result<(String, bool)> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let addr = url.trim_start_matches("http://");
    let mut tcp = tokio::net::TcpStream::connect(addr).await?;
    // The server may answer and close before it has read everything (a head over its bound).
    let _ = tcp.write_all(raw).await;
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = tokio::time::Instant::now() + wait;
    let closed = loop {
        match tokio::time::timeout_at(deadline, tcp.read(&mut buf)).await {
            Err(_) => break false,
            Ok(Ok(0)) | Ok(Err(_)) => break true,
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
        }
    };
    Ok((String::from_utf8_lossy(&got).into_owned(), closed))
}

/// The JSON error body of a raw HTTP answer.
fn raw_body(answer: &str) -> Value {
    let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    serde_json::from_str(body).unwrap_or(Value::String(answer.to_string()))
}

#[tokio::test]
async fn signals_name_their_robots_exactly_and_session_ids_are_canonical() -> Result<()> {
    let s = serve(&[], &[])?;
    let (_, body) = s
        .send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    let id = body["id"].as_str().context("id")?.to_string();
    assert_eq!(id, "s1");
    // An explicit empty list would punish nobody (not everybody), a repeated robot twice.
    for robots in [json!([]), json!(["r1", "r1"])] {
        let (status, body) = s
            .send(s.post_req(
                "/v1/sessions/s1/signals",
                json!({"value": -1, "robots": robots}),
            ))
            .await?;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{robots}: {body}");
        assert_eq!(field(&body), "robots", "{body}");
    }
    let (_, info) = s.send(s.get_req("/v1/sessions/s1")).await?;
    assert_eq!(info["signals"], 0, "{info}");
    // Only the canonical spelling of an id names a session.
    for alias in ["s01", "s001", "s+1", "S1"] {
        let (status, body) = s.send(s.get_req(&format!("/v1/sessions/{alias}"))).await?;
        assert_eq!(status, StatusCode::NOT_FOUND, "{alias}: {body}");
        assert_eq!(code(&body), "not_found");
    }
    assert_eq!(
        s.send(s.get_req("/v1/sessions/s1")).await?.0,
        StatusCode::OK
    );
    Ok(())
}

#[tokio::test]
async fn json_of_the_wrong_shape_is_422_naming_the_field_and_only_non_json_is_400() -> Result<()> {
    let s = serve(&[], &[])?;
    s.send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    for (route, req, name) in [
        ("run", json!({"until": {}}), "until"),
        ("run", json!({"until": null}), "until"),
        ("run", json!({"until": {"ticks": 5, "rewards": 3}}), "until"),
        ("step", json!({"ticks": "five"}), "ticks"),
        ("signals", json!({"value": 1e308}), "value"),
    ] {
        let (status, body) = s
            .send(s.post_req(&format!("/v1/sessions/s1/{route}"), req.clone()))
            .await?;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{req}: {body}");
        assert_eq!(code(&body), "invalid_field", "{req}: {body}");
        assert!(
            field(&body) == name || field(&body).starts_with(&format!("{name}.")),
            "{req}: field {:?}, expected {name}: {body}",
            field(&body)
        );
    }
    let (status, body) = s
        .send(
            s.http
                .post(format!("{}/v1/sessions/s1/step", s.url))
                .header("content-type", "application/json")
                .body("{\"ticks\": 5"),
        )
        .await?;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    assert_eq!(code(&body), "invalid_json", "{body}");
    // Nothing ran.
    let (_, info) = s.send(s.get_req("/v1/sessions/s1")).await?;
    assert_eq!(info["tick"], 0, "{info}");
    Ok(())
}

#[tokio::test]
async fn unknown_query_parameters_are_refused_everywhere_and_every_error_is_json() -> Result<()> {
    let s = serve(&[], &[])?;
    s.send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})))
        .await?;
    // Routes that take no parameters refuse one too, naming it.
    for path in [
        "/healthz?verbose=1",
        "/v1/presets?x=1",
        "/v1/sessions/s1?x=1",
        "/v1/sessions/s1/world?tick=3",
        "/v1/sessions/s1/events?since=0&x=1",
    ] {
        let (status, body) = s.send(s.get_req(path)).await?;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{path}: {body}");
        assert_eq!(code(&body), "bad_request", "{path}: {body}");
        assert!(message(&body).contains("unknown parameter"), "{body}");
    }
    let (status, body) = s
        .send(
            s.http
                .post(format!("{}/v1/sessions/s1/step?fast=1", s.url))
                .json(&json!({"ticks": 1})),
        )
        .await?;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    let (_, info) = s.send(s.get_req("/v1/sessions/s1")).await?;
    assert_eq!(info["tick"], 0, "{info}");

    // 414, 431 and a malformed request line: the API's JSON error body, not an empty answer.
    let long = format!(
        "GET /v1/sessions?{} HTTP/1.1\r\nHost: x\r\n\r\n",
        "a".repeat(9000)
    );
    let (answer, _) = raw(&s.url, long.as_bytes(), Duration::from_secs(10)).await?;
    assert!(answer.starts_with("HTTP/1.1 414"), "{answer}");
    assert_eq!(code(&raw_body(&answer)), "uri_too_long", "{answer}");
    let big = format!(
        "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "b".repeat(1024 * 1024)
    );
    let (answer, _) = raw(&s.url, big.as_bytes(), Duration::from_secs(10)).await?;
    assert!(answer.starts_with("HTTP/1.1 431"), "{answer}");
    assert!(!code(&raw_body(&answer)).is_empty(), "{answer}");
    let (answer, _) = raw(
        &s.url,
        b"GARBAGE\x01 / HTTP/1.1\r\n\r\n",
        Duration::from_secs(10),
    )
    .await?;
    assert!(answer.starts_with("HTTP/1.1 400"), "{answer}");
    assert_eq!(code(&raw_body(&answer)), "bad_request", "{answer}");
    Ok(())
}

#[tokio::test]
async fn a_stalled_client_is_dropped_and_a_body_over_the_limit_is_refused_unread() -> Result<()> {
    let s = serve(
        &["--header-timeout-ms", "500", "--body-timeout-ms", "500"],
        &[],
    )?;
    // Half a request head, then silence: dropped after the header timeout.
    let started = Instant::now();
    let (answer, closed) = raw(
        &s.url,
        b"GET /healthz HTTP/1.1\r\nHost: x\r\n",
        Duration::from_secs(20),
    )
    .await?;
    assert!(
        closed,
        "a half-sent head is still open after 20 s: {answer:?}"
    );
    assert!(
        started.elapsed() >= Duration::from_millis(400),
        "dropped before its timeout"
    );
    // A head, then half its body: 408 and the connection is closed.
    let (answer, closed) = raw(
        &s.url,
        b"POST /v1/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 40\r\n\r\n{\"pre",
        Duration::from_secs(20),
    )
    .await?;
    assert!(
        closed,
        "a half-sent body is still open after 20 s: {answer:?}"
    );
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert_eq!(code(&raw_body(&answer)), "request_timeout", "{answer}");
    // A declared length over the limit is answered at once, without waiting for the body: 413,
    // not the 408 that waiting would end in after the 500 ms body timeout. (`raw` bounds the
    // wait itself, at 20 s; the test used to bound the call by the same 20 s too, which only
    // raced that bound, so there is no second one.)
    let (answer, _) = raw(
        &s.url,
        b"POST /v1/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100000000\r\n\r\n",
        Duration::from_secs(20),
    )
    .await?;
    assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
    assert_eq!(code(&raw_body(&answer)), "payload_too_large", "{answer}");
    // A body of no declared length (chunked) is read up to the limit, then refused: 413.
    let mut chunked = format!(
        "POST /v1/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n{:x}\r\n",
        (1 << 20) + 16
    )
    .into_bytes();
    chunked.extend(std::iter::repeat_n(b' ', (1 << 20) + 16));
    let (answer, _) = raw(&s.url, &chunked, Duration::from_secs(20)).await?;
    assert!(answer.starts_with("HTTP/1.1 413"), "{answer}");
    assert_eq!(code(&raw_body(&answer)), "payload_too_large", "{answer}");
    // None of it created a session, and the server still answers.
    let (_, list) = s.send(s.get_req("/v1/sessions")).await?;
    assert_eq!(list.as_array().map(Vec::len), Some(0), "{list}");
    Ok(())
}

#[tokio::test]
async fn the_access_token_query_parameter_is_taken_on_the_live_stream_only() -> Result<()> {
    let s = serve(&["--token", "s3cret"], &[])?;
    let auth = |r: reqwest::RequestBuilder| r.bearer_auth("s3cret");
    let (status, _) = s
        .send(auth(
            s.post_req("/v1/sessions", json!({"preset": "paper-sim1"})),
        ))
        .await?;
    assert_eq!(status, StatusCode::CREATED);
    let (status, body) = s
        .send(s.get_req("/v1/sessions?access_token=s3cret"))
        .await?;
    assert!(
        status == StatusCode::BAD_REQUEST || status == StatusCode::UNAUTHORIZED,
        "{status}: {body}"
    );
    assert_ne!(status, StatusCode::OK);
    let (status, body) = s
        .send(s.get_req("/v1/sessions/s1/summary?access_token=s3cret"))
        .await?;
    assert_ne!(status, StatusCode::OK, "{body}");
    let res = s
        .get_req("/v1/sessions/s1/stream?access_token=s3cret")
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::OK);
    drop(res);
    let res = s
        .get_req("/v1/sessions/s1/stream?access_token=wrong")
        .send()
        .await?;
    assert_eq!(res.status(), StatusCode::UNAUTHORIZED);
    Ok(())
}

#[tokio::test]
async fn a_web_dir_serves_the_pages_own_files_only_and_names_no_path() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let web = dir.path().join("web");
    std::fs::create_dir(&web)?;
    std::fs::write(web.join("index.html"), "<html>edited</html>")?;
    std::fs::write(web.join("notes.txt"), "private")?;
    std::fs::write(dir.path().join("outside.txt"), "outside")?;
    std::os::unix::fs::symlink(dir.path().join("outside.txt"), web.join("app.js"))?;
    std::fs::create_dir(web.join("style.css"))?;
    // A hard link to a file outside: its canonical path is inside, but it is another name of
    // a file from anywhere.
    std::fs::hard_link(dir.path().join("outside.txt"), web.join("arena.js"))?;
    let web_dir = web.to_str().context("utf-8 dir")?;
    let s = serve(&["--token", "t", "--web-dir", web_dir], &[])?;
    let res = s.get_req("/").send().await?;
    assert_eq!(res.status(), StatusCode::OK);
    assert_eq!(res.text().await?, "<html>edited</html>");
    let dir_name = dir.path().to_string_lossy().into_owned();
    for path in [
        "/web/notes.txt",
        "/web/app.js",
        "/web/style.css",
        "/web/plots.js",
        "/web/arena.js",
    ] {
        let (status, body) = s.send(s.get_req(path)).await?;
        assert_ne!(status, StatusCode::OK, "{path}: {body}");
        assert!(status.is_client_error(), "{path}: {status} {body}");
        let text = body.to_string();
        assert!(!text.contains("outside"), "{path}: {text}");
        assert!(!text.contains(&dir_name), "{path} names a path: {text}");
    }
    Ok(())
}

#[tokio::test]
async fn a_long_session_keeps_a_bounded_history() -> Result<()> {
    let limit = 16usize;
    let s = serve(&["--history-limit", &limit.to_string()], &[])?;
    s.send(s.post_req("/v1/sessions", json!({"preset": "paper-sim1", "seed": 1})))
        .await?;
    let (status, body) = s
        .send(s.post_req(
            "/v1/sessions/s1/run",
            json!({"until": {"rewards": 40}, "max_ticks": 20000}),
        ))
        .await?;
    assert!(status.is_success(), "{body}");
    let deadline = Instant::now() + Duration::from_secs(120);
    let info = loop {
        let (_, info) = s.send(s.get_req("/v1/sessions/s1")).await?;
        if info["status"] != "running" {
            break info;
        }
        assert!(
            Instant::now() < deadline,
            "still running after 120 s: {info}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let rewards = info["rewards"].as_u64().context("rewards")?;
    assert!(rewards as usize > limit, "only {rewards} rewards: {info}");
    let (_, h) = s.send(s.get_req("/v1/sessions/s1/history")).await?;
    assert_eq!(h["limit"], limit, "{}", h["limit"]);
    assert_eq!(h["cycles_completed"], rewards);
    for series in ["rewards", "reaches", "cycle_lengths"] {
        let n = h[series].as_array().map_or(usize::MAX, Vec::len);
        assert!(n <= limit, "{series}: {n} entries, limit {limit}");
    }
    assert!(
        h["kept_every"]["cycle_lengths"].as_u64() > Some(1),
        "{}",
        h["kept_every"]
    );
    // The totals stay exact whatever the decimation.
    let (_, summary) = s.send(s.get_req("/v1/sessions/s1/summary")).await?;
    assert_eq!(summary["cycles"]["completed"], rewards);
    assert!(
        summary["cycles"]["lengths_every"].as_u64() > Some(1),
        "{}",
        summary["cycles"]
    );
    let (_, manifest) = s
        .send(s.get_req("/v1/sessions/s1/export/manifest.json"))
        .await?;
    assert_eq!(manifest["trajectories_truncated"], true, "{manifest}");
    Ok(())
}
