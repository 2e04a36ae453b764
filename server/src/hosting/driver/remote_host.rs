//! The remote brains of a session: their links, attach checks, liveliness, the tick's
//! exchange of frames and commands, and the deadline policy.
//!
//! *Invariant*: a tick closes only with one command per remote robot, each from its attached
//! brain (or by the deadline policy); anything else is counted and never applied.

use super::{Driver, Job, Rest};
use crate::hosting::journal::Entry;
use crate::hosting::{BrainStatus, Deadline, HostError, RemoteOptions, SessionInfo, StreamItem};
use crate::remote::{Answer, Check, CheckState, Link, LinkEvent};
use crate::session::{Experiment, ExperimentError, PendingTick, robot_seed};
use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use swarmstep_proto::ScenarioConfig;
use swarmstep_proto::remote::BrainSetup;
use swarmstep_proto::{Event, MotorCommand, PROTOCOL_VERSION};

/// Pause before a failed attach check of a brain whose liveliness token is there is tried again.
const CHECK_RETRY: Duration = Duration::from_millis(200);

/// What a session needs to host remote brains.
pub(crate) struct RemoteSide {
    pub zenoh: Option<zenoh::Session>,
    pub options: RemoteOptions,
    /// The session's attach key.
    pub key: String,
}

/// Round trips kept per robot for the percentiles.
const RTT_WINDOW: usize = 1024;

/// One remote robot's link state.
#[derive(Default)]
pub(super) struct RobotLink {
    pub(super) status: BrainStatus,
    /// A liveliness token of the robot's brain is there (attached once the check passes).
    pub(super) present: bool,
    /// The attach check in flight.
    pub(super) check: Option<Check>,
    /// When to start the next attach check of a present, unattached brain.
    pub(super) next_check: Option<Instant>,
    /// Whether any brain has attached yet (the session starts only when every one has).
    pub(super) ever_attached: bool,
    pub(super) last: Option<MotorCommand>,
    pub(super) rtts: VecDeque<f64>,
}

/// The remote brains of a session.
pub(super) struct RemoteHost {
    pub(super) link: Link,
    pub(super) events: Receiver<LinkEvent>,
    pub(super) options: RemoteOptions,
    pub(super) robots: BTreeMap<String, RobotLink>,
    /// The tick in flight: its frames and the commands in so far.
    pub(super) pending: Option<(PendingTick, BTreeMap<String, MotorCommand>)>,
    /// The commands the last tick applied (for the journal).
    pub(super) applied: Option<(u64, BTreeMap<String, MotorCommand>)>,
    /// Why the tick in flight waits, if it does.
    pub(super) stall: Option<String>,
    /// The session's tick, for setup replies.
    pub(super) tick: Arc<AtomicU64>,
}

impl RemoteHost {
    pub(super) fn start(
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
    pub(super) fn never_attached(&self) -> Vec<&str> {
        self.robots
            .iter()
            .filter(|(_, l)| !l.ever_attached)
            .map(|(r, _)| r.as_str())
            .collect()
    }

    /// Try to close the tick in flight: None while it waits (`stall` says why).
    pub(super) fn tick(
        &mut self,
        exp: &mut Experiment,
    ) -> Option<Result<Vec<Event>, ExperimentError>> {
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

    pub(super) fn fill(&self, info: &mut SessionInfo) {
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

impl Driver {
    /// Whether a tick's frames are out to remote brains.
    pub(super) fn in_flight(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.pending.is_some())
    }

    /// Whether the job waits for a remote brain.
    pub(super) fn stalled(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.stall.is_some())
    }

    /// Why the session waits for brains, if it does.
    pub(super) fn waiting(&self) -> Option<String> {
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
    pub(super) fn liveliness(&mut self) {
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
}
