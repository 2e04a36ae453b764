//! Remote attach over Zenoh (feature `remote`, docs/PROTOCOL.md): a runner that serves any
//! [`Brain`] to one robot of a session — connect with retry, fetch the setup, declare liveliness,
//! answer the attach check, each tick's frame and state queries (every message signed with the
//! session's attach key), ride out a dropped connection, detach cleanly.

use crate::{Brain, BrainError, SpikingBrain};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{
    self as keys, AttachAnswer, AttachCheck, BrainSetup, SetupRequest, StateDigest,
};
use swarmstep_proto::{MotorCommand, PROTOCOL_VERSION, SensorFrame};
use zenoh::Wait;
use zenoh::query::{ConsolidationMode, QueryTarget};

/// How long the session's liveliness token may be gone, while this brain is connected, before
/// the brain takes it that the session has ended (a router restart takes it away for a while).
const SESSION_GONE_GRACE: Duration = Duration::from_secs(3);

/// Retry of a dropped connection: first after this many ms, then twice as long each time up to
/// [`RECONNECT_MAX_MS`].
const RECONNECT_INIT_MS: u64 = 200;
const RECONNECT_MAX_MS: u64 = 1000;

/// Why a remote brain stopped.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("setup of robot {robot} refused by the server: {message}")]
    Refused { robot: String, message: String },
    /// The server refused the brain's attach key (the message starts "wrong attach key for
    /// session …").
    #[error("{0}")]
    WrongKey(String),
    #[error("the server speaks protocol version {server}, this brain {ours}")]
    Version { server: u32, ours: u32 },
    #[error("building the brain: {0}")]
    Brain(String),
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
    pub robot: String,
    /// The session's attach key (`attach_key` in the answer to `POST /v1/sessions`).
    pub key: String,
    /// Pause between two connection or setup attempts.
    pub retry: Duration,
}

/// What a finished run did.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    pub ticks: u64,
    pub last_tick: Option<u64>,
}

/// The answer to one frame: the cached command if the frame was seen already (the server
/// resends a frame it got no reply to), else a fresh step.
struct Server<B> {
    brain: B,
    session: String,
    robot: String,
    key: String,
    last: Option<MotorCommand>,
    ticks: u64,
}

impl<B: Brain> Server<B> {
    /// Whether a message from the server is signed with the session's key.
    fn verify(&self, kind: Kind, body: &[u8], sig: Option<&[u8]>) -> Result<(), String> {
        attach::verify(&self.key, kind, &self.session, &self.robot, body, sig).map_err(|e| {
            format!(
                "refused: {e}; this brain holds another attach key for session {}",
                self.session
            )
        })
    }

    fn sign(&self, kind: Kind, body: &str) -> String {
        attach::sign(&self.key, kind, &self.session, &self.robot, body.as_bytes())
    }

    /// The signed command for a signed frame.
    fn tick(&mut self, payload: &[u8], sig: Option<&[u8]>) -> Result<(String, String), String> {
        self.verify(Kind::Frame, payload, sig)?;
        let cmd = self.answer(payload)?;
        let text = serde_json::to_string(&cmd).map_err(|e| e.to_string())?;
        let sig = self.sign(Kind::Command, &text);
        Ok((text, sig))
    }

    /// The signed answer to a signed attach check.
    fn attach(&self, payload: &[u8], sig: Option<&[u8]>) -> Result<(String, String), String> {
        self.verify(Kind::Attach, payload, sig)?;
        let check: AttachCheck = serde_json::from_slice(payload)
            .map_err(|e| format!("unparseable attach check: {e}"))?;
        if check.protocol_version != PROTOCOL_VERSION
            || check.session != self.session
            || check.robot != self.robot
        {
            return Err(format!(
                "the attach check is for session {:?} robot {:?} (protocol version {}); this brain serves {:?} {:?} (version {PROTOCOL_VERSION})",
                check.session, check.robot, check.protocol_version, self.session, self.robot
            ));
        }
        let text = serde_json::to_string(&AttachAnswer {
            protocol_version: PROTOCOL_VERSION,
            session: self.session.clone(),
            robot: self.robot.clone(),
            answer: check.challenge,
        })
        .map_err(|e| e.to_string())?;
        let sig = self.sign(Kind::AttachReply, &text);
        Ok((text, sig))
    }

    /// The signed answer to a signed state query.
    fn signed_state(
        &self,
        parameters: &str,
        sig: Option<&[u8]>,
    ) -> Result<(String, String), String> {
        self.verify(Kind::State, parameters.as_bytes(), sig)?;
        let text = self.state(parameters)?;
        let sig = self.sign(Kind::StateReply, &text);
        Ok((text, sig))
    }

