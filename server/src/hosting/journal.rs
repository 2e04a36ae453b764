//! Durability under `--data-dir`: each session's append-only journal of its ground state
//! (`journal.jsonl`: the config and seed, every signal, the ticks advanced, the commands of its
//! remote brains, each change of status) and of its events as they happen (`events.jsonl`).
//!
//! One line is one entry, written with a single `write` on a file opened for appending, before
//! the request it records is answered: once a request has returned, a crash of the server
//! process (even `kill -9`) loses none of it. Creation, signals and resets are also flushed to
//! the disk (`fsync`), so they survive a power cut too; the ticks of a
//! free-running session are written at every reward and at least every [`ADVANCE_EVERY`] ticks.
//!
//! A line is a *record*: the CRC32C of the entry's JSON in eight lowercase hex digits, a space,
//! the JSON, a newline (`1c2d3e4f {"op":"advanced","tick":10}`). Journals written before records
//! had checksums (lines that start with `{`) are still read; what is appended to them is
//! checksummed.
//!
//! *Invariant*: the file holds whole records up to [`Journal`]'s known length. A write that
//! fails (a full or read-only disk) is cut back off, so that the next write that succeeds
//! continues whole lines. Only an incomplete last record — one with no newline, as a crash in
//! the middle of a `write` leaves it — is ever cut when a journal is read back ([`read`]), and
//! what is cut is kept aside in `journal.torn`. Any complete record that fails its checksum or
//! does not parse, last or not, leaves the file exactly as it is: the session comes back
//! `failed`, naming the line.

use super::{MAX_TICK, RemoteOptions, SeqEvent, Until};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Read, Seek, Write};
use std::path::{Path, PathBuf};
use swarmstep_proto::{Event, MotorCommand, ScenarioConfig, SignalRecord};

/// A free-running session writes how far it is at least this often (and at every reward).
pub const ADVANCE_EVERY: u64 = 1000;

/// The journal's file name in a session's directory.
pub const JOURNAL: &str = "journal.jsonl";
const EVENTS: &str = "events.jsonl";
/// Where the torn last line cut off a journal is kept.
const TORN: &str = "journal.torn";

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

/// One line of a journal. New kinds of entry are added, never changed: a journal written by a
/// newer server with an entry this one does not know reads back as damaged at that line (the
/// session is restored `failed`, naming it), never as something else.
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
    /// Paused: by request, or at the end of a step (also of a finished session stepped on).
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
    /// The session was deleted (written by older servers, which kept deleted sessions'
    /// directories; a server reading it removes the directory).
    Deleted,
}

impl Entry {
    /// The tick an entry brings the session to, if it names one.
    pub fn tick(&self) -> Option<u64> {
        match self {
            Entry::Signal { at, .. } => Some(*at),
            Entry::Advanced { tick }
            | Entry::Commands { tick, .. }
            | Entry::Failed { tick, .. }
            | Entry::Digests { tick, .. } => Some(*tick),
            Entry::Event { event } => Some(event.tick()),
            _ => None,
        }
    }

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
    /// Bytes of whole entries in the file.
    len: u64,
    /// A failed write may have left part of a line past `len`, and cutting it off failed too:
    /// cut it before the next write.
    dirty: bool,
}

fn append_to(path: &Path) -> io::Result<File> {
    OpenOptions::new().create(true).append(true).open(path)
}

fn line_of<T: Serialize>(value: &T) -> io::Result<Vec<u8>> {
    let mut line = serde_json::to_vec(value).map_err(io::Error::other)?;
    line.push(b'\n');
    Ok(line)
}

/// The record of `entry`: its checksum, a space, its JSON, a newline.
fn record_of(entry: &Entry) -> io::Result<Vec<u8>> {
    let json = serde_json::to_vec(entry).map_err(io::Error::other)?;
    let mut line = format!("{:08x} ", crc32c::crc32c(&json)).into_bytes();
    line.extend_from_slice(&json);
    line.push(b'\n');
    Ok(line)
}

/// Bytes of a record before its JSON: eight hex digits and a space.
const CHECKSUM_LEN: usize = 9;

