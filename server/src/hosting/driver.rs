//! The thread that owns one session's `Experiment`: it reads commands between ticks, advances the
//! experiment with `Experiment::step` (the one code path for stepping and free-running), records
//! numbered events, publishes the live stream and mirrors its status for the registry.

use super::events::{EVENT_LOG_CAP, EventLog, SeqEvent};
use super::{
    BrainStatus, Deadline, HostError, RemoteOptions, SessionInfo, Status, StreamItem, Until,
};
use crate::remote::{Answer, Check, CheckState, Link, LinkEvent, RemoteBrain};
use crate::session::{Experiment, ExperimentError, PendingTick, robot_seed};
use serde::Serialize;
use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::remote::BrainSetup;
use swarmstep_proto::{BrainSnapshot, Event, MotorCommand, PROTOCOL_VERSION};
use swarmstep_proto::{ScenarioConfig, SignalRecord, WorldSnapshot};
use tokio::sync::{broadcast, oneshot};
use utoipa::ToSchema;

/// The live stream carries at most one tick frame per this interval (about 20 Hz): enough for a
/// page to animate, and a free-running session does not spend its time serialising worlds.
const FRAME_INTERVAL: Duration = Duration::from_millis(50);

/// How often a session with remote brains looks for attaches while idle, and retries a tick
/// that waits for a brain.
const POLL: Duration = Duration::from_millis(20);

/// Pause before a failed attach check of a brain whose liveliness token is there is tried again.
const CHECK_RETRY: Duration = Duration::from_millis(200);

mod replay;
use super::journal::Entry;
pub(crate) use replay::{Plan, RESTORING};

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
        reply: Reply<SessionInfo>,
    },
    Pause {
        reply: Reply<SessionInfo>,
    },
    Reset {
        reply: Reply<SessionInfo>,
    },
    Signal {
        value: f32,
        robots: Vec<String>,
        at_tick: Option<u64>,
        reply: Reply<SignalRecord>,
    },
    /// Read the experiment on its own thread (snapshots, summaries, exports).
    Query(QueryFn),
    /// End the thread after the tick in flight; with `write_to`, write the session's ground state
    /// and summary there first.
    Stop {
        reason: StopReason,
        write_to: Option<PathBuf>,
    },
}

/// What the session's thread shares with the API: never the world itself, only a status mirror,
/// the sending side of the live stream and the snapshots it publishes for the API.
pub(crate) struct Shared {
    pub info: Mutex<SessionInfo>,
    pub stream: broadcast::Sender<StreamItem>,
    /// Local robots whose brain state the API asked for, and when it last did.
    pub watched: Mutex<BTreeMap<String, Instant>>,
    /// When the API last asked for the world.
    pub world_watched: Mutex<Option<Instant>>,
    /// Snapshots of the watched brains and world at the last tick boundary.
    pub published: Mutex<Published>,
}

/// Snapshots taken by the session's thread at the end of tick `tick - 1` (the state in which
/// the session stands at `tick`): of the brains of the robots the API watches, and of the world
/// if the API watches it.
#[derive(Debug, Default)]
pub(crate) struct Published {
    pub tick: u64,
    pub brains: BTreeMap<String, Arc<PublishedBrain>>,
    pub world: Option<Arc<WorldSnapshot>>,
}

/// One robot's published brain state, and its JSON rendering made once by the first reader
/// that needs it (every later reader of the same publication shares the bytes).
#[derive(Debug)]
pub struct PublishedBrain {
    pub snapshot: BrainSnapshot,
    rendered: std::sync::OnceLock<bytes::Bytes>,
}

impl PublishedBrain {
    /// `render(&snapshot)`, computed at most once per publication.
    pub fn rendered(&self, render: impl FnOnce(&BrainSnapshot) -> bytes::Bytes) -> bytes::Bytes {
        self.rendered.get_or_init(|| render(&self.snapshot)).clone()
    }
}

/// A robot stays watched (its snapshot taken after every tick) this long after the API last
/// read it.
const WATCH_FOR: Duration = Duration::from_secs(1);

impl Shared {
    pub fn new(info: SessionInfo, stream_capacity: usize) -> Shared {
        Shared {
            info: Mutex::new(info),
            stream: broadcast::channel(stream_capacity).0,
            watched: Mutex::new(BTreeMap::new()),
            world_watched: Mutex::new(None),
            published: Mutex::new(Published::default()),
        }
    }

