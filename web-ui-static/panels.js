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

// The Rust brain from a checkout of the repository, as pasted in a shell at its root: cargo
// builds it first (once), then runs it with the arguments after `--`.
export const BRAIN_RUN = "cargo run -p swarmstep-sdk --features remote --bin swarmstep-brain --";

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
  $("brain-cmd").textContent = ep ? `${BRAIN_RUN} ${args}` : "—";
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
  // The session's own routes are named apart from the export files (the export has a
  // config.json of its own), so that every link has its own label and saves under its own name.
  const items = [
    link("/config", "session-config.json", "the session's scenario config, as GET …/config answers (JSON)"),
    link("/signals", "session-signals.json", "the session's signal log, as GET …/signals answers (JSON)"),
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

// Show an error under the editor and select its field's own line in the text (`e.field` is a
// path such as `config.robots[1].x`, found by walking the JSON text), scrolled into view.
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
  const at = e.field ? locateField(ta.value, e.field) : null;
  if (!at) return;
  const text = ta.value;
  const lineEnd = text.indexOf("\n", at.start);
  const end = lineEnd < 0 ? text.length : lineEnd;
  const line = text.slice(0, at.start).split("\n").length - 1;
  ta.focus();
  ta.setSelectionRange(at.start, end);
  const lh = parseFloat(getComputedStyle(ta).lineHeight) || 16;
  ta.scrollTop = Math.max(0, (line - 2) * lh);
  hook.configError.selected = text.slice(at.start, end);
  hook.configError.line = line;
}

// Where the field at `path` (`robots[1].x`, with or without a leading `config.`) is in the JSON
// `text`: `{start, end}` of its key (a member) or of its value (an array's element), or null.
export function locateField(text, path) {
  const segs = [];
  for (const m of path.matchAll(/([^.[\]]+)|\[(\d+)\]/g)) segs.push(m[2] !== undefined ? Number(m[2]) : m[1]);
  const found = walkJson(text, segs);
  return found || (segs[0] === "config" ? walkJson(text, segs.slice(1)) : null);
}

function walkJson(text, segs) {
  let i = 0;
  const ws = () => {
    while (i < text.length && /\s/.test(text[i])) i++;
  };
  const str = () => {
    const from = i++;
    while (i < text.length && text[i] !== '"') i += text[i] === "\\" ? 2 : 1;
    i++;
    return JSON.parse(text.slice(from, i));
  };
  // Skip one value, from i (at its first character).
  const skip = () => {
    ws();
    const c = text[i];
    if (c === '"') return void str();
    if (c === "{" || c === "[") {
      const close = c === "{" ? "}" : "]";
      i++;
      ws();
      while (i < text.length && text[i] !== close) {
        if (c === "{") {
          str();
          ws();
          i++; // :
        }
        skip();
        ws();
        if (text[i] === ",") i++;
        ws();
      }
      i++;
      return;
    }
    while (i < text.length && !/[\s,\]}]/.test(text[i])) i++;
  };
  const descend = (rest, keyStart) => {
    ws();
    if (!rest.length) {
      const start = keyStart != null ? keyStart : i;
      skip();
      return { start, end: i };
    }
    const c = text[i];
    const want = rest[0];
    if (c === "{" && typeof want === "string") {
      i++;
      for (;;) {
        ws();
        if (text[i] !== '"') return null;
        const ks = i;
        const key = str();
        ws();
        if (text[i] !== ":") return null;
        i++;
        if (key === want) return descend(rest.slice(1), ks);
        skip();
        ws();
        if (text[i] !== ",") return null;
        i++;
      }
    }
    if (c === "[" && typeof want === "number") {
      i++;
      for (let n = 0; ; n++) {
        ws();
        if (text[i] === "]") return null;
        if (n === want) return descend(rest.slice(1), null);
        skip();
        ws();
        if (text[i] !== ",") return null;
        i++;
      }
    }
    return null;
  };
  try {
    return descend(segs, null);
  } catch (_) {
    return null;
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

