// Creating a session, and the controls (step, run, pause, reset, signal), drawn from the
// latest state. The list of sessions and which one is selected are sessions.js's.

import { $, chip, fmtSigned, hook, mark, S } from "./state.js";
import { act, api, ApiError, sessionPath } from "./http.js";
import { resync, settled } from "./stream.js";
import { refreshSessions, select } from "./sessions.js";
import { fetchInspector } from "./inspector.js";
import { chosenPace, configEditorError, configEditorValue, drawPace } from "./panels.js";

export async function loadPresets() {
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

export function presetChanged() {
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

export async function createSession(ev) {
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

export function signalChanged() {
  const v = Number($("signal-value").value);
  $("signal-value-out").textContent = fmtSigned(v);
  const b = $("signal-send");
  b.textContent = v > 0 ? "Reward" : v < 0 ? "Punish" : "Signal 0";
  b.className = v > 0 ? "reward" : v < 0 ? "punish" : "";
}

export async function sendSignal() {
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

export async function step(ticks) {
  await act(async () => {
    const out = await api("POST", sessionPath("/step"), { ticks });
    S.info = out.session;
    settled();
    mark("controls", "remote", "robots");
  });
}

export async function run(until) {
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

export async function simple(path) {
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

export function wireControls() {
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
    S.insp.list = S.insp.one = S.insp.synapses = null;
    fetchInspector();
  });
  $("insp-neuron").addEventListener("change", () => {
    S.insp.neuron = $("insp-neuron").value;
    fetchInspector();
  });
  window.addEventListener("resize", () => mark("all"));
  $("bias-window").addEventListener("change", () => mark("bias"));
  $("bias-zoom").addEventListener("change", () => mark("bias"));
  $("bias-robots").addEventListener("change", () => mark("bias"));
  $("targets-robots").addEventListener("change", () => mark("targets"));
  signalChanged();
}

export function drawConn() {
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

// The control that started the job in progress, to come back to when it ends.
let actor = null;
const STARTERS = ["step-1", "step-10", "step-100", "run-rewards-btn", "run-dol-btn"];

// A control that acted and disabled itself (Run while running, Pause once paused) does not drop
// the keyboard focus to the page: it goes to the control that undoes it, and back.
function keepFocus(was) {
  if (!was || !was.id || !was.disabled) return;
  if (STARTERS.includes(was.id)) actor = was.id;
  const next = STARTERS.includes(was.id)
    ? ["pause", "reset"]
    : [actor, "run-rewards-btn", "step-1", "reset", "signal-send"];
  const to = next.map((id) => id && $(id)).find((e) => e && !e.disabled);
  if (to) to.focus();
}

export function drawControls() {
  const info = S.info;
  const status = info ? info.status : null;
  $("session-title").textContent = info ? `${info.id} · ${info.preset} · seed ${info.seed}` : "no session selected";
  const badge = $("session-status");
  badge.textContent = status || "";
  badge.className = "badge " + (status || "");
  badge.style.display = status ? "" : "none";
  $("session-reason").textContent = info ? info.reason + (info.error ? ": " + info.error : "") : "";
  // A control is enabled only when the server would act on it (no 409 on a click).
  const focused = document.activeElement;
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
  keepFocus(focused);
  const f = S.frame;
  $("tick").textContent = f ? f.tick : info ? info.tick : "–";
  $("rewards").textContent = f ? f.rewards : info ? info.rewards : "–";
  const active = f ? f.world.active_colour : null;
  $("active-colour").innerHTML = active ? chip(active) : "–";
  $("signals").textContent = info ? info.signals : "–";
  $("dol").textContent = info ? (info.division_of_labour ? "yes" : "not yet") : "–";
  $("signal-note").textContent = S.signalNote;
  hook.header = { tick: f ? f.tick : info ? info.tick : null, dol: $("dol").textContent };
  document.body.dataset.status = status || "none";
}