/// The JSON a record holds, once its checksum is checked; `legacy`: a line without a checksum
/// (written before records had one) is taken as it is.
fn checked(record: &[u8], legacy: bool) -> Result<&[u8], String> {
    if record.first() == Some(&b'{') {
        return if legacy {
            Ok(record)
        } else {
            Err("a line without a checksum, where every line has one".into())
        };
    }
    let hex = record.get(..8).filter(|h| {
        h.iter()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(b))
    });
    let (Some(hex), Some(b' ')) = (hex, record.get(8)) else {
        return Err(
            "not a record: it does not start with a checksum (eight lowercase hex digits and a space)"
                .into(),
        );
    };
    let want = std::str::from_utf8(hex)
        .ok()
        .and_then(|h| u32::from_str_radix(h, 16).ok())
        .unwrap_or_default();
    let json = &record[CHECKSUM_LEN..];
    let got = crc32c::crc32c(json);
    if got != want {
        return Err(format!(
            "its checksum does not match its contents (recorded {want:08x}, computed {got:08x}): the line was changed after it was written"
        ));
    }
    Ok(json)
}

/// The entry a complete record (without its newline) holds, or why it holds none: also an
/// entry no request could have caused, past the API's own limits.
fn entry_of(record: &[u8], legacy: bool) -> Result<Entry, String> {
    let entry = checked(record, legacy).and_then(damage_of)?;
    within_limits(&entry)
        .map_err(|why| format!("an entry no request could have written: {why}"))?;
    Ok(entry)
}

/// Check `entry` against the limits the API puts on what it records: every tick at most
/// [`MAX_TICK`], a signal's value in [−1, 1] and not before the tick it was sent at.
fn within_limits(entry: &Entry) -> Result<(), String> {
    let tick = |what: &str, t: u64| {
        if t > MAX_TICK {
            Err(format!(
                "{what} {t} is past the last tick a session may reach, {MAX_TICK}"
            ))
        } else {
            Ok(())
        }
    };
    match entry {
        Entry::Signal { at, record } => {
            tick("signal at tick", *at)?;
            tick("signal for tick", record.tick)?;
            if record.tick < *at {
                return Err(format!(
                    "a signal for tick {}, before the tick {at} it was sent at",
                    record.tick
                ));
            }
            if !(-1.0..=1.0).contains(&record.value) {
                return Err(format!(
                    "a signal of value {}, outside [-1, 1]",
                    record.value
                ));
            }
            Ok(())
        }
        Entry::Advanced { tick: t } => tick("advanced to tick", *t),
        Entry::Commands { tick: t, .. } => tick("commands of tick", *t),
        Entry::Event { event } => tick("an event at tick", event.tick()),
        Entry::Run { until, max_ticks } => {
            if let Until::Ticks(t) = until {
                tick("a run until tick", *t)?;
            }
            max_ticks.map_or(Ok(()), |t| tick("a run of at most", t))
        }
        Entry::Failed { tick: t, .. } => tick("failed at tick", *t),
        Entry::Digests { tick: t, .. } => tick("digests at tick", *t),
        Entry::Created(_)
        | Entry::Paused { .. }
        | Entry::Finished { .. }
        | Entry::Reset { .. }
        | Entry::Deleted => Ok(()),
    }
}

/// Make a new entry of a directory durable (its name, not only its contents).
pub fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

