// swarmstep web page: watch, steer and inspect a session live, through the documented HTTP API
// (docs/API.md) and the session's server-sent-event stream only.
//
// Data flow: messages (stream frames, events, fetch answers) only update `S` and mark what is
// dirty; one requestAnimationFrame loop draws from the latest state, so drawing never runs once
// per message however fast the session goes.
"use strict";

const EVENTS_KEPT = 300;
const SESSIONS_POLL_MS = 1500;
const HISTORY_MIN_MS = 350;
const INSPECT_MIN_MS = 450;
// Above this many ticks the exact trail (from trajectories.csv) is not fetched: the file grows
// with the session, and the frames of the stream are trail enough.
const EXACT_TRAIL_MAX_TICKS = 20000;
const ROBOT_COLOURS = ["#1d2330", "#0f766e", "#9a3412", "#4d7c0f", "#be185d", "#1e3a8a"];

const $ = (id) => document.getElementById(id);

const S = {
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
  gone: "",
  insp: { robot: null, neuron: "MLN", list: null, one: null, synapses: null },
  dirty: new Set(["all"]),
};

// What the page has drawn, for tests and for the curious (`window.__swarmstep` in a console).
const hook = {
  ready: false,
  draws: { arena: 0, bias: 0, targets: 0, cycles: 0, trace: 0, raster: 0 },
  robotsPx: [],
  bias: { rewards: [], points: 0, series: {}, now: {} },
  targets: {},
  cycles: [],
  eligible: {},
  signals: [],
  errors: [],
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

function mark(...what) {
  for (const w of what) S.dirty.add(w);
}
function isDirty(what) {
  return S.dirty.has(what) || S.dirty.has("all");
}

// ---------------------------------------------------------------------------------------------
// HTTP

class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field || null;
  }
}

// A server started with --token asks for it on every API call: it comes from the page's address
// (`/#token=...`) or a prompt after the first 401, and is kept for this tab only.
const TOKEN_KEY = "swarmstep-token";
{
  const m = /[#&]token=([^&]+)/.exec(location.hash);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
}
function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}
// EventSource cannot send a header: the stream takes the token as `access_token`.
function withToken(path) {
  const t = token();
  if (!t) return path;
  return path + (path.includes("?") ? "&" : "?") + "access_token=" + encodeURIComponent(t);
}

// Paths are relative to the page, so it also works behind a proxy that mounts it under a prefix.
async function api(method, path, body, retried) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  if (token()) opts.headers["Authorization"] = "Bearer " + token();
  const res = await fetch(path, opts);
  if (res.status === 401 && !retried) {
    const t = window.prompt("This swarmstep server needs its access token:");
    if (t) {
      sessionStorage.setItem(TOKEN_KEY, t.trim());
      return api(method, path, body, true);
    }
  }
  const text = await res.text();
  if (!res.ok) {
    let code = "http_" + res.status;
    let message = text || res.statusText;
    let field = null;
    try {
      const e = JSON.parse(text).error;
      code = e.code;
      message = e.message;
      field = e.field || null;
    } catch (_) {
      /* not the API's error shape */
    }
    throw new ApiError(res.status, code, message, field);
  }
  if (!text) return null;
  const type = res.headers.get("content-type") || "";
  return type.includes("json") ? JSON.parse(text) : text;
}

let errorTimer = null;
function showError(e) {
  const msg = e instanceof Error ? e.message : String(e);
  hook.errors.push(msg);
  $("error").textContent = msg;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => ($("error").textContent = ""), 10000);
}

// Run an action from a button; report its error on the page.
async function act(fn) {
  try {
    $("error").textContent = "";
    return await fn();
  } catch (e) {
    showError(e);
    return undefined;
  }
}

// At most one call of `fn` in flight, and at most one per `ms`; calls in between coalesce.
function throttled(fn, ms) {
  let busy = false;
  let again = false;
  let last = 0;
  const run = async () => {
    if (busy) {
      again = true;
      return;
    }
    busy = true;
    const wait = last + ms - Date.now();
    if (wait > 0) await new Promise((r) => setTimeout(r, wait));
    last = Date.now();
    try {
      await fn();
    } catch (e) {
      if (!(e instanceof ApiError && e.status === 404)) console.warn(e);
    }
    busy = false;
    if (again) {
      again = false;
      run();
    }
  };
  return run;
}

const sessionPath = (p = "") => `v1/sessions/${encodeURIComponent(S.sel)}${p}`;

// ---------------------------------------------------------------------------------------------
// Sessions list and creation

async function loadPresets() {
  S.presets = await api("GET", "v1/presets");
  const sel = $("preset");
  sel.innerHTML = "";
  for (const p of S.presets) {
    const o = document.createElement("option");
    o.value = p.name;
    o.textContent = p.name;
    sel.appendChild(o);
  }
  presetChanged();
}

function presetChanged() {
  const p = S.presets.find((x) => x.name === $("preset").value);
  $("preset-desc").textContent = p ? p.description : "";
  $("seed").placeholder = p ? `default ${p.seed}` : "";
  const box = $("remote-list");
  box.innerHTML = "";
  for (const r of p ? p.robots : []) {
    const l = document.createElement("label");
    l.innerHTML = `<input type="checkbox" data-robot="${r}"> ${r}`;
    box.appendChild(l);
  }
}

async function createSession(ev) {
  ev.preventDefault();
  await act(async () => {
    const preset = $("preset").value;
    const seedText = $("seed").value.trim();
    const remote = [...document.querySelectorAll("#remote-list input:checked")].map((i) => i.dataset.robot);
    let body;
    const edited = configEditorValue();
    if (edited === undefined) return; // the editor shows what is wrong
    if (edited) {
      body = { config: edited };
      if (remote.length) {
        edited.brains = Object.assign({}, edited.brains || {});
        for (const r of remote) edited.brains[r] = "remote";
      }
    } else if (remote.length) {
      // A preset with some brains remote is a config: start from the preset's, as the API says.
      const config = await api("GET", `v1/presets/${encodeURIComponent(preset)}`);
      config.brains = Object.assign({}, config.brains || {});
      for (const r of remote) config.brains[r] = "remote";
      body = { config };
    } else {
      body = { preset };
    }
    if (seedText !== "") body.seed = Number(seedText);
    let info;
    try {
      info = await api("POST", "v1/sessions", body);
    } catch (e) {
      if (edited && e instanceof ApiError && e.status === 422) configEditorError(e);
      throw e;
    }
    configEditorError(null);
    await refreshSessions();
    select(info.id);
  });
}

