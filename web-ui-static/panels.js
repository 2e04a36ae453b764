// swarmstep web page, the panels around a session: the server's facts (`GET /v1/server`), the
// speed of a run (`"pace"`), the remote-brain panel (attach key, the exact brain commands with
// the server's Zenoh endpoint, per-robot attach state and counters), the downloads and the
// config editor. Shares the page's state `S` and helpers with app.js (loaded before it).

import { $, esc, hook, mark, S } from "./state.js";
import { act, api, sessionPath, withToken } from "./http.js";

// --- the server ---

export async function loadServer() {
  try {
    S.server = await api("GET", "v1/server");
  } catch (e) {
    S.server = null;
  }
  // Remote brains attach over Zenoh: without it, remote robots are not offered.
  const zenoh = !!(S.server && S.server.zenoh);
  $("remote-brains").hidden = !zenoh;
  $("no-zenoh").hidden = zenoh || !S.server;
  mark("remote");
}

// The endpoint a brain on this machine connects to: an unspecified listen address stands for
// any address of the server's machine, which is the page's host.
export function brainEndpoint() {
  const z = S.server && S.server.zenoh;
  if (!z) return null;
  return z.brain_endpoint.replace(/\/(0\.0\.0\.0|\[::\]):/, () => `/${location.hostname}:`);
}

// --- pace ---

// The pace chosen in the speed menu (null: unpaced).
export function chosenPace() {
  const v = $("pace").value;
  return v === "" ? null : Number(v);
}

export function drawPace(info) {
  const el = $("pace-now");
  if (!info || info.status !== "running" || !/^running/.test(info.reason)) {
    el.textContent = "";
    return;
  }
  el.textContent = info.pace != null ? `running at ${info.pace}× real time` : "running unpaced";
}

// A new speed applies to the run in progress at once (a step has no pace).
export async function paceChanged() {
  const info = S.info;
  if (!info || info.status !== "running" || !/^running/.test(info.reason)) return;
  await act(async () => {
    S.info = await api("PATCH", sessionPath(), { pace: chosenPace() });
    mark("controls");
  });
}

// --- remote brains ---

export function remoteRobots() {
  const cfg = S.config;
  if (!cfg || !cfg.brains) return [];
  return cfg.robots.map((r) => r.id).filter((r) => cfg.brains[r] === "remote");
}

export function drawRemote() {
  const panel = $("remote-panel");
  const robots = remoteRobots();
  const info = S.info;
  panel.hidden = !info || !robots.length;
  if (panel.hidden) return;
  const ep = brainEndpoint();
  const key = info.attach_key || "";
  const list = robots.join(",");
  $("attach-key").textContent = key;
  $("zenoh-endpoint").textContent = ep || "none: this server has no Zenoh side, remote brains cannot attach";
  const args = ep ? `--connect ${ep} --session ${info.id} --robots ${list} --key ${key}` : "";
  $("brain-cmd").textContent = ep ? `swarmstep-brain ${args}` : "—";
  $("python-cmd").textContent = ep ? `python3 client-sdk/examples/python/braitenberg.py ${args}` : "—";
  const cols = ["replies", "timeouts", "rejects", "stale", "foreign", "refused_claims", "replaced"];
  const brains = info.brains || {};
  $("remote-body").innerHTML = robots
    .map((r) => {
      const b = brains[r];
      if (!b) return `<tr data-robot="${esc(r)}"><th scope="row">${esc(r)}</th><td colspan="${cols.length + 4}">not reported</td></tr>`;
      const state = b.attached
        ? `<span class="attached">attached${b.attached_at_tick != null ? " at tick " + b.attached_at_tick : ""}</span>`
        : `<span class="detached">not attached</span>`;
      const rtt = b.rtt_p50_ms != null ? `${b.rtt_p50_ms.toFixed(2)} / ${b.rtt_p99_ms.toFixed(2)}` : "–";
      return (
        `<tr data-robot="${esc(r)}" data-attached="${b.attached}"><th scope="row">${esc(r)}</th><td>${state}</td>` +
        `<td class="mono" title="${esc(b.brain || "")}">${b.brain ? esc(b.brain.slice(0, 8)) : "–"}</td>` +
        `<td class="num">${b.epoch != null ? b.epoch : "–"}</td>` +
        cols.map((c) => `<td class="num">${b[c] != null ? b[c] : "–"}</td>`).join("") +
        `<td class="num">${rtt}</td><td>${b.last_error ? esc(b.last_error) : ""}</td></tr>`
      );
    })
    .join("");
  hook.remote = { endpoint: ep, command: $("brain-cmd").textContent, brains };
}

