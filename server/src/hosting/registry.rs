//! The registry of live sessions: creation (with its limits), lookup, deletion, and shutdown of
//! every session's thread.

use super::driver::{self, Command, QueryFn, Reply, Shared, StepOutcome, StopReason};
use super::events::EventLog;
use super::journal::{self, Created};
use super::{HostError, RemoteOptions, SessionInfo, Status, StreamItem, Until};
use crate::session::Experiment;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;
use swarmstep_proto::{ScenarioConfig, SignalRecord};
use tokio::sync::{broadcast, oneshot, watch};

/// Limits of one server, each with a clear error when reached.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Sessions hosted at once.
    pub max_sessions: usize,
    /// Robots in one session.
    pub max_robots: usize,
    /// Neurons in one robot's brain (the network grows with the number of colours).
    pub max_neurons_per_brain: usize,
    /// Remote brains across every session at once (robots whose config says `"remote"`).
    pub max_remote_brains: usize,
    /// Live streams open at once on one session.
    pub max_subscribers: usize,
    /// Ticks one `step` request may ask for (longer runs use `run`).
    pub max_step_ticks: u64,
    /// Largest request body.
    pub max_body_bytes: usize,
    /// How long a request waits for a session's thread to answer between two ticks before it
    /// gives up with 503 (a tick normally takes milliseconds).
    pub reply_timeout: Duration,
    /// Nice levels the threads that step sessions sit below the server (Linux; 0: equal): above
    /// 0, the HTTP workers run first whenever sessions keep every core busy, so the API answers
    /// within milliseconds under any load. Results never depend on it.
    pub session_nice: i32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_sessions: 64,
            max_robots: 4096,
            max_neurons_per_brain: 4096,
            max_remote_brains: 256,
            max_subscribers: 64,
            max_step_ticks: 100_000,
            max_body_bytes: 1 << 20,
            reply_timeout: Duration::from_secs(10),
            session_nice: super::priority::DEFAULT_SESSION_NICE,
        }
    }
}

/// Live-stream messages buffered per session; a listener further behind is told how many it
/// missed.
const STREAM_CAPACITY: usize = 1024;

