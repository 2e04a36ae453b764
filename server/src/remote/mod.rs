//! The Zenoh side of the server (docs/PROTOCOL.md, version 3): the embedded peer session
//! (listening, and connected to routers), each session's [`Link`] to its brains (the claim
//! queryable, liveliness of brain processes, lease queries, one batched tick query per brain,
//! digest and snapshot queries, every message signed with the session's attach key) and the
//! stand-in [`RemoteBrain`] that asks a remote brain for its state.
//!
//! Everything here is called from a session's own thread with zenoh's blocking API (`wait`),
//! never from a tokio worker; zenoh callbacks only push into channels. What a brain answers is
//! judged here (signature, envelope, epoch, rules), never applied here.
//!
//! *Why one file* (past 700 lines): it is the server's half of one protocol — every message the
//! server sends or reads, with the signature check and the judgement each gets — and a message's
//! handling reads against the others'; who holds what lives apart, in `hosting::driver::remote_host`.

use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{
    self as keys, BrainSetup, Claim, ClaimReply, CommandBatch, DigestBatch, LeaseAnswer,
    LeaseQuery, Refusal, Refused, SnapshotReply, StateDigest,
};
use swarmstep_proto::wire::{self, TickEncoding};
use swarmstep_proto::{BrainSnapshot, MotorCommand, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::{Brain, StateHasher};
use zenoh::Wait;
use zenoh::query::{ConsolidationMode, Query, QueryTarget, Reply};
use zenoh::sample::SampleKind;

/// Default listen endpoint of `swarmstep serve --zenoh`.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// How long a brain may take to answer a lease query that only checks it.
const LEASE_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a brain may take to answer a lease query that asks it to build brains afresh
/// (after a reset: a simulator may take seconds to build a network).
pub const REBUILD_TIMEOUT: Duration = Duration::from_secs(30);

/// Retry of the connections to routers (`--zenoh-connect`): first retry after this many ms,
/// then twice as long each time up to [`CONNECT_RETRY_MAX_MS`]. A router that restarts is
/// reconnected to within about a second of coming back.
pub const CONNECT_RETRY_INIT_MS: u64 = 200;
pub const CONNECT_RETRY_MAX_MS: u64 = 1000;

/// How long a state query (digest, snapshot) may take.
const STATE_TIMEOUT: Duration = Duration::from_secs(5);

/// Why the Zenoh side could not do something.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("cannot open the zenoh session on {endpoint}: {message}")]
    Open { endpoint: String, message: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zerr(e: impl std::fmt::Display) -> RemoteError {
    RemoteError::Zenoh(e.to_string())
}

/// A new attach key: 128 bits from the operating system's random source, as 32 hex digits.
pub fn new_attach_key() -> Result<String, RemoteError> {
    use rand_core::TryRngCore;
    let mut bytes = [0u8; 16];
    rand_core::OsRng
        .try_fill_bytes(&mut bytes)
        .map_err(|e| RemoteError::Zenoh(format!("no random source for an attach key: {e}")))?;
    Ok(hex::encode(bytes))
}

/// The server's peer config: listening on `listen`, connected to the routers at `connect`
/// (retried in the background until they answer, and again whenever a link drops), multicast
/// scouting off.
pub fn peer_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut config = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        config
            .insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set("mode", "\"peer\"".into())?;
    // Set even when empty: a peer's default is to listen on every interface.
    set("listen/endpoints", serde_json::json!(listen).to_string())?;
    set("scouting/multicast/enabled", "false".into())?;
    if !connect.is_empty() {
        set("connect/endpoints", serde_json::json!(connect).to_string())?;
        // Never give up on a router: open does not wait for it, and a dropped link is retried.
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
        set(
            "connect/retry",
            serde_json::json!({
                "period_init_ms": CONNECT_RETRY_INIT_MS,
                "period_max_ms": CONNECT_RETRY_MAX_MS,
                "period_increase_factor": 2.0,
            })
            .to_string(),
        )?;
    }
    Ok(config)
}

/// Open the server's peer session ([`peer_config`]).
pub async fn open(listen: &[String], connect: &[String]) -> Result<zenoh::Session, RemoteError> {
    zenoh::open(peer_config(listen, connect)?)
        .await
        .map_err(|e| RemoteError::Open {
            endpoint: listen
                .iter()
                .map(|l| format!("listen {l}"))
                .chain(connect.iter().map(|c| format!("connect {c}")))
                .collect::<Vec<_>>()
                .join(", "),
            message: e.to_string(),
        })
}

/// The replies of a query, in a channel that closes when zenoh ends the query. Dropped early
/// (the answer is in), later replies are dropped quietly.
type Replies = mpsc::Receiver<Reply>;

fn replies() -> (impl Fn(Reply) + Send + Sync + 'static, Replies) {
    let (tx, rx) = mpsc::channel();
    (
        move |r| {
            let _ = tx.send(r);
        },
        rx,
    )
}

/// How long the session thread polls for a command before it sleeps on the channel: a reply
/// due within this spares the wake-up of a sleeping thread (≈ 100 µs of a 2-robot tick on a
/// 2-core VM, BENCHMARKS.md "Remote lockstep").
const POLL_BEFORE_SLEEP: Duration = Duration::from_micros(200);

/// How long to poll for each reply to `queries` queries: [`POLL_BEFORE_SLEEP`] while there are
/// no more queries than cores (polling yields to any runnable thread); nothing with more, where
/// the brains answering them on this machine would queue for the cores.
fn poll_budget(queries: usize) -> Duration {
    // Asked once: reading the CPU affinity is a system call, and this runs every tick.
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    let cores = *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if queries <= cores {
        POLL_BEFORE_SLEEP
    } else {
        Duration::ZERO
    }
}

/// What the next look at a query's replies found.
enum Next {
    Reply(Reply),
    /// Zenoh ended the query: no more replies will come.
    Ended,
    /// Nothing yet, and the wait's limit is reached.
    NotYet,
}

/// The next reply of a query. Polls (yielding the core to any other runnable thread) for up to
/// `poll`, then blocks until a reply, the query's end, or `until`.
fn next_reply(replies: &Replies, poll: Duration, until: Option<Instant>) -> Next {
    let since = Instant::now();
    loop {
        match replies.try_recv() {
            Ok(r) => return Next::Reply(r),
            Err(mpsc::TryRecvError::Disconnected) => return Next::Ended,
            Err(mpsc::TryRecvError::Empty) if since.elapsed() < poll => {
                std::thread::yield_now();
            }
            Err(mpsc::TryRecvError::Empty) => {
                let got = match until {
                    None => replies
                        .recv()
                        .map_err(|_| mpsc::RecvTimeoutError::Disconnected),
                    Some(t) => replies.recv_timeout(t.saturating_duration_since(Instant::now())),
                };
                return match got {
                    Ok(r) => Next::Reply(r),
                    Err(mpsc::RecvTimeoutError::Disconnected) => Next::Ended,
                    Err(mpsc::RecvTimeoutError::Timeout) => Next::NotYet,
                };
            }
        }
    }
}

/// The bytes of a message's attachment (its signature), if it has one.
fn signature_of(attachment: Option<&zenoh::bytes::ZBytes>) -> Option<Vec<u8>> {
    attachment.map(|a| a.to_bytes().into_owned())
}

/// The message naming a wrong or missing attach key, as brains print it.
pub fn wrong_key_message(
    session: &str,
    brain: &str,
    what: &str,
    e: attach::SignatureError,
) -> String {
    format!(
        "wrong attach key for session {session}: {what} of brain {brain} was refused: {e} (give the session's attach_key, from POST /v1/sessions)"
    )
}

/// News from a session's link, pushed by zenoh callbacks.
pub enum LinkEvent {
    /// The liveliness token of a brain process appeared or went. A token alone attaches
    /// nothing: an answered lease query does.
    Liveliness { brain: String, alive: bool },
    /// A claim query, to be judged and answered by the session's thread.
    Claim(Query),
}

/// What a claim query says, once its signature and shape are checked.
#[derive(Debug)]
pub enum ClaimRead {
    /// Signed with the session's key and well-formed.
    Claim(Claim),
    /// Signed with the session's key, but it breaks a rule: answered with a signed refusal.
    Refused { brain: String, refusal: Refusal },
    /// Not signed with the session's key, or not a claim of this protocol version: answered
    /// with an error reply (the brain may not hold the key to check a signed one). `robots` are
    /// the robots it names, whose `foreign` counters it counts against.
    Error { robots: Vec<String>, why: String },
}

/// What came back from one brain for its batch of frames.
#[derive(Debug)]
pub enum BatchOutcome {
    /// A signed reply for this session, brain and tick: judge each robot with [`judge`].
    Commands(CommandBatch),
    /// A signed reply that cannot be read as the answer to the batch: why.
    Rejected(String),
    /// No good reply within the deadline.
    Timeout,
    /// Nobody serves the brain's tick key.
    NoBrain,
}

/// One brain's answer to its batch, with the round trip.
#[derive(Debug)]
pub struct BatchAnswer {
    pub brain: String,
    pub outcome: BatchOutcome,
    pub rtt: Duration,
    /// Replies that were not the owner's: unsigned, signed with another key, or `reply_err`.
    pub foreign: u64,
}

/// A tick's batches sent to their brains, and the answers collected so far: the session's
/// thread waits for them in slices ([`InFlight::wait`]), taking requests in between, so a brain
/// that takes its time (up to the session's `timeout_ms`) never holds up a reader or a signal.
pub struct InFlight {
    tick: u64,
    deadline: Duration,
    poll: Duration,
    queries: Vec<InFlightQuery>,
}

struct InFlightQuery {
    brain: String,
    frames: Vec<SensorFrame>,
    start: Instant,
    /// `None` once the query is settled.
    replies: Option<Replies>,
    foreign: u64,
    outcome: Option<BatchOutcome>,
    rtt: Duration,
}

impl InFlight {
    /// The tick the batches are for.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Collect answers for up to `budget` (`None`: until every query is settled); `true` once
    /// every query is settled (answered, refused, timed out or ended).
    pub fn wait(&mut self, link: &Link, budget: Option<Duration>) -> bool {
        let until = budget.map(|b| Instant::now() + b);
        let (tick, deadline, poll) = (self.tick, self.deadline, self.poll);
        self.queries
            .iter_mut()
            .all(|q| link.collect(tick, q, deadline, poll, until))
    }

    /// Each brain's answer with the frames it was sent (call once [`InFlight::wait`] is `true`;
    /// a query still open counts as timed out).
    pub fn answers(self) -> Vec<(BatchAnswer, Vec<SensorFrame>)> {
        self.queries
            .into_iter()
            .map(|q| {
                let outcome = q.outcome.unwrap_or(BatchOutcome::Timeout);
                let rtt = if q.rtt.is_zero() {
                    q.start.elapsed()
                } else {
                    q.rtt
                };
                (
                    BatchAnswer {
                        brain: q.brain,
                        outcome,
                        rtt,
                        foreign: q.foreign,
                    },
                    q.frames,
                )
            })
            .collect()
    }
}

/// The frames of one tick for one brain, and how its claim asked for them to be encoded.
#[derive(Debug)]
pub struct Batch<'a> {
    pub brain: &'a str,
    pub frames: Vec<&'a SensorFrame>,
    pub encoding: TickEncoding,
}

