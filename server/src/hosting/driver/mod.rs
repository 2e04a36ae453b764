//! The thread that owns one session's `Experiment`: it reads commands between ticks, advances the
//! experiment (`Experiment::begin_tick`/`finish_tick`, the one code path for stepping and
//! free-running, local or remote), records numbered events and journals its ground state. By
//! concern: [`commands`] (the command loop: step, run, pause, reset, signal, pace), [`pace`]
//! (when a paced run's next tick is due), [`remote_host`] (links to remote brains), [`shared`]
//! (what the thread publishes for readers), [`status`] (the status mirror), [`replay`]
//! (durability).
//!
//! *Invariant*: the experiment is touched only by this thread; everything readers see is what it
//! publishes into [`Shared`].

use super::events::{EVENT_LOG_CAP, EventLog};
use super::{HostError, SeqEvent, SessionInfo, StepOutcome, Until};
use crate::session::{Experiment, ExperimentError};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};
use std::time::{Duration, Instant};
use swarmstep_proto::{ScenarioConfig, SignalRecord};
use tokio::sync::oneshot;

mod commands;
mod pace;
mod remote_host;
mod replay;
mod shared;
mod status;

pub(crate) use remote_host::{RemoteHost, RemoteSide};
pub(crate) use replay::{Plan, RESTORING};
pub(crate) use shared::Shared;
pub use shared::{PublishedBrain, frame_of};

/// How often a session with remote brains looks for attaches while idle, and retries a tick
/// that waits for a brain.
const POLL: Duration = Duration::from_millis(20);

pub(crate) type Reply<T> = oneshot::Sender<Result<T, HostError>>;
pub(crate) type QueryFn = Box<dyn FnOnce(&Experiment, &EventLog) + Send>;

/// Why a driver stops for good.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StopReason {
    Deleted,
    Shutdown,
}

/// A request to a session's thread. Every reply goes back on its own oneshot channel.
pub(crate) enum Command {
    Step {
        ticks: u64,
        reply: Reply<StepOutcome>,
    },
    Run {
        until: Until,
        max_ticks: Option<u64>,
        /// Real-time pacing: robot steps per `step_seconds` of wall time (`None`: unpaced).
        pace: Option<f64>,
        reply: Reply<SessionInfo>,
    },
    /// Change the pace of the run in progress (`None`: unpaced from now on).
    Pace {
        pace: Option<f64>,
        reply: Reply<SessionInfo>,
    },
    Pause {
        reply: Reply<SessionInfo>,
    },
    /// Back to tick 0 of the same config, under `seed` if given (else the session's seed).
    Reset {
        seed: Option<u64>,
        reply: Reply<SessionInfo>,
    },
    Signal {
        value: f32,
        robots: Vec<String>,
        at_tick: Option<u64>,
        reply: Reply<SignalRecord>,
    },
    /// Read the experiment on its own thread (summaries, exports).
    Query(QueryFn),
    /// A robot's brain snapshot (with the trace of neuron `trace_of`): a local brain's at once,
    /// a remote brain's as a state query whose answer is awaited off the thread.
    Snapshot {
        robot: String,
        trace_of: Option<String>,
        reply: Reply<BrainRead>,
    },
    /// End the thread after the tick in flight; with `write_to`, write the session's ground state
    /// and summary there first.
    Stop {
        reason: StopReason,
        write_to: Option<PathBuf>,
    },
}

/// What the session's thread gives for a brain snapshot.
pub(crate) enum BrainRead {
    /// The session has no such robot: why, with its robots.
    NoRobot(String),
    /// A local brain's snapshot, or why none could be had.
    Ready(Result<swarmstep_proto::BrainSnapshot, String>),
    /// A remote brain's snapshot, asked and not answered yet.
    Asked(crate::remote::StateTicket),
}

/// A command as the channel carries it, with the handoff of the request that sent it when that
/// request may give up waiting.
pub(crate) struct Envelope {
    pub handoff: Option<Handoff>,
    pub command: Command,
}

impl From<Command> for Envelope {
    fn from(command: Command) -> Envelope {
        Envelope {
            handoff: None,
            command,
        }
    }
}

/// A request's command handed off to the session's thread: the thread takes it before it acts
/// on the command, and the request cancels it when it gives up waiting. Whichever comes first
/// wins, so a request answered `busy` was never applied and never will be. (Not a brain's claim
/// of robots: that is `proto::remote::Claim`.)
#[derive(Debug, Clone, Default)]
pub(crate) struct Handoff(Arc<AtomicU8>);

