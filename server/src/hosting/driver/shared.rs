//! What a session's thread publishes for readers: the status mirror, the live stream, and the
//! world and watched brains' snapshots at each tick boundary.
//!
//! *Invariant*: a published snapshot carries the tick it was taken at, and a reader takes it only
//! if that is the tick the mirror shows (nothing else changed since).

use super::Driver;
use crate::hosting::{SessionInfo, StreamItem, TickFrame};
use crate::session::Experiment;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarmstep_proto::BrainSnapshot;
use swarmstep_proto::WorldSnapshot;
use tokio::sync::broadcast;

/// An unpaced run's live stream carries at most one tick frame per this interval (about 20 Hz)
/// besides the frames of ticks that delivered a reward: enough for a page to animate, and a
/// free-running session does not spend its time serialising worlds. A paced run streams every
/// tick.
const FRAME_INTERVAL: Duration = Duration::from_millis(50);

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
    /// The session is told to stop (shutdown or delete): a journal's replay stops between two
    /// ticks, without reading the command channel.
    pub stopping: std::sync::atomic::AtomicBool,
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
            stopping: std::sync::atomic::AtomicBool::new(false),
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

impl Driver {
    /// The status changed: mirror it and tell the stream, with a frame of where it stands.
    pub(super) fn changed(&mut self) {
        self.mirror();
        if self.shared.stream.receiver_count() > 0 {
            self.publish(StreamItem::Status(Arc::new(self.info())));
            self.publish_frame();
        }
    }

    /// After a tick: a frame for the stream if anyone listens and `always` (a paced run, a
    /// tick that delivered a reward) or [`FRAME_INTERVAL`] has gone by since the last one.
    pub(super) fn maybe_frame(&mut self, always: bool) {
        if self.shared.stream.receiver_count() > 0
            && (always
                || self
                    .last_frame
                    .is_none_or(|t| t.elapsed() >= FRAME_INTERVAL))
        {
            self.publish_frame();
        }
    }

    pub(super) fn publish_frame(&mut self) {
        self.last_frame = Some(Instant::now());
        self.publish(StreamItem::Frame(Arc::new(frame_of(&self.exp))));
    }

    /// Snapshot the watched robots' brains and the world, if watched, for the API (after a
    /// tick, before the mirror shows the new tick); what was not read for [`WATCH_FOR`] is
    /// dropped from the watch.
    pub(super) fn publish_watched(&mut self) {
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
    pub(super) fn unpublish(&self) {
        *lock(&self.shared.published) = Published::default();
    }

    pub(super) fn publish(&self, item: StreamItem) {
        // An error only means nobody is listening.
        let _ = self.shared.stream.send(item);
    }
}
