//! A bounded soak of the real `swarmstep serve` on loopback: 16 sessions free-running for 60 s
//! while 64 clients read neurons, worlds and statuses and inject signals, one live stream per
//! session. It asserts outcomes only — no 5xx, no failed request, no gap in any stream, memory
//! flat after warm-up, and every session's state identical to an unloaded run of the same ground
//! state — and prints the figures of BENCHMARKS.md ("Soak"), never asserting a timing.
//!
//! Each session runs to a fixed tick, is reset and runs again for as long as the load lasts.
//! Signals are ground state, so clients schedule them at a future tick (`at_tick`), which makes
//! them part of the session's signal log whatever the timing; the reference is `swarmstep run`
//! with the session's seed and that signal log, to the same tick, in a process of its own. A
//! session's first completed round is checked, and so is where it stands when the load ends.

use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarmstep_tests::Serve;
use tokio::sync::{Mutex, Semaphore};

const SESSIONS: u64 = 16;
const CLIENTS: usize = 64;
/// How long the clients keep querying.
const LOAD: Duration = Duration::from_secs(60);
/// Ticks of one round of a session (then it is reset and runs again).
const ROUND_TICKS: u64 = 3000;
/// A signal is scheduled this many ticks after the tick its client last saw.
const SIGNAL_LEAD: u64 = 25;
/// When the warm-up is over and memory must stay flat.
const WARM: Duration = Duration::from_secs(20);

/// `swarmstep serve` on 127.0.0.1:0, its log quiet; killed when dropped.
fn serve() -> Serve {
    Serve::builder()
        .log("error")
        .start()
        .expect("start swarmstep serve")
}

/// The server process's resident memory (`VmRSS`), in KiB.
fn rss_kib(server: &Serve) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{}/status", server.pid())).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

/// Every answer the clients got, by route.
#[derive(Default)]
struct Tally {
    /// Latencies in µs, by route.
    latency: BTreeMap<&'static str, Vec<u64>>,
    /// Answers by route and status.
    statuses: BTreeMap<(&'static str, u16), u64>,
    /// Requests that got no answer (connection failed, timed out), with the first error.
    failed: u64,
    first_failure: Option<String>,
}

impl Tally {
    fn server_errors(&self) -> u64 {
        self.statuses
            .iter()
            .filter(|((_, s), _)| *s >= 500)
            .map(|(_, n)| n)
            .sum()
    }
}

/// The HTTP side of the test: one connection pool, every answer tallied.
#[derive(Clone)]
struct Api {
    http: reqwest::Client,
    url: String,
    tally: Arc<Mutex<Tally>>,
}

impl Api {
    /// Send, time and tally one request; the status and the JSON body (Null if none).
    async fn call(
        &self,
        route: &'static str,
        req: reqwest::RequestBuilder,
    ) -> Option<(u16, Value)> {
        let start = Instant::now();
        let result = async {
            let r = req.send().await?;
            let status = r.status().as_u16();
            let bytes = r.bytes().await?;
            Ok::<_, reqwest::Error>((status, bytes))
        }
        .await;
        let micros = start.elapsed().as_micros() as u64;
        let mut t = self.tally.lock().await;
        match result {
            Ok((status, bytes)) => {
                t.latency.entry(route).or_default().push(micros);
                *t.statuses.entry((route, status)).or_default() += 1;
                drop(t);
                Some((
                    status,
                    serde_json::from_slice(&bytes).unwrap_or(Value::Null),
                ))
            }
            Err(e) => {
                t.failed += 1;
                t.first_failure
                    .get_or_insert_with(|| format!("{route}: {e}"));
                None
            }
        }
    }

    async fn get(&self, route: &'static str, path: &str) -> Option<(u16, Value)> {
        let req = self.http.get(format!("{}{path}", self.url));
        self.call(route, req).await
    }

    async fn post(&self, route: &'static str, path: &str, body: Value) -> Option<(u16, Value)> {
        let req = self.http.post(format!("{}{path}", self.url)).json(&body);
        self.call(route, req).await
    }

