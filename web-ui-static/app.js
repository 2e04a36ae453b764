// swarmstep web page: watch, steer and inspect a session live, through the documented HTTP API
// (docs/API.md) and the session's server-sent-event stream only.
//
// Data flow: messages (stream frames, events, fetch answers) only update `S` and mark what is
// dirty; one requestAnimationFrame loop draws from the latest state, so drawing never runs once
// per message however fast the session goes. By concern, in ES modules (no build step):
// state.js, http.js, stream.js, controls.js, arena.js, figures.js, inspector.js, panels.js,
// plots.js; this one runs the drawing loop and starts the page.

import { hook, mark, S, SESSIONS_POLL_MS } from "./state.js";
import { drawConn, drawControls, drawSessions, loadPresets, refreshSessions, wireControls } from "./controls.js";
import { drawArena, drawCycleTrails } from "./arena.js";
import { drawBias, drawCycles, drawEvents, drawRobots, drawTargets } from "./figures.js";
import { drawInspector } from "./inspector.js";
import { drawDownloads, drawRemote, loadServer, wirePanels } from "./panels.js";

function loop() {
  requestAnimationFrame(loop);
  if (!S.dirty.size) return;
  const all = S.dirty.has("all");
  try {
    if (all || S.dirty.has("conn")) drawConn();
    if (all || S.dirty.has("sessions")) drawSessions();
    if (all || S.dirty.has("controls")) drawControls();
    if (all || S.dirty.has("events")) drawEvents();
    if (all || S.dirty.has("arena")) drawArena();
    if (all || S.dirty.has("bias")) drawBias();
    if (all || S.dirty.has("targets")) drawTargets();
    if (all || S.dirty.has("cycles")) drawCycles();
    if (all || S.dirty.has("robots")) drawRobots();
    if (all || S.dirty.has("insp")) drawInspector();
    if (all || S.dirty.has("remote")) drawRemote();
    if (all || S.dirty.has("cycletrails")) drawCycleTrails();
    if (all || S.dirty.has("downloads")) drawDownloads();
  } catch (e) {
    console.error(e);
  }
  S.dirty.clear();
}

async function main() {
  wireControls();
  wirePanels();
  requestAnimationFrame(loop);
  for (;;) {
    try {
      await loadPresets();
      break;
    } catch (e) {
      S.serverUp = false;
      mark("conn");
      await new Promise((r) => setTimeout(r, 1500));
    }
  }
  await loadServer();
  await refreshSessions();
  setInterval(refreshSessions, SESSIONS_POLL_MS);
  hook.ready = true;
}

main();
