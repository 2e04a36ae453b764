//! The Zenoh side of the server (docs/PROTOCOL.md, version 4), by concern: [`peer`] the embedded
//! peer session (listening, and connected to routers) and attach keys; [`link`] each session's
//! [`Link`] to its brains (the claim queryable, liveliness of brain processes, lease queries, one
//! batched tick query per brain, digest queries; claims signed with the session's attach key,
//! everything after them with the brain's lease key); [`judge`] the rules that decide whether a brain's command is applied, stale or
//! rejected; [`state`] the state queries of a remote brain (digests, snapshots) and the
//! [`RecordedDigest`] an `Experiment` keeps of a remote robot.
//!
//! Everything here is called from a session's own thread with zenoh's blocking API (`wait`),
//! never from a tokio worker, except a snapshot's answer, which the HTTP side awaits
//! ([`StateTicket`]); zenoh callbacks only push into channels. What a brain answers is judged
//! here (signature, envelope, epoch, rules), never applied here.

mod judge;
mod link;
mod peer;
mod state;

pub use judge::{
    LeaseVerdict, Missed, Verdict, check_digest, expected_digest_tick, judge, lease_answer, missed,
    tick_reply,
};
pub use link::{
    Batch, BatchAnswer, BatchOutcome, ClaimRead, InFlight, KeyPlan, LeaseCheck, LeaseKey,
    LeaseState, Link, LinkEvent, REBUILD_TIMEOUT, Setups, agree,
};
pub use peer::{
    CONNECT_RETRY_INIT_MS, CONNECT_RETRY_MAX_MS, DEFAULT_ENDPOINT, RemoteError, new_attach_key,
    open, peer_config,
};
pub use state::{
    Holder, MAX_OPEN_SNAPSHOTS, RecordedDigest, RobotCell, STATE_TIMEOUT, StateTicket,
};

use std::sync::mpsc;
use swarmstep_proto::attach;
use zenoh::query::Reply;

pub(crate) use state::digest_of;

/// The replies of a query, in a channel that closes when zenoh ends the query. Dropped early
/// (the answer is in), later replies are dropped quietly.
pub(crate) type Replies = mpsc::Receiver<Reply>;

pub(crate) fn replies() -> (impl Fn(Reply) + Send + Sync + 'static, Replies) {
    let (tx, rx) = mpsc::channel();
    (
        move |r| {
            let _ = tx.send(r);
        },
        rx,
    )
}

/// The bytes of a message's attachment (its signature), if it has one.
pub(crate) fn signature_of(attachment: Option<&zenoh::bytes::ZBytes>) -> Option<Vec<u8>> {
    attachment.map(|a| a.to_bytes().into_owned())
}

/// The message naming a wrong or missing attach key, as brains print it.
pub fn wrong_key_message(
    session: &str,
    brain: &str,
    what: &str,
    e: attach::SignatureError,
) -> String {
    format!(
        "wrong attach key for session {session}: {what} of brain {brain} was refused: {e} (give the session's attach_key, from POST /v1/sessions)"
    )
}

/// The message naming a message not signed with a brain's lease key.
pub fn wrong_lease_key_message(
    session: &str,
    brain: &str,
    what: &str,
    e: attach::SignatureError,
) -> String {
    format!(
        "{what} of brain {brain} in session {session} was refused: {e} (under the brain's lease key, docs/PROTOCOL.md \"Lease keys\"; a peer that holds only the attach key cannot answer for a brain)"
    )
}
