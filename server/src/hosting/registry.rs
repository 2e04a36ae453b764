//! The registry of live sessions: creation (with its limits), lookup, deletion, and shutdown of
//! every session's thread.
//!
//! *Why one file* (past 700 lines): the registry and [`SessionHandle`] are the two ends of
//! reaching a session from the API — the table that creates, restores, finds and removes sessions,
//! and the handle a request goes through (handoffs, timeouts, the shutdown signal both read).

use super::driver::{
    self, BrainRead, Command, Envelope, Handoff, QueryFn, Reply, Shared, StopReason,
};
use super::events::EventLog;
use super::journal::{self, Created};
use super::limits::Limits;
use super::{
    DataDirState, HostError, RemoteOptions, SessionInfo, Status, StepOutcome, StreamItem, Until,
};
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
    /// A registry; with `data_dir`, session ids continue after those already used there (also
    /// by deleted sessions) so that a restarted server never reuses one.
    pub fn new(limits: Limits, data_dir: Option<PathBuf>) -> Registry {
        let first = data_dir.as_deref().map_or(1, next_unused);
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
            handle.stop(StopReason::Deleted, None);
            drop(sessions);
            if let Some(d) = &self.data_dir {
                let _ = remove_session_dir(d, &id);
            }
            return Err(e);
        }
        sessions.insert(n, handle.clone());
        let mut threads = lock(&self.threads);
        threads.retain(|t| !t.is_finished());
        threads.push(thread);
        Ok(handle.info())
    }

    /// Bring back every session a server with this data dir wrote, by replaying its journal in
    /// the session's own thread (it answers requests once the replay is done). A journal that
    /// cannot be read, or whose first line is damaged, is listed as a `failed` session naming
    /// the file and the line (and the file is left as it is); the leftovers of deleted
    /// sessions are removed.
    pub async fn restore(&self) -> usize {
        let Some(data_dir) = self.data_dir.clone() else {
            return 0;
        };
        let sessions = data_dir.join("sessions");
        let mut ids = Vec::new();
        if let Ok(entries) = std::fs::read_dir(&sessions) {
            for e in entries.filter_map(|e| e.ok()) {
                let name = e.file_name();
                let Some(name) = name.to_str() else { continue };
                if let Some(n) = parse_id(name) {
                    ids.push(n);
                } else if name.ends_with(DELETED_SUFFIX) {
                    // A delete was answered, and the server stopped before the directory was gone.
                    if let Err(err) = std::fs::remove_dir_all(e.path()) {
                        tracing::warn!(dir = %e.path().display(), "cannot remove a deleted session's directory: {err}");
                    }
                }
            }
        }
        ids.sort_unstable();
        let mut restored = 0;
        for n in ids {
            let id = format!("s{n}");
            let dir = session_dir(&data_dir, &id);
            let recovered = match journal::read(&dir) {
                Ok(Some(r)) if r.deleted() => {
                    // Written by an older server, which kept deleted sessions' directories.
                    if let Err(e) = remove_session_dir(&data_dir, &id) {
                        tracing::warn!(session = %id, "cannot remove the directory of a deleted session: {e}");
                    }
                    continue;
                }
                Ok(Some(r)) => r,
                Ok(None) => {
                    tracing::warn!(session = %id, dir = %dir.display(), "no journal, or an empty one (a creation that never completed): not a session");
                    continue;
                }
                Err(e) => {
                    let why = format!(
                        "cannot restore it: sessions/{id}/{e}; the file is left as it was. DELETE /v1/sessions/{id} removes the session's directory"
                    );
                    tracing::error!(session = %id, dir = %dir.display(), "{why}");
                    lock(&self.sessions).insert(n, Arc::new(SessionHandle::broken(&id, why)));
                    restored += 1;
                    continue;
                }
            };
            if let Some(bytes) = recovered.torn {
                tracing::warn!(session = %id, "its journal ended in a line torn by a crash while writing ({bytes} bytes, kept in journal.torn); cut it off");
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
                    let why = format!("cannot restore it: {e}");
                    tracing::error!(session = %id, dir = %dir.display(), "{why}");
                    lock(&self.sessions).insert(n, Arc::new(SessionHandle::broken(&id, why)));
                    restored += 1;
                }
            }
        }
        restored
    }

    /// Whether the data dir takes writes now (a small file is written, flushed and removed),
    /// and which sessions' journals cannot be written; `None` without a data dir.
    pub async fn data_dir_state(&self) -> Option<DataDirState> {
        let dir = self.data_dir.clone()?;
        let probe = tokio::task::spawn_blocking(move || probe_writable(&dir))
            .await
            .unwrap_or_else(|e| Err(std::io::Error::other(e.to_string())));
        let not_durable = lock(&self.sessions)
            .values()
            .filter(|s| s.info().not_durable.is_some())
            .map(|s| s.id.clone())
            .collect();
        Some(DataDirState {
            writable: probe.is_ok(),
            error: probe.err().map(|e| e.to_string()),
            not_durable,
        })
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
            not_durable: None,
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
            self.limits.history_limit,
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
            commands: Some(commands),
            shared,
            reply_timeout: self.limits.reply_timeout,
            shutdown: self.shutdown.subscribe(),
        });
        Ok((handle, thread))
    }

    /// Remove a session; its thread ends after the tick in flight. With a data dir its
    /// directory is removed too: it is renamed away (durably) before this returns, so a restart
    /// never brings it back, and then deleted.
    pub fn delete(&self, id: &str) -> Result<(), HostError> {
        let n = parse_id(id).ok_or_else(|| HostError::NoSession(id.to_string()))?;
        let mut sessions = lock(&self.sessions);
        let handle = sessions
            .get(&n)
            .cloned()
            .ok_or_else(|| HostError::NoSession(id.to_string()))?;
        if let Some(d) = &self.data_dir {
            let next = self.next_id.load(Ordering::Relaxed);
            remember_next_id(d, next)
                .and_then(|()| match remove_session_dir(d, id) {
                    // Nothing to remove is fine; anything else keeps the session as it is.
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
                    other => other,
                })
                .map_err(|e| {
                    HostError::NotDurable(format!(
                        "cannot remove the session's directory (sessions/{id}) from the data dir: {e}; the session is kept"
                    ))
                })?;
        }
        sessions.remove(&n);
        handle.stop(StopReason::Deleted, None);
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
            s.stop(StopReason::Shutdown, write_to);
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

/// A session id: `s` and a number written without sign or leading zeros (`s1`, not `s01`,
/// `s+1` or `s001`), so that every session has exactly one name.
fn parse_id(id: &str) -> Option<u64> {
    let digits = id.strip_prefix('s')?;
    if digits.is_empty()
        || !digits.bytes().all(|b| b.is_ascii_digit())
        || (digits.len() > 1 && digits.starts_with('0'))
    {
        return None;
    }
    digits.parse().ok()
}

/// A deleted session's directory while it is being removed: `sessions/<id>.deleted`.
const DELETED_SUFFIX: &str = ".deleted";
/// The lowest session id never used, kept in the data dir (deletes remove directories, so the
/// directories alone do not tell).
const NEXT_ID: &str = "next-session-id";

/// Rename a session's directory away (durably), then remove it.
fn remove_session_dir(data_dir: &Path, id: &str) -> std::io::Result<()> {
    let sessions = data_dir.join("sessions");
    let to = sessions.join(format!("{id}{DELETED_SUFFIX}"));
    std::fs::rename(sessions.join(id), &to)?;
    journal::sync_dir(&sessions)?;
    std::thread::spawn(move || {
        if let Err(e) = std::fs::remove_dir_all(&to) {
            tracing::warn!(dir = %to.display(), "cannot remove a deleted session's directory (retried at the next start): {e}");
        }
    });
    Ok(())
}

/// Record that ids below `next` are used (atomically: a new file renamed over the old one).
fn remember_next_id(data_dir: &Path, next: u64) -> std::io::Result<()> {
    if read_next_id(data_dir) >= next {
        return Ok(());
    }
    let tmp = data_dir.join(format!("{NEXT_ID}.tmp"));
    {
        let mut f = std::fs::File::create(&tmp)?;
        std::io::Write::write_all(&mut f, format!("{next}\n").as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, data_dir.join(NEXT_ID))?;
    journal::sync_dir(data_dir)
}

fn read_next_id(data_dir: &Path) -> u64 {
    std::fs::read_to_string(data_dir.join(NEXT_ID))
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(1)
}

/// The lowest id above every session written in the data dir, and every one deleted there.
fn next_unused(data_dir: &Path) -> u64 {
    let highest = std::fs::read_dir(data_dir.join("sessions"))
        .map(|entries| {
            entries
                .filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_str()?.to_string();
                    parse_id(name.strip_suffix(DELETED_SUFFIX).unwrap_or(&name))
                })
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0);
    (highest + 1).max(read_next_id(data_dir))
}

/// Write, flush and remove a small file in `dir`: whether the data dir takes writes now.
fn probe_writable(dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir.join("sessions"))?;
    let probe = dir.join(".write-probe");
    let written = (|| {
        let mut f = std::fs::File::create(&probe)?;
        std::io::Write::write_all(&mut f, b"swarmstep\n")?;
        f.sync_all()
    })();
    let _ = std::fs::remove_file(&probe);
    written
}