impl Journal {
    /// Start the journal of a session in `dir` (which must not hold one yet).
    pub fn create(dir: &Path, created: Created) -> io::Result<Journal> {
        std::fs::create_dir_all(dir)?;
        let path = dir.join(JOURNAL);
        let mut file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&path)?;
        let line = record_of(&Entry::Created(Box::new(created)))?;
        let metrics = crate::metrics::global();
        let began = std::time::Instant::now();
        file.write_all(&line)?;
        let wrote = std::time::Instant::now();
        metrics
            .journal_write_seconds
            .observe((wrote - began).as_secs_f64());
        file.sync_data()?;
        metrics
            .journal_fsync_seconds
            .observe(wrote.elapsed().as_secs_f64());
        sync_dir(dir)?;
        if let Some(parent) = dir.parent() {
            sync_dir(parent)?;
        }
        Ok(Journal {
            events: append_to(&dir.join(EVENTS))?,
            dir: dir.to_path_buf(),
            file,
            len: line.len() as u64,
            dirty: false,
        })
    }

    /// Reopen the journal of `dir` for appending, after [`read`] found `good_len` bytes of whole
    /// entries in it: a torn last line past them is cut off here (and kept in `journal.torn`).
    pub fn reopen(dir: &Path, good_len: u64) -> io::Result<Journal> {
        let path = dir.join(JOURNAL);
        let mut file = OpenOptions::new().append(true).read(true).open(&path)?;
        let on_disk = file.metadata()?.len();
        if on_disk > good_len {
            let mut tail = Vec::new();
            file.seek(io::SeekFrom::Start(good_len))?;
            file.read_to_end(&mut tail)?;
            std::fs::write(dir.join(TORN), &tail)?;
            file.set_len(good_len)?;
            file.sync_all()?;
        }
        Ok(Journal {
            file,
            events: append_to(&dir.join(EVENTS))?,
            dir: dir.to_path_buf(),
            len: good_len,
            dirty: false,
        })
    }

    /// Append one entry (one `write`); creation, signals and resets also reach the disk before
    /// this returns. A write that fails leaves the file as it was before it.
    pub fn append(&mut self, entry: &Entry) -> io::Result<()> {
        if self.dirty {
            self.file.set_len(self.len)?;
            self.dirty = false;
        }
        let line = record_of(entry)?;
        let metrics = crate::metrics::global();
        let began = std::time::Instant::now();
        let written = self.file.write_all(&line).and_then(|()| {
            let wrote = std::time::Instant::now();
            metrics
                .journal_write_seconds
                .observe((wrote - began).as_secs_f64());
            if entry.synced() {
                let synced = self.file.sync_data();
                metrics
                    .journal_fsync_seconds
                    .observe(wrote.elapsed().as_secs_f64());
                synced
            } else {
                Ok(())
            }
        });
        match written {
            Ok(()) => {
                self.len += line.len() as u64;
                Ok(())
            }
            Err(e) => {
                // Whatever part of the line reached the file is cut off again, so that the
                // next line that can be written follows a whole one.
                self.dirty = self.file.set_len(self.len).is_err();
                Err(e)
            }
        }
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

/// Move a damaged journal of `dir` aside, to `journal.damaged-N.jsonl` (the first free N), so
/// that a new journal can start there; returns the new name.
pub fn set_aside(dir: &Path) -> io::Result<String> {
    for n in 1.. {
        let name = format!("journal.damaged-{n}.jsonl");
        let to = dir.join(&name);
        if !to.exists() {
            std::fs::rename(dir.join(JOURNAL), &to)?;
            sync_dir(dir)?;
            return Ok(name);
        }
    }
    unreachable!("some N is free")
}

/// What [`read`] found in a session's directory.
#[derive(Debug)]
pub struct Recovered {
    pub created: Created,
    /// Every whole entry after the first, in order (up to a damaged line, if there is one).
    pub entries: Vec<Entry>,
    /// Bytes of whole entries, from the start of the file.
    pub good_len: u64,
    /// The last line was torn by a crash: this many bytes past `good_len` are to be cut.
    pub torn: Option<u64>,
    /// A damaged line before the last one: the entries stop before it, and the file must stay
    /// as it is.
    pub damage: Option<Damage>,
}

impl Recovered {
    /// Written by an older server that kept deleted sessions' directories.
    pub fn deleted(&self) -> bool {
        self.entries.iter().any(|e| matches!(e, Entry::Deleted))
    }
}

/// A line of a journal that cannot be read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// 1-based.
    pub line: usize,
    pub message: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} line {}: {}", JOURNAL, self.line, self.message)
    }
}

/// Why a session's directory cannot be restored at all.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {JOURNAL}: {0}")]
    Io(#[from] io::Error),
    /// The first line, which holds the session's config, is damaged or not a creation.
    #[error("{0}")]
    NoCreation(Damage),
}

/// The entry `line` holds, or why it holds none, in words.
fn damage_of(line: &[u8]) -> Result<Entry, String> {
    serde_json::from_slice::<Entry>(line).map_err(|e| {
        // serde's position is within the line alone: the caller names the line.
        let text = e.to_string();
        let e = text.rsplit_once(" at line ").map_or(text.as_str(), |(m, _)| m);
        let op = serde_json::from_slice::<serde_json::Value>(line)
            .ok()
            .and_then(|v| v.get("op").and_then(|o| o.as_str()).map(str::to_string));
        match op {
            Some(op) if e.starts_with("unknown variant") => format!(
                "an entry of an unknown kind, {op:?} (written by a newer swarmstep?); this server cannot replay it"
            ),
            _ => format!("not a journal entry: {e}"),
        }
    })
}

