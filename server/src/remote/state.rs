//! The state queries of a remote brain (digests, snapshots) and the [`RecordedDigest`]
//! that takes a remote robot's place in an `Experiment`.
//!
//! *Invariant*: nothing here makes a session's thread wait on a brain beyond a bound. A
//! snapshot query is sent from the thread and its answer awaited off it ([`StateTicket`], on
//! the HTTP side, within [`STATE_TIMEOUT`]); the digests of a stop boundary are awaited at most
//! the session's `timeout_ms` ([`super::Link::digests`]); a [`RecordedDigest`] answers only from what
//! the session recorded, never asks.

use super::{Replies, replies, signature_of, wrong_lease_key_message};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarmstep_proto::BrainSnapshot;
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{self as keys, DigestBatch, StateDigest};
use zenoh::Wait;
use zenoh::query::{ConsolidationMode, QueryTarget, Reply};

/// How long a snapshot query may take (its answer is awaited off the session's thread).
pub const STATE_TIMEOUT: Duration = Duration::from_secs(5);

/// Most snapshot queries one brain may leave open at once: more are refused at once, so that a
/// brain that holds them cannot make a reader pile up queries.
pub const MAX_OPEN_SNAPSHOTS: usize = 8;

/// A remote robot's state as its [`RecordedDigest`] in the `Experiment` needs it: who holds it now, and
/// the digest recorded when the session last stopped.
#[derive(Debug, Default)]
pub struct RobotCell {
    /// The attached brain that holds the robot.
    pub holder: Option<Holder>,
    /// The robot's digest at a tick the session stopped at.
    pub recorded: Option<(u64, String)>,
    /// Why the stop at a tick recorded no digest, if it did not.
    pub missing: Option<(u64, String)>,
}

/// The brain that holds a robot, under which epoch, since which tick.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    pub brain: String,
    pub epoch: u64,
    /// The session's tick when the lease began (a brain that has processed no frame since
    /// reports no tick in its digest).
    pub since: u64,
}

/// Send a state query with `parameters` (signed) to `brain` of `session`, ended by zenoh after
/// `timeout`.
pub(crate) fn ask(
    z: &zenoh::Session,
    key: &str,
    session: &str,
    brain: &str,
    parameters: &str,
    timeout: Duration,
) -> Result<Replies, String> {
    let sig = attach::sign(key, Kind::State, session, brain, parameters.as_bytes());
    let (callback, replies) = replies();
    z.get(format!("{}?{parameters}", keys::state_key(session, brain)))
        .attachment(sig)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout)
        .callback(callback)
        .wait()
        .map_err(|e| e.to_string())?;
    Ok(replies)
}

/// What one reply to a state query of `brain` says: its verified bytes, or why it is not the
/// brain's answer.
fn verified(key: &str, session: &str, brain: &str, reply: &Reply) -> Result<Vec<u8>, String> {
    match reply.result() {
        Ok(sample) => {
            let bytes = sample.payload().to_bytes();
            let sig = signature_of(sample.attachment());
            attach::verify(
                key,
                Kind::StateReply,
                session,
                brain,
                &bytes,
                sig.as_deref(),
            )
            .map(|()| bytes.into_owned())
            .map_err(|e| wrong_lease_key_message(session, brain, "a state reply", e))
        }
        Err(e) => Err(format!(
            "an error reply to the state query of brain {brain}: {}",
            e.payload().try_to_string().unwrap_or_default()
        )),
    }
}

/// Whether `reply` is the error zenoh itself gives a query that got no answer by its timeout.
fn is_timeout(reply: &Reply) -> bool {
    reply
        .result()
        .err()
        .is_some_and(|e| e.payload().try_to_string().is_ok_and(|t| t == "Timeout"))
}