/// Why a brain snapshot could not be had.
#[derive(Debug, Clone, PartialEq)]
pub enum SnapshotError {
    /// The session has no such robot (why, with its robots).
    NoRobot(String),
    /// The robot's brain could not give one (a remote brain that did not answer, or refused).
    Unavailable(String),
}

/// One live session as the API holds it: a command channel to its thread, its status mirror and
/// its live stream.
pub struct SessionHandle {
    id: String,
    /// Robots of this session whose brains are remote.
    remote_brains: usize,
    /// `None`: a session that could not be restored (it answers only with its status).
    commands: Option<mpsc::Sender<Envelope>>,
    shared: Arc<Shared>,
    reply_timeout: Duration,
    shutdown: watch::Receiver<bool>,
}

impl SessionHandle {
    /// A session of the data dir that cannot be restored: listed, `failed` with `why`, and
    /// good only for `DELETE`.
    fn broken(id: &str, why: String) -> SessionHandle {
        let info = SessionInfo {
            id: id.to_string(),
            preset: String::new(),
            seed: 0,
            attach_key: String::new(),
            status: Status::Failed,
            reason: why.clone(),
            tick: 0,
            rewards: 0,
            robots: Vec::new(),
            colours: Vec::new(),
            until: None,
            max_ticks: None,
            stopped_by: None,
            error: Some(why),
            not_durable: None,
            signals: 0,
            division_of_labour: false,
            brains: BTreeMap::new(),
            remote: None,
            pace: None,
        };
        SessionHandle {
            id: id.to_string(),
            remote_brains: 0,
            commands: None,
            shared: Arc::new(Shared::new(info, 1)),
            reply_timeout: Duration::ZERO,
            shutdown: watch::channel(false).1,
        }
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    /// Tell the session's thread to stop after its tick in flight.
    fn stop(&self, reason: StopReason, write_to: Option<PathBuf>) {
        // A replay in progress looks at this between two ticks: it stops at once.
        self.shared
            .stopping
            .store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(c) = &self.commands {
            let _ = c.send(Command::Stop { reason, write_to }.into());
        }
    }

    /// Whether the session's thread is replaying its journal.
    pub fn restoring(&self) -> bool {
        self.commands.is_some() && self.shared.info().reason.starts_with(driver::RESTORING)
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
        // A step has no time limit (it answers when its ticks are done), so one sent while the
        // journal is replayed would wait for the whole replay: refuse it now, unapplied.
        if self.restoring() {
            return Err(HostError::Busy(self.id.clone()));
        }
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

    /// `robot`'s brain snapshot (with the trace of neuron `trace_of`). A remote brain is asked
    /// by the session's thread, which does not wait for it: the answer is awaited here, within
    /// `remote::STATE_TIMEOUT`, so a brain that holds the query stalls only this request.
    pub async fn brain_snapshot(
        &self,
        robot: String,
        trace_of: Option<String>,
    ) -> Result<Result<swarmstep_proto::BrainSnapshot, SnapshotError>, HostError> {
        let read = self
            .request(
                |reply| Command::Snapshot {
                    robot,
                    trace_of,
                    reply,
                },
                Some(self.reply_timeout),
            )
            .await?;
        Ok(match read {
            BrainRead::NoRobot(why) => Err(SnapshotError::NoRobot(why)),
            BrainRead::Ready(r) => r.map_err(SnapshotError::Unavailable),
            BrainRead::Asked(ticket) => ticket.snapshot().await.map_err(SnapshotError::Unavailable),
        })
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
        let Some(commands) = &self.commands else {
            return Err(HostError::WrongState(format!(
                "session {} could not be restored ({}); DELETE /v1/sessions/{} removes it",
                self.id,
                self.info().reason,
                self.id
            )));
        };
        let (tx, mut rx) = oneshot::channel();
        let handoff = timeout.map(|_| Handoff::default());
        let envelope = Envelope {
            handoff: handoff.clone(),
            command: make(tx),
        };
        if commands.send(envelope).is_err() {
            return Err(self.gone());
        }
        let answer = match (timeout, handoff) {
            (Some(d), Some(handoff)) => match tokio::time::timeout(d, &mut rx).await {
                Ok(answer) => answer,
                // Given up before the thread took it: it never will, so the request is refused
                // for real. Taken meanwhile: the thread is at it, wait for its answer.
                Err(_) if handoff.cancel() => return Err(HostError::Busy(self.id.clone())),
                Err(_) => rx.await,
            },
            _ => rx.await,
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
