//! The session thread's side of durability: what it writes to its journal as things happen
//! ([`Driver::note`]), and how a restarted server's thread replays a journal to rebuild the
//! session exactly as it stood at its last durable tick ([`Driver::replay`]).

use super::super::journal::{self, Created, Entry, Journal, Recovered};
use super::{Driver, HostError, Rest, build, panic_message};
use crate::session::ExperimentError;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use swarmstep_proto::Event;

/// Whether and how a session's thread keeps a journal.
/// A restored session's reason while its journal is replayed (and before: from the moment the
/// registry lists it), so that nobody reads it as ready before the replay is done.
pub(crate) const RESTORING: &str = "restoring: replaying its journal";

pub(crate) enum Plan {
    /// No data dir: nothing is written.
    None,
    /// A new session: its journal starts in this directory.
    New(PathBuf, Box<Created>),
    /// A session of an earlier run of the server: replay what its journal holds, then go on
    /// appending to it.
    Restore(PathBuf, Box<Recovered>),
}

/// Open the journal a plan asks for; with `Restore`, also the entries to replay.
pub(crate) fn open(plan: Plan) -> Result<(Option<Journal>, Option<Recovered>), HostError> {
    let cannot = |dir: &std::path::Path, e: std::io::Error| {
        HostError::Internal(format!(
            "cannot write the session's journal in {}: {e}",
            dir.display()
        ))
    };
    match plan {
        Plan::None => Ok((None, None)),
        Plan::New(dir, created) => Journal::create(&dir, *created)
            .map(|j| (Some(j), None))
            .map_err(|e| cannot(&dir, e)),
        Plan::Restore(dir, recovered) => Journal::reopen(&dir)
            .map(|j| (Some(j), Some(*recovered)))
            .map_err(|e| cannot(&dir, e)),
    }
}

impl Driver {
    /// Write `entry` to the journal before what it records is acknowledged. A journal that cannot
    /// be written fails the session: it would no longer be durable, and saying so is better
    /// than losing it silently.
    pub(super) fn note(&mut self, entry: Entry) -> bool {
        let Some(j) = &mut self.journal else {
            return true;
        };
        match j.append(&entry) {
            Ok(()) => {
                if let Entry::Advanced { .. } | Entry::Commands { .. } = entry {
                    self.since_advance = 0;
                }
                true
            }
            Err(e) => {
                let message = format!(
                    "cannot write its journal in {}: {e}; what it did since is not durable",
                    j.dir().display()
                );
                tracing::error!(session = %self.id, "{message}");
                self.journal = None;
                self.fail(message);
                false
            }
        }
    }

    /// Append a numbered event to the events file (derived data: a failure only warns).
    pub(super) fn note_event(&mut self, e: &super::SeqEvent) {
        if let Some(j) = &mut self.journal
            && let Err(err) = j.event(e)
        {
            tracing::warn!(session = %self.id, "cannot append to events.jsonl: {err}");
        }
    }

    /// Write how far the session is, if a reward happened or enough ticks went by.
    pub(super) fn note_progress(&mut self, events: &[Event]) {
        self.since_advance += 1;
        if events.iter().any(|e| matches!(e, Event::Reward { .. }))
            || self.since_advance >= journal::ADVANCE_EVERY
        {
            let tick = self.exp.tick();
            self.note(Entry::Advanced { tick });
        }
    }

