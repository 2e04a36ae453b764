//! Durability under `--data-dir`: each session's append-only journal of its ground state
//! (`journal.jsonl`: the config and seed, every signal, the ticks advanced, the commands of its
//! remote brains, each change of status) and of its events as they happen (`events.jsonl`).
//!
//! One line is one entry, written with a single `write` on a file opened for appending, before
//! the request it records is answered: once a request has returned, a crash of the server
//! process (even `kill -9`) loses none of it. Creation, signals, resets and deletion are also
//! flushed to the disk (`fsync`), so they survive a power cut too; the ticks of a free-running
//! session are written at every reward and at least every [`ADVANCE_EVERY`] ticks.
//!
//! A restarted server reads every journal back ([`read`]) and replays it: the experiment is
//! deterministic, so replaying the ground state rebuilds the world, the brains, the history and
//! the numbered events bit for bit (the driver checks nothing else is needed). A line cut short
//! by a crash is dropped, and the file is cut back to its last whole line.

use super::{RemoteOptions, SeqEvent, Until};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use swarmstep_proto::{Event, MotorCommand, ScenarioConfig, SignalRecord};

/// A free-running session writes how far it is at least this often (and at every reward).
pub const ADVANCE_EVERY: u64 = 1000;

const JOURNAL: &str = "journal.jsonl";
const EVENTS: &str = "events.jsonl";

/// What a session was created with: the first entry of every journal.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Created {
    pub id: String,
    pub preset: String,
    pub seed: u64,
    pub config: ScenarioConfig,
    pub remote: RemoteOptions,
    /// The attach key remote brains present (kept, so brains can attach again after a
    /// restart).
    #[serde(default)]
    pub attach_key: String,
}

/// One line of a journal.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Entry {
    Created(Box<Created>),
    /// A signal was scheduled while the session stood at tick `at`.
    Signal {
        at: u64,
        record: SignalRecord,
    },
    /// The session has run every tick before `tick`.
    Advanced {
        tick: u64,
    },
    /// The commands of the remote brains applied at `tick`.
    Commands {
        tick: u64,
        commands: BTreeMap<String, MotorCommand>,
    },
    /// An event that replaying the ticks does not bring back: a remote brain attached or
    /// detached. Recorded at the tick the session stood at.
    Event {
        event: Event,
    },
    /// A run started.
    Run {
        until: Until,
        max_ticks: Option<u64>,
    },
    Paused {
        reason: String,
    },
    Finished {
        by: Until,
        reason: String,
    },
    Failed {
        tick: u64,
        message: String,
    },
    /// Back to tick 0, same config, empty signal log; under `seed` if given (else the same seed).
    Reset {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        seed: Option<u64>,
    },
    /// The digests of remote brains, taken when the session stopped at `tick` (the `state_hash`
    /// of a restored session that stands there uses them).
    Digests {
        tick: u64,
        digests: BTreeMap<String, String>,
    },
    /// The session was deleted: a restarted server does not bring it back.
    Deleted,
}

impl Entry {
    /// Entries flushed to the disk before they are acknowledged.
    fn synced(&self) -> bool {
        matches!(
            self,
            Entry::Created(_) | Entry::Signal { .. } | Entry::Reset { .. } | Entry::Deleted
        )
    }
}

/// An open journal of one session.
pub struct Journal {
    dir: PathBuf,
    file: File,
    events: File,
}

fn append_to(path: &Path) -> io::Result<File> {
    OpenOptions::new().create(true).append(true).open(path)
}

fn line_of<T: Serialize>(value: &T) -> io::Result<Vec<u8>> {
    let mut line = serde_json::to_vec(value).map_err(io::Error::other)?;
    line.push(b'\n');
    Ok(line)
}

/// Make a new entry of a directory durable (its name, not only its contents).
fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

