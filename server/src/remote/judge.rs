//! The judge, sans-IO: which reply to a tick query is the brain's (its signature), which of its
//! commands is applied, stale or rejected (a command under the robot's epoch that passes the
//! command rules), whether a lease answer answers its query, what the deadline policy makes of
//! a robot without a command, and the rules of a digest. Messages in, verdicts out: no socket,
//! no clock.

use std::collections::HashMap;
use swarmstep_proto::api::Deadline;
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::remote::{CommandBatch, LeaseQuery, Refused, StateDigest};
use swarmstep_proto::{MotorCommand, PROTOCOL_VERSION, SensorFrame};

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

/// Judge one reply to the tick query of `brain` for `tick`: `None` if it is not the brain's (not
/// signed as `command` under the session's key: foreign, whatever it says), else the batch read
/// through proto's checked decoder for this session, brain and tick, or why it is rejected.
pub fn tick_reply(
    key: &str,
    session: &str,
    brain: &str,
    tick: u64,
    bytes: &[u8],
    sig: Option<&[u8]>,
) -> Option<Result<CommandBatch, String>> {
    attach::verify(key, Kind::Command, session, brain, bytes, sig).ok()?;
    Some(match swarmstep_proto::decode::command_batch_layout(bytes) {
        Ok(b) if b.protocol_version != PROTOCOL_VERSION => Err(format!(
            "the reply speaks protocol version {}, the server {PROTOCOL_VERSION}",
            b.protocol_version
        )),
        Ok(b) if b.session != session || b.brain != brain || b.tick != tick => Err(format!(
            "the reply is for session {:?} brain {:?} tick {}; the query was session {session:?} brain {brain:?} tick {tick}",
            b.session, b.brain, b.tick
        )),
        Ok(b) => Ok(b),
        Err(e) => Err(format!("unparseable reply: {e}")),
    })
}

/// What the deadline policy makes of a robot whose tick closed without a good command.
#[derive(Debug, PartialEq)]
pub enum Missed {
    /// `wait`: the tick stays open (why, for the session's reason).
    Wait(String),
    /// `hold`: this command (the robot's last, or stopped wheels) is applied and counted.
    Hold(MotorCommand),
    /// `fail`: the session fails, saying why.
    Fail(String),
}

/// The deadline policy `deadline` for `robot` at `tick`, whose last applied command is `last`
/// and which has no good command because of `why`.
pub fn missed(
    deadline: Deadline,
    robot: &str,
    tick: u64,
    last: Option<&MotorCommand>,
    why: &str,
) -> Missed {
    match deadline {
        Deadline::Wait => Missed::Wait(format!("{robot} ({why})")),
        Deadline::Hold => {
            let mut cmd = last
                .cloned()
                .unwrap_or_else(|| MotorCommand::stopped(tick, robot));
            cmd.tick = tick;
            Missed::Hold(cmd)
        }
        Deadline::Fail => Missed::Fail(format!(
            "missed its deadline at tick {tick} (policy fail): {why}"
        )),
    }
}

#[cfg(test)]
mod tests {
    //! The rules, with the time and the messages as inputs: no socket, no sleep.
    use super::*;
    use swarmstep_proto::ColourSense;
    use swarmstep_proto::remote::{Lease, LeaseAnswer};

    const KEY: &str = "00112233445566778899aabbccddeeff";
    const BRAIN: &str = "5d41402abc4b2a76b9719d911017c592";

