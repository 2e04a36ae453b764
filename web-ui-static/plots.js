// Small hand-drawn canvas plots: axes with nice ticks, lines, bars. No dependencies.

const Plots = (() => {
  // Target colours of the presets, in a shade that reads on white; unknown names pass through
  // to CSS, which knows most colour names.
  const PALETTE = {
    blue: "#2b6cd9",
    yellow: "#e0b000",
    red: "#d63a3a",
    violet: "#8a4fd1",
    green: "#2e9e4f",
    orange: "#ea7a1a",
    cyan: "#1aa3b8",
    magenta: "#c2308f",
  };
  // One dash pattern per robot, so that (robot, colour) lines stay apart in one plot.
  const DASHES = [[], [7, 4], [2, 3], [10, 3, 2, 3], [4, 4], [1, 2]];

  function colour(name) {
    return PALETTE[name] || name;
  }

  function dash(i) {
    return DASHES[i % DASHES.length];
  }

  // Each canvas's CSS size, kept by a ResizeObserver: reading clientWidth in a frame that has
  // changed the DOM would force the browser to lay the page out again, once per canvas.
  const sizes = new WeakMap();
  const resized = new Set();
  const observer = new ResizeObserver((entries) => {
    for (const e of entries) {
      const box = e.contentBoxSize && e.contentBoxSize[0];
      const size = box ? { w: box.inlineSize, h: box.blockSize } : { w: e.contentRect.width, h: e.contentRect.height };
      const was = sizes.get(e.target);
      sizes.set(e.target, size);
      if (was && (was.w !== size.w || was.h !== size.h)) for (const f of resized) f(e.target);
    }
  });

  // Call `f(canvas)` when a canvas drawn before changes size (app.js redraws it).
  function onResize(f) {
    resized.add(f);
  }

  function size(canvas) {
    let got = sizes.get(canvas);
    if (!got) {
      got = { w: canvas.clientWidth, h: canvas.clientHeight };
      sizes.set(canvas, got);
      observer.observe(canvas);
    }
    return got;
  }

  // Size the backing store to the element's CSS size times the device pixel ratio.
  function setup(canvas) {
    const dpr = window.devicePixelRatio || 1;
    const css = size(canvas);
    const w = Math.max(10, css.w);
    const h = Math.max(10, css.h);
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    return { ctx, w, h };
  }

  function niceStep(span, count) {
    const raw = span / Math.max(1, count);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const norm = raw / mag;
    const nice = norm < 1.5 ? 1 : norm < 3 ? 2 : norm < 7 ? 5 : 10;
    return nice * mag;
  }

  function ticks(min, max, count, integer) {
    if (!(max > min)) return [min];
    let step = niceStep(max - min, count);
    if (integer) step = Math.max(1, Math.round(step));
    const out = [];
    for (let v = Math.ceil(min / step) * step; v <= max + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return out;
  }

  function fmt(v) {
    if (Math.abs(v) >= 1000) return (v / 1000).toFixed(v % 1000 === 0 ? 0 : 1) + "k";
    return Number.isInteger(v) ? String(v) : v.toFixed(1);
  }

  // Axes in a frame; returns the data-to-pixel mapping.
  // opts: {x: [min, max], y: [min, max], xLabel, yLabel, xInteger, pad}
  function frame(ctx, w, h, opts) {
    const pad = Object.assign({ l: 40, r: 10, t: 8, b: 30 }, opts.pad || {});
    const [x0, x1] = opts.x;
    const [y0, y1] = opts.y;
    const pw = w - pad.l - pad.r;
    const ph = h - pad.t - pad.b;
    const X = (v) => pad.l + ((v - x0) / (x1 - x0 || 1)) * pw;
    const Y = (v) => pad.t + ph - ((v - y0) / (y1 - y0 || 1)) * ph;
    ctx.save();
    ctx.font = "11px system-ui, sans-serif";
    ctx.fillStyle = "#687083";
    ctx.strokeStyle = "#eceef2";
    ctx.lineWidth = 1;
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (const v of opts.noYTicks ? [] : ticks(Math.min(y0, y1), Math.max(y0, y1), Math.max(2, Math.floor(ph / 32)), opts.yInteger)) {
      ctx.beginPath();
      ctx.moveTo(pad.l, Math.round(Y(v)) + 0.5);
      ctx.lineTo(pad.l + pw, Math.round(Y(v)) + 0.5);
      ctx.stroke();
      ctx.fillText(fmt(v), pad.l - 5, Y(v));
    }
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    for (const v of ticks(x0, x1, Math.max(2, Math.floor(pw / 60)), opts.xInteger)) {
      ctx.fillText(fmt(v), X(v), pad.t + ph + 4);
    }
    ctx.strokeStyle = "#9aa1b0";
    ctx.beginPath();
    ctx.moveTo(pad.l + 0.5, pad.t);
    ctx.lineTo(pad.l + 0.5, pad.t + ph + 0.5);
    ctx.lineTo(pad.l + pw, pad.t + ph + 0.5);
    ctx.stroke();
    if (opts.xLabel) {
      ctx.textAlign = "right";
      ctx.textBaseline = "bottom";
      ctx.fillText(opts.xLabel, pad.l + pw, h - 1);
    }
    if (opts.yLabel) {
      ctx.save();
      ctx.translate(10, pad.t + ph / 2);
      ctx.rotate(-Math.PI / 2);
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(opts.yLabel, 0, 0);
      ctx.restore();
    }
    ctx.restore();
    return { X, Y, pad, pw, ph };
  }

  // Points in x order reduced to what one pixel column can show: its first, lowest, highest and
  // last point (the drawn line is the same to the pixel, and costs the width, not the data).
  function decimate(m, pts) {
    if (pts.length <= 4 * Math.max(1, m.pw)) return pts;
    const out = [];
    let col = null;
    let first, lo, hi, last;
    const flush = () => {
      const keep = [first, lo, hi, last].sort((a, b) => a.i - b.i);
      let prev = -1;
      for (const k of keep) if (k.i !== prev) (out.push(k.p), (prev = k.i));
    };
    pts.forEach((p, i) => {
      const c = Math.floor(m.X(p[0]));
      const k = { p, i };
      if (c !== col) {
        if (col !== null) flush();
        col = c;
        first = lo = hi = last = k;
        return;
      }
      if (p[1] < lo.p[1]) lo = k;
      if (p[1] > hi.p[1]) hi = k;
      last = k;
    });
    flush();
    return out;
  }

  // A polyline through points [[x, y], ...] (in x order) with optional dots.
  function line(ctx, m, pts, style) {
    if (!pts.length) return;
    if (!style.dots) pts = decimate(m, pts);
    ctx.save();
    ctx.strokeStyle = style.colour;
    ctx.fillStyle = style.colour;
    ctx.lineWidth = style.width || 1.6;
    ctx.setLineDash(style.dash || []);
    ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(m.X(x), m.Y(y)) : ctx.moveTo(m.X(x), m.Y(y))));
    ctx.stroke();
    ctx.setLineDash([]);
    if (style.dots) {
      for (const [x, y] of pts) {
        ctx.beginPath();
        ctx.arc(m.X(x), m.Y(y), style.dots, 0, Math.PI * 2);
        ctx.fill();
      }
    }
    ctx.restore();
  }

  function message(ctx, w, h, text) {
    ctx.save();
    ctx.fillStyle = "#9aa1b0";
    ctx.font = "12px system-ui, sans-serif";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText(text, w / 2, h / 2);
    ctx.restore();
  }

  return { colour, dash, setup, size, onResize, frame, line, decimate, ticks, message, fmt };
})();

export { Plots };
