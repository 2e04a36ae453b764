//! The page while a session runs and when it is reset: its header and figures follow the
//! stream (compared with the API's answers read around the page's own frame), Reset draws
//! without an error whatever is selected, and the config editor selects the erring field's line.

use super::harness::*;
use serde_json::{Value, json};

/// One reading of the API, of the page's header (and the tick of the frame it shows), and of the
/// API again, in one promise.
const SAMPLE: &str = "(async () => { \
    const get = () => fetch(`v1/sessions/${__swarmstep.session.id}`).then(r => r.json()); \
    const a = await get(); \
    const $ = (id) => document.getElementById(id).textContent; \
    const p = {status: __swarmstep.session.status, frameTick: __swarmstep.header.tick, \
               tick: $('tick'), rewards: $('rewards'), dol: $('dol')}; \
    const b = await get(); \
    return {a: {status: a.status, tick: a.tick, rewards: a.rewards, dol: a.division_of_labour}, p, \
            b: {status: b.status, tick: b.tick, rewards: b.rewards, dol: b.division_of_labour}}; })()";

#[test]
fn the_header_and_figures_follow_the_stream_while_a_session_runs() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1280, 800);
    ui.set("#preset", "paper-sim1");
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.stream === 'open' && !!__swarmstep.frame",
        "the new session, live",
    );
    // Long enough for a division of labour to start mid-run (paper-sim1's default seed has one
    // from about reward 31 on, and keeps it), at 100x at most (100 ticks a second), so that
    // the page's frame (every tick of a paced run) falls between two answers of the API
    // however fast the machine; a slow machine only runs below the pace.
    ui.set("#pace", "100");
    ui.set("#run-rewards", "150");
    ui.click("#run-rewards-btn");
    ui.wait_for(
        "__swarmstep.session.status === 'running'",
        "the run started",
    );
    let mut compared = 0;
    let mut compared_dol = 0;
    let mut figures_from: Option<u64> = None;
    loop {
        let s = ui.js(SAMPLE);
        let (a, p, b) = (&s["a"], &s["p"], &s["b"]);
        if a["status"] != "running" || b["status"] != "running" {
            break;
        }
        // The header shows a frame's tick: the one it says it drew.
        assert_eq!(p["tick"], json!(p["frameTick"].to_string()), "{s}");
        let t = p["frameTick"].as_u64().expect("frame tick");
        let (ta, tb) = (
            a["tick"].as_u64().expect("tick"),
            b["tick"].as_u64().expect("tick"),
        );
        // Between two answers that agree, the page's frame shows what they say.
        if ta <= t && t <= tb && p["status"] == "running" {
            if a["rewards"] == b["rewards"] {
                assert_eq!(p["rewards"], json!(a["rewards"].to_string()), "{s}");
                compared += 1;
            }
            // Biases (and so the active colours) move only when a reward or a signal is
            // delivered, and this run has no signal: with the rewards and the division of labour
            // the same at both ends, it held at the page's tick too.
            if a["dol"] == b["dol"] && a["rewards"] == b["rewards"] {
                let want = if a["dol"] == json!(true) {
                    "yes"
                } else {
                    "not yet"
                };
                assert_eq!(
                    p["dol"],
                    json!(want),
                    "the header's division of labour: {s}"
                );
                if a["dol"] == json!(true) {
                    compared_dol += 1;
                }
            }
        }
        // The figures too: once the API has 40 rewards, the page's figures get there while
        // the run goes on.
        if figures_from.is_none() && a["rewards"].as_u64() >= Some(40) {
            figures_from = a["rewards"].as_u64();
        }
        if compared_dol >= 5 && figures_from.is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(150));
    }
    assert!(
        compared_dol >= 5 && compared >= 5,
        "the run ended before the page could be compared with the API during it: \
         {compared} readings of rewards, {compared_dol} of a division of labour"
    );
    let from = figures_from.expect("40 rewards during the run");
    let history = ui.js(
        "fetch(`v1/sessions/${__swarmstep.session.id}/history`).then(r => r.json()) \
         .then(h => ({rewards: h.rewards.length, cycles: h.cycle_lengths.length, \
                      reaches: Object.values(h.targets_reached).flatMap(Object.values).reduce((s, n) => s + n, 0)}))",
    );
    let reaches = history["reaches"].as_u64().expect("reaches");
    ui.wait_for(
        &format!(
            "__swarmstep.session.status === 'running' && __swarmstep.bias.rewards.length >= {from} \
             && __swarmstep.cycles.length >= {from} \
             && Object.values(__swarmstep.targets).flatMap(Object.values).reduce((s, n) => s + n, 0) >= {reaches} \
             && __swarmstep.cycleTrails['trail-first'] > 0"
        ),
        &format!(
            "the bias, cycle and targets figures past {from} rewards and {reaches} reaches, and the first \
             cycle's paths, while the run goes on"
        ),
    );
    close(ui, &mut server, &rt);
}

