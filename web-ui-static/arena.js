// The arena, top-down and to scale, and the first and last cycle's paths (Fig. 9a/9b).

import { $, EXACT_TRAIL_MAX_TICKS, hook, ROBOT_COLOURS, S } from "./state.js";
import { Plots } from "./plots.js";

// The arena's mapping from metres to canvas pixels for a canvas of w × h CSS pixels.
function arenaGeometry(cfg, w, h) {
  const W = cfg.arena.width;
  const H = cfg.arena.height;
  const wall = cfg.arena.wall_thickness;
  const margin = 14;
  // Two caption lines below the arena (scale bar and size; tick and rewards when they do not
  // fit beside it).
  const s = Math.min((w - 2 * margin) / (W + 2 * wall), (h - 2 * margin - 28) / (H + 2 * wall));
  const ox = (w - W * s) / 2;
  const oy = margin + wall * s;
  return { W, H, wall, s, ox, oy, P: (x, y) => [ox + x * s, oy + (H - y) * s] };
}

// The layer below: walls, floor, 0.5 m grid, obstacles, scale bar; drawn again only when the
// size or the config changes.
let background = { key: null };

function drawBackground(cfg, g) {
  const canvas = $("arena-bg");
  const css = Plots.size(canvas);
  const key = `${css.w}x${css.h}@${window.devicePixelRatio}`;
  if (background.key === key && background.cfg === cfg) return;
  background = { key, cfg };
  hook.draws.arenaBackground = (hook.draws.arenaBackground || 0) + 1;
  const { ctx } = Plots.setup(canvas);
  const { W, H, wall, s, ox, oy, P } = g;
  ctx.fillStyle = "#4a5263";
  ctx.fillRect(ox - wall * s, oy - wall * s, (W + 2 * wall) * s, (H + 2 * wall) * s);
  ctx.fillStyle = "#fbfbfc";
  ctx.fillRect(ox, oy, W * s, H * s);
  ctx.strokeStyle = "#eceef2";
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (let x = 0.5; x < W; x += 0.5) {
    ctx.moveTo(P(x, 0)[0], P(x, 0)[1]);
    ctx.lineTo(P(x, H)[0], P(x, H)[1]);
  }
  for (let y = 0.5; y < H; y += 0.5) {
    ctx.moveTo(P(0, y)[0], P(0, y)[1]);
    ctx.lineTo(P(W, y)[0], P(W, y)[1]);
  }
  ctx.stroke();
  ctx.fillStyle = "#7b8394";
  for (const o of cfg.obstacles || []) {
    const [cx, cy] = P(o.x, o.y);
    ctx.save();
    ctx.translate(cx, cy);
    ctx.rotate(-(o.angle || 0));
    ctx.fillRect((-o.width / 2) * s, (-o.height / 2) * s, o.width * s, o.height * s);
    ctx.restore();
  }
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
  ctx.fillText(sizeCaption(W, H), bx + s + 8, by);
}

// Each robot's place in the config (its colour and dash), by id.
let robotOrder = { cfg: null };

const sizeCaption = (W, H) => `1 m   ·   arena ${W} m × ${H} m`;

export function drawArena() {
  const canvas = $("arena");
  const { ctx, w, h } = Plots.setup(canvas);
  hook.draws.arena++;
  const cfg = S.config;
  if (!cfg) {
    Plots.setup($("arena-bg"));
    Plots.setup($("arena-trail"));
    background = { key: null };
    trailLayer = { key: null };
    Plots.message(ctx, w, h, S.sel ? "loading…" : "create or select a session");
    hook.robotsPx = [];
    return;
  }
  const g = arenaGeometry(cfg, w, h);
  drawBackground(cfg, g);
  const { W, H, wall, s, ox, oy, P } = g;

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

  if (robotOrder.cfg !== cfg) robotOrder = { cfg, index: new Map(cfg.robots.map((r, i) => [r.id, i])) };
  const robotIndex = (id) => robotOrder.index.get(id) || 0;
  drawTrails(cfg, g, robotIndex);

  // robots: body to scale, heading, id; remote brains ringed; between two frames of a slow
  // paced run, where they are in between (display only)
  const poses = f ? displayedPoses(f) : cfg.robots.map((r) => ({ id: r.id, x: r.x, y: r.y, heading: r.heading }));
  const rad = cfg.body.radius * s;
  const labels = rad >= 5 || poses.length <= 16;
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
    // Its id above it, or below it when that would cover the wall; not where robots are too
    // small for their ids to be read apart (a large swarm: the robots table names them).
    if (labels) {
      ctx.fillStyle = col;
      ctx.font = "bold 12px system-ui, sans-serif";
      ctx.textAlign = "center";
      const above = cy - rad - 16 > oy;
      ctx.textBaseline = above ? "bottom" : "top";
      ctx.fillText(p.id + (remote ? " · remote" : ""), cx, above ? cy - rad - 3 : cy + rad + 3);
    }
    ctx.restore();
    hook.robotsPx.push({ id: p.id, x: Math.round(cx * 10) / 10, y: Math.round(cy * 10) / 10, heading: p.heading });
  }

  // tick and rewards, beside the scale bar's caption (on the layer below) or under it
  if (f) {
    ctx.save();
    const by = oy + H * s + wall * s + 14;
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#3a4255";
    ctx.textBaseline = "middle";
    ctx.textAlign = "right";
    const now = `tick ${f.tick} · rewards ${f.rewards}`;
    const beside = ox + s + 8 + ctx.measureText(sizeCaption(W, H)).width + 16 <= ox + W * s - ctx.measureText(now).width;
    ctx.fillText(now, ox + W * s, beside ? by : by + 15);
    ctx.restore();
  }
  canvas.dataset.robots = JSON.stringify(hook.robotsPx);
}

