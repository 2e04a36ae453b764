//! The Zenoh side of the server (docs/PROTOCOL.md): the embedded peer session, each session's
//! link to its remote brains (setup queryable, liveliness, the per-tick query/reply) and the
//! stand-in [`RemoteBrain`] that asks a remote brain for its state.
//!
//! Everything here is called from a session's own thread with zenoh's blocking API (`wait`),
//! never from a tokio worker; zenoh callbacks only push into channels.

use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarmstep_proto::remote::{self as keys, BrainSetup, StateDigest};
use swarmstep_proto::{BrainSnapshot, MotorCommand, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::{Brain, StateHasher};
use zenoh::Wait;
use zenoh::sample::SampleKind;

/// Default listen endpoint of `swarmstep serve --zenoh`.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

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

/// Open the server's peer session listening on `endpoint`, multicast scouting off.
pub async fn open(endpoint: &str) -> Result<zenoh::Session, RemoteError> {
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    set(
        &mut config,
        "listen/endpoints",
        serde_json::json!([endpoint]).to_string(),
    )?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    zenoh::open(config).await.map_err(|e| RemoteError::Open {
        endpoint: endpoint.to_string(),
        message: e.to_string(),
    })
}

/// A brain attached or detached (from the liveliness subscriber).
#[derive(Debug, Clone)]
pub struct Liveliness {
    pub robot: String,
    pub alive: bool,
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
}

/// One robot's answer with its round trip.
#[derive(Debug)]
pub struct Exchange {
    pub robot: String,
    pub answer: Answer,
    pub rtt: Duration,
}

/// A session's declarations on the server's Zenoh session; dropped with the session's thread.
pub struct Link {
    session: zenoh::Session,
    id: String,
    _setup: zenoh::query::Queryable<()>,
    _alive: zenoh::liveliness::LivelinessToken,
    _watch: zenoh::pubsub::Subscriber<()>,
}

impl Link {
    /// Declare the setup queryable and session token of session `id`, and watch its brains'
    /// liveliness into `events`. `setup(robot)` answers a brain's setup query (None: not remote).
    pub fn declare(
        session: &zenoh::Session,
        id: &str,
        setup: impl Fn(&str) -> Option<BrainSetup> + Send + Sync + 'static,
        events: mpsc::Sender<Liveliness>,
    ) -> Result<Link, RemoteError> {
        let prefix = keys::session_prefix(id);
        let setup_q = session
            .declare_queryable(format!("{prefix}/*/setup"))
            .callback(move |query| {
                let key = query.key_expr().as_str().to_string();
                let reply = match keys::robot_of_key(&key).and_then(&setup) {
                    Some(s) => match serde_json::to_string(&s) {
                        Ok(text) => query.reply(query.key_expr().clone(), text).wait(),
                        Err(e) => query.reply_err(e.to_string()).wait(),
                    },
                    None => query
                        .reply_err(format!(
                            "{key}: this session has no robot of that name with a remote brain"
                        ))
                        .wait(),
                };
                if let Err(e) = reply {
                    tracing::warn!("setup reply on {key}: {e}");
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
                    let _ = events.send(Liveliness {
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
            _setup: setup_q,
            _alive: alive,
            _watch: watch,
        })
    }

    /// Send every frame at once, then collect the answers (each within `deadline`).
    pub fn exchange(&self, frames: &[&SensorFrame], deadline: Duration) -> Vec<Exchange> {
        let sent: Vec<_> = frames
            .iter()
            .map(|f| {
                let start = Instant::now();
                let handler = serde_json::to_string(f).map_err(zerr).and_then(|text| {
                    self.session
                        .get(keys::tick_key(&self.id, &f.robot))
                        .payload(text)
                        .timeout(deadline)
                        .wait()
                        .map_err(zerr)
                });
                (f, start, handler)
            })
            .collect();
        sent.into_iter()
            .map(|(f, start, handler)| {
                let answer = match handler {
                    Err(e) => Answer::Rejected(e.to_string()),
                    Ok(h) => match h.recv() {
                        Err(_) if start.elapsed() + Duration::from_millis(1) >= deadline => {
                            Answer::Timeout
                        }
                        Err(_) => Answer::NoBrain,
                        Ok(reply) => match reply.result() {
                            Ok(sample) => check(f, &sample.payload().to_bytes()),
                            // A brain that does not reply in time (its queryable holds the
                            // query) ends in an error reply from zenoh at the deadline.
                            Err(_) if start.elapsed() + Duration::from_millis(1) >= deadline => {
                                Answer::Timeout
                            }
                            Err(e) => Answer::Rejected(format!(
                                "the brain refused the frame: {}",
                                e.payload().try_to_string().unwrap_or_default()
                            )),
                        },
                    },
                };
                Exchange {
                    robot: f.robot.clone(),
                    answer,
                    rtt: start.elapsed(),
                }
            })
            .collect()
    }
}

/// Parse and check a reply to `frame`: only a command for the same tick, robot and protocol
/// version with finite wheels is applied.
pub fn check(frame: &SensorFrame, bytes: &[u8]) -> Answer {
    let cmd: MotorCommand = match serde_json::from_slice(bytes) {
        Ok(c) => c,
        Err(e) => return Answer::Rejected(format!("unparseable motor command: {e}")),
    };
    if cmd.protocol_version != PROTOCOL_VERSION {
        return Answer::Rejected(format!(
            "command has protocol version {}, the server speaks {PROTOCOL_VERSION}",
            cmd.protocol_version
        ));
    }
    if cmd.robot != frame.robot || cmd.tick != frame.tick {
        return Answer::Rejected(format!(
            "command for robot {:?} tick {} answers the frame of robot {:?} tick {}",
            cmd.robot, cmd.tick, frame.robot, frame.tick
        ));
    }
    if !cmd.left.is_finite() || !cmd.right.is_finite() {
        return Answer::Rejected("wheel speeds must be finite numbers".into());
    }
    Answer::Command(cmd)
}

/// The stand-in for a remote brain inside an `Experiment`: it never steps (the hosting layer
/// supplies the commands); state questions go to the brain over Zenoh.
pub struct RemoteBrain {
    session: zenoh::Session,
    key: String,
    robot: String,
}

impl RemoteBrain {
    pub fn new(session: &zenoh::Session, id: &str, robot: &str) -> RemoteBrain {
        RemoteBrain {
            session: session.clone(),
            key: keys::state_key(id, robot),
            robot: robot.to_string(),
        }
    }

    fn ask(&self, parameters: &str) -> Result<Vec<u8>, String> {
        let replies = self
            .session
            .get(format!("{}?{parameters}", self.key))
            .timeout(STATE_TIMEOUT)
            .wait()
            .map_err(|e| e.to_string())?;
        match replies.recv() {
            Ok(reply) => match reply.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(e) => Err(format!(
                    "the remote brain of {} refused: {}",
                    self.robot,
                    e.payload().try_to_string().unwrap_or_default()
                )),
            },
            Err(_) => Err(format!(
                "the remote brain of robot {} did not answer a state query (is it attached?)",
                self.robot
            )),
        }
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
        let d: StateDigest = serde_json::from_slice(&bytes)
            .map_err(|e| format!("unparseable state digest from {}: {e}", self.robot))?;
        Ok(d.digest)
    }

    fn try_snapshot(&self, trace_of: Option<&str>) -> Result<BrainSnapshot, String> {
        let params = match trace_of {
            Some(n) => format!("what=snapshot;trace={n}"),
            None => "what=snapshot".into(),
        };
        let bytes = self.ask(&params)?;
        serde_json::from_slice(&bytes)
            .map_err(|e| format!("unparseable brain snapshot from {}: {e}", self.robot))
    }
}
