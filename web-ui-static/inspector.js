// The neuron inspector: one robot's neurons, a neuron's trace, the spike raster, synapses.

import { $, chip, esc, hook, INSPECT_MIN_MS, mark, S } from "./state.js";
import { api, sessionPath, throttled } from "./http.js";
import { Plots } from "./plots.js";
import { brainHost } from "./arena.js";

export const fetchInspector = throttled(async () => {
  // Without the session's config the page cannot tell whether the robot's brain is remote.
  if (!S.sel || !S.insp.robot || !S.config) return;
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

export function fillNeuronSelect() {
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

export function drawInspector() {
  // A neuron's reading belongs to the robot's neuron list it was read with: when the list is
  // dropped (a reset, another robot, a remote brain), the reading goes with it.
  const list = S.insp.list;
  const one = list ? S.insp.one : null;
  const window_ms = S.config ? S.config.brain.window_ms : 300;
  const remoteBrain = !!S.insp.robot && brainHost(S.insp.robot) === "remote";
  // facts
  $("insp-facts").innerHTML = remoteBrain
    ? `<span>${esc(S.insp.robot)}'s brain is remote: its neurons are in the brain's own process</span>`
    : one
    ? `<span>tick <b>${list && list.tick != null ? list.tick : "–"}</b></span><span>v <b>${one.v.toFixed(1)} mV</b></span><span>u <b>${one.u.toFixed(2)}</b></span>` +
      `<span>bias <b>${one.bias.toFixed(2)}</b></span><span>input <b>${one.input.toFixed(2)}</b></span>` +
      `<span>spikes <b>${one.spikes_last_step}</b> last step, <b>${one.spikes_total}</b> total</span>` +
      (one.module && list.bias && list.bias[one.module] != null ? `<span>module ${chip(one.module)} bias <b>${list.bias[one.module].toFixed(2)}</b></span>` : "")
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
    const height = Math.max(170, rows * 7 + 34) + "px";
    if (canvas.style.height !== height) canvas.style.height = height;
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