/// Every live session of a server.
pub struct Registry {
    sessions: Mutex<BTreeMap<u64, Arc<SessionHandle>>>,
    next_id: AtomicU64,
    limits: Limits,
    data_dir: Option<PathBuf>,
    shutdown: watch::Sender<bool>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    /// The server's Zenoh session, if it has one: sessions with remote brains need it.
    zenoh: Option<zenoh::Session>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere never leaves these maps half-updated: use them as they are.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Registry {
    /// A registry; with `data_dir`, session ids continue after those already written there so
    /// that a restarted server does not overwrite them.
    pub fn new(limits: Limits, data_dir: Option<PathBuf>) -> Registry {
        let first = data_dir.as_deref().map_or(1, |d| highest_written(d) + 1);
        Registry {
            sessions: Mutex::new(BTreeMap::new()),
            next_id: AtomicU64::new(first),
            limits,
            data_dir,
            shutdown: watch::channel(false).0,
            threads: Mutex::new(Vec::new()),
            zenoh: None,
        }
    }

    /// Host remote brains over `session`.
    pub fn with_zenoh(mut self, session: zenoh::Session) -> Registry {
        self.zenoh = Some(session);
        self
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Whether sessions are kept in a data dir (journalled, restored after a restart).
    pub fn is_durable(&self) -> bool {
        self.data_dir.is_some()
    }

    /// Resolves to `true` once shutdown has begun (for streams that must end then).
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    pub fn is_shutting_down(&self) -> bool {
        *self.shutdown.borrow()
    }

    pub fn len(&self) -> usize {
        lock(&self.sessions).len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every session, oldest first.
    pub fn list(&self) -> Vec<SessionInfo> {
        lock(&self.sessions).values().map(|s| s.info()).collect()
    }

    pub fn get(&self, id: &str) -> Result<Arc<SessionHandle>, HostError> {
        parse_id(id)
            .and_then(|n| lock(&self.sessions).get(&n).cloned())
            .ok_or_else(|| HostError::NoSession(id.to_string()))
    }

    /// Create a session and start its thread; returns once the experiment is built.
    pub async fn create(
        &self,
        config: ScenarioConfig,
        seed: u64,
        preset: String,
        remote: RemoteOptions,
    ) -> Result<SessionInfo, HostError> {
        if self.is_shutting_down() {
            return Err(HostError::ShuttingDown);
        }
        if self.len() >= self.limits.max_sessions {
            return Err(HostError::TooManySessions(self.limits.max_sessions));
        }
        let remote_brains = self.check_size(&config)?;
        let attach_key =
            crate::remote::new_attach_key().map_err(|e| HostError::Internal(e.to_string()))?;
        let n = self.next_id.fetch_add(1, Ordering::Relaxed);
        let id = format!("s{n}");
        let plan = match &self.data_dir {
            None => driver::Plan::None,
            Some(d) => driver::Plan::New(
                session_dir(d, &id),
                Box::new(Created {
                    id: id.clone(),
                    preset: preset.clone(),
                    seed,
                    config: config.clone(),
                    remote,
                    attach_key: attach_key.clone(),
                }),
            ),
        };
        let (handle, thread) = self
            .launch(
                &id,
                config,
                seed,
                preset,
                remote,
                attach_key,
                remote_brains,
                "created",
                plan,
            )
            .await?;
        let mut sessions = lock(&self.sessions);
        // Checked again under the lock: another request may have filled the last place, or
        // shutdown may have begun (it stops every session it finds in the map).
        let refusal = if self.is_shutting_down() {
            Some(HostError::ShuttingDown)
        } else if sessions.len() >= self.limits.max_sessions {
            Some(HostError::TooManySessions(self.limits.max_sessions))
        } else {
            remote_brains_refusal(&sessions, remote_brains, self.limits.max_remote_brains)
        };
        if let Some(e) = refusal {
            let _ = handle.commands.send(Command::Stop {
                reason: StopReason::Deleted,
                write_to: None,
            });
            self.mark_deleted(&id);
            return Err(e);
        }
        sessions.insert(n, handle.clone());
        let mut threads = lock(&self.threads);
        threads.retain(|t| !t.is_finished());
        threads.push(thread);
        Ok(handle.info())
    }

    /// Bring back every session a server with this data dir wrote, by replaying its journal in
    /// the session's own thread (it answers requests once the replay is done). Deleted sessions
    /// stay deleted; a directory that cannot be read is reported and left alone.
    pub async fn restore(&self) -> usize {
        let Some(data_dir) = self.data_dir.clone() else {
            return 0;
        };
        let mut ids: Vec<u64> = std::fs::read_dir(data_dir.join("sessions"))
            .map(|entries| {
                entries
                    .filter_map(|e| e.ok())
                    .filter_map(|e| e.file_name().to_str().and_then(parse_id))
                    .collect()
            })
            .unwrap_or_default();
        ids.sort_unstable();
        let mut restored = 0;
        for n in ids {
            let id = format!("s{n}");
            let dir = session_dir(&data_dir, &id);
            let recovered = match journal::read(&dir) {
                Ok(Some(r)) if !r.deleted() => r,
                Ok(_) => continue,
                Err(e) => {
                    tracing::error!(session = %id, dir = %dir.display(), "cannot read its journal: {e}");
                    continue;
                }
            };
            if recovered.torn {
                tracing::warn!(session = %id, "its journal ended in a torn line (a crash while writing); dropped it");
            }
            let c = recovered.created.clone();
            let remote_brains = remote_brain_count(&c.config);
            let plan = driver::Plan::Restore(dir.clone(), Box::new(recovered));
            match self
                .launch(
                    &id,
                    c.config,
                    c.seed,
                    c.preset,
                    c.remote,
                    c.attach_key,
                    remote_brains,
                    driver::RESTORING,
                    plan,
                )
                .await
            {
                Ok((handle, thread)) => {
                    lock(&self.sessions).insert(n, handle);
                    lock(&self.threads).push(thread);
                    restored += 1;
                }
                Err(e) => {
                    tracing::error!(session = %id, dir = %dir.display(), "cannot restore it: {e}")
                }
            }
        }
        restored
    }

    /// Record in a session's journal that it is deleted (before the delete is answered).
    fn mark_deleted(&self, id: &str) {
        if let Some(d) = &self.data_dir {
            let dir = session_dir(d, id);
            if let Err(e) = journal::mark_deleted(&dir) {
                tracing::error!(session = %id, dir = %dir.display(), "cannot mark it deleted: {e}");
            }
        }
    }

    /// Start a session's thread and wait until its experiment is built.
    #[allow(clippy::too_many_arguments)]
    async fn launch(
        &self,
        id: &str,
        config: ScenarioConfig,
        seed: u64,
        preset: String,
        remote: RemoteOptions,
        attach_key: String,
        remote_brains: usize,
        reason: &str,
        plan: driver::Plan,
    ) -> Result<(Arc<SessionHandle>, JoinHandle<()>), HostError> {
        let info = SessionInfo {
            id: id.to_string(),
            preset,
            seed,
            attach_key: attach_key.clone(),
            status: Status::Paused,
            reason: reason.into(),
            tick: 0,
            rewards: 0,
            robots: config.robots.iter().map(|r| r.id.clone()).collect(),
            colours: config.chain.clone(),
            until: None,
            max_ticks: None,
            pace: None,
            stopped_by: None,
            error: None,
            signals: 0,
            division_of_labour: false,
            brains: BTreeMap::new(),
            remote: None,
        };
        let shared = Arc::new(Shared::new(info, STREAM_CAPACITY));
        let (commands, inbox) = mpsc::channel();
        let (ready_tx, ready) = oneshot::channel();
        let thread = driver::spawn(
            id,
            config,
            seed,
            shared.clone(),
            inbox,
            ready_tx,
            driver::RemoteSide {
                zenoh: self.zenoh.clone(),
                options: remote,
                key: attach_key,
            },
            plan,
            self.limits.session_nice,
        )
        .map_err(|e| HostError::Internal(format!("starting the session thread: {e}")))?;
        match ready.await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => {
                return Err(HostError::Internal(
                    "the session thread ended while building".into(),
                ));
            }
        }
        let handle = Arc::new(SessionHandle {
            id: id.to_string(),
            remote_brains,
            commands,
            shared,
            reply_timeout: self.limits.reply_timeout,
            shutdown: self.shutdown.subscribe(),
        });
        Ok((handle, thread))
    }

    /// Remove a session; its thread ends after the tick in flight.
    pub fn delete(&self, id: &str) -> Result<(), HostError> {
        let handle = parse_id(id)
            .and_then(|n| lock(&self.sessions).remove(&n))
            .ok_or_else(|| HostError::NoSession(id.to_string()))?;
        self.mark_deleted(id);
        let _ = handle.commands.send(Command::Stop {
            reason: StopReason::Deleted,
            write_to: None,
        });
        Ok(())
    }

    /// Begin shutdown: end the live streams, and tell every session to stop after the tick in
    /// flight (writing its state to the data dir, if there is one). Idempotent.
    pub fn begin_shutdown(&self) {
        let sessions = lock(&self.sessions);
        if self.shutdown.send_replace(true) {
            return;
        }
        for (_, s) in sessions.iter() {
            let write_to = self.data_dir.as_ref().map(|d| session_dir(d, &s.id));
            let _ = s.commands.send(Command::Stop {
                reason: StopReason::Shutdown,
                write_to,
            });
        }
    }

    /// Wait until every session thread has ended (after [`Registry::begin_shutdown`]).
    pub async fn wait_stopped(&self) {
        let threads = std::mem::take(&mut *lock(&self.threads));
        let joined = tokio::task::spawn_blocking(move || {
            for t in threads {
                if t.join().is_err() {
                    tracing::error!("a session thread panicked while stopping");
                }
            }
        });
        if joined.await.is_err() {
            tracing::error!("waiting for the session threads failed");
        }
    }
}

impl Registry {
    /// Check a new session's size against the limits; returns its number of remote brains.
    fn check_size(&self, config: &ScenarioConfig) -> Result<usize, HostError> {
        let l = &self.limits;
        if config.robots.len() > l.max_robots {
            return Err(HostError::TooLarge {
                field: "config.robots".into(),
                message: format!(
                    "{} robots, more than the {} a session of this server may have (swarmstep serve --max-robots)",
                    config.robots.len(),
                    l.max_robots
                ),
            });
        }
        let neurons = swarmstep_sdk::network::neuron_count(config.colours().len());
        if neurons > l.max_neurons_per_brain {
            return Err(HostError::TooLarge {
                field: "config.chain".into(),
                message: format!(
                    "{} colours make brains of {neurons} neurons, more than the {} this server allows (swarmstep serve --max-neurons)",
                    config.colours().len(),
                    l.max_neurons_per_brain
                ),
            });
        }
        let remote = remote_brain_count(config);
        remote_brains_refusal(&lock(&self.sessions), remote, l.max_remote_brains)
            .map_or(Ok(remote), Err)
    }
}

/// Robots of `config` whose brains are remote.
fn remote_brain_count(config: &ScenarioConfig) -> usize {
    config
        .robots
        .iter()
        .filter(|r| config.brain_host(&r.id) == swarmstep_proto::config::BrainHost::Remote)
        .count()
}

/// Refusal of `more` remote brains when the live sessions already have some.
fn remote_brains_refusal(
    sessions: &BTreeMap<u64, Arc<SessionHandle>>,
    more: usize,
    max: usize,
) -> Option<HostError> {
    if more == 0 {
        return None;
    }
    let now: usize = sessions.values().map(|s| s.remote_brains).sum();
    (now + more > max).then(|| {
        HostError::Limit(format!(
            "config.brains: {more} more remote brains would make {}, more than the {max} this server hosts at once (swarmstep serve --max-remote-brains); delete a session with remote brains first",
            now + more
        ))
    })
}

/// Where a session's files go under `--data-dir`.
pub fn session_dir(data_dir: &Path, id: &str) -> PathBuf {
    data_dir.join("sessions").join(id)
}

fn parse_id(id: &str) -> Option<u64> {
    id.strip_prefix('s').and_then(|n| n.parse().ok())
}

fn highest_written(data_dir: &Path) -> u64 {
    std::fs::read_dir(data_dir.join("sessions"))
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_str().and_then(parse_id))
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0)
}