/// The first reply to a state query signed by `brain` under `key` (waits until the query ends).
pub(crate) fn answer_of(
    key: &str,
    session: &str,
    brain: &str,
    replies: &Replies,
    within: Duration,
) -> Result<Vec<u8>, String> {
    let mut why = None;
    while let Ok(reply) = replies.recv() {
        if is_timeout(&reply) {
            continue;
        }
        match verified(key, session, brain, &reply) {
            Ok(bytes) => return Ok(bytes),
            Err(e) => why = Some(e),
        }
    }
    Err(why.unwrap_or_else(|| {
        format!(
            "brain {brain} did not answer the state query within {} ms",
            within.as_millis()
        )
    }))
}

/// The digests of `brain` in `bytes`, read through the checked decoder, for this session and
/// brain.
pub(crate) fn read_digests(
    session: &str,
    brain: &str,
    bytes: &[u8],
) -> Result<DigestBatch, String> {
    let d = swarmstep_proto::decode::digest_batch(bytes)
        .map_err(|e| format!("the digests of brain {brain} are refused: {e}"))?;
    if d.session != session || d.brain != brain {
        return Err(format!(
            "the digests of brain {brain} are refused: they are for session {:?} brain {:?}",
            d.session, d.brain
        ));
    }
    Ok(d)
}

/// The digest of `robot` in a brain's batch, or why there is none.
pub(crate) fn digest_of<'a>(
    batch: &'a DigestBatch,
    brain: &str,
    robot: &str,
) -> Result<&'a StateDigest, String> {
    batch
        .digests
        .iter()
        .find(|d| d.robot == robot)
        .ok_or_else(|| {
            batch.refused.iter().find(|r| r.robot == robot).map_or_else(
                || format!("brain {brain} gave no digest of {robot}"),
                |r| format!("brain {brain} refused the digest of {robot}: {}", r.message),
            )
        })
}

/// The snapshot of `robot` under `epoch` in `bytes`, a brain's answer read through the checked
/// decoder.
fn read_snapshot(
    session: &str,
    brain: &str,
    robot: &str,
    epoch: u64,
    bytes: &[u8],
) -> Result<BrainSnapshot, String> {
    let reply = swarmstep_proto::decode::snapshot_reply(bytes)
        .map_err(|e| format!("brain snapshot from {robot} refused: {e}"))?;
    if reply.session != session || reply.brain != brain {
        return Err(format!(
            "the snapshot is for session {:?} brain {:?}; asked session {session:?} brain {brain:?}",
            reply.session, reply.brain
        ));
    }
    if reply.robot != robot || reply.epoch != epoch {
        return Err(format!(
            "the snapshot is robot {:?}'s under epoch {}; asked robot {robot:?} under epoch {epoch}",
            reply.robot, reply.epoch
        ));
    }
    match (reply.snapshot, reply.refused) {
        (Some(s), _) => Ok(s),
        (None, why) => Err(format!(
            "the brain of {robot} refused a snapshot: {}",
            why.unwrap_or_default()
        )),
    }
}

/// A snapshot query sent to the brain that holds a robot: its answer is awaited off the
/// session's thread ([`StateTicket::snapshot`]), within [`STATE_TIMEOUT`].
pub struct StateTicket {
    key: Arc<str>,
    session: String,
    brain: String,
    robot: String,
    epoch: u64,
    replies: zenoh::handlers::FifoChannelHandler<Reply>,
    _open: Open,
}

/// One open snapshot query of a brain, counted while it lives.
struct Open(Arc<AtomicUsize>);

