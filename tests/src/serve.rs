//! The end-to-end tests' server: one real `swarmstep serve` child process on 127.0.0.1:0 (a
//! [`ServeBuilder`] over the flags the tests vary), killed when dropped, and the HTTP requests
//! the tests send it.

use crate::{Kill, spawn_announced, swarmstep};
use anyhow::{Context, Result, bail};
use reqwest::{Method, RequestBuilder, StatusCode};
use serde_json::Value;
use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};

/// How to start a [`Serve`]: by default `swarmstep serve --http 127.0.0.1:0 --zenoh off`, with
/// `RUST_LOG=warn`, stderr inherited, and no `SWARMSTEP_TOKEN` from the test's environment.
#[derive(Debug, Clone)]
pub struct ServeBuilder {
    http: String,
    zenoh: Option<String>,
    data_dir: Option<PathBuf>,
    token: Option<String>,
    args: Vec<OsString>,
    env: Vec<(OsString, Option<OsString>)>,
    log: String,
    stderr_piped: bool,
}

impl ServeBuilder {
    /// `--http ADDR` instead of `127.0.0.1:0`.
    pub fn http(mut self, addr: &str) -> Self {
        self.http = addr.to_string();
        self
    }

    /// `--zenoh ENDPOINT` instead of `--zenoh off`.
    pub fn zenoh(mut self, endpoint: &str) -> Self {
        self.zenoh = Some(endpoint.to_string());
        self
    }

    /// No `--zenoh` flag at all: the server's default peer, or what a `--zenoh-connect` (or
    /// `--zenoh`) given in [`args`](Self::args) says.
    pub fn zenoh_default(mut self) -> Self {
        self.zenoh = None;
        self
    }

    /// `--data-dir DIR`.
    pub fn data_dir(mut self, dir: impl AsRef<Path>) -> Self {
        self.data_dir = Some(dir.as_ref().to_path_buf());
        self
    }

    /// `--token TOKEN`, and every request [`Serve`] builds carries it as a bearer token. (To
    /// test requests without one, pass `--token` in [`args`](Self::args) instead.)
    pub fn token(mut self, token: &str) -> Self {
        self.token = Some(token.to_string());
        self
    }

    /// One more argument of `serve`.
    pub fn arg(mut self, arg: impl AsRef<OsStr>) -> Self {
        self.args.push(arg.as_ref().to_os_string());
        self
    }

    /// More arguments of `serve`.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args
            .extend(args.into_iter().map(|a| a.as_ref().to_os_string()));
        self
    }

    /// Set `key` in the server's environment.
    pub fn env(mut self, key: impl AsRef<OsStr>, value: impl AsRef<OsStr>) -> Self {
        self.env.push((
            key.as_ref().to_os_string(),
            Some(value.as_ref().to_os_string()),
        ));
        self
    }

    /// Remove `key` from the server's environment.
    pub fn env_remove(mut self, key: impl AsRef<OsStr>) -> Self {
        self.env.push((key.as_ref().to_os_string(), None));
        self
    }

    /// `RUST_LOG` of the server (`warn` unless told).
    pub fn log(mut self, level: &str) -> Self {
        self.log = level.to_string();
        self
    }

    /// Pipe the server's stderr, for [`Serve::into_stderr`] (or [`Serve::child`]) to read. Keep
    /// the log quiet: a pipe nobody reads fills up and stalls the server.
    pub fn stderr_piped(mut self) -> Self {
        self.stderr_piped = true;
        self
    }

    /// Start the server and wait for the address it announces.
    pub fn start(self) -> Result<Serve> {
        let mut cmd = swarmstep();
        cmd.args(["serve", "--http", &self.http]);
        if let Some(zenoh) = &self.zenoh {
            cmd.args(["--zenoh", zenoh]);
        }
        if let Some(dir) = &self.data_dir {
            cmd.arg("--data-dir").arg(dir);
        }
        if let Some(token) = &self.token {
            cmd.args(["--token", token]);
        }
        cmd.args(&self.args)
            .env_remove("SWARMSTEP_TOKEN")
            .env("RUST_LOG", &self.log);
        for (key, value) in &self.env {
            match value {
                Some(value) => cmd.env(key, value),
                None => cmd.env_remove(key),
            };
        }
        if self.stderr_piped {
            cmd.stderr(Stdio::piped());
        }
        let (child, url) = spawn_announced(cmd);
        let child = Kill(child);
        Ok(Serve {
            url,
            http: reqwest::Client::builder().no_proxy().build()?,
            token: self.token,
            child,
        })
    }
}

