//! The command loop of a session's thread: step, run, pause, reset, signal, pace, stop, and one
//! tick of the job in hand.
//!
//! *Invariant*: a command is taken only between ticks, or while a tick waits for its remote
//! brains (its frames out, nothing of it applied), and what it changes is journalled before it
//! is answered; a mutating command on a session whose journal cannot be written is refused.

use super::pace::Pacer;
use super::status::status_word;
use super::{Command, Driver, Job, Rest, StopReason, build, panic_message, write_ground_state};
use crate::hosting::journal::Entry;
use crate::hosting::{HostError, SessionInfo, StepOutcome, StreamItem, Until};
use crate::session::ExperimentError;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use swarmstep_proto::{Event, SignalRecord};

impl Driver {
    pub(super) fn handle(&mut self, command: Command) {
        match command {
            Command::Step { ticks, reply } => {
                match self.recover().and_then(|()| self.startable("step")) {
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
                }
            }
            Command::Run {
                until,
                max_ticks,
                pace,
                reply,
            } => {
                let r = self
                    .recover()
                    .and_then(|()| self.startable("run"))
                    .and_then(|()| self.check_run(until, max_ticks))
                    .and_then(|()| {
                        // The pace is wall-clock only, not ground state: it is not journalled.
                        self.note_first(Entry::Run { until, max_ticks })?;
                        let step = self.exp.config().timing.step_seconds;
                        self.job = Some(Job::Run {
                            until,
                            max_ticks,
                            pacer: pace.map(|f| Pacer::new(f, step)),
                        });
                        self.changed();
                        Ok(self.info())
                    });
                let _ = reply.send(r);
            }
            Command::Pace { pace, reply } => {
                let step = self.exp.config().timing.step_seconds;
                let r = match &mut self.job {
                    Some(Job::Run { pacer, .. }) => {
                        match (pacer.as_mut(), pace) {
                            (Some(p), Some(f)) => p.set(f, step),
                            (_, f) => *pacer = f.map(|f| Pacer::new(f, step)),
                        }
                        self.changed();
                        Ok(self.info())
                    }
                    _ => Err(HostError::WrongState(format!(
                        "session is {} ({}), not running a run: only a run has a pace; give \"pace\" with POST /v1/sessions/{{id}}/run",
                        status_word(self.status()),
                        self.reason()
                    ))),
                };
                let _ = reply.send(r);
            }
            Command::Pause { reply } => {
                // A tick whose frames are out is finished first: its brains may have stepped,
                // and the pause lands between ticks, where their digests are the session's.
                while self.job.is_some() && self.answers_out() {
                    self.advance();
                }
                let r = match self.recover().map(|()| self.job.take()) {
                    Err(e) => Err(e),
                    Ok(None) => Err(HostError::WrongState(format!(
                        "session is {} ({}), not running: there is nothing to pause",
                        status_word(self.status()),
                        self.reason()
                    ))),
                    Ok(Some(job @ Job::Step { .. })) => {
                        self.job = Some(job);
                        self.finish_step(Some("paused"));
                        Ok(self.info())
                    }
                    Ok(Some(Job::Run { .. })) => {
                        let reason = format!("paused by request at tick {}", self.exp.tick());
                        let tick = self.exp.tick();
                        if self.note(Entry::Advanced { tick })
                            && self.note(Entry::Paused {
                                reason: reason.clone(),
                            })
                        {
                            self.take_digests();
                            self.rest = Rest::Paused(reason);
                            self.changed();
                            Ok(self.info())
                        } else {
                            Err(self.lost())
                        }
                    }
                };
                let _ = reply.send(r);
            }
            Command::Reset { seed, reply } => {
                let r = if self.job.is_some() {
                    Err(HostError::WrongState(format!(
                        "session is running ({}); POST /v1/sessions/{{id}}/pause first, then reset",
                        self.reason()
                    )))
                } else {
                    self.recover().and_then(|()| self.reset(seed))
                };
                let _ = reply.send(r);
            }
            Command::Signal {
                value,
                robots,
                at_tick,
                reply,
            } => {
                let r = self
                    .recover()
                    .and_then(|()| self.signal(value, robots, at_tick));
                let _ = reply.send(r);
            }
            Command::Query(f) => {
                // A panicking query drops its reply channel (the caller sees an internal error);
                // the session itself goes on.
                let _ = catch_unwind(AssertUnwindSafe(|| f(&self.exp, &self.log)));
            }
            Command::Snapshot {
                robot,
                trace_of,
                reply,
            } => {
                let _ = reply.send(Ok(self.brain_read(&robot, trace_of.as_deref())));
            }
            Command::Stop { .. } => {}
        }
    }