/// One live session as the API holds it: a command channel to its thread, its status mirror and
/// its live stream.
pub struct SessionHandle {
    id: String,
    /// Robots of this session whose brains are remote.
    remote_brains: usize,
    commands: mpsc::Sender<Command>,
    shared: Arc<Shared>,
    reply_timeout: Duration,
    shutdown: watch::Receiver<bool>,
}

impl SessionHandle {
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Current status, without asking the session's thread.
    pub fn info(&self) -> SessionInfo {
        self.shared.info()
    }

    pub fn subscribe(&self) -> broadcast::Receiver<StreamItem> {
        self.shared.stream.subscribe()
    }

    /// `robot`'s brain as the session's thread published it after its last tick, if that is
    /// the state the session stands in now (local brains only); `None`: ask the thread with
    /// [`SessionHandle::query`]. Either way the robot's brain is published after every tick for
    /// the next second.
    pub fn published_brain(&self, robot: &str) -> Option<Arc<driver::PublishedBrain>> {
        self.shared.published_brain(robot)
    }

    /// The world as the session's thread published it after its last tick, if that is the
    /// state the session stands in now; like [`SessionHandle::published_brain`].
    pub fn published_world(&self) -> Option<Arc<swarmstep_proto::WorldSnapshot>> {
        self.shared.published_world()
    }