    pub fn info(&self) -> SessionInfo {
        self.info.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The published snapshot of `robot`'s brain if it is the state the session stands in now
    /// (taken after the session's last tick, and nothing else changed since); either way
    /// `robot` is watched from now on, so the next ticks publish it.
    pub fn published_brain(&self, robot: &str) -> Option<Arc<PublishedBrain>> {
        let tick = {
            let info = lock(&self.info);
            if !info.robots.iter().any(|r| r == robot) {
                return None;
            }
            info.tick
        };
        {
            // The robot's name is allocated only the first time it is watched.
            let mut watched = lock(&self.watched);
            match watched.get_mut(robot) {
                Some(at) => *at = Instant::now(),
                None => {
                    watched.insert(robot.to_string(), Instant::now());
                }
            }
        }
        let published = lock(&self.published);
        (published.tick == tick)
            .then(|| published.brains.get(robot).cloned())
            .flatten()
    }

    /// The published world if it is the state the session stands in now, like
    /// [`Shared::published_brain`]; the world is watched from now on.
    pub fn published_world(&self) -> Option<Arc<WorldSnapshot>> {
        let tick = lock(&self.info).tick;
        *lock(&self.world_watched) = Some(Instant::now());
        let published = lock(&self.published);
        (published.tick == tick)
            .then(|| published.world.clone())
            .flatten()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The answer to `POST /v1/sessions/{id}/step`.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct StepOutcome {
    /// The session's tick after the step.
    pub tick: u64,
    /// Ticks this request advanced (fewer than asked only if it was interrupted).
    pub ticks: u64,
    pub rewards: u32,
    /// Events of those ticks, in order.
    pub events: Vec<SeqEvent>,
    /// Why the step ended early (`paused`, `deleted`, `shutdown`), if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<String>,
    pub session: SessionInfo,
}

/// One frame of the live stream: the world after a tick and every robot's module biases.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TickFrame {
    pub tick: u64,
    pub rewards: u32,
    pub world: WorldSnapshot,
    /// `bias[robot][colour]`.
    pub bias: BTreeMap<String, BTreeMap<String, f64>>,
    /// Colours above I_ina, per robot.
    pub active_colours: BTreeMap<String, Vec<String>>,
}

/// The frame of `exp` as it stands.
pub fn frame_of(exp: &Experiment) -> TickFrame {
    let colours = exp.world().colours();
    let robots = exp.world().robot_ids();
    let bias = robots
        .iter()
        .zip(exp.biases())
        .map(|(r, b)| {
            (
                r.clone(),
                colours.iter().cloned().zip(b.iter().copied()).collect(),
            )
        })
        .collect();
    let active_colours = robots
        .iter()
        .zip(exp.active_colours())
        .map(|(r, ks)| (r.clone(), ks.iter().map(|&k| colours[k].clone()).collect()))
        .collect();
    TickFrame {
        tick: exp.tick(),
        rewards: exp.rewards(),
        world: exp.world().snapshot(),
        bias,
        active_colours,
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
    },
}

/// Status while no job runs.
enum Rest {
    Paused(String),
    Finished(Until, String),
    Failed(String),
}

/// What a session needs to host remote brains.
pub(crate) struct RemoteSide {
    pub zenoh: Option<zenoh::Session>,
    pub options: RemoteOptions,
    /// The session's attach key.
    pub key: String,
}

/// Build the experiment: remote robots get a [`RemoteBrain`] stand-in.
fn build(
    id: &str,
    zenoh: Option<&zenoh::Session>,
    key: &str,
    config: ScenarioConfig,
    seed: u64,
) -> Result<Experiment, ExperimentError> {
    match zenoh {
        Some(z) => Experiment::with_remote(config, seed, |robot, _| {
            Box::new(RemoteBrain::new(z, id, robot, key))
        }),
        None => Experiment::new(config, seed),
    }
}

/// Round trips kept per robot for the percentiles.
const RTT_WINDOW: usize = 1024;

/// One remote robot's link state.
#[derive(Default)]
struct RobotLink {
    status: BrainStatus,
    /// A liveliness token of the robot's brain is there (attached once the check passes).
    present: bool,
    /// The attach check in flight.
    check: Option<Check>,
    /// When to start the next attach check of a present, unattached brain.
    next_check: Option<Instant>,
    /// Whether any brain has attached yet (the session starts only when every one has).
    ever_attached: bool,
    last: Option<MotorCommand>,
    rtts: VecDeque<f64>,
}

/// The remote brains of a session.
struct RemoteHost {
    link: Link,
    events: Receiver<LinkEvent>,
    options: RemoteOptions,
    robots: BTreeMap<String, RobotLink>,
    /// The tick in flight: its frames and the commands in so far.
    pending: Option<(PendingTick, BTreeMap<String, MotorCommand>)>,
    /// The commands the last tick applied (for the journal).
    applied: Option<(u64, BTreeMap<String, MotorCommand>)>,
    /// Why the tick in flight waits, if it does.
    stall: Option<String>,
    /// The session's tick, for setup replies.
    tick: Arc<AtomicU64>,
}

impl RemoteHost {
    fn start(
        id: &str,
        config: &ScenarioConfig,
        seed: u64,
        side: &RemoteSide,
    ) -> Result<Option<RemoteHost>, HostError> {
        let remote: Vec<(usize, String)> = config
            .robots
            .iter()
            .enumerate()
            .filter(|(_, r)| config.brain_host(&r.id) == swarmstep_proto::config::BrainHost::Remote)
            .map(|(i, r)| (i, r.id.clone()))
            .collect();
        if remote.is_empty() {
            return Ok(None);
        }
        let Some(zenoh) = &side.zenoh else {
            return Err(HostError::Invalid {
                field: "config.brains".into(),
                message: "remote brains need the server's Zenoh side; start `swarmstep serve --zenoh ENDPOINT`".into(),
            });
        };
        let tick = Arc::new(AtomicU64::new(0));
        let setups: BTreeMap<String, BrainSetup> = remote
            .iter()
            .map(|(i, r)| {
                (
                    r.clone(),
                    BrainSetup {
                        protocol_version: PROTOCOL_VERSION,
                        session: id.to_string(),
                        robot: r.clone(),
                        index: *i,
                        seed: robot_seed(seed, *i),
                        colours: config.colours().to_vec(),
                        brain: config.brain.clone(),
                        tick: 0,
                    },
                )
            })
            .collect();
        let now = tick.clone();
        let (tx, events) = std::sync::mpsc::channel();
        let link = Link::declare(
            zenoh,
            id,
            &side.key,
            move |robot| {
                let mut s = setups.get(robot)?.clone();
                s.tick = now.load(Ordering::Relaxed);
                Some(s)
            },
            tx,
        )
        .map_err(|e| HostError::Internal(e.to_string()))?;
        Ok(Some(RemoteHost {
            link,
            events,
            options: side.options,
            robots: remote
                .into_iter()
                .map(|(_, r)| (r, RobotLink::default()))
                .collect(),
            pending: None,
            applied: None,
            stall: None,
            tick,
        }))
    }

    /// Robots whose brain has never attached.
    fn never_attached(&self) -> Vec<&str> {
        self.robots
            .iter()
            .filter(|(_, l)| !l.ever_attached)
            .map(|(r, _)| r.as_str())
            .collect()
    }

    /// Try to close the tick in flight: None while it waits (`stall` says why).
    fn tick(&mut self, exp: &mut Experiment) -> Option<Result<Vec<Event>, ExperimentError>> {
        let missing = self.never_attached();
        if !missing.is_empty() {
            self.stall = Some(format!("waiting for the brains of {missing:?} to attach"));
            return None;
        }
        let options = self.options;
        let (pending, got) = self
            .pending
            .get_or_insert_with(|| (exp.begin_tick(), BTreeMap::new()));
        let tick = pending.tick;
        let ask: Vec<&swarmstep_proto::SensorFrame> = pending
            .frames
            .iter()
            .filter(|f| {
                !got.contains_key(&f.robot)
                    && self.robots.get(&f.robot).is_some_and(|l| l.status.attached)
            })
            .collect();
        let answers = if ask.is_empty() {
            Vec::new()
        } else {
            self.link
                .exchange(&ask, Duration::from_millis(options.timeout_ms.max(1)))
        };
        for x in answers {
            let Some(l) = self.robots.get_mut(&x.robot) else {
                continue;
            };
            l.status.rejected_key += x.wrong_key;
            match x.answer {
                Answer::Command(cmd) => {
                    l.status.replies += 1;
                    if l.rtts.len() == RTT_WINDOW {
                        l.rtts.pop_front();
                    }
                    l.rtts.push_back(x.rtt.as_secs_f64() * 1e3);
                    l.last = Some(cmd.clone());
                    got.insert(x.robot, cmd);
                }
                Answer::Timeout | Answer::NoBrain => {
                    l.status.timeouts += 1;
                    l.status.last_error = Some(format!(
                        "no command for tick {tick} within {} ms",
                        options.timeout_ms
                    ));
                }
                Answer::Rejected(why) => {
                    l.status.rejects += 1;
                    l.status.last_error = Some(format!("tick {tick}: {why}"));
                }
                Answer::WrongKey(why) => {
                    l.status.last_error = Some(format!("tick {tick}: {why}"));
                }
            }
        }
        let mut waiting = Vec::new();
        for (robot, l) in &mut self.robots {
            if got.contains_key(robot) {
                continue;
            }
            let why = if l.status.attached {
                l.status.last_error.clone().unwrap_or_default()
            } else {
                format!("its brain detached; no brain serves tick {tick}")
            };
            match options.deadline {
                Deadline::Wait => waiting.push(format!("{robot} ({why})")),
                Deadline::Hold => {
                    l.status.holds += 1;
                    let mut cmd = l
                        .last
                        .clone()
                        .unwrap_or_else(|| MotorCommand::stopped(tick, robot));
                    cmd.tick = tick;
                    got.insert(robot.clone(), cmd);
                }
                Deadline::Fail => {
                    self.pending = None;
                    return Some(Err(ExperimentError::Brain {
                        robot: robot.clone(),
                        message: format!("missed its deadline at tick {tick} (policy fail): {why}"),
                    }));
                }
            }
        }
        if !waiting.is_empty() {
            self.stall = Some(format!(
                "tick {tick} waits for the brain of {}",
                waiting.join(", ")
            ));
            return None;
        }
        self.stall = None;
        let (pending, got) = self.pending.take()?;
        self.applied = Some((pending.tick, got.clone()));
        Some(exp.finish_tick(pending, got))
    }

    fn fill(&self, info: &mut SessionInfo) {
        info.remote = Some(self.options);
        info.brains = self
            .robots
            .iter()
            .map(|(r, l)| {
                let mut s = l.status.clone();
                let mut v: Vec<f64> = l.rtts.iter().copied().collect();
                v.sort_by(f64::total_cmp);
                let at = |q: f64| {
                    v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                        .copied()
                };
                s.rtt_p50_ms = at(0.5);
                s.rtt_p99_ms = at(0.99);
                (r.clone(), s)
            })
            .collect();
    }
}

struct Driver {
    id: String,
    zenoh: Option<zenoh::Session>,
    remote: Option<RemoteHost>,
    exp: Experiment,
    shared: Arc<Shared>,
    log: EventLog,
    job: Option<Job>,
    rest: Rest,
    last_frame: Option<Instant>,
    /// With a data dir: the session's journal (`hosting::journal`).
    journal: Option<super::journal::Journal>,
    /// Ticks run since the journal last recorded how far the session is.
    since_advance: u64,
}

/// Start the thread of a new session. It builds the experiment (reported on `ready`), then serves
/// `commands` until told to stop or until every sender is gone.
#[allow(clippy::too_many_arguments)]
pub(crate) fn spawn(
    id: &str,
    config: ScenarioConfig,
    seed: u64,
    shared: Arc<Shared>,
    commands: Receiver<Command>,
    ready: oneshot::Sender<Result<(), HostError>>,
    side: RemoteSide,
    plan: Plan,
    nice: i32,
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
            let zenoh = side.zenoh.clone();
            let built = catch_unwind(AssertUnwindSafe(|| {
                build(&id, zenoh.as_ref(), &side.key, config, seed)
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
            let (journal, recovered) = match replay::open(plan) {
                Ok(j) => j,
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            let mut driver = Driver {
                journal,
                since_advance: 0,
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
                zenoh,
                remote,
            };
            driver.mirror();
            let _ = ready.send(Ok(()));
            if let Some(r) = recovered {
                driver.replay(r);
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

fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

impl Driver {
    fn serve(mut self, commands: Receiver<Command>) {
        loop {
            // Idle: sleep until asked. Busy: look for a command between every two ticks, so
            // that queries, signals and pauses wait for at most one tick.
            self.liveliness();
            let command = if self.remote.is_some() && (self.job.is_none() || self.stalled()) {
                // Remote brains attach while idle, and a stalled tick is retried: poll.
                match commands.recv_timeout(POLL) {
                    Ok(c) => Some(c),
                    Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
                    Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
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
            match command {
                Some(Command::Stop { reason, write_to }) => {
                    self.stop(reason, write_to.as_deref());
                    return;
                }
                Some(c) => self.handle(c),
                None => self.advance(),
            }
        }
    }

    fn handle(&mut self, command: Command) {
        match command {
            Command::Step { ticks, reply } => match self.startable("step") {
                Ok(()) => {
                    let start = self.exp.tick();
                    self.job = Some(Job::Step {
                        target: start + ticks,
                        start,
                        events: Vec::new(),
                        reply,
                    });
                    self.changed();
                }
                Err(e) => {
                    let _ = reply.send(Err(e));
                }
            },
            Command::Run {
                until,
                max_ticks,
                reply,
            } => {
                let r = self
                    .startable("run")
                    .and_then(|()| self.check_run(until, max_ticks))
                    .and_then(|()| {
                        if !self.note(Entry::Run { until, max_ticks }) {
                            return Err(HostError::SessionFailed(self.reason()));
                        }
                        self.job = Some(Job::Run { until, max_ticks });
                        self.changed();
                        Ok(self.info())
                    });
                let _ = reply.send(r);
            }
            Command::Pause { reply } => {
                let r = match self.job.take() {
                    None => Err(HostError::WrongState(format!(
                        "session is {} ({}), not running: there is nothing to pause",
                        status_word(self.status()),
                        self.reason()
                    ))),
                    Some(job @ Job::Step { .. }) => {
                        self.job = Some(job);
                        self.finish_step(Some("paused"));
                        Ok(self.info())
                    }
                    Some(Job::Run { .. }) => {
                        let reason = format!("paused by request at tick {}", self.exp.tick());
                        let tick = self.exp.tick();
                        if self.note(Entry::Advanced { tick })
                            && self.note(Entry::Paused {
                                reason: reason.clone(),
                            })
                        {
                            self.rest = Rest::Paused(reason);
                            self.changed();
                            Ok(self.info())
                        } else {
                            Err(HostError::SessionFailed(self.reason()))
                        }
                    }
                };
                let _ = reply.send(r);
            }
            Command::Reset { reply } => {
                let r = if self.job.is_some() {
                    Err(HostError::WrongState(format!(
                        "session is running ({}); POST /v1/sessions/{{id}}/pause first, then reset",
                        self.reason()
                    )))
                } else {
                    self.reset()
                };
                let _ = reply.send(r);
            }
            Command::Signal {
                value,
                robots,
                at_tick,
                reply,
            } => {
                let _ = reply.send(self.signal(value, robots, at_tick));
            }
            Command::Query(f) => {
                // A panicking query drops its reply channel (the caller sees an internal error);
                // the session itself goes on.
                let _ = catch_unwind(AssertUnwindSafe(|| f(&self.exp, &self.log)));
            }
            Command::Stop { .. } => {}
        }
    }

    /// Whether a step or run may start now.
    fn startable(&self, what: &str) -> Result<(), HostError> {
        if self.job.is_some() {
            return Err(HostError::WrongState(format!(
                "session is running ({}); wait for it, or POST /v1/sessions/{{id}}/pause, before you {what} it",
                self.reason()
            )));
        }
        // A finished session may go on (a step, or a run to a condition that does not hold
        // yet): training to 40 rewards, punishing, then training on is one experiment.
        match &self.rest {
            Rest::Paused(_) | Rest::Finished(..) => Ok(()),
            Rest::Failed(why) => Err(HostError::WrongState(format!(
                "session failed ({why}); POST /v1/sessions/{{id}}/reset to start it again"
            ))),
        }
    }

    fn check_run(&self, until: Until, max_ticks: Option<u64>) -> Result<(), HostError> {
        if self.exp.reached(until.into()) {
            return Err(HostError::WrongState(format!(
                "until: {until} is already reached (tick {}, {} rewards); ask for more, or POST /v1/sessions/{{id}}/reset to start again",
                self.exp.tick(),
                self.exp.rewards()
            )));
        }
        if let Some(m) = max_ticks
            && self.exp.tick() >= m
        {
            return Err(HostError::WrongState(format!(
                "max_ticks: the session is already at tick {}; give a larger max_ticks",
                self.exp.tick()
            )));
        }
        Ok(())
    }

    fn reset(&mut self) -> Result<SessionInfo, HostError> {
        let config = self.exp.config().clone();
        let seed = self.exp.seed();
        let (id, zenoh) = (self.id.clone(), self.zenoh.clone());
        let key = self.shared.info().attach_key;
        match catch_unwind(AssertUnwindSafe(|| {
            build(&id, zenoh.as_ref(), &key, config, seed)
        })) {
            Ok(Ok(exp)) => {
                if !self.note(Entry::Reset) {
                    return Err(HostError::SessionFailed(self.reason()));
                }
                self.exp = exp;
                self.unpublish();
                if let Some(host) = &mut self.remote {
                    host.pending = None;
                    host.stall = None;
                }
                self.log.clear();
                self.rest = Rest::Paused("reset".into());
                self.changed();
                Ok(self.info())
            }
            Ok(Err(e)) => {
                self.fail(format!("reset: {e}"));
                Err(HostError::SessionFailed(format!("reset: {e}")))
            }
            Err(p) => {
                let msg = format!("reset panicked: {}", panic_message(&p));
                self.fail(msg.clone());
                Err(HostError::SessionFailed(msg))
            }
        }
    }

    fn signal(
        &mut self,
        value: f32,
        robots: Vec<String>,
        at_tick: Option<u64>,
    ) -> Result<SignalRecord, HostError> {
        if let (None, Rest::Failed(why)) = (&self.job, &self.rest) {
            return Err(HostError::WrongState(format!(
                "session failed ({why}): a signal would never be delivered; POST /v1/sessions/{{id}}/reset first"
            )));
        }
        let next = self.exp.tick() + u64::from(self.in_flight());
        if let Some(t) = at_tick.filter(|&t| t < next && t >= self.exp.tick()) {
            return Err(HostError::Invalid {
                field: "at_tick".into(),
                message: format!(
                    "the frames of tick {t} are already with the remote brains; give {next} or later, or omit it"
                ),
            });
        }
        let record = SignalRecord {
            tick: at_tick.unwrap_or(next),
            value,
            robots,
        };
        match self.exp.inject(record.clone()) {
            Ok(()) => {
                let at = self.exp.tick();
                if !self.note(Entry::Signal {
                    at,
                    record: record.clone(),
                }) {
                    return Err(HostError::SessionFailed(self.reason()));
                }
                self.mirror();
                Ok(record)
            }
            Err(ExperimentError::Signal(msg)) => Err(match msg.split_once(": ") {
                Some((field, message)) if !field.contains(' ') => HostError::Invalid {
                    field: field.to_string(),
                    message: message.to_string(),
                },
                _ => HostError::Invalid {
                    field: "signal".into(),
                    message: msg,
                },
            }),
            Err(e) => Err(HostError::Internal(e.to_string())),
        }
    }

    /// One tick of the job in hand, or its end if its condition holds.
    fn advance(&mut self) {
        match &self.job {
            None => return,
            Some(Job::Step { target, .. }) if self.exp.tick() >= *target => {
                self.finish_step(None);
                return;
            }
            Some(Job::Run { until, max_ticks }) => {
                let (until, max_ticks) = (*until, *max_ticks);
                if self.exp.reached(until.into()) {
                    self.finish_run(
                        until,
                        format!("reached {until} at tick {}", self.exp.tick()),
                    );
                    return;
                }
                if let Some(m) = max_ticks.filter(|&m| self.exp.tick() >= m) {
                    self.finish_run(
                        Until::Ticks(m),
                        format!("reached max_ticks {m} before {until}"),
                    );
                    return;
                }
            }
            Some(Job::Step { .. }) => {}
        }
        let stalled = self.stalled();
        let stepped = catch_unwind(AssertUnwindSafe(|| match &mut self.remote {
            None => Some(self.exp.step()),
            Some(host) => host.tick(&mut self.exp),
        }));
        if self.stalled() != stalled {
            self.changed();
        }
        let stepped = match stepped {
            Ok(None) => {
                // A stalled tick's counters (timeouts, rejects) change with every retry.
                self.mirror();
                return;
            }
            Ok(Some(r)) => Ok(r),
            Err(p) => Err(p),
        };
        match stepped {
            Ok(Ok(events)) => {
                if let Some((tick, commands)) = self.remote.as_mut().and_then(|h| h.applied.take())
                    && !self.note(Entry::Commands { tick, commands })
                {
                    return;
                }
                self.note_progress(&events);
                for e in events {
                    let e = self.log.push(e);
                    self.note_event(&e);
                    if let Some(Job::Step { events, .. }) = &mut self.job {
                        events.push((*e).clone());
                    }
                    self.publish(StreamItem::Event(e));
                }
                self.publish_watched();
                self.mirror();
                self.maybe_frame();
            }
            Ok(Err(e)) => self.fail(format!("tick {}: {e}", self.exp.tick())),
            Err(p) => self.fail(format!(
                "tick {} panicked: {}",
                self.exp.tick(),
                panic_message(&p)
            )),
        }
    }

    fn finish_step(&mut self, interrupted: Option<&str>) {
        let Some(Job::Step {
            start,
            events,
            reply,
            ..
        }) = self.job.take()
        else {
            return;
        };
        let done = self.exp.tick() - start;
        let tick = self.exp.tick();
        if !self.note(Entry::Advanced { tick }) {
            let _ = reply.send(Err(HostError::SessionFailed(self.reason())));
            return;
        }
        self.rest = Rest::Paused(match interrupted {
            None => format!("stepped {done} ticks"),
            Some(why) => format!("{why} during a step, after {done} ticks"),
        });
        self.changed();
        let _ = reply.send(Ok(StepOutcome {
            tick: self.exp.tick(),
            ticks: done,
            rewards: self.exp.rewards(),
            events,
            interrupted: interrupted.map(str::to_string),
            session: self.info(),
        }));
    }

    fn finish_run(&mut self, by: Until, why: String) {
        self.job = None;
        let tick = self.exp.tick();
        if !(self.note(Entry::Advanced { tick })
            && self.note(Entry::Finished {
                by,
                reason: why.clone(),
            }))
        {
            return;
        }
        self.rest = Rest::Finished(by, why);
        self.changed();
    }

    fn fail(&mut self, message: String) {
        if let Some(Job::Step { reply, .. }) = self.job.take() {
            let _ = reply.send(Err(HostError::SessionFailed(message.clone())));
        }
        if self.journal.is_some() {
            let tick = self.exp.tick();
            self.note(Entry::Failed {
                tick,
                message: message.clone(),
            });
        }
        self.rest = Rest::Failed(message);
        self.unpublish();
        self.changed();
    }

    fn stop(&mut self, reason: StopReason, write_to: Option<&Path>) {
        let word = match reason {
            StopReason::Deleted => "deleted",
            StopReason::Shutdown => "shutdown",
        };
        match self.job {
            Some(Job::Step { .. }) => self.finish_step(Some(word)),
            Some(Job::Run { .. }) => {
                self.job = None;
                self.rest = Rest::Paused(format!("stopped by {word} at tick {}", self.exp.tick()));
                self.changed();
            }
            None => {}
        }
        // A delete is journalled by the registry before it is answered; a shutdown records how
        // far the session got.
        if reason == StopReason::Shutdown {
            let tick = self.exp.tick();
            self.note(Entry::Advanced { tick });
        }
        if let Some(dir) = write_to {
            match write_ground_state(&self.exp, &self.info(), dir) {
                Ok(()) => {
                    tracing::info!(session = %self.info().id, dir = %dir.display(), "wrote session state")
                }
                Err(e) => {
                    tracing::error!(session = %self.info().id, dir = %dir.display(), "writing session state: {e}")
                }
            }
        }
    }

    /// Whether a tick's frames are out to remote brains.
    fn in_flight(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.pending.is_some())
    }

    /// Whether the job waits for a remote brain.
    fn stalled(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.stall.is_some())
    }

    /// Why the session waits for brains, if it does.
    fn waiting(&self) -> Option<String> {
        let host = self.remote.as_ref()?;
        if self.job.is_some() {
            return host.stall.clone();
        }
        if !matches!(self.rest, Rest::Paused(_)) {
            return None;
        }
        let missing: Vec<&str> = host
            .robots
            .iter()
            .filter(|(_, l)| !l.status.attached)
            .map(|(r, _)| r.as_str())
            .collect();
        (!missing.is_empty()).then(|| format!("waiting for the brains of {missing:?} to attach"))
    }

    /// Take in attach/detach news from the link: a brain's liveliness token starts an attach
    /// check, a passed check attaches it, a token gone detaches it; attaches and detaches are
    /// recorded as events at the current tick.
    fn liveliness(&mut self) {
        let Some(host) = &mut self.remote else {
            return;
        };
        let tick = self.exp.tick();
        let now = Instant::now();
        let mut news = Vec::new();
        let mut counted = false;
        while let Ok(ev) = host.events.try_recv() {
            match ev {
                LinkEvent::SetupRefused { robot, why } => {
                    if let Some(link) = host.robots.get_mut(&robot) {
                        link.status.rejected_key += 1;
                        link.status.last_error = Some(why);
                        counted = true;
                    }
                }
                LinkEvent::Liveliness { robot, alive } => {
                    let Some(link) = host.robots.get_mut(&robot) else {
                        continue;
                    };
                    link.present = alive;
                    // A new brain, or the same one back after its link dropped: check it. A
                    // token gone detaches the brain; one more check finds out whether another
                    // token of the robot's brain (and a keyed brain behind it) is still there.
                    link.check = None;
                    link.next_check = Some(now);
                    if !alive && link.status.attached {
                        link.status.attached = false;
                        news.push(Event::BrainDetached { tick, robot });
                    }
                }
            }
        }
        for (robot, link) in &mut host.robots {
            if link.status.attached {
                continue;
            }
            if let Some(check) = &mut link.check {
                let state = host.link.poll_check(check);
                if state == CheckState::Pending {
                    continue;
                }
                link.status.rejected_key += check.wrong_key;
                counted |= check.wrong_key > 0;
                if state == CheckState::Passed {
                    link.status.attached = true;
                    link.ever_attached = true;
                    link.status.attached_at_tick = Some(tick);
                    news.push(Event::BrainAttached {
                        tick,
                        robot: robot.clone(),
                    });
                } else if link.present || check.wrong_key > 0 {
                    link.status.last_error = check.why.clone();
                    counted = true;
                }
                if state == CheckState::Failed && link.present {
                    link.next_check = Some(now + CHECK_RETRY);
                }
                link.check = None;
            } else if link.next_check.is_some_and(|t| now >= t) {
                link.next_check = None;
                match host.link.check(robot) {
                    Ok(c) => link.check = Some(c),
                    Err(e) => {
                        link.status.last_error = Some(format!("attach check of {robot}: {e}"));
                        if link.present {
                            link.next_check = Some(now + CHECK_RETRY);
                        }
                    }
                }
            }
        }
        if counted && news.is_empty() {
            self.mirror();
        }
        if news.is_empty() {
            return;
        }
        for e in news {
            tracing::info!(session = %self.id, "{e:?}");
            self.note(Entry::Event { event: e.clone() });
            let e = self.log.push(e);
            self.note_event(&e);
            if let Some(Job::Step { events, .. }) = &mut self.job {
                events.push((*e).clone());
            }
            self.publish(StreamItem::Event(e));
        }
        self.changed();
    }

    fn status(&self) -> Status {
        if self.waiting().is_some() {
            return Status::WaitingForBrains;
        }
        match (&self.job, &self.rest) {
            (Some(_), _) => Status::Running,
            (None, Rest::Paused(_)) => Status::Paused,
            (None, Rest::Finished(..)) => Status::Finished,
            (None, Rest::Failed(_)) => Status::Failed,
        }
    }

    fn reason(&self) -> String {
        if let Some(why) = self.waiting() {
            return why;
        }
        match (&self.job, &self.rest) {
            (Some(Job::Step { target, start, .. }), _) => {
                format!("stepping {} ticks, to tick {target}", target - start)
            }
            (
                Some(Job::Run {
                    until,
                    max_ticks: Some(m),
                }),
                _,
            ) => format!("running until {until} or tick {m}"),
            (
                Some(Job::Run {
                    until,
                    max_ticks: None,
                }),
                _,
            ) => format!("running until {until}"),
            (None, Rest::Paused(why) | Rest::Finished(_, why) | Rest::Failed(why)) => why.clone(),
        }
    }

    fn info(&self) -> SessionInfo {
        let mut info = self.shared.info();
        self.fill(&mut info);
        info
    }

    fn fill(&self, info: &mut SessionInfo) {
        info.status = self.status();
        info.reason = self.reason();
        info.tick = self.exp.tick();
        info.rewards = self.exp.rewards();
        info.signals = self.exp.signals().len();
        if let Some(host) = &self.remote {
            host.tick.store(self.exp.tick(), Ordering::Relaxed);
            host.fill(info);
        }
        info.division_of_labour = self.exp.division_of_labour();
        (info.until, info.max_ticks) = match &self.job {
            Some(Job::Step { target, .. }) => (Some(Until::Ticks(*target)), None),
            Some(Job::Run { until, max_ticks }) => (Some(*until), *max_ticks),
            None => (None, None),
        };
        info.stopped_by = match &self.rest {
            Rest::Finished(by, _) if self.job.is_none() => Some(*by),
            _ => None,
        };
        info.error = match &self.rest {
            Rest::Failed(why) if self.job.is_none() => Some(why.clone()),
            _ => None,
        };
    }

    /// Bring the registry's mirror up to date (after every tick: cheap, a few fields).
    fn mirror(&self) {
        let mut info = self.shared.info.lock().unwrap_or_else(|e| e.into_inner());
        self.fill(&mut info);
    }

    /// The status changed: mirror it and tell the stream, with a frame of where it stands.
    fn changed(&mut self) {
        self.mirror();
        if self.shared.stream.receiver_count() > 0 {
            self.publish(StreamItem::Status(Arc::new(self.info())));
            self.publish_frame();
        }
    }

    fn maybe_frame(&mut self) {
        if self.shared.stream.receiver_count() > 0
            && self
                .last_frame
                .is_none_or(|t| t.elapsed() >= FRAME_INTERVAL)
        {
            self.publish_frame();
        }
    }

    fn publish_frame(&mut self) {
        self.last_frame = Some(Instant::now());
        self.publish(StreamItem::Frame(Arc::new(frame_of(&self.exp))));
    }

    /// Snapshot the watched robots' brains and the world, if watched, for the API (after a
    /// tick, before the mirror shows the new tick); what was not read for [`WATCH_FOR`] is
    /// dropped from the watch.
    fn publish_watched(&mut self) {
        let now = Instant::now();
        let world = {
            let mut at = lock(&self.shared.world_watched);
            *at = at.filter(|t| now.duration_since(*t) < WATCH_FOR);
            at.is_some()
        };
        let robots: Vec<String> = {
            let mut watched = lock(&self.shared.watched);
            if watched.is_empty() && !world {
                return;
            }
            watched.retain(|_, at| now.duration_since(*at) < WATCH_FOR);
            watched.keys().cloned().collect()
        };
        let config = self.exp.config();
        let brains = robots
            .into_iter()
            .filter(|r| config.brain_host(r) == swarmstep_proto::config::BrainHost::Local)
            .filter_map(|r| {
                let snapshot = self.exp.brain(&r)?.try_snapshot(None).ok()?;
                let rendered = std::sync::OnceLock::new();
                Some((r, Arc::new(PublishedBrain { snapshot, rendered })))
            })
            .collect();
        let world = world.then(|| Arc::new(self.exp.world().snapshot()));
        *lock(&self.shared.published) = Published {
            tick: self.exp.tick(),
            brains,
            world,
        };
    }

    /// The state changed outside a tick (reset, a failed tick): nothing published stands.
    fn unpublish(&self) {
        *lock(&self.shared.published) = Published::default();
    }

    fn publish(&self, item: StreamItem) {
        // An error only means nobody is listening.
        let _ = self.shared.stream.send(item);
    }
}

fn status_word(s: Status) -> &'static str {
    match s {
        Status::Paused => "paused",
        Status::Running => "running",
        Status::Finished => "finished",
        Status::Failed => "failed",
        Status::WaitingForBrains => "waiting for brains",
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
