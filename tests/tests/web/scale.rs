//! The page at swarm scale, measured (not asserted: a measurement, run on demand): the median
//! interval between animation frames and the longest main-thread task while the page watches an
//! unpaced session of swarm-6x6, and of paper-sim1 scaled to 64 and 256 robots, next to the
//! page with no session. The figures go to `target/test-artifacts/web-scale.json` and BENCHMARKS.md.
//!
//! `cargo test -p swarmstep-tests --test web -- --ignored --nocapture scale::`

use super::harness::*;
use serde_json::{Value, json};
use std::time::Duration;

/// How long the page watches a session run before the measurement, and how long it measures.
const WARM_UP: Duration = Duration::from_secs(20);
const MEASURE_MS: u32 = 5000;

/// The median rAF interval and the longest task (PerformanceObserver `longtask`, 50 ms and up;
/// 0 when there was none) over `MEASURE_MS`, and the frames counted.
fn measure(ui: &mut Ui) -> Value {
    ui.js(&format!(
        "new Promise(res => {{ const d = []; let last = null; let longest = 0; let tasks = 0; \
         const obs = new PerformanceObserver(l => {{ for (const e of l.getEntries()) {{ tasks++; longest = Math.max(longest, e.duration); }} }}); \
         obs.observe({{type: 'longtask'}}); const end = performance.now() + {MEASURE_MS}; \
         const f = (t) => {{ if (last !== null) d.push(t - last); last = t; \
           if (t < end) requestAnimationFrame(f); \
           else {{ obs.disconnect(); d.sort((a, b) => a - b); \
             res({{frames: d.length, median_ms: d[Math.floor(d.length / 2)], p95_ms: d[Math.floor(d.length * 0.95)], \
                   longest_task_ms: longest, long_tasks: tasks}}); }} }}; \
         requestAnimationFrame(f); }})"
    ))
}

/// Create a session from `body` (JSON), run it unpaced with the page on it, and measure.
fn watch(ui: &mut Ui, body: &Value) -> Value {
    let made = ui.js(&format!(
        "fetch('v1/sessions', {{method: 'POST', headers: {{'content-type': 'application/json'}}, body: {}}}) \
         .then(async r => ({{status: r.status, body: await r.json()}}))",
        json!(body.to_string())
    ));
    assert_eq!(made["status"], 201, "{made}");
    let id = made["body"]["id"].as_str().expect("id").to_string();
    ui.wait_for(
        &format!("!!document.querySelector('#sessions li[data-id=\"{id}\"]')"),
        "the session listed",
    );
    ui.click(&format!("#sessions li[data-id=\"{id}\"] .sid"));
    ui.wait_for(
        &format!(
            "!!__swarmstep.session && __swarmstep.session.id === {} && __swarmstep.stream === 'open' && !!__swarmstep.frame",
            json!(id)
        ),
        "the page on the new session",
    );
    ui.set("#pace", "");
    ui.set("#run-rewards", "1000000");
    ui.click("#run-rewards-btn");
    ui.wait_for("__swarmstep.session.status === 'running'", "the run");
    std::thread::sleep(WARM_UP);
    let mut m = measure(ui);
    m["rewards"] = ui.js("__swarmstep.frame.rewards");
    m["tick"] = ui.js("__swarmstep.frame.tick");
    m["robots"] = ui.js("__swarmstep.session.robots.length");
    ui.click("#pause");
    ui.wait_for("__swarmstep.session.status !== 'running'", "the run paused");
    m
}

#[test]
#[ignore = "a measurement: run with --ignored"]
fn the_page_s_frame_rate_at_swarm_scale() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1280, 800);
    let idle = measure(&mut ui);
    let config = |n: usize| {
        serde_json::to_value(swarmstep_server::presets::scaled_swarm(n)).expect("config")
    };
    let mut report = json!({"idle_no_session": idle});
    report["swarm-6x6"] = watch(&mut ui, &json!({"preset": "swarm-6x6"}));
    report["paper-sim1"] = watch(&mut ui, &json!({"preset": "paper-sim1"}));
    report["scaled-64"] = watch(&mut ui, &json!({"config": config(64)}));
    report["scaled-256"] = watch(&mut ui, &json!({"config": config(256)}));
    let (load1, cpus) = load();
    report["load1"] = json!(load1);
    report["cpus"] = json!(cpus);
    report["draw_ms"] = ui.js("JSON.parse(JSON.stringify(__swarmstep.drawMs))");
    eprintln!("web page at scale, 1280x800: {report:#}");
    let _ = std::fs::create_dir_all(artifacts());
    let _ = std::fs::write(artifacts().join("web-scale.json"), report.to_string());
    close(ui, &mut server, &rt);
}
