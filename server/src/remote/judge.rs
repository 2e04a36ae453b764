//! The judge: which of a brain's answers is applied, stale or rejected (a command under the
//! robot's epoch that passes the command rules), and the rules of a digest. Pure: messages in,
//! verdicts out.

use std::collections::HashMap;
use swarmstep_proto::MotorCommand;
use swarmstep_proto::SensorFrame;
use swarmstep_proto::remote::{CommandBatch, LeaseQuery, Refused, StateDigest};

/// The verdict on one robot's entry in a [`CommandBatch`].
#[derive(Debug, PartialEq)]
pub enum Verdict {
    Command(MotorCommand),
    /// A signed command under an epoch that is not the robot's lease now: why.
    Stale(String),
    /// A signed refusal, a missing entry or a command that breaks a rule: why.
    Reject(String),
}

/// Judge `batch` for every frame of `frames` (the frames carry the robots' current epochs): a
/// command is applied only for a robot of the batch, under its epoch, that passes
/// `swarmstep_proto::decode::check_motor_reply`.
pub fn judge(frames: &[&SensorFrame], batch: &CommandBatch) -> Vec<(String, Verdict)> {
    // By robot, the first of each (a batch serves hundreds of robots; no scan per frame).
    let mut commands: HashMap<&str, &MotorCommand> = HashMap::new();
    for c in &batch.commands {
        commands.entry(c.robot.as_str()).or_insert(c);
    }
    let mut refused: HashMap<&str, &Refused> = HashMap::new();
    for r in &batch.refused {
        refused.entry(r.robot.as_str()).or_insert(r);
    }
    frames
        .iter()
        .map(|f| {
            let verdict = match commands.get(f.robot.as_str()) {
                Some(c) if c.epoch < f.epoch => Verdict::Stale(format!(
                    "a command under epoch {} of robot {}, whose lease is epoch {} now",
                    c.epoch, f.robot, f.epoch
                )),
                Some(c) if c.epoch != f.epoch => Verdict::Reject(format!(
                    "a command under epoch {}, but robot {}'s lease is epoch {}",
                    c.epoch, f.robot, f.epoch
                )),
                Some(c) => match swarmstep_proto::decode::check_motor_reply(f, c) {
                    Ok(()) => Verdict::Command((*c).clone()),
                    Err(e) => Verdict::Reject(format!("motor command refused: {e}")),
                },
                None => match refused.get(f.robot.as_str()) {
                    Some(r) if r.epoch < f.epoch => Verdict::Stale(format!(
                        "a refusal under epoch {}: {}",
                        r.epoch, r.message
                    )),
                    Some(r) => Verdict::Reject(format!("the brain refused the frame: {}", r.message)),
                    None => {
                        let others: Vec<&str> = batch
                            .commands
                            .iter()
                            .map(|c| c.robot.as_str())
                            .filter(|r| !frames.iter().any(|f| f.robot == *r))
                            .collect();
                        Verdict::Reject(if others.is_empty() {
                            format!(
                                "the reply has no command for robot {} (answer every frame of the query)",
                                f.robot
                            )
                        } else {
                            format!(
                                "the reply has no command for robot {}, but commands for {others:?}, which the query did not ask for",
                                f.robot
                            )
                        })
                    }
                },
            };
            (f.robot.clone(), verdict)
        })
        .collect()
}

/// The tick a digest of a brain holding since `since` must carry when the session stands at
/// `tick`: the last tick, or none if no frame was processed since the lease began.
pub fn expected_digest_tick(since: u64, tick: u64) -> Option<u64> {
    (tick > since).then(|| tick - 1)
}

/// Check `d`, a digest of `robot` under `epoch`: a SHA-256 in lowercase hex for tick
/// `expected`.
pub fn check_digest(
    d: &StateDigest,
    robot: &str,
    epoch: u64,
    expected: Option<u64>,
) -> Result<String, String> {
    if d.epoch != epoch {
        return Err(format!(
            "the digest of {robot} is under epoch {}, its lease is epoch {epoch}",
            d.epoch
        ));
    }
    if d.tick != expected {
        let tick = |t: Option<u64>| t.map_or("none".to_string(), |t| t.to_string());
        return Err(format!(
            "the digest of {robot} is for tick {}, but the session stands after tick {} (a digest is of the state after the session's last tick; none before the brain's first frame)",
            tick(d.tick),
            tick(expected)
        ));
    }
    if d.digest.len() != 64
        || !d
            .digest
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return Err(format!(
            "the digest of {robot} is not a SHA-256 as 64 lowercase hex digits: {:?}",
            d.digest
        ));
    }
    Ok(d.digest.clone())
}

/// What a signed answer to a lease query says.
#[derive(Debug, PartialEq, Eq)]
pub enum LeaseVerdict {
    /// The brain answers the query: it serves exactly these robots.
    Passed(Vec<String>),
    /// The brain answers the query, but serves other robots than it holds: why.
    Failed(String),
    /// Not an answer to this query (unreadable, another challenge, session or brain): why.
    NotAnAnswer(String),
}

/// Judge `bytes`, a signed answer to lease query `q`, read through proto's checked decoder.
pub fn lease_answer(q: &LeaseQuery, bytes: &[u8]) -> LeaseVerdict {
    let a = match swarmstep_proto::decode::lease_answer(bytes) {
        Ok(a) => a,
        Err(e) => {
            return LeaseVerdict::NotAnAnswer(format!(
                "unparseable answer to the lease query of brain {}: {e}",
                q.brain
            ));
        }
    };
    if a.answer != q.challenge || a.brain != q.brain || a.session != q.session {
        return LeaseVerdict::NotAnAnswer(format!(
            "the answer to the lease query of brain {} does not match it (brain {:?}, session {:?}, {} challenge)",
            q.brain,
            a.brain,
            a.session,
            if a.answer == q.challenge {
                "its"
            } else {
                "another"
            }
        ));
    }
    let mut asked: Vec<&str> = q.leases.iter().map(|l| l.robot.as_str()).collect();
    let mut got: Vec<&str> = a.robots.iter().map(String::as_str).collect();
    asked.sort_unstable();
    got.sort_unstable();
    if asked == got {
        LeaseVerdict::Passed(a.robots)
    } else {
        LeaseVerdict::Failed(format!(
            "brain {} answered its lease query serving {got:?}, but it holds {asked:?}",
            q.brain
        ))
    }
}
