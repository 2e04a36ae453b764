//! The session thread's side of durability: what it writes to its journal as things happen
//! ([`Driver::note`], [`Driver::note_first`]), what it does when the journal cannot be written,
//! and how a restarted server's thread replays a journal to rebuild the session exactly as it
//! stood at its last durable tick ([`Driver::replay`]).
//!
//! *Invariant*: a session whose journal cannot be written acknowledges no change: every mutating
//! request first tries to write ([`Driver::recover`]) and is refused with `not_durable` while
//! that fails; a damaged journal is never appended to.

use super::super::journal::{self, Created, Entry, JOURNAL, Journal, Recovered};
use super::{Driver, HostError, Rest, build, panic_message};
use crate::session::ExperimentError;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use swarmstep_proto::Event;

/// How often a replay shows how far it is in the session's `reason`.
const PROGRESS_EVERY: Duration = Duration::from_millis(200);

/// A restored session's reason while its journal is replayed (and before: from the moment the
/// registry lists it), so that nobody reads it as ready before the replay is done.
pub(crate) const RESTORING: &str = "restoring: replaying its journal";

/// Whether and how a session's thread keeps a journal.
pub(crate) enum Plan {
    /// No data dir: nothing is written.
    None,
    /// A new session: its journal starts in this directory.
    New(PathBuf, Box<Created>),
    /// A session of an earlier run of the server: replay what its journal holds, then go on
    /// appending to it.
    Restore(PathBuf, Box<Recovered>),
}

/// A session's journal, and whether it can be written now.
pub(super) struct Durable {
    dir: PathBuf,
    /// The session's directory as messages name it, relative to the data dir.
    name: String,
    /// `None` while the file cannot be opened for appending.
    journal: Option<Journal>,
    /// Bytes of whole entries in the file, for reopening it.
    good_len: u64,
    /// Why the journal cannot be written now; `None`: every acknowledged change is in it.
    pub(super) not_durable: Option<String>,
    /// The journal on disk is damaged: nothing is appended to it; a reset sets it aside and
    /// starts a new one.
    pub(super) damaged: Option<String>,
    /// A failure whose entry could not be written: written first once writing works again.
    unwritten: Option<Entry>,
    /// What the session was created with (to start a new journal after damage).
    created: Box<Created>,
}

impl Durable {
    fn file(&self) -> String {
        format!("{}/{JOURNAL}", self.name)
    }
}

/// A session's directory as messages name it: relative to the data dir, which a client need not
/// know.
fn named(id: &str) -> String {
    format!("sessions/{id}")
}

/// Open the journal a plan asks for; with `Restore`, also the entries to replay. A new session
/// whose journal cannot be started is refused (`not_durable`), and leaves nothing behind; a
/// restored one whose journal cannot be reopened comes back, not durable.
pub(super) fn open(
    plan: Plan,
    id: &str,
) -> Result<(Option<Durable>, Option<Recovered>), HostError> {
    match plan {
        Plan::None => Ok((None, None)),
        Plan::New(dir, created) => match Journal::create(&dir, (*created).clone()) {
            Ok(j) => Ok((
                Some(Durable {
                    name: named(id),
                    good_len: 0,
                    dir,
                    journal: Some(j),
                    not_durable: None,
                    damaged: None,
                    unwritten: None,
                    created,
                }),
                None,
            )),
            Err(e) => {
                let _ = std::fs::remove_dir_all(&dir);
                Err(HostError::NotDurable(format!(
                    "cannot start the session's journal in the data dir: {e}; nothing was created"
                )))
            }
        },
        Plan::Restore(dir, recovered) => {
            let name = named(id);
            let mut d = Durable {
                name,
                good_len: recovered.good_len,
                journal: None,
                not_durable: None,
                damaged: None,
                unwritten: None,
                created: Box::new(recovered.created.clone()),
                dir,
            };
            if let Some(damage) = &recovered.damage {
                d.damaged = Some(format!("{}/{damage}", d.name));
            } else {
                match Journal::reopen(&d.dir, d.good_len) {
                    Ok(j) => d.journal = Some(j),
                    Err(e) => {
                        tracing::error!(session = %id, dir = %d.dir.display(), "cannot reopen its journal: {e}");
                        d.not_durable = Some(format!(
                            "cannot open its journal ({}) for writing: {e}",
                            d.file()
                        ));
                    }
                }
            }
            Ok((Some(d), Some(*recovered)))
        }
    }
}

