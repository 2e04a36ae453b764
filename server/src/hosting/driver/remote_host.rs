//! The remote brains of a session (docs/PROTOCOL.md, version 4): who holds which robot under
//! which epoch, the claims and lease queries that decide it, liveliness of brain processes, the
//! snapshot queries of the API, and the digests taken when the session stops; the tick's batched
//! exchange of frames and commands and the deadline policy are in [`tick`].
//!
//! *Invariant*: a tick closes only with one command per remote robot, each from the attached
//! brain that holds the robot under its current epoch (or by the deadline policy); anything
//! else is counted and never applied. A robot has one owner at a time: a second brain gets it
//! only by taking it over, which fences the first.
//!
//! *Why one file* (past 700 lines): the lease table is one state machine — a claim, a lease
//! answer, a liveliness change and a reset each move the same `RemoteHost` fields under the
//! invariant above, so each transition is read beside the others.

use super::{Driver, Job};

mod tick;
use crate::hosting::journal::Entry;
use crate::hosting::{BrainStatus, HostError, RemoteOptions, SessionInfo, StreamItem};
use crate::remote::{
    ClaimRead, Holder, InFlight, KeyPlan, LeaseCheck, LeaseState, Link, LinkEvent, RecordedDigest,
    RobotCell, STATE_TIMEOUT, StateTicket, check_digest, expected_digest_tick,
};
use crate::session::{PendingTick, robot_seed};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::remote::{BrainSetup, Claim, ClaimReply, Lease, Refusal};
use swarmstep_proto::wire::TickEncoding;
use swarmstep_proto::{Event, MotorCommand, PROTOCOL_VERSION, ScenarioConfig};

/// Pause before a failed lease query of a brain whose liveliness token is there is sent again.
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

/// One remote robot: its lease and counters.
pub(super) struct RobotLink {
    pub(super) status: BrainStatus,
    /// Index of the robot in the session.
    index: usize,
    /// The brain that holds the robot (attached or not).
    holder: Option<String>,
    /// The epoch of the holder's lease.
    epoch: u64,
    /// The highest epoch given out so far (a claim in flight reserves the next one).
    issued: u64,
    /// A claim of another brain accepted but not answered yet: its brain and epoch.
    offer: Option<(String, u64)>,
    /// Whoever holds the robot next must build its brain afresh (after a reset).
    rebuild: bool,
    /// The session's tick when the holder's lease began.
    since: u64,
    /// Whether any brain has attached yet (the session starts only when every one has).
    ever_attached: bool,
    last: Option<MotorCommand>,
    rtts: VecDeque<f64>,
    /// What the robot's record in the experiment (its `RecordedDigest`) reads.
    cell: Arc<Mutex<RobotCell>>,
}

impl RobotLink {
    /// Robot `index` of the session, held by nobody yet.
    fn new(index: usize) -> RobotLink {
        RobotLink {
            status: BrainStatus::default(),
            index,
            holder: None,
            epoch: 0,
            issued: 0,
            offer: None,
            rebuild: false,
            since: 0,
            ever_attached: false,
            last: None,
            rtts: VecDeque::new(),
            cell: Arc::new(Mutex::new(RobotCell::default())),
        }
    }
}

/// One brain process that claimed robots of the session.
#[derive(Default)]
struct BrainLink {
    /// Its liveliness token is there.
    present: bool,
    /// It answered a lease query for the robots it holds now.
    attached: bool,
    /// Its leases changed since it last answered: it gets a lease query.
    dirty: bool,
    /// Why its next lease query is sent (`attach`, `reset`, `revoke`).
    reason: &'static str,
    query: Option<LeaseCheck>,
    next_query: Option<Instant>,
    /// How its tick queries are encoded: what its last accepted claim asked for.
    encoding: TickEncoding,
    /// Its snapshot queries still open.
    open_snapshots: Arc<std::sync::atomic::AtomicUsize>,
}

