//! A session's [`Link`] to its brains: the claim queryable and its answers, liveliness of brain
//! processes, lease queries, the tick's batched queries of frames and the collection of their
//! answers, and the digest queries of a stop boundary. It keeps each brain's lease key
//! (docs/PROTOCOL.md, "Lease keys"): claims are signed with the attach key, everything after
//! them with the brain's lease key.

use super::judge::{self, LeaseVerdict};
use super::peer::{new_attach_key, zerr};
use super::{
    RemoteError, Replies, replies, signature_of, state, wrong_key_message, wrong_lease_key_message,
};
use std::collections::BTreeMap;
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::lease;
use swarmstep_proto::remote::{
    self as keys, BrainSetup, Claim, ClaimReply, CommandBatch, DigestBatch, LeaseQuery, Refusal,
    Refused, Rejection,
};
use swarmstep_proto::wire::{self, TickEncoding};
use swarmstep_proto::{PROTOCOL_VERSION, SensorFrame};
use zenoh::Wait;
use zenoh::query::{ConsolidationMode, Query, QueryTarget, Reply};
use zenoh::sample::SampleKind;

/// How long a brain may take to answer a lease query that only checks it.
const LEASE_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a brain may take to answer a lease query that asks it to build brains afresh
/// (after a reset: a simulator may take seconds to build a network).
pub const REBUILD_TIMEOUT: Duration = Duration::from_secs(30);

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
    /// Signed with the session's key and well-formed; what to do with the brain's lease key.
    Claim(Claim, KeyPlan),
    /// Signed with the session's key, but it breaks a rule: answered with a signed refusal.
    Refused { brain: String, refusal: Refusal },
    /// Not signed with the session's key, or not a claim of this protocol version: answered
    /// with an error reply (the brain may not hold the key to check a signed one). `robots` are
    /// the robots it names, whose `foreign` counters it counts against.
    Error { robots: Vec<String>, why: String },
}

/// What an accepted claim does to its brain's lease key (docs/PROTOCOL.md, "Lease keys").
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyPlan {
    /// The brain has none in this server's run: agree one with the claim's `key_share`.
    New,
    /// The claim is also signed with the brain's lease key: it stays (the reply has no share).
    Keep,
    /// The very claim that agreed the key, sent again (its reply was lost): the same server
    /// share answers it.
    Repeat(String),
}

/// A brain's lease key, the claim that agreed it and the server's share of the agreement.
#[derive(Debug, Clone)]
pub struct LeaseKey {
    pub key: Arc<str>,
    /// The claim as it was accepted: only the very same claim, sent again, is answered with
    /// the same share.
    pub claim: Claim,
    pub server_share: String,
}