    /// Whether a step or run may start now.
    pub(super) fn startable(&self, what: &str) -> Result<(), HostError> {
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

    pub(super) fn check_run(&self, until: Until, max_ticks: Option<u64>) -> Result<(), HostError> {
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

    /// Back to tick 0 of the same config, under `seed` (else the session's own): a fresh
    /// experiment, an empty signal log and event log; remote brains get new leases and build
    /// their brains afresh (docs/PROTOCOL.md, "Reset").
    pub(super) fn reset(&mut self, seed: Option<u64>) -> Result<SessionInfo, HostError> {
        let config = self.exp.config().clone();
        let seed = seed.unwrap_or(self.exp.seed());
        let built = catch_unwind(AssertUnwindSafe(|| {
            build(
                self.remote.as_ref(),
                self.history_limit,
                config.clone(),
                seed,
            )
        }));
        match built {
            Ok(Ok(exp)) => {
                // A damaged journal is set aside for a new one; then the reset is written.
                self.repair()?;
                let reseed = (seed != self.exp.seed()).then_some(seed);
                self.note_first(Entry::Reset { seed: reseed })?;
                self.exp = exp;
                self.unpublish();
                if let Some(host) = &mut self.remote {
                    host.reset(&config, seed);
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

    pub(super) fn signal(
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
        match self.exp.check_signal(&record) {
            Ok(()) => {
                let at = self.exp.tick();
                self.note_first(Entry::Signal {
                    at,
                    record: record.clone(),
                })?;
                self.exp
                    .inject(record.clone())
                    .map_err(|e| HostError::Internal(e.to_string()))?;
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
    pub(super) fn advance(&mut self) {
        match &self.job {
            None => return,
            Some(Job::Step { target, .. }) if self.exp.tick() >= *target => {
                self.finish_step(None);
                return;
            }
            Some(Job::Run {
                until, max_ticks, ..
            }) => {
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
        let began = std::time::Instant::now();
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
                crate::metrics::global().tick(began.elapsed());
                if let Some((tick, commands)) = self.remote.as_mut().and_then(|h| h.applied.take())
                    && !self.note(Entry::Commands { tick, commands })
                {
                    return;
                }
                self.note_progress(&events);
                let rewarded = events.iter().any(|e| matches!(e, Event::Reward { .. }));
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
                // A paced run streams every tick; so does every tick that delivered a reward,
                // whose frame holds the biases the reward left (the bias figure, live).
                let paced = match &mut self.job {
                    Some(Job::Run { pacer: Some(p), .. }) => {
                        p.ticked(std::time::Instant::now());
                        true
                    }
                    _ => false,
                };
                self.maybe_frame(paced || rewarded);
            }
            Ok(Err(e)) => self.fail(format!("tick {}: {e}", self.exp.tick())),
            Err(p) => self.fail(format!(
                "tick {} panicked: {}",
                self.exp.tick(),
                panic_message(&p)
            )),
        }
    }

    pub(super) fn finish_step(&mut self, interrupted: Option<&str>) {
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
        let reason = match interrupted {
            None => format!("stepped {done} ticks"),
            Some(why) => format!("{why} during a step, after {done} ticks"),
        };
        // The status is journalled too: a finished session stepped on is paused after a restart.
        if !(self.note(Entry::Advanced { tick })
            && self.note(Entry::Paused {
                reason: reason.clone(),
            }))
        {
            let _ = reply.send(Err(self.lost()));
            return;
        }
        self.take_digests();
        self.rest = Rest::Paused(reason);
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

    pub(super) fn finish_run(&mut self, by: Until, why: String) {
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
        self.take_digests();
        self.rest = Rest::Finished(by, why);
        self.changed();
    }

    /// The session fails: its job ends, and the failure is journalled.
    pub(super) fn fail(&mut self, message: String) {
        self.set_failed(message.clone());
        let tick = self.exp.tick();
        self.note(Entry::Failed { tick, message });
    }

    /// End the job in hand (a step in flight answers with the failure) and stand failed.
    pub(super) fn set_failed(&mut self, message: String) {
        if let Some(Job::Step { reply, .. }) = self.job.take() {
            let _ = reply.send(Err(match self.not_durable() {
                Some(why) => HostError::NotDurable(why),
                None => HostError::SessionFailed(message.clone()),
            }));
        }
        self.rest = Rest::Failed(message);
        self.unpublish();
        self.changed();
    }

    /// The answer to a request whose change could not be journalled (the session failed).
    pub(super) fn lost(&self) -> HostError {
        match self.not_durable() {
            Some(why) => HostError::NotDurable(why),
            None => HostError::SessionFailed(self.reason()),
        }
    }

    pub(super) fn stop(&mut self, reason: StopReason, write_to: Option<&Path>) {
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
        // A delete removes the session's directory (the registry does, before it answers); a
        // shutdown records how far the session got, if its journal can be written.
        if reason == StopReason::Shutdown && self.not_durable().is_none() {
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
}
