// The page's state and small helpers: `S` (everything the page knows), `hook` (what it has
// drawn, `window.__swarmstep`), `mark` (what must be redrawn), formatting. Imports only plots.js (for a colour's value), which imports nothing.

import { Plots } from "./plots.js";

export const EVENTS_KEPT = 300;

export const SESSIONS_POLL_MS = 1500;

export const HISTORY_MIN_MS = 350;

export const INSPECT_MIN_MS = 450;

// Above this many ticks the exact trail (from trajectories.csv) is not fetched: the file grows
// with the session, and the frames of the stream are trail enough.
export const EXACT_TRAIL_MAX_TICKS = 20000;

export const ROBOT_COLOURS = ["#1d2330", "#0f766e", "#9a3412", "#4d7c0f", "#be185d", "#1e3a8a"];

export const $ = (id) => document.getElementById(id);

export const S = {
  presets: [],
  sessions: [],
  serverUp: null,
  sel: null, // selected session id
  info: null, // its SessionInfo
  config: null, // its ScenarioConfig
  frame: null, // the latest tick frame
  history: null, // its HistoryView
  events: [],
  lastSeq: 0,
  trail: {}, // robot -> [[x, y], ...] of the current cycle
  prevTrail: {}, // the same for the cycle before, drawn faintly
  es: null,
  stream: "none", // none | open | reconnecting | closed
  signalNote: "",
  recentBias: [], // [{ tick, bias }] of the latest frames (stream.js)
  pendingSignals: [], // delivered signals whose effect awaits a later frame
  gone: "",
  insp: { robot: null, neuron: "MLN", list: null, one: null, synapses: null },
  dirty: new Set(["all"]),
};

// What the page has drawn, for tests and for the curious (`window.__swarmstep` in a console).
export const hook = {
  ready: false,
  draws: { arena: 0, bias: 0, targets: 0, cycles: 0, trace: 0, raster: 0 },
  drawMs: {}, // total ms per drawing function, and `frames` that drew (app.js)
  robotsPx: [],
  bias: { rewards: [], points: 0, series: {}, now: {} },
  targets: {},
  cycles: [],
  eligible: {},
  signals: [],
  errors: [],
  failed: [], // API calls answered with an error: { method, path, status }
  header: { tick: null, dol: "" }, // the header as last drawn, and the tick of its frame
  frameTicks: [], // ticks of the latest stream frames, in order of arrival
  remote: null,
  configError: null,
  get session() { return S.info; },
  get frame() { return S.frame; },
  get stream() { return S.stream; },
  get serverUp() { return S.serverUp; },
  get sessions() { return S.sessions.map((s) => s.id); },
};
window.__swarmstep = hook;

export function mark(...what) {
  for (const w of what) S.dirty.add(w);
}

export function isDirty(what) {
  return S.dirty.has(what) || S.dirty.has("all");
}

export function fmtSigned(v) {
  const s = Number(v).toFixed(1);
  return v > 0 ? "+" + s : v < 0 ? "−" + s.slice(1) : s;
}

export function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

// A colour's name on its colour, in dark or white ink, whichever reads better (>= 4.5:1).
export function chip(colour) {
  const bg = Plots.colour(colour);
  return `<span class="chip" style="background:${bg};color:${inkOn(bg)}">${esc(colour)}</span>`;
}

export function inkOn(hex) {
  const m = /^#([0-9a-f]{6})$/i.exec(hex);
  if (!m) return "#fff";
  const lin = (i) => {
    const c = parseInt(m[1].slice(i, i + 2), 16) / 255;
    return c <= 0.03928 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4;
  };
  const l = 0.2126 * lin(0) + 0.7152 * lin(2) + 0.0722 * lin(4);
  // Contrast with white (1.05 / (l + 0.05)) against contrast with #1d2330 (l ≈ 0.016).
  return 1.05 / (l + 0.05) >= (l + 0.05) / 0.066 ? "#fff" : "#1d2330";
}
