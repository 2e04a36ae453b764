//! What the web page's end-to-end tests speak in: the real server on 127.0.0.1:0 (in-process),
//! a headless Chromium on its page (`Ui`), polling waits that say what they wait for, axe-core,
//! and the frame-interval measurement.

use super::cdp::Page;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarmstep_server::{ServeConfig, run};
use tokio::runtime::Runtime;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Generous: CI machines are slow and shared. Conditions are polled, never timed.
pub(crate) const WAIT: Duration = Duration::from_secs(90);

pub(crate) fn artifacts() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-artifacts")
}

/// A server on `addr` (port 0 for a free one), stopped by `stop`.
pub(crate) struct Server {
    pub(crate) addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<std::io::Result<()>>>,
}

pub(crate) fn start(rt: &Runtime, addr: &str) -> Server {
    start_with(rt, addr, ServeConfig::default())
}

/// `SWARMSTEP_TEST_WEB_DIR=web-ui-static` serves the page from that directory (`--web-dir`), so
/// that a page being edited is tested without rebuilding the server; by default the test runs
/// the copy built into the binary, as users get it.
pub(crate) fn start_with(rt: &Runtime, addr: &str, mut config: ServeConfig) -> Server {
    if let Some(dir) = std::env::var_os("SWARMSTEP_TEST_WEB_DIR") {
        let dir = PathBuf::from(dir);
        config.web_dir = Some(if dir.is_absolute() {
            dir
        } else {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("..")
                .join(dir)
        });
    }
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .unwrap_or_else(|e| panic!("bind {addr}: {e}"));
        let addr = listener.local_addr().expect("local addr");
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(run(listener, config, async {
            let _ = stopped.await;
        }));
        Server {
            addr,
            stop: Some(stop),
            task: Some(task),
        }
    })
}

impl Server {
    pub(crate) fn shutdown(&mut self, rt: &Runtime) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            rt.block_on(async {
                tokio::time::timeout(Duration::from_secs(30), t)
                    .await
                    .expect("server stops within 30 s")
                    .expect("server task")
                    .expect("server ran");
            });
        }
    }
}

/// The page plus the helpers the test speaks in.
pub(crate) struct Ui {
    pub(crate) page: Page,
}

impl Ui {
    pub(crate) fn js(&mut self, expr: &str) -> Value {
        self.page.eval(expr)
    }

