//! The server's open connections: how many it keeps at most (in all, and per peer address),
//! which one gives way when a new one arrives at the cap, and the file-descriptor limit they
//! live under.
//!
//! *Invariant*: the server never holds more than `max` connections (nor more than `per_ip` from
//! one address), so it never runs out of file descriptors because of its clients. At the cap a
//! new connection takes the place of the connection that has been idle the longest (no request
//! in flight, live streams included as in flight), from the same address first when that
//! address is at its own cap; if every connection has a request in flight, the new one is
//! refused at once with 503 (accepted, answered and closed) — established clients are never
//! starved by idle ones.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::sync::Notify;

/// How many connections the server keeps open.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// In all (`swarmstep serve --max-connections`).
    pub max: usize,
    /// From one peer address (`--max-connections-per-ip`).
    pub per_ip: usize,
}

/// File descriptors kept free of connections: journals, the listener, Zenoh, logs.
const FD_RESERVE: u64 = 64;

impl ConnectionLimits {
    /// The defaults under a limit of `fds` open files: three quarters of what the reserve
    /// leaves, half of that per address.
    pub fn for_fd_limit(fds: u64) -> ConnectionLimits {
        let max = (fds.saturating_sub(FD_RESERVE) * 3 / 4).clamp(16, 65_536) as usize;
        ConnectionLimits {
            max,
            per_ip: (max / 2).max(1),
        }
    }
}

impl Default for ConnectionLimits {
    /// The defaults under the process's open-file limit now.
    fn default() -> ConnectionLimits {
        ConnectionLimits::for_fd_limit(fd_limit())
    }
}

/// The process's soft limit of open files (1024 where it cannot be read).
pub fn fd_limit() -> u64 {
    #[cfg(target_os = "linux")]
    {
        rustix::process::getrlimit(rustix::process::Resource::Nofile)
            .current
            .unwrap_or(1 << 20)
    }
    #[cfg(not(target_os = "linux"))]
    {
        1024
    }
}

/// Raise the soft limit of open files to the hard one; returns the limit in force after.
pub fn raise_fd_limit() -> std::io::Result<u64> {
    #[cfg(target_os = "linux")]
    {
        use rustix::process::{Resource, getrlimit, setrlimit};
        let now = getrlimit(Resource::Nofile);
        if now.current != now.maximum {
            setrlimit(
                Resource::Nofile,
                rustix::process::Rlimit {
                    current: now.maximum,
                    maximum: now.maximum,
                },
            )?;
        }
    }
    Ok(fd_limit())
}

/// One open connection, as the table sees it.
#[derive(Debug)]
pub struct Conn {
    id: u64,
    ip: IpAddr,
    /// Requests whose answer is not fully sent yet.
    in_flight: AtomicUsize,
    /// When it last started or finished a request (ms since the table started).
    last_active: AtomicU64,
    /// Told to close (it gave way to a new connection).
    pub evicted: Notify,
    /// Closed: its socket is gone (told when its slot is dropped).
    pub closed: Notify,
}

/// The open connections.
#[derive(Debug)]
pub struct Connections {
    limits: ConnectionLimits,
    start: Instant,
    next: AtomicU64,
    open: Mutex<HashMap<u64, Arc<Conn>>>,
    /// Connections refused or closed to make room, since the start.
    pub refused: AtomicU64,
    pub evicted: AtomicU64,
}

/// A connection's place in the table: given back when dropped.
#[derive(Debug)]
pub struct Slot {
    table: Arc<Connections>,
    pub conn: Arc<Conn>,
}

impl Drop for Slot {
    fn drop(&mut self) {
        lock(&self.table.open).remove(&self.conn.id);
        self.conn.closed.notify_one();
    }
}