/// The verdict on one robot's entry in a [`CommandBatch`].
#[derive(Debug, PartialEq)]
pub enum Verdict {
    Command(MotorCommand),
    /// A signed command under an epoch that is not the robot's lease now: why.
    Stale(String),
    /// A signed refusal, a missing entry or a command that breaks a rule: why.
    Reject(String),
}

/// Judge `batch` for every frame of `frames` (the frames carry the robots' current epochs): a
/// command is applied only for a robot of the batch, under its epoch, that passes
/// `swarmstep_proto::decode::check_motor_reply`.
pub fn judge(frames: &[&SensorFrame], batch: &CommandBatch) -> Vec<(String, Verdict)> {
    // By robot, the first of each (a batch serves hundreds of robots; no scan per frame).
    let mut commands: HashMap<&str, &MotorCommand> = HashMap::new();
    for c in &batch.commands {
        commands.entry(c.robot.as_str()).or_insert(c);
    }
    let mut refused: HashMap<&str, &Refused> = HashMap::new();
    for r in &batch.refused {
        refused.entry(r.robot.as_str()).or_insert(r);
    }
    frames
        .iter()
        .map(|f| {
            let verdict = match commands.get(f.robot.as_str()) {
                Some(c) if c.epoch < f.epoch => Verdict::Stale(format!(
                    "a command under epoch {} of robot {}, whose lease is epoch {} now",
                    c.epoch, f.robot, f.epoch
                )),
                Some(c) if c.epoch != f.epoch => Verdict::Reject(format!(
                    "a command under epoch {}, but robot {}'s lease is epoch {}",
                    c.epoch, f.robot, f.epoch
                )),
                Some(c) => match swarmstep_proto::decode::check_motor_reply(f, c) {
                    Ok(()) => Verdict::Command((*c).clone()),
                    Err(e) => Verdict::Reject(format!("motor command refused: {e}")),
                },
                None => match refused.get(f.robot.as_str()) {
                    Some(r) if r.epoch < f.epoch => Verdict::Stale(format!(
                        "a refusal under epoch {}: {}",
                        r.epoch, r.message
                    )),
                    Some(r) => Verdict::Reject(format!("the brain refused the frame: {}", r.message)),
                    None => {
                        let others: Vec<&str> = batch
                            .commands
                            .iter()
                            .map(|c| c.robot.as_str())
                            .filter(|r| !frames.iter().any(|f| f.robot == *r))
                            .collect();
                        Verdict::Reject(if others.is_empty() {
                            format!(
                                "the reply has no command for robot {} (answer every frame of the query)",
                                f.robot
                            )
                        } else {
                            format!(
                                "the reply has no command for robot {}, but commands for {others:?}, which the query did not ask for",
                                f.robot
                            )
                        })
                    }
                },
            };
            (f.robot.clone(), verdict)
        })
        .collect()
}