// The trails' layer (between the background and the robots): the current cycle's trail is
// drawn on demand, only its new points each frame, and the whole layer again when the cycle,
// the trail's source, the size or the config changes.
let trailLayer = { key: null };

function drawTrails(cfg, g, robotIndex) {
  const canvas = $("arena-trail");
  const css = Plots.size(canvas);
  const key = `${css.w}x${css.h}@${window.devicePixelRatio}`;
  const style = (ctx, id, old) => {
    ctx.strokeStyle = ROBOT_COLOURS[robotIndex(id) % ROBOT_COLOURS.length];
    ctx.globalAlpha = old ? 0.16 : 0.6;
    ctx.lineWidth = old ? 1.5 : 2.2;
    ctx.lineJoin = "round";
    ctx.lineCap = "round";
    ctx.setLineDash(Plots.dash(robotIndex(id)));
  };
  let ctx;
  if (trailLayer.key !== key || trailLayer.cfg !== cfg || trailLayer.trail !== S.trail || trailLayer.prev !== S.prevTrail) {
    ctx = Plots.setup(canvas).ctx;
    trailLayer = { key, cfg, trail: S.trail, prev: S.prevTrail, drawn: {} };
    hook.draws.trailLayer = (hook.draws.trailLayer || 0) + 1;
    for (const [id, pts] of Object.entries(S.prevTrail)) {
      if (pts.length < 2) continue;
      ctx.save();
      style(ctx, id, true);
      ctx.beginPath();
      pts.forEach(([x, y], i) => (i ? ctx.lineTo(...g.P(x, y)) : ctx.moveTo(...g.P(x, y))));
      ctx.stroke();
      ctx.restore();
    }
  } else {
    ctx = canvas.getContext("2d");
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }
  // Each robot's new points, continuing its dash pattern where the last piece ended.
  for (const [id, pts] of Object.entries(S.trail)) {
    const done = trailLayer.drawn[id] || { n: 0, len: 0 };
    if (pts.length < 2 || pts.length <= done.n) continue;
    const from = Math.max(0, done.n - 1);
    ctx.save();
    style(ctx, id, false);
    ctx.lineDashOffset = done.len;
    ctx.beginPath();
    let len = done.len;
    let [lx, ly] = g.P(...pts[from]);
    ctx.moveTo(lx, ly);
    for (let i = from + 1; i < pts.length; i++) {
      const [px, py] = g.P(...pts[i]);
      ctx.lineTo(px, py);
      len += Math.hypot(px - lx, py - ly);
      [lx, ly] = [px, py];
    }
    ctx.stroke();
    ctx.restore();
    trailLayer.drawn[id] = { n: pts.length, len };
  }
}

// Robots' poses as drawn: the latest frame's, or, while a paced run's frames come slower than
// the display (under 1 tick per TWEEN_MIN_MS), the way from the frame before to it, so that the
// robots glide instead of jumping once a tick. The data stay per tick: only the drawing moves.
const TWEEN_MIN_MS = 60;

function displayedPoses(f) {
  const t = S.tween;
  if (!t || t.to !== f || !t.from || t.ms < TWEEN_MIN_MS) return f.world.robots;
  const a = Math.min(1, (performance.now() - t.at) / t.ms);
  if (a < 1) S.tweening = true; // app.js draws the arena again next frame
  const before = new Map(t.from.world.robots.map((r) => [r.id, r]));
  return f.world.robots.map((r) => {
    const p = before.get(r.id);
    if (!p || a >= 1) return r;
    let dh = r.heading - p.heading;
    dh = Math.atan2(Math.sin(dh), Math.cos(dh));
    return { ...r, x: p.x + (r.x - p.x) * a, y: p.y + (r.y - p.y) * a, heading: p.heading + dh * a };
  });
}

// Fig. 9a/9b: the paths of the first completed cycle and of the last one, side by side.
export function drawCycleTrails() {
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
      // Say why there is no path: no session, no such cycle yet, or one this page has not read.
      const need = id === "trail-first" ? 1 : 2;
      const why = !cfg
        ? "no session"
        : done < need
        ? `no ${name} yet`
        : S.frame && S.frame.tick > EXACT_TRAIL_MAX_TICKS
        ? "long session: see trajectories.svg"
        : `${name}: drawn when the run stops`;
      Plots.message(ctx, w, h, why);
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

export function brainHost(robot) {
  return (S.config && S.config.brains && S.config.brains[robot]) || "local";
}
