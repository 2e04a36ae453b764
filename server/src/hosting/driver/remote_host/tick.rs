//! A tick of the remote brains, as named steps of [`RemoteHost::tick`]: begin it, send the
//! frames of the robots still missing to their brains, collect the answers in slices,
//! [`account`] for each (judge, count, tell a brain why its replies were refused), apply the
//! deadline policy to the robots left without a command, and close the tick.

use super::{RTT_WINDOW, RemoteHost, RobotLink};
use crate::remote::{Batch, BatchAnswer, BatchOutcome, InFlight, Missed, Verdict, judge, missed};
use crate::session::{Experiment, ExperimentError};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;
use swarmstep_proto::remote::Refused;
use swarmstep_proto::{MotorCommand, SensorFrame};

/// The longest the session's thread waits for a tick's answers before it looks at its requests
/// again (a reader, a signal or a pause waits at most this for a tick whose brain takes long).
const IN_FLIGHT_SLICE: Duration = Duration::from_millis(20);

impl RemoteHost {
    /// Try to close the tick in flight: None while it waits (`stall` says why). The steps, in
    /// order: begin the tick, send the frames still missing, collect the answers of a slice,
    /// account for them, apply the deadline policy to the robots left without a command, close.
    pub(crate) fn tick(
        &mut self,
        exp: &mut Experiment,
    ) -> Option<Result<Vec<swarmstep_proto::Event>, ExperimentError>> {
        let missing = self.never_attached();
        if !missing.is_empty() {
            self.stall = Some(format!("waiting for the brains of {missing:?} to attach"));
            return None;
        }
        let tick = self.begin(exp);
        let served = self.served_robots();
        if self.in_flight.is_none() {
            self.send_missing(tick, &served);
        }
        let answers = self.collect()?;
        self.account_answers(tick, answers);
        match self.apply_deadline(tick, &served) {
            Err(e) => return Some(Err(e)),
            Ok(waiting) if !waiting.is_empty() => {
                self.stall = Some(format!(
                    "tick {tick} waits for the brain of {}",
                    waiting.join(", ")
                ));
                return None;
            }
            Ok(_) => {}
        }
        self.stall = None;
        Some(self.close(exp))
    }

    /// The tick in flight (begun now if none is), its frames under the robots' leases as they
    /// stand now: a take-over while the tick waits sends its frames again under the new owner's
    /// epoch. Returns its tick.
    fn begin(&mut self, exp: &Experiment) -> u64 {
        let (pending, _) = self
            .pending
            .get_or_insert_with(|| (exp.begin_tick(), BTreeMap::new()));
        for f in &mut pending.frames {
            if let Some(l) = self.robots.get(&f.robot) {
                f.epoch = l.epoch;
            }
        }
        pending.tick
    }

    /// The robots whose holder is there and has answered its lease query.
    fn served_robots(&self) -> BTreeSet<String> {
        self.robots
            .keys()
            .filter(|r| self.served(r))
            .cloned()
            .collect()
    }

    /// Send each brain process one query with the frames of its served robots that have no
    /// command yet.
    fn send_missing(&mut self, tick: u64, served: &BTreeSet<String>) {
        let Some((pending, got)) = self.pending.as_ref() else {
            return;
        };
        let mut by_brain: BTreeMap<String, Vec<&SensorFrame>> = BTreeMap::new();
        for f in &pending.frames {
            if got.contains_key(&f.robot) || !served.contains(&f.robot) {
                continue;
            }
            if let Some(b) = self.robots.get(&f.robot).and_then(|l| l.holder.clone()) {
                by_brain.entry(b).or_default().push(f);
            }
        }
        let batches: Vec<Batch<'_>> = by_brain
            .iter()
            .map(|(brain, frames)| Batch {
                brain,
                frames: frames.clone(),
                encoding: self
                    .brains
                    .get(brain)
                    .map(|l| l.encoding)
                    .unwrap_or_default(),
            })
            .collect();
        if !batches.is_empty() {
            let deadline = Duration::from_millis(self.options.timeout_ms.max(1));
            self.in_flight = Some(self.link.send(tick, &batches, deadline));
        }
    }

    /// The answers to the queries out, once every one is in or timed out: waited a slice at a
    /// time (the session takes requests between slices), `None` while they are not. A tick that
    /// already stalled stays stalled (and says why) while it is retried.
    fn collect(&mut self) -> Option<Vec<(BatchAnswer, Vec<SensorFrame>)>> {
        let Some(f) = self.in_flight.as_mut() else {
            return Some(Vec::new());
        };
        if !f.wait(&self.link, Some(IN_FLIGHT_SLICE)) {
            return None;
        }
        let answers = self
            .in_flight
            .take()
            .map(InFlight::answers)
            .unwrap_or_default();
        self.last_exchange = answers.iter().map(|(x, _)| x.rtt).max();
        Some(answers)
    }

