//! Remote attach over Zenoh (feature `remote`, docs/PROTOCOL.md, version 4): a runner that serves
//! [`Brain`]s to one or more robots of a session from one process — [`handshake`] connects with
//! retry and claims the robots (or takes them over), agreeing the brain's lease key; this module
//! answers lease queries (attach checks, resets, revocations), each tick's batch of frames in one
//! exchange (the robots stepped in parallel), and digest and snapshot queries, every message
//! after the claim signed with the lease key; it rides out a dropped connection or a restarted
//! server, and detaches cleanly.
//!
//! *Why one file* (past 700 lines): the queryables' answers over one shared `Server` state and
//! the loop that rides out a reconnect, each step relying on what the one before set up.

use crate::{Brain, BrainError, SpikingBrain};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{
    self as keys, BrainSetup, CommandBatch, DigestBatch, FrameBatch, LeaseAnswer, LeaseQuery,
    Refused, SnapshotReply, StateDigest, parameter,
};
use swarmstep_proto::wire::{self, TickEncoding};
use swarmstep_proto::{MotorCommand, PROTOCOL_VERSION, SensorFrame};
use zenoh::Wait;

mod handshake;
pub use handshake::{Claimed, claim, client_config, connect};
use handshake::{links, session_alive};

/// How long the session's liveliness token may be gone, while this brain is connected, before
/// the brain takes it that the session has ended (a router restart takes it away for a while).
pub const SESSION_GONE_GRACE: Duration = Duration::from_secs(3);

/// Replies the server may refuse in a row (each said at once, with the server's reason, at
/// level ERROR) before the runner gives up with [`RemoteError::Rejected`]: a brain whose every
/// answer is refused would otherwise hold its session for ever without a word.
pub const MAX_REJECTIONS: u32 = 10;

/// Why a remote brain stopped.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The server refused the claim (`code` is `held`, `not_remote` or `bad_claim`).
    #[error("the claim was refused ({code}): {message}")]
    Refused { code: String, message: String },
    /// The server refused the brain's attach key (the message starts "wrong attach key for
    /// session …"), or another protocol version.
    #[error("{0}")]
    WrongKey(String),
    #[error("the server speaks protocol version {server}, this brain {ours}")]
    Version { server: u32, ours: u32 },
    #[error("building the brain: {0}")]
    Brain(String),
    /// The server refused [`MAX_REJECTIONS`] replies in a row; `message` is its reason for the
    /// last one.
    #[error("the server refused {count} replies of this brain in a row; the last: {message}")]
    Rejected { count: u32, message: String },
}

fn zerr(e: impl std::fmt::Display) -> RemoteError {
    RemoteError::Zenoh(e.to_string())
}

/// Where and as what a brain attaches.
#[derive(Debug, Clone)]
pub struct AttachConfig {
    /// Zenoh endpoints of the server (or of a router), e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    pub session: String,
    /// The robots to serve (ignored with `all`).
    pub robots: Vec<String>,
    /// Serve every remote robot of the session.
    pub all: bool,
    /// Replace the robots' current owners.
    pub take_over: bool,
    /// The session's attach key (`attach_key` in the answer to `POST /v1/sessions`).
    pub key: String,
    /// Pause between two connection or claim attempts.
    pub retry: Duration,
    /// How long the session's token may be missing, while connected, before the brain ends.
    pub session_grace: Duration,
    /// How to ask for the tick queries to be encoded (binary by default: a tick's frames in
    /// about a fifth of the bytes of their JSON, read and written without parsing text).
    pub tick_encoding: TickEncoding,
}

impl AttachConfig {
    /// Serve `robots` of `session` through `connect` with `key`, with the default retry and grace.
    pub fn new(connect: Vec<String>, session: &str, robots: Vec<String>, key: &str) -> Self {
        AttachConfig {
            connect,
            session: session.to_string(),
            robots,
            all: false,
            take_over: false,
            key: key.to_string(),
            retry: Duration::from_millis(200),
            session_grace: SESSION_GONE_GRACE,
            tick_encoding: TickEncoding::Binary,
        }
    }
}

