//! `GET /metrics` of the real `swarmstep serve`: behind the token, read by the Prometheus
//! project's own OpenMetrics parser (`prometheus_client`, PyPI, pinned in
//! tests/requirements.txt), with every family the server promises, and counters that move with
//! what the server does (ticks, journal writes and fsyncs, HTTP requests by route and status).

use anyhow::{Context, Result, bail};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::io::Write;
use std::process::{Command, Stdio};
use swarmstep_tests::Serve;

/// Every sample of an OpenMetrics text, as `prometheus_client`'s parser reads it: `[name,
/// labels, value]` (the parser fails on anything that is not OpenMetrics).
const PARSE: &str = r#"
import json, sys
from prometheus_client.openmetrics.parser import text_string_to_metric_families
out = []
for family in text_string_to_metric_families(sys.stdin.read()):
    for s in family.samples:
        out.append([s.name, s.labels, s.value])
print(json.dumps(out))
"#;

/// The samples of one scrape.
struct Scrape(Vec<(String, serde_json::Map<String, Value>, f64)>);

fn parse(text: &str) -> Result<Scrape> {
    let mut child = Command::new("python3")
        .args(["-c", PARSE])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("python3 (tests/run installs prometheus_client from tests/requirements.txt)")?;
    child
        .stdin
        .take()
        .context("stdin")?
        .write_all(text.as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!(
            "the OpenMetrics parser refused the scrape: {}\n{text}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let samples: Vec<(String, serde_json::Map<String, Value>, f64)> =
        serde_json::from_slice(&out.stdout)?;
    Ok(Scrape(samples))
}

/// A server on `data_dir` behind the token `t`, which every request the harness builds carries.
fn serve(data_dir: &std::path::Path) -> Result<Serve> {
    Serve::builder().data_dir(data_dir).token("t").start()
}

/// `GET /metrics` with the token: an OpenMetrics text, parsed.
async fn scrape(s: &Serve) -> Result<Scrape> {
    let res = s.get_req("/metrics").send().await?;
    assert_eq!(res.status(), StatusCode::OK);
    let ty = res
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_string();
    assert!(ty.starts_with("application/openmetrics-text"), "{ty}");
    let text = res.text().await?;
    parse(&text)
}

/// The value of the sample `name` whose labels include `labels` (summed over the others).
fn value(s: &Scrape, name: &str, labels: &[(&str, &str)]) -> f64 {
    s.0.iter()
        .filter(|(n, _, _)| n == name)
        .filter(|(_, l, _)| {
            labels
                .iter()
                .all(|(k, v)| l.get(*k).and_then(Value::as_str) == Some(*v))
        })
        .map(|(_, _, v)| *v)
        .sum()
}

/// The metric families (a histogram's samples are `_bucket`, `_count`, `_sum`).
fn families(s: &Scrape) -> std::collections::BTreeSet<String> {
    s.0.iter()
        .map(|(n, _, _)| {
            ["_bucket", "_count", "_sum", "_created"]
                .iter()
                .find_map(|suffix| n.strip_suffix(suffix))
                .unwrap_or(n)
                .to_string()
        })
        .collect()
}

#[tokio::test]
async fn metrics_are_behind_the_token_parse_and_move_with_activity() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let s = serve(dir.path())?;
    let res = s.http.get(format!("{}/metrics", s.url)).send().await?;
    assert_eq!(res.status(), StatusCode::UNAUTHORIZED, "behind the token");

    let before = scrape(&s).await?;
    let created = s
        .post("/v1/sessions", json!({"preset": "paper-sim1", "seed": 4}))
        .await?;
    let id = created["id"].as_str().context("id")?;
    s.post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 40}))
        .await?;
    s.post(&format!("/v1/sessions/{id}/signals"), json!({"value": 1.0}))
        .await?;
    let refused = s
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 0}))
        .await;
    assert!(refused.is_err(), "a step of 0 ticks is refused");
    let after = scrape(&s).await?;

    let names = families(&after);
    for family in [
        "swarmstep_sessions",
        "swarmstep_ticks_total",
        "swarmstep_tick_duration_seconds",
        "swarmstep_journal_write_duration_seconds",
        "swarmstep_journal_fsync_duration_seconds",
        "swarmstep_http_requests_total",
        "swarmstep_open_connections",
        "swarmstep_refused_connections_total",
        "swarmstep_evicted_connections_total",
    ] {
        assert!(names.contains(family), "no {family} in {names:?}");
    }
    assert!(names.len() >= 8, "{names:?}");
    let moved = |name: &str, labels: &[(&str, &str)]| {
        value(&after, name, labels) - value(&before, name, labels)
    };
    assert!(moved("swarmstep_ticks_total", &[]) >= 40.0);
    assert!(moved("swarmstep_tick_duration_seconds_count", &[]) >= 40.0);
    // The creation, the step's ticks and the signal were written; creation and signal synced.
    assert!(moved("swarmstep_journal_write_duration_seconds_count", &[]) >= 3.0);
    assert!(moved("swarmstep_journal_fsync_duration_seconds_count", &[]) >= 2.0);
    let step = [
        ("route", "/v1/sessions/{id}/step"),
        ("method", "POST"),
        ("status", "200"),
    ];
    assert_eq!(moved("swarmstep_http_requests_total", &step), 1.0);
    let refused = [("route", "/v1/sessions/{id}/step"), ("status", "422")];
    assert_eq!(moved("swarmstep_http_requests_total", &refused), 1.0);
    let unauthorized = [("route", "/metrics"), ("status", "401")];
    assert_eq!(
        value(&after, "swarmstep_http_requests_total", &unauthorized),
        1.0
    );
    assert_eq!(
        value(&after, "swarmstep_sessions", &[("status", "paused")]),
        1.0
    );
    assert_eq!(
        value(&after, "swarmstep_sessions", &[("status", "running")]),
        0.0
    );
    assert!(value(&after, "swarmstep_open_connections", &[]) >= 1.0);
    Ok(())
}