    /// [`account`] for the answers of the tick in flight.
    fn account_answers(&mut self, tick: u64, answers: Vec<(BatchAnswer, Vec<SensorFrame>)>) {
        let Some((_, got)) = self.pending.as_mut() else {
            return;
        };
        let link = &self.link;
        account(
            &mut self.robots,
            &mut |brain, tick, rejected| link.reject(brain, tick, rejected),
            got,
            self.options.timeout_ms,
            tick,
            answers,
        );
    }

    /// The deadline policy for every robot still without a command: hold its last command,
    /// wait (the robots waited for are returned), or fail the tick (which is dropped).
    fn apply_deadline(
        &mut self,
        tick: u64,
        served: &BTreeSet<String>,
    ) -> Result<Vec<String>, ExperimentError> {
        let Some((_, got)) = self.pending.as_mut() else {
            return Ok(Vec::new());
        };
        let mut waiting = Vec::new();
        for (robot, l) in &mut self.robots {
            if got.contains_key(robot) {
                continue;
            }
            let why = if served.contains(robot) {
                l.status.last_error.clone().unwrap_or_default()
            } else {
                match l.holder.as_deref().map(|b| (b, self.brains.get(b))) {
                    Some((b, Some(link))) if link.present => format!(
                        "its brain (brain {b}) has not answered its lease query yet; no brain serves tick {tick}"
                    ),
                    Some((b, _)) => {
                        format!("its brain detached (brain {b}); no brain serves tick {tick}")
                    }
                    None => format!("no brain holds it; no brain serves tick {tick}"),
                }
            };
            match missed(self.options.deadline, robot, tick, l.last.as_ref(), &why) {
                Missed::Wait(w) => waiting.push(w),
                Missed::Hold(cmd) => {
                    l.status.holds += 1;
                    got.insert(robot.clone(), cmd);
                }
                Missed::Fail(message) => {
                    self.pending = None;
                    self.in_flight = None;
                    return Err(ExperimentError::Brain {
                        robot: robot.clone(),
                        message,
                    });
                }
            }
        }
        Ok(waiting)
    }

    /// Every robot has its command: finish the tick in the experiment and keep what it applied
    /// (for the journal).
    fn close(
        &mut self,
        exp: &mut Experiment,
    ) -> Result<Vec<swarmstep_proto::Event>, ExperimentError> {
        let Some((pending, got)) = self.pending.take() else {
            return Ok(Vec::new());
        };
        self.applied = Some((pending.tick, got.clone()));
        let done = exp.finish_tick(pending, got);
        self.set_tick(exp.tick());
        done
    }
}

/// Take in each brain's answer to its batch of `tick`: judge every robot of it under the leases
/// as they stand now, count the outcome against the robot, keep the good commands in `got`, and
/// tell each brain why its rejected replies were refused (`reject`). Sans-IO: the answers in,
/// the counters and commands out.
fn account(
    robots: &mut BTreeMap<String, RobotLink>,
    reject: &mut dyn FnMut(&str, u64, Vec<Refused>),
    got: &mut BTreeMap<String, MotorCommand>,
    timeout_ms: u64,
    tick: u64,
    answers: Vec<(BatchAnswer, Vec<SensorFrame>)>,
) {
    for (x, frames) in answers {
        let sent: Vec<&swarmstep_proto::SensorFrame> = frames.iter().collect();
        let ms = x.rtt.as_secs_f64() * 1e3;
        // Robots taken over while the query was out: whatever their former owner answered
        // (or did not) is stale — the take-over counts as replaced, never as its timeout.
        let replaced: BTreeMap<&str, u64> = sent
            .iter()
            .filter_map(|f| {
                let now = robots.get(&f.robot)?.epoch;
                (now != f.epoch).then_some((f.robot.as_str(), now))
            })
            .collect();
        let fenced = |robot: &str, epoch: u64| {
            format!(
                "the query went to brain {} under epoch {}, and robot {robot} was taken over (epoch {epoch}) before it answered",
                x.brain,
                sent.iter()
                    .find(|f| f.robot == robot)
                    .map_or(0, |f| f.epoch)
            )
        };
        let verdicts: Vec<(String, Verdict)> = match &x.outcome {
            BatchOutcome::Commands(c) => judge(&sent, c),
            BatchOutcome::Rejected(why) => sent
                .iter()
                .map(|f| (f.robot.clone(), Verdict::Reject(why.clone())))
                .collect(),
            BatchOutcome::Timeout | BatchOutcome::NoBrain => Vec::new(),
        }
        .into_iter()
        .map(|(r, v)| match replaced.get(r.as_str()) {
            Some(&epoch) => {
                let why = fenced(&r, epoch);
                (r, Verdict::Stale(why))
            }
            None => (r, v),
        })
        .collect();
        for f in &sent {
            let Some(l) = robots.get_mut(&f.robot) else {
                continue;
            };
            l.status.foreign += x.foreign;
            if let (BatchOutcome::Timeout | BatchOutcome::NoBrain, Some(&epoch)) =
                (&x.outcome, replaced.get(f.robot.as_str()))
            {
                l.status.stale += 1;
                l.status.last_error = Some(format!("tick {tick}: {}", fenced(&f.robot, epoch)));
                continue;
            }
            match x.outcome {
                BatchOutcome::Timeout => {
                    l.status.timeouts += 1;
                    l.status.last_error = Some(format!(
                        "no command for tick {tick} from brain {} within {} ms",
                        x.brain, timeout_ms
                    ));
                }
                BatchOutcome::NoBrain => {
                    l.status.timeouts += 1;
                    // The brain's own word on this tick (a refusal) says more: keep it.
                    let own = format!("tick {tick}: ");
                    if l.status
                        .last_error
                        .as_ref()
                        .is_some_and(|e| e.starts_with(&own))
                    {
                        continue;
                    }
                    l.status.last_error = Some(format!(
                        "the query of tick {tick} ended without an answer from brain {} (it \
                         went, or dropped the query)",
                        x.brain
                    ));
                }
                _ => {}
            }
        }
        let mut rejected = Vec::new();
        for (robot, verdict) in verdicts {
            let Some(l) = robots.get_mut(&robot) else {
                continue;
            };
            if let Verdict::Reject(why) = &verdict {
                rejected.push(Refused {
                    robot: robot.clone(),
                    epoch: l.epoch,
                    tick: Some(tick),
                    message: why.clone(),
                });
            }
            match verdict {
                Verdict::Command(cmd) => {
                    l.status.replies += 1;
                    if l.rtts.len() == RTT_WINDOW {
                        l.rtts.pop_front();
                    }
                    l.rtts.push_back(ms);
                    l.last = Some(cmd.clone());
                    got.insert(robot, cmd);
                }
                Verdict::Stale(why) => {
                    l.status.stale += 1;
                    l.status.last_error = Some(format!("tick {tick}: {why}"));
                }
                Verdict::Reject(why) => {
                    l.status.rejects += 1;
                    l.status.last_error = Some(format!("tick {tick}: {why}"));
                }
            }
        }
        if !rejected.is_empty() {
            reject(&x.brain, tick, rejected);
        }
    }
}