    fn answer(&mut self, payload: &[u8]) -> Result<MotorCommand, String> {
        let frame: SensorFrame = swarmstep_proto::decode::json(payload)
            .map_err(|e| format!("unparseable sensor frame: {e}"))?;
        if frame.protocol_version != PROTOCOL_VERSION {
            return Err(format!(
                "frame has protocol version {}, this brain speaks {PROTOCOL_VERSION}",
                frame.protocol_version
            ));
        }
        swarmstep_proto::decode::check_sensor_frame(&frame)
            .map_err(|e| format!("sensor frame refused: {e}"))?;
        if frame.robot != self.robot {
            return Err(format!(
                "frame is for robot {:?}, this brain serves {:?}",
                frame.robot, self.robot
            ));
        }
        if let Some(last) = &self.last {
            if frame.tick == last.tick {
                return Ok(last.clone());
            }
            if frame.tick < last.tick {
                return Err(format!(
                    "frame tick {} is before the last processed tick {}",
                    frame.tick, last.tick
                ));
            }
        }
        let cmd = self.brain.step(&frame);
        self.ticks += 1;
        self.last = Some(cmd.clone());
        Ok(cmd)
    }

    fn state(&self, parameters: &str) -> Result<String, String> {
        let param = |name: &str| {
            parameters
                .split([';', '&'])
                .filter_map(|kv| kv.split_once('='))
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        };
        let json = |r: serde_json::Result<String>| r.map_err(|e| e.to_string());
        match param("what").as_deref() {
            Some("digest") | None => json(serde_json::to_string(&StateDigest {
                protocol_version: PROTOCOL_VERSION,
                robot: self.robot.clone(),
                tick: self.last.as_ref().map(|c| c.tick),
                digest: self.brain.state_digest()?,
            })),
            Some("snapshot") => {
                let trace = param("trace");
                json(serde_json::to_string(
                    &self.brain.try_snapshot(trace.as_deref())?,
                ))
            }
            Some(other) => Err(format!(
                "unknown state query what={other}; ask what=digest or what=snapshot"
            )),
        }
    }
}

/// A client-mode Zenoh config for `connect`, multicast scouting off. A connection that drops
/// (the server or a router in between restarted) is retried by zenoh itself, every
/// 0.2 s at first and at least every second, until it is back.
pub fn client_config(connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set("mode", "\"client\"".into())?;
    set("connect/endpoints", serde_json::json!(connect).to_string())?;
    set(
        "connect/retry",
        serde_json::json!({
            "period_init_ms": RECONNECT_INIT_MS,
            "period_max_ms": RECONNECT_MAX_MS,
            "period_increase_factor": 2.0,
        })
        .to_string(),
    )?;
    set("scouting/multicast/enabled", "false".into())?;
    Ok(c)
}

/// Open a client session, retrying until something listens.
pub async fn connect(cfg: &AttachConfig) -> Result<zenoh::Session, RemoteError> {
    loop {
        match zenoh::open(client_config(&cfg.connect)?).await {
            Ok(s) => return Ok(s),
            Err(e) => {
                tracing::info!("connecting to {:?}: {e}; retrying", cfg.connect);
                tokio::time::sleep(cfg.retry).await;
            }
        }
    }
}

/// Ask the server for the robot's setup (a signed query; only a signed reply counts), retrying
/// until the session exists.
pub async fn fetch_setup(
    z: &zenoh::Session,
    cfg: &AttachConfig,
) -> Result<BrainSetup, RemoteError> {
    let key = keys::setup_key(&cfg.session, &cfg.robot);
    let request = serde_json::to_string(&SetupRequest {
        protocol_version: PROTOCOL_VERSION,
        session: cfg.session.clone(),
        robot: cfg.robot.clone(),
    })
    .map_err(zerr)?;
    let sig = attach::sign(
        &cfg.key,
        Kind::Setup,
        &cfg.session,
        &cfg.robot,
        request.as_bytes(),
    );
    loop {
        let replies = z
            .get(&key)
            .payload(request.clone())
            .attachment(sig.clone())
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr)?;
        let mut refusal = None;
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    let signed = sample.attachment().map(|a| a.to_bytes().into_owned());
                    if let Err(e) = attach::verify(
                        &cfg.key,
                        Kind::SetupReply,
                        &cfg.session,
                        &cfg.robot,
                        &bytes,
                        signed.as_deref(),
                    ) {
                        tracing::warn!("a setup reply was ignored: {e}");
                        continue;
                    }
                    let setup: BrainSetup = swarmstep_proto::decode::json(&bytes)
                        .map_err(|e| RemoteError::Zenoh(format!("unparseable setup: {e}")))?;
                    if setup.protocol_version != PROTOCOL_VERSION {
                        return Err(RemoteError::Version {
                            server: setup.protocol_version,
                            ours: PROTOCOL_VERSION,
                        });
                    }
                    swarmstep_proto::decode::check_brain_setup(&setup)
                        .map_err(|e| RemoteError::Zenoh(format!("setup refused: {e}")))?;
                    return Ok(setup);
                }
                Err(e) => {
                    let message = e.payload().try_to_string().unwrap_or_default().into_owned();
                    refusal = Some(if message.starts_with("wrong attach key") {
                        RemoteError::WrongKey(message)
                    } else {
                        RemoteError::Refused {
                            robot: cfg.robot.clone(),
                            message,
                        }
                    });
                }
            }
        }
        if let Some(r) = refusal {
            return Err(r);
        }
        tracing::info!("no session {} answers {key} yet; retrying", cfg.session);
        tokio::time::sleep(cfg.retry).await;
    }
}