    fn frame(robot: &str, epoch: u64) -> SensorFrame {
        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: 42,
            robot: robot.into(),
            epoch,
            contact: [false, false],
            distance: [0.0, 0.0],
            colours: vec![ColourSense {
                colour: "blue".into(),
                vision: [0.0, 0.0, 0.0],
                touch: [false, false],
            }],
            signals: Vec::new(),
        }
    }

    fn command(robot: &str, epoch: u64) -> MotorCommand {
        MotorCommand {
            protocol_version: PROTOCOL_VERSION,
            tick: 42,
            robot: robot.into(),
            epoch,
            left: 0.05,
            right: 0.03,
            bias: None,
        }
    }

    fn batch(commands: Vec<MotorCommand>, refused: Vec<Refused>) -> CommandBatch {
        CommandBatch {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: BRAIN.into(),
            tick: 42,
            commands,
            refused,
        }
    }

    #[test]
    fn a_command_under_the_current_epoch_is_applied() {
        let f = frame("r1", 3);
        let v = judge(&[&f], &batch(vec![command("r1", 3)], vec![]));
        assert_eq!(v, vec![("r1".into(), Verdict::Command(command("r1", 3)))]);
    }

    #[test]
    fn a_command_under_an_older_epoch_is_stale_and_a_newer_one_rejected() {
        let f = frame("r1", 3);
        let old = judge(&[&f], &batch(vec![command("r1", 2)], vec![]));
        assert!(matches!(&old[0].1, Verdict::Stale(why) if why.contains("epoch 2")));
        let new = judge(&[&f], &batch(vec![command("r1", 4)], vec![]));
        assert!(matches!(&new[0].1, Verdict::Reject(why) if why.contains("epoch 4")));
    }

    /// A take-over while the old owner hangs: the frames now carry the new owner's epoch, so
    /// whatever the old owner sends at last is stale, never applied.
    #[test]
    fn the_late_answer_of_a_hung_owner_after_a_take_over_is_stale() {
        let after_take_over = frame("r1", 2);
        let late = batch(
            vec![command("r1", 1)],
            vec![Refused {
                robot: "r2".into(),
                epoch: 1,
                tick: Some(42),
                message: "busy".into(),
            }],
        );
        let r2 = frame("r2", 2);
        let v = judge(&[&after_take_over, &r2], &late);
        assert!(matches!(v[0].1, Verdict::Stale(_)), "{v:?}");
        assert!(matches!(v[1].1, Verdict::Stale(_)), "{v:?}");
    }

    #[test]
    fn a_missing_entry_and_a_signed_refusal_are_rejects() {
        let (f1, f2) = (frame("r1", 1), frame("r2", 1));
        let refusal = Refused {
            robot: "r2".into(),
            epoch: 1,
            tick: Some(42),
            message: "no".into(),
        };
        let v = judge(&[&f1, &f2], &batch(vec![command("r3", 1)], vec![refusal]));
        assert!(matches!(&v[0].1, Verdict::Reject(w) if w.contains("r3") && w.contains("r1")));
        assert!(matches!(&v[1].1, Verdict::Reject(w) if w.contains("refused the frame: no")));
    }

    #[test]
    fn a_command_that_breaks_a_rule_is_rejected() {
        let f = frame("r1", 1);
        let mut c = command("r1", 1);
        c.bias = Some(vec![1.0, 2.0]);
        let v = judge(&[&f], &batch(vec![c], vec![]));
        assert!(
            matches!(&v[0].1, Verdict::Reject(w) if w.contains("bias")),
            "{v:?}"
        );
    }

    fn signed(key: &str, brain: &str, b: &CommandBatch) -> (Vec<u8>, String) {
        let body = serde_json::to_vec(b).unwrap();
        let sig = attach::sign(key, Kind::Command, "s1", brain, &body);
        (body, sig)
    }

    #[test]
    fn only_a_reply_signed_for_the_brain_under_the_key_is_judged() {
        let b = batch(vec![command("r1", 1)], vec![]);
        let (body, sig) = signed(KEY, BRAIN, &b);
        assert_eq!(
            tick_reply(KEY, "s1", BRAIN, 42, &body, Some(sig.as_bytes())),
            Some(Ok(b.clone()))
        );
        // Forged: signed with another key.
        let (body, forged) = signed("ffeeddccbbaa99887766554433221100", BRAIN, &b);
        assert_eq!(
            tick_reply(KEY, "s1", BRAIN, 42, &body, Some(forged.as_bytes())),
            None
        );
        // A foreign signer: the key, but signed as another brain.
        let other = "0123456789abcdef0123456789abcdef";
        let (body, theirs) = signed(KEY, other, &b);
        assert_eq!(
            tick_reply(KEY, "s1", BRAIN, 42, &body, Some(theirs.as_bytes())),
            None
        );
        // Unsigned, or the signature of another message.
        assert_eq!(tick_reply(KEY, "s1", BRAIN, 42, &body, None), None);
        let (_, sig) = signed(KEY, BRAIN, &b);
        let mut tampered = body.clone();
        tampered.push(b' ');
        assert_eq!(
            tick_reply(KEY, "s1", BRAIN, 42, &tampered, Some(sig.as_bytes())),
            None
        );
        // Signed right, but the answer to another tick: the owner's reject.
        let (body, sig) = signed(KEY, BRAIN, &b);
        assert!(matches!(
            tick_reply(KEY, "s1", BRAIN, 43, &body, Some(sig.as_bytes())),
            Some(Err(why)) if why.contains("tick 42")
        ));
        let sig = attach::sign(KEY, Kind::Command, "s1", BRAIN, b"{\"tick\":");
        assert!(matches!(
            tick_reply(KEY, "s1", BRAIN, 42, b"{\"tick\":", Some(sig.as_bytes())),
            Some(Err(why)) if why.starts_with("unparseable")
        ));
    }

    fn lease_query() -> LeaseQuery {
        LeaseQuery {
            protocol_version: PROTOCOL_VERSION,
            session: "s1".into(),
            brain: BRAIN.into(),
            challenge: "c0ffee".into(),
            reason: "attach".into(),
            leases: vec![Lease {
                robot: "r1".into(),
                epoch: 1,
                setup: None,
            }],
        }
    }

    fn answer(challenge: &str, robots: &[&str], version: u32) -> Vec<u8> {
        serde_json::to_vec(&LeaseAnswer {
            protocol_version: version,
            session: "s1".into(),
            brain: BRAIN.into(),
            answer: challenge.into(),
            robots: robots.iter().map(|r| r.to_string()).collect(),
        })
        .unwrap()
    }

    #[test]
    fn a_lease_answer_passes_only_for_its_challenge_and_robots() {
        let q = lease_query();
        assert_eq!(
            lease_answer(&q, &answer("c0ffee", &["r1"], PROTOCOL_VERSION)),
            LeaseVerdict::Passed(vec!["r1".into()])
        );
        assert!(matches!(
            lease_answer(&q, &answer("stale", &["r1"], PROTOCOL_VERSION)),
            LeaseVerdict::NotAnAnswer(w) if w.contains("another challenge")
        ));
        assert!(matches!(
            lease_answer(&q, &answer("c0ffee", &["r1", "r2"], PROTOCOL_VERSION)),
            LeaseVerdict::Failed(w) if w.contains("r2")
        ));
        assert!(matches!(
            lease_answer(&q, &answer("c0ffee", &["r1"], PROTOCOL_VERSION + 1)),
            LeaseVerdict::NotAnAnswer(w) if w.contains("protocol_version")
        ));
        assert!(matches!(
            lease_answer(&q, b"[]"),
            LeaseVerdict::NotAnAnswer(w) if w.starts_with("unparseable")
        ));
    }

    #[test]
    fn each_deadline_policy_does_what_it_says() {
        let last = command("r1", 1);
        assert_eq!(
            missed(Deadline::Wait, "r1", 50, Some(&last), "no answer"),
            Missed::Wait("r1 (no answer)".into())
        );
        let mut held = last.clone();
        held.tick = 50;
        assert_eq!(
            missed(Deadline::Hold, "r1", 50, Some(&last), "no answer"),
            Missed::Hold(held)
        );
        assert_eq!(
            missed(Deadline::Hold, "r1", 50, None, "no answer"),
            Missed::Hold(MotorCommand::stopped(50, "r1"))
        );
        assert!(matches!(
            missed(Deadline::Fail, "r1", 50, None, "no answer"),
            Missed::Fail(w) if w.contains("tick 50") && w.contains("no answer")
        ));
    }

    #[test]
    fn a_digest_is_kept_only_under_the_epoch_for_the_last_tick_as_sha256() {
        let d = |epoch, tick, digest: &str| StateDigest {
            robot: "r1".into(),
            epoch,
            tick,
            digest: digest.into(),
        };
        let hex = "ab".repeat(32);
        assert_eq!(
            check_digest(&d(2, Some(9), &hex), "r1", 2, Some(9)),
            Ok(hex.clone())
        );
        assert!(check_digest(&d(1, Some(9), &hex), "r1", 2, Some(9)).is_err());
        assert!(check_digest(&d(2, Some(8), &hex), "r1", 2, Some(9)).is_err());
        assert!(check_digest(&d(2, None, &hex), "r1", 2, Some(9)).is_err());
        assert!(check_digest(&d(2, Some(9), "AB"), "r1", 2, Some(9)).is_err());
        assert_eq!(expected_digest_tick(10, 10), None);
        assert_eq!(expected_digest_tick(0, 10), Some(9));
    }
}
