//! The web page end to end: the real server on 127.0.0.1:0, in-process, and a real headless
//! Chromium (Debian's `chromium`) that opens the page, creates and runs `paper-sim1`, punishes
//! a robot, and survives a server restart. Every assertion reads what the page itself shows: its
//! DOM and `window.__swarmstep`, the record of what it has drawn.

#[path = "web/cdp.rs"]
mod cdp;

use cdp::Page;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarmstep_server::{ServeConfig, run};
use tokio::runtime::Runtime;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// Generous: CI machines are slow and shared. Conditions are polled, never timed.
const WAIT: Duration = Duration::from_secs(90);

fn artifacts() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-artifacts")
}

/// A server on `addr` (port 0 for a free one), stopped by `stop`.
struct Server {
    addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<std::io::Result<()>>>,
}

fn start(rt: &Runtime, addr: &str) -> Server {
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .unwrap_or_else(|e| panic!("bind {addr}: {e}"));
        let addr = listener.local_addr().expect("local addr");
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(run(listener, ServeConfig::default(), async {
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
    fn shutdown(&mut self, rt: &Runtime) {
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
struct Ui {
    page: Page,
}

impl Ui {
    fn js(&mut self, expr: &str) -> Value {
        self.page.eval(expr)
    }

    /// Poll `cond` (a JS expression) until it is true; on timeout, fail with `what`, the page's
    /// state and a screenshot.
    fn wait_for(&mut self, cond: &str, what: &str) {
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

    fn fail(&mut self, what: &str) -> ! {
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
    fn set(&mut self, selector: &str, value: &str) {
        let (sel, val) = (json!(selector), json!(value));
        let got = self.js(&format!(
            "(() => {{ const e = document.querySelector({sel}); e.value = {val}; \
             e.dispatchEvent(new Event('input', {{bubbles: true}})); \
             e.dispatchEvent(new Event('change', {{bubbles: true}})); return e.value; }})()"
        ));
        assert_eq!(got, val, "{selector} did not take the value {value}");
    }

    fn num(&mut self, expr: &str) -> f64 {
        let v = self.js(expr);
        v.as_f64()
            .unwrap_or_else(|| panic!("{expr} is not a number: {v}"))
    }

    /// Click a step button and wait until the page shows the session paused at `tick + n`.
    fn step(&mut self, n: u64) -> u64 {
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

    fn click(&mut self, selector: &str) {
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

#[test]
fn the_page_shows_steers_and_inspects_a_session_and_reconnects() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let mut server = start(&rt, "127.0.0.1:0");
    let url = format!("http://{}/", server.addr);
    let mut ui = Ui {
        page: Page::launch(1600, 1300),
    };
    ui.page.navigate(&url);
    ui.wait_for(
        "!!window.__swarmstep && __swarmstep.ready \
         && [...document.querySelectorAll('#preset option')].some(o => o.value === 'paper-sim1')",
        "the page loaded and listed the presets",
    );

    // Create paper-sim1 with seed 7 from the form.
    ui.set("#preset", "paper-sim1");
    ui.set("#seed", "7");
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.session.preset === 'paper-sim1' \
         && __swarmstep.session.seed === 7 && __swarmstep.stream === 'open' \
         && !!__swarmstep.frame && __swarmstep.robotsPx.length === 2 \
         && document.querySelectorAll('#sessions li').length === 1",
        "the new session, listed, live and drawn",
    );
    let robots = ui.js("__swarmstep.session.robots");
    let colours = ui.js("__swarmstep.session.colours");
    let (nr, nc) = (
        robots.as_array().map_or(0, Vec::len),
        colours.as_array().map_or(0, Vec::len),
    );
    assert_eq!((nr, nc), (2, 4), "{robots} {colours}");

    // Robots move on the canvas.
    let before = ui.js("JSON.stringify(__swarmstep.robotsPx)");
    let before = before.as_str().expect("robot positions");
    ui.step(10);
    ui.wait_for(
        &format!(
            "(() => {{ const a = {before}; const b = __swarmstep.robotsPx; \
             return b.length === a.length && b.some((p, i) => Math.hypot(p.x - a[i].x, p.y - a[i].y) > 5); }})()"
        ),
        "the robots moved on the canvas after 10 steps",
    );

    // Run to 4 rewards: the bias plot has a point per reward per (robot, colour).
    ui.set("#run-rewards", "4");
    ui.click("#run-rewards-btn");
    let per_reward = (nr * nc) as u64;
    ui.wait_for(
        &format!(
            "__swarmstep.session.status === 'finished' && __swarmstep.frame.rewards === 4 \
             && __swarmstep.bias.rewards.join() === '1,2,3,4' \
             && __swarmstep.bias.points === {}",
            4 * per_reward
        ),
        "the bias plot with a point per reward and module after a run to 4 rewards",
    );
    // One more reward, stepping: the plot gains exactly that reward's points.
    for _ in 0..100 {
        if ui.num("__swarmstep.frame.rewards") >= 5.0 {
            break;
        }
        ui.step(10);
    }
    ui.wait_for(
        &format!(
            "__swarmstep.frame.rewards === 5 && __swarmstep.bias.rewards.join() === '1,2,3,4,5' \
             && __swarmstep.bias.points === {}",
            5 * per_reward
        ),
        "the bias plot gained the points of reward 5",
    );

    // Step until a robot has reached a target since the last reward: only that module's bias
    // moves with a signal. The page's eligibility must agree with the API's event log.
    let mut eligible = Value::Null;
    for _ in 0..200 {
        ui.step(1);
        let e = ui.js("JSON.stringify(__swarmstep.eligible)");
        let e: Value = serde_json::from_str(e.as_str().unwrap_or("{}")).unwrap_or_default();
        if e.as_object().is_some_and(|m| !m.is_empty()) {
            eligible = e;
            break;
        }
    }
    let (robot, colour) = eligible
        .as_object()
        .and_then(|m| m.iter().next())
        .and_then(|(r, cs)| Some((r.clone(), cs[0].as_str()?.to_string())))
        .unwrap_or_else(|| ui.fail("a robot reached a target within 200 steps"));
    let last_reach = ui.js(
        "fetch(`v1/sessions/${__swarmstep.session.id}/events?limit=10000`).then(r => r.json()).then(p => { \
         const ev = p.events.filter(e => e.type === 'target_reached' || e.type === 'reward'); \
         return ev[ev.length - 1]; })",
    );
    assert_eq!(last_reach["type"], "target_reached", "{last_reach}");
    assert_eq!(last_reach["robot"], json!(robot), "{last_reach}");
    assert_eq!(last_reach["colour"], json!(colour), "{last_reach}");

    // Punish that robot alone with the slider at -1; the signal is delivered at the next tick.
    let now_before = ui.js("JSON.stringify(__swarmstep.bias.now)");
    let now_before: Value = serde_json::from_str(now_before.as_str().unwrap_or("{}")).expect("now");
    ui.set("#signal-value", "-1");
    ui.set("#signal-robot", &robot);
    assert_eq!(
        ui.js("document.getElementById('signal-send').textContent"),
        "Punish"
    );
    ui.click("#signal-send");
    ui.wait_for(
        "__swarmstep.signals.length === 1 && __swarmstep.signals[0].value === -1",
        "the punishment was accepted",
    );
    ui.step(1);
    let (r, c) = (json!(robot), json!(colour));
    let was = now_before[&robot][&colour].as_f64().expect("bias before");
    ui.wait_for(
        &format!("__swarmstep.bias.now[{r}][{c}] < {was} - 1"),
        &format!("the punishment lowered the plotted bias of {robot}·{colour} from {was}"),
    );
    let now_after = ui.js("JSON.stringify(__swarmstep.bias.now)");
    let now_after: Value = serde_json::from_str(now_after.as_str().unwrap_or("{}")).expect("now");
    for other in robots.as_array().into_iter().flatten() {
        let other = other.as_str().unwrap_or_default();
        if other != robot {
            assert_eq!(
                now_after[other], now_before[other],
                "a signal to {robot} alone changed {other}'s biases"
            );
        }
    }

    // Run on so that the figures have something to show, then look at the neuron inspector.
    ui.set("#run-rewards", "15");
    ui.click("#run-rewards-btn");
    ui.wait_for(
        "__swarmstep.session.status === 'finished' && __swarmstep.bias.rewards.length === 15 \
         && __swarmstep.cycles.length >= 14",
        "the plots after a run to 15 rewards",
    );
    // A few steps into the next cycle, so that the screenshot shows a trail.
    ui.step(10);
    ui.step(10);
    ui.set("#insp-neuron", "MLN");
    ui.wait_for(
        "__swarmstep.draws.trace > 0 && document.querySelectorAll('#weights tr').length > 1 \
         && /spikes/.test(document.getElementById('insp-facts').textContent)",
        "the neuron inspector filled for MLN",
    );
    let shot = artifacts().join("web.png");
    ui.page.screenshot(&shot);
    assert!(
        std::fs::metadata(&shot).is_ok_and(|m| m.len() > 10_000),
        "screenshot saved"
    );
    ui.page.resize(1600, 1300);

    // The server restarts on the same address: the page notices, comes back by itself, and
    // follows a new session there.
    let addr = server.addr.to_string();
    server.shutdown(&rt);
    ui.wait_for(
        "__swarmstep.serverUp === false || __swarmstep.stream !== 'open'",
        "the server went away",
    );
    let mut server = start(&rt, &addr);
    ui.wait_for(
        "__swarmstep.serverUp === true && __swarmstep.sessions.length === 0",
        "the page reconnected to the restarted server",
    );
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.stream === 'open' && !!__swarmstep.frame \
         && __swarmstep.frame.tick === 0 && __swarmstep.bias.rewards.length === 0",
        "a new session on the restarted server, live",
    );
    ui.step(10);
    assert!(
        ui.page.console.is_empty(),
        "the page logged errors: {:?}",
        ui.page.console
    );
    drop(ui);
    server.shutdown(&rt);
}
