//! The web page end to end: the real server on 127.0.0.1:0, in-process, and a real headless
//! Chromium (Debian's `chromium`) that opens the page, creates and runs `paper-sim1`, punishes
//! a robot, and survives a server restart; paces a run, downloads the data and attaches a remote
//! brain; and measures its frame time past 5000 free-running rewards. Every assertion reads what
//! the page itself shows: its DOM and `window.__swarmstep`, the record of what it has drawn.

#[path = "web/a11y.rs"]
mod a11y;
#[path = "web/cdp.rs"]
mod cdp;
#[path = "web/harness.rs"]
mod harness;
#[path = "web/live.rs"]
mod live;
#[path = "web/scale.rs"]
mod scale;

use harness::*;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use swarmstep_server::ServeConfig;
use swarmstep_tests::Kill;

#[test]
fn the_page_shows_steers_and_inspects_a_session_and_reconnects() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1600, 1300);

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
    // The signal cleared the robot's latches: its modules are no longer eligible.
    ui.wait_for(
        &format!("!(({}) in __swarmstep.eligible)", json!(robot)),
        &format!("{robot} no longer eligible after its punishment"),
    );
    // The note says what the punishment changed: that module, lowered.
    ui.wait_for(
        &format!(
            "document.getElementById('signal-note').textContent.includes({})",
            json!(format!("{robot}·{colour} −"))
        ),
        &format!("the signal's note naming {robot}·{colour} lowered"),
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
    // A punishment right after the run's last reward charges no module: the page says that it
    // changed nothing (instead of only "delivered"), in the note and in the events.
    ui.set("#signal-robot", "");
    ui.click("#signal-send");
    ui.wait_for(
        "__swarmstep.signals.length === 2",
        "the second punishment was accepted",
    );
    ui.step(1);
    ui.wait_for(
        "/no module was charged/.test(document.getElementById('signal-note').textContent) \
         && /signal −1.0 → all: no module was charged/.test(document.getElementById('events').textContent)",
        "the note and the events saying that a punishment right after a reward changed nothing",
    );
    // The bias figure: a panel per robot, the whole bias range with a margin (nothing clipped
    // on bias_min or bias_max), a text summary, and a window of the last rewards.
    let cfg = ui.js("fetch(`v1/sessions/${__swarmstep.session.id}/config`).then(r => r.json()).then(c => c.brain)");
    let (lo, hi) = (
        cfg["bias_min"].as_f64().expect("bias_min"),
        cfg["bias_max"].as_f64().expect("bias_max"),
    );
    let range = ui.js("__swarmstep.bias.range");
    assert!(
        range[0].as_f64() < Some(lo) && range[1].as_f64() > Some(hi),
        "the bias axis {range} clips the range {lo}..{hi}"
    );
    let summary = ui.js("document.getElementById('bias-summary').textContent");
    assert!(
        summary
            .as_str()
            .is_some_and(|t| t.contains("after 15 rewards")
                && t.contains("I_ina")
                && t.contains("r1:")),
        "{summary}"
    );
    ui.set("#bias-window", "10");
    ui.wait_for(
        "__swarmstep.bias.rewards.join() === '6,7,8,9,10,11,12,13,14,15'",
        "the bias figure's window of the last 10 rewards",
    );
    ui.set("#bias-window", "0");
    ui.wait_for(
        "__swarmstep.bias.rewards.length === 15",
        "all rewards again",
    );
    // A few steps into the next cycle, so that the screenshot shows a trail.
    ui.step(10);
    ui.step(10);
    // Fig. 9a/9b: the paths of the first and of the last completed cycle, side by side.
    ui.wait_for(
        "!!__swarmstep.cycleTrails && __swarmstep.cycleTrails['trail-first'] > 10 \
         && __swarmstep.cycleTrails['trail-last'] > 10 \
         && /first cycle/.test(document.getElementById('cycletrails-summary').textContent)",
        "the trails of the first and the last cycle",
    );
    ui.set("#insp-neuron", "MLN");
    ui.wait_for(
        "__swarmstep.draws.trace > 0 && document.querySelectorAll('#weights tr').length > 1 \
         && /spikes/.test(document.getElementById('insp-facts').textContent)",
        "the neuron inspector filled for MLN",
    );
    let shot = artifacts().join("web.png");
    ui.page.screenshot(&shot);
    doc_screenshot(&mut ui, "web-main.jpg");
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
    close(ui, &mut server, &rt);
}

