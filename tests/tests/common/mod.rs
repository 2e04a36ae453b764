//! What the remote-brain test files share: a real `swarmstep serve` with its embedded Zenoh peer
//! on free loopback ports, and small JSON helpers over its HTTP API.

use anyhow::{Context, Result, bail};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// A child process killed (and reaped) when dropped, so a failing test leaves nothing behind.
pub struct Kill(pub Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The `status` field of a session's JSON.
pub fn status(s: &Value) -> &str {
    s["status"].as_str().unwrap_or("")
}

pub struct Server {
    _child: Kill,
    pub url: String,
    /// The Zenoh endpoint brains connect to.
    pub zenoh: String,
    pub http: reqwest::Client,
}

impl Server {
    pub fn start() -> Result<Server> {
        let zenoh = format!("tcp/127.0.0.1:{}", free_port()?);
        let mut child = swarmstep_tests::swarmstep()
            .args(["serve", "--http", "127.0.0.1:0", "--zenoh", &zenoh])
            .env("RUST_LOG", "error")
            .stdout(Stdio::piped())
            .spawn()
            .context("spawn swarmstep serve")?;
        let stdout = child.stdout.take().context("stdout")?;
        let child = Kill(child);
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line)?;
        let url = line
            .trim()
            .strip_prefix("listening on ")
            .with_context(|| format!("no address in {line:?}"))?
            .to_string();
        Ok(Server {
            _child: child,
            url,
            zenoh,
            http: reqwest::Client::new(),
        })
    }

    /// POST JSON; an error status is an error.
    pub async fn post(&self, path: &str, body: Value) -> Result<Value> {
        let r = self
            .http
            .post(format!("{}{path}", self.url))
            .json(&body)
            .send()
            .await?;
        let status = r.status();
        let v: Value = r.json().await?;
        if !status.is_success() {
            bail!("POST {path}: {status} {v}");
        }
        Ok(v)
    }

    /// GET JSON; an error status is an error.
    pub async fn get(&self, path: &str) -> Result<Value> {
        let r = self.http.get(format!("{}{path}", self.url)).send().await?;
        let status = r.status();
        let v: Value = r.json().await?;
        if !status.is_success() {
            bail!("GET {path}: {status} {v}");
        }
        Ok(v)
    }

    /// GET JSON whatever the status (to read an error body).
    #[allow(dead_code)] // used by one of the two test files only
    pub async fn get_any(&self, path: &str) -> Result<Value> {
        Ok(self
            .http
            .get(format!("{}{path}", self.url))
            .send()
            .await?
            .json()
            .await?)
    }

    /// Poll the session until `done(status)` holds (bounded, so a broken run fails, not hangs).
    pub async fn wait_for(
        &self,
        id: &str,
        what: &str,
        done: impl Fn(&Value) -> bool,
    ) -> Result<Value> {
        let start = Instant::now();
        loop {
            let s = self.get(&format!("/v1/sessions/{id}")).await?;
            if done(&s) {
                return Ok(s);
            }
            if start.elapsed() > Duration::from_secs(40) {
                bail!("session {id} never got to {what}: {s}");
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}