/// The remote brains of a session.
pub(crate) struct RemoteHost {
    link: Link,
    events: Receiver<LinkEvent>,
    pub(super) options: RemoteOptions,
    pub(super) robots: BTreeMap<String, RobotLink>,
    brains: BTreeMap<String, BrainLink>,
    /// The setups of the remote robots at tick 0 (a claim's reply gives the current tick).
    setups: BTreeMap<String, BrainSetup>,
    /// The tick in flight: its frames and the commands in so far.
    pub(super) pending: Option<(PendingTick, BTreeMap<String, MotorCommand>)>,
    /// The tick's batches sent and not all answered yet.
    in_flight: Option<InFlight>,
    /// The commands the last tick applied (for the journal).
    pub(super) applied: Option<(u64, BTreeMap<String, MotorCommand>)>,
    /// Why the tick in flight waits, if it does.
    pub(crate) stall: Option<String>,
    /// How long the last exchange of frames and commands took (sent to the last reply in).
    pub(crate) last_exchange: Option<Duration>,
    /// The session's tick.
    tick: Arc<AtomicU64>,
}

/// A lock that a panic elsewhere does not poison for good.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl RemoteHost {
    pub(crate) fn start(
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
        let (tx, events) = std::sync::mpsc::channel();
        let link = Link::declare(zenoh, id, &side.key, tx)
            .map_err(|e| HostError::Internal(e.to_string()))?;
        let mut host = RemoteHost {
            link,
            events,
            options: side.options,
            robots: BTreeMap::new(),
            brains: BTreeMap::new(),
            setups: BTreeMap::new(),
            pending: None,
            in_flight: None,
            applied: None,
            stall: None,
            last_exchange: None,
            tick: Arc::new(AtomicU64::new(0)),
        };
        host.configure(config, seed, &remote);
        Ok(Some(host))
    }

    /// The robots' setups for `config` and `seed` (at start, and after a reset to another seed).
    fn configure(&mut self, config: &ScenarioConfig, seed: u64, remote: &[(usize, String)]) {
        for (i, r) in remote {
            self.setups.insert(
                r.clone(),
                BrainSetup {
                    robot: r.clone(),
                    index: *i,
                    seed: robot_seed(seed, *i),
                    colours: config.colours().to_vec(),
                    brain: config.brain_params(),
                    tick: 0,
                },
            );
            self.robots
                .entry(r.clone())
                .or_insert_with(|| RobotLink::new(*i));
        }
    }

    /// What an experiment of this session keeps of remote `robot` (its
    /// [`crate::session::BrainSlot::Remote`]).
    pub(crate) fn record_of(&self, robot: &str) -> Box<dyn crate::session::RemoteRecord> {
        let cell = self
            .robots
            .get(robot)
            .map(|l| l.cell.clone())
            .unwrap_or_default();
        Box::new(RecordedDigest::new(robot, cell))
    }

    /// Ask the brain that serves `robot` for its snapshot (a trace of neuron `trace_of`): the
    /// answer is awaited off the session's thread.
    pub(crate) fn ask_snapshot(
        &self,
        robot: &str,
        trace_of: Option<&str>,
    ) -> Result<StateTicket, String> {
        let holder = self
            .robots
            .get(robot)
            .filter(|_| self.served(robot))
            .and_then(|l| lock(&l.cell).holder.clone())
            .ok_or_else(|| {
                format!("no brain is attached to robot {robot} (docs/PROTOCOL.md, Attaching)")
            })?;
        let open = self
            .brains
            .get(&holder.brain)
            .map(|b| b.open_snapshots.clone())
            .unwrap_or_default();
        let key = self.link.lease_key(&holder.brain).ok_or_else(|| {
            format!(
                "brain {} holds robot {robot} but has no lease key in this server's run",
                holder.brain
            )
        })?;
        StateTicket::send(
            self.link.zenoh(),
            key,
            self.link.id(),
            robot,
            &holder,
            trace_of,
            &open,
        )
    }

    /// Whether `robot` is one of the session's remote robots.
    pub(crate) fn is_remote(&self, robot: &str) -> bool {
        self.robots.contains_key(robot)
    }

    /// The session stands at `tick` now.
    pub(crate) fn set_tick(&self, tick: u64) {
        self.tick.store(tick, Ordering::Relaxed);
    }

    fn now(&self) -> u64 {
        self.tick.load(Ordering::Relaxed)
    }

    /// Whether `robot` is served now: its holder is there and has answered its lease query.
    fn served(&self, robot: &str) -> bool {
        self.robots
            .get(robot)
            .and_then(|l| l.holder.as_ref())
            .and_then(|b| self.brains.get(b))
            .is_some_and(|b| b.present && b.attached)
    }

    /// Robots whose brain has never attached.
    fn never_attached(&self) -> Vec<&str> {
        self.robots
            .iter()
            .filter(|(_, l)| !l.ever_attached)
            .map(|(r, _)| r.as_str())
            .collect()
    }

    /// Robots without a brain serving them now.
    pub(crate) fn unserved(&self) -> Vec<&str> {
        self.robots
            .keys()
            .filter(|r| !self.served(r))
            .map(String::as_str)
            .collect()
    }

    /// The leases brain `b` holds or is offered, as a lease query gives them.
    fn leases_of(&self, b: &str) -> Vec<Lease> {
        let tick = self.now();
        self.robots
            .iter()
            .filter_map(|(r, l)| {
                let epoch = match &l.offer {
                    Some((o, e)) if o == b => *e,
                    _ if l.holder.as_deref() == Some(b) => l.epoch,
                    _ => return None,
                };
                let setup = l.rebuild.then(|| {
                    let mut s = self.setups[r].clone();
                    s.tick = tick;
                    s
                });
                Some(Lease {
                    robot: r.clone(),
                    epoch,
                    setup,
                })
            })
            .collect()
    }

    /// Back to tick 0 (same seed, or `reseed`'s config and seed): every robot's epoch goes up,
    /// and its holder builds its brain afresh before the session goes on.
    pub(super) fn reset(&mut self, config: &ScenarioConfig, seed: u64) {
        let remote: Vec<(usize, String)> = self
            .robots
            .iter()
            .map(|(r, l)| (l.index, r.clone()))
            .collect();
        self.configure(config, seed, &remote);
        self.pending = None;
        self.in_flight = None;
        self.stall = None;
        self.applied = None;
        for l in self.robots.values_mut() {
            l.issued += 1;
            l.epoch = l.issued;
            if let Some((_, e)) = &mut l.offer {
                l.issued += 1;
                *e = l.issued;
            }
            l.rebuild = true;
            l.since = 0;
            l.last = None;
            l.status.attached = false;
            let mut cell = lock(&l.cell);
            cell.recorded = None;
            if let Some(h) = &mut cell.holder {
                h.epoch = l.epoch;
                h.since = 0;
            }
        }
        let holders: BTreeSet<String> = self
            .robots
            .values()
            .filter_map(|l| {
                l.holder
                    .clone()
                    .or_else(|| l.offer.as_ref().map(|o| o.0.clone()))
            })
            .collect();
        for b in holders {
            let link = self.brains.entry(b).or_default();
            link.attached = false;
            link.dirty = true;
            link.reason = "reset";
            link.query = None;
            link.next_query = Some(Instant::now());
        }
        self.set_tick(0);
    }

    /// Judge and answer a claim at the session's tick `tick`.
    fn claim(&mut self, read: ClaimRead, query: &zenoh::query::Query) {
        let tick = self.now();
        match read {
            ClaimRead::Error { robots, why } => {
                // Counted against a robot nobody holds (most likely its own brain, given the
                // wrong key); an owner's counters and last error are not an intruder's to touch.
                for r in robots {
                    if let Some(l) = self.robots.get_mut(&r).filter(|l| l.holder.is_none()) {
                        l.status.foreign += 1;
                        l.status.last_error = Some(why.clone());
                    }
                }
                self.link.answer_claim(query, Err(why));
            }
            ClaimRead::Refused { brain, refusal } => {
                self.link
                    .answer_claim(query, Ok(self.refusal(&brain, refusal)));
            }
            ClaimRead::Claim(c, plan) => {
                // A new lease key is agreed before the claim is judged (a share that cannot be
                // one refuses it whole), and kept only if the claim is accepted.
                let new_key = match &plan {
                    KeyPlan::New => match crate::remote::agree(self.link.key(), &c) {
                        Ok(k) => Some(k),
                        Err(why) => {
                            let refusal = Refusal {
                                code: "bad_claim".into(),
                                message: why,
                            };
                            self.link
                                .answer_claim(query, Ok(self.refusal(&c.brain, refusal)));
                            return;
                        }
                    },
                    KeyPlan::Keep | KeyPlan::Repeat(_) => None,
                };
                let reply = match self.accept(&c, tick) {
                    Ok(setups) => {
                        let key_share = match (plan, new_key) {
                            (_, Some(k)) => {
                                let share = k.server_share.clone();
                                self.link.set_lease_key(&c.brain, k);
                                Some(share)
                            }
                            (KeyPlan::Repeat(share), None) => Some(share),
                            _ => None,
                        };
                        ClaimReply {
                            protocol_version: PROTOCOL_VERSION,
                            session: self.link.id().to_string(),
                            brain: c.brain.clone(),
                            setups,
                            refused: None,
                            // The server reads and writes both encodings: the brain gets what
                            // it asked for.
                            tick_encoding: c.tick_encoding,
                            key_share,
                        }
                    }
                    Err(refusal) => self.refusal(&c.brain, refusal),
                };
                self.link.answer_claim(query, Ok(reply));
            }
        }
    }

    fn refusal(&self, brain: &str, refusal: Refusal) -> ClaimReply {
        ClaimReply {
            protocol_version: PROTOCOL_VERSION,
            session: self.link.id().to_string(),
            brain: brain.to_string(),
            setups: Vec::new(),
            refused: Some(refusal),
            tick_encoding: TickEncoding::Json,
            key_share: None,
        }
    }

    /// Accept claim `c` (all or nothing): the robots' setups, or why not.
    fn accept(&mut self, c: &Claim, tick: u64) -> Result<Vec<BrainSetup>, Refusal> {
        let refuse = |code: &str, message: String| Refusal {
            code: code.into(),
            message,
        };
        let robots: Vec<String> = if c.all {
            self.robots.keys().cloned().collect()
        } else {
            c.robots.clone()
        };
        if let Some(r) = robots.iter().find(|r| !self.robots.contains_key(*r)) {
            return Err(refuse(
                "not_remote",
                format!(
                    "robot {r:?} has no remote brain in session {}; its remote robots are {:?}",
                    self.link.id(),
                    self.robots.keys().collect::<Vec<_>>()
                ),
            ));
        }
        if !c.take_over {
            let present = |b: &str| self.brains.get(b).is_some_and(|l| l.present);
            let held = robots.iter().find_map(|r| {
                let l = &self.robots[r];
                let by = l
                    .holder
                    .as_deref()
                    .filter(|h| *h != c.brain && present(h))
                    .map(|h| (h, l.epoch, "held"))
                    .or_else(|| {
                        l.offer
                            .as_ref()
                            .filter(|(o, _)| *o != c.brain && present(o))
                            .map(|(o, e)| (o.as_str(), *e, "being claimed"))
                    })?;
                Some((r.clone(), by.0.to_string(), by.1, by.2, l.since))
            });
            if let Some((r, by, epoch, how, since)) = held {
                if let Some(l) = self.robots.get_mut(&r) {
                    // Counted apart; the owner's last error stays its own.
                    l.status.refused_claims += 1;
                }
                return Err(refuse(
                    "held",
                    format!(
                        "robot {r} of session {} is {how} by brain {by} (epoch {epoch}, since tick {since}); to replace that brain, claim with take_over (swarmstep-brain --take-over, or take_over=True in swarmstep.serve)",
                        self.link.id()
                    ),
                ));
            }
        }
        for r in &robots {
            let Some(l) = self.robots.get_mut(r) else {
                continue;
            };
            if l.holder.as_deref() == Some(c.brain.as_str()) {
                // Claimed again by its holder (after a reconnection): the same lease.
                if l.offer.as_ref().is_some_and(|(o, _)| *o == c.brain) {
                    l.offer = None;
                }
                continue;
            }
            if l.offer.as_ref().is_some_and(|(o, _)| *o == c.brain) {
                continue;
            }
            l.issued += 1;
            l.offer = Some((c.brain.clone(), l.issued));
        }
        let link = self.brains.entry(c.brain.clone()).or_default();
        link.dirty = true;
        link.encoding = c.tick_encoding;
        if link.reason.is_empty() || link.reason == "revoke" {
            link.reason = "attach";
        }
        if link.present && link.query.is_none() {
            link.next_query = Some(Instant::now());
        }
        Ok(robots
            .iter()
            .map(|r| {
                let mut s = self.setups[r].clone();
                s.tick = tick;
                s
            })
            .collect())
    }

    /// Take in what the link reports (liveliness, claims, answers to lease queries) and send
    /// the lease queries that are due. Returns the events to record, at the session's tick, and
    /// whether a counter changed.
    pub(crate) fn poll(&mut self) -> (Vec<Event>, bool) {
        let tick = self.now();
        let now = Instant::now();
        let mut news = Vec::new();
        let mut counted = false;
        while let Ok(ev) = self.events.try_recv() {
            match ev {
                LinkEvent::Claim(query) => {
                    let read = self.link.read_claim(&query);
                    self.claim(read, &query);
                    counted = true;
                }
                LinkEvent::Liveliness { brain, alive } => {
                    let link = self.brains.entry(brain.clone()).or_default();
                    if alive && link.present {
                        // The same token again (history and a live sample): nothing changed.
                        continue;
                    }
                    link.present = alive;
                    link.query = None;
                    let was = std::mem::replace(&mut link.attached, false);
                    // A brain back (after its link dropped) is asked again; one gone detaches
                    // every robot it serves.
                    link.next_query = alive.then_some(now);
                    if !alive && was {
                        for (r, l) in &mut self.robots {
                            if l.holder.as_deref() == Some(brain.as_str()) {
                                l.status.attached = false;
                                lock(&l.cell).holder = None;
                                news.push(Event::BrainDetached {
                                    tick,
                                    robot: r.clone(),
                                    brain: brain.clone(),
                                });
                            }
                        }
                    }
                }
            }
        }
        let brains: Vec<String> = self.brains.keys().cloned().collect();
        for b in brains {
            let leases = self.leases_of(&b);
            let Some(link) = self.brains.get_mut(&b) else {
                continue;
            };
            if let Some(check) = &mut link.query {
                let state = self.link.poll_lease(check);
                if state == LeaseState::Pending {
                    continue;
                }
                let check = link.query.take();
                let (foreign, why) = check
                    .as_ref()
                    .map(|c| (c.foreign, c.why.clone()))
                    .unwrap_or_default();
                match state {
                    LeaseState::Passed(_) => {
                        let asked = check.map(|c| c.query.leases).unwrap_or_default();
                        news.extend(self.granted(&b, &asked, tick));
                    }
                    _ => {
                        let link = self.brains.get_mut(&b).expect("the brain is known");
                        if link.present && !leases.is_empty() {
                            link.next_query = Some(now + CHECK_RETRY);
                        } else {
                            link.dirty = false;
                        }
                        for l in self.robots.values_mut().filter(|l| {
                            l.holder.as_deref() == Some(b.as_str())
                                || l.offer.as_ref().is_some_and(|(o, _)| *o == b)
                        }) {
                            l.status.foreign += foreign;
                            if let Some(why) = &why {
                                l.status.last_error = Some(why.clone());
                            }
                        }
                    }
                }
                counted = true;
            } else if link.present
                && (link.dirty || !link.attached)
                && link.next_query.is_some_and(|t| now >= t)
                && (!leases.is_empty() || link.dirty)
            {
                link.next_query = None;
                let reason = if link.reason.is_empty() {
                    "attach"
                } else {
                    link.reason
                };
                match self.link.lease(&b, reason, leases) {
                    Ok(c) => link.query = Some(c),
                    Err(e) => {
                        tracing::warn!(session = %self.link.id(), "lease query of brain {b}: {e}");
                        link.next_query = Some(now + CHECK_RETRY);
                    }
                }
            }
        }
        (news, counted)
    }

    /// Brain `b` answered a lease query for `asked`: it attaches, and takes over every robot
    /// offered to it under the epoch the query named (fencing the previous owner).
    fn granted(&mut self, b: &str, asked: &[Lease], tick: u64) -> Vec<Event> {
        let mut news = Vec::new();
        let mut revoked = BTreeSet::new();
        for lease in asked {
            let Some(l) = self.robots.get_mut(&lease.robot) else {
                continue;
            };
            let offered = l
                .offer
                .as_ref()
                .is_some_and(|(o, e)| o == b && *e == lease.epoch);
            let held = l.holder.as_deref() == Some(b) && l.epoch == lease.epoch;
            if offered {
                l.offer = None;
                let previous = l.holder.replace(b.to_string());
                l.epoch = lease.epoch;
                l.since = tick;
                l.last = None;
                if let Some(p) = previous.filter(|p| p != b) {
                    l.status.attached = false;
                    l.status.replaced += 1;
                    news.push(Event::BrainReplaced {
                        tick,
                        robot: lease.robot.clone(),
                        brain: b.to_string(),
                        previous: p.clone(),
                    });
                    revoked.insert(p);
                }
            } else if !held {
                // Superseded while the query was out (another take-over, a reset): the next
                // query tells the brain.
                continue;
            }
            if lease.setup.is_some() {
                l.rebuild = false;
            }
            l.status.brain = Some(b.to_string());
            l.status.epoch = Some(l.epoch);
            l.ever_attached = true;
            lock(&l.cell).holder = Some(Holder {
                brain: b.to_string(),
                epoch: l.epoch,
                since: l.since,
            });
            // Answered again while attached (after the brain claimed again): no news.
            if !std::mem::replace(&mut l.status.attached, true) {
                l.status.attached_at_tick = Some(tick);
                news.push(Event::BrainAttached {
                    tick,
                    robot: lease.robot.clone(),
                    brain: b.to_string(),
                });
            }
        }
        let current = self.leases_of(b);
        let link = self.brains.entry(b.to_string()).or_default();
        link.attached = true;
        let same = current.len() == asked.len()
            && current.iter().all(|c| {
                asked
                    .iter()
                    .any(|a| a.robot == c.robot && a.epoch == c.epoch)
            });
        link.dirty = !same;
        link.reason = "attach";
        if link.dirty {
            link.next_query = Some(Instant::now());
        }
        for p in revoked {
            let link = self.brains.entry(p).or_default();
            link.dirty = true;
            link.reason = "revoke";
            if link.query.is_none() {
                link.next_query = Some(Instant::now());
            }
        }
        news
    }

    /// Ask every attached brain for the digests of the robots it holds, as the session stands at
    /// `tick` (each within the session's `timeout_ms`, so that a brain that holds the query
    /// delays a stop by at most a tick's deadline), and keep the good ones with the robots; the
    /// ones kept, for the journal.
    pub(crate) fn take_digests(&mut self, tick: u64) -> BTreeMap<String, String> {
        let brains: BTreeSet<String> = self
            .robots
            .keys()
            .filter(|r| self.served(r))
            .filter_map(|r| self.robots[r].holder.clone())
            .collect();
        let brains: Vec<&str> = brains.iter().map(String::as_str).collect();
        let within = Duration::from_millis(self.options.timeout_ms.max(1)).min(STATE_TIMEOUT);
        let answers = if brains.is_empty() {
            Vec::new()
        } else {
            self.link.digests(&brains, within)
        };
        let mut kept = BTreeMap::new();
        for (b, answer) in answers {
            for (r, l) in &mut self.robots {
                if l.holder.as_deref() != Some(b.as_str()) {
                    continue;
                }
                let digest = answer.as_ref().map_err(Clone::clone).and_then(|batch| {
                    crate::remote::digest_of(batch, &b, r).and_then(|d| {
                        check_digest(d, r, l.epoch, expected_digest_tick(l.since, tick))
                    })
                });
                let mut cell = lock(&l.cell);
                match digest {
                    Ok(d) => {
                        cell.recorded = Some((tick, d.clone()));
                        cell.missing = None;
                        kept.insert(r.clone(), d);
                    }
                    Err(why) => {
                        l.status.rejects += 1;
                        let why = format!("digest at tick {tick}: {why}");
                        l.status.last_error = Some(why.clone());
                        cell.recorded = None;
                        cell.missing = Some((tick, why));
                    }
                }
            }
        }
        kept
    }

    /// Digests read back from the journal: as if taken at `tick`.
    pub(super) fn restore_digests(&mut self, tick: u64, digests: &BTreeMap<String, String>) {
        for (r, d) in digests {
            if let Some(l) = self.robots.get(r) {
                lock(&l.cell).recorded = Some((tick, d.clone()));
            }
        }
    }

    pub(super) fn fill(&self, info: &mut SessionInfo) {
        info.remote = Some(self.options);
        info.brains = self
            .robots
            .iter()
            .map(|(r, l)| {
                let mut s = l.status.clone();
                s.attached = self.served(r);
                s.tick_encoding = l
                    .holder
                    .as_ref()
                    .and_then(|b| self.brains.get(b))
                    .map(|b| b.encoding);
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
    /// `robot`'s brain snapshot: a local brain's now, a remote brain's asked (never awaited on
    /// this thread).
    pub(super) fn brain_read(&self, robot: &str, trace_of: Option<&str>) -> super::BrainRead {
        use super::BrainRead;
        if let Some(host) = self.remote.as_ref().filter(|h| h.is_remote(robot)) {
            return match host.ask_snapshot(robot, trace_of) {
                Ok(ticket) => BrainRead::Asked(ticket),
                Err(why) => BrainRead::Ready(Err(why)),
            };
        }
        match self.exp.brain(robot) {
            Some(b) => BrainRead::Ready(b.try_snapshot(trace_of)),
            None => BrainRead::NoRobot(format!(
                "no robot {robot:?} in this session; robots are {:?}",
                self.exp.world().robot_ids()
            )),
        }
    }

    /// Whether a tick's frames are out to remote brains.
    pub(super) fn in_flight(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.pending.is_some())
    }

    /// Whether a tick's frames are out and not every answer is in (the brains may have
    /// stepped already: the tick is finished before a pause lands).
    pub(super) fn answers_out(&self) -> bool {
        self.remote.as_ref().is_some_and(|h| h.in_flight.is_some())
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
        if !matches!(self.rest, super::Rest::Paused(_)) {
            return None;
        }
        let missing = host.unserved();
        (!missing.is_empty()).then(|| format!("waiting for the brains of {missing:?} to attach"))
    }

    /// Take in claims, liveliness and lease answers from the link; attaches, detaches and
    /// take-overs are recorded as events at the current tick.
    pub(super) fn liveliness(&mut self) {
        let Some(host) = &mut self.remote else {
            return;
        };
        let (news, counted) = host.poll();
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

    /// At a stop boundary: take the remote brains' digests (so that the `state_hash` of the
    /// session as it stands never changes, whatever the brains do next) and journal them.
    pub(super) fn take_digests(&mut self) {
        let tick = self.exp.tick();
        let Some(host) = &mut self.remote else {
            return;
        };
        host.set_tick(tick);
        let digests = host.take_digests(tick);
        if !digests.is_empty() {
            self.note(Entry::Digests { tick, digests });
        }
    }
}