/// A lease query in flight.
pub struct LeaseCheck {
    pub brain: String,
    pub query: LeaseQuery,
    replies: Replies,
    /// Answers that were not the brain's own (unsigned, another key, `reply_err`) so far.
    pub foreign: u64,
    /// Why the check has not passed, in words.
    pub why: Option<String>,
}

/// Where a lease query stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LeaseState {
    Pending,
    /// The brain answered: it serves exactly these robots.
    Passed(Vec<String>),
    /// Over without a good answer.
    Failed,
}

/// A remote robot's state as the stand-in in the `Experiment` needs it: who holds it now, and
/// the digest recorded when the session last stopped.
#[derive(Debug, Default)]
pub struct RobotCell {
    /// The attached brain that holds the robot.
    pub holder: Option<Holder>,
    /// The robot's digest at a tick the session stopped at.
    pub recorded: Option<(u64, String)>,
}

/// The brain that holds a robot, under which epoch, since which tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    pub brain: String,
    pub epoch: u64,
    /// The session's tick when the lease began (a brain that has processed no frame since
    /// reports no tick in its digest).
    pub since: u64,
}

/// The tick a digest of a brain holding since `since` must carry when the session stands at
/// `tick`: the last tick, or none if no frame was processed since the lease began.
pub fn expected_digest_tick(since: u64, tick: u64) -> Option<u64> {
    (tick > since).then(|| tick - 1)
}

