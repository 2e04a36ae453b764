// The list of sessions and which one is selected: polled from the server, drawn as a list,
// selected (its stream opened), deleted.

import { $, esc, mark, S } from "./state.js";
import { act, api } from "./http.js";
import { openStream } from "./stream.js";

export async function refreshSessions() {
  try {
    S.sessions = await api("GET", "v1/sessions");
    const wasDown = S.serverUp === false;
    S.serverUp = true;
    // A stream the browser gave up on (a 404 after a restart, say) is opened again here, on the
    // next poll, if its session is still on the server.
    const listed = S.sel && S.sessions.some((s) => s.id === S.sel);
    if (listed && (S.stream === "closed" || (wasDown && S.stream !== "open"))) openStream();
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
    // The signal log's length: a signal another client sends is in the stream only once it is
    // delivered, so the count comes from the list too (never from an older tick than shown).
    if (mine && mine.tick >= S.info.tick && mine.signals !== S.info.signals) {
      S.info.signals = mine.signals;
      mark("controls");
    }
  } catch (e) {
    S.serverUp = false;
  }
  mark("sessions", "conn");
}

export function deselect() {
  if (S.es) S.es.close();
  Object.assign(S, { sel: null, info: null, config: null, frame: null, history: null, es: null });
  Object.assign(S, { events: [], lastSeq: 0, trail: {}, prevTrail: {}, stream: "none", signalNote: "", recentBias: [], pendingSignals: [] });
  Object.assign(S, { firstTrail: null, firstCycleDone: false, trailFromStart: false });
  mark("all");
}

export function select(id) {
  if (S.sel === id && S.es && S.es.readyState !== EventSource.CLOSED) return;
  deselect();
  S.gone = "";
  S.sel = id;
  S.info = S.sessions.find((s) => s.id === id) || null;
  openStream();
  mark("all");
}

export async function deleteSession(id) {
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

export function drawSessions() {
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