    /// Poll `cond` (a JS expression) until it is true; on timeout, fail with `what`, the page's
    /// state and a screenshot.
    pub(crate) fn wait_for(&mut self, cond: &str, what: &str) {
        let start = Instant::now();
        loop {
            if self.js(cond) == json!(true) {
                return;
            }
            if start.elapsed() > WAIT {
                self.fail(what);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    pub(crate) fn fail(&mut self, what: &str) -> ! {
        let state = self.js(
            "JSON.stringify({session: __swarmstep.session, stream: __swarmstep.stream, \
             serverUp: __swarmstep.serverUp, rewards: __swarmstep.bias.rewards, \
             eligible: __swarmstep.eligible, errors: __swarmstep.errors, \
             shown: document.getElementById('error').textContent})",
        );
        let shot = artifacts().join("web-failure.png");
        self.page.screenshot(&shot);
        panic!(
            "the page never showed that {what}.\nits state: {}\nconsole: {:?}\nscreenshot: {}",
            state.as_str().unwrap_or_default(),
            self.page.console,
            shot.display()
        );
    }

    /// Set a form control's value as a user would, firing its `input` and `change` events.
    pub(crate) fn set(&mut self, selector: &str, value: &str) {
        let (sel, val) = (json!(selector), json!(value));
        let got = self.js(&format!(
            "(() => {{ const e = document.querySelector({sel}); e.value = {val}; \
             e.dispatchEvent(new Event('input', {{bubbles: true}})); \
             e.dispatchEvent(new Event('change', {{bubbles: true}})); return e.value; }})()"
        ));
        assert_eq!(got, val, "{selector} did not take the value {value}");
    }

    pub(crate) fn num(&mut self, expr: &str) -> f64 {
        let v = self.js(expr);
        v.as_f64()
            .unwrap_or_else(|| panic!("{expr} is not a number: {v}"))
    }

    /// Click a step button and wait until the page shows the session paused at `tick + n`.
    pub(crate) fn step(&mut self, n: u64) -> u64 {
        let tick = self.num("__swarmstep.frame.tick") as u64;
        self.click(&format!("#step-{n}"));
        let want = tick + n;
        self.wait_for(
            &format!(
                "__swarmstep.frame.tick === {want} && __swarmstep.session.status === 'paused' \
                 && document.getElementById('tick').textContent === '{want}'"
            ),
            &format!("the session stepped to tick {want}"),
        );
        want
    }

    pub(crate) fn click(&mut self, selector: &str) {
        // Controls are enabled from the latest state in the next animation frame.
        self.wait_for(
            &format!(
                "(() => {{ const e = document.querySelector({}); return !!e && !e.disabled; }})()",
                json!(selector)
            ),
            &format!("{selector} is enabled"),
        );
        self.page.click(selector);
    }
}

/// A tokio runtime for the in-process server.
pub(crate) fn runtime() -> Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

/// A `width` × `height` Chromium on the server's page, loaded, with the presets listed.
pub(crate) fn open(server: &Server, width: u32, height: u32) -> Ui {
    let mut ui = Ui {
        page: Page::launch(width, height),
    };
    ui.page.navigate(&format!("http://{}/", server.addr));
    ui.wait_for(
        "!!window.__swarmstep && __swarmstep.ready \
         && [...document.querySelectorAll('#preset option')].some(o => o.value === 'paper-sim1')",
        "the page loaded and listed the presets",
    );
    ui
}

/// The test's end: the page logged no error; the browser closed, the server stopped.
pub(crate) fn close(ui: Ui, server: &mut Server, rt: &Runtime) {
    assert!(
        ui.page.console.is_empty(),
        "the page logged errors: {:?}",
        ui.page.console
    );
    drop(ui);
    server.shutdown(rt);
}

/// With `SWARMSTEP_DOC_SCREENSHOTS=docs/img`, the test also saves the small screenshots that
/// docs/WEB.md shows there (run it so to refresh them after a change of the page).
pub(crate) fn doc_screenshot(ui: &mut Ui, name: &str) {
    if let Some(dir) = std::env::var_os("SWARMSTEP_DOC_SCREENSHOTS") {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(dir);
        let width = ui.num("document.documentElement.clientWidth");
        ui.page
            .screenshot_small(&dir.join(name), if width > 800.0 { 0.6 } else { 1.0 });
    }
}

/// axe-core, pinned, as the test command installs it (`npm install --prefix target/axe
/// axe-core@4.14.1`; `.ci/run` does): injected by the test, never loaded by the page itself.
pub(crate) fn axe_source() -> String {
    let path = std::env::var_os("SWARMSTEP_AXE").map_or_else(
        || {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../target/axe/node_modules/axe-core/axe.min.js")
        },
        PathBuf::from,
    );
    std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "axe-core is not installed at {} ({e}): npm install --prefix target/axe axe-core@4.14.1",
            path.display()
        )
    })
}

/// The serious and critical violations axe-core finds on the page as it is now.
pub(crate) fn axe_violations(ui: &mut Ui, axe: &str) -> Value {
    if ui.js("typeof window.axe") != json!("object") {
        ui.js(&format!("{axe}; typeof window.axe"));
    }
    let found = ui.js(
        "axe.run(document, {resultTypes: ['violations']}).then(r => JSON.stringify(r.violations \
         .filter(v => v.impact === 'serious' || v.impact === 'critical') \
         .map(v => ({id: v.id, impact: v.impact, help: v.help, \
                     nodes: v.nodes.slice(0, 4).map(n => n.target.join(' ') + ': ' + n.failureSummary)}))))",
    );
    serde_json::from_str(found.as_str().unwrap_or("null")).unwrap_or(Value::Null)
}

/// The page's horizontal overflow at its current size: the document's width beyond the window's.
pub(crate) fn overflow(ui: &mut Ui) -> f64 {
    ui.num("document.documentElement.scrollWidth - document.documentElement.clientWidth")
}

/// Rewards of paper-sim1 the frame-time measurement waits for before it measures: the page past
/// 5000 rewards of a free-running session (about 317,000 ticks).
pub(crate) const LONG_RUN_REWARDS: u64 = 5000;

/// The intervals between `ms` milliseconds of animation frames of the page, in ms (the page
/// draws in its own requestAnimationFrame callback, so a long draw shows as a long interval).
pub(crate) fn frame_intervals(ui: &mut Ui, ms: u32) -> Vec<f64> {
    let got = ui.js(&format!(
        "new Promise(res => {{ const d = []; let last = null; const end = performance.now() + {ms}; \
         const f = (t) => {{ if (last !== null) d.push(t - last); last = t; \
         if (t < end) requestAnimationFrame(f); else res(d); }}; requestAnimationFrame(f); }})"
    ));
    serde_json::from_value(got).unwrap_or_default()
}

pub(crate) fn p95(mut xs: Vec<f64>) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.sort_by(f64::total_cmp);
    xs[((xs.len() as f64 * 0.95).ceil() as usize).clamp(1, xs.len()) - 1]
}

/// The 1-minute load average, and the number of CPUs.
pub(crate) fn load() -> (f64, usize) {
    let l = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN);
    (
        l,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    )
}