    /// GET that must answer 2xx (setup and checks, not load).
    async fn must_get(&self, path: &str) -> Value {
        let url = format!("{}{path}", self.url);
        let r = self.http.get(&url).send().await.expect("GET");
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.json().await.expect("JSON")
    }

    async fn must_post(&self, path: &str, body: Value) -> Value {
        let url = format!("{}{path}", self.url);
        let r = self.http.post(&url).json(&body).send().await.expect("POST");
        let status = r.status();
        let v: Value = r.json().await.unwrap_or(Value::Null);
        assert!(status.is_success(), "POST {path}: {status} {v}");
        v
    }
}

/// A session's ground state at one tick and the hash the server gave it there.
#[derive(Debug, Clone)]
struct Checkpoint {
    id: String,
    seed: u64,
    round: u32,
    tick: u64,
    signals: Value,
    state_hash: String,
}

/// Read a stopped session's checkpoint: its signal log, then its summary.
async fn checkpoint(api: &Api, id: &str, seed: u64, round: u32) -> Checkpoint {
    let signals = api.must_get(&format!("/v1/sessions/{id}/signals")).await;
    let summary = api.must_get(&format!("/v1/sessions/{id}/summary")).await;
    Checkpoint {
        id: id.to_string(),
        seed,
        round,
        tick: summary["ticks"].as_u64().expect("ticks"),
        signals,
        state_hash: summary["state_hash"].as_str().expect("hash").to_string(),
    }
}

/// `swarmstep run` of the checkpoint's ground state to its tick, without the server: its hash.
fn reference_hash(c: &Checkpoint) -> String {
    let summary = swarmstep_tests::run_paper_sim1_with_signals(c.seed, c.tick, &c.signals);
    assert_eq!(summary["ticks"], c.tick, "{summary}");
    summary["state_hash"].as_str().expect("hash").to_string()
}

/// Compare a checkpoint with its reference run, on a blocking thread.
async fn verify(c: Checkpoint, gate: Arc<Semaphore>) -> (Checkpoint, String) {
    let _permit = gate.acquire_owned().await.expect("semaphore");
    let c2 = c.clone();
    let hash = tokio::task::spawn_blocking(move || reference_hash(&c2))
        .await
        .expect("reference run");
    (c, hash)
}

/// One session's driver: run to `ROUND_TICKS`, and when finished, record the first round's
/// checkpoint, reset and run again, until the load ends. Returns the ticks it ran and the rounds
/// it finished.
async fn drive(
    api: Api,
    id: String,
    seed: u64,
    stop: Arc<AtomicBool>,
    first_round: tokio::sync::mpsc::UnboundedSender<Checkpoint>,
) -> (u64, u32) {
    let run = json!({"until": {"ticks": ROUND_TICKS}});
    api.must_post(&format!("/v1/sessions/{id}/run"), run.clone())
        .await;
    let mut rounds = 0;
    while !stop.load(Ordering::Relaxed) {
        tokio::time::sleep(Duration::from_millis(50)).await;
        let Some((200, s)) = api.get("status", &format!("/v1/sessions/{id}")).await else {
            continue;
        };
        if s["status"] == "running" {
            continue;
        }
        assert_eq!(s["status"], "finished", "{s}");
        assert_eq!(s["tick"], ROUND_TICKS, "{s}");
        rounds += 1;
        if rounds == 1 {
            let c = checkpoint(&api, &id, seed, rounds).await;
            first_round.send(c).expect("checkpoint channel");
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        api.must_post(&format!("/v1/sessions/{id}/reset"), json!({}))
            .await;
        api.must_post(&format!("/v1/sessions/{id}/run"), run.clone())
            .await;
    }
    (u64::from(rounds) * ROUND_TICKS, rounds)
}

/// One client: round-robin over its session's status, world, a robot's neurons, and every
/// fourth turn a signal at a future tick of the current round.
async fn client(api: Api, n: usize, id: String, robots: Vec<String>, stop: Arc<AtomicBool>) {
    let robot = &robots[n % robots.len()];
    let (status, world, neurons, signals) = (
        format!("/v1/sessions/{id}"),
        format!("/v1/sessions/{id}/world"),
        format!("/v1/sessions/{id}/robots/{robot}/neurons"),
        format!("/v1/sessions/{id}/signals"),
    );
    let mut tick = 0;
    let mut turn = 0u64;
    while !stop.load(Ordering::Relaxed) {
        turn += 1;
        match turn % 4 {
            0 => {
                if let Some((200, s)) = api.get("status", &status).await {
                    tick = s["tick"].as_u64().unwrap_or(tick);
                }
            }
            1 => {
                let _ = api.get("world", &world).await;
            }
            2 => {
                let _ = api.get("neurons", &neurons).await;
            }
            _ => {
                let at = tick + SIGNAL_LEAD;
                // A signal at the round's last tick or later would outlive the round.
                if at < ROUND_TICKS {
                    let value = [1.0, -1.0, 0.5][(turn / 4 % 3) as usize];
                    let robots = if turn % 8 == 3 {
                        json!([robot])
                    } else {
                        json!(null)
                    };
                    let body = json!({"value": value, "robots": robots, "at_tick": at});
                    let _ = api.post("signal", &signals, body).await;
                }
            }
        }
    }
}

/// What one session's live stream delivered.
#[derive(Debug, Default)]
struct StreamLog {
    events: u64,
    last_seq: u64,
    /// Places where a sequence number was skipped or repeated, as (expected, got).
    gaps: Vec<(u64, u64)>,
    /// `lagged` messages: the server dropped messages for this client.
    lagged: u64,
    ticks: u64,
}

/// Follow a session's stream until `stop`, checking that event sequence numbers run on.
async fn follow(url: String, id: String, log: Arc<Mutex<StreamLog>>, stop: Arc<AtomicBool>) {
    let http = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    let mut res = http
        .get(format!("{url}/v1/sessions/{id}/stream"))
        .send()
        .await
        .expect("stream");
    assert!(res.status().is_success(), "stream: {}", res.status());
    let mut buf = String::new();
    while !stop.load(Ordering::Relaxed) {
        let chunk = match tokio::time::timeout(Duration::from_millis(500), res.chunk()).await {
            Err(_) => continue,
            Ok(Ok(Some(c))) => c,
            Ok(other) => panic!("stream of {id} ended: {other:?}"),
        };
        buf.push_str(&String::from_utf8_lossy(&chunk));
        while let Some(end) = buf.find("\n\n") {
            let frame: String = buf.drain(..end + 2).collect();
            let mut kind = "";
            let mut id_field = None;
            for line in frame.lines() {
                if let Some(k) = line.strip_prefix("event: ") {
                    kind = k;
                } else if let Some(v) = line.strip_prefix("id: ") {
                    id_field = v.trim().parse::<u64>().ok();
                }
            }
            let mut l = log.lock().await;
            match kind {
                "event" => {
                    let seq = id_field.expect("an event has an id");
                    if seq != l.last_seq + 1 {
                        let expected = l.last_seq + 1;
                        l.gaps.push((expected, seq));
                    }
                    l.last_seq = seq;
                    l.events += 1;
                }
                "lagged" => l.lagged += 1,
                "tick" => l.ticks += 1,
                _ => {}
            }
        }
    }
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_sessions_under_sixty_four_clients_for_a_minute_stay_exact() {
    let server = serve();
    let http = reqwest::Client::builder()
        .no_proxy()
        .timeout(Duration::from_secs(60))
        .build()
        .expect("client");
    let api = Api {
        http,
        url: server.url.clone(),
        tally: Arc::default(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let load_over = Arc::new(AtomicBool::new(false));

    let mut sessions = Vec::new();
    for seed in 1..=SESSIONS {
        let s = api
            .must_post(
                "/v1/sessions",
                json!({"preset": "paper-sim1", "seed": seed}),
            )
            .await;
        let id = s["id"].as_str().expect("id").to_string();
        let robots: Vec<String> = s["robots"]
            .as_array()
            .expect("robots")
            .iter()
            .map(|r| r.as_str().expect("robot").to_string())
            .collect();
        sessions.push((id, seed, robots));
    }

    // One live stream per session, connected before the session starts.
    let mut streams = Vec::new();
    for (id, _, _) in &sessions {
        let log = Arc::new(Mutex::new(StreamLog::default()));
        let task = tokio::spawn(follow(
            server.url.clone(),
            id.clone(),
            log.clone(),
            stop.clone(),
        ));
        streams.push((id.clone(), log, task));
    }
    // Each stream's first frames (status, tick) arrive before the sessions run.
    for (id, log, _) in &streams {
        let start = Instant::now();
        while log.lock().await.ticks == 0 {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no stream for {id}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    let rss_start = rss_kib(&server).expect("VmRSS");
    let begin = Instant::now();
    let (first_tx, mut first_rx) = tokio::sync::mpsc::unbounded_channel();
    let mut drivers = Vec::new();
    for (id, seed, _) in &sessions {
        drivers.push(tokio::spawn(drive(
            api.clone(),
            id.clone(),
            *seed,
            load_over.clone(),
            first_tx.clone(),
        )));
    }
    drop(first_tx);
    let mut clients = Vec::new();
    for n in 0..CLIENTS {
        let (id, _, robots) = &sessions[n % sessions.len()];
        clients.push(tokio::spawn(client(
            api.clone(),
            n,
            id.clone(),
            robots.clone(),
            load_over.clone(),
        )));
    }

    // While the load runs: sample memory every second, and check each first round against its
    // reference as soon as it is done (one reference run at a time).
    let gate = Arc::new(Semaphore::new(1));
    let mut references = Vec::new();
    let mut rss = Vec::new();
    while begin.elapsed() < LOAD {
        tokio::time::sleep(Duration::from_secs(1)).await;
        if let Some(kib) = rss_kib(&server) {
            rss.push((begin.elapsed(), kib));
        }
        while let Ok(c) = first_rx.try_recv() {
            references.push(tokio::spawn(verify(c, gate.clone())));
        }
    }
    load_over.store(true, Ordering::Relaxed);
    for c in clients {
        c.await.expect("client task");
    }
    let mut ticks_done = 0;
    let mut rounds = Vec::new();
    for d in drivers {
        let (ticks, r) = d.await.expect("driver task");
        ticks_done += ticks;
        rounds.push(r);
    }
    while let Some(c) = first_rx.recv().await {
        references.push(tokio::spawn(verify(c, gate.clone())));
    }

    // Stop every session where it stands and check that state too.
    let mut last = Vec::new();
    for (id, seed, _) in &sessions {
        let pause = api
            .http
            .post(format!("{}/v1/sessions/{id}/pause", api.url))
            .send()
            .await
            .expect("pause");
        if pause.status() != reqwest::StatusCode::OK {
            // Not running: it finished its round just now.
            let s = api.must_get(&format!("/v1/sessions/{id}")).await;
            assert_eq!(s["status"], "finished", "{s}");
        }
        let round = rounds[last.len()] + 1;
        let c = checkpoint(&api, id, *seed, round).await;
        if c.tick < ROUND_TICKS {
            ticks_done += c.tick;
        }
        last.push(c);
    }
    let elapsed = begin.elapsed();
    let rss_end = rss_kib(&server).expect("VmRSS");

    // Streams: every event up to the session's last, in order, none dropped.
    for (id, log, _) in &streams {
        let last_seq = api
            .must_get(&format!("/v1/sessions/{id}/events?limit=1"))
            .await["last_seq"]
            .as_u64()
            .expect("last_seq");
        let start = Instant::now();
        while log.lock().await.last_seq < last_seq && start.elapsed() < Duration::from_secs(60) {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let l = log.lock().await;
        assert!(
            l.gaps.is_empty(),
            "stream of {id} skipped events: {:?}",
            l.gaps
        );
        assert_eq!(l.lagged, 0, "stream of {id} lagged");
        assert_eq!(
            (l.last_seq, l.events),
            (last_seq, last_seq),
            "stream of {id} did not deliver every event"
        );
    }
    stop.store(true, Ordering::Relaxed);
    let mut stream_events = 0;
    for (_, log, task) in streams {
        task.await.expect("stream task");
        stream_events += log.lock().await.events;
    }

    let gate = Arc::new(Semaphore::new(2));
    for c in last {
        references.push(tokio::spawn(verify(c, gate.clone())));
    }
    let mut checked = 0;
    for r in references {
        let (c, reference) = r.await.expect("reference task");
        assert_eq!(
            c.state_hash,
            reference,
            "session {} (seed {}, round {}, tick {}, {} signals) differs from its unloaded run",
            c.id,
            c.seed,
            c.round,
            c.tick,
            c.signals.as_array().map_or(0, Vec::len)
        );
        checked += 1;
    }

    // The figures.
    let t = api.tally.lock().await;
    let served: u64 = t.statuses.values().sum();
    println!(
        "soak: {SESSIONS} sessions, {CLIENTS} clients, {:.0} s of load",
        LOAD.as_secs_f64()
    );
    println!(
        "requests answered: {served} ({:.0}/s), failed: {}, 5xx: {}",
        served as f64 / LOAD.as_secs_f64(),
        t.failed,
        t.server_errors()
    );
    for (route, lat) in &t.latency {
        let mut lat = lat.clone();
        lat.sort_unstable();
        let codes: Vec<String> = t
            .statuses
            .iter()
            .filter(|((r, _), _)| r == route)
            .map(|((_, s), n)| format!("{s}: {n}"))
            .collect();
        println!(
            "  {route:<8} {:>7} requests  p50 {:>6.1} ms  p99 {:>6.1} ms  ({})",
            lat.len(),
            percentile(&lat, 0.50) as f64 / 1000.0,
            percentile(&lat, 0.99) as f64 / 1000.0,
            codes.join(", ")
        );
    }
    let rss_warm = rss
        .iter()
        .find(|(at, _)| *at >= WARM)
        .map_or(rss_start, |(_, kib)| *kib);
    let rss_max = rss.iter().map(|(_, k)| *k).max().unwrap_or(rss_end);
    println!(
        "server RSS: {} MiB at start, {} MiB at {} s, {} MiB at the end, {} MiB at most",
        rss_start / 1024,
        rss_warm / 1024,
        WARM.as_secs(),
        rss_end / 1024,
        rss_max / 1024
    );
    println!(
        "ticks: {ticks_done} in {:.1} s = {:.0} ticks/s over all sessions; rounds of {ROUND_TICKS} done per session: {rounds:?}",
        elapsed.as_secs_f64(),
        ticks_done as f64 / elapsed.as_secs_f64()
    );
    println!(
        "stream events delivered: {stream_events}; state hashes checked against unloaded runs: {checked}"
    );

    assert_eq!(t.server_errors(), 0, "5xx answers: {:?}", t.statuses);
    assert_eq!(
        t.failed, 0,
        "requests without an answer: {:?}",
        t.first_failure
    );
    // Everything but a signal that lost the race with its tick (422) is a success.
    for ((route, status), n) in &t.statuses {
        assert!(
            *status < 300 || (*route == "signal" && *status == 422),
            "{n} answers {status} to {route}"
        );
    }
    for route in ["status", "world", "neurons", "signal"] {
        let ok = t
            .statuses
            .iter()
            .filter(|((r, s), _)| *r == route && *s < 300)
            .map(|(_, n)| n)
            .sum::<u64>();
        assert!(ok > 0, "no {route} request succeeded: {:?}", t.statuses);
    }
    assert!(
        rss_end <= rss_warm * 3 / 2 + 64 * 1024,
        "memory grew after warm-up: {rss_warm} KiB at {} s, {rss_end} KiB at the end ({rss:?})",
        WARM.as_secs()
    );
    assert_eq!(
        checked as u64,
        SESSIONS + rounds.iter().filter(|r| **r > 0).count() as u64
    );
}
