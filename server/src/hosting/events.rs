//! A session's numbered event log: what `GET …/events?since=` and the live stream replay from.

use std::collections::VecDeque;
use std::sync::Arc;
use swarmstep_proto::Event;
use swarmstep_proto::api::SeqEvent;

/// The most recent events of a session, numbered.
#[derive(Debug)]
pub struct EventLog {
    events: VecDeque<Arc<SeqEvent>>,
    next_seq: u64,
    cap: usize,
}

/// Events kept per session: older ones drop out (a long session must not grow without bound).
pub const EVENT_LOG_CAP: usize = 100_000;

impl EventLog {
    pub fn new(cap: usize) -> EventLog {
        EventLog {
            events: VecDeque::new(),
            next_seq: 1,
            cap: cap.max(1),
        }
    }

    pub fn push(&mut self, event: Event) -> Arc<SeqEvent> {
        let e = Arc::new(SeqEvent {
            seq: self.next_seq,
            event,
        });
        self.next_seq += 1;
        if self.events.len() == self.cap {
            self.events.pop_front();
        }
        self.events.push_back(e.clone());
        e
    }

    /// Forget the events (on reset) but keep counting, so sequence numbers stay unique.
    pub fn clear(&mut self) {
        self.events.clear();
    }

    /// The events kept, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &SeqEvent> {
        self.events.iter().map(|e| &**e)
    }

    /// Sequence number of the last event pushed (0 before any).
    pub fn last_seq(&self) -> u64 {
        self.next_seq - 1
    }

    /// Up to `limit` events with a sequence number above `since`, oldest first.
    pub fn since(&self, since: u64, limit: usize) -> Vec<SeqEvent> {
        let first = self.events.front().map_or(self.next_seq, |e| e.seq);
        let skip = since.saturating_add(1).saturating_sub(first);
        let skip = usize::try_from(skip).unwrap_or(usize::MAX);
        self.events
            .iter()
            .skip(skip)
            .take(limit)
            .map(|e| (**e).clone())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(tick: u64) -> Event {
        Event::Signal {
            tick,
            value: 1.0,
            robots: vec![],
        }
    }

    #[test]
    fn since_returns_what_follows_and_survives_the_cap() {
        let mut log = EventLog::new(3);
        for t in 0..5 {
            log.push(ev(t));
        }
        assert_eq!(log.last_seq(), 5);
        let seqs = |v: Vec<SeqEvent>| v.iter().map(|e| e.seq).collect::<Vec<_>>();
        assert_eq!(seqs(log.since(0, 10)), vec![3, 4, 5]);
        assert_eq!(seqs(log.since(3, 10)), vec![4, 5]);
        assert_eq!(seqs(log.since(4, 1)), vec![5]);
        assert!(log.since(5, 10).is_empty());
        log.clear();
        assert_eq!(log.push(ev(9)).seq, 6);
    }
}
