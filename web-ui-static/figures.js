// The figures and tables of a session: events, bias (Fig. 5/7), targets reached (Fig. 8), steps
// per cycle, the robots' table.

import { $, chip, esc, fmtSigned, hook, mark, ROBOT_COLOURS, S } from "./state.js";
import { Plots } from "./plots.js";
import { brainHost } from "./arena.js";

export function describe(e) {
  switch (e.type) {
    case "target_reached":
      return `${e.robot} reached ${e.colour} (#${e.chain_index + 1})`;
    case "target_activated":
      return `${e.colour} active`;
    case "reward":
      return `REWARD ${e.index} — cycle of ${e.cycle_ticks} steps`;
    case "signal":
      return `signal ${fmtSigned(e.value)} → ${e.robots.length ? e.robots.join(", ") : "all"}` + (e.effect ? `: ${effectText(e.effect)}` : "");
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

function fmtDelta(d) {
  return Math.abs(d) >= 0.05 ? fmtSigned(d) : (d > 0 ? "+" : "−") + Math.abs(d).toPrecision(2);
}

// A delivered signal's effect (`e.effect`, stream.js) in words: each bias it moved, or that no
// module was charged, and the rewards or signals delivered between the same two frames.
export function effectText(eff) {
  if (!eff.seen) return "its effect is not in the frames this page saw";
  const with_ = eff.mixed.length
    ? ` (with ${eff.mixed.map((x) => (x.type === "reward" ? `reward ${x.index}` : `another signal`)).join(", ")} in the same frames)`
    : "";
  if (!eff.changes.length) {
    return eff.mixed.length
      ? `no bias changed${with_}`
      : "no module was charged (no target seen since the last signal), so no bias changed";
  }
  const shown = eff.changes.slice(0, 6).map(([r, c, d]) => `${r}·${c} ${fmtDelta(d)}`);
  const more = eff.changes.length > 6 ? `, ${eff.changes.length - 6} more` : "";
  return `${shown.join(", ")}${more}${with_}`;
}

export function drawEvents() {
  const lines = [];
  for (let i = S.events.length - 1; i >= 0 && lines.length < 120; i--) {
    const e = S.events[i];
    if (e.type === "target_activated") continue;
    lines.push(`${String(e.tick).padStart(6)}  ${describe(e)}`);
  }
  $("events").textContent = lines.join("\n") || "—";
}

// Colours reached since the robot's last signal (a reward is one, to every robot), per robot:
// the modules a signal would change now (a signal clears the latches of the robots it reaches).
export function eligibility() {
  const out = {};
  const done = new Set();
  for (let i = S.events.length - 1; i >= 0; i--) {
    const e = S.events[i];
    if (e.type === "reward" || (e.type === "signal" && !e.robots.length)) break;
    if (e.type === "signal") for (const r of e.robots) done.add(r);
    if (e.type === "target_reached" && !done.has(e.robot)) {
      const set = (out[e.robot] = out[e.robot] || []);
      if (!set.includes(e.colour)) set.push(e.colour);
    }
  }
  return out;
}

export function robotsAndColours() {
  if (!S.config) return [[], []];
  return [S.config.robots.map((r) => r.id), S.config.chain.slice()];
}

// The rewards of the bias figure's window: all of them, or the last N (`#bias-window`).
export function biasWindow(rows) {
  const n = Number($("bias-window").value);
  return n > 0 && rows.length > n ? rows.slice(rows.length - n) : rows;
}

// A figure shows at most `size` robots' panels at once, whatever the swarm's size (its canvas
// does not grow with the robots): a menu (`selectId`, shown only when there are more robots)
// picks which ones. Returns the robots shown.
export function robotPage(selectId, robots, size) {
  const sel = $(selectId);
  const label = $(selectId + "-label");
  label.hidden = robots.length <= size;
  if (robots.length <= size) return robots;
  const key = robots.join(",");
  if (sel.dataset.key !== key) {
    const keep = sel.value;
    sel.dataset.key = key;
    const opts = [];
    for (let i = 0; i < robots.length; i += size) {
      const page = robots.slice(i, i + size);
      opts.push(`<option value="${i}">${esc(page[0])}–${esc(page[page.length - 1])}</option>`);
    }
    sel.innerHTML = opts.join("");
    if ([...sel.options].some((o) => o.value === keep)) sel.value = keep;
  }
  const from = Number(sel.value) || 0;
  return robots.slice(from, from + size);
}

export const BIAS_ROBOTS_SHOWN = 4;
export const TARGETS_ROBOTS_SHOWN = 6;

// Fig. 5a/5b: one panel per robot, one line per colour, with I_ina and the whole bias range
// (bias_min .. bias_max, with a margin so that lines on the bounds stay visible), or zoomed to the
// window's data.
export function drawBias() {
  const canvas = $("plot-bias");
  const cfg = S.config;
  const [everyRobot, colours] = robotsAndColours();
  const robots = robotPage("bias-robots", everyRobot, BIAS_ROBOTS_SHOWN);
  const panelH = robots.length > 2 ? 150 : 170;
  const height = Math.max(250, robots.length * panelH) + "px";
  if (canvas.style.height !== height) canvas.style.height = height;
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
      const v = row.bias[r] ? row.bias[r][c] : undefined;
      if (v === undefined) continue;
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
    series[r] = {};
    now[r] = {};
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
    // The I_ina label last, on white, so that no curve runs through it.
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    const label = `I_ina = ${b.i_ina}`;
    const lx = m.X(firstIndex) + 4;
    const ly = m.Y(b.i_ina) + 3;
    ctx.fillStyle = "rgba(255,255,255,0.9)";
    ctx.fillRect(lx - 2, ly - 1, ctx.measureText(label).width + 4, 13);
    ctx.fillStyle = "#1d2330";
    ctx.fillText(label, lx, ly);
    ctx.restore();
  });
  // The text summary speaks of every robot, shown or not.
  for (const r of everyRobot) {
    const live = S.frame && S.frame.bias[r] ? S.frame.bias[r] : {};
    const above = colours.filter((c) => live[c] > b.i_ina).map((c) => `${c} ${live[c].toFixed(1)}`);
    summary.push(`${r}: ${above.length ? "above I_ina: " + above.join(", ") : "no module above I_ina"}.`);
  }
  hook.bias = { rewards: rows.map((r) => r.index), points, series, now, range: y };
  canvas.dataset.rewards = String(rows.length);
  canvas.dataset.points = String(points);
  $("bias-summary").textContent =
    `Bias of each robot's modules after ${all.length} rewards` +
    (rows.length < all.length ? ` (showing rewards ${firstIndex} to ${lastIndex})` : "") +
    (robots.length < everyRobot.length ? ` (drawn: ${robots.join(", ")})` : "") +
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

export function drawTargets() {
  const canvas = $("plot-targets");
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.targets++;
  const hist = S.history;
  if (!S.config || !hist) {
    Plots.message(ctx, w, h, S.config ? "loading…" : "no session");
    return;
  }
  const [everyRobot, colours] = robotsAndColours();
  const robots = robotPage("targets-robots", everyRobot, TARGETS_ROBOTS_SHOWN);
  const nowTick = Math.max(1, S.frame ? S.frame.tick : 0, hist.reaches.length ? hist.reaches[hist.reaches.length - 1].tick : 0);
  // Totals for every robot (the summary); step lines only for the robots shown.
  const counts = {};
  const series = {};
  for (const r of everyRobot) {
    counts[r] = {};
    for (const c of colours) counts[r][c] = 0;
  }
  for (const r of robots) {
    series[r] = {};
    for (const c of colours) series[r][c] = [[0, 0]];
  }
  for (const x of hist.reaches) {
    if (!counts[x.robot] || counts[x.robot][x.colour] === undefined) continue;
    const n = counts[x.robot][x.colour];
    if (series[x.robot]) series[x.robot][x.colour].push([x.tick, n], [x.tick, n + 1]);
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
    ctx.fillStyle = ROBOT_COLOURS[everyRobot.indexOf(r) % ROBOT_COLOURS.length];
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

export function drawCycles() {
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

// The rows of the robots' table in its scrolled view (an IntersectionObserver keeps the set);
// a row coming into view has the table drawn again.
let rowsSeen = null;
let rowObserver = null;

function watchRows(body) {
  if (rowObserver) rowObserver.disconnect();
  rowsSeen = new Set();
  rowObserver = new IntersectionObserver(
    (entries) => {
      let more = false;
      for (const e of entries) {
        if (e.isIntersecting) {
          more = more || !rowsSeen.has(e.target);
          rowsSeen.add(e.target);
        } else rowsSeen.delete(e.target);
      }
      if (more) mark("robots");
    },
    { root: $("robots-wrap"), rootMargin: "200px 0px" },
  );
  for (const tr of body.rows) rowObserver.observe(tr);
}

// The robots' table, a row per robot, updated in place: a cell is written only when what it
// shows changed (a 64-robot swarm changes a few dozen cells a frame, not its thousand).
export function drawRobots() {
  const [robots, colours] = robotsAndColours();
  const head = $("robots-head");
  const iina = S.config ? S.config.brain.i_ina : 14;
  const headKey = colours.join(",");
  if (head.dataset.key !== headKey) {
    head.dataset.key = headKey;
    head.innerHTML =
      "<th>robot</th><th>brain</th><th>attach</th><th>x, y (m)</th><th>heading</th><th>wheels L / R</th>" +
      colours.map((c) => `<th>bias ${chip(c)}</th>`).join("") +
      "<th>above I<sub>ina</sub></th><th>eligible</th><th>reached</th>";
  }
  const body = $("robots-body");
  const elig = eligibility();
  hook.eligible = elig;
  const f = S.frame;
  const poses = new Map(f ? f.world.robots.map((p) => [p.id, p]) : []);
  const rowKey = robots.join(",") + "|" + headKey;
  if (body.dataset.key !== rowKey) {
    body.dataset.key = rowKey;
    body.innerHTML = robots
      .map((r) => `<tr data-robot="${esc(r)}"><td><b>${esc(r)}</b></td>` + "<td></td>".repeat(5 + colours.length + 3) + "</tr>")
      .join("");
    watchRows(body);
  }
  const set = (td, html, cls, style) => {
    if (td.__html !== html) {
      td.innerHTML = html;
      td.__html = html;
    }
    if (cls !== undefined && td.className !== cls) td.className = cls;
    if (style !== undefined && td.__style !== style) {
      td.style.borderLeftColor = style;
      td.__style = style;
    }
  };
  robots.forEach((r, i) => {
    // Rows out of the table's view wait until they scroll into it (watchRows).
    if (rowsSeen && !rowsSeen.has(body.rows[i])) return;
    const cells = body.rows[i].cells;
    const p = poses.get(r);
    const bias = f && f.bias[r] ? f.bias[r] : {};
    const active = f && f.active_colours[r] ? f.active_colours[r] : [];
    const host = brainHost(r);
    const reached = S.history && S.history.targets_reached[r] ? colours.map((c) => S.history.targets_reached[r][c] || 0).join(" / ") : "–";
    set(cells[1], host);
    set(cells[2], attachState(r, host));
    set(cells[3], p ? p.x.toFixed(2) + ", " + p.y.toFixed(2) : "–", "num");
    set(cells[4], p ? ((p.heading * 180) / Math.PI).toFixed(0) + "°" : "–", "num");
    set(cells[5], p ? p.left.toFixed(2) + " / " + p.right.toFixed(2) : "–", "num");
    colours.forEach((c, k) => {
      const v = bias[c];
      set(cells[6 + k], v != null ? v.toFixed(1) : "–", "bias" + (v != null && v <= iina ? " off" : ""), Plots.colour(c));
    });
    const n = 6 + colours.length;
    set(cells[n], active.map(chip).join("") || "none");
    set(cells[n + 1], (elig[r] || []).map(chip).join("") || "–");
    set(cells[n + 2], reached, "num");
    if (!cells[n + 2].title) cells[n + 2].title = "targets reached per colour, in chain order";
  });
}

// Where a robot's brain stands: in-process, or a remote brain's attach state when the session
// reports one (`brains` in the session), else a marked gap.
export function attachState(robot, host) {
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
