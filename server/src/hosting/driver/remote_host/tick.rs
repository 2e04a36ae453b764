//! A tick of the remote brains, as named steps: send the frames of the robots still missing
//! to their brains ([`RemoteHost::tick`]), collect the answers in slices, [`account`] for each
//! (judge, count, tell a brain why its replies were refused), then the deadline policy for the
//! robots left without a command, and close the tick.

use super::{RTT_WINDOW, RemoteHost, RobotLink};
use crate::remote::{
    Batch, BatchAnswer, BatchOutcome, InFlight, Link, Missed, Verdict, judge, missed,
};
use crate::session::{Experiment, ExperimentError};
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;
use swarmstep_proto::remote::Refused;
use swarmstep_proto::{MotorCommand, SensorFrame};

/// The longest the session's thread waits for a tick's answers before it looks at its requests
/// again (a reader, a signal or a pause waits at most this for a tick whose brain takes long).
const IN_FLIGHT_SLICE: Duration = Duration::from_millis(20);

impl RemoteHost {
    /// Try to close the tick in flight: None while it waits (`stall` says why).
    pub(crate) fn tick(
        &mut self,
        exp: &mut Experiment,
    ) -> Option<Result<Vec<swarmstep_proto::Event>, ExperimentError>> {
        let missing = self.never_attached();
        if !missing.is_empty() {
            self.stall = Some(format!("waiting for the brains of {missing:?} to attach"));
            return None;
        }
        let options = self.options;
        if self.pending.is_none() {
            self.pending = Some((exp.begin_tick(), BTreeMap::new()));
        }
        let served: BTreeSet<String> = self
            .robots
            .keys()
            .filter(|r| self.served(r))
            .cloned()
            .collect();
        let (pending, got) = self.pending.as_mut()?;
        let tick = pending.tick;
        // Under the robots' leases as they stand now: a take-over while the tick waits sends
        // its frames again under the new owner's epoch.
        for f in &mut pending.frames {
            if let Some(l) = self.robots.get(&f.robot) {
                f.epoch = l.epoch;
            }
        }
        if self.in_flight.is_none() {
            let mut by_brain: BTreeMap<String, Vec<&swarmstep_proto::SensorFrame>> =
                BTreeMap::new();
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
                let deadline = Duration::from_millis(options.timeout_ms.max(1));
                self.in_flight = Some(self.link.send(tick, &batches, deadline));
            }
        }
        let answers = match self.in_flight.as_mut() {
            None => Vec::new(),
            Some(f) => {
                // Wait a slice at a time: the session takes requests between slices. A tick
                // that already stalled stays stalled (and says why) while it is retried.
                if !f.wait(&self.link, Some(IN_FLIGHT_SLICE)) {
                    return None;
                }
                let answers = self
                    .in_flight
                    .take()
                    .map(InFlight::answers)
                    .unwrap_or_default();
                self.last_exchange = answers.iter().map(|(x, _)| x.rtt).max();
                answers
            }
        };
        account(
            &mut self.robots,
            &self.link,
            got,
            options.timeout_ms,
            tick,
            answers,
        );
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
            match missed(options.deadline, robot, tick, l.last.as_ref(), &why) {
                Missed::Wait(w) => waiting.push(w),
                Missed::Hold(cmd) => {
                    l.status.holds += 1;
                    got.insert(robot.clone(), cmd);
                }
                Missed::Fail(message) => {
                    self.pending = None;
                    self.in_flight = None;
                    return Some(Err(ExperimentError::Brain {
                        robot: robot.clone(),
                        message,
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
        let done = exp.finish_tick(pending, got);
        self.set_tick(exp.tick());
        Some(done)
    }
}

/// Take in each brain's answer to its batch of `tick`: judge every robot of it under the leases
/// as they stand now, count the outcome against the robot, keep the good commands in `got`, and
/// tell each brain why its rejected replies were refused.
fn account(
    robots: &mut BTreeMap<String, RobotLink>,
    link: &Link,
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
            link.reject(&x.brain, tick, rejected);
        }
    }
}