#[cfg(test)]
mod tests {
    //! The accounting of a tick's answers, with the answers as inputs: no socket, no sleep.
    use super::*;
    use swarmstep_proto::{ColourSense, PROTOCOL_VERSION};

    fn frame(robot: &str, epoch: u64) -> SensorFrame {
        SensorFrame {
            protocol_version: PROTOCOL_VERSION,
            tick: 7,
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

    fn answer(outcome: BatchOutcome, epoch: u64) -> Vec<(BatchAnswer, Vec<SensorFrame>)> {
        vec![(
            BatchAnswer {
                brain: "old".into(),
                outcome,
                rtt: Duration::from_millis(400),
                foreign: 0,
            },
            vec![frame("r1", epoch)],
        )]
    }

    /// `r1` at epoch `epoch` now, and what `account` makes of `answers` for it.
    fn accounted(
        epoch: u64,
        answers: Vec<(BatchAnswer, Vec<SensorFrame>)>,
    ) -> (RobotLink, BTreeMap<String, MotorCommand>, Vec<Vec<Refused>>) {
        let mut robots = BTreeMap::from([("r1".to_string(), RobotLink::new(0))]);
        robots.get_mut("r1").expect("r1").epoch = epoch;
        let mut got = BTreeMap::new();
        let mut told = Vec::new();
        account(
            &mut robots,
            &mut |_, _, r| told.push(r),
            &mut got,
            400,
            7,
            answers,
        );
        let r1 = robots.remove("r1").expect("r1");
        (r1, got, told)
    }

    #[test]
    fn a_take_over_of_a_hung_owner_counts_its_open_query_as_stale_not_as_a_timeout() {
        // Sent under epoch 1; robot r1 was taken over (epoch 2) before the query timed out.
        let (r1, got, told) = accounted(2, answer(BatchOutcome::Timeout, 1));
        assert_eq!((r1.status.stale, r1.status.timeouts), (1, 0));
        assert!(
            r1.status
                .last_error
                .is_some_and(|e| e.contains("taken over"))
        );
        assert!(got.is_empty() && told.is_empty());
        // Without a take-over, the same is the owner's timeout.
        let (r1, _, _) = accounted(1, answer(BatchOutcome::Timeout, 1));
        assert_eq!((r1.status.stale, r1.status.timeouts), (0, 1));
    }

    #[test]
    fn a_rejected_reply_is_counted_and_its_brain_told_why() {
        let (r1, got, told) = accounted(1, answer(BatchOutcome::Rejected("garbage".into()), 1));
        assert_eq!(r1.status.rejects, 1);
        assert!(got.is_empty());
        assert_eq!(told.len(), 1);
        assert_eq!(told[0][0].message, "garbage");
        assert_eq!(
            (told[0][0].robot.as_str(), told[0][0].tick),
            ("r1", Some(7))
        );
        // The same reply from an owner replaced meanwhile is stale, and nobody is told.
        let (r1, _, told) = accounted(2, answer(BatchOutcome::Rejected("garbage".into()), 1));
        assert_eq!((r1.status.stale, r1.status.rejects), (1, 0));
        assert!(told.is_empty());
    }
}