    /// Live streams open on this session now.
    pub fn subscribers(&self) -> usize {
        self.shared.stream.receiver_count()
    }

    /// Advance `ticks` ticks; resolves when they are done (or the step is interrupted).
    pub async fn step(&self, ticks: u64) -> Result<StepOutcome, HostError> {
        self.request(|reply| Command::Step { ticks, reply }, None)
            .await
    }

    /// Start running in the background until `until` (or tick `max_ticks`), paced at `pace`
    /// robot steps per `step_seconds` of wall time (`None`: as fast as it goes).
    pub async fn run(
        &self,
        until: Until,
        max_ticks: Option<u64>,
        pace: Option<f64>,
    ) -> Result<SessionInfo, HostError> {
        self.request(
            |reply| Command::Run {
                until,
                max_ticks,
                pace,
                reply,
            },
            Some(self.reply_timeout),
        )
        .await
    }

    /// Change the pace of the run in progress (`None`: unpaced from now on).
    pub async fn set_pace(&self, pace: Option<f64>) -> Result<SessionInfo, HostError> {
        self.request(
            |reply| Command::Pace { pace, reply },
            Some(self.reply_timeout),
        )
        .await
    }

    pub async fn pause(&self) -> Result<SessionInfo, HostError> {
        self.request(|reply| Command::Pause { reply }, Some(self.reply_timeout))
            .await
    }