#[test]
fn the_page_paces_a_run_attaches_a_remote_brain_edits_a_config_and_offers_the_data() {
    let rt = runtime();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let zenoh = format!("tcp/127.0.0.1:{port}");
    let mut server = start_with(
        &rt,
        "127.0.0.1:0",
        ServeConfig {
            zenoh: Some(zenoh.clone()),
            zenoh_required: true,
            ..ServeConfig::default()
        },
    );
    let mut ui = open(&server, 1440, 900);
    // The server has a Zenoh side: remote brains are offered.
    ui.wait_for(
        "!document.getElementById('remote-brains').hidden \
         && document.getElementById('no-zenoh').hidden",
        "remote brains offered on a server with Zenoh",
    );

    // A local session; step it so that every export has rows.
    ui.set("#preset", "paper-sim1");
    ui.set("#seed", "5");
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.stream === 'open' && !!__swarmstep.frame",
        "the new session, live",
    );
    ui.step(10);
    assert!(
        overflow(&mut ui) <= 0.0,
        "the page scrolls sideways at 1440x900"
    );

    // Every download link answers 200 with its file's type.
    ui.wait_for(
        "document.querySelectorAll('#downloads a').length >= 4",
        "the download links",
    );
    let got = ui.js(
        "Promise.all([...document.querySelectorAll('#downloads a')].map(a => fetch(a.href) \
         .then(r => [a.getAttribute('href'), r.status, r.headers.get('content-type') || '']))) \
         .then(x => JSON.stringify(x))",
    );
    let got: Vec<(String, u16, String)> =
        serde_json::from_str(got.as_str().unwrap_or("[]")).expect("download answers");
    let files = ui.js("fetch(`v1/sessions/${__swarmstep.session.id}/export`).then(r => r.json())");
    let exports = files.as_array().map_or(0, Vec::len);
    assert!(exports > 0, "{files}");
    assert_eq!(
        got.len(),
        exports + 2,
        "config, signals and every export: {got:?}"
    );
    for (href, status, ty) in &got {
        let want = match href.rsplit('.').next() {
            Some("csv") => "text/csv",
            Some("svg") => "image/svg+xml",
            _ => "application/json",
        };
        assert_eq!(*status, 200, "{href}");
        assert!(ty.starts_with(want), "{href}: {ty}, not {want}");
    }
    // Every link its own label and its own file name.
    let names = ui.js(
        "JSON.stringify([...document.querySelectorAll('#downloads a')].map(a => [a.textContent, a.getAttribute('download')]))",
    );
    let names: Vec<(String, String)> =
        serde_json::from_str(names.as_str().unwrap_or("[]")).expect("download names");
    for (i, (label, file)) in names.iter().enumerate() {
        for (other, other_file) in &names[i + 1..] {
            assert!(
                label != other && file != other_file,
                "two downloads share a label or a file name: {names:?}"
            );
        }
    }
    assert!(got.iter().any(|(h, ..)| h.ends_with("/config")));
    assert!(got.iter().any(|(h, ..)| h.ends_with("/signals")));

    // A run paced at 1x advances about one tick per step_seconds of wall time: never faster
    // (a bound a slow machine cannot break), and it does advance. The stream carries every tick.
    let step_seconds = ui.num(
        "fetch(`v1/sessions/${__swarmstep.session.id}/config`).then(r => r.json()) \
         .then(c => c.timing.step_seconds)",
    );
    ui.set("#pace", "1");
    ui.set("#run-rewards", "40");
    let from = ui.num("__swarmstep.frame.tick");
    let started = Instant::now();
    ui.click("#run-rewards-btn");
    ui.wait_for(
        "__swarmstep.session.status === 'running' && __swarmstep.session.pace === 1 \
         && /1× real time/.test(document.getElementById('pace-now').textContent)",
        "the run at 1x real time",
    );
    ui.js("__swarmstep.frameTicks.length = 0");
    let watch = Duration::from_secs_f64((4.0 * step_seconds).clamp(2.0, 8.0));
    // Meanwhile, where the arena draws each robot, per tick of the page's frame: at 1x the
    // robots glide between two ticks' poses, so a moving robot is drawn at more than one place
    // during one tick (display only: the frames stay one per tick, checked below).
    let watching = Instant::now();
    let mut drawn: std::collections::BTreeMap<u64, std::collections::BTreeSet<String>> =
        Default::default();
    while watching.elapsed() < watch {
        let at = ui.js("JSON.stringify([__swarmstep.frame.tick, __swarmstep.robotsPx])");
        let at: Value = serde_json::from_str(at.as_str().unwrap_or("null")).unwrap_or_default();
        if let Some(tick) = at[0].as_u64() {
            drawn.entry(tick).or_default().insert(at[1].to_string());
        }
        std::thread::sleep(Duration::from_millis(40));
    }
    assert!(
        drawn.values().any(|places| places.len() >= 3),
        "at 1x the robots were drawn at one place per tick (no motion between ticks): {drawn:?}"
    );
    let ticks: Vec<u64> =
        serde_json::from_value(ui.js("__swarmstep.frameTicks")).unwrap_or_default();
    let now = ui.num("__swarmstep.frame.tick");
    let elapsed = started.elapsed().as_secs_f64();
    let most = (elapsed / step_seconds).ceil() + 2.0;
    assert!(
        now > from && now - from <= most,
        "paced at 1x, {} ticks in {elapsed:.1} s of wall time (step_seconds {step_seconds}): at most {most}",
        now - from
    );
    assert!(
        ticks.windows(2).all(|w| w[1] == w[0] + 1),
        "the stream of a paced run skipped ticks: {ticks:?}"
    );
    // The speed changes the run in progress: unpaced, it runs far ahead.
    ui.set("#pace", "");
    ui.wait_for(
        "__swarmstep.session.status !== 'running' || (__swarmstep.session.pace === undefined \
         && /unpaced/.test(document.getElementById('pace-now').textContent))",
        "the run unpaced from the page",
    );
    let unpaced_from = ui.num("__swarmstep.frame.tick");
    ui.wait_for(
        &format!("__swarmstep.frame.tick > {unpaced_from} + 50 || __swarmstep.session.status === 'finished'"),
        "the unpaced run running ahead",
    );
    if ui.js("__swarmstep.session.status") == json!("running") {
        ui.click("#pause");
        ui.wait_for("__swarmstep.session.status === 'paused'", "the run paused");
    }

    // The config editor: the preset's config, an error shown at its field, then a good one.
    let sessions = ui.num("__swarmstep.sessions.length");
    ui.click("#config-editor summary");
    ui.wait_for(
        "document.getElementById('config-editor').open",
        "the config editor open",
    );
    ui.click("#config-load");
    ui.wait_for(
        "document.getElementById('config-text').value.includes('step_seconds')",
        "the preset's config in the editor",
    );
    ui.js(
        "(() => { const t = document.getElementById('config-text'); const c = JSON.parse(t.value); \
         c.timing.step_seconds = -1; t.value = JSON.stringify(c, null, 2); })()",
    );
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.configError && /step_seconds/.test(__swarmstep.configError.field) \
         && /^\"step_seconds\": -1,?$/.test(__swarmstep.configError.selected) \
         && /step_seconds/.test(document.getElementById('config-error').textContent)",
        "the config's error at its field",
    );
    assert_eq!(
        ui.num("__swarmstep.sessions.length"),
        sessions,
        "a refused config made no session"
    );
    ui.click("#config-clear");

    // A session with r1's brain remote: the panel gives the key and the exact command.
    ui.js("document.querySelector('#remote-list input[data-robot=\"r1\"]').click()");
    ui.click("#create");
    ui.wait_for(
        &format!(
            "__swarmstep.sessions.length === {} && !!__swarmstep.remote \
         && !document.getElementById('remote-panel').hidden \
         && document.querySelectorAll('#remote-body tr').length === 1",
            sessions + 1.0
        ),
        "the remote-brain panel of the new session",
    );
    let command = ui.js("document.getElementById('brain-cmd').textContent");
    let command = command.as_str().unwrap_or_default().to_string();
    let key = ui.js("__swarmstep.session.attach_key");
    let id = ui.js("__swarmstep.session.id");
    let args = format!(
        "--connect {zenoh} --session {} --robots r1 --key {}",
        id.as_str().unwrap_or_default(),
        key.as_str().unwrap_or_default()
    );
    let prefix = command
        .strip_suffix(&args)
        .unwrap_or_else(|| panic!("the shown command {command:?} does not end with {args:?}"))
        .trim_end()
        .to_string();
    assert!(
        ui.js("document.getElementById('python-cmd').textContent")
            .as_str()
            .is_some_and(|c| c.ends_with(&format!(" {args}"))),
        "the Python command has the same arguments"
    );
    // Nothing to pause yet: the button that would get a 409 is disabled.
    assert_eq!(
        ui.js("document.getElementById('pause').disabled"),
        json!(true)
    );
    // The shown command works pasted in a fresh shell at the checkout's root: its program part
    // with `--help` answers with the brain's usage (cargo builds it first if it must).
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let help = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("{prefix} --help"))
        .current_dir(&root)
        .output()
        .unwrap_or_else(|e| panic!("sh -c {prefix:?} --help: {e}"));
    let usage = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.status.success()
            && ["--connect", "--session", "--robots", "--key"]
                .iter()
                .all(|a| usage.contains(a)),
        "`{prefix} --help` at the checkout's root: {}\n{usage}\n{}",
        help.status,
        String::from_utf8_lossy(&help.stderr)
    );
    // Then the brain itself with the shown arguments (the binary the tests built, so as not to
    // build it twice).
    let args = args.split_whitespace();
    let brain = swarmstep_tests::swarmstep_bin()
        .with_file_name(format!("swarmstep-brain{}", std::env::consts::EXE_SUFFIX));
    let brain = Kill(
        std::process::Command::new(&brain)
            .args(args)
            .env("RUST_LOG", "error")
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {}: {e}", brain.display())),
    );
    ui.wait_for(
        "document.querySelector('#remote-body tr[data-robot=\"r1\"]').dataset.attached === 'true' \
         && /attached/.test(document.querySelector('#remote-body tr[data-robot=\"r1\"]').textContent)",
        "the brain started from the shown command attached",
    );
    ui.step(10);
    ui.wait_for(
        "__swarmstep.remote.brains.r1.replies >= 10 && __swarmstep.remote.brains.r1.epoch >= 1",
        "the attached brain's replies counted",
    );
    // The inspector does not ask the server for a remote brain's neurons.
    ui.set("#insp-robot", "r1");
    ui.wait_for(
        "/remote/.test(document.getElementById('insp-facts').textContent)",
        "the inspector saying r1's brain is remote",
    );
    // Nor did it ever, not even before the brain attached (no 502 for a robot without one).
    let failed = ui.js(
        "JSON.stringify(__swarmstep.failed.filter(f => f.status >= 500 || /\\/(neurons|synapses)/.test(f.path)))",
    );
    assert_eq!(failed, json!("[]"), "the page's failed calls");
    let shot = artifacts().join("web-remote.png");
    ui.page.screenshot(&shot);
    doc_screenshot(&mut ui, "web-remote.jpg");
    let axe = axe_source();
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(found, json!([]), "axe-core at 1440x900: {found:#}");

    // A phone: no sideways scroll, every control reachable.
    ui.page.resize(390, 844);
    ui.wait_for("window.innerWidth === 390", "the phone-sized window");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        overflow(&mut ui) <= 0.0,
        "the page scrolls sideways at 390x844: {}",
        overflow(&mut ui)
    );
    let cut = ui.js(
        "[...document.querySelectorAll('button, select, input, textarea')].filter(e => \
         e.offsetParent !== null && e.getBoundingClientRect().right > window.innerWidth + 0.5) \
         .map(e => e.id || e.textContent)",
    );
    assert_eq!(cut, json!([]), "controls cut off on a phone");
    let shot = artifacts().join("web-phone.png");
    ui.page.screenshot(&shot);
    doc_screenshot(&mut ui, "web-phone.jpg");
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(found, json!([]), "axe-core at 390x844: {found:#}");
    drop(brain);
    close(ui, &mut server, &rt);
}

