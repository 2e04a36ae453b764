//! Remote attach over Zenoh (feature `remote`, docs/PROTOCOL.md): a runner that serves any
//! [`Brain`] to one robot of a session — connect with retry, fetch the setup, declare liveliness,
//! answer each tick's frame and state queries, detach cleanly.

use crate::{Brain, BrainError, SpikingBrain};
use std::time::Duration;
use swarmstep_proto::remote::{self as keys, BrainSetup, StateDigest};
use swarmstep_proto::{MotorCommand, PROTOCOL_VERSION, SensorFrame};

/// Why a remote brain stopped.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("setup of robot {robot} refused by the server: {message}")]
    Refused { robot: String, message: String },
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
    robot: String,
    last: Option<MotorCommand>,
    ticks: u64,
}

impl<B: Brain> Server<B> {
    fn answer(&mut self, payload: &[u8]) -> Result<MotorCommand, String> {
        let frame: SensorFrame = serde_json::from_slice(payload)
            .map_err(|e| format!("unparseable sensor frame: {e}"))?;
        if frame.protocol_version != PROTOCOL_VERSION {
            return Err(format!(
                "frame has protocol version {}, this brain speaks {PROTOCOL_VERSION}",
                frame.protocol_version
            ));
        }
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

/// A client-mode Zenoh config for `connect`, multicast scouting off.
pub fn client_config(connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set("mode", "\"client\"".into())?;
    set("connect/endpoints", serde_json::json!(connect).to_string())?;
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

/// Ask the server for the robot's setup, retrying until the session exists.
pub async fn fetch_setup(
    z: &zenoh::Session,
    cfg: &AttachConfig,
) -> Result<BrainSetup, RemoteError> {
    let key = keys::setup_key(&cfg.session, &cfg.robot);
    loop {
        let replies = z
            .get(&key)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr)?;
        if let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    let setup: BrainSetup = serde_json::from_slice(&sample.payload().to_bytes())
                        .map_err(|e| RemoteError::Zenoh(format!("unparseable setup: {e}")))?;
                    if setup.protocol_version != PROTOCOL_VERSION {
                        return Err(RemoteError::Version {
                            server: setup.protocol_version,
                            ours: PROTOCOL_VERSION,
                        });
                    }
                    return Ok(setup);
                }
                Err(e) => {
                    return Err(RemoteError::Refused {
                        robot: cfg.robot.clone(),
                        message: e.payload().try_to_string().unwrap_or_default().into_owned(),
                    });
                }
            }
        }
        tracing::info!("no session {} answers {key} yet; retrying", cfg.session);
        tokio::time::sleep(cfg.retry).await;
    }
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
    B: Brain,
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
    B: Brain,
    F: FnOnce(&BrainSetup) -> Result<B, String>,
{
    let setup = fetch_setup(z, cfg).await?;
    let brain = make(&setup).map_err(RemoteError::Brain)?;
    let mut server = Server {
        brain,
        robot: cfg.robot.clone(),
        last: None,
        ticks: 0,
    };
    let ticks = z
        .declare_queryable(keys::tick_key(&cfg.session, &cfg.robot))
        .await
        .map_err(zerr)?;
    let state = z
        .declare_queryable(keys::state_key(&cfg.session, &cfg.robot))
        .await
        .map_err(zerr)?;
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
    loop {
        tokio::select! {
            q = ticks.recv_async() => {
                let Ok(q) = q else { break };
                let payload = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let sent = match server.answer(&payload).and_then(|c| serde_json::to_string(&c).map_err(|e| e.to_string())) {
                    Ok(text) => q.reply(q.key_expr().clone(), text).await,
                    Err(why) => q.reply_err(why).await,
                };
                if let Err(e) = sent {
                    tracing::warn!("reply: {e}");
                }
            }
            q = state.recv_async() => {
                let Ok(q) = q else { break };
                let sent = match server.state(q.parameters().as_str()) {
                    Ok(text) => q.reply(q.key_expr().clone(), text).await,
                    Err(why) => q.reply_err(why).await,
                };
                if let Err(e) = sent {
                    tracing::warn!("state reply: {e}");
                }
            }
            s = ended.recv_async() => {
                match s {
                    Ok(s) if s.kind() == zenoh::sample::SampleKind::Delete => {
                        tracing::info!("session {} ended", cfg.session);
                        break;
                    }
                    Ok(_) => {}
                    Err(_) => break,
                }
            }
            () = &mut stop => break,
        }
    }
    token.undeclare().await.map_err(zerr)?;
    Ok(RunReport {
        ticks: server.ticks,
        last_tick: server.last.map(|c| c.tick),
    })
}