    /// Back to tick 0 with the same config and an empty signal log, under `seed` if given (else
    /// the same seed).
    pub async fn reset(&self, seed: Option<u64>) -> Result<SessionInfo, HostError> {
        self.request(
            |reply| Command::Reset { seed, reply },
            Some(self.reply_timeout),
        )
        .await
    }

    /// Schedule a signal at `at_tick` (default: the next tick) for `robots` (empty: all).
    pub async fn signal(
        &self,
        value: f32,
        robots: Vec<String>,
        at_tick: Option<u64>,
    ) -> Result<SignalRecord, HostError> {
        self.request(
            |reply| Command::Signal {
                value,
                robots,
                at_tick,
                reply,
            },
            Some(self.reply_timeout),
        )
        .await
    }

    /// Run `f` on the session's thread, between two ticks, and return what it returns.
    pub async fn query<R: Send + 'static>(
        &self,
        f: impl FnOnce(&Experiment, &EventLog) -> R + Send + 'static,
    ) -> Result<R, HostError> {
        let make = move |reply: Reply<R>| {
            let q: QueryFn = Box::new(move |exp, log| {
                let _ = reply.send(Ok(f(exp, log)));
            });
            Command::Query(q)
        };
        self.request(make, Some(self.reply_timeout)).await
    }

    async fn request<T>(
        &self,
        make: impl FnOnce(Reply<T>) -> Command,
        timeout: Option<Duration>,
    ) -> Result<T, HostError> {
        let (tx, rx) = oneshot::channel();
        if self.commands.send(make(tx)).is_err() {
            return Err(self.gone());
        }
        let answer = match timeout {
            Some(d) => tokio::time::timeout(d, rx)
                .await
                .map_err(|_| HostError::Busy(self.id.clone()))?,
            None => rx.await,
        };
        answer.unwrap_or_else(|_| Err(self.gone()))
    }

    /// The thread no longer answers: it was deleted, the server is stopping, or it died.
    fn gone(&self) -> HostError {
        if *self.shutdown.borrow() {
            HostError::ShuttingDown
        } else {
            HostError::NoSession(self.id.clone())
        }
    }
}
