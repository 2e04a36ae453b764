//! What the remote-brain test files share: a real `swarmstep serve` with its embedded Zenoh peer
//! on free loopback ports, real `swarmstep-brain` processes, and small JSON helpers over the
//! HTTP API.

#![allow(dead_code)] // each test file uses its own part of these helpers

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

pub use swarmstep_tests::Kill;
use swarmstep_tests::Serve;

pub fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The `status` field of a session's JSON.
pub fn status(s: &Value) -> &str {
    s["status"].as_str().unwrap_or("")
}

/// The id and attach key of a session, from the answer to `POST /v1/sessions`.
pub fn id_and_key(created: &Value) -> Result<(String, String)> {
    let id = created["id"].as_str().context("id")?.to_string();
    let key = created["attach_key"]
        .as_str()
        .with_context(|| format!("no attach_key in {created}"))?
        .to_string();
    Ok((id, key))
}

/// The `swarmstep-brain` binary next to `swarmstep`.
pub fn brain_bin() -> Result<PathBuf> {
    let p = swarmstep_tests::swarmstep_bin()
        .with_file_name(format!("swarmstep-brain{}", std::env::consts::EXE_SUFFIX));
    if !p.exists() {
        bail!(
            "{} not built (cargo test --workspace builds it)",
            p.display()
        );
    }
    Ok(p)
}

/// The arguments every brain program takes to attach: where, which session and robot, the key.
fn attach_args<'a>(
    connect: &'a str,
    session: &'a str,
    key: &'a str,
    robot: &'a str,
) -> [&'a str; 8] {
    [
        "--connect",
        connect,
        "--session",
        session,
        "--robots",
        robot,
        "--key",
        key,
    ]
}

/// No answer of the robot's brain was refused, for any reason, and no other peer's either.
pub fn assert_no_rejects(brain: &Value) {
    assert_eq!(
        (&brain["rejects"], &brain["stale"], &brain["foreign"]),
        (&json!(0), &json!(0), &json!(0)),
        "{brain}"
    );
}

/// The Python example brain (`client-sdk/examples/python/braitenberg.py`, on the `swarmstep`
/// package's source tree) serving `robot` of `session` through `connect`, with `key`.
pub fn python_brain(connect: &str, session: &str, key: &str, robot: &str) -> Result<Kill> {
    python_brain_with(connect, session, key, robot, &[])
}

/// [`python_brain`] with more arguments for the script.
pub fn python_brain_with(
    connect: &str,
    session: &str,
    key: &str,
    robot: &str,
    more: &[&str],
) -> Result<Kill> {
    let client_sdk = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../client-sdk");
    let script = client_sdk.join("examples/python/braitenberg.py");
    let package = client_sdk.join("python");
    let probe = Command::new("python3")
        .args(["-c", "import swarmstep"])
        .env("PYTHONPATH", &package)
        .output();
    match probe {
        Ok(out) if out.status.success() => {}
        Ok(out) => bail!(
            "the Python example needs the swarmstep package's dependencies (tests/run installs \
             them: python3 -m pip install ./client-sdk/python): {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(e) => bail!("the Python example needs python3 on PATH: {e}"),
    }
    Ok(Kill(
        Command::new("python3")
            .arg(&script)
            .env("PYTHONPATH", &package)
            .args(attach_args(connect, session, key, robot))
            .args(more)
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("spawn python3 {}", script.display()))?,
    ))
}

/// A `swarmstep-brain` process serving `robot` of `session` through `connect`, with `key`.
pub fn spawn_brain(connect: &str, session: &str, key: &str, robot: &str) -> Result<Kill> {
    Ok(Kill(
        Command::new(brain_bin()?)
            .args(attach_args(connect, session, key, robot))
            .env("RUST_LOG", "error")
            .spawn()
            .context("spawn swarmstep-brain")?,
    ))
}

/// [`spawn_brain`] with more arguments (`robot` may be a list, `r1,r2`), its stderr piped.
pub fn spawn_brain_with(
    connect: &str,
    session: &str,
    key: &str,
    robot: &str,
    more: &[&str],
) -> Result<Kill> {
    Ok(Kill(
        Command::new(brain_bin()?)
            .args(attach_args(connect, session, key, robot))
            .args(more)
            .env("RUST_LOG", "error")
            .stderr(Stdio::piped())
            .spawn()
            .context("spawn swarmstep-brain")?,
    ))
}

/// Wait (bounded) for a child to exit; its status and its stderr.
pub async fn exit_of(
    child: &mut std::process::Child,
) -> Result<(std::process::ExitStatus, String)> {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if start.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            bail!("the process did not exit");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut err)?;
    }
    Ok((status, err))
}

/// The shared [`Serve`] with its Zenoh peer, and the endpoint brains attach through; it derefs
/// to the [`Serve`] (`url`, `http`, `get`, `post`, …).
pub struct Server {
    serve: Serve,
    /// The Zenoh endpoint brains connect to.
    pub zenoh: String,
}

impl std::ops::Deref for Server {
    type Target = Serve;

    fn deref(&self) -> &Serve {
        &self.serve
    }
}

impl Server {
    /// A server whose Zenoh peer listens on a free loopback port.
    pub fn start() -> Result<Server> {
        let zenoh = format!("tcp/127.0.0.1:{}", free_port()?);
        Server::start_with(&["--zenoh", &zenoh], &zenoh)
    }

    /// A server started with the Zenoh flags `zenoh_args`; brains attach through `brains_at`.
    pub fn start_with(zenoh_args: &[&str], brains_at: &str) -> Result<Server> {
        let serve = Serve::builder()
            .zenoh_default()
            .args(zenoh_args)
            .log("error")
            .start()?;
        Ok(Server {
            serve,
            zenoh: brains_at.to_string(),
        })
    }

    /// A `paper-sim1` session whose robot r1 has a remote brain: its id and attach key.
    pub async fn r1_remote(&self) -> Result<(String, String)> {
        let s = self
            .post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "brains": {"r1": "remote"}}),
            )
            .await?;
        id_and_key(&s)
    }

    /// A `swarmstep-brain` for `robot` of `session`, attached with `key`.
    pub fn brain(&self, session: &str, key: &str, robot: &str) -> Result<Kill> {
        spawn_brain(&self.zenoh, session, key, robot)
    }

    /// A paper-sim1 session with both robots remote: the answer, its id and its attach key.
    pub async fn both_remote(&self) -> Result<(Value, String, String)> {
        let s = self
            .post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "brains": {"r1": "remote", "r2": "remote"}}),
            )
            .await?;
        let (id, key) = id_and_key(&s)?;
        Ok((s, id, key))
    }

    /// An all-local paper-sim1 session run until `until`; returns its summary.
    pub async fn run_local(&self, until: Value) -> Result<Value> {
        let s = self
            .post("/v1/sessions", json!({"preset": "paper-sim1"}))
            .await?;
        let id = s["id"].as_str().context("id")?.to_string();
        self.run_until(&id, until).await?;
        self.get(&format!("/v1/sessions/{id}/summary")).await
    }

    /// Run session `id` until `until` (e.g. `{"rewards": 5}`) and wait for it to finish;
    /// returns the session as it finished.
    pub async fn run_until(&self, id: &str, until: Value) -> Result<Value> {
        self.post(&format!("/v1/sessions/{id}/run"), json!({ "until": until }))
            .await?;
        self.wait_for(id, "finished", |s| status(s) == "finished")
            .await
    }

    /// GET JSON whatever the status (to read an error body).
    pub async fn get_any(&self, path: &str) -> Result<Value> {
        Ok(self.try_get(path).await?.1)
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