impl Driver {
    /// Write `entry`, which records something that already happened (ticks, commands, a status
    /// change), before it is acknowledged. If it cannot be written the session fails: what it
    /// did is not durable, and saying so is better than losing it silently.
    pub(super) fn note(&mut self, entry: Entry) -> bool {
        match self.write(entry) {
            Ok(()) => true,
            Err(Lost::Damaged) => false,
            Err(Lost::NotDurable(message)) => {
                if !matches!(self.rest, Rest::Failed(_)) || self.job.is_some() {
                    let tick = self.exp.tick();
                    if let Some(d) = &mut self.durable {
                        d.unwritten = Some(Entry::Failed {
                            tick,
                            message: message.clone(),
                        });
                    }
                    self.set_failed(message);
                }
                false
            }
        }
    }

    /// Write `entry`, which records a request that has not changed anything yet (a run, a
    /// signal, a reset): if it cannot be written the request is refused and nothing changes.
    pub(super) fn note_first(&mut self, entry: Entry) -> Result<(), HostError> {
        match self.write(entry) {
            Ok(()) => Ok(()),
            Err(Lost::Damaged) => Err(self.not_durable_error()),
            Err(Lost::NotDurable(m)) => Err(HostError::NotDurable(m)),
        }
    }

    /// Before a mutating request on a session whose journal could not be written: write again
    /// (a failure left unwritten, or how far the session is). `Err`: still not durable, refuse.
    pub(super) fn recover(&mut self) -> Result<(), HostError> {
        if self
            .durable
            .as_ref()
            .is_none_or(|d| d.not_durable.is_none())
        {
            return Ok(());
        }
        let tick = self.exp.tick();
        let probe = self
            .durable
            .as_mut()
            .and_then(|d| d.unwritten.take())
            .unwrap_or(Entry::Advanced { tick });
        self.note_first(probe)
    }

    fn not_durable_error(&self) -> HostError {
        let d = self.durable.as_ref();
        HostError::NotDurable(
            d.and_then(|d| d.not_durable.clone().or_else(|| d.damaged.clone()))
                .unwrap_or_default(),
        )
    }

    /// Append `entry` to the journal (reopening it first if it could not be opened).
    fn write(&mut self, entry: Entry) -> Result<(), Lost> {
        let Some(d) = &mut self.durable else {
            return Ok(());
        };
        if d.damaged.is_some() {
            return Err(Lost::Damaged);
        }
        if d.journal.is_none() {
            match Journal::reopen(&d.dir, d.good_len) {
                Ok(j) => d.journal = Some(j),
                Err(e) => {
                    let m = format!("cannot open its journal ({}) for writing: {e}", d.file());
                    d.not_durable = Some(m.clone());
                    return Err(Lost::NotDurable(m));
                }
            }
        }
        let Some(j) = &mut d.journal else {
            return Ok(());
        };
        match j.append(&entry) {
            Ok(()) => {
                if let Some(was) = d.not_durable.take() {
                    tracing::info!(session = %self.id, "its journal can be written again (it could not: {was})");
                }
                if let Entry::Advanced { .. } | Entry::Commands { .. } = entry {
                    self.since_advance = 0;
                }
                Ok(())
            }
            Err(e) => {
                let m = format!(
                    "cannot write its journal ({}): {e}; what it does is not durable until a write succeeds again",
                    d.file()
                );
                tracing::error!(session = %self.id, dir = %d.dir.display(), "{m}");
                d.not_durable = Some(m.clone());
                Err(Lost::NotDurable(m))
            }
        }
    }

    /// Why the journal cannot be written now, for the status mirror.
    pub(super) fn not_durable(&self) -> Option<String> {
        self.durable.as_ref().and_then(|d| d.not_durable.clone())
    }

