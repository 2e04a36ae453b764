//! The HTTP API under load: the real server (`swarmstep serve`, a child process of this binary)
//! on 127.0.0.1:0, sessions free-running in the background, and concurrent clients querying
//! `GET /v1/sessions/{id}/robots/r1/neurons` over keep-alive connections. Afterwards one session is paused and its state hash compared with
//! an offline run to the same tick: the load must not change a session's results.
//!
//! The clients speak just enough HTTP/1.1 (Content-Length or chunked bodies) that the server
//! needs no client library as a dependency.

use super::{BenchError, Percentiles};
use crate::session::Experiment;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufStream};
use tokio::net::TcpStream;

/// The shape of the load.
#[derive(Debug, Clone)]
pub struct HttpLoad {
    /// Sessions free-running while the clients query.
    pub sessions: usize,
    /// Concurrent clients, one keep-alive connection each.
    pub clients: usize,
    /// Queries per client (each stops at `max_time` whatever it has done).
    pub requests_per_client: usize,
    pub max_time: Duration,
}

impl HttpLoad {
    pub fn full() -> HttpLoad {
        HttpLoad {
            sessions: 16,
            clients: 64,
            requests_per_client: usize::MAX,
            max_time: Duration::from_secs(20),
        }
    }

    pub fn quick() -> HttpLoad {
        HttpLoad {
            sessions: 2,
            clients: 8,
            requests_per_client: 10,
            max_time: Duration::from_secs(5),
        }
    }
}

/// What the load measured.
#[derive(Debug, Clone)]
pub struct LoadResult {
    /// Latency of a neuron query (ms); `None` if none completed.
    pub latency: Option<Percentiles>,
    pub requests: usize,
    /// Whether a session that ran under the load ended in the state of an offline run.
    pub sessions_unchanged: bool,
    /// Ticks the first session advanced while the clients queried (how much the load left
    /// the sessions).
    pub session_ticks: u64,
    /// How long the clients queried (s).
    pub load_s: f64,
}

/// Run `load` against `swarmstep serve` started as a child process of this binary, as a user
/// runs it (its own process, its own runtime and thread priorities), the clients here.
pub fn neuron_query_latency(load: &HttpLoad) -> Result<LoadResult, BenchError> {
    let server = ServerProcess::start(load.sessions.max(1))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(drive(server.addr, load))
}

/// `swarmstep serve` on 127.0.0.1:0 without Zenoh, killed when dropped.
struct ServerProcess {
    child: std::process::Child,
    addr: std::net::SocketAddr,
    /// Kept open so that the server never writes to a closed pipe.
    _stdout: std::io::BufReader<std::process::ChildStdout>,
}

