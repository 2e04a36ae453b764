//! The Zenoh side of the server (docs/PROTOCOL.md): the embedded peer session (listening, and
//! connected to routers), each session's link to its remote brains (setup queryable, liveliness,
//! the attach check, the per-tick query/reply, every message signed with the session's attach
//! key) and the stand-in [`RemoteBrain`] that asks a remote brain for its state.
//!
//! Everything here is called from a session's own thread with zenoh's blocking API (`wait`),
//! never from a tokio worker; zenoh callbacks only push into channels.

use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{self as keys, AttachAnswer, AttachCheck, BrainSetup, SetupRequest};
use swarmstep_proto::{BrainSnapshot, MotorCommand, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::{Brain, StateHasher};
use zenoh::Wait;
use zenoh::query::{ConsolidationMode, QueryTarget, Reply};
use zenoh::sample::SampleKind;

/// Default listen endpoint of `swarmstep serve --zenoh`.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// How long an attach check may take.
const CHECK_TIMEOUT: Duration = Duration::from_secs(2);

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

/// How long to poll for each reply to `frames` frames: [`POLL_BEFORE_SLEEP`] while there are no
/// more frames than cores (polling yields to any runnable thread); nothing with more, where the
/// brains answering them on this machine would queue for the cores.
fn poll_budget(frames: usize) -> Duration {
    // Asked once: reading the CPU affinity is a system call, and this runs every tick.
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    let cores = *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if frames <= cores {
        POLL_BEFORE_SLEEP
    } else {
        Duration::ZERO
    }
}

/// The next reply of a query, `None` once zenoh has ended it. Polls (yielding the core to any
/// other runnable thread) for up to `poll`, then blocks.
fn next_reply(replies: &Replies, poll: Duration) -> Option<Reply> {
    let since = Instant::now();
    loop {
        match replies.try_recv() {
            Ok(r) => return Some(r),
            Err(mpsc::TryRecvError::Disconnected) => return None,
            Err(mpsc::TryRecvError::Empty) if since.elapsed() < poll => {
                std::thread::yield_now();
            }
            Err(mpsc::TryRecvError::Empty) => return replies.recv().ok(),
        }
    }
}

/// The bytes of a message's attachment (its signature), if it has one.
fn signature_of(attachment: Option<&zenoh::bytes::ZBytes>) -> Option<Vec<u8>> {
    attachment.map(|a| a.to_bytes().into_owned())
}

/// News from a session's link, pushed by zenoh callbacks.
#[derive(Debug, Clone)]
pub enum LinkEvent {
    /// A liveliness token of a robot's brain appeared or went. A token alone does not attach
    /// a brain: the attach check does.
    Liveliness { robot: String, alive: bool },
    /// A setup query without the session's attach key was refused.
    SetupRefused { robot: String, why: String },
}

/// What came back for one robot's frame.
#[derive(Debug)]
pub enum Answer {
    Command(MotorCommand),
    /// No reply within the deadline.
    Timeout,
    /// Nobody serves the robot's tick key.
    NoBrain,
    /// A reply that cannot be applied: why.
    Rejected(String),
    /// Only replies without the session's attach key came back: why.
    WrongKey(String),
}

/// One robot's answer with its round trip.
#[derive(Debug)]
pub struct Exchange {
    pub robot: String,
    pub answer: Answer,
    pub rtt: Duration,
    /// Replies refused for a missing or wrong attach key (counted even when a good one came).
    pub wrong_key: u64,
}

/// An attach check in flight: the server asked a robot's brain to prove it holds the key.
pub struct Check {
    pub robot: String,
    challenge: String,
    replies: Replies,
    /// Answers refused for a missing or wrong attach key so far.
    pub wrong_key: u64,
    /// Why the check has not passed, in words.
    pub why: Option<String>,
}

/// Where an attach check stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CheckState {
    Pending,
    Passed,
    /// Over without a good answer.
    Failed,
}

/// The message naming a wrong or missing attach key, as brains print it.
pub fn wrong_key_message(
    session: &str,
    robot: &str,
    what: &str,
    e: attach::SignatureError,
) -> String {
    format!(
        "wrong attach key for session {session}: {what} for robot {robot} was refused: {e} (give the session's attach_key, from POST /v1/sessions)"
    )
}