/// Agree a lease key for `claim` under `attach_key`: the server's fresh share (from the
/// operating system's random source) and the key, or why not.
pub fn agree(attach_key: &str, claim: &Claim) -> Result<LeaseKey, String> {
    let mut secret = zeroize::Zeroizing::new([0u8; 32]);
    {
        use rand_core::TryRngCore;
        rand_core::OsRng
            .try_fill_bytes(secret.as_mut())
            .map_err(|e| format!("no random source for a key share: {e}"))?;
    }
    let share = lease::KeyShare::from_secret(*secret);
    let server_share = share.public().to_string();
    let key = share
        .agree(
            &claim.key_share,
            attach_key,
            &claim.session,
            &claim.brain,
            &claim.key_share,
            &server_share,
        )
        .map_err(|e| e.to_string())?;
    Ok(LeaseKey {
        key: Arc::from(key),
        claim: claim.clone(),
        server_share,
    })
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

/// A session's declarations on the server's Zenoh session; dropped with the session's thread.
pub struct Link {
    session: zenoh::Session,
    id: String,
    key: Arc<str>,
    /// Each brain's lease key, from its first accepted claim in this server's run.
    lease_keys: BTreeMap<String, LeaseKey>,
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
            lease_keys: BTreeMap::new(),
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
        let attachment = signature_of(query.attachment());
        let (sig, lease_sig) = lease::claim_signatures(attachment.as_deref());
        if let Err(e) = attach::verify(&self.key, Kind::Claim, &self.id, &brain, &body, sig) {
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
        let c = match swarmstep_proto::decode::claim(&body) {
            Ok(c) if c.session != self.id => {
                return refused(format!(
                    "session: the claim names session {:?} on the key of session {:?}",
                    c.session, self.id
                ));
            }
            Ok(c) => c,
            Err(e) => return refused(format!("the claim is refused: {e}")),
        };
        let Some(known) = self.lease_keys.get(&brain) else {
            return ClaimRead::Claim(c, KeyPlan::New);
        };
        if attach::verify(&known.key, Kind::Claim, &self.id, &brain, &body, lease_sig).is_ok() {
            return ClaimRead::Claim(c, KeyPlan::Keep);
        }
        if c == known.claim {
            let share = known.server_share.clone();
            return ClaimRead::Claim(c, KeyPlan::Repeat(share));
        }
        refused(format!(
            "brain {brain} already holds a lease key in session {}: a claim under its id must be signed with that key too (docs/PROTOCOL.md, \"Lease keys\"); a new brain process takes a new brain id",
            self.id
        ))
    }

    /// Keep `key` as brain `brain`'s lease key (its claim was accepted).
    pub fn set_lease_key(&mut self, brain: &str, key: LeaseKey) {
        self.lease_keys.insert(brain.to_string(), key);
    }

    /// Brain `brain`'s lease key, if it has claimed in this server's run.
    pub fn lease_key(&self, brain: &str) -> Option<&Arc<str>> {
        self.lease_keys.get(brain).map(|k| &k.key)
    }

    /// Brain `brain`'s lease key, or the error of a message that cannot be signed without it.
    fn key_of(&self, brain: &str) -> Result<&Arc<str>, RemoteError> {
        self.lease_key(brain).ok_or_else(|| {
            RemoteError::Zenoh(format!(
                "brain {brain} has no lease key in session {}: it has not claimed since this server started",
                self.id
            ))
        })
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
        let sig = attach::sign(
            self.key_of(brain)?,
            Kind::Lease,
            &self.id,
            brain,
            text.as_bytes(),
        );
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
            // No key, no answer: nothing verifies (an empty key is not a key).
            let verdict = match self.lease_key(&check.brain) {
                Some(key) => attach::verify(
                    key,
                    Kind::LeaseReply,
                    &self.id,
                    &check.brain,
                    &bytes,
                    sig.as_deref(),
                ),
                None => Err(attach::SignatureError::Wrong),
            };
            if let Err(e) = verdict {
                check.foreign += 1;
                check.why = Some(wrong_lease_key_message(
                    &self.id,
                    &check.brain,
                    "an answer to a lease query",
                    e,
                ));
                continue;
            }
            match judge::lease_answer(&check.query, &bytes) {
                LeaseVerdict::Passed(robots) => return LeaseState::Passed(robots),
                LeaseVerdict::Failed(why) => {
                    check.why = Some(why);
                    return LeaseState::Failed;
                }
                LeaseVerdict::NotAnAnswer(why) => check.why = Some(why),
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
                    let key = self.key_of(b.brain)?;
                    let sig = attach::sign(key, Kind::Frame, &self.id, b.brain, &body);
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
                    let verdict = self.lease_key(brain).and_then(|key| {
                        judge::tick_reply(key, &self.id, brain, tick, &bytes, sig.as_deref())
                    });
                    match verdict {
                        None => {
                            q.foreign += 1;
                            continue;
                        }
                        Some(Ok(b)) => break BatchOutcome::Commands(b),
                        Some(Err(why)) => break BatchOutcome::Rejected(why),
                    }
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

    /// Ask every brain of `brains` for its digests at once, each query ended by zenoh after
    /// `within`; the first signed answer of each, read through the checked decoder, counts.
    pub fn digests(
        &self,
        brains: &[&str],
        within: Duration,
    ) -> Vec<(String, Result<DigestBatch, String>)> {
        let sent: Vec<_> = brains
            .iter()
            .map(|b| {
                let asked = self
                    .lease_key(b)
                    .cloned()
                    .ok_or_else(|| format!("brain {b} has no lease key in this server's run"))
                    .and_then(|key| {
                        state::ask(&self.session, &key, &self.id, b, "what=digest", within)
                            .map(|r| (key, r))
                    });
                (*b, asked)
            })
            .collect();
        sent.into_iter()
            .map(|(b, asked)| {
                let answer = asked
                    .and_then(|(key, r)| state::answer_of(&key, &self.id, b, &r, within))
                    .and_then(|bytes| state::read_digests(&self.id, b, &bytes));
                (b.to_string(), answer)
            })
            .collect()
    }

    /// Tell `brain` that the server refused its replies of `tick` for `rejected` (each with
    /// why), so that its user hears it at once. A message that cannot be sent is only logged.
    pub fn reject(&self, brain: &str, tick: u64, rejected: Vec<Refused>) {
        let notice = Rejection {
            protocol_version: PROTOCOL_VERSION,
            session: self.id.clone(),
            brain: brain.to_string(),
            tick,
            rejected,
        };
        let sent = serde_json::to_vec(&notice).map_err(zerr).and_then(|body| {
            let sig = attach::sign(self.key_of(brain)?, Kind::Rejection, &self.id, brain, &body);
            self.session
                .put(keys::rejected_key(&self.id, brain), body)
                .attachment(sig)
                .wait()
                .map_err(zerr)
        });
        if let Err(e) = sent {
            tracing::warn!(session = %self.id, "rejection to brain {brain}: {e}");
        }
    }

    /// The session's attach key (it signs claims and their replies only).
    pub fn key(&self) -> &Arc<str> {
        &self.key
    }

    /// The server's Zenoh session.
    pub fn zenoh(&self) -> &zenoh::Session {
        &self.session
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

/// Setups of the remote robots of a session, by robot: what a claim's reply carries.
pub type Setups = BTreeMap<String, BrainSetup>;