impl ServerProcess {
    fn start(sessions: usize) -> Result<ServerProcess, BenchError> {
        use std::io::BufRead;
        let exe = std::env::current_exe()?;
        let mut child = std::process::Command::new(&exe)
            .args(["serve", "--http", "127.0.0.1:0", "--zenoh", "off"])
            .args(["--max-sessions", &sessions.to_string()])
            .env("RUST_LOG", "warn")
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| BenchError::Http(format!("cannot start {} serve: {e}", exe.display())))?;
        let mut stdout = std::io::BufReader::new(
            child
                .stdout
                .take()
                .ok_or_else(|| BenchError::Http("the server's stdout is not a pipe".into()))?,
        );
        let mut line = String::new();
        stdout.read_line(&mut line)?;
        let addr = line
            .trim()
            .strip_prefix("listening on http://")
            .and_then(|a| a.parse().ok());
        match addr {
            Some(addr) => Ok(ServerProcess {
                child,
                addr,
                _stdout: stdout,
            }),
            None => {
                let _ = child.kill();
                let _ = child.wait();
                Err(BenchError::Http(format!(
                    "{} serve did not announce its address (it printed {line:?})",
                    exe.display()
                )))
            }
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn drive(addr: std::net::SocketAddr, load: &HttpLoad) -> Result<LoadResult, BenchError> {
    let mut admin = Client::connect(addr).await?;
    let mut ids = Vec::new();
    for i in 0..load.sessions.max(1) {
        let body = json!({"preset": "paper-sim1", "seed": i as u64 + 1});
        let info = admin.call("POST", "/v1/sessions", Some(&body)).await?;
        let id = info["id"]
            .as_str()
            .ok_or_else(|| BenchError::Http(format!("no session id in {info}")))?
            .to_string();
        let run = json!({"until": {"ticks": 1_000_000_000u64}});
        admin
            .call("POST", &format!("/v1/sessions/{id}/run"), Some(&run))
            .await?;
        ids.push(id);
    }

    let started = Instant::now();
    let deadline = started + load.max_time;
    let mut tasks = Vec::new();
    for c in 0..load.clients {
        let ids = ids.clone();
        let n = load.requests_per_client;
        tasks.push(tokio::spawn(async move {
            let mut client = Client::connect(addr).await?;
            let mut lat = Vec::with_capacity(n.min(1 << 16));
            for k in 0..n {
                if Instant::now() >= deadline {
                    break;
                }
                let id = &ids[(c + k) % ids.len()];
                let t = Instant::now();
                let body = client
                    .fetch("GET", &format!("/v1/sessions/{id}/robots/r1/neurons"), None)
                    .await?;
                lat.push(t.elapsed().as_secs_f64() * 1e3);
                // The figure is the server's: parse a sample of the answers, outside the timing.
                if k % 50 == 0 {
                    let list: Value = serde_json::from_slice(&body)?;
                    if list["robot"] != "r1" || !list["neurons"].is_array() {
                        return Err(BenchError::Http(format!("not a neuron list: {list:.200}")));
                    }
                }
            }
            Ok::<_, BenchError>(lat)
        }));
    }
    let mut latencies = Vec::new();
    for t in tasks {
        let lat = t
            .await
            .map_err(|e| BenchError::Http(format!("client task: {e}")))??;
        latencies.extend(lat);
    }

    let load_s = started.elapsed().as_secs_f64();
    // The load must leave the results alone: pause the first session and replay it offline.
    let id = &ids[0];
    admin
        .call("POST", &format!("/v1/sessions/{id}/pause"), None)
        .await?;
    let summary = admin
        .call("GET", &format!("/v1/sessions/{id}/summary"), None)
        .await?;
    let ticks = summary["ticks"].as_u64().unwrap_or(0);
    let served_hash = summary["state_hash"].as_str().unwrap_or("").to_string();
    let offline = tokio::task::spawn_blocking(move || replay_paper_sim1(1, ticks))
        .await
        .map_err(|e| BenchError::Http(format!("replay task: {e}")))??;
    Ok(LoadResult {
        requests: latencies.len(),
        latency: Percentiles::of(&mut latencies),
        sessions_unchanged: offline == served_hash,
        session_ticks: ticks,
        load_s,
    })
}

/// State hash of `paper-sim1` with `seed` after `ticks` ticks, run offline.
fn replay_paper_sim1(seed: u64, ticks: u64) -> Result<String, BenchError> {
    let mut exp = Experiment::new(super::paper_sim1()?, seed)?;
    for _ in 0..ticks {
        exp.step()?;
    }
    Ok(exp.state_hash())
}

/// One keep-alive HTTP/1.1 connection.
struct Client {
    stream: BufStream<TcpStream>,
}

impl Client {
    async fn connect(addr: std::net::SocketAddr) -> Result<Client, BenchError> {
        let tcp = TcpStream::connect(addr).await?;
        tcp.set_nodelay(true)?;
        Ok(Client {
            stream: BufStream::new(tcp),
        })
    }

    /// Send a request and parse the whole answer as JSON; a status outside 2xx is an error.
    async fn call(
        &mut self,
        method: &str,
        path: &str,
        body: Option<&Value>,
    ) -> Result<Value, BenchError> {
        let bytes = self.fetch(method, path, body).await?;
        Ok(if bytes.is_empty() {
            Value::Null
        } else {
            serde_json::from_slice(&bytes)?
        })
    }

    /// Send a request and read the whole answer's body; a status outside 2xx is an error.
    async fn fetch(
        &mut self,
        method: &str,
        path: &str,
        body: Option<&Value>,
    ) -> Result<Vec<u8>, BenchError> {
        let body = body.map(|b| b.to_string()).unwrap_or_default();
        let head = format!(
            "{method} {path} HTTP/1.1\r\nhost: bench\r\ncontent-type: application/json\r\n\
             content-length: {}\r\n\r\n",
            body.len()
        );
        self.stream.write_all(head.as_bytes()).await?;
        self.stream.write_all(body.as_bytes()).await?;
        self.stream.flush().await?;

        let mut line = String::new();
        self.stream.read_line(&mut line).await?;
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| BenchError::Http(format!("bad status line {line:?}")))?;
        let (mut length, mut chunked) = (0usize, false);
        loop {
            line.clear();
            if self.stream.read_line(&mut line).await? == 0 {
                return Err(BenchError::Http("connection closed in the headers".into()));
            }
            let l = line.trim_end();
            if l.is_empty() {
                break;
            }
            if let Some((k, v)) = l.split_once(':') {
                let (k, v) = (k.trim().to_ascii_lowercase(), v.trim());
                if k == "content-length" {
                    length = v.parse().unwrap_or(0);
                } else if k == "transfer-encoding" && v.eq_ignore_ascii_case("chunked") {
                    chunked = true;
                }
            }
        }
        let mut bytes = Vec::new();
        if chunked {
            loop {
                line.clear();
                self.stream.read_line(&mut line).await?;
                let size = usize::from_str_radix(line.trim(), 16)
                    .map_err(|_| BenchError::Http(format!("bad chunk size {line:?}")))?;
                let mut chunk = vec![0; size + 2];
                self.stream.read_exact(&mut chunk).await?;
                if size == 0 {
                    break;
                }
                bytes.extend_from_slice(&chunk[..size]);
            }
        } else {
            bytes.resize(length, 0);
            self.stream.read_exact(&mut bytes).await?;
        }
        if !(200..300).contains(&status) {
            return Err(BenchError::Http(format!(
                "{method} {path}: {status} {}",
                String::from_utf8_lossy(&bytes)
            )));
        }
        Ok(bytes)
    }
}
