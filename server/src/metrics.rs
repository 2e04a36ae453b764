//! The server's metrics, in the Prometheus text format (`GET /metrics`, rendered by
//! `prometheus-client`): what is measured as it happens (ticks and their duration, journal
//! writes and fsyncs, HTTP requests by route and status) lives in one process-wide [`Metrics`];
//! what the server already counts elsewhere (sessions by status, remote brains' replies,
//! rejects, stale answers and timeouts, open connections) is read when the metrics are scraped.
//!
//! *Invariant*: measuring costs the hot paths an atomic add or two, never a lock or an
//! allocation; nothing here changes what a session does.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::{Registry, Unit};
use std::sync::OnceLock;
use std::time::Duration;

/// An HTTP request's labels: its route (the path template, `unmatched` for none), method and
/// status code.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct HttpLabels {
    pub route: String,
    pub method: String,
    pub status: u16,
}

/// What is measured as it happens, across the process.
#[derive(Debug)]
pub struct Metrics {
    /// Wall time of one tick of a session (sensing, brains, physics, bookkeeping).
    pub tick_seconds: Histogram,
    /// Ticks run by every session (replays included).
    pub ticks: Counter,
    /// Wall time of one journal record's `write`.
    pub journal_write_seconds: Histogram,
    /// Wall time of one journal `fsync` (creation, signals, resets).
    pub journal_fsync_seconds: Histogram,
    pub http_requests: Family<HttpLabels, Counter>,
}

/// The process's metrics.
pub fn global() -> &'static Metrics {
    static METRICS: OnceLock<Metrics> = OnceLock::new();
    METRICS.get_or_init(|| Metrics {
        // 10 µs … ~42 s.
        tick_seconds: Histogram::new(exponential_buckets(1e-5, 4.0, 12)),
        ticks: Counter::default(),
        // 1 µs … ~4 s.
        journal_write_seconds: Histogram::new(exponential_buckets(1e-6, 4.0, 12)),
        journal_fsync_seconds: Histogram::new(exponential_buckets(1e-5, 4.0, 11)),
        http_requests: Family::default(),
    })
}

impl Metrics {
    /// A session ran one tick in `took`.
    pub fn tick(&self, took: Duration) {
        self.ticks.inc();
        self.tick_seconds.observe(took.as_secs_f64());
    }

    /// A request to `route` was answered with `status`.
    pub fn http(&self, route: &str, method: &str, status: u16) {
        self.http_requests
            .get_or_create(&HttpLabels {
                route: route.to_string(),
                method: method.to_string(),
                status,
            })
            .inc();
    }
}

/// A session's status label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StatusLabels {
    pub status: String,
}

/// A remote brain's labels.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct BrainLabels {
    pub session: String,
    pub robot: String,
}

/// What the server counts elsewhere, read at scrape time.
#[derive(Debug, Default)]
pub struct Scrape {
    /// Sessions by status word (`paused`, `running`, …), every status listed.
    pub sessions: Vec<(String, i64)>,
    /// Each remote brain's replies, timeouts, rejects and stale answers.
    pub brains: Vec<(BrainLabels, [u64; 4])>,
    pub open_connections: i64,
    pub refused_connections: u64,
    pub evicted_connections: u64,
}

/// Render every metric in the Prometheus text format.
pub fn render(scrape: Scrape) -> String {
    let m = global();
    let mut r = Registry::with_prefix("swarmstep");
    r.register_with_unit(
        "tick_duration",
        "Wall time of one tick of a session",
        Unit::Seconds,
        m.tick_seconds.clone(),
    );
    r.register(
        "ticks",
        "Ticks run by every session, replays included",
        m.ticks.clone(),
    );
    r.register_with_unit(
        "journal_write_duration",
        "Wall time of one journal record's write",
        Unit::Seconds,
        m.journal_write_seconds.clone(),
    );
    r.register_with_unit(
        "journal_fsync_duration",
        "Wall time of one journal fsync (creation, signals, resets)",
        Unit::Seconds,
        m.journal_fsync_seconds.clone(),
    );
    r.register(
        "http_requests",
        "HTTP requests answered, by route template, method and status",
        m.http_requests.clone(),
    );
    let sessions = Family::<StatusLabels, Gauge>::default();
    for (status, n) in scrape.sessions {
        sessions.get_or_create(&StatusLabels { status }).set(n);
    }
    r.register("sessions", "Sessions by status", sessions);
    let families: [(&str, &str); 4] = [
        ("remote_replies", "Commands of remote brains applied"),
        (
            "remote_timeouts",
            "Frames a remote brain did not answer within the deadline",
        ),
        ("remote_rejects", "Answers of remote brains refused"),
        (
            "remote_stale",
            "Answers of remote brains under an old lease epoch (never applied)",
        ),
    ];
    for (i, (name, help)) in families.into_iter().enumerate() {
        let f = Family::<BrainLabels, Counter>::default();
        for (labels, counts) in &scrape.brains {
            f.get_or_create(labels).inc_by(counts[i]);
        }
        r.register(name, help, f);
    }
    let open = Gauge::<i64>::default();
    open.set(scrape.open_connections);
    r.register("open_connections", "HTTP connections open now", open);
    let refused = Counter::<u64>::default();
    refused.inc_by(scrape.refused_connections);
    r.register(
        "refused_connections",
        "Connections refused at the cap, every open one having a request in flight",
        refused,
    );
    let evicted = Counter::<u64>::default();
    evicted.inc_by(scrape.evicted_connections);
    r.register(
        "evicted_connections",
        "Idle connections closed at the cap to make room for a new one",
        evicted,
    );
    let mut out = String::new();
    // Writing into a String does not fail.
    let _ = prometheus_client::encoding::text::encode(&mut out, &r);
    out
}