#[test]
fn the_page_keeps_its_frame_rate_with_a_session_free_running_past_5000_rewards() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1440, 900);
    let post = |ui: &mut Ui, path: &str, body: &str| -> Value {
        ui.js(&format!(
            "fetch({}, {{method: 'POST', headers: {{'content-type': 'application/json'}}, body: {}}}) \
             .then(async r => ({{status: r.status, body: await r.json()}}))",
            json!(path),
            json!(body)
        ))
    };
    let made = post(&mut ui, "v1/sessions", r#"{"preset": "paper-sim1"}"#);
    assert_eq!(made["status"], 201, "{made}");
    let id = made["body"]["id"].as_str().expect("session id").to_string();
    let run = post(
        &mut ui,
        &format!("v1/sessions/{id}/run"),
        &format!(r#"{{"until": {{"rewards": {LONG_RUN_REWARDS}}}, "max_ticks": 1000000}}"#),
    );
    assert_eq!(run["status"], 202, "{run}");
    // About 317,000 ticks: polled for as long as the machine needs, never timed. The page does
    // not watch this part (drawing it would take CPU from the simulation for minutes): it
    // joins the session after, as a user opening a long-running session would.
    // Only a run that stops advancing fails (no tick in `WAIT` × 4: a hang, not a slow machine).
    let (mut last_tick, mut last_move) = (0, Instant::now());
    loop {
        let info = ui.js(&format!(
            "fetch({}).then(r => r.json())",
            json!(format!("v1/sessions/{id}"))
        ));
        if info["status"] == "finished" && info["rewards"] == json!(LONG_RUN_REWARDS) {
            break;
        }
        assert_eq!(
            info["status"], "running",
            "the long run stopped before {LONG_RUN_REWARDS} rewards: {info}"
        );
        let tick = info["tick"].as_u64().unwrap_or(0);
        if tick > last_tick {
            (last_tick, last_move) = (tick, Instant::now());
        }
        assert!(
            last_move.elapsed() < WAIT * 4,
            "the long run stopped advancing at tick {tick}: {info}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    ui.wait_for(
        &format!("!!document.querySelector('#sessions li[data-id=\"{id}\"]')"),
        "the session listed",
    );
    ui.click(&format!("#sessions li[data-id=\"{id}\"] .sid"));
    ui.wait_for(
        &format!(
            "!!__swarmstep.session && __swarmstep.session.id === {} \
             && __swarmstep.frame && __swarmstep.frame.rewards === {LONG_RUN_REWARDS} \
             && __swarmstep.bias.rewards.length === {LONG_RUN_REWARDS}",
            json!(id)
        ),
        "the finished session joined, its 5000 rewards in the bias figure",
    );
    // The page idle, for comparison: how fast this machine gives animation frames at all.
    let idle = p95(frame_intervals(&mut ui, 2000));
    // Free-running on past 5000 rewards, watched.
    let run = post(
        &mut ui,
        &format!("v1/sessions/{id}/run"),
        &format!(
            r#"{{"until": {{"rewards": {}}}, "max_ticks": 1000000}}"#,
            LONG_RUN_REWARDS * 10
        ),
    );
    assert_eq!(run["status"], 202, "{run}");
    ui.wait_for(
        &format!("__swarmstep.session.status === 'running' && __swarmstep.frame.rewards > {LONG_RUN_REWARDS}"),
        "the session free-running past 5000 rewards",
    );
    ui.js("Object.keys(__swarmstep.drawMs).forEach(k => delete __swarmstep.drawMs[k])");
    let draws = ui.num("__swarmstep.draws.bias + __swarmstep.draws.arena");
    let rewards = ui.num("__swarmstep.frame.rewards");
    let running = frame_intervals(&mut ui, 5000);
    let (load1, cpus) = load();
    let draw_ms = ui.js("JSON.parse(JSON.stringify(__swarmstep.drawMs))");
    // It keeps drawing what comes in: the arena and the bias figure redrawn, rewards added
    // (polled, not timed: a slow machine only takes longer).
    ui.wait_for(
        &format!(
            "__swarmstep.draws.bias + __swarmstep.draws.arena > {draws} \
             && __swarmstep.frame.rewards > {rewards}"
        ),
        "the running session drawn, with new rewards",
    );
    let pause = post(&mut ui, &format!("v1/sessions/{id}/pause"), "{}");
    assert!(pause["status"] == 200 || pause["status"] == 409, "{pause}");
    let frames = running.len();
    let p = p95(running);
    // A measurement, reported, never asserted: speed is measured in benchmarks (docs/WEB.md,
    // "Frame time"), and no test fails because the machine is slow or shared.
    let report = json!({
        "rewards": rewards, "frames": frames, "p95_ms": p, "idle_p95_ms": idle,
        "load1": load1, "cpus": cpus, "draw_ms": draw_ms,
    });
    eprintln!("web frame time, 1440x900, free-running past {LONG_RUN_REWARDS} rewards: {report}");
    let _ = std::fs::create_dir_all(artifacts());
    let _ = std::fs::write(artifacts().join("web-frame-time.json"), report.to_string());
    close(ui, &mut server, &rt);
}