/// A request in flight on a connection, until dropped (when its answer is sent, or given up).
#[derive(Debug)]
pub struct InFlight {
    conn: Arc<Conn>,
    start: Instant,
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.conn.touch(self.start);
        self.conn.in_flight.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Conn {
    fn touch(&self, start: Instant) {
        self.last_active
            .store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    /// A request starts on this connection.
    pub fn begin(self: &Arc<Self>, start: Instant) -> InFlight {
        self.in_flight.fetch_add(1, Ordering::AcqRel);
        self.touch(start);
        InFlight {
            conn: self.clone(),
            start,
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Connections {
    pub fn new(limits: ConnectionLimits) -> Arc<Connections> {
        Arc::new(Connections {
            limits: ConnectionLimits {
                max: limits.max.max(1),
                per_ip: limits.per_ip.max(1),
            },
            start: Instant::now(),
            next: AtomicU64::new(0),
            open: Mutex::new(HashMap::new()),
            refused: AtomicU64::new(0),
            evicted: AtomicU64::new(0),
        })
    }

    pub fn limits(&self) -> ConnectionLimits {
        self.limits
    }

    /// Connections open now.
    pub fn open(&self) -> usize {
        lock(&self.open).len()
    }

    /// The time base of [`Conn::begin`].
    pub fn start(&self) -> Instant {
        self.start
    }

    /// A place for a new connection from `ip`: at a cap, the longest-idle connection (of `ip`
    /// first, if `ip` is at its own cap) is told to close and the new one takes its place (the
    /// one told is returned too: wait for its `closed` before accepting more, so that closing
    /// sockets do not pile up past the cap); `None` if every candidate has a request in flight
    /// (refuse the new one).
    pub fn admit(self: &Arc<Self>, ip: IpAddr) -> Option<(Slot, Option<Arc<Conn>>)> {
        let mut open = lock(&self.open);
        let from_ip = open.values().filter(|c| c.ip == ip).count();
        let idlest = |only_ip: bool| {
            open.values()
                .filter(|c| !only_ip || c.ip == ip)
                .filter(|c| c.in_flight.load(Ordering::Acquire) == 0)
                .min_by_key(|c| (c.last_active.load(Ordering::Relaxed), c.id))
                .cloned()
        };
        let give_way = if from_ip >= self.limits.per_ip {
            Some(idlest(true))
        } else if open.len() >= self.limits.max {
            Some(idlest(false))
        } else {
            None
        };
        let gave_way = match give_way {
            Some(None) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
                return None;
            }
            Some(Some(old)) => {
                // Out of the table now, so that the cap holds at once; its task closes it.
                open.remove(&old.id);
                old.evicted.notify_one();
                self.evicted.fetch_add(1, Ordering::Relaxed);
                Some(old)
            }
            None => None,
        };
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let conn = Arc::new(Conn {
            id,
            ip,
            in_flight: AtomicUsize::new(0),
            last_active: AtomicU64::new(self.start.elapsed().as_millis() as u64),
            evicted: Notify::new(),
            closed: Notify::new(),
        });
        open.insert(id, conn.clone());
        Some((
            Slot {
                table: self.clone(),
                conn,
            },
            gave_way,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_the_cap_the_idlest_gives_way_and_busy_connections_never_do() {
        let t = Connections::new(ConnectionLimits { max: 3, per_ip: 2 });
        let a: IpAddr = "10.0.0.1".parse().expect("ip");
        let b: IpAddr = "10.0.0.2".parse().expect("ip");
        let (a1, none) = t.admit(a).expect("room");
        assert!(none.is_none());
        let (a2, _) = t.admit(a).expect("room");
        let busy = a2.conn.begin(t.start());
        // a is at its own cap: its idle a1 gives way.
        let (a3, gave_way) = t.admit(a).expect("a1 gives way");
        assert_eq!(gave_way.map(|c| c.id), Some(a1.conn.id));
        assert_eq!(t.open(), 2);
        assert!(!lock(&t.open).contains_key(&a1.conn.id));
        drop(a1);
        assert_eq!(t.open(), 2, "dropping an evicted slot removes nothing else");
        let _busy3 = a3.conn.begin(t.start());
        // Both of a's connections are busy: another from a is refused, b still gets in.
        assert!(t.admit(a).is_none());
        let (b1, _) = t.admit(b).expect("room");
        assert_eq!(t.open(), 3);
        // At the cap, the idle one (b1) gives way to a new peer.
        let c: IpAddr = "10.0.0.3".parse().expect("ip");
        let c1 = t.admit(c).expect("b1 gives way");
        assert_eq!(c1.1.map(|c| c.id), Some(b1.conn.id));
        assert!(!lock(&t.open).contains_key(&b1.conn.id));
        drop(busy);
        assert_eq!(t.refused.load(Ordering::Relaxed), 1);
        assert_eq!(t.evicted.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn defaults_stay_below_the_fd_limit() {
        let l = ConnectionLimits::for_fd_limit(1024);
        assert!(
            l.max < 1024 - FD_RESERVE as usize && l.per_ip <= l.max,
            "{l:?}"
        );
        assert_eq!(ConnectionLimits::for_fd_limit(0).max, 16);
    }
}
