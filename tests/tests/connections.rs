//! Connection limits of the real `swarmstep serve`: under a low open-file limit, more idle
//! connections than the server could hold neither exhaust its descriptors nor starve anyone —
//! a new client's probe is answered, and a client with a request in flight (a live stream)
//! keeps being served.

use anyhow::{Context, Result, bail};
use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};
use swarmstep_tests::Kill;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

/// A GET of `path` on a new connection; the status line and body of the answer.
async fn probe(addr: &str, path: &str) -> Result<String> {
    let mut tcp = TcpStream::connect(addr).await?;
    tcp.write_all(
        format!("GET {path} HTTP/1.1\r\nhost: x\r\nconnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut answer = String::new();
    tcp.read_to_string(&mut answer).await?;
    Ok(answer)
}

#[tokio::test]
async fn idle_connections_past_the_fd_limit_starve_no_one() -> Result<()> {
    // The server's hard (and so its soft) open-file limit is 128: at most 48 connections.
    let mut cmd = std::process::Command::new("sh");
    cmd.arg("-c")
        .arg("ulimit -n 128 && exec \"$0\" serve --http 127.0.0.1:0 --zenoh off")
        .arg(swarmstep_tests::swarmstep_bin())
        .env_remove("SWARMSTEP_TOKEN")
        .env("RUST_LOG", "info")
        .stderr(Stdio::piped());
    let (child, url) = swarmstep_tests::spawn_announced(cmd);
    let mut child = Kill(child);
    let addr = url.trim_start_matches("http://").to_string();
    // A new connection for every request: a pooled one may give way to the idle ones.
    let http = reqwest::Client::builder()
        .no_proxy()
        .pool_max_idle_per_host(0)
        .build()?;
    let created: serde_json::Value = http
        .post(format!("{url}/v1/sessions"))
        .json(&serde_json::json!({"preset": "paper-sim1", "seed": 1}))
        .send()
        .await?
        .json()
        .await?;
    let id = created["id"].as_str().context("id")?.to_string();

    // An established client: a live stream, a request in flight for as long as it lasts.
    let mut stream = TcpStream::connect(&addr).await?;
    stream
        .write_all(format!("GET /v1/sessions/{id}/stream HTTP/1.1\r\nhost: x\r\n\r\n").as_bytes())
        .await?;
    let mut stream = BufReader::new(stream);
    let mut line = String::new();
    stream.read_line(&mut line).await?;
    assert!(line.starts_with("HTTP/1.1 200"), "{line}");

    // Three times more idle connections than the fd limit would allow, opened and kept.
    let mut idle = Vec::new();
    for _ in 0..400 {
        idle.push(TcpStream::connect(&addr).await?);
    }
    // Each new connection takes the place of the idlest: the probe is answered.
    let answer = probe(&addr, "/healthz").await?;
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    let started = Instant::now();
    let answer = probe(&addr, "/healthz").await?;
    eprintln!(
        "a probe past 400 idle connections under an fd limit of 128: {:?}",
        started.elapsed()
    );
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");

    // The live stream was never given away: a step's events still reach it.
    let step = http
        .post(format!("{url}/v1/sessions/{id}/step"))
        .json(&serde_json::json!({"ticks": 2}))
        .send()
        .await?;
    assert!(step.status().is_success(), "{}", step.text().await?);
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut seen = String::new();
    loop {
        line.clear();
        let n = tokio::time::timeout(Duration::from_secs(30), stream.read_line(&mut line))
            .await
            .context("the live stream went silent")??;
        if n == 0 {
            bail!("the live stream was closed; it had: {seen}");
        }
        seen.push_str(&line);
        if line.contains("\"tick\":2") || line.contains("\"tick\": 2") {
            break;
        }
        if Instant::now() > deadline {
            bail!("no frame of tick 2 on the live stream: {seen}");
        }
    }

    let metrics = probe(&addr, "/metrics").await?;
    assert!(metrics.starts_with("HTTP/1.1 200"), "{metrics}");
    let evicted = metrics
        .lines()
        .find_map(|l| l.strip_prefix("swarmstep_evicted_connections_total "))
        .context("evicted connections")?;
    assert!(evicted.trim().parse::<f64>()? >= 300.0, "{evicted}");
    drop(idle);

    let _ = child.0.kill();
    let _ = child.0.wait();
    let mut log = String::new();
    child
        .0
        .stderr
        .take()
        .context("stderr")?
        .read_to_string(&mut log)?;
    assert!(log.contains("at most 48 connections"), "{log}");
    assert!(
        !log.contains("accepting a connection"),
        "the server ran out of descriptors: {log}"
    );
    Ok(())
}