/// Why a run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ended {
    /// The caller's stop future resolved.
    Stopped,
    /// The session's token was gone for the grace period while connected.
    SessionEnded,
    /// Another brain took over every robot this one served.
    TakenOver,
}

/// What a finished run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// This brain's id.
    pub brain: String,
    /// Robot steps taken, over every robot.
    pub ticks: u64,
    /// The last tick each robot processed.
    pub last_tick: BTreeMap<String, Option<u64>>,
    pub ended: Ended,
}

/// A new brain id: 128 bits from the operating system's random source, as 32 hex digits.
pub fn new_brain_id() -> Result<String, RemoteError> {
    use rand_core::TryRngCore;
    let mut bytes = [0u8; 16];
    rand_core::OsRng
        .try_fill_bytes(&mut bytes)
        .map_err(|e| RemoteError::Zenoh(format!("no random source for a brain id: {e}")))?;
    Ok(hex::encode(bytes))
}

/// One robot this process serves.
struct Robot<B> {
    brain: B,
    /// The lease's epoch, once a lease query named it.
    epoch: Option<u64>,
    /// The session's tick when the brain was built.
    built_at: u64,
    last: Option<MotorCommand>,
    ticks: u64,
}

type Make<B> = dyn Fn(&BrainSetup) -> Result<B, String> + Send + Sync;

/// The state behind the queryables: the robots' brains and leases.
struct Server<B> {
    brain_id: String,
    session: String,
    /// The brain's lease key (docs/PROTOCOL.md, "Lease keys"): what signs every message after
    /// the claim.
    key: String,
    make: Arc<Make<B>>,
    robots: BTreeMap<String, Robot<B>>,
    /// Set when a lease query left this brain with no robot.
    released: Option<tokio::sync::mpsc::UnboundedSender<()>>,
    /// Replies the server refused since the last tick it took, and the last tick refused.
    rejections: u32,
    rejected_tick: Option<u64>,
}

impl<B: Brain> Server<B> {
    /// Whether a message from the server is signed with this brain's lease key.
    fn verify(&self, kind: Kind, body: &[u8], sig: Option<&[u8]>) -> Result<(), String> {
        attach::verify(&self.key, kind, &self.session, &self.brain_id, body, sig).map_err(|e| {
            format!(
                "refused: {e}; the query is not signed with the lease key of brain {} in session {} (docs/PROTOCOL.md, \"Lease keys\")",
                self.brain_id, self.session
            )
        })
    }

    fn signed(&self, kind: Kind, value: &impl serde::Serialize) -> Signed {
        let body = serde_json::to_vec(value).map_err(|e| e.to_string())?;
        Ok(self.sign(kind, body))
    }

    fn sign(&self, kind: Kind, body: Vec<u8>) -> (Vec<u8>, String) {
        let sig = attach::sign(&self.key, kind, &self.session, &self.brain_id, &body);
        (body, sig)
    }

    /// The signed reply to a tick query, in the encoding the query came in.
    fn signed_commands(&self, reply: &CommandBatch, encoding: TickEncoding) -> Signed {
        match encoding {
            TickEncoding::Json => self.signed(Kind::Command, reply),
            TickEncoding::Binary => {
                let body = wire::encode_commands(reply).map_err(|e| e.to_string())?;
                Ok(self.sign(Kind::Command, body))
            }
        }
    }

    fn build(&self, setup: &BrainSetup) -> Result<Robot<B>, String> {
        Ok(Robot {
            brain: (self.make)(setup)?,
            epoch: None,
            built_at: setup.tick,
            last: None,
            ticks: 0,
        })
    }