impl Drop for Open {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl StateTicket {
    /// Send a snapshot query of `robot` (a trace of neuron `trace_of`) to `holder`; `open`
    /// counts the brain's snapshot queries still open.
    #[allow(clippy::too_many_arguments)]
    pub fn send(
        z: &zenoh::Session,
        key: &Arc<str>,
        session: &str,
        robot: &str,
        holder: &Holder,
        trace_of: Option<&str>,
        open: &Arc<AtomicUsize>,
    ) -> Result<StateTicket, String> {
        let was = open.fetch_add(1, Ordering::AcqRel);
        let guard = Open(open.clone());
        if was >= MAX_OPEN_SNAPSHOTS {
            return Err(format!(
                "brain {} holds {was} state queries unanswered (each may take up to {} s); ask again later",
                holder.brain,
                STATE_TIMEOUT.as_secs()
            ));
        }
        let parameters = match trace_of {
            Some(n) => format!("what=snapshot;robot={robot};trace={n}"),
            None => format!("what=snapshot;robot={robot}"),
        };
        let sig = attach::sign(
            key,
            Kind::State,
            session,
            &holder.brain,
            parameters.as_bytes(),
        );
        let replies = z
            .get(format!(
                "{}?{parameters}",
                keys::state_key(session, &holder.brain)
            ))
            .attachment(sig)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(STATE_TIMEOUT)
            .wait()
            .map_err(|e| format!("the state query of brain {}: {e}", holder.brain))?;
        Ok(StateTicket {
            key: key.clone(),
            session: session.to_string(),
            brain: holder.brain.clone(),
            robot: robot.to_string(),
            epoch: holder.epoch,
            replies,
            _open: guard,
        })
    }

    /// The brain's answer: the first reply signed by it, read through the checked decoder; or
    /// why there is none once the query ends.
    pub async fn snapshot(self) -> Result<BrainSnapshot, String> {
        let mut why = None;
        while let Ok(reply) = self.replies.recv_async().await {
            if is_timeout(&reply) {
                // Zenoh's own word at the deadline, not the brain's: it did not answer.
                continue;
            }
            match verified(&self.key, &self.session, &self.brain, &reply) {
                Ok(bytes) => {
                    return read_snapshot(
                        &self.session,
                        &self.brain,
                        &self.robot,
                        self.epoch,
                        &bytes,
                    );
                }
                Err(e) => why = Some(e),
            }
        }
        Err(why.unwrap_or_else(|| {
            format!(
                "brain {} did not answer the state query for a snapshot of robot {} within {} s",
                self.brain,
                self.robot,
                STATE_TIMEOUT.as_secs()
            )
        }))
    }
}

/// What the session knows of a remote robot's brain between stops: the digest its remote host
/// recorded when the session last stopped (the experiment's [`RemoteRecord`] of the robot,
/// `crate::session::RemoteRecord`, implemented in the hosting layer). Its snapshots are asked
/// by the session's remote host ([`StateTicket`]), never through it.
pub struct RecordedDigest {
    robot: String,
    cell: Arc<Mutex<RobotCell>>,
}

impl RecordedDigest {
    /// The record of `robot`; `cell` is kept up to date by the session's remote host.
    pub fn new(robot: &str, cell: Arc<Mutex<RobotCell>>) -> RecordedDigest {
        RecordedDigest {
            robot: robot.to_string(),
            cell,
        }
    }

    /// The digest recorded at `tick`, or why there is none.
    pub fn digest_at(&self, tick: u64) -> Result<String, String> {
        let cell = lock(&self.cell);
        match (&cell.recorded, &cell.missing) {
            (Some((at, d)), _) if *at == tick => Ok(d.clone()),
            (_, Some((at, why))) if *at == tick => Err(why.clone()),
            _ => Err(format!(
                "the digest of remote robot {} is taken when the session stops (a pause, the end of a step or a run); none is recorded at tick {tick}",
                self.robot
            )),
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_digest_answers_only_for_the_tick_it_was_recorded_at() {
        let cell = Arc::new(Mutex::new(RobotCell::default()));
        let record = RecordedDigest::new("r1", cell.clone());
        let none = record.digest_at(5).expect_err("nothing recorded");
        assert!(
            none.contains("remote robot r1") && none.contains("tick 5"),
            "{none}"
        );
        lock(&cell).recorded = Some((5, "d5".into()));
        assert_eq!(record.digest_at(5), Ok("d5".into()));
        assert!(
            record.digest_at(6).is_err(),
            "a digest of tick 5 is not tick 6's"
        );
        // A stop at tick 6 that recorded no digest says why, for that tick only.
        lock(&cell).missing = Some((6, "brain b1 did not answer".into()));
        assert_eq!(record.digest_at(6), Err("brain b1 did not answer".into()));
        assert_eq!(record.digest_at(5), Ok("d5".into()));
    }
}