async function refreshSessions() {
  try {
    S.sessions = await api("GET", "v1/sessions");
    const wasDown = S.serverUp === false;
    S.serverUp = true;
    if (wasDown && S.sel && S.stream !== "open") openStream();
    if (S.sel && !S.sessions.some((s) => s.id === S.sel) && S.stream !== "open") {
      S.gone = `session ${S.sel} is no longer on the server (was it restarted?)`;
      deselect();
    }
    if (!S.sel && !S.gone && S.sessions.length) select(S.sessions[S.sessions.length - 1].id);
    // Remote brains' counters change without a change of status: take them from the list.
    const mine = S.sel && S.info && S.sessions.find((s) => s.id === S.sel);
    if (mine && mine.brains) {
      S.info.brains = mine.brains;
      mark("remote", "robots");
    }
  } catch (e) {
    S.serverUp = false;
  }
  mark("sessions", "conn");
}

function deselect() {
  if (S.es) S.es.close();
  Object.assign(S, { sel: null, info: null, config: null, frame: null, history: null, es: null });
  Object.assign(S, { events: [], lastSeq: 0, trail: {}, prevTrail: {}, stream: "none", signalNote: "" });
  Object.assign(S, { firstTrail: null, firstCycleDone: false });
  mark("all");
}

function select(id) {
  if (S.sel === id && S.es && S.es.readyState !== EventSource.CLOSED) return;
  deselect();
  S.gone = "";
  S.sel = id;
  S.info = S.sessions.find((s) => s.id === id) || null;
  openStream();
  mark("all");
}

async function deleteSession(id) {
  if (!confirm(`Delete session ${id}? Its state is lost.`)) return;
  await act(async () => {
    await api("DELETE", `v1/sessions/${encodeURIComponent(id)}`);
    if (S.sel === id) {
      deselect();
      S.gone = "";
    }
    await refreshSessions();
  });
}

// ---------------------------------------------------------------------------------------------
// The live stream

let reopenTimer = null;
function openStream() {
  if (!S.sel) return;
  if (S.es) S.es.close();
  clearTimeout(reopenTimer);
  const id = S.sel;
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
      // The browser gave up (for example a 404 after a restart): retry ourselves.
      S.stream = "closed";
      reopenTimer = setTimeout(async () => {
        await refreshSessions();
        if (S.sel === id && S.sessions.some((s) => s.id === id)) openStream();
      }, 1500);
    } else {
      S.stream = "reconnecting";
    }
    mark("conn");
  };
}