    /// Take a claim's setups: build the brains this process does not have, and keep the ones it
    /// has if they are where the session is (the setup's tick is the one after their last, or
    /// the one they last answered); else build them afresh — except when `resume` (a claim made
    /// again after the session's token came back), where a brain that cannot go on from the
    /// session's tick is an error that says so: starting it afresh would change the run.
    fn take_setups(&mut self, setups: &[BrainSetup], resume: bool) -> Result<(), String> {
        for s in setups {
            let keep = self.robots.get(&s.robot).is_some_and(|r| match &r.last {
                Some(c) => c.tick + 1 == s.tick || c.tick == s.tick,
                None => r.built_at <= s.tick,
            });
            if !keep {
                if let Some(r) = self.robots.get(&s.robot).filter(|_| resume) {
                    return Err(format!(
                        "robot {}: the session came back at tick {}, but this brain has processed tick {:?} and cannot go back; start a new brain process (swarmstep-brain --take-over) to serve it from a fresh brain",
                        s.robot,
                        s.tick,
                        r.last.as_ref().map(|c| c.tick)
                    ));
                }
                if self.robots.contains_key(&s.robot) {
                    tracing::warn!(
                        "robot {}: the session stands at tick {}, this brain elsewhere; it starts afresh",
                        s.robot,
                        s.tick
                    );
                }
                let r = self.build(s)?;
                self.robots.insert(s.robot.clone(), r);
            }
        }
        Ok(())
    }

    /// A signed rejection from the server: say its reasons at once; after [`MAX_REJECTIONS`] in a
    /// row, give up.
    fn rejection(&mut self, payload: &[u8], sig: Option<&[u8]>) -> Result<(), RemoteError> {
        if let Err(e) = self.verify(Kind::Rejection, payload, sig) {
            tracing::debug!("a rejection that is not the server's: {e}");
            return Ok(());
        }
        let r = match swarmstep_proto::decode::rejection(payload) {
            Ok(r) if r.session == self.session && r.brain == self.brain_id => r,
            Ok(r) => {
                tracing::debug!("a rejection for session {} brain {}", r.session, r.brain);
                return Ok(());
            }
            Err(e) => {
                tracing::warn!("a signed rejection this brain cannot read: {e}");
                return Ok(());
            }
        };
        for x in &r.rejected {
            tracing::error!(
                "the server refused the reply of {} for tick {}: {}",
                x.robot,
                r.tick,
                x.message
            );
        }
        self.rejections += 1;
        self.rejected_tick = Some(r.tick);
        if self.rejections >= MAX_REJECTIONS {
            return Err(RemoteError::Rejected {
                count: self.rejections,
                message: r
                    .rejected
                    .last()
                    .map_or_else(|| "(no reason given)".to_string(), |x| x.message.clone()),
            });
        }
        Ok(())
    }

    /// The signed answer to a signed lease query.
    fn lease(&mut self, payload: &[u8], sig: Option<&[u8]>) -> Signed {
        self.verify(Kind::Lease, payload, sig)?;
        let q: LeaseQuery = swarmstep_proto::decode::lease_query(payload)
            .map_err(|e| format!("lease query refused: {e}"))?;
        if q.session != self.session || q.brain != self.brain_id {
            return Err(format!(
                "the lease query is for session {:?} brain {:?}; this brain is {:?} of {:?}",
                q.session, q.brain, self.brain_id, self.session
            ));
        }
        for l in &q.leases {
            if let Some(setup) = &l.setup {
                let r = self.build(setup)?;
                self.robots.insert(l.robot.clone(), r);
            }
            if let Some(r) = self.robots.get_mut(&l.robot) {
                r.epoch = Some(l.epoch);
            }
        }
        let keep: Vec<&str> = q.leases.iter().map(|l| l.robot.as_str()).collect();
        let gone: Vec<String> = self
            .robots
            .keys()
            .filter(|r| !keep.contains(&r.as_str()))
            .cloned()
            .collect();
        for r in &gone {
            tracing::info!(
                "robot {r} was taken over by another brain; this brain no longer serves it"
            );
            self.robots.remove(r);
        }
        let robots: Vec<String> = q
            .leases
            .iter()
            .filter(|l| self.robots.contains_key(&l.robot))
            .map(|l| l.robot.clone())
            .collect();
        if robots.is_empty()
            && let Some(tx) = &self.released
        {
            let _ = tx.send(());
        }
        self.signed(
            Kind::LeaseReply,
            &LeaseAnswer {
                protocol_version: PROTOCOL_VERSION,
                session: self.session.clone(),
                brain: self.brain_id.clone(),
                answer: q.challenge,
                robots,
            },
        )
    }