/// A session's declarations on the server's Zenoh session; dropped with the session's thread.
pub struct Link {
    session: zenoh::Session,
    id: String,
    key: Arc<str>,
    _setup: zenoh::query::Queryable<()>,
    _alive: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Link {
    /// Declare the setup queryable and session token of session `id` (attach key `key`), and
    /// watch its brains' liveliness into `events`. `setup(robot)` answers a brain's setup query
    /// (None: not remote); a setup query not signed with `key` is refused and reported.
    pub fn declare(
        session: &zenoh::Session,
        id: &str,
        key: &str,
        setup: impl Fn(&str) -> Option<BrainSetup> + Send + Sync + 'static,
        events: mpsc::Sender<LinkEvent>,
    ) -> Result<Link, RemoteError> {
        let prefix = keys::session_prefix(id);
        let key: Arc<str> = Arc::from(key);
        let (setup_key, setup_events, setup_id) = (key.clone(), events.clone(), id.to_string());
        let setup_q = session
            .declare_queryable(format!("{prefix}/*/setup"))
            .callback(move |query| {
                let kexpr = query.key_expr().as_str().to_string();
                let robot = keys::robot_of_key(&kexpr).unwrap_or_default().to_string();
                let answer = setup_answer(&setup_key, &setup_id, &robot, &query, &setup);
                let reply = match answer {
                    Ok((text, sig)) => query
                        .reply(query.key_expr().clone(), text)
                        .attachment(sig)
                        .wait(),
                    Err((why, refused)) => {
                        if refused {
                            let _ = setup_events.send(LinkEvent::SetupRefused {
                                robot: robot.clone(),
                                why: why.clone(),
                            });
                        }
                        query.reply_err(why).wait()
                    }
                };
                if let Err(e) = reply {
                    tracing::warn!("setup reply on {kexpr}: {e}");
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
            .declare_subscriber(format!("{prefix}/*/alive"))
            .history(true)
            .callback(move |sample| {
                if let Some(robot) = keys::robot_of_key(sample.key_expr().as_str()) {
                    let _ = events.send(LinkEvent::Liveliness {
                        robot: robot.to_string(),
                        alive: sample.kind() == SampleKind::Put,
                    });
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(Link {
            session: session.clone(),
            id: id.to_string(),
            key,
            _setup: setup_q,
            _alive: alive,
            _watch: watch,
        })
    }

    /// Ask `robot`'s brain to prove it holds the attach key (non-blocking: poll the answer
    /// with [`Link::poll_check`]).
    pub fn check(&self, robot: &str) -> Result<Check, RemoteError> {
        let challenge = new_attach_key()?;
        let text = serde_json::to_string(&AttachCheck {
            protocol_version: PROTOCOL_VERSION,
            session: self.id.clone(),
            robot: robot.to_string(),
            challenge: challenge.clone(),
        })
        .map_err(zerr)?;
        let sig = attach::sign(&self.key, Kind::Attach, &self.id, robot, text.as_bytes());
        let (callback, replies) = replies();
        self.session
            .get(keys::attach_key(&self.id, robot))
            .payload(text)
            .attachment(sig)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(CHECK_TIMEOUT)
            .callback(callback)
            .wait()
            .map_err(zerr)?;
        Ok(Check {
            robot: robot.to_string(),
            challenge,
            replies,
            wrong_key: 0,
            why: None,
        })
    }

    /// Take in the answers to `check` that are in, without waiting.
    pub fn poll_check(&self, check: &mut Check) -> CheckState {
        loop {
            let reply = match check.replies.try_recv() {
                Ok(r) => r,
                Err(mpsc::TryRecvError::Empty) => return CheckState::Pending,
                Err(mpsc::TryRecvError::Disconnected) => {
                    check.why.get_or_insert_with(|| {
                        format!(
                            "a liveliness token for {} appeared, but nothing answered the attach check",
                            check.robot
                        )
                    });
                    return CheckState::Failed;
                }
            };
            let sample = match reply.result() {
                Ok(s) => s,
                Err(e) => {
                    // A brain refuses a check it cannot verify: it holds another key.
                    check.wrong_key += 1;
                    check.why = Some(format!(
                        "wrong attach key for session {}: the brain of {} refused the attach check: {}",
                        self.id,
                        check.robot,
                        e.payload().try_to_string().unwrap_or_default()
                    ));
                    continue;
                }
            };
            let bytes = sample.payload().to_bytes();
            let sig = signature_of(sample.attachment());
            if let Err(e) = attach::verify(
                &self.key,
                Kind::AttachReply,
                &self.id,
                &check.robot,
                &bytes,
                sig.as_deref(),
            ) {
                check.wrong_key += 1;
                check.why = Some(wrong_key_message(
                    &self.id,
                    &check.robot,
                    "an answer to the attach check",
                    e,
                ));
                continue;
            }
            match serde_json::from_slice::<AttachAnswer>(&bytes) {
                Ok(a)
                    if a.answer == check.challenge
                        && a.robot == check.robot
                        && a.session == self.id
                        && a.protocol_version == PROTOCOL_VERSION =>
                {
                    return CheckState::Passed;
                }
                Ok(a) => {
                    check.why = Some(format!(
                        "the answer to the attach check of {} does not match it (robot {:?}, session {:?}, protocol version {})",
                        check.robot, a.robot, a.session, a.protocol_version
                    ));
                }
                Err(e) => {
                    check.why = Some(format!(
                        "unparseable answer to the attach check of {}: {e}",
                        check.robot
                    ));
                }
            }
        }
    }

    /// Send every frame at once (signed), then collect the answers (each within `deadline`):
    /// the first signed, well-formed command of each robot wins.
    pub fn exchange(&self, frames: &[&SensorFrame], deadline: Duration) -> Vec<Exchange> {
        let poll = poll_budget(frames.len());
        let sent: Vec<_> = frames
            .iter()
            .map(|f| {
                let start = Instant::now();
                let handler = serde_json::to_string(f).map_err(zerr).and_then(|text| {
                    let sig =
                        attach::sign(&self.key, Kind::Frame, &self.id, &f.robot, text.as_bytes());
                    let (callback, replies) = replies();
                    self.session
                        .get(keys::tick_key(&self.id, &f.robot))
                        .payload(text)
                        .attachment(sig)
                        // Every queryable on the key gets the frame and a peer without the key
                        // cannot crowd out the brain's answer: each reply is judged on its own.
                        .target(QueryTarget::All)
                        .consolidation(ConsolidationMode::None)
                        .timeout(deadline)
                        .callback(callback)
                        .wait()
                        .map_err(zerr)
                        .map(|()| replies)
                });
                (f, start, handler)
            })
            .collect();
        sent.into_iter()
            .map(|(f, start, handler)| {
                let mut wrong_key = 0;
                let answer = match handler {
                    Err(e) => Answer::Rejected(e.to_string()),
                    Ok(h) => self.collect(f, &h, start, deadline, poll, &mut wrong_key),
                };
                Exchange {
                    robot: f.robot.clone(),
                    answer,
                    rtt: start.elapsed(),
                    wrong_key,
                }
            })
            .collect()
    }

    /// The answer to `frame` among its replies.
    fn collect(
        &self,
        frame: &SensorFrame,
        replies: &Replies,
        start: Instant,
        deadline: Duration,
        poll: Duration,
        wrong_key: &mut u64,
    ) -> Answer {
        let late = || start.elapsed() + Duration::from_millis(1) >= deadline;
        let mut refused: Option<Answer> = None;
        while let Some(reply) = next_reply(replies, poll) {
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    let sig = signature_of(sample.attachment());
                    if let Err(e) = attach::verify(
                        &self.key,
                        Kind::Command,
                        &self.id,
                        &frame.robot,
                        &bytes,
                        sig.as_deref(),
                    ) {
                        *wrong_key += 1;
                        if !matches!(refused, Some(Answer::Rejected(_))) {
                            refused = Some(Answer::WrongKey(wrong_key_message(
                                &self.id,
                                &frame.robot,
                                "a command",
                                e,
                            )));
                        }
                        continue;
                    }
                    match check(frame, &bytes) {
                        Answer::Command(c) => return Answer::Command(c),
                        other => refused = Some(other),
                    }
                }
                // A brain that does not reply in time (its queryable holds the query) ends in
                // an error reply from zenoh at the deadline.
                Err(_) if late() => {}
                Err(e) => {
                    refused = Some(Answer::Rejected(format!(
                        "the brain refused the frame: {}",
                        e.payload().try_to_string().unwrap_or_default()
                    )))
                }
            }
        }
        match refused {
            Some(r) => r,
            None if late() => Answer::Timeout,
            None => Answer::NoBrain,
        }
    }
}

/// The answer to a setup query: the signed setup, or why not (and whether for want of the key).
fn setup_answer(
    key: &str,
    id: &str,
    robot: &str,
    query: &zenoh::query::Query,
    setup: &dyn Fn(&str) -> Option<BrainSetup>,
) -> Result<(String, String), (String, bool)> {
    let Some(mut s) = setup(robot) else {
        return Err((
            format!(
                "{}: this session has no robot of that name with a remote brain",
                query.key_expr()
            ),
            false,
        ));
    };
    let body = query
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let sig = signature_of(query.attachment());
    attach::verify(key, Kind::Setup, id, robot, &body, sig.as_deref())
        .map_err(|e| (wrong_key_message(id, robot, "the setup query", e), true))?;
    let req: SetupRequest = serde_json::from_slice(&body)
        .map_err(|e| (format!("unparseable setup query: {e}"), false))?;
    if req.protocol_version != PROTOCOL_VERSION {
        return Err((
            format!(
                "the brain speaks protocol version {}, the server {PROTOCOL_VERSION}",
                req.protocol_version
            ),
            false,
        ));
    }
    if req.session != id || req.robot != robot {
        return Err((
            format!(
                "the setup query names session {:?} robot {:?} on the key of session {id:?} robot {robot:?}",
                req.session, req.robot
            ),
            false,
        ));
    }
    s.protocol_version = PROTOCOL_VERSION;
    let text = serde_json::to_string(&s).map_err(|e| (e.to_string(), false))?;
    let sig = attach::sign(key, Kind::SetupReply, id, robot, text.as_bytes());
    Ok((text, sig))
}

/// Parse and check a reply to `frame` (`swarmstep_proto::decode::motor_reply`): only a command
/// for the same tick, robot and protocol version, with finite wheels and, if it has biases, one
/// finite bias per colour, is applied.
pub fn check(frame: &SensorFrame, bytes: &[u8]) -> Answer {
    match swarmstep_proto::decode::motor_reply(frame, bytes) {
        Ok(cmd) => Answer::Command(cmd),
        Err(e) => Answer::Rejected(format!("motor command refused: {e}")),
    }
}

/// The stand-in for a remote brain inside an `Experiment`: it never steps (the hosting layer
/// supplies the commands); state questions go to the brain over Zenoh.
pub struct RemoteBrain {
    session: zenoh::Session,
    id: String,
    state_key: String,
    robot: String,
    key: Arc<str>,
}

impl RemoteBrain {
    /// The stand-in for `robot` of session `id`, whose attach key is `key`.
    pub fn new(session: &zenoh::Session, id: &str, robot: &str, key: &str) -> RemoteBrain {
        RemoteBrain {
            session: session.clone(),
            id: id.to_string(),
            state_key: keys::state_key(id, robot),
            robot: robot.to_string(),
            key: Arc::from(key),
        }
    }

    /// A signed state query; the first signed reply is the answer.
    fn ask(&self, parameters: &str) -> Result<Vec<u8>, String> {
        let sig = attach::sign(
            &self.key,
            Kind::State,
            &self.id,
            &self.robot,
            parameters.as_bytes(),
        );
        let (callback, replies) = replies();
        self.session
            .get(format!("{}?{parameters}", self.state_key))
            .attachment(sig)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(STATE_TIMEOUT)
            .callback(callback)
            .wait()
            .map_err(|e| e.to_string())?;
        let mut why = None;
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    let sig = signature_of(sample.attachment());
                    match attach::verify(
                        &self.key,
                        Kind::StateReply,
                        &self.id,
                        &self.robot,
                        &bytes,
                        sig.as_deref(),
                    ) {
                        Ok(()) => return Ok(bytes.into_owned()),
                        Err(e) => {
                            why = Some(wrong_key_message(&self.id, &self.robot, "a state reply", e))
                        }
                    }
                }
                Err(e) => {
                    why = Some(format!(
                        "the remote brain of {} refused: {}",
                        self.robot,
                        e.payload().try_to_string().unwrap_or_default()
                    ))
                }
            }
        }
        Err(why.unwrap_or_else(|| {
            format!(
                "the remote brain of robot {} did not answer a state query (is it attached?)",
                self.robot
            )
        }))
    }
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
        let bytes = self.ask("what=digest")?;
        swarmstep_proto::decode::state_digest(&self.robot, &bytes)
            .map(|d| d.digest)
            .map_err(|e| format!("state digest from {} refused: {e}", self.robot))
    }

    fn try_snapshot(&self, trace_of: Option<&str>) -> Result<BrainSnapshot, String> {
        let params = match trace_of {
            Some(n) => format!("what=snapshot;trace={n}"),
            None => "what=snapshot".into(),
        };
        let bytes = self.ask(&params)?;
        swarmstep_proto::decode::brain_snapshot(&bytes)
            .map_err(|e| format!("brain snapshot from {} refused: {e}", self.robot))
    }
}
