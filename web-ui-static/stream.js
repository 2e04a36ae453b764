// The live stream: the session's SSE messages update the state; what is not in the stream
// (config, history, events, the exact trail) is fetched on (re)connect and when a run ends.

import { $, EVENTS_KEPT, EXACT_TRAIL_MAX_TICKS, fmtSigned, HISTORY_MIN_MS, hook, mark, S } from "./state.js";
import { api, ApiError, sessionPath, throttled, withToken } from "./http.js";
import { setupSessionControls } from "./selectors.js";
import { fetchInspector } from "./inspector.js";
import { fetchExports } from "./panels.js";
import { effectText } from "./figures.js";

export function openStream() {
  if (!S.sel) return;
  if (S.es) S.es.close();
  const es = new EventSource(withToken(sessionPath("/stream")));
  S.es = es;
  S.stream = "reconnecting";
  es.addEventListener("status", (m) => {
    if (S.es !== es) return;
    const info = JSON.parse(m.data);
    const was = S.info && S.info.status;
    S.info = info;
    if (info.status !== "running" && was === "running") settled();
    mark("robots", "remote");
    mark("controls", "sessions");
  });
  es.addEventListener("tick", (m) => S.es === es && onFrame(JSON.parse(m.data)));
  es.addEventListener("event", (m) => S.es === es && onEvent(JSON.parse(m.data)));
  es.addEventListener("lagged", () => S.es === es && resync());
  es.onopen = () => {
    if (S.es !== es) return;
    S.stream = "open";
    // The server's event log is the truth: after a restore it may end before what this page
    // saw, so the events are taken again from it (those the new stream sends meanwhile are kept).
    S.events = [];
    S.lastSeq = 0;
    mark("conn");
    // Opened or reopened (the browser reconnects by itself after the stream ends): the server
    // may have restarted or the session been reset, so fetch everything again.
    resync();
  };
  es.onerror = () => {
    if (S.es !== es) return;
    if (es.readyState === EventSource.CLOSED) {
      // The browser gave up (for example a 404 after a restart): the next poll of the sessions
      // (sessions.js) opens it again if the session is still there.
      S.stream = "closed";
    } else {
      S.stream = "reconnecting";
    }
    mark("conn");
  };
}

// Everything that is not in the stream: config, history, recent events, the exact trail.
export async function resync() {
  const id = S.sel;
  if (!id) return;
  try {
    const [config, page] = await Promise.all([
      api("GET", sessionPath("/config")),
      api("GET", sessionPath("/events?limit=1")),
    ]);
    if (S.sel !== id) return;
    const since = Math.max(0, page.last_seq - EVENTS_KEPT);
    const tail = await api("GET", sessionPath(`/events?since=${since}&limit=${EVENTS_KEPT}`));
    if (S.sel !== id) return;
    S.config = config;
    const last = tail.events.length ? tail.events[tail.events.length - 1].seq : 0;
    S.events = tail.events.concat(S.events.filter((e) => e.seq > last && e.seq > since));
    S.lastSeq = S.events.length ? S.events[S.events.length - 1].seq : tail.last_seq;
    S.trail = {};
    setupSessionControls();
    mark("all");
  } catch (e) {
    if (!(e instanceof ApiError && e.status === 404)) console.warn(e);
  }
  fetchHistory();
  fetchTrail();
  fetchInspector();
  fetchExports();
}

// The biases of the latest frames, by tick: what a signal changed is the difference between the
// last frame before its tick and the first one after it (a frame shows the biases its tick
// starts with).
const RECENT_FRAMES = 16;