    /// The signed commands for a signed batch of frames: every robot stepped (in parallel), or
    /// answered from its cache when the frame comes again, or refused with the reason.
    fn tick(&mut self, payload: &[u8], sig: Option<&[u8]>) -> Signed {
        self.verify(Kind::Frame, payload, sig)?;
        let encoding = if wire::is_binary_frames(payload) {
            TickEncoding::Binary
        } else {
            TickEncoding::Json
        };
        let mut reply = CommandBatch {
            protocol_version: PROTOCOL_VERSION,
            session: self.session.clone(),
            brain: self.brain_id.clone(),
            tick: 0,
            commands: Vec::new(),
            refused: Vec::new(),
        };
        let batch: FrameBatch = match swarmstep_proto::decode::frame_batch(payload) {
            Ok(b) => b,
            Err(e) => {
                // Refuse every robot this brain serves: the server counts it against the owner.
                let tick = match encoding {
                    TickEncoding::Json => serde_json::from_slice::<serde_json::Value>(payload)
                        .ok()
                        .and_then(|v| v["tick"].as_u64()),
                    TickEncoding::Binary => wire::frames_tick(payload),
                };
                reply.tick = tick.unwrap_or(0);
                reply.refused = self
                    .robots
                    .iter()
                    .map(|(r, x)| Refused {
                        robot: r.clone(),
                        epoch: x.epoch.unwrap_or(0),
                        tick,
                        message: format!("unparseable frames: {e}"),
                    })
                    .collect();
                return self.signed_commands(&reply, encoding);
            }
        };
        reply.tick = batch.tick;
        if self.rejected_tick.is_some_and(|t| batch.tick > t) {
            // The server went on past the tick it refused: it took a reply since.
            self.rejections = 0;
            self.rejected_tick = None;
        }
        if batch.session != self.session || batch.brain != self.brain_id {
            return Err(format!(
                "the frames are for session {:?} brain {:?}; this brain is {:?} of {:?}",
                batch.session, batch.brain, self.brain_id, self.session
            ));
        }
        let mut todo: Vec<(&mut Robot<B>, &SensorFrame)> = Vec::new();
        let mut refuse = |f: &SensorFrame, message: String| {
            reply.refused.push(Refused {
                robot: f.robot.clone(),
                epoch: f.epoch,
                tick: Some(f.tick),
                message,
            })
        };
        let mut robots: BTreeMap<&String, &mut Robot<B>> = self.robots.iter_mut().collect();
        for f in &batch.frames {
            let Some(r) = robots.remove(&f.robot) else {
                refuse(f, format!("this brain does not serve robot {}", f.robot));
                continue;
            };
            if r.epoch != Some(f.epoch) {
                refuse(
                    f,
                    format!(
                        "the frame is under epoch {}, this brain's lease of {} is {:?}",
                        f.epoch, f.robot, r.epoch
                    ),
                );
                continue;
            }
            match &r.last {
                // The same frame again (the server did not take the reply, or restarted and
                // restored the tick before it): the same command, under the lease it has now.
                Some(last) if last.tick == f.tick => reply.commands.push(MotorCommand {
                    epoch: f.epoch,
                    ..last.clone()
                }),
                Some(last) if last.tick > f.tick => refuse(
                    f,
                    format!(
                        "frame tick {} is before the last processed tick {}",
                        f.tick, last.tick
                    ),
                ),
                _ => todo.push((r, f)),
            }
        }
        let stepped: Vec<MotorCommand> = if todo.len() > 1 {
            todo.into_par_iter().map(|(r, f)| step(r, f)).collect()
        } else {
            todo.into_iter().map(|(r, f)| step(r, f)).collect()
        };
        reply.commands.extend(stepped);
        self.signed_commands(&reply, encoding)
    }