impl Journal {
    /// Start the journal of a new session in `dir` (which must not hold one yet).
    pub fn create(dir: &Path, created: Created) -> io::Result<Journal> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(JOURNAL);
        let mut file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&path)?;
        file.write_all(&line_of(&Entry::Created(Box::new(created)))?)?;
        file.sync_data()?;
        sync_dir(dir)?;
        if let Some(parent) = dir.parent() {
            sync_dir(parent)?;
        }
        Ok(Journal {
            events: append_to(&dir.join(EVENTS))?,
            dir: dir.to_path_buf(),
            file,
        })
    }

    /// Reopen the journal of `dir` for appending, after [`read`].
    pub fn reopen(dir: &Path) -> io::Result<Journal> {
        Ok(Journal {
            file: append_to(&dir.join(JOURNAL))?,
            events: append_to(&dir.join(EVENTS))?,
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Append one entry (one `write`); creation, signals, resets and deletions also reach the
    /// disk before this returns.
    pub fn append(&mut self, entry: &Entry) -> io::Result<()> {
        self.file.write_all(&line_of(entry)?)?;
        if entry.synced() {
            self.file.sync_data()?;
        }
        Ok(())
    }

    /// Append an event as it happens.
    pub fn event(&mut self, event: &SeqEvent) -> io::Result<()> {
        self.events.write_all(&line_of(event)?)
    }

    /// Replace the events file by `events` (after a replay rebuilt them).
    pub fn rewrite_events<'a>(
        &mut self,
        events: impl Iterator<Item = &'a SeqEvent>,
    ) -> io::Result<()> {
        let tmp = self.dir.join("events.jsonl.tmp");
        {
            let mut out = io::BufWriter::new(File::create(&tmp)?);
            for e in events {
                out.write_all(&line_of(e)?)?;
            }
            out.into_inner().map_err(|e| e.into_error())?.sync_data()?;
        }
        std::fs::rename(&tmp, self.dir.join(EVENTS))?;
        self.events = append_to(&self.dir.join(EVENTS))?;
        Ok(())
    }
}

/// Append the `deleted` entry to the journal in `dir` and flush it to the disk. Safe while the
/// session's thread still appends: each entry is one `write` to a file opened for appending.
pub fn mark_deleted(dir: &Path) -> io::Result<()> {
    let mut file = OpenOptions::new().append(true).open(dir.join(JOURNAL))?;
    file.write_all(&line_of(&Entry::Deleted)?)?;
    file.sync_data()
}

/// What [`read`] found in a session's directory.
#[derive(Debug)]
pub struct Recovered {
    pub created: Created,
    /// Every entry after the first, in order.
    pub entries: Vec<Entry>,
    /// Whether a torn last line was dropped.
    pub torn: bool,
}

impl Recovered {
    pub fn deleted(&self) -> bool {
        self.entries.iter().any(|e| matches!(e, Entry::Deleted))
    }
}

/// Read the journal of `dir`, cutting off a line torn by a crash. `Ok(None)`: the directory holds
/// no journal (e.g. it only has the files of an older server's shutdown).
pub fn read(dir: &Path) -> io::Result<Option<Recovered>> {
    let path = dir.join(JOURNAL);
    let file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e),
    };
    let mut reader = BufReader::new(file);
    let mut entries = Vec::new();
    let mut good = 0u64;
    let mut torn = false;
    let mut buf = Vec::new();
    loop {
        buf.clear();
        let n = reader.read_until(b'\n', &mut buf)?;
        if n == 0 {
            break;
        }
        let whole = buf.last() == Some(&b'\n');
        match serde_json::from_slice::<Entry>(&buf) {
            Ok(e) if whole => {
                entries.push(e);
                good += n as u64;
            }
            _ => {
                torn = true;
                break;
            }
        }
    }
    if torn {
        OpenOptions::new().write(true).open(&path)?.set_len(good)?;
    }
    let mut entries = entries.into_iter();
    match entries.next() {
        Some(Entry::Created(created)) => Ok(Some(Recovered {
            created: *created,
            entries: entries.collect(),
            torn,
        })),
        Some(_) => Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "{}: the first entry is not the session's creation",
                path.display()
            ),
        )),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn created() -> Created {
        Created {
            id: "s1".into(),
            preset: "paper-sim1".into(),
            seed: 7,
            config: crate::presets::get("paper-sim1").expect("preset"),
            remote: RemoteOptions::default(),
            attach_key: "k".into(),
        }
    }

    #[test]
    fn entries_come_back_in_order_and_a_torn_line_is_cut_off() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        let mut j = Journal::create(&d, created()).expect("create");
        j.append(&Entry::Advanced { tick: 10 }).expect("append");
        j.append(&Entry::Signal {
            at: 10,
            record: SignalRecord {
                tick: 12,
                value: -1.0,
                robots: vec![],
            },
        })
        .expect("append");
        drop(j);
        // A crash in the middle of a line.
        let mut f = append_to(&d.join(JOURNAL)).expect("open");
        f.write_all(b"{\"op\":\"advanced\",\"ti").expect("write");
        drop(f);

        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn);
        assert_eq!(r.created.seed, 7);
        assert_eq!(r.entries.len(), 2);
        assert!(matches!(r.entries[0], Entry::Advanced { tick: 10 }));
        assert!(matches!(&r.entries[1], Entry::Signal { at: 10, record } if record.tick == 12));
        assert!(!r.deleted());

        // The torn tail is gone: appending again gives whole lines.
        let mut j = Journal::reopen(&d).expect("reopen");
        j.append(&Entry::Deleted).expect("append");
        let r = read(&d).expect("read").expect("journal");
        assert!(!r.torn);
        assert_eq!(r.entries.len(), 3);
        assert!(r.deleted());
    }

    #[test]
    fn a_directory_without_a_journal_is_not_a_session() {
        let dir = tempfile::tempdir().expect("tempdir");
        assert!(read(dir.path()).expect("read").is_none());
    }
}