const PENDING: u8 = 0;
const TAKEN: u8 = 1;
const CANCELLED: u8 = 2;

impl Handoff {
    /// The thread's side: `false` if the request gave up (drop the command).
    pub fn take(&self) -> bool {
        self.0
            .compare_exchange(PENDING, TAKEN, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
    }

    /// The request's side: `false` if the thread already acts on it (wait for its answer).
    pub fn cancel(&self) -> bool {
        self.0
            .compare_exchange(PENDING, CANCELLED, Ordering::AcqRel, Ordering::Acquire)
            .is_ok()
    }
}

enum Job {
    Step {
        target: u64,
        start: u64,
        events: Vec<SeqEvent>,
        reply: Reply<StepOutcome>,
    },
    Run {
        until: Until,
        max_ticks: Option<u64>,
        /// Wall-clock pacing of the run; never part of its ground state.
        pacer: Option<pace::Pacer>,
    },
}

/// Status while no job runs.
enum Rest {
    Paused(String),
    Finished(Until, String),
    Failed(String),
}

/// The hosting layer joins the two: the remote side records the digest, the session asks it.
impl crate::session::RemoteRecord for crate::remote::RecordedDigest {
    fn digest_at(&self, tick: u64) -> Result<String, String> {
        crate::remote::RecordedDigest::digest_at(self, tick)
    }
}

/// Build the experiment: remote robots get their record from `remote` (a `BrainSlot::Remote`); the history keeps at most
/// `history_limit` values per series (`swarmstep serve --history-limit`).
pub(super) fn build(
    remote: Option<&RemoteHost>,
    history_limit: usize,
    config: ScenarioConfig,
    seed: u64,
) -> Result<Experiment, ExperimentError> {
    let mut exp = match remote {
        Some(host) => Experiment::with_remote(config, seed, |robot| host.record_of(robot))?,
        None => Experiment::new(config, seed)?,
    };
    exp.limit_history(history_limit);
    Ok(exp)
}

struct Driver {
    id: String,
    /// Values kept per recorded series (`swarmstep serve --history-limit`).
    history_limit: usize,
    remote: Option<RemoteHost>,
    exp: Experiment,
    shared: Arc<Shared>,
    log: EventLog,
    job: Option<Job>,
    rest: Rest,
    last_frame: Option<Instant>,
    /// With a data dir: the session's journal (`hosting::journal`) and whether it can be
    /// written.
    durable: Option<replay::Durable>,
    /// Ticks run since the journal last recorded how far the session is.
    since_advance: u64,
    /// While a journal is replayed: what the status says (`restoring…`, and how far it is).
    replaying: Option<String>,
    /// The last tick the journal being replayed names, and when the replay last showed its
    /// progress.
    replay_last: u64,
    replay_shown: Instant,
}

/// Start the thread of a new session. It builds the experiment (reported on `ready`), then serves
/// `commands` until told to stop or until every sender is gone.
#[allow(clippy::too_many_arguments)]
pub(crate) fn spawn(
    id: &str,
    config: ScenarioConfig,
    seed: u64,
    shared: Arc<Shared>,
    commands: Receiver<Envelope>,
    ready: oneshot::Sender<Result<(), HostError>>,
    side: RemoteSide,
    plan: Plan,
    nice: i32,
    history_limit: usize,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let id = id.to_string();
    std::thread::Builder::new()
        .name(format!("session-{id}"))
        .spawn(move || {
            super::priority::lower_current_thread(nice);
            let remote = match RemoteHost::start(&id, &config, seed, &side) {
                Ok(r) => r,
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            let built = catch_unwind(AssertUnwindSafe(|| {
                build(remote.as_ref(), history_limit, config, seed)
            }));
            let exp = match built {
                Ok(Ok(exp)) => exp,
                Ok(Err(e)) => {
                    let _ = ready.send(Err(build_error(e)));
                    return;
                }
                Err(panic) => {
                    let _ = ready.send(Err(HostError::Internal(format!(
                        "building the experiment panicked: {}",
                        panic_message(&panic)
                    ))));
                    return;
                }
            };
            let (durable, recovered) = match replay::open(plan, &id) {
                Ok(j) => j,
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            let mut driver = Driver {
                durable,
                since_advance: 0,
                replaying: recovered.as_ref().map(|_| replay::RESTORING.to_string()),
                replay_last: 0,
                replay_shown: Instant::now(),
                exp,
                shared,
                log: EventLog::new(EVENT_LOG_CAP),
                job: None,
                // A restored session says so from its first mirror on, not "created".
                rest: Rest::Paused(
                    if recovered.is_some() {
                        replay::RESTORING
                    } else {
                        "created"
                    }
                    .into(),
                ),
                last_frame: None,
                id,
                history_limit,
                remote,
            };
            driver.mirror();
            let _ = ready.send(Ok(()));
            if let Some(r) = recovered
                && !driver.replay(r)
            {
                // Stopped in the middle of its replay: nothing was written, so the next start
                // replays the same journal.
                return;
            }
            driver.serve(commands);
        })
}

/// An error building an experiment, named after the request field that caused it.
fn build_error(e: ExperimentError) -> HostError {
    match e {
        ExperimentError::Config(c) => HostError::Invalid {
            field: format!("config.{}", c.field),
            message: c.message,
        },
        ExperimentError::Brain { robot, message } => HostError::Invalid {
            field: "config.brain".into(),
            message: format!("robot {robot}: {message}"),
        },
        ExperimentError::Sim(e) => HostError::Invalid {
            field: "config".into(),
            message: e.to_string(),
        },
        ExperimentError::Signal(m) => HostError::Internal(m),
    }
}

pub(super) fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

impl Driver {
    fn serve(mut self, commands: Receiver<Envelope>) {
        loop {
            // Idle: sleep until asked. Busy: look for a command between every two ticks, so
            // that queries, signals and pauses wait for at most one tick. A paced run waits for
            // its next tick on the channel, so a command is answered at once, not after the wait.
            self.liveliness();
            let paced_wait = self.paced_wait();
            let command = if self.remote.is_some() && (self.job.is_none() || self.stalled()) {
                // Remote brains attach while idle, and a stalled tick is retried: poll.
                match commands.recv_timeout(POLL) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            } else if let Some(wait) = paced_wait {
                // Remote brains' liveliness is looked at every POLL meanwhile.
                let wait = if self.remote.is_some() {
                    wait.min(POLL)
                } else {
                    wait
                };
                match commands.recv_timeout(wait) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            } else if self.job.is_some() {
                match commands.try_recv() {
                    Ok(c) => Some(c),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return,
                }
            } else {
                match commands.recv() {
                    Ok(c) => Some(c),
                    Err(_) => return,
                }
            };
            // A request that gave up waiting (answered `busy`) is dropped here, unapplied.
            let command = match command {
                Some(Envelope {
                    handoff: Some(h), ..
                }) if !h.take() => continue,
                Some(e) => Some(e.command),
                None => None,
            };
            match command {
                Some(Command::Stop { reason, write_to }) => {
                    self.stop(reason, write_to.as_deref());
                    return;
                }
                Some(c) => self.handle(c),
                None if self.paced_wait().is_none() => self.advance(),
                None => {}
            }
        }
    }

    /// How long a paced run waits for its next tick (`None`: due now, or not paced).
    fn paced_wait(&self) -> Option<Duration> {
        match &self.job {
            Some(Job::Run { pacer: Some(p), .. }) => p.wait(Instant::now()),
            _ => None,
        }
    }
}

/// The session's ground state (config, seed, tick, signal log) and its summary, as files that
/// `swarmstep run --config config.json --signals signals.json --seed S --max-ticks T` replays.
pub(crate) fn write_ground_state(
    exp: &Experiment,
    info: &SessionInfo,
    dir: &Path,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let write = |name: &str, value: serde_json::Result<String>| -> std::io::Result<()> {
        let text = value.map_err(std::io::Error::other)?;
        std::fs::write(dir.join(name), text + "\n")
    };
    write("config.json", serde_json::to_string_pretty(exp.config()))?;
    write("signals.json", serde_json::to_string_pretty(exp.signals()))?;
    write(
        "session.json",
        serde_json::to_string_pretty(&serde_json::json!({
            "id": info.id,
            "preset": info.preset,
            "seed": exp.seed(),
            "tick": exp.tick(),
            "rewards": exp.rewards(),
            "status": info.status,
            "reason": info.reason,
            "signals": exp.signals().len(),
        })),
    )?;
    write("summary.json", serde_json::to_string_pretty(&exp.summary()))?;
    Ok(())
}