    /// The signed answer to a signed state query.
    fn state(&self, parameters: &str, sig: Option<&[u8]>) -> Signed {
        self.verify(Kind::State, parameters.as_bytes(), sig)?;
        let header = |robot: &str, epoch: u64| SnapshotReply {
            protocol_version: PROTOCOL_VERSION,
            session: self.session.clone(),
            brain: self.brain_id.clone(),
            robot: robot.to_string(),
            epoch,
            snapshot: None,
            refused: None,
        };
        match parameter(parameters, "what") {
            Some("digest") | None => {
                let mut d = DigestBatch {
                    protocol_version: PROTOCOL_VERSION,
                    session: self.session.clone(),
                    brain: self.brain_id.clone(),
                    digests: Vec::new(),
                    refused: Vec::new(),
                };
                for (robot, r) in &self.robots {
                    let Some(epoch) = r.epoch else { continue };
                    match r.brain.state_digest() {
                        Ok(digest) => d.digests.push(StateDigest {
                            robot: robot.clone(),
                            epoch,
                            tick: r.last.as_ref().map(|c| c.tick),
                            digest,
                        }),
                        Err(message) => d.refused.push(Refused {
                            robot: robot.clone(),
                            epoch,
                            tick: None,
                            message,
                        }),
                    }
                }
                self.signed(Kind::StateReply, &d)
            }
            Some("snapshot") => {
                let robot = parameter(parameters, "robot")
                    .ok_or("a snapshot query names its robot: what=snapshot;robot=R")?;
                let Some(r) = self.robots.get(robot) else {
                    let mut h = header(robot, 0);
                    h.refused = Some(format!("this brain does not serve robot {robot}"));
                    return self.signed(Kind::StateReply, &h);
                };
                let mut h = header(robot, r.epoch.unwrap_or(0));
                match r.brain.try_snapshot(parameter(parameters, "trace")) {
                    Ok(s) => h.snapshot = Some(s),
                    Err(e) => h.refused = Some(e),
                }
                self.signed(Kind::StateReply, &h)
            }
            Some(other) => Err(format!(
                "unknown state query what={other}; ask what=digest or what=snapshot;robot=R"
            )),
        }
    }
}

/// Step `r`'s brain on `f`; the command answers the frame's epoch.
fn step<B: Brain>(r: &mut Robot<B>, f: &SensorFrame) -> MotorCommand {
    let mut cmd = r.brain.step(f);
    cmd.epoch = f.epoch;
    r.ticks += 1;
    r.last = Some(cmd.clone());
    cmd
}

/// The session's token is back: claim the robots again (signed with this brain's lease key
/// too), in case the server restarted and no longer knows this brain; a server that does keeps
/// the lease key and the leases. The brains are kept if they stand where the restored session
/// does ([`Server::take_setups`]).
async fn claim_again<B: Brain>(
    z: &zenoh::Session,
    cfg: &AttachConfig,
    server: &Arc<Mutex<Server<B>>>,
) -> Result<(), RemoteError> {
    let (brain_id, held) = {
        let s = lock(server);
        (s.brain_id.clone(), s.key.clone())
    };
    let again = claim(z, cfg, &brain_id, Some(&held)).await?;
    let mut s = lock(server);
    if s.key != again.lease_key {
        tracing::info!(
            "brain {brain_id}: the server no longer knew this brain (it restarted); a new lease key is agreed, and the session goes on at tick {}",
            again.setups.first().map_or(0, |x| x.tick)
        );
    }
    s.key = again.lease_key;
    s.take_setups(&again.setups, true)
        .map_err(RemoteError::Brain)
}

