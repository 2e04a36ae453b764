// swarmstep web page: watch, steer and inspect a session live, through the documented HTTP API
// (docs/API.md) and the session's server-sent-event stream only.
//
// Data flow: messages (stream frames, events, fetch answers) only update `S` and mark what is
// dirty; one requestAnimationFrame loop draws from the latest state, so drawing never runs once
// per message however fast the session goes. By concern, in ES modules (no build step):
// state.js, http.js, stream.js, controls.js, arena.js, figures.js, inspector.js, panels.js,
// plots.js; this one runs the drawing loop and starts the page.

import { hook, mark, S, SESSIONS_POLL_MS } from "./state.js";
import { drawConn, drawControls, loadPresets, wireControls } from "./controls.js";
import { drawSessions, refreshSessions } from "./sessions.js";
import { drawArena, drawCycleTrails } from "./arena.js";
import { drawBias, drawCycles, drawEvents, drawRobots, drawTargets } from "./figures.js";
import { drawInspector } from "./inspector.js";
import { Plots } from "./plots.js";
import { drawDownloads, drawRemote, loadServer, wirePanels } from "./panels.js";

// Each drawing function, timed: `hook.drawMs[name]` is its total time in ms (and
// `hook.drawMs.frames` the frames that drew anything), for the frame-time test and the curious.
function timed(name, draw) {
  const t0 = performance.now();
  draw();
  hook.drawMs[name] = (hook.drawMs[name] || 0) + performance.now() - t0;
}

// While a session runs, the figures that change per reward are redrawn at most every
// SLOW_FIGURE_MS, one of them per animation frame: past thousands of rewards each costs several
// ms, more than the frame has to spare, and a reader cannot follow tens of rewards a second.
// The tables (a row per robot) are rebuilt at most every TABLE_MS. Paused, stepped or finished,
// everything is drawn at once.
const SLOW_FIGURE_MS = 1000;
const SLOW = ["bias", "targets", "cycles", "cycletrails"];
const TABLE_MS = 250;
const TABLES = ["robots", "remote", "events"];
const lastDrawn = {};

// What is drawn, in order, by the name it is marked with.
const DRAWS = [
  ["conn", drawConn],
  ["sessions", drawSessions],
  ["controls", drawControls],
  ["events", drawEvents],
  ["arena", drawArena],
  ["bias", drawBias],
  ["targets", drawTargets],
  ["cycles", drawCycles],
  ["robots", drawRobots],
  ["insp", drawInspector],
  ["remote", drawRemote],
  ["cycletrails", drawCycleTrails],
  ["downloads", drawDownloads],
];

function loop() {
  requestAnimationFrame(loop);
  // Robots on their way between two ticks (arena.js) are drawn again each frame until there.
  if (S.tweening) {
    S.tweening = false;
    mark("arena");
  }
  if (!S.dirty.size) return;
  const all = S.dirty.has("all");
  const now = performance.now();
  const running = !all && S.info && S.info.status === "running";
  let slowDrawn = false;
  const due = (what) => {
    if (!all && !S.dirty.has(what)) return false;
    if (running && SLOW.includes(what)) {
      if (slowDrawn || now - (lastDrawn[what] || 0) < SLOW_FIGURE_MS) return false;
      slowDrawn = true;
    }
    if (running && TABLES.includes(what) && now - (lastDrawn[what] || 0) < TABLE_MS) return false;
    lastDrawn[what] = now;
    S.dirty.delete(what);
    return true;
  };
  // One drawing's error is reported and does not keep the others of the frame from drawing.
  for (const [name, draw] of DRAWS) {
    if (!due(name)) continue;
    try {
      timed(name, draw);
    } catch (e) {
      console.error(e);
    }
  }
  hook.drawMs.frames = (hook.drawMs.frames || 0) + 1;
  // What was put off stays marked for a later frame.
  S.dirty.delete("all");
  for (const w of [...S.dirty]) if (!(running && (SLOW.includes(w) || TABLES.includes(w)))) S.dirty.delete(w);
}

async function main() {
  // A canvas that changed size (a new layout, a taller figure) is drawn again at its size.
  Plots.onResize(() => mark("all"));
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
