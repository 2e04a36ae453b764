//! What a tick costs more when brains are remote: a session with every brain attached over
//! real Zenoh on loopback (the server's peer session in this process, the session's remote host
//! exactly as `swarmstep serve` runs it; the brains in one `swarmstep_sdk::remote` runner in this
//! process, in one `swarmstep-brain` process for all robots, or in one `swarmstep-brain` process
//! per robot), against a twin session with the same brains local.
//!
//! Each tick is timed twice: the remote session's (sensing, every brain's batch of frames out and
//! its commands in, physics) and the local twin's (the same, with the brains stepped in parallel
//! on rayon's pool instead). The figure is the difference, tick by tick: what the link — JSON,
//! signatures, Zenoh, loopback TCP, scheduling — costs beyond the brains' own work, whose
//! parallelism both sides share. The round trip (frames out to the last command in) is reported as
//! well. The twin also checks that the remote brains computed the same bits (state hashes).

use super::{BenchError, Percentiles};
use crate::hosting::{Deadline, RemoteHost, RemoteOptions, RemoteSide};
use crate::session::Experiment;
use serde::Serialize;
use std::time::{Duration, Instant};
use swarmstep_proto::config::BrainHost;
use swarmstep_proto::wire::TickEncoding;
use swarmstep_sdk::remote::{AttachConfig, reference_brain};

/// Ticks before the measured ones: the first operations on a Zenoh session are slower.
const WARM_UP: u64 = 20;

/// How long a brain may take to attach or to answer one frame.
const PATIENCE: Duration = Duration::from_secs(20);

/// Session id of the measurement on the bench's own Zenoh peer.
const SESSION: &str = "bench";

/// Where the remote brains run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Hosting {
    /// One runner in the bench's process serving every robot, with its own Zenoh client session.
    InProcess,
    /// One `swarmstep-brain` process serving every robot (found next to this binary).
    OneProcess,
    /// One `swarmstep-brain` process per robot.
    Processes,
}

impl Hosting {
    /// In words, for the bench's report.
    pub fn words(self) -> &'static str {
        match self {
            Hosting::InProcess => "one runner in this process",
            Hosting::OneProcess => "one swarmstep-brain process for all",
            Hosting::Processes => "one swarmstep-brain process each",
        }
    }
}

/// One measurement: how many robots (2: `paper-sim1`; more: `presets::scaled_swarm`), where their
/// brains run, and how many ticks are measured.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub robots: usize,
    pub hosting: Hosting,
    pub ticks: u64,
    /// How the brains ask for their tick queries.
    pub encoding: TickEncoding,
}

/// Per-tick cost (µs) of remote brains over local ones (remote tick − local tick, tick by
/// tick), and the round trip itself (frames out to the last command in).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RemoteFigure {
    pub robots: usize,
    pub brains: Hosting,
    pub tick_encoding: TickEncoding,
    pub ticks: u64,
    pub overhead_us: Percentiles,
    /// `overhead_us.p50` per robot.
    pub overhead_per_robot_us_p50: f64,
    pub round_trip_us: Percentiles,
}

fn err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Remote(e.to_string())
}

/// A runtime for a measurement's Zenoh sessions, and a free loopback endpoint for its peer.
fn loopback() -> Result<(tokio::runtime::Runtime, String), BenchError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok((runtime, format!("tcp/127.0.0.1:{port}")))
}

/// Measure `case` on a fresh Zenoh peer listening on a free loopback port.
pub fn tick_overhead(case: Case) -> Result<RemoteFigure, BenchError> {
    let (runtime, endpoint) = loopback()?;
    let zenoh = runtime
        .block_on(crate::remote::open(std::slice::from_ref(&endpoint), &[]))
        .map_err(err)?;
    let result = measure(&runtime, &zenoh, &endpoint, case);
    runtime.block_on(async {
        if let Err(e) = zenoh.close().await {
            tracing::warn!("closing the bench's zenoh session: {e}");
        }
    });
    result
}

/// Zenoh's own exchange on this machine, the floor under any remote tick: `exchanges` queries
/// from a peer session like the server's to a client session like a brain's, on loopback TCP in
/// this process, each answered at once from the queryable's callback with a small payload (no
/// signature, no JSON, no brain). Round trip per exchange (µs), after [`WARM_UP`] exchanges.
pub fn zenoh_floor(exchanges: u64) -> Result<Percentiles, BenchError> {
    let (runtime, endpoint) = loopback()?;
    let (peer, client) = open_pair(&runtime, &endpoint, false)?;
    let measured = query_round_trips(&peer, &client, b"{}", false, exchanges);
    close_all(&runtime, [client, peer]);
    measured
}