    /// A reset of a session whose journal is damaged: set the damaged journal aside (it is kept
    /// as `journal.damaged-N.jsonl`) and start a new one, with the session's creation.
    pub(super) fn repair(&mut self) -> Result<(), HostError> {
        let Some(d) = &mut self.durable else {
            return Ok(());
        };
        if d.damaged.is_none() {
            return Ok(());
        }
        let aside = journal::set_aside(&d.dir).map_err(|e| {
            HostError::NotDurable(format!(
                "cannot set the damaged journal ({}) aside: {e}",
                d.file()
            ))
        })?;
        match Journal::create(&d.dir, (*d.created).clone()) {
            Ok(j) => {
                tracing::warn!(session = %self.id, "reset: its damaged journal is kept as {aside}; a new journal starts");
                d.journal = Some(j);
                d.damaged = None;
                d.not_durable = None;
                Ok(())
            }
            Err(e) => {
                // Put the damaged journal back, so that a restart still finds the session.
                let _ = std::fs::rename(d.dir.join(&aside), d.dir.join(JOURNAL));
                Err(HostError::NotDurable(format!(
                    "cannot start a new journal ({}): {e}",
                    d.file()
                )))
            }
        }
    }

    /// Append a numbered event to the events file (derived data: a failure only warns).
    pub(super) fn note_event(&mut self, e: &super::SeqEvent) {
        if let Some(j) = self.durable.as_mut().and_then(|d| d.journal.as_mut())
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
    /// journal says; failed, naming the line, if the journal is damaged.
    ///
    /// `false`: told to stop (shutdown, delete) in the middle of it; nothing was written, and
    /// the thread is to end at once.
    pub(super) fn replay(&mut self, recovered: Recovered) -> bool {
        self.rest = Rest::Paused(RESTORING.into());
        self.replaying = Some(RESTORING.into());
        self.mirror();
        self.replay_last = recovered
            .entries
            .iter()
            .filter_map(Entry::tick)
            .max()
            .unwrap_or(0);
        self.replay_shown = Instant::now();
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
                        self.exp = build(
                            self.remote.as_ref(),
                            self.history_limit,
                            config.clone(),
                            seed,
                        )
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
        if self.shared.stopping.load(Ordering::Relaxed) && !matches!(outcome, Ok(Ok(()))) {
            tracing::info!(session = %self.id, tick = self.exp.tick(), "stopped in the middle of its replay; it replays again on the next start");
            return false;
        }
        self.replaying = None;
        let tick = self.exp.tick();
        let damaged = self.durable.as_ref().and_then(|d| d.damaged.clone());
        match outcome {
            Ok(Ok(())) if damaged.is_some() => {
                let why = format!(
                    "restoring from its journal: {}; the file is left as it was, and the session stands at tick {tick}, where the whole entries before that line end. POST /v1/sessions/{}/reset starts a new journal (the damaged one is kept beside it), or DELETE the session",
                    damaged.unwrap_or_default(),
                    self.id
                );
                tracing::error!(session = %self.id, "{why}");
                self.rest = Rest::Failed(why);
            }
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
        if let Some(j) = self.durable.as_mut().and_then(|d| d.journal.as_mut())
            && let Err(e) = j.rewrite_events(self.log.iter())
        {
            tracing::warn!(session = %self.id, "cannot rewrite events.jsonl: {e}");
        }
        // Find out now whether the journal takes writes (a full disk), rather than in the middle
        // of the first request: if not, the session is listed not durable and refuses changes.
        if self
            .durable
            .as_ref()
            .is_some_and(|d| d.journal.is_some() && d.damaged.is_none())
        {
            let tick = self.exp.tick();
            let _ = self.note_first(Entry::Advanced { tick });
        }
        self.changed();
        true
    }

    /// Run ticks with the in-process brains up to `tick`. A session with remote brains replays
    /// ticks only from their recorded commands, so it never runs ahead here.
    fn replay_to(&mut self, tick: u64) -> Result<(), String> {
        if self.remote.is_some() {
            return Ok(());
        }
        while self.exp.tick() < tick {
            if self.shared.stopping.load(Ordering::Relaxed) {
                return Err("stopped".into());
            }
            if self.replay_shown.elapsed() >= PROGRESS_EVERY {
                self.replay_shown = Instant::now();
                self.replaying = Some(format!(
                    "{RESTORING}, at tick {} of {}",
                    self.exp.tick(),
                    self.replay_last
                ));
                self.mirror();
            }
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

/// Why an entry was not written.
enum Lost {
    /// The journal is damaged: nothing is appended to it.
    Damaged,
    /// Writing failed (the message says why); the session is now not durable.
    NotDurable(String),
}