/// A query's payload and attachment (its signature) as bytes.
fn payload_of(q: &zenoh::query::Query) -> Vec<u8> {
    q.payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default()
}

fn signature_of(q: &zenoh::query::Query) -> Option<Vec<u8>> {
    q.attachment().map(|a| a.to_bytes().into_owned())
}

/// An answer to a query (payload, signature), or why there is none.
type Signed = Result<(Vec<u8>, String), String>;

/// A signed answer to a query, or why there is none.
type Answerer<B> = fn(&mut Server<B>, &zenoh::query::Query) -> Signed;

/// Declare a queryable on `key` whose queries are answered inside zenoh's callback, on the
/// thread that received them — no channel and no task switch between the frames and their
/// commands — with `answer`'s signed text, or an error reply saying why not.
async fn answer_queries<B: Brain + 'static>(
    z: &zenoh::Session,
    key: String,
    server: &Arc<Mutex<Server<B>>>,
    what: &'static str,
    answer: Answerer<B>,
) -> Result<zenoh::query::Queryable<()>, RemoteError> {
    let server = server.clone();
    z.declare_queryable(key)
        .callback(move |q| {
            let answer = answer(&mut lock(&server), &q);
            let sent = match answer {
                Ok((text, sig)) => q.reply(q.key_expr().clone(), text).attachment(sig).wait(),
                Err(why) => q.reply_err(why).wait(),
            };
            if let Err(e) = sent {
                tracing::warn!("{what}: {e}");
            }
        })
        .await
        .map_err(zerr)
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The reference brain for `setup` (its parameters, colours and seed).
pub fn reference_brain(setup: &BrainSetup) -> Result<SpikingBrain, BrainError> {
    SpikingBrain::new(&setup.brain, &setup.colours, &setup.robot, setup.seed)
}

/// Serve `make(setup)`'s brains to the robots of `cfg` until `stop` resolves, the session ends,
/// or every robot is taken over. `make` is called once per robot, and again whenever the
/// session is reset.
pub async fn run<B, F>(
    cfg: &AttachConfig,
    make: F,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunReport, RemoteError>
where
    B: Brain + 'static,
    F: Fn(&BrainSetup) -> Result<B, String> + Send + Sync + 'static,
{
    let z = connect(cfg).await?;
    let result = serve(&z, cfg, Arc::new(make), stop).await;
    if let Err(e) = z.close().await {
        tracing::warn!("closing zenoh: {e}");
    }
    result
}

async fn serve<B>(
    z: &zenoh::Session,
    cfg: &AttachConfig,
    make: Arc<Make<B>>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunReport, RemoteError>
where
    B: Brain + 'static,
{
    let brain_id = new_brain_id()?;
    let Claimed { setups, lease_key } = claim(z, cfg, &brain_id, None).await?;
    let (released_tx, mut released) = tokio::sync::mpsc::unbounded_channel();
    let server = Arc::new(Mutex::new(Server {
        brain_id: brain_id.clone(),
        session: cfg.session.clone(),
        key: lease_key,
        make,
        robots: BTreeMap::new(),
        released: Some(released_tx),
        rejections: 0,
        rejected_tick: None,
    }));
    lock(&server)
        .take_setups(&setups, false)
        .map_err(RemoteError::Brain)?;
    let session = &cfg.session;
    let ticks = answer_queries(
        z,
        keys::tick_key(session, &brain_id),
        &server,
        "reply",
        |s, q| s.tick(&payload_of(q), signature_of(q).as_deref()),
    )
    .await?;
    let state = answer_queries(
        z,
        keys::state_key(session, &brain_id),
        &server,
        "state reply",
        |s, q| s.state(q.parameters().as_str(), signature_of(q).as_deref()),
    )
    .await?;
    let lease = answer_queries(
        z,
        keys::lease_key(session, &brain_id),
        &server,
        "lease reply",
        |s, q| s.lease(&payload_of(q), signature_of(q).as_deref()),
    )
    .await?;
    let watch_session = z
        .liveliness()
        .declare_subscriber(keys::session_alive_key(&cfg.session))
        .await
        .map_err(zerr)?;
    let rejections = z
        .declare_subscriber(keys::rejected_key(session, &brain_id))
        .await
        .map_err(zerr)?;
    // Declared last: once the server sees it, it sends the lease query.
    let token = z
        .liveliness()
        .declare_token(keys::alive_key(&cfg.session, &brain_id))
        .await
        .map_err(zerr)?;
    tracing::info!(
        "brain {brain_id} claimed {:?} of session {} at tick {}",
        setups.iter().map(|s| &s.robot).collect::<Vec<_>>(),
        cfg.session,
        setups.first().map_or(0, |s| s.tick)
    );
    tokio::pin!(stop);
    // The session's token went away: since when it has been missing while connected.
    let mut gone = false;
    let mut missing_since: Option<Instant> = None;
    let mut watch = tokio::time::interval(Duration::from_millis(250));
    // Who this client is connected to: a change (the link dropped, or came back to a restarted
    // server) is looked into even when no sample of the session's token says so — a server
    // killed with `kill -9` and started again within zenoh's reconnection may leave no trace in
    // the token's samples.
    let mut linked = links(z).await;
    let ended = loop {
        tokio::select! {
            s = watch_session.recv_async() => {
                match s {
                    // Gone: the session ended, or only the connection to it dropped (a router
                    // in between, or the server, restarted). The watch below tells which.
                    Ok(s) if s.kind() == zenoh::sample::SampleKind::Delete => {
                        gone = true;
                        missing_since = None;
                    }
                    Ok(_) => {
                        if gone {
                            gone = false;
                            missing_since = None;
                            claim_again(z, cfg, &server).await?;
                        }
                    }
                    Err(_) => break Ended::SessionEnded,
                }
            }
            r = rejections.recv_async() => {
                if let Ok(r) = r {
                    let payload = r.payload().to_bytes();
                    let sig = r.attachment().map(|a| a.to_bytes().into_owned());
                    lock(&server).rejection(&payload, sig.as_deref())?;
                }
            }
            _ = released.recv() => break Ended::TakenOver,
            _ = watch.tick() => {
                let now = links(z).await;
                if now != linked {
                    tracing::debug!("connected to {now:?} (was {linked:?}); looking for session {}", cfg.session);
                    linked = now;
                    if !gone {
                        gone = true;
                        missing_since = None;
                    }
                }
                if !gone {
                    continue;
                }
                if linked.is_empty() {
                    missing_since = None;
                } else if session_alive(z, &cfg.session).await {
                    // Back, seen by asking: a server that restarted may have declared the
                    // session's token before this client's subscriber reached it, and then no
                    // sample of it ever comes.
                    gone = false;
                    missing_since = None;
                    claim_again(z, cfg, &server).await?;
                } else if missing_since.get_or_insert_with(Instant::now).elapsed() >= cfg.session_grace {
                    tracing::info!("session {} ended", cfg.session);
                    break Ended::SessionEnded;
                }
            }
            () = &mut stop => break Ended::Stopped,
        }
    };
    token.undeclare().await.map_err(zerr)?;
    for q in [ticks, state, lease] {
        q.undeclare().await.map_err(zerr)?;
    }
    let server = lock(&server);
    Ok(RunReport {
        brain: brain_id,
        ticks: server.robots.values().map(|r| r.ticks).sum(),
        last_tick: server
            .robots
            .iter()
            .map(|(id, r)| (id.clone(), r.last.as_ref().map(|c| c.tick)))
            .collect(),
        ended,
    })
}