/// A peer session like the server's listening on `endpoint`, and a client session like a
/// brain's connected to it; with `lowlatency`, both on Zenoh's `lowlatency` transport (QoS off,
/// as it requires).
fn open_pair(
    runtime: &tokio::runtime::Runtime,
    endpoint: &str,
    lowlatency: bool,
) -> Result<(zenoh::Session, zenoh::Session), BenchError> {
    let tune = |c: &mut zenoh::Config| -> Result<(), BenchError> {
        if lowlatency {
            c.insert_json5("transport/unicast/lowlatency", "true")
                .map_err(err)?;
            c.insert_json5("transport/unicast/qos/enabled", "false")
                .map_err(err)?;
        }
        Ok(())
    };
    let endpoint = [endpoint.to_string()];
    runtime.block_on(async {
        let mut pc = crate::remote::peer_config(&endpoint, &[]).map_err(err)?;
        tune(&mut pc)?;
        let peer = zenoh::open(pc).await.map_err(err)?;
        let mut cc = swarmstep_sdk::remote::client_config(&endpoint).map_err(err)?;
        tune(&mut cc)?;
        let client = zenoh::open(cc).await.map_err(err)?;
        Ok((peer, client))
    })
}

/// Round trips (µs) of `exchanges` queries from `peer` to a queryable of `client` that answers
/// each at once with `payload`, after [`WARM_UP`] exchanges, `express` on both messages or not.
fn query_round_trips(
    peer: &zenoh::Session,
    client: &zenoh::Session,
    payload: &'static [u8],
    express: bool,
    exchanges: u64,
) -> Result<Percentiles, BenchError> {
    use zenoh::Wait;
    let key = "swarmstep/bench/query";
    let _queryable = client
        .declare_queryable(key)
        .callback(move |q| {
            let _ = q
                .reply(q.key_expr().clone(), payload)
                .express(express)
                .wait();
        })
        .wait()
        .map_err(err)?;
    let mut rtts = Vec::with_capacity(exchanges as usize);
    let start = Instant::now();
    let mut t = 0;
    while t < WARM_UP + exchanges {
        let began = Instant::now();
        let replies = peer
            .get(key)
            .payload(payload)
            .express(express)
            .wait()
            .map_err(err)?;
        match replies.recv() {
            Ok(r) if r.result().is_ok() => {}
            // The client's queryable is not known to the peer yet: ask again.
            _ if t == 0 && start.elapsed() < PATIENCE => {
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            _ => return Err(err("no reply from the bench's own queryable")),
        }
        if t >= WARM_UP {
            rtts.push(began.elapsed().as_secs_f64() * 1e6);
        }
        t += 1;
    }
    Percentiles::of(&mut rtts).ok_or_else(|| err("no exchanges"))
}

/// Close a measurement's Zenoh sessions (a failure is only logged).
fn close_all<const N: usize>(runtime: &tokio::runtime::Runtime, sessions: [zenoh::Session; N]) {
    runtime.block_on(async {
        for z in sessions {
            if let Err(e) = z.close().await {
                tracing::warn!("closing a bench zenoh session: {e}");
            }
        }
    });
}

/// How a raw exchange of the transport table goes: a query and its reply, or a publication and
/// a publication back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Exchange {
    Query,
    Put,
}

/// One line of the transport table: a raw round trip of a tick-sized message (256 bytes each
/// way) between a peer session like the server's and a client session like a brain's, on
/// loopback TCP in this process, under one combination of Zenoh's latency settings.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TransportFigure {
    pub exchange: Exchange,
    /// Zenoh's `express` on every message: sent at once, not batched.
    pub express: bool,
    /// `transport/unicast/lowlatency` on both ends (QoS off, as it requires).
    pub lowlatency: bool,
    pub round_trip_us: Percentiles,
}

/// The payload of a transport-table exchange: about a 2-robot tick's binary frames.
const TICK_SIZED: [u8; 256] = [0x5a; 256];

