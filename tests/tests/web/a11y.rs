//! The page's accessibility beyond the main test's checks: axe-core in every view with the
//! event log full, the keyboard focus kept on a control after Run and Pause act, touch targets
//! of at least 24 px, and on a phone the controls right after Create.

use super::harness::*;
use serde_json::json;

/// Where the keyboard focus is: the focused element's id, or its tag when it has none.
const FOCUS: &str = "document.activeElement.id || document.activeElement.tagName";

#[test]
fn every_view_passes_axe_keeps_the_focus_and_has_touch_sized_controls() {
    let rt = runtime();
    let mut server = start(&rt, "127.0.0.1:0");
    let mut ui = open(&server, 1280, 800);
    let axe = axe_source();
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(found, json!([]), "axe-core with no session: {found:#}");

    ui.set("#preset", "paper-sim1");
    ui.click("#create");
    ui.wait_for(
        "!!__swarmstep.session && __swarmstep.stream === 'open' && !!__swarmstep.frame",
        "the new session, live",
    );
    // Run paced, so that it is still running when Pause is pressed: Run's focus goes to Pause.
    ui.set("#pace", "1");
    ui.set("#run-rewards", "100");
    ui.click("#run-rewards-btn");
    ui.wait_for(
        &format!("__swarmstep.session.status === 'running' && ({FOCUS}) === 'pause'"),
        "the focus on Pause once Run ran",
    );
    ui.click("#pause");
    ui.wait_for(
        &format!(
            "__swarmstep.session.status === 'paused' && ({FOCUS}) === 'run-rewards-btn' \
             && !document.activeElement.disabled"
        ),
        "the focus back on Run once paused",
    );
    // The event log full (it scrolls), then every view of a session.
    ui.set("#pace", "");
    ui.set("#run-rewards", "15");
    ui.click("#run-rewards-btn");
    ui.wait_for(
        "__swarmstep.session.status === 'finished' && (() => { const e = document.getElementById('events'); \
         return e.scrollHeight > e.clientHeight + 100; })()",
        "a run to 15 rewards, its event log overflowing",
    );
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(
        found,
        json!([]),
        "axe-core at 1280x800 after 15 rewards: {found:#}"
    );
    ui.set("#insp-neuron", "MLN");
    ui.wait_for(
        "document.querySelectorAll('#weights tr').length > 1",
        "the inspector's synapses of MLN",
    );
    ui.click("#config-editor summary");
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
    ui.wait_for("!!__swarmstep.configError", "the config editor's error");
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(
        found,
        json!([]),
        "axe-core with the inspector and the editor's error: {found:#}"
    );
    ui.click("#config-clear");

    // A phone.
    ui.page.resize(390, 844);
    ui.wait_for("window.innerWidth === 390", "the phone-sized window");
    let small = ui.js(
        "[...document.querySelectorAll('a[href], button, select, input, summary')] \
         .filter(e => e.offsetParent !== null).map(e => [e.id || e.outerHTML.slice(0, 60), e.getBoundingClientRect()]) \
         .filter(([, r]) => r.width < 24 || r.height < 24) \
         .map(([n, r]) => `${n}: ${Math.round(r.width)}x${Math.round(r.height)}`)",
    );
    assert_eq!(
        small,
        json!([]),
        "touch targets under 24 x 24 px on a phone"
    );
    // The controls come right after Create, on the first screen.
    let layout = ui.js(
        "(() => { window.scrollTo(0, 0); const create = document.getElementById('create').closest('section'); \
         const controls = document.getElementById('controls'); \
         const between = [...document.querySelectorAll('section.panel')].filter(p => p.offsetParent !== null \
           && p.getBoundingClientRect().top > create.getBoundingClientRect().top \
           && p.getBoundingClientRect().top < controls.getBoundingClientRect().top).map(p => p.querySelector('h2') ? p.querySelector('h2').textContent : p.id); \
         return {controls: controls.getBoundingClientRect().top, between}; })()",
    );
    assert_eq!(
        layout["between"],
        json!([]),
        "panels between Create and the controls: {layout}"
    );
    assert!(
        layout["controls"]
            .as_f64()
            .is_some_and(|y| y < 844.0 - 100.0),
        "the controls start below the phone's first screen: {layout}"
    );
    let found = axe_violations(&mut ui, &axe);
    assert_eq!(found, json!([]), "axe-core at 390x844: {found:#}");
    close(ui, &mut server, &rt);
}