export async function copyText(id) {
  try {
    await navigator.clipboard.writeText($(id).textContent);
    S.signalNote = "copied";
  } catch (_) {
    // No clipboard (an insecure origin): select the text for a manual copy.
    const r = document.createRange();
    r.selectNodeContents($(id));
    const sel = window.getSelection();
    sel.removeAllRanges();
    sel.addRange(r);
  }
}

// --- downloads ---

export const TYPES = { csv: "CSV", svg: "SVG", json: "JSON" };

export async function fetchExports() {
  const id = S.sel;
  if (!id) return;
  try {
    const files = await api("GET", sessionPath("/export"));
    if (S.sel !== id) return;
    S.exports = files;
  } catch (e) {
    S.exports = null;
  }
  mark("downloads");
}

export function drawDownloads() {
  const ul = $("downloads");
  if (!S.sel) {
    ul.innerHTML = "";
    $("no-downloads").hidden = false;
    return;
  }
  $("no-downloads").hidden = true;
  const id = encodeURIComponent(S.sel);
  const link = (path, name, what) =>
    `<li><a href="${esc(withToken(`v1/sessions/${id}${path}`))}" download="${esc(S.sel + "-" + name)}" title="${esc(what)}">${esc(name)}</a> <span class="hint">${esc(what)}</span></li>`;
  const items = [
    link("/config", "config.json", "the session's scenario config (JSON)"),
    link("/signals", "signals.json", "the session's signal log (JSON)"),
  ];
  for (const f of S.exports || []) {
    const ext = f.file.split(".").pop();
    items.push(link(`/export/${encodeURIComponent(f.file)}`, f.file, `${f.contents} (${TYPES[ext] || ext})`));
  }
  ul.innerHTML = items.join("");
}

// --- the config editor ---

export async function loadPresetConfig() {
  await act(async () => {
    const config = await api("GET", `v1/presets/${encodeURIComponent($("preset").value)}`);
    $("config-text").value = JSON.stringify(config, null, 2);
    $("config-editor").open = true;
    configEditorError(null);
  });
}

// The edited config (an object), null when the editor is empty, undefined when it is not JSON
// (the editor then says where).
export function configEditorValue() {
  const text = $("config-text").value.trim();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch (e) {
    configEditorError({ field: null, message: `not JSON: ${e.message}` });
    return undefined;
  }
}

// Show an error under the editor and select its field in the text (`e.field` is a path such as
// `config.robots[0].x`: its last name is looked up).
export function configEditorError(e) {
  const out = $("config-error");
  const ta = $("config-text");
  if (!e) {
    out.textContent = "";
    ta.removeAttribute("aria-invalid");
    hook.configError = null;
    return;
  }
  $("config-editor").open = true;
  ta.setAttribute("aria-invalid", "true");
  out.textContent = e.field && !e.message.startsWith(e.field) ? `${e.field}: ${e.message}` : e.message;
  hook.configError = { field: e.field, message: e.message };
  const name = e.field ? e.field.replace(/\[\d+\]$/, "").split(/[.[\]]/).filter(Boolean).pop() : null;
  const at = name ? ta.value.indexOf(`"${name}"`) : -1;
  if (at >= 0) {
    ta.focus();
    ta.setSelectionRange(at, at + name.length + 2);
    hook.configError.selected = ta.value.slice(at, at + name.length + 2);
  }
}

export function wirePanels() {
  $("pace").addEventListener("change", paceChanged);
  $("copy-key").addEventListener("click", () => copyText("attach-key"));
  $("copy-brain").addEventListener("click", () => copyText("brain-cmd"));
  $("copy-python").addEventListener("click", () => copyText("python-cmd"));
  $("config-load").addEventListener("click", loadPresetConfig);
  $("config-clear").addEventListener("click", () => {
    $("config-text").value = "";
    configEditorError(null);
  });
  $("run-rewards").addEventListener("input", () => mark("controls"));
}