/// A running `swarmstep serve` child; killed (SIGKILL) and reaped when dropped.
pub struct Serve {
    /// `http://127.0.0.1:PORT`, as the server announced it.
    pub url: String,
    /// A client that bypasses any proxy of the environment and carries no token of its own.
    pub http: reqwest::Client,
    token: Option<String>,
    child: Kill,
}

impl Serve {
    /// A [`ServeBuilder`] with the defaults.
    pub fn builder() -> ServeBuilder {
        ServeBuilder {
            http: "127.0.0.1:0".to_string(),
            zenoh: Some("off".to_string()),
            data_dir: None,
            token: None,
            args: Vec::new(),
            env: Vec::new(),
            log: "warn".to_string(),
            stderr_piped: false,
        }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.0.id()
    }

    /// The child process itself: to wait for its exit, or take its piped stderr.
    pub fn child(&mut self) -> &mut Child {
        &mut self.child.0
    }

    /// Send `signal` (`TERM`, `INT`, `KILL`, …) to the server with `kill -SIGNAL`.
    pub fn signal(&self, signal: &str) -> Result<()> {
        let ok = std::process::Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .context("run kill")?
            .success();
        if !ok {
            bail!("kill -{signal} {} failed", self.pid());
        }
        Ok(())
    }

    /// Stop the server (SIGKILL) and return everything it wrote to its stderr (which must have
    /// been [piped](ServeBuilder::stderr_piped)).
    pub fn into_stderr(mut self) -> Result<String> {
        let _ = self.child.0.kill();
        let _ = self.child.0.wait();
        let mut text = String::new();
        std::io::Read::read_to_string(
            &mut self.child.0.stderr.take().context("stderr is not piped")?,
            &mut text,
        )?;
        Ok(text)
    }

    /// A request to `path` (`/v1/…`), carrying the [token](ServeBuilder::token) if any.
    pub fn request(&self, method: Method, path: &str) -> RequestBuilder {
        let req = self.http.request(method, format!("{}{path}", self.url));
        match &self.token {
            Some(token) => req.bearer_auth(token),
            None => req,
        }
    }

    /// `GET path`, to [`send`](Self::send) (or send otherwise).
    pub fn get_req(&self, path: &str) -> RequestBuilder {
        self.request(Method::GET, path)
    }

    /// `POST path` with the JSON `body`, to [`send`](Self::send) (or send otherwise).
    pub fn post_req(&self, path: &str, body: Value) -> RequestBuilder {
        self.request(Method::POST, path).json(&body)
    }

    /// Send `req`: the status and the body whatever the status — its JSON, or its text as a
    /// JSON string if it is not JSON.
    pub async fn send(&self, req: RequestBuilder) -> Result<(StatusCode, Value)> {
        let res = req.send().await?;
        let status = res.status();
        let text = res.text().await?;
        Ok((
            status,
            serde_json::from_str(&text).unwrap_or(Value::String(text)),
        ))
    }

    /// `GET path`: the status and the body whatever the status (as [`send`](Self::send)).
    pub async fn try_get(&self, path: &str) -> Result<(StatusCode, Value)> {
        self.send(self.get_req(path)).await
    }

    /// `POST path` with the JSON `body`: the status and the body whatever the status (as
    /// [`send`](Self::send)).
    pub async fn try_post(&self, path: &str, body: Value) -> Result<(StatusCode, Value)> {
        self.send(self.post_req(path, body)).await
    }

    /// `GET path`: its JSON body; a non-success status is an error.
    pub async fn get(&self, path: &str) -> Result<Value> {
        self.call(Method::GET, path, None).await
    }

    /// `POST path` with the JSON `body`: the JSON answer; a non-success status is an error.
    pub async fn post(&self, path: &str, body: Value) -> Result<Value> {
        self.call(Method::POST, path, Some(body)).await
    }

    /// `DELETE path`: its JSON body (`null` if empty); a non-success status is an error.
    pub async fn delete(&self, path: &str) -> Result<Value> {
        self.call(Method::DELETE, path, None).await
    }

    async fn call(&self, method: Method, path: &str, body: Option<Value>) -> Result<Value> {
        let mut req = self.request(method.clone(), path);
        if let Some(body) = &body {
            req = req.json(body);
        }
        let res = req.send().await?;
        let status = res.status();
        let text = res.text().await?;
        if !status.is_success() {
            bail!("{method} {path}: {status} {text}");
        }
        if text.is_empty() {
            return Ok(Value::Null);
        }
        serde_json::from_str(&text)
            .with_context(|| format!("{method} {path}: {status} is not JSON: {text}"))
    }
}