/// Measure the round trip of `exchange` under `express` and `lowlatency`, `exchanges` times.
pub fn transport(
    exchange: Exchange,
    express: bool,
    lowlatency: bool,
    exchanges: u64,
) -> Result<TransportFigure, BenchError> {
    let (runtime, endpoint) = loopback()?;
    let (peer, client) = open_pair(&runtime, &endpoint, lowlatency)?;
    let measured = match exchange {
        Exchange::Query => query_round_trips(&peer, &client, &TICK_SIZED, express, exchanges),
        Exchange::Put => put_round_trips(&peer, &client, express, exchanges),
    };
    close_all(&runtime, [client, peer]);
    Ok(TransportFigure {
        exchange,
        express,
        lowlatency,
        round_trip_us: measured?,
    })
}

/// Round trips (µs) of `exchanges` publications from `peer` that `client` publishes back at
/// once, after [`WARM_UP`] exchanges, `express` on both or not.
fn put_round_trips(
    peer: &zenoh::Session,
    client: &zenoh::Session,
    express: bool,
    exchanges: u64,
) -> Result<Percentiles, BenchError> {
    use zenoh::Wait;
    let mut rtts = Vec::with_capacity(exchanges as usize);
    let start = Instant::now();
    let mut t = 0;
    let (out, back) = (
        "swarmstep/bench-transport/out",
        "swarmstep/bench-transport/back",
    );
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let echo = client.clone();
    let _echo = client
        .declare_subscriber(out)
        .callback(move |_| {
            let _ = echo
                .put(back, TICK_SIZED.as_slice())
                .express(express)
                .wait();
        })
        .wait()
        .map_err(err)?;
    let _back = peer
        .declare_subscriber(back)
        .callback(move |_| {
            let _ = tx.send(());
        })
        .wait()
        .map_err(err)?;
    while t < WARM_UP + exchanges {
        let began = Instant::now();
        peer.put(out, TICK_SIZED.as_slice())
            .express(express)
            .wait()
            .map_err(err)?;
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(()) => {}
            // The subscribers are not known to both sides yet: publish again.
            Err(_) if t == 0 && start.elapsed() < PATIENCE => {
                while rx.try_recv().is_ok() {}
                continue;
            }
            Err(_) => return Err(err("no publication back from the bench's echo")),
        }
        if t >= WARM_UP {
            rtts.push(began.elapsed().as_secs_f64() * 1e6);
        }
        t += 1;
    }
    Percentiles::of(&mut rtts).ok_or_else(|| err("no exchanges"))
}

/// The brains of a measurement, stopped when dropped.
enum Brains {
    InProcess {
        stop: tokio::sync::watch::Sender<bool>,
        task: tokio::task::JoinHandle<
            Result<swarmstep_sdk::remote::RunReport, swarmstep_sdk::remote::RemoteError>,
        >,
    },
    Processes(Children),
}

/// `swarmstep-brain` processes, killed when dropped.
struct Children(Vec<std::process::Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Brains {
    fn start(
        runtime: &tokio::runtime::Runtime,
        case: Case,
        robots: &[String],
        endpoint: &str,
        key: &str,
    ) -> Result<Brains, BenchError> {
        let hosting = case.hosting;
        if hosting == Hosting::InProcess {
            let (stop, mut stopped) = tokio::sync::watch::channel(false);
            let mut attach =
                AttachConfig::new(vec![endpoint.to_string()], SESSION, robots.to_vec(), key);
            attach.retry = Duration::from_millis(50);
            attach.tick_encoding = case.encoding;
            let task = runtime.spawn(async move {
                let stop = async move {
                    let _ = stopped.wait_for(|s| *s).await;
                };
                swarmstep_sdk::remote::run(
                    &attach,
                    |s| reference_brain(s).map_err(|e| e.to_string()),
                    stop,
                )
                .await
            });
            return Ok(Brains::InProcess { stop, task });
        }
        let exe = std::env::current_exe()?;
        let brain = exe.with_file_name(format!("swarmstep-brain{}", std::env::consts::EXE_SUFFIX));
        if !brain.is_file() {
            return Err(err(format!(
                "{} is missing: build it next to {} (cargo build --release --workspace)",
                brain.display(),
                exe.display()
            )));
        }
        let all = robots.join(",");
        let groups: Vec<&str> = match hosting {
            Hosting::OneProcess => vec![all.as_str()],
            _ => robots.iter().map(String::as_str).collect(),
        };
        let mut children = Children(Vec::new());
        for g in groups {
            let child = std::process::Command::new(&brain)
                .args(["--connect", endpoint, "--session", SESSION, "--robots", g])
                .args(["--key", key])
                .args(["--tick-encoding", case.encoding.name()])
                .env("RUST_LOG", "warn")
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::null())
                .spawn();
            match child {
                Ok(c) => children.0.push(c),
                Err(e) => return Err(err(format!("cannot start {}: {e}", brain.display()))),
            }
        }
        Ok(Brains::Processes(children))
    }

    fn stop(self, runtime: &tokio::runtime::Runtime) {
        match self {
            Brains::InProcess { stop, task } => {
                let _ = stop.send(true);
                match runtime.block_on(task) {
                    Ok(Ok(_)) => {}
                    Ok(Err(e)) => tracing::warn!("bench brain: {e}"),
                    Err(e) => tracing::warn!("bench brain task: {e}"),
                }
            }
            Brains::Processes(children) => drop(children),
        }
    }
}