/// Whether this client has a live connection (to the server's peer or to a router).
async fn connected(z: &zenoh::Session) -> bool {
    let info = z.info();
    info.routers_zid().await.next().is_some() || info.peers_zid().await.next().is_some()
}

/// Whether the session's liveliness token is there now.
async fn session_alive(z: &zenoh::Session, session: &str) -> bool {
    match z
        .liveliness()
        .get(keys::session_alive_key(session))
        .timeout(Duration::from_secs(1))
        .await
    {
        Ok(replies) => {
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    return true;
                }
            }
            false
        }
        Err(_) => false,
    }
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

/// A signed answer (text, signature) to a query, or why there is none.
type Answerer<B> = fn(&mut Server<B>, &zenoh::query::Query) -> Result<(String, String), String>;

/// Declare a queryable on `key` whose queries are answered inside zenoh's callback, on the
/// thread that received them — no channel and no task switch between a frame and its command (a
/// brain step takes tens of µs, and the server has at most one frame in flight per robot) — with
/// `answer`'s signed text, or an error reply saying why not.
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

/// Serve `make(setup)`'s brain to `cfg.robot` until `stop` resolves or the session ends.
pub async fn run<B, F>(
    cfg: &AttachConfig,
    make: F,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunReport, RemoteError>
where
    B: Brain + 'static,
    F: FnOnce(&BrainSetup) -> Result<B, String>,
{
    let z = connect(cfg).await?;
    let result = serve(&z, cfg, make, stop).await;
    if let Err(e) = z.close().await {
        tracing::warn!("closing zenoh: {e}");
    }
    result
}

async fn serve<B, F>(
    z: &zenoh::Session,
    cfg: &AttachConfig,
    make: F,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunReport, RemoteError>
where
    B: Brain + 'static,
    F: FnOnce(&BrainSetup) -> Result<B, String>,
{
    let setup = fetch_setup(z, cfg).await?;
    let brain = make(&setup).map_err(RemoteError::Brain)?;
    let server = Arc::new(Mutex::new(Server {
        brain,
        session: cfg.session.clone(),
        robot: cfg.robot.clone(),
        key: cfg.key.clone(),
        last: None,
        ticks: 0,
    }));
    let (session, robot) = (&cfg.session, &cfg.robot);
    let ticks = answer_queries(
        z,
        keys::tick_key(session, robot),
        &server,
        "reply",
        |s, q| s.tick(&payload_of(q), signature_of(q).as_deref()),
    )
    .await?;
    let state = answer_queries(
        z,
        keys::state_key(session, robot),
        &server,
        "state reply",
        |s, q| s.signed_state(q.parameters().as_str(), signature_of(q).as_deref()),
    )
    .await?;
    let check = answer_queries(
        z,
        keys::attach_key(session, robot),
        &server,
        "attach check reply",
        |s, q| s.attach(&payload_of(q), signature_of(q).as_deref()),
    )
    .await?;
    let ended = z
        .liveliness()
        .declare_subscriber(keys::session_alive_key(&cfg.session))
        .await
        .map_err(zerr)?;
    // Declared last: once the server sees it, the brain answers.
    let token = z
        .liveliness()
        .declare_token(keys::alive_key(&cfg.session, &cfg.robot))
        .await
        .map_err(zerr)?;
    tracing::info!(
        "brain of {} attached to session {} from tick {}",
        cfg.robot,
        cfg.session,
        setup.tick
    );
    tokio::pin!(stop);
    // The session's token went away: since when it has been missing while connected.
    let mut gone = false;
    let mut missing_since: Option<Instant> = None;
    let mut watch = tokio::time::interval(Duration::from_millis(250));
    loop {
        tokio::select! {
            s = ended.recv_async() => {
                match s {
                    // Gone: the session ended, or only the connection to it dropped (a router
                    // in between restarted). The watch below tells which.
                    Ok(s) => {
                        gone = s.kind() == zenoh::sample::SampleKind::Delete;
                        missing_since = None;
                    }
                    Err(_) => break,
                }
            }
            _ = watch.tick(), if gone => {
                if !connected(z).await {
                    missing_since = None;
                } else if session_alive(z, &cfg.session).await {
                    gone = false;
                    missing_since = None;
                } else if missing_since.get_or_insert_with(Instant::now).elapsed() >= SESSION_GONE_GRACE {
                    tracing::info!("session {} ended", cfg.session);
                    break;
                }
            }
            () = &mut stop => break,
        }
    }
    token.undeclare().await.map_err(zerr)?;
    for q in [ticks, state, check] {
        q.undeclare().await.map_err(zerr)?;
    }
    let server = lock(&server);
    Ok(RunReport {
        ticks: server.ticks,
        last_tick: server.last.as_ref().map(|c| c.tick),
    })
}