/// Read the journal of `dir` back. Reads only: a torn last line is reported in
/// [`Recovered::torn`] and cut off by [`Journal::reopen`]. `Ok(None)`: the directory holds no
/// journal, or an empty one (a creation that never completed, so never acknowledged).
pub fn read(dir: &Path) -> Result<Option<Recovered>, ReadError> {
    let path = dir.join(JOURNAL);
    let file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let mut reader = BufReader::new(file);
    let mut entries = Vec::new();
    let mut good = 0u64;
    let mut torn = None;
    let mut damage = None;
    let mut buf = Vec::new();
    let mut line = 0usize;
    // Lines without a checksum are read only from the start of a journal whose first line has
    // none (written before records had checksums), up to the first line with one.
    let mut legacy = false;
    loop {
        buf.clear();
        let n = reader.read_until(b'\n', &mut buf)?;
        if n == 0 {
            break;
        }
        line += 1;
        if line == 1 {
            legacy = buf.first() == Some(&b'{');
        }
        let whole = buf.last() == Some(&b'\n');
        let parsed = if whole {
            entry_of(&buf[..n - 1], legacy)
        } else if line > 1 && entry_of(&buf[..n - 1], legacy).is_ok() {
            // A whole record whose newline was changed into something else: not a crash, which
            // leaves a record short of its end.
            Err("a complete record whose end of line is damaged".into())
        } else if line > 1 {
            // A crash while writing leaves a last record that is cut short (or, after a power
            // cut, a run of zeros): that record was never acknowledged.
            torn = Some(n as u64);
            break;
        } else {
            Err("the line has no end".into())
        };
        match parsed {
            Ok(e) => {
                if buf.first() != Some(&b'{') {
                    legacy = false;
                }
                entries.push(e);
                good += n as u64;
            }
            Err(why) => {
                damage = Some(Damage { line, message: why });
                break;
            }
        }
    }
    let mut entries = entries.into_iter();
    match (entries.next(), damage) {
        (Some(Entry::Created(created)), damage) => Ok(Some(Recovered {
            created: *created,
            entries: entries.collect(),
            good_len: good,
            torn,
            damage,
        })),
        (Some(_), _) => Err(ReadError::NoCreation(Damage {
            line: 1,
            message: "the first entry is not the session's creation".into(),
        })),
        (None, Some(d)) => Err(ReadError::NoCreation(d)),
        (None, None) => Ok(None),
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

    fn signal(at: u64) -> Entry {
        Entry::Signal {
            at,
            record: SignalRecord {
                tick: at + 2,
                value: -1.0,
                robots: vec![],
            },
        }
    }

    fn journal_with(d: &Path, entries: &[Entry]) {
        let mut j = Journal::create(d, created()).expect("create");
        for e in entries {
            j.append(e).expect("append");
        }
    }

    #[test]
    fn entries_come_back_in_order_and_a_torn_line_is_cut_off_and_kept() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        journal_with(&d, &[Entry::Advanced { tick: 10 }, signal(10)]);
        // A crash in the middle of a line.
        let mut f = append_to(&d.join(JOURNAL)).expect("open");
        f.write_all(b"{\"op\":\"advanced\",\"ti").expect("write");
        drop(f);

        let r = read(&d).expect("read").expect("journal");
        assert_eq!(r.torn, Some(20));
        assert!(r.damage.is_none());
        assert_eq!(r.created.seed, 7);
        assert_eq!(r.entries.len(), 2);
        assert!(matches!(r.entries[0], Entry::Advanced { tick: 10 }));
        assert!(matches!(&r.entries[1], Entry::Signal { at: 10, record } if record.tick == 12));
        let before = std::fs::metadata(d.join(JOURNAL)).expect("meta").len();
        assert_eq!(before, r.good_len + 20, "reading cuts nothing");

        // Reopening cuts the torn tail (kept aside): appending again gives whole lines.
        let mut j = Journal::reopen(&d, r.good_len).expect("reopen");
        assert_eq!(
            std::fs::read(d.join(TORN)).expect("torn kept"),
            b"{\"op\":\"advanced\",\"ti"
        );
        j.append(&Entry::Reset { seed: None }).expect("append");
        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn.is_none());
        assert_eq!(r.entries.len(), 3);
    }

    #[test]
    fn a_damaged_line_before_the_last_is_reported_and_nothing_is_cut() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        journal_with(
            &d,
            &[
                Entry::Advanced { tick: 10 },
                signal(10),
                Entry::Advanced { tick: 20 },
            ],
        );
        let path = d.join(JOURNAL);
        let text = std::fs::read_to_string(&path).expect("read");
        let damaged = text.replacen("{\"op\":\"signal\"", "{\"op\":\"sig#al\"", 1);
        std::fs::write(&path, &damaged).expect("write");
        let r = read(&d).expect("read").expect("journal");
        assert_eq!(r.damage.as_ref().map(|d| d.line), Some(3), "{:?}", r.damage);
        assert!(r.torn.is_none());
        assert_eq!(r.entries.len(), 1);
        assert_eq!(std::fs::read_to_string(&path).expect("read"), damaged);

        // A valid JSON last line of an unknown kind is damage too, never a torn line.
        journal_with(&dir.path().join("s2"), &[Entry::Advanced { tick: 5 }]);
        let p2 = dir.path().join("s2").join(JOURNAL);
        let mut f = append_to(&p2).expect("open");
        let json = b"{\"op\":\"digest\",\"tick\":5}";
        let record = format!("{:08x} ", crc32c::crc32c(json));
        f.write_all(&[record.as_bytes(), json, b"\n"].concat())
            .expect("write");
        drop(f);
        let r = read(&dir.path().join("s2"))
            .expect("read")
            .expect("journal");
        let damage = r.damage.expect("damage");
        assert_eq!(damage.line, 3);
        assert!(damage.message.contains("\"digest\""), "{damage}");
        assert!(r.torn.is_none());
    }

    #[test]
    fn a_damaged_first_line_is_an_error_and_an_empty_journal_is_not_a_session() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        journal_with(&d, &[Entry::Advanced { tick: 10 }]);
        let path = d.join(JOURNAL);
        let mut bytes = std::fs::read(&path).expect("read");
        bytes[0] = b'#';
        std::fs::write(&path, &bytes).expect("write");
        match read(&d) {
            Err(ReadError::NoCreation(damage)) => assert_eq!(damage.line, 1),
            other => panic!("{other:?}"),
        }
        assert_eq!(std::fs::read(&path).expect("read"), bytes);

        std::fs::write(&path, b"").expect("write");
        assert!(read(&d).expect("read").is_none());
        assert!(
            read(dir.path()).expect("read").is_none(),
            "no journal at all"
        );
    }

    #[test]
    fn a_failed_write_leaves_whole_lines() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        let mut j = Journal::create(&d, created()).expect("create");
        j.append(&Entry::Advanced { tick: 1 }).expect("append");
        // A partial line, as a full disk leaves it, past the known length.
        j.file.write_all(b"{\"op\":\"adv").expect("write");
        j.dirty = true;
        j.append(&Entry::Advanced { tick: 2 }).expect("append");
        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn.is_none() && r.damage.is_none());
        assert!(matches!(
            r.entries[..],
            [Entry::Advanced { tick: 1 }, Entry::Advanced { tick: 2 }]
        ));
    }

    /// The bytes of each line of a journal, with their newlines.
    fn lines_of(bytes: &[u8]) -> Vec<std::ops::Range<usize>> {
        let mut out = Vec::new();
        let mut start = 0;
        for (i, b) in bytes.iter().enumerate() {
            if *b == b'\n' {
                out.push(start..i + 1);
                start = i + 1;
            }
        }
        out
    }

    /// Every byte of the last three records changed, one at a time and in several ways (a bit,
    /// a case, all bits, into a newline, into a zero): never an acknowledged entry lost without
    /// a word. Each change is damage at the line that holds the byte (a changed newline: at
    /// that line too, the two lines it joins failing as one), the entries before it come back,
    /// and nothing is torn, so nothing is cut from the file.
    #[test]
    fn any_changed_byte_of_the_last_records_is_damage_never_a_torn_line() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        journal_with(
            &d,
            &[
                Entry::Advanced { tick: 10 },
                signal(10),
                Entry::Paused {
                    reason: "step".into(),
                },
                signal(12),
            ],
        );
        let path = d.join(JOURNAL);
        let whole = std::fs::read(&path).expect("read");
        let lines = lines_of(&whole);
        assert_eq!(lines.len(), 5);
        let mut cases = 0;
        for (at, range) in lines.iter().enumerate().skip(lines.len() - 3) {
            for i in range.clone() {
                for change in [
                    |b: u8| b ^ 0x01,
                    |b: u8| b ^ 0x20,
                    |b: u8| !b,
                    |_| b'\n',
                    |_| 0,
                ] {
                    let mut bytes = whole.clone();
                    bytes[i] = change(bytes[i]);
                    if bytes[i] == whole[i] {
                        continue;
                    }
                    std::fs::write(&path, &bytes).expect("write");
                    let r = read(&d).expect("read").expect("journal");
                    let damage = r.damage.as_ref();
                    assert!(
                        r.torn.is_none(),
                        "byte {i} of line {}: read as torn",
                        at + 1
                    );
                    assert_eq!(
                        damage.map(|d| d.line),
                        Some(at + 1),
                        "byte {i} of line {}: {damage:?}",
                        at + 1
                    );
                    assert_eq!(r.entries.len(), at - 1, "the whole entries before it");
                    assert_eq!(r.good_len, range.start as u64);
                    cases += 1;
                }
            }
        }
        assert!(cases > 300, "{cases}");
        // Unchanged, it reads back whole.
        std::fs::write(&path, &whole).expect("write");
        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn.is_none() && r.damage.is_none() && r.entries.len() == 4);
    }

    /// A journal written before records had checksums still reads back, and what is appended to
    /// it has them; a line without one after a line with one is damage.
    #[test]
    fn a_journal_without_checksums_still_reads_and_goes_on_with_them() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path().join("s1");
        std::fs::create_dir_all(&d).expect("mkdir");
        let mut old = Vec::new();
        for e in [
            Entry::Created(Box::new(created())),
            Entry::Advanced { tick: 10 },
            signal(10),
        ] {
            old.extend_from_slice(&line_of(&e).expect("json"));
        }
        std::fs::write(d.join(JOURNAL), &old).expect("write");
        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn.is_none() && r.damage.is_none(), "{:?}", r.damage);
        assert_eq!(r.entries.len(), 2);
        let mut j = Journal::reopen(&d, r.good_len).expect("reopen");
        j.append(&Entry::Advanced { tick: 20 }).expect("append");
        let bytes = std::fs::read(d.join(JOURNAL)).expect("read");
        assert!(bytes.starts_with(&old));
        assert_ne!(bytes[old.len()], b'{', "appended with a checksum");
        let r = read(&d).expect("read").expect("journal");
        assert!(r.torn.is_none() && r.damage.is_none(), "{:?}", r.damage);
        assert!(matches!(r.entries[2], Entry::Advanced { tick: 20 }));

        // After a checksummed record, a line without one is damage.
        let mut more = bytes.clone();
        more.extend_from_slice(&line_of(&Entry::Advanced { tick: 30 }).expect("json"));
        std::fs::write(d.join(JOURNAL), &more).expect("write");
        let r = read(&d).expect("read").expect("journal");
        assert_eq!(r.damage.map(|d| d.line), Some(5));
        assert!(r.torn.is_none());
    }

    /// A well-formed entry past the API's limits (a tick no request may reach) is damage at its
    /// line, never replayed.
    #[test]
    fn an_entry_past_the_apis_limits_is_damage() {
        let dir = tempfile::tempdir().expect("tempdir");
        for (n, entry) in [
            Entry::Advanced { tick: MAX_TICK + 1 },
            Entry::Commands {
                tick: u64::MAX,
                commands: BTreeMap::new(),
            },
            Entry::Run {
                until: Until::Ticks(1_000_000_000_000),
                max_ticks: None,
            },
            Entry::Signal {
                at: 10,
                record: SignalRecord {
                    tick: 5,
                    value: 1.0,
                    robots: vec![],
                },
            },
            Entry::Signal {
                at: 10,
                record: SignalRecord {
                    tick: 12,
                    value: 2.0,
                    robots: vec![],
                },
            },
        ]
        .into_iter()
        .enumerate()
        {
            let d = dir.path().join(format!("s{n}"));
            journal_with(&d, &[Entry::Advanced { tick: 3 }, entry, signal(20)]);
            let r = read(&d).expect("read").expect("journal");
            let damage = r.damage.expect("damage");
            assert_eq!(damage.line, 3, "{damage}");
            assert!(damage.message.contains("no request"), "{damage}");
            assert_eq!(r.entries.len(), 1);
        }
        let d = dir.path().join("ok");
        journal_with(&d, &[Entry::Advanced { tick: MAX_TICK }]);
        assert!(read(&d).expect("read").expect("journal").damage.is_none());
    }
}