// Everything that is not in the stream: config, history, recent events, the exact trail.
async function resync() {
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

function onFrame(f) {
  const prev = S.frame;
  S.frame = f;
  hook.frameTicks.push(f.tick);
  if (hook.frameTicks.length > 400) hook.frameTicks.splice(0, 200);
  if (prev && f.tick < prev.tick) {
    // Reset (or a different session under the same id): start over.
    S.trail = {};
    S.prevTrail = {};
    S.events = [];
    S.lastSeq = 0;
    resync();
  }
  for (const r of f.world.robots) {
    const t = (S.trail[r.id] = S.trail[r.id] || []);
    const last = t[t.length - 1];
    if (!last || last[0] !== r.x || last[1] !== r.y) t.push([r.x, r.y]);
  }
  if (S.info) {
    S.info.tick = f.tick;
    S.info.rewards = f.rewards;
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

function onEvent(e) {
  if (e.seq <= S.lastSeq) return;
  S.lastSeq = e.seq;
  S.events.push(e);
  if (S.events.length > EVENTS_KEPT) S.events.splice(0, S.events.length - EVENTS_KEPT);
  if (e.type === "reward") {
    // A new cycle starts: its trail starts where the robots are.
    S.prevTrail = S.trail;
    S.trail = {};
    mark("cycletrails");
    if (S.frame) for (const r of S.frame.world.robots) S.trail[r.id] = [[r.x, r.y]];
  }
  if (S.history) appendToHistory(S.history, e);
  if (e.type === "signal") {
    S.signalNote = `signal ${fmtSigned(e.value)} delivered at tick ${e.tick} to ${e.robots.length ? e.robots.join(", ") : "all robots"}`;
    if (S.info) S.info.signals = Math.max(S.info.signals, hook.signals.length);
  }
  mark("events", "robots", "controls");
}

// A run or step ended: fetch what only changes slowly.
function settled() {
  fetchHistory();
  fetchTrail();
}

// The history is fetched when a session is (re)joined and when a run or step ends; in between,
// the stream's events are appended to it (`appendToHistory`), so a running session costs no
// fetch of a history that grows with every reward.
const fetchHistory = throttled(async () => {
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
function appendToHistory(h, e) {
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
const fetchTrail = throttled(async () => {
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

// ---------------------------------------------------------------------------------------------
// Controls

function setupSessionControls() {
  const robots = S.config ? S.config.robots.map((r) => r.id) : [];
  const sig = $("signal-robot");
  const keep = sig.value;
  sig.innerHTML = `<option value="">all robots</option>` + robots.map((r) => `<option value="${r}">${r}</option>`).join("");
  if (robots.includes(keep)) sig.value = keep;
  const ir = $("insp-robot");
  const keepR = ir.value;
  ir.innerHTML = robots.map((r) => `<option value="${r}">${r}</option>`).join("");
  if (robots.includes(keepR)) ir.value = keepR;
  S.insp.robot = ir.value || null;
  S.insp.list = null;
}

function fmtSigned(v) {
  const s = Number(v).toFixed(1);
  return v > 0 ? "+" + s : v < 0 ? "−" + s.slice(1) : s;
}

function signalChanged() {
  const v = Number($("signal-value").value);
  $("signal-value-out").textContent = fmtSigned(v);
  const b = $("signal-send");
  b.textContent = v > 0 ? "Reward" : v < 0 ? "Punish" : "Signal 0";
  b.className = v > 0 ? "reward" : v < 0 ? "punish" : "";
}

async function sendSignal() {
  await act(async () => {
    const value = Number($("signal-value").value);
    const robot = $("signal-robot").value;
    const body = { value };
    if (robot) body.robots = [robot];
    const rec = await api("POST", sessionPath("/signals"), body);
    hook.signals.push(rec);
    const who = rec.robots.length ? rec.robots.join(", ") : "all robots";
    const paused = S.info && S.info.status !== "running";
    S.signalNote = `signal ${fmtSigned(rec.value)} to ${who} at tick ${rec.tick}` + (paused ? " — step to deliver it" : "");
    mark("controls");
  });
}

async function step(ticks) {
  await act(async () => {
    const out = await api("POST", sessionPath("/step"), { ticks });
    S.info = out.session;
    settled();
    mark("controls", "remote", "robots");
  });
}

async function run(until) {
  await act(async () => {
    const body = { until };
    // A condition that may never hold still needs an end.
    if (until === "division_of_labour") body.max_ticks = (S.frame ? S.frame.tick : 0) + 200000;
    const pace = chosenPace();
    if (pace != null) body.pace = pace;
    S.info = await api("POST", sessionPath("/run"), body);
    mark("controls");
  });
}

async function simple(path) {
  await act(async () => {
    S.info = await api("POST", sessionPath(path));
    if (path === "/reset") {
      S.trail = {};
      S.prevTrail = {};
      S.signalNote = "";
      resync();
    }
    mark("controls");
  });
}

function wireControls() {
  $("create-form").addEventListener("submit", createSession);
  $("preset").addEventListener("change", presetChanged);
  for (const n of [1, 10, 100]) $("step-" + n).addEventListener("click", () => step(n));
  $("run-rewards-btn").addEventListener("click", () => run({ rewards: Math.max(1, Math.floor(Number($("run-rewards").value) || 1)) }));
  $("run-dol-btn").addEventListener("click", () => run("division_of_labour"));
  $("pause").addEventListener("click", () => simple("/pause"));
  $("reset").addEventListener("click", () => simple("/reset"));
  $("signal-value").addEventListener("input", signalChanged);
  $("signal-send").addEventListener("click", sendSignal);
  $("insp-robot").addEventListener("change", () => {
    S.insp.robot = $("insp-robot").value;
    S.insp.list = null;
    fetchInspector();
  });
  $("insp-neuron").addEventListener("change", () => {
    S.insp.neuron = $("insp-neuron").value;
    fetchInspector();
  });
  window.addEventListener("resize", () => mark("all"));
  $("bias-window").addEventListener("change", () => mark("bias"));
  $("bias-zoom").addEventListener("change", () => mark("bias"));
  signalChanged();
}

// ---------------------------------------------------------------------------------------------
// Drawing: one loop, from the latest state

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

function drawConn() {
  const el = $("conn");
  let text;
  let cls;
  if (S.serverUp === false) {
    text = "server unreachable — retrying";
    cls = "conn-down";
  } else if (S.sel && S.stream === "open") {
    text = `live: ${S.sel}`;
    cls = "conn-ok";
  } else if (S.sel) {
    text = "reconnecting…";
    cls = "conn-wait";
  } else {
    text = S.serverUp ? "connected" : "connecting…";
    cls = S.serverUp ? "conn-ok" : "conn-wait";
  }
  el.textContent = text;
  el.className = "conn " + cls;
  el.dataset.state = S.serverUp === false ? "down" : S.sel && S.stream !== "open" ? "reconnecting" : "up";
}

function drawSessions() {
  // Rows are kept and updated in place, so a focused row keeps its focus while the session runs.
  const ul = $("sessions");
  const rows = new Map([...ul.children].map((li) => [li.dataset.id, li]));
  for (const [id, li] of rows) if (!S.sessions.some((s) => s.id === id)) li.remove();
  S.sessions.forEach((s0, i) => {
    const s = s0.id === S.sel && S.info ? S.info : s0;
    let li = rows.get(s.id);
    if (!li) {
      li = document.createElement("li");
      li.dataset.id = s.id;
      li.innerHTML = `<button class="sid" type="button"><span class="sid-name"></span> <span class="badge"></span></button>` +
        `<button class="del" type="button" aria-label="Delete session ${esc(s.id)}" title="Delete ${esc(s.id)}">✕</button>` +
        `<span class="meta"></span>`;
      li.addEventListener("click", () => select(s.id));
      li.querySelector(".del").addEventListener("click", (e) => {
        e.stopPropagation();
        deleteSession(s.id);
      });
    }
    if (ul.children[i] !== li) ul.insertBefore(li, ul.children[i] || null);
    const selected = s.id === S.sel;
    li.className = selected ? "selected" : "";
    li.querySelector(".sid").setAttribute("aria-pressed", String(selected));
    li.querySelector(".sid-name").textContent = s.id;
    const badge = li.querySelector(".badge");
    badge.textContent = s.status;
    badge.className = "badge " + s.status;
    li.querySelector(".meta").textContent = `${s.preset} · seed ${s.seed} · tick ${s.tick} · rewards ${s.rewards}`;
  });
  $("no-sessions").style.display = S.sessions.length ? "none" : "";
  $("no-sessions").textContent = S.gone || "No session yet: create one above.";
  if (S.gone) $("no-sessions").style.display = "";
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
}

function drawControls() {
  const info = S.info;
  const status = info ? info.status : null;
  $("session-title").textContent = info ? `${info.id} · ${info.preset} · seed ${info.seed}` : "no session selected";
  const badge = $("session-status");
  badge.textContent = status || "";
  badge.className = "badge " + (status || "");
  badge.style.display = status ? "" : "none";
  $("session-reason").textContent = info ? info.reason + (info.error ? ": " + info.error : "") : "";
  // A control is enabled only when the server would act on it (no 409 on a click).
  const job = !!info && (status === "running" || (status === "waiting_for_brains" && info.until != null));
  const idle = !!info && !job && status !== "failed";
  for (const id of ["step-1", "step-10", "step-100", "run-dol-btn"]) $(id).disabled = !idle;
  const want = Math.floor(Number($("run-rewards").value) || 0);
  $("run-rewards-btn").disabled = !idle || want <= (info ? info.rewards : 0);
  $("run-rewards-btn").title = idle && want <= (info ? info.rewards : 0) ? `already at ${info.rewards} rewards: ask for more` : "Run until this total of rewards";
  $("run-dol-btn").disabled = !idle || !!(info && info.division_of_labour);
  $("pause").disabled = !job;
  $("reset").disabled = !info || job;
  drawPace(info);
  $("signal-send").disabled = !info || status === "failed";
  const f = S.frame;
  $("tick").textContent = f ? f.tick : info ? info.tick : "–";
  $("rewards").textContent = f ? f.rewards : info ? info.rewards : "–";
  const active = f ? f.world.active_colour : null;
  $("active-colour").innerHTML = active ? chip(active) : "–";
  $("signals").textContent = info ? info.signals : "–";
  $("dol").textContent = info ? (info.division_of_labour ? "yes" : "not yet") : "–";
  $("signal-note").textContent = S.signalNote;
  document.body.dataset.status = status || "none";
}

// A colour's name on its colour, in dark or white ink, whichever reads better (>= 4.5:1).
function chip(colour) {
  const bg = Plots.colour(colour);
  return `<span class="chip" style="background:${bg};color:${inkOn(bg)}">${esc(colour)}</span>`;
}

function inkOn(hex) {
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

function describe(e) {
  switch (e.type) {
    case "target_reached":
      return `${e.robot} reached ${e.colour} (#${e.chain_index + 1})`;
    case "target_activated":
      return `${e.colour} active`;
    case "reward":
      return `REWARD ${e.index} — cycle of ${e.cycle_ticks} steps`;
    case "signal":
      return `signal ${fmtSigned(e.value)} → ${e.robots.length ? e.robots.join(", ") : "all"}`;
    case "brain_attached":
      return `${e.robot}: remote brain attached`;
    case "brain_detached":
      return `${e.robot}: remote brain detached`;
    case "bias_crossed":
      return `${e.robot}·${e.colour} bias ${e.below ? "≤" : ">"} I_ina (${e.bias.toFixed(1)})`;
    default:
      return e.type;
  }
}

function drawEvents() {
  const lines = [];
  for (let i = S.events.length - 1; i >= 0 && lines.length < 120; i--) {
    const e = S.events[i];
    if (e.type === "target_activated") continue;
    lines.push(`${String(e.tick).padStart(6)}  ${describe(e)}`);
  }
  $("events").textContent = lines.join("\n") || "—";
}

// Colours reached since the last reward, per robot: the modules a signal would change now.
function eligibility() {
  const out = {};
  for (let i = S.events.length - 1; i >= 0; i--) {
    const e = S.events[i];
    if (e.type === "reward") break;
    if (e.type === "target_reached") {
      const set = (out[e.robot] = out[e.robot] || []);
      if (!set.includes(e.colour)) set.push(e.colour);
    }
  }
  return out;
}

// --- the arena ---

function drawArena() {
  const canvas = $("arena");
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.arena++;
  const cfg = S.config;
  if (!cfg) {
    Plots.message(ctx, w, h, S.sel ? "loading…" : "create or select a session");
    hook.robotsPx = [];
    return;
  }
  const W = cfg.arena.width;
  const H = cfg.arena.height;
  const wall = cfg.arena.wall_thickness;
  const margin = 14;
  const s = Math.min((w - 2 * margin) / (W + 2 * wall), (h - 2 * margin - 14) / (H + 2 * wall));
  const ox = (w - W * s) / 2;
  const oy = margin + wall * s;
  const P = (x, y) => [ox + x * s, oy + (H - y) * s];

  // walls, then the floor with a 0.5 m grid
  ctx.fillStyle = "#4a5263";
  ctx.fillRect(ox - wall * s, oy - wall * s, (W + 2 * wall) * s, (H + 2 * wall) * s);
  ctx.fillStyle = "#fbfbfc";
  ctx.fillRect(ox, oy, W * s, H * s);
  ctx.strokeStyle = "#eceef2";
  ctx.lineWidth = 1;
  for (let x = 0.5; x < W; x += 0.5) {
    ctx.beginPath();
    ctx.moveTo(P(x, 0)[0], P(x, 0)[1]);
    ctx.lineTo(P(x, H)[0], P(x, H)[1]);
    ctx.stroke();
  }
  for (let y = 0.5; y < H; y += 0.5) {
    ctx.beginPath();
    ctx.moveTo(P(0, y)[0], P(0, y)[1]);
    ctx.lineTo(P(W, y)[0], P(W, y)[1]);
    ctx.stroke();
  }

  // obstacles
  ctx.fillStyle = "#7b8394";
  for (const o of cfg.obstacles || []) {
    const [cx, cy] = P(o.x, o.y);
    ctx.save();
    ctx.translate(cx, cy);
    ctx.rotate(-(o.angle || 0));
    ctx.fillRect((-o.width / 2) * s, (-o.height / 2) * s, o.width * s, o.height * s);
    ctx.restore();
  }

  // targets: colour, chain order, the active one highlighted
  const f = S.frame;
  const targets = f
    ? f.world.targets
    : cfg.targets.map((t) => ({ ...t, active: false, chain_index: cfg.chain.indexOf(t.colour) }));
  for (const t of targets) {
    const [cx, cy] = P(t.x, t.y);
    const r = t.radius * s;
    const col = Plots.colour(t.colour);
    ctx.save();
    if (t.active) {
      ctx.beginPath();
      ctx.arc(cx, cy, r + 7, 0, Math.PI * 2);
      ctx.fillStyle = col;
      ctx.globalAlpha = 0.18;
      ctx.fill();
      ctx.globalAlpha = 1;
    }
    ctx.beginPath();
    ctx.arc(cx, cy, r, 0, Math.PI * 2);
    ctx.fillStyle = col;
    ctx.globalAlpha = t.active ? 0.95 : 0.35;
    ctx.fill();
    ctx.globalAlpha = 1;
    ctx.lineWidth = t.active ? 3 : 1.5;
    ctx.strokeStyle = col;
    ctx.stroke();
    ctx.fillStyle = t.active ? "#fff" : "#1d2330";
    ctx.font = `bold ${Math.max(11, Math.round(r * 0.8))}px system-ui, sans-serif`;
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText(String(t.chain_index + 1), cx, cy + 1);
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#3a4255";
    ctx.fillText(t.colour + (t.active ? " (active)" : ""), cx, cy + r + 11);
    ctx.restore();
  }

  const robotIndex = (id) => Math.max(0, cfg.robots.findIndex((r) => r.id === id));
  // trails of the current cycle (Fig. 9), and faintly the cycle before
  const trails = Object.entries(S.prevTrail).map(([id, pts]) => [id, pts, true]);
  for (const [id, pts] of Object.entries(S.trail)) trails.push([id, pts, false]);
  for (const [id, pts, old] of trails) {
    if (pts.length < 2) continue;
    ctx.save();
    ctx.strokeStyle = ROBOT_COLOURS[robotIndex(id) % ROBOT_COLOURS.length];
    ctx.globalAlpha = old ? 0.16 : 0.6;
    ctx.lineWidth = old ? 1.5 : 2.2;
    ctx.lineJoin = "round";
    ctx.setLineDash(Plots.dash(robotIndex(id)));
    ctx.beginPath();
    pts.forEach(([x, y], i) => {
      const [px, py] = P(x, y);
      if (i) ctx.lineTo(px, py);
      else ctx.moveTo(px, py);
    });
    ctx.stroke();
    ctx.restore();
  }

  // robots: body to scale, heading, id; remote brains ringed
  const poses = f ? f.world.robots : cfg.robots.map((r) => ({ id: r.id, x: r.x, y: r.y, heading: r.heading }));
  const rad = cfg.body.radius * s;
  hook.robotsPx = [];
  for (const p of poses) {
    const [cx, cy] = P(p.x, p.y);
    const col = ROBOT_COLOURS[robotIndex(p.id) % ROBOT_COLOURS.length];
    const remote = brainHost(p.id) === "remote";
    ctx.save();
    if (remote) {
      ctx.beginPath();
      ctx.setLineDash([4, 3]);
      ctx.arc(cx, cy, rad + 5, 0, Math.PI * 2);
      ctx.strokeStyle = "#c53030";
      ctx.lineWidth = 1.5;
      ctx.stroke();
      ctx.setLineDash([]);
    }
    ctx.beginPath();
    ctx.arc(cx, cy, rad, 0, Math.PI * 2);
    ctx.fillStyle = "#ffffff";
    ctx.globalAlpha = 0.92;
    ctx.fill();
    ctx.globalAlpha = 1;
    ctx.lineWidth = 2.5;
    ctx.strokeStyle = col;
    ctx.stroke();
    const hx = cx + Math.cos(p.heading) * rad;
    const hy = cy - Math.sin(p.heading) * rad;
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(hx, hy);
    ctx.lineWidth = 3;
    ctx.stroke();
    ctx.fillStyle = col;
    ctx.font = "bold 12px system-ui, sans-serif";
    ctx.textAlign = "center";
    // Above the robot, or below it when that would cover the wall.
    const above = cy - rad - 16 > oy;
    ctx.textBaseline = above ? "bottom" : "top";
    ctx.fillText(p.id + (remote ? " · remote" : ""), cx, above ? cy - rad - 3 : cy + rad + 3);
    ctx.restore();
    hook.robotsPx.push({ id: p.id, x: Math.round(cx * 10) / 10, y: Math.round(cy * 10) / 10, heading: p.heading });
  }

  // scale bar and tick
  ctx.save();
  const [bx, by] = [ox, oy + H * s + wall * s + 14];
  ctx.strokeStyle = "#3a4255";
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(bx, by);
  ctx.lineTo(bx + s, by);
  ctx.stroke();
  ctx.fillStyle = "#3a4255";
  ctx.font = "11px system-ui, sans-serif";
  ctx.textBaseline = "middle";
  ctx.fillText(`1 m   ·   arena ${W} m × ${H} m`, bx + s + 8, by);
  ctx.textAlign = "right";
  if (f) ctx.fillText(`tick ${f.tick} · rewards ${f.rewards}`, ox + W * s, by);
  ctx.restore();
  canvas.dataset.robots = JSON.stringify(hook.robotsPx);
}

// Fig. 9a/9b: the paths of the first completed cycle and of the last one, side by side.
function drawCycleTrails() {
  const cfg = S.config;
  const done = S.history ? S.history.cycle_lengths.length : 0;
  const views = [
    ["trail-first", S.firstCycleDone ? S.firstTrail : null, "first cycle"],
    ["trail-last", done >= 2 ? S.prevTrail : null, `last completed cycle (${done})`],
  ];
  hook.cycleTrails = {};
  for (const [id, trail, name] of views) {
    const canvas = $(id);
    const { ctx, w, h } = Plots.setup(canvas);
    const pts = trail ? Object.values(trail).reduce((n, t) => n + t.length, 0) : 0;
    hook.cycleTrails[id] = pts;
    if (!cfg || !trail || !pts) {
      Plots.message(ctx, w, h, !cfg ? "no session" : S.frame && S.frame.tick > EXACT_TRAIL_MAX_TICKS ? "long session: see trajectories.svg" : `no ${name} yet`);
      continue;
    }
    const W = cfg.arena.width;
    const H = cfg.arena.height;
    const sc = Math.min((w - 16) / W, (h - 24) / H);
    const ox = (w - W * sc) / 2;
    const oy = 18;
    const P = (x, y) => [ox + x * sc, oy + (H - y) * sc];
    ctx.fillStyle = "#fbfbfc";
    ctx.strokeStyle = "#4a5263";
    ctx.lineWidth = 2;
    ctx.fillRect(ox, oy, W * sc, H * sc);
    ctx.strokeRect(ox, oy, W * sc, H * sc);
    for (const t of cfg.targets) {
      const [cx, cy] = P(t.x, t.y);
      ctx.beginPath();
      ctx.arc(cx, cy, t.radius * sc, 0, Math.PI * 2);
      ctx.fillStyle = Plots.colour(t.colour);
      ctx.globalAlpha = 0.35;
      ctx.fill();
      ctx.globalAlpha = 1;
    }
    Object.entries(trail).forEach(([rid, line]) => {
      const ri = Math.max(0, cfg.robots.findIndex((r) => r.id === rid));
      ctx.strokeStyle = ROBOT_COLOURS[ri % ROBOT_COLOURS.length];
      ctx.setLineDash(Plots.dash(ri));
      ctx.lineWidth = 1.6;
      ctx.beginPath();
      line.forEach(([x, y], i) => {
        const [px, py] = P(x, y);
        if (i) ctx.lineTo(px, py);
        else ctx.moveTo(px, py);
      });
      ctx.stroke();
      ctx.setLineDash([]);
    });
    ctx.fillStyle = "#1d2330";
    ctx.font = "600 11px system-ui, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    ctx.fillText(name, ox, 3);
  }
  const lengths = S.history ? S.history.cycle_lengths : [];
  $("cycletrails-summary").textContent = done >= 2
    ? `Paths of the first cycle (${lengths[0]} robot steps) and of the last completed one (${lengths[done - 1]} robot steps).`
    : "Fewer than two cycles completed.";
}

function brainHost(robot) {
  return (S.config && S.config.brains && S.config.brains[robot]) || "local";
}

// --- plots ---

function robotsAndColours() {
  if (!S.config) return [[], []];
  return [S.config.robots.map((r) => r.id), S.config.chain.slice()];
}

// The rewards of the bias figure's window: all of them, or the last N (`#bias-window`).
function biasWindow(rows) {
  const n = Number($("bias-window").value);
  return n > 0 && rows.length > n ? rows.slice(rows.length - n) : rows;
}

// Fig. 5a/5b: one panel per robot, one line per colour, with I_ina and the whole bias range
// (bias_min .. bias_max, with a margin so that lines on the bounds stay visible), or zoomed to the
// window's data.
function drawBias() {
  const canvas = $("plot-bias");
  const cfg = S.config;
  const [robots, colours] = robotsAndColours();
  const panelH = robots.length > 2 ? 150 : 170;
  canvas.style.height = Math.max(250, robots.length * panelH) + "px";
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.bias++;
  if (!cfg) {
    Plots.message(ctx, w, h, "no session");
    $("bias-summary").textContent = "No session.";
    return;
  }
  const b = cfg.brain;
  const all = S.history ? S.history.rewards : [];
  const rows = biasWindow(all);
  const lastIndex = all.length ? all[all.length - 1].index : 0;
  const firstIndex = rows.length < all.length ? rows[0].index : 0;
  const xMax = Math.max(firstIndex + 10, lastIndex + 1);
  let lo = b.bias_min;
  let hi = b.bias_max;
  if ($("bias-zoom").checked && rows.length) {
    lo = Infinity;
    hi = -Infinity;
    for (const row of rows) for (const r of robots) for (const c of colours) {
      const v = row.bias[r][c];
      lo = Math.min(lo, v);
      hi = Math.max(hi, v);
    }
    lo = Math.min(lo, b.i_ina);
    hi = Math.max(hi, b.i_ina);
  }
  const margin = Math.max(0.5, (hi - lo) * 0.06);
  const y = [lo - margin, hi + margin];
  const ph = h / robots.length;

  const series = {};
  const now = {};
  let points = 0;
  const nowX = lastIndex + 0.4;
  const summary = [];
  robots.forEach((r, ri) => {
    ctx.save();
    ctx.translate(0, ri * ph);
    const m = Plots.frame(ctx, w, ph, {
      x: [firstIndex, xMax],
      y,
      xLabel: ri === robots.length - 1 ? "reward" : "",
      yLabel: `${r} bias`,
      xInteger: true,
      pad: { t: 16 },
    });
    ctx.fillStyle = "#1d2330";
    ctx.font = "600 11px system-ui, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    ctx.fillText(r, m.pad.l + 4, 2);
    // the inactivation current
    ctx.strokeStyle = "#1d2330";
    ctx.setLineDash([6, 4]);
    ctx.lineWidth = 1.2;
    ctx.beginPath();
    ctx.moveTo(m.X(firstIndex), m.Y(b.i_ina));
    ctx.lineTo(m.X(xMax), m.Y(b.i_ina));
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillText(`I_ina = ${b.i_ina}`, m.X(firstIndex) + 4, m.Y(b.i_ina) + 3);
    series[r] = {};
    now[r] = {};
    const above = [];
    for (const c of colours) {
      const start = rows.length < all.length ? [] : [[0, b.bias_init]];
      const pts = start.concat(rows.map((row) => [row.index, row.bias[r][c]]));
      series[r][c] = rows.map((row) => row.bias[r][c]);
      points += rows.length;
      Plots.line(ctx, m, pts, { colour: Plots.colour(c), width: 1.7, dots: rows.length < 60 ? 2.2 : 0 });
      // The live value: where the next reward starts from, moved by signals in between.
      const live = S.frame && S.frame.bias[r] ? S.frame.bias[r][c] : null;
      if (live != null) {
        now[r][c] = live;
        if (live > b.i_ina) above.push(`${c} ${live.toFixed(1)}`);
        const last = pts[pts.length - 1];
        if (last) {
          ctx.strokeStyle = Plots.colour(c);
          ctx.globalAlpha = 0.7;
          ctx.setLineDash([2, 2]);
          ctx.beginPath();
          ctx.moveTo(m.X(last[0]), m.Y(last[1]));
          ctx.lineTo(m.X(nowX), m.Y(live));
          ctx.stroke();
          ctx.setLineDash([]);
          ctx.globalAlpha = 1;
        }
        ctx.lineWidth = 1.6;
        ctx.strokeStyle = Plots.colour(c);
        ctx.beginPath();
        ctx.arc(m.X(nowX), m.Y(live), 3.2, 0, Math.PI * 2);
        ctx.fillStyle = "#fff";
        ctx.fill();
        ctx.stroke();
      }
    }
    summary.push(`${r}: ${above.length ? "above I_ina: " + above.join(", ") : "no module above I_ina"}.`);
    ctx.restore();
  });
  hook.bias = { rewards: rows.map((r) => r.index), points, series, now, range: y };
  canvas.dataset.rewards = String(rows.length);
  canvas.dataset.points = String(points);
  $("bias-summary").textContent =
    `Bias of each robot's modules after ${all.length} rewards` +
    (rows.length < all.length ? ` (showing rewards ${firstIndex} to ${lastIndex})` : "") +
    `; I_ina is ${b.i_ina}, biases range from ${b.bias_min} to ${b.bias_max}. ` +
    summary.join(" ");

  // legend: colours by hue, robots by dash
  const lg = $("legend-bias");
  const key = robots.join(",") + "|" + colours.join(",");
  if (lg.dataset.key !== key) {
    lg.dataset.key = key;
    lg.innerHTML =
      colours.map((c) => `<span><span class="sw" style="border-color:${Plots.colour(c)}"></span>${esc(c)}</span>`).join("") +
      `<span>○ now (with signals since the last reward)</span>`;
  }
}

function drawTargets() {
  const canvas = $("plot-targets");
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.targets++;
  const hist = S.history;
  if (!S.config || !hist) {
    Plots.message(ctx, w, h, S.config ? "loading…" : "no session");
    return;
  }
  const [robots, colours] = robotsAndColours();
  const nowTick = Math.max(1, S.frame ? S.frame.tick : 0, hist.reaches.length ? hist.reaches[hist.reaches.length - 1].tick : 0);
  const counts = {};
  const series = {};
  for (const r of robots) {
    counts[r] = {};
    series[r] = {};
    for (const c of colours) {
      counts[r][c] = 0;
      series[r][c] = [[0, 0]];
    }
  }
  for (const x of hist.reaches) {
    if (!series[x.robot] || !series[x.robot][x.colour]) continue;
    const s = series[x.robot][x.colour];
    const n = counts[x.robot][x.colour];
    s.push([x.tick, n], [x.tick, n + 1]);
    counts[x.robot][x.colour] = n + 1;
  }
  let yMax = 4;
  for (const r of robots) for (const c of colours) yMax = Math.max(yMax, counts[r][c]);
  const cols = Math.min(robots.length, 3);
  const rowsN = Math.ceil(robots.length / cols);
  const pw = w / cols;
  const ph = h / rowsN;
  robots.forEach((r, i) => {
    const px = (i % cols) * pw;
    const py = Math.floor(i / cols) * ph;
    ctx.save();
    ctx.translate(px, py);
    const m = Plots.frame(ctx, pw, ph, {
      x: [0, nowTick],
      y: [0, yMax],
      xLabel: i === robots.length - 1 ? "robot steps" : "",
      yInteger: true,
      pad: { l: 34, t: 16 },
    });
    for (const c of colours) {
      const pts = series[r][c].concat([[nowTick, counts[r][c]]]);
      Plots.line(ctx, m, pts, { colour: Plots.colour(c), width: 1.8 });
    }
    ctx.fillStyle = ROBOT_COLOURS[i % ROBOT_COLOURS.length];
    ctx.font = "bold 12px system-ui, sans-serif";
    ctx.textBaseline = "top";
    ctx.fillText(r, m.pad.l + 6, 2);
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#687083";
    ctx.fillText(colours.map((c) => `${c[0]}${counts[r][c]}`).join(" "), m.pad.l + 30, 3);
    ctx.restore();
  });
  hook.targets = counts;
  $("targets-summary").textContent = Object.keys(counts).length
    ? "Targets reached so far: " +
      Object.entries(counts).map(([r, cs]) => `${r}: ` + Object.entries(cs).map(([c, n]) => `${c} ${n}`).join(", ")).join("; ") + "."
    : "No target reached yet.";
}

function drawCycles() {
  const canvas = $("plot-cycles");
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.cycles++;
  const lengths = S.history ? S.history.cycle_lengths : [];
  hook.cycles = lengths.slice();
  if (!lengths.length) {
    $("cycle-note").textContent = "";
    $("cycles-summary").textContent = "No cycle completed yet.";
    Plots.message(ctx, w, h, S.config ? "no cycle completed yet" : "no session");
    return;
  }
  const n = lengths.length;
  const yMax = Math.max(...lengths) * 1.1;
  const m = Plots.frame(ctx, w, h, { x: [0.5, Math.max(10, n) + 0.5], y: [0, yMax], xLabel: "cycle", yLabel: "steps", xInteger: true });
  const bw = Math.max(1, (m.X(1) - m.X(0)) * 0.7);
  ctx.fillStyle = "#9fb4e6";
  lengths.forEach((v, i) => {
    const x = m.X(i + 1);
    ctx.fillRect(x - bw / 2, m.Y(v), bw, m.Y(0) - m.Y(v));
  });
  // running mean over 5 cycles: early against late is the paper's performance claim
  const k = 5;
  const mean = lengths.map((_, i) => {
    const a = lengths.slice(Math.max(0, i - k + 1), i + 1);
    return [i + 1, a.reduce((s, v) => s + v, 0) / a.length];
  });
  Plots.line(ctx, m, mean, { colour: "#1d2330", width: 2 });
  const avg = (a) => (a.reduce((s, v) => s + v, 0) / a.length).toFixed(1);
  const q = Math.max(1, Math.min(10, Math.floor(n / 2)));
  $("cycle-note").textContent =
    n >= 2 ? `· line: mean of 5 · first ${q}: ${avg(lengths.slice(0, q))} · last ${q}: ${avg(lengths.slice(-q))}` : "";
  $("cycles-summary").textContent =
    `${n} cycles completed, from ${Math.min(...lengths)} to ${Math.max(...lengths)} robot steps` +
    (n >= 2 ? `; the first ${q} take ${avg(lengths.slice(0, q))} on average, the last ${q} ${avg(lengths.slice(-q))}.` : ".");
}

function drawRobots() {
  const [robots, colours] = robotsAndColours();
  const head = $("robots-head");
  const iina = S.config ? S.config.brain.i_ina : 14;
  head.innerHTML =
    "<th>robot</th><th>brain</th><th>attach</th><th>x, y (m)</th><th>heading</th><th>wheels L / R</th>" +
    colours.map((c) => `<th>bias ${chip(c)}</th>`).join("") +
    "<th>above I<sub>ina</sub></th><th>eligible</th><th>reached</th>";
  const body = $("robots-body");
  const elig = eligibility();
  hook.eligible = elig;
  const f = S.frame;
  body.innerHTML = robots
    .map((r) => {
      const p = f ? f.world.robots.find((x) => x.id === r) : null;
      const bias = f && f.bias[r] ? f.bias[r] : {};
      const active = f && f.active_colours[r] ? f.active_colours[r] : [];
      const host = brainHost(r);
      const reached = S.history && S.history.targets_reached[r] ? colours.map((c) => S.history.targets_reached[r][c] || 0).join(" / ") : "–";
      return (
        `<tr data-robot="${r}"><td><b>${r}</b></td><td>${host}</td>` +
        `<td>${attachState(r, host)}</td>` +
        `<td class="num">${p ? p.x.toFixed(2) + ", " + p.y.toFixed(2) : "–"}</td>` +
        `<td class="num">${p ? ((p.heading * 180) / Math.PI).toFixed(0) + "°" : "–"}</td>` +
        `<td class="num">${p ? p.left.toFixed(2) + " / " + p.right.toFixed(2) : "–"}</td>` +
        colours
          .map((c) => {
            const v = bias[c];
            return `<td class="bias${v != null && v <= iina ? " off" : ""}" style="border-left-color:${Plots.colour(c)}">${v != null ? v.toFixed(1) : "–"}</td>`;
          })
          .join("") +
        `<td>${active.map(chip).join("") || "none"}</td>` +
        `<td>${(elig[r] || []).map(chip).join("") || "–"}</td>` +
        `<td class="num" title="targets reached per colour, in chain order">${reached}</td></tr>`
      );
    })
    .join("");
}

// Where a robot's brain stands: in-process, or a remote brain's attach state when the session
// reports one (`brains` in the session), else a marked gap.
function attachState(robot, host) {
  if (host !== "remote") return "in-process";
  const b = S.info && S.info.brains ? S.info.brains[robot] : null;
  if (!b) return `<span class="pending" title="The session reports no attach state for this brain">not reported</span>`;
  const rtt = b.rtt_p50_ms != null ? ` · rtt ${b.rtt_p50_ms.toFixed(2)} ms` : "";
  const trouble = b.timeouts || b.rejects ? ` · ${b.timeouts} timeouts, ${b.rejects} rejected` : "";
  const title = b.last_error ? ` title="${esc(b.last_error)}"` : "";
  return b.attached
    ? `<span class="attached"${title}>attached${b.attached_at_tick != null ? " at tick " + b.attached_at_tick : ""}${rtt}${trouble}</span>`
    : `<span class="detached"${title}>not attached${trouble}</span>`;
}

// --- the neuron inspector ---

const fetchInspector = throttled(async () => {
  if (!S.sel || !S.insp.robot) return;
  const id = S.sel;
  const robot = S.insp.robot;
  if (brainHost(robot) === "remote") {
    // A remote brain's neurons live in its own process: nothing to ask the server.
    S.insp.list = S.insp.one = S.insp.synapses = null;
    mark("insp");
    return;
  }
  const base = sessionPath(`/robots/${encodeURIComponent(robot)}`);
  const [list, synapses] = await Promise.all([api("GET", base + "/neurons"), api("GET", base + "/synapses")]);
  if (S.sel !== id || S.insp.robot !== robot) return;
  const names = list.neurons.map((n) => n.name);
  if (!names.includes(S.insp.neuron)) S.insp.neuron = names.includes("MLN") ? "MLN" : names[0];
  const fresh = !S.insp.list || S.insp.list.neurons.length !== list.neurons.length;
  S.insp.list = list;
  S.insp.synapses = synapses;
  if (fresh) fillNeuronSelect();
  S.insp.one = await api("GET", `${base}/neurons/${encodeURIComponent(S.insp.neuron)}`);
  mark("insp");
}, INSPECT_MIN_MS);

function fillNeuronSelect() {
  const sel = $("insp-neuron");
  const groups = new Map();
  for (const n of S.insp.list.neurons) {
    const g = n.module ? `module ${n.module}` : n.role;
    if (!groups.has(g)) groups.set(g, []);
    groups.get(g).push(n);
  }
  sel.innerHTML = [...groups]
    .map(([g, ns]) => `<optgroup label="${esc(g)}">` + ns.map((n) => `<option value="${esc(n.name)}">${esc(n.name)} (${n.role})</option>`).join("") + "</optgroup>")
    .join("");
  sel.value = S.insp.neuron;
}

function drawInspector() {
  const one = S.insp.one;
  const list = S.insp.list;
  const window_ms = S.config ? S.config.brain.window_ms : 300;
  const remoteBrain = !!S.insp.robot && brainHost(S.insp.robot) === "remote";
  // facts
  $("insp-facts").innerHTML = remoteBrain
    ? `<span>${esc(S.insp.robot)}'s brain is remote: its neurons are in the brain's own process</span>`
    : one
    ? `<span>tick <b>${list && list.tick != null ? list.tick : "–"}</b></span><span>v <b>${one.v.toFixed(1)} mV</b></span><span>u <b>${one.u.toFixed(2)}</b></span>` +
      `<span>bias <b>${one.bias.toFixed(2)}</b></span><span>input <b>${one.input.toFixed(2)}</b></span>` +
      `<span>spikes <b>${one.spikes_last_step}</b> last step, <b>${one.spikes_total}</b> total</span>` +
      (one.module ? `<span>module ${chip(one.module)} bias <b>${list.bias[one.module].toFixed(2)}</b></span>` : "")
    : "";
  // trace
  {
    const { ctx, w, h } = Plots.setup($("plot-trace"));
    hook.draws.trace++;
    if (!one || !one.trace || !one.trace.length) {
      Plots.message(ctx, w, h, remoteBrain ? "remote brain: no trace here" : S.sel ? "no trace yet: step the session" : "no session");
    } else {
      const dt = one.trace_dt_ms || 1;
      const lo = Math.min(-90, ...one.trace);
      const hi = Math.max(35, ...one.trace);
      const m = Plots.frame(ctx, w, h, { x: [0, one.trace.length * dt], y: [lo, hi], xLabel: "ms", yLabel: "v (mV)" });
      Plots.line(ctx, m, one.trace.map((v, i) => [i * dt, v]), { colour: one.module ? Plots.colour(one.module) : "#2f5fd0", width: 1.3 });
      ctx.fillStyle = "#c53030";
      for (const t of one.spike_times_ms || []) ctx.fillRect(m.X(t) - 0.5, m.pad.t, 1.5, 6);
    }
  }
  // raster
  {
    const canvas = $("plot-raster");
    const rows = list ? list.neurons.length : 0;
    canvas.style.height = Math.max(170, rows * 7 + 34) + "px";
    const { ctx, w, h } = Plots.setup(canvas);
    hook.draws.raster++;
    if (!list) {
      Plots.message(ctx, w, h, remoteBrain ? "remote brain: no raster here" : S.sel ? "loading…" : "no session");
    } else {
      const m = Plots.frame(ctx, w, h, { x: [0, window_ms], y: [rows, 0], xLabel: "ms", pad: { l: 74 }, noYTicks: true });
      ctx.font = "9px system-ui, sans-serif";
      ctx.textAlign = "right";
      ctx.textBaseline = "middle";
      list.neurons.forEach((n, i) => {
        const y = m.Y(i + 0.5);
        const col = n.module ? Plots.colour(n.module) : "#1d2330";
        if (n.name === S.insp.neuron) {
          ctx.fillStyle = "rgba(47,95,208,0.12)";
          ctx.fillRect(m.pad.l, m.Y(i), m.pw, m.Y(i + 1) - m.Y(i));
        }
        const first = i === 0 || (list.neurons[i - 1].module || list.neurons[i - 1].role) !== (n.module || n.role);
        if (first || n.name === S.insp.neuron) {
          ctx.fillStyle = n.name === S.insp.neuron ? "#2f5fd0" : "#687083";
          ctx.fillText(n.name === S.insp.neuron ? n.name : n.module || n.role, m.pad.l - 4, y);
        }
        ctx.fillStyle = col;
        for (const t of n.spike_times_ms || []) ctx.fillRect(m.X(t) - 0.75, y - 2.5, 1.5, 5);
      });
    }
  }
  // weights
  const syn = S.insp.synapses ? S.insp.synapses.synapses : [];
  const mine = syn.filter((s) => s.pre === S.insp.neuron || s.post === S.insp.neuron);
  $("weights").innerHTML =
    mine
      .map((s) => `<tr><td>${esc(s.pre)}</td><td>${esc(s.post)}</td><td class="num">${s.weight.toFixed(2)}</td><td class="hint">${s.plastic ? "STDP" : ""}</td></tr>`)
      .join("") || `<tr><td colspan="4" class="hint">no synapse</td></tr>`;
  if ($("insp-neuron").value !== S.insp.neuron && list) $("insp-neuron").value = S.insp.neuron;
}

// ---------------------------------------------------------------------------------------------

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