export function onFrame(f) {
  const prev = S.frame;
  S.frame = f;
  // For the arena's in-between drawing (arena.js): the frame before, when it is the tick before
  // in a paced run, and the wall time a tick takes at that pace.
  const pace = S.info && S.info.status === "running" ? S.info.pace : null;
  const stepMs = S.config ? S.config.timing.step_seconds * 1000 : 0;
  S.tween = {
    from: pace && prev && f.tick === prev.tick + 1 ? prev : null,
    to: f,
    at: performance.now(),
    ms: pace ? stepMs / pace : 0,
  };
  hook.frameTicks.push(f.tick);
  if (hook.frameTicks.length > 400) hook.frameTicks.splice(0, 200);
  if (prev && f.tick < prev.tick) {
    // Reset (or a different session under the same id): start over.
    S.trail = {};
    S.prevTrail = {};
    S.events = [];
    S.lastSeq = 0;
    S.recentBias = [];
    S.pendingSignals = [];
    S.firstTrail = null;
    S.firstCycleDone = false;
    resync();
  }
  if (f.tick === 0) S.trailFromStart = true;
  S.recentBias.push({ tick: f.tick, bias: f.bias });
  if (S.recentBias.length > RECENT_FRAMES) S.recentBias.shift();
  if (S.pendingSignals.length) resolveSignals();
  for (const r of f.world.robots) {
    const t = (S.trail[r.id] = S.trail[r.id] || []);
    const last = t[t.length - 1];
    if (!last || last[0] !== r.x || last[1] !== r.y) t.push([r.x, r.y]);
  }
  if (S.info) {
    // The header's values follow the frames, not only the status messages (which come when the
    // status changes): a division of labour that starts mid-run shows with its frame.
    S.info.tick = f.tick;
    S.info.rewards = f.rewards;
    S.info.division_of_labour = divisionOfLabour(f, S.info.colours || (S.config ? S.config.chain : []));
  }
  // A reward's row has the biases the reward left: those of the frame after its tick.
  if (S.history) {
    const rows = S.history.rewards;
    let added = false;
    while (S.history.pending.length && S.history.pending[0].tick < f.tick) {
      const e = S.history.pending.shift();
      if (!rows.length || rows[rows.length - 1].index < e.index) rows.push({ index: e.index, tick: e.tick, bias: f.bias });
      added = true;
    }
    if (added) mark("bias");
  }
  mark("arena", "bias", "robots", "controls", "sessions");
  if ($("insp-live").checked) fetchInspector();
}

// MODEL.md §5, from a frame's active colours (those above I_ina, as the server computes them):
// every robot has a non-empty set, the sets are disjoint and together cover every colour.
export function divisionOfLabour(f, colours) {
  const owners = new Map(colours.map((c) => [c, 0]));
  const sets = Object.values(f.active_colours || {});
  if (!sets.length) return false;
  for (const set of sets) {
    if (!set.length) return false;
    for (const c of set) owners.set(c, (owners.get(c) || 0) + 1);
  }
  return [...owners.values()].every((n) => n === 1);
}

export function onEvent(e) {
  if (e.seq <= S.lastSeq) return;
  S.lastSeq = e.seq;
  S.events.push(e);
  if (S.events.length > EVENTS_KEPT) S.events.splice(0, S.events.length - EVENTS_KEPT);
  if (e.type === "reward") {
    // A new cycle starts: its trail starts where the robots are. The first cycle's, when this
    // page watched it from tick 0, is kept for Fig. 9a (until trajectories.csv gives it exactly).
    if (e.index === 1 && S.trailFromStart) {
      S.firstTrail = S.trail;
      S.firstCycleDone = true;
    }
    S.prevTrail = S.trail;
    S.trail = {};
    mark("cycletrails");
    if (S.frame) for (const r of S.frame.world.robots) S.trail[r.id] = [[r.x, r.y]];
  }
  if (S.history) appendToHistory(S.history, e);
  if (e.type === "signal") {
    S.signalNote = `${signalHead(e)}; its effect shows with the next frame`;
    if (S.info) S.info.signals = Math.max(S.info.signals, hook.signals.length);
    S.pendingSignals.push(e);
    resolveSignals();
  }
  mark("events", "robots", "controls");
}

function signalHead(e) {
  return `signal ${fmtSigned(e.value)} delivered at tick ${e.tick} to ${e.robots.length ? e.robots.join(", ") : "all robots"}`;
}