fn measure(
    runtime: &tokio::runtime::Runtime,
    zenoh: &zenoh::Session,
    endpoint: &str,
    case: Case,
) -> Result<RemoteFigure, BenchError> {
    let local_cfg = if case.robots == 2 {
        super::paper_sim1()?
    } else {
        crate::presets::scaled_swarm(case.robots)
    };
    let seed = local_cfg.seed;
    let mut cfg = local_cfg.clone();
    let robots: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    for r in &robots {
        cfg.brains.insert(r.clone(), BrainHost::Remote);
    }
    let key = crate::remote::new_attach_key().map_err(err)?;
    let side = RemoteSide {
        zenoh: Some(zenoh.clone()),
        options: RemoteOptions {
            deadline: Deadline::Wait,
            timeout_ms: PATIENCE.as_millis() as u64,
        },
        key: key.clone(),
    };
    let mut host = RemoteHost::start(SESSION, &cfg, seed, &side)
        .map_err(err)?
        .ok_or_else(|| err("no remote robots"))?;
    let mut remote = Experiment::with_remote(cfg, seed, |robot| host.record_of(robot))?;
    let brains = Brains::start(runtime, case, &robots, endpoint, &key)?;

    let measured = (|| {
        let start = Instant::now();
        loop {
            host.poll();
            if host.unserved().is_empty() {
                break;
            }
            if start.elapsed() > PATIENCE {
                return Err(err(format!(
                    "the bench's brains did not attach: {:?} unserved",
                    host.unserved()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut local = Experiment::new(local_cfg, seed)?;
        let mut overhead = Vec::new();
        let mut round_trip = Vec::new();
        for t in 0..WARM_UP + case.ticks {
            let began = Instant::now();
            // `None` with no stall: the answers are still coming in (the session's thread
            // would look at its requests between these calls).
            loop {
                match host.tick(&mut remote) {
                    Some(r) => {
                        r?;
                        break;
                    }
                    None if host.stall.is_none() => continue,
                    None => {
                        return Err(err(format!(
                            "tick {t} did not close: {}",
                            host.stall.clone().unwrap_or_default()
                        )));
                    }
                }
            }
            let remote_tick = began.elapsed();
            let rtt = host.last_exchange.unwrap_or_default();
            let began = Instant::now();
            local.step()?;
            let local_tick = began.elapsed();
            if t >= WARM_UP {
                let us = |d: Duration| d.as_secs_f64() * 1e6;
                overhead.push(us(remote_tick) - us(local_tick));
                round_trip.push(us(rtt));
            }
        }
        // The remote brains' digests are taken as at a stop, as the session's thread does.
        host.set_tick(remote.tick());
        host.take_digests(remote.tick());
        if remote.state_hash() != local.state_hash() {
            return Err(err(
                "remote and local brains diverged: the figure would compare different runs",
            ));
        }
        let overhead_us = Percentiles::of(&mut overhead).ok_or_else(|| err("no ticks"))?;
        Ok(RemoteFigure {
            robots: case.robots,
            brains: case.hosting,
            tick_encoding: case.encoding,
            ticks: case.ticks,
            overhead_per_robot_us_p50: overhead_us.p50 / case.robots as f64,
            overhead_us,
            round_trip_us: Percentiles::of(&mut round_trip).ok_or_else(|| err("no ticks"))?,
        })
    })();

    brains.stop(runtime);
    drop(remote);
    drop(host);
    measured
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remote_ticks_are_measured_and_match_local_ones() {
        let f = tick_overhead(Case {
            robots: 2,
            hosting: Hosting::InProcess,
            ticks: 10,
            encoding: TickEncoding::Binary,
        })
        .expect("measured");
        assert!(f.round_trip_us.p50 > 0.0 && f.round_trip_us.p50 <= f.round_trip_us.p99);
        assert!(f.overhead_us.p50 <= f.overhead_us.p99);
    }
}