/// Reset the session from the page and wait until it is drawn at tick 0, with no error.
fn reset(ui: &mut Ui, what: &str) {
    let draws = ui.num("__swarmstep.draws.trace");
    ui.click("#reset");
    ui.wait_for(
        &format!(
            "__swarmstep.frame.tick === 0 && __swarmstep.session.tick === 0 \
             && __swarmstep.draws.trace > {draws} && document.getElementById('tick').textContent === '0'"
        ),
        &format!("the session reset and drawn, with {what}"),
    );
    assert!(
        ui.page.console.is_empty(),
        "Reset with {what} logged errors: {:?}",
        ui.page.console
    );
}

#[test]
fn reset_draws_whatever_is_selected_and_the_editor_selects_the_erring_line() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1280, 800);
    ui.set("#preset", "paper-sim1");
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.stream === 'open' && !!__swarmstep.frame",
        "the new session, live",
    );
    ui.step(10);
    // Nothing chosen but the defaults.
    reset(&mut ui, "the default selections");
    // Each kind of neuron the inspector can show: a module's, a motor layer's.
    ui.wait_for(
        "!!document.querySelector('#insp-neuron optgroup[label^=\"module\"] option')",
        "the inspector listed a module's neuron",
    );
    let module = ui.js(
        "(() => { const o = document.querySelector('#insp-neuron optgroup[label^=\"module\"] option'); \
         return o ? o.value : null; })()",
    );
    let module = module
        .as_str()
        .unwrap_or_else(|| ui.fail("the inspector listed a module's neuron"))
        .to_string();
    for neuron in [module.as_str(), "MLN"] {
        ui.step(10);
        ui.set("#insp-neuron", neuron);
        ui.wait_for(
            &format!(
                "/spikes/.test(document.getElementById('insp-facts').textContent) \
                 && document.getElementById('insp-neuron').value === {}",
                json!(neuron)
            ),
            &format!("the inspector showing {neuron}"),
        );
        reset(&mut ui, &format!("the neuron {neuron} inspected"));
    }
    // Another robot, the bias figure's last 10 rewards zoomed, a signal's robot.
    ui.step(100);
    ui.set("#insp-robot", "r2");
    ui.set("#bias-window", "10");
    ui.js("document.getElementById('bias-zoom').click()");
    ui.set("#signal-robot", "r2");
    ui.wait_for(
        "/spikes/.test(document.getElementById('insp-facts').textContent)",
        "the inspector showing r2",
    );
    reset(
        &mut ui,
        "r2, the last 10 rewards zoomed and a signal to r2 chosen",
    );

    // The editor: an error on robots[1].x selects that line (not targets[0].x's), in view.
    ui.click("#config-editor summary");
    ui.click("#config-load");
    ui.wait_for(
        "document.getElementById('config-text').value.includes('step_seconds')",
        "the preset's config in the editor",
    );
    ui.js(
        "(() => { const t = document.getElementById('config-text'); const c = JSON.parse(t.value); \
         c.robots[1].x = 123.25; t.value = JSON.stringify(c, null, 2); })()",
    );
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.configError && __swarmstep.configError.field === 'config.robots[1].x'",
        "the config's error on robots[1].x",
    );
    let sel = ui.js(
        "(() => { const t = document.getElementById('config-text'); \
         const before = t.value.slice(0, t.selectionStart); const line = before.split('\\n').length - 1; \
         const lh = parseFloat(getComputedStyle(t).lineHeight); \
         return {selected: t.value.slice(t.selectionStart, t.selectionEnd), line, \
                 top: line * lh - t.scrollTop, height: t.clientHeight, lh, \
                 focused: document.activeElement === t}; })()",
    );
    assert_eq!(sel["selected"], json!("\"x\": 123.25,"), "{sel}");
    let (top, height, lh) = (
        sel["top"].as_f64().expect("top"),
        sel["height"].as_f64().expect("height"),
        sel["lh"].as_f64().expect("line height"),
    );
    assert!(
        top >= 0.0 && top + lh <= height,
        "the selected line is out of the editor's view: {sel}"
    );
    assert_eq!(sel["focused"], json!(true), "{sel}");
    let _: Value = ui.js("document.getElementById('config-clear').click()");
    close(ui, &mut server, &rt);
}