// What each delivered signal changed, once a frame after its tick has come: `e.effect` is
// `{ changes: [[robot, colour, delta], ...], mixed: [events], seen }` (`seen` false when no frame
// before the signal's tick was kept, e.g. after a reconnect), and the note says it in words —
// a signal with no charged module (none since the last signal; MODEL.md §4) changes nothing.
function resolveSignals() {
  const kept = [];
  for (const e of S.pendingSignals) {
    const after = S.recentBias.find((x) => x.tick > e.tick);
    if (!after) {
      kept.push(e);
      continue;
    }
    const before = S.recentBias.filter((x) => x.tick <= e.tick).pop();
    const changes = [];
    if (before) {
      for (const r of Object.keys(after.bias)) {
        for (const c of Object.keys(after.bias[r])) {
          const was = before.bias[r] ? before.bias[r][c] : undefined;
          if (was !== undefined && after.bias[r][c] !== was) changes.push([r, c, after.bias[r][c] - was]);
        }
      }
    }
    // Other signals and rewards between the two frames change biases too.
    const mixed = before
      ? S.events.filter((x) => x !== e && (x.type === "reward" || x.type === "signal") && x.tick >= before.tick && x.tick < after.tick)
      : [];
    e.effect = { changes, mixed, seen: !!before };
    S.signalNote = `${signalHead(e)}: ${effectText(e.effect)}`;
    mark("events", "controls");
  }
  S.pendingSignals = kept;
}

// A run or step ended: fetch what only changes slowly.
export function settled() {
  fetchHistory();
  fetchTrail();
}

// The history is fetched when a session is (re)joined and when a run or step ends; in between,
// the stream's events are appended to it (`appendToHistory`), so a running session costs no
// fetch of a history that grows with every reward.
export const fetchHistory = throttled(async () => {
  if (!S.sel) return;
  const id = S.sel;
  const h = await api("GET", sessionPath("/history"));
  if (S.sel !== id) return;
  h.pending = [];
  // Events the page got after the server read its history.
  for (const e of S.events) if (e.seq > h.last_seq) appendToHistory(h, e);
  S.history = h;
  mark("bias", "targets", "cycles", "robots");
}, HISTORY_MIN_MS);

// Add a stream event to the history as the server records it: a reach to the reaches and the
// totals, a reward to the cycle lengths and (once its frame comes) to the bias rows.
export function appendToHistory(h, e) {
  if (e.seq <= h.last_seq) return;
  h.last_seq = e.seq;
  if (e.type === "target_reached") {
    h.reaches.push({ tick: e.tick, robot: e.robot, colour: e.colour });
    const t = (h.targets_reached[e.robot] = h.targets_reached[e.robot] || {});
    t[e.colour] = (t[e.colour] || 0) + 1;
    mark("targets", "robots");
  } else if (e.type === "reward") {
    h.cycle_lengths.push(e.cycle_ticks);
    h.pending.push(e);
    mark("cycles");
  }
}

// The exact trail of the current cycle (the stream's frames come at most 20 a second).
export const fetchTrail = throttled(async () => {
  if (!S.sel || !S.info || S.info.status === "running") return;
  if (S.frame && S.frame.tick > EXACT_TRAIL_MAX_TICKS) return;
  const id = S.sel;
  const csv = await api("GET", sessionPath("/export/trajectories.csv"));
  if (S.sel !== id || S.info.status === "running") return;
  const rows = csv.trim().split("\n");
  const head = rows.shift().split(",");
  const [ci, ri, xi, yi] = ["cycle", "robot", "x", "y"].map((k) => head.indexOf(k));
  let cycle = -1;
  let trail = {};
  let prev = {};
  let first = null;
  for (const line of rows) {
    const c = line.split(",");
    const n = Number(c[ci]);
    if (n > cycle) {
      cycle = n;
      prev = trail;
      trail = {};
      if (n === 0) first = trail;
    }
    (trail[c[ri]] = trail[c[ri]] || []).push([Number(c[xi]), Number(c[yi])]);
  }
  S.trail = trail;
  S.prevTrail = prev;
  S.firstTrail = first;
  S.firstCycleDone = cycle > 0;
  mark("arena", "cycletrails");
}, 500);