    /// Rebuild the session from its journal: the same ticks with the same signals (and, for
    /// remote robots, the same commands) give the same world, brains, history and numbered
    /// events, bit for bit. Ends paused at the last durable tick, or finished or failed as the
    /// journal says.
    pub(super) fn replay(&mut self, recovered: Recovered) {
        self.rest = Rest::Paused(RESTORING.into());
        self.mirror();
        let mut running = None;
        let outcome = catch_unwind(AssertUnwindSafe(|| -> Result<(), String> {
            for entry in recovered.entries {
                match entry {
                    Entry::Created(_) | Entry::Deleted => {}
                    Entry::Signal { at, record } => {
                        self.replay_to(at)?;
                        self.exp
                            .inject(record)
                            .map_err(|e| format!("signal at tick {at}: {e}"))?;
                    }
                    Entry::Advanced { tick } => self.replay_to(tick)?,
                    Entry::Commands { tick, commands } => {
                        self.replay_to(tick)?;
                        if self.exp.tick() != tick {
                            return Err(format!(
                                "commands of tick {tick}, but the replay stands at tick {}",
                                self.exp.tick()
                            ));
                        }
                        let pending = self.exp.begin_tick();
                        let events = self
                            .exp
                            .finish_tick(pending, commands)
                            .map_err(|e| format!("tick {tick}: {e}"))?;
                        for e in events {
                            self.log.push(e);
                        }
                    }
                    Entry::Event { event } => {
                        self.replay_to(event.tick())?;
                        self.log.push(event);
                    }
                    Entry::Run { until, max_ticks } => running = Some((until, max_ticks)),
                    Entry::Paused { reason } => {
                        running = None;
                        self.rest = Rest::Paused(reason);
                    }
                    Entry::Finished { by, reason } => {
                        running = None;
                        self.rest = Rest::Finished(by, reason);
                    }
                    Entry::Failed { tick, message } => {
                        running = None;
                        self.replay_to(tick)?;
                        self.rest = Rest::Failed(message);
                    }
                    Entry::Reset { seed } => {
                        running = None;
                        let config = self.exp.config().clone();
                        let seed = seed.unwrap_or(self.exp.seed());
                        self.exp = build(self.remote.as_ref(), config.clone(), seed)
                            .map_err(|e| format!("reset: {e}"))?;
                        if let Some(host) = &mut self.remote {
                            host.reset(&config, seed);
                        }
                        self.log.clear();
                        self.rest = Rest::Paused("reset".into());
                    }
                    Entry::Digests { tick, digests } => {
                        self.replay_to(tick)?;
                        if let Some(host) = &mut self.remote {
                            host.restore_digests(tick, &digests);
                        }
                    }
                }
            }
            Ok(())
        }));
        let tick = self.exp.tick();
        match outcome {
            Ok(Ok(())) => {
                if let Some((until, _)) = running {
                    self.rest = Rest::Paused(format!(
                        "restored after a restart at tick {tick}, its last durable tick; it was running until {until}: POST /v1/sessions/{}/run to go on",
                        self.id
                    ));
                } else if let Rest::Paused(_) = self.rest {
                    self.rest = Rest::Paused(format!("restored after a restart at tick {tick}"));
                }
                tracing::info!(session = %self.id, tick, "restored from its journal");
            }
            Ok(Err(why)) => {
                self.rest = Rest::Failed(format!("restoring from its journal: {why}"));
                tracing::error!(session = %self.id, "restoring from its journal: {why}");
            }
            Err(p) => {
                let why = format!("replaying its journal panicked: {}", panic_message(&p));
                tracing::error!(session = %self.id, "{why}");
                self.rest = Rest::Failed(why);
            }
        }
        // The events file may hold events past the durable tick: write the replayed ones.
        if let Some(j) = &mut self.journal
            && let Err(e) = j.rewrite_events(self.log.iter())
        {
            tracing::warn!(session = %self.id, "cannot rewrite events.jsonl: {e}");
        }
        self.changed();
    }

    /// Run ticks with the in-process brains up to `tick`. A session with remote brains replays
    /// ticks only from their recorded commands, so it never runs ahead here.
    fn replay_to(&mut self, tick: u64) -> Result<(), String> {
        if self.remote.is_some() {
            return Ok(());
        }
        while self.exp.tick() < tick {
            let events = self
                .exp
                .step()
                .map_err(|e: ExperimentError| format!("tick {}: {e}", self.exp.tick()))?;
            for e in events {
                self.log.push(e);
            }
        }
        Ok(())
    }
}