/// Check `d`, a digest of `robot` under `epoch`: a SHA-256 in lowercase hex for tick
/// `expected`.
pub fn check_digest(
    d: &StateDigest,
    robot: &str,
    epoch: u64,
    expected: Option<u64>,
) -> Result<String, String> {
    if d.epoch != epoch {
        return Err(format!(
            "the digest of {robot} is under epoch {}, its lease is epoch {epoch}",
            d.epoch
        ));
    }
    if d.tick != expected {
        let tick = |t: Option<u64>| t.map_or("none".to_string(), |t| t.to_string());
        return Err(format!(
            "the digest of {robot} is for tick {}, but the session stands after tick {} (a digest is of the state after the session's last tick; none before the brain's first frame)",
            tick(d.tick),
            tick(expected)
        ));
    }
    if d.digest.len() != 64
        || !d
            .digest
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return Err(format!(
            "the digest of {robot} is not a SHA-256 as 64 lowercase hex digits: {:?}",
            d.digest
        ));
    }
    Ok(d.digest.clone())
}

/// A session's declarations on the server's Zenoh session; dropped with the session's thread.
pub struct Link {
    session: zenoh::Session,
    id: String,
    key: Arc<str>,
    _claim: zenoh::query::Queryable<()>,
    _old_setup: zenoh::query::Queryable<()>,
    _alive: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Link {
    /// Declare the claim queryable and session token of session `id` (attach key `key`), and
    /// watch its brains' liveliness into `events`.
    pub fn declare(
        session: &zenoh::Session,
        id: &str,
        key: &str,
        events: mpsc::Sender<LinkEvent>,
    ) -> Result<Link, RemoteError> {
        let claims = events.clone();
        let claim = session
            .declare_queryable(keys::claim_key(id))
            .callback(move |query| {
                let _ = claims.send(LinkEvent::Claim(query));
            })
            .wait()
            .map_err(zerr)?;
        let old_setup = session
            .declare_queryable(keys::old_setup_keys(id))
            .callback(|query| {
                let why = format!(
                    "this server speaks protocol version {PROTOCOL_VERSION}: brains claim robots on swarmstep/<session>/claim (docs/PROTOCOL.md); upgrade the brain"
                );
                if let Err(e) = query.reply_err(why).wait() {
                    tracing::warn!("version reply on {}: {e}", query.key_expr());
                }
            })
            .wait()
            .map_err(zerr)?;
        let alive = session
            .liveliness()
            .declare_token(keys::session_alive_key(id))
            .wait()
            .map_err(zerr)?;
        let watch = session
            .liveliness()
            .declare_subscriber(format!("{}/brain/*/alive", keys::session_prefix(id)))
            .history(true)
            .callback(move |sample| {
                if let Some(brain) = keys::brain_of_key(sample.key_expr().as_str()) {
                    let _ = events.send(LinkEvent::Liveliness {
                        brain: brain.to_string(),
                        alive: sample.kind() == SampleKind::Put,
                    });
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(Link {
            session: session.clone(),
            id: id.to_string(),
            key: Arc::from(key),
            _claim: claim,
            _old_setup: old_setup,
            _alive: alive,
            _watch: watch,
        })
    }

    /// The session's id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Read a claim query: its version, brain id, signature and shape.
    pub fn read_claim(&self, query: &Query) -> ClaimRead {
        let body = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let value: serde_json::Value = match serde_json::from_slice(&body) {
            Ok(v) => v,
            Err(e) => {
                return ClaimRead::Error {
                    robots: Vec::new(),
                    why: format!("unparseable claim: {e}"),
                };
            }
        };
        let robots: Vec<String> = value["robots"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|r| r.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default();
        match value["protocol_version"].as_u64() {
            Some(v) if v == u64::from(PROTOCOL_VERSION) => {}
            v => {
                return ClaimRead::Error {
                    robots: Vec::new(),
                    why: format!(
                        "the brain speaks protocol version {}, the server {PROTOCOL_VERSION} (docs/PROTOCOL.md)",
                        v.map_or("(none)".to_string(), |v| v.to_string())
                    ),
                };
            }
        }
        let brain = value["brain"].as_str().unwrap_or_default().to_string();
        if !keys::is_brain_id(&brain) {
            return ClaimRead::Error {
                robots: Vec::new(),
                why: format!("brain: {brain:?} is not a brain id (32 lowercase hex digits)"),
            };
        }
        let sig = signature_of(query.attachment());
        if let Err(e) = attach::verify(
            &self.key,
            Kind::Claim,
            &self.id,
            &brain,
            &body,
            sig.as_deref(),
        ) {
            return ClaimRead::Error {
                robots,
                why: wrong_key_message(&self.id, &brain, "the claim", e),
            };
        }
        let refused = |message: String| ClaimRead::Refused {
            brain: brain.clone(),
            refusal: Refusal {
                code: "bad_claim".into(),
                message,
            },
        };
        match swarmstep_proto::decode::claim(&body) {
            Ok(c) if c.session != self.id => refused(format!(
                "session: the claim names session {:?} on the key of session {:?}",
                c.session, self.id
            )),
            Ok(c) => ClaimRead::Claim(c),
            Err(e) => refused(format!("the claim is refused: {e}")),
        }
    }

    /// Answer a claim: a signed reply (setups, or a refusal), or an error reply.
    pub fn answer_claim(&self, query: &Query, answer: Result<ClaimReply, String>) {
        let sent = match answer {
            Ok(reply) => match serde_json::to_string(&reply) {
                Ok(text) => {
                    let sig = attach::sign(
                        &self.key,
                        Kind::ClaimReply,
                        &self.id,
                        &reply.brain,
                        text.as_bytes(),
                    );
                    query
                        .reply(query.key_expr().clone(), text)
                        .attachment(sig)
                        .wait()
                }
                Err(e) => query.reply_err(e.to_string()).wait(),
            },
            Err(why) => query.reply_err(why).wait(),
        };
        if let Err(e) = sent {
            tracing::warn!(session = %self.id, "claim reply: {e}");
        }
    }

    /// Send `brain` a lease query with `leases` (non-blocking: poll it with
    /// [`Link::poll_lease`]). With a setup in any lease, the brain has [`REBUILD_TIMEOUT`].
    pub fn lease(
        &self,
        brain: &str,
        reason: &str,
        leases: Vec<swarmstep_proto::remote::Lease>,
    ) -> Result<LeaseCheck, RemoteError> {
        let timeout = if leases.iter().any(|l| l.setup.is_some()) {
            REBUILD_TIMEOUT
        } else {
            LEASE_TIMEOUT
        };
        let query = LeaseQuery {
            protocol_version: PROTOCOL_VERSION,
            session: self.id.clone(),
            brain: brain.to_string(),
            challenge: new_attach_key()?,
            reason: reason.to_string(),
            leases,
        };
        let text = serde_json::to_string(&query).map_err(zerr)?;
        let sig = attach::sign(&self.key, Kind::Lease, &self.id, brain, text.as_bytes());
        let (callback, replies) = replies();
        self.session
            .get(keys::lease_key(&self.id, brain))
            .payload(text)
            .attachment(sig)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .callback(callback)
            .wait()
            .map_err(zerr)?;
        Ok(LeaseCheck {
            brain: brain.to_string(),
            query,
            replies,
            foreign: 0,
            why: None,
        })
    }

    /// Take in the answers to `check` that are in, without waiting.
    pub fn poll_lease(&self, check: &mut LeaseCheck) -> LeaseState {
        loop {
            let reply = match check.replies.try_recv() {
                Ok(r) => r,
                Err(mpsc::TryRecvError::Empty) => return LeaseState::Pending,
                Err(mpsc::TryRecvError::Disconnected) => {
                    check.why.get_or_insert_with(|| {
                        format!(
                            "the token of brain {} is there, but nothing answered its lease query",
                            check.brain
                        )
                    });
                    return LeaseState::Failed;
                }
            };
            let sample = match reply.result() {
                Ok(s) => s,
                Err(e) => {
                    // An error reply is nobody's in particular: a brain refuses a query it
                    // cannot verify (it holds another key), and so may any peer.
                    check.foreign += 1;
                    check.why = Some(format!(
                        "the lease query of brain {} got an error reply: {} (a brain that holds another attach key answers so)",
                        check.brain,
                        e.payload().try_to_string().unwrap_or_default()
                    ));
                    continue;
                }
            };
            let bytes = sample.payload().to_bytes();
            let sig = signature_of(sample.attachment());
            if let Err(e) = attach::verify(
                &self.key,
                Kind::LeaseReply,
                &self.id,
                &check.brain,
                &bytes,
                sig.as_deref(),
            ) {
                check.foreign += 1;
                check.why = Some(wrong_key_message(
                    &self.id,
                    &check.brain,
                    "an answer to a lease query",
                    e,
                ));
                continue;
            }
            match swarmstep_proto::decode::json::<LeaseAnswer>(&bytes) {
                Ok(a)
                    if a.answer == check.query.challenge
                        && a.brain == check.brain
                        && a.session == self.id
                        && a.protocol_version == PROTOCOL_VERSION =>
                {
                    let mut asked: Vec<&str> = check
                        .query
                        .leases
                        .iter()
                        .map(|l| l.robot.as_str())
                        .collect();
                    let mut got: Vec<&str> = a.robots.iter().map(String::as_str).collect();
                    asked.sort_unstable();
                    got.sort_unstable();
                    if asked == got {
                        return LeaseState::Passed(a.robots);
                    }
                    check.why = Some(format!(
                        "brain {} answered its lease query serving {:?}, but it holds {:?}",
                        check.brain, got, asked
                    ));
                    return LeaseState::Failed;
                }
                Ok(a) => {
                    check.why = Some(format!(
                        "the answer to the lease query of brain {} does not match it (brain {:?}, session {:?}, protocol version {})",
                        check.brain, a.brain, a.session, a.protocol_version
                    ));
                }
                Err(e) => {
                    check.why = Some(format!(
                        "unparseable answer to the lease query of brain {}: {e}",
                        check.brain
                    ));
                }
            }
        }
    }

    /// Send every brain its batch at once (signed); [`InFlight::wait`] collects the answers
    /// (each within `deadline`): the first signed reply for the right session, brain and tick
    /// is the brain's.
    pub fn send(&self, tick: u64, batches: &[Batch<'_>], deadline: Duration) -> InFlight {
        let poll = poll_budget(batches.len());
        let queries = batches
            .iter()
            .map(|b| {
                let start = Instant::now();
                let handler = encode_batch(&self.id, tick, b).and_then(|body| {
                    let sig = attach::sign(&self.key, Kind::Frame, &self.id, b.brain, &body);
                    let (callback, replies) = replies();
                    self.session
                        .get(keys::tick_key(&self.id, b.brain))
                        .payload(body)
                        .attachment(sig)
                        // Every queryable on the key gets the frames and a peer without the key
                        // cannot crowd out the brain's answer: each reply is judged on its own.
                        .target(QueryTarget::All)
                        .consolidation(ConsolidationMode::None)
                        .timeout(deadline)
                        .callback(callback)
                        .wait()
                        .map_err(zerr)
                        .map(|()| replies)
                });
                let (replies, outcome) = match handler {
                    Ok(r) => (Some(r), None),
                    Err(e) => (None, Some(BatchOutcome::Rejected(e.to_string()))),
                };
                InFlightQuery {
                    brain: b.brain.to_string(),
                    frames: b.frames.iter().map(|f| (*f).clone()).collect(),
                    start,
                    replies,
                    foreign: 0,
                    outcome,
                    rtt: Duration::ZERO,
                }
            })
            .collect();
        InFlight {
            tick,
            deadline,
            poll,
            queries,
        }
    }

    /// Read the replies of `q` until the brain's answer, the query's end, or `until`; `true`
    /// once the query is settled.
    fn collect(
        &self,
        tick: u64,
        q: &mut InFlightQuery,
        deadline: Duration,
        poll: Duration,
        until: Option<Instant>,
    ) -> bool {
        if q.outcome.is_some() {
            return true;
        }
        let Some(replies) = &q.replies else {
            return true;
        };
        let start = q.start;
        let late = || start.elapsed() + Duration::from_millis(1) >= deadline;
        let brain = q.brain.as_str();
        let outcome = loop {
            let reply = match next_reply(replies, poll, until) {
                Next::Reply(r) => r,
                Next::NotYet => return false,
                Next::Ended if late() => break BatchOutcome::Timeout,
                Next::Ended => break BatchOutcome::NoBrain,
            };
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    let sig = signature_of(sample.attachment());
                    if attach::verify(
                        &self.key,
                        Kind::Command,
                        &self.id,
                        brain,
                        &bytes,
                        sig.as_deref(),
                    )
                    .is_err()
                    {
                        q.foreign += 1;
                        continue;
                    }
                    break match swarmstep_proto::decode::command_batch_layout(&bytes) {
                        Ok(b) if b.protocol_version != PROTOCOL_VERSION => {
                            BatchOutcome::Rejected(format!(
                                "the reply speaks protocol version {}, the server {PROTOCOL_VERSION}",
                                b.protocol_version
                            ))
                        }
                        Ok(b) if b.session != self.id || b.brain != brain || b.tick != tick => {
                            BatchOutcome::Rejected(format!(
                                "the reply is for session {:?} brain {:?} tick {}; the query was session {:?} brain {brain:?} tick {tick}",
                                b.session, b.brain, b.tick, self.id
                            ))
                        }
                        Ok(b) => BatchOutcome::Commands(b),
                        Err(e) => BatchOutcome::Rejected(format!("unparseable reply: {e}")),
                    };
                }
                // A brain that does not reply in time (its queryable holds the query) ends in
                // an error reply from zenoh at the deadline.
                Err(_) if late() => {}
                Err(_) => q.foreign += 1,
            }
        };
        q.rtt = start.elapsed();
        q.outcome = Some(outcome);
        q.replies = None;
        true
    }

    /// Ask every brain of `brains` for its digests at once; the first signed, well-formed answer
    /// of each counts.
    pub fn digests(&self, brains: &[&str]) -> Vec<(String, Result<DigestBatch, String>)> {
        let sent: Vec<_> = brains
            .iter()
            .map(|b| (*b, self.ask(b, "what=digest")))
            .collect();
        sent.into_iter()
            .map(|(b, asked)| {
                let answer = asked.and_then(|r| self.answer_of(b, &r)).and_then(|bytes| {
                    let d: DigestBatch = swarmstep_proto::decode::json(&bytes)
                        .map_err(|e| format!("the digests of brain {b} are refused: {e}"))?;
                    if d.protocol_version != PROTOCOL_VERSION || d.session != self.id || d.brain != b
                    {
                        return Err(format!(
                            "the digests of brain {b} are refused: they are for session {:?} brain {:?} (protocol version {})",
                            d.session, d.brain, d.protocol_version
                        ));
                    }
                    Ok(d)
                });
                (b.to_string(), answer)
            })
            .collect()
    }

    /// Send a signed state query to `brain`.
    fn ask(&self, brain: &str, parameters: &str) -> Result<Replies, String> {
        ask(&self.session, &self.key, &self.id, brain, parameters)
    }

    fn answer_of(&self, brain: &str, replies: &Replies) -> Result<Vec<u8>, String> {
        answer_of(&self.key, &self.id, brain, replies)
    }
}

/// The payload of `b`'s tick query for `tick` in the encoding its brain asked for.
fn encode_batch(session: &str, tick: u64, b: &Batch<'_>) -> Result<Vec<u8>, RemoteError> {
    match b.encoding {
        TickEncoding::Json => serde_json::to_vec(&BatchRef {
            protocol_version: PROTOCOL_VERSION,
            session,
            brain: b.brain,
            tick,
            frames: &b.frames,
        })
        .map_err(zerr),
        TickEncoding::Binary => {
            wire::encode_frames(PROTOCOL_VERSION, session, b.brain, tick, &b.frames).map_err(zerr)
        }
    }
}

/// The frames of a tick as sent (borrowed: the frames are not copied into the message).
#[derive(serde::Serialize)]
struct BatchRef<'a> {
    protocol_version: u32,
    session: &'a str,
    brain: &'a str,
    tick: u64,
    frames: &'a [&'a SensorFrame],
}

/// Send a state query with `parameters` (signed) to `brain` of `session`.
fn ask(
    z: &zenoh::Session,
    key: &str,
    session: &str,
    brain: &str,
    parameters: &str,
) -> Result<Replies, String> {
    let sig = attach::sign(key, Kind::State, session, brain, parameters.as_bytes());
    let (callback, replies) = replies();
    z.get(format!("{}?{parameters}", keys::state_key(session, brain)))
        .attachment(sig)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(STATE_TIMEOUT)
        .callback(callback)
        .wait()
        .map_err(|e| e.to_string())?;
    Ok(replies)
}

/// The first reply to a state query signed by `brain` under `key`.
fn answer_of(key: &str, session: &str, brain: &str, replies: &Replies) -> Result<Vec<u8>, String> {
    let mut why = None;
    while let Ok(reply) = replies.recv() {
        match reply.result() {
            Ok(sample) => {
                let bytes = sample.payload().to_bytes();
                let sig = signature_of(sample.attachment());
                match attach::verify(
                    key,
                    Kind::StateReply,
                    session,
                    brain,
                    &bytes,
                    sig.as_deref(),
                ) {
                    Ok(()) => return Ok(bytes.into_owned()),
                    Err(e) => why = Some(wrong_key_message(session, brain, "a state reply", e)),
                }
            }
            Err(e) => {
                why = Some(format!(
                    "an error reply to the state query of brain {brain}: {}",
                    e.payload().try_to_string().unwrap_or_default()
                ))
            }
        }
    }
    Err(why.unwrap_or_else(|| format!("brain {brain} did not answer a state query")))
}

/// The stand-in for a remote brain inside an `Experiment`: it never steps (the hosting layer
/// supplies the commands). Its digest is the one recorded when the session last stopped, if it
/// is for the session's tick; otherwise it and the brain's snapshots are asked of the brain that
/// holds the robot.
pub struct RemoteBrain {
    session: zenoh::Session,
    id: String,
    robot: String,
    key: Arc<str>,
    cell: Arc<Mutex<RobotCell>>,
    tick: Arc<AtomicU64>,
}

impl RemoteBrain {
    /// The stand-in for `robot` of session `id` (attach key `key`); `cell` is kept up to date by
    /// the session's remote host, `tick` is the session's tick.
    pub fn new(
        session: &zenoh::Session,
        id: &str,
        robot: &str,
        key: &str,
        cell: Arc<Mutex<RobotCell>>,
        tick: Arc<AtomicU64>,
    ) -> RemoteBrain {
        RemoteBrain {
            session: session.clone(),
            id: id.to_string(),
            robot: robot.to_string(),
            key: Arc::from(key),
            cell,
            tick,
        }
    }

    fn holder(&self) -> Result<Holder, String> {
        lock(&self.cell).holder.clone().ok_or_else(|| {
            format!(
                "no brain is attached to robot {} (docs/PROTOCOL.md, Attaching)",
                self.robot
            )
        })
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Brain for RemoteBrain {
    fn step(&mut self, frame: &SensorFrame) -> MotorCommand {
        // Never called: remote commands come through the session's link.
        MotorCommand::stopped(frame.tick, &self.robot)
    }

    fn biases(&self) -> Vec<f64> {
        Vec::new()
    }

    fn snapshot(&self, trace_of: Option<&str>) -> BrainSnapshot {
        self.try_snapshot(trace_of).unwrap_or(BrainSnapshot {
            tick: None,
            colours: Vec::new(),
            bias: Vec::new(),
            neurons: Vec::new(),
            synapses: Vec::new(),
        })
    }

    fn hash_state(&self, h: &mut StateHasher) {
        match self.state_digest() {
            Ok(d) => h.str(&d),
            Err(e) => h.str(&e),
        }
    }

    fn state_digest(&self) -> Result<String, String> {
        let tick = self.tick.load(Ordering::Relaxed);
        if let Some((at, d)) = &lock(&self.cell).recorded
            && *at == tick
        {
            return Ok(d.clone());
        }
        let holder = self.holder()?;
        let replies = ask(
            &self.session,
            &self.key,
            &self.id,
            &holder.brain,
            "what=digest",
        )?;
        let bytes = answer_of(&self.key, &self.id, &holder.brain, &replies)?;
        let batch: DigestBatch = swarmstep_proto::decode::json(&bytes)
            .map_err(|e| format!("the digests of brain {} are refused: {e}", holder.brain))?;
        match batch.digests.iter().find(|d| d.robot == self.robot) {
            Some(d) => check_digest(
                d,
                &self.robot,
                holder.epoch,
                expected_digest_tick(holder.since, tick),
            ),
            None => Err(batch
                .refused
                .iter()
                .find(|r| r.robot == self.robot)
                .map_or_else(
                    || format!("brain {} gave no digest of {}", holder.brain, self.robot),
                    |r| {
                        format!(
                            "brain {} refused the digest of {}: {}",
                            holder.brain, self.robot, r.message
                        )
                    },
                )),
        }
    }

    fn try_snapshot(&self, trace_of: Option<&str>) -> Result<BrainSnapshot, String> {
        let holder = self.holder()?;
        let params = match trace_of {
            Some(n) => format!("what=snapshot;robot={};trace={n}", self.robot),
            None => format!("what=snapshot;robot={}", self.robot),
        };
        let replies = ask(&self.session, &self.key, &self.id, &holder.brain, &params)?;
        let bytes = answer_of(&self.key, &self.id, &holder.brain, &replies)?;
        let reply: SnapshotReply = swarmstep_proto::decode::json(&bytes)
            .map_err(|e| format!("brain snapshot from {} refused: {e}", self.robot))?;
        if reply.robot != self.robot || reply.epoch != holder.epoch {
            return Err(format!(
                "the snapshot is robot {:?}'s under epoch {}; asked robot {:?} under epoch {}",
                reply.robot, reply.epoch, self.robot, holder.epoch
            ));
        }
        match (reply.snapshot, reply.refused) {
            (Some(s), _) => swarmstep_proto::decode::check_brain_snapshot(&s)
                .map(|()| s)
                .map_err(|e| format!("brain snapshot from {} refused: {e}", self.robot)),
            (None, Some(why)) => Err(format!(
                "the brain of {} refused a snapshot: {why}",
                self.robot
            )),
            (None, None) => Err(format!(
                "the brain of {} sent neither a snapshot nor a refusal",
                self.robot
            )),
        }
    }
}

/// Setups of the remote robots of a session, by robot: what a claim's reply carries.
pub type Setups = BTreeMap<String, BrainSetup>;
