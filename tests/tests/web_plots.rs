//! The page's figures cost the pixels they have, not the data behind them: `Plots.decimate`
//! (web-ui-static/plots.js), run in Node, reduces a line of any length to at most four points
//! per pixel column — the first, lowest, highest and last of each — so the drawn line is the
//! same to the pixel.

use serde_json::Value;
use std::process::Command;

/// Run `script` (an ES module body; `Plots` is imported, the answer is `console.log`ged as
/// JSON) in Node. `None` where Node is missing.
fn node(script: &str) -> Option<Value> {
    let plots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web-ui-static/plots.js");
    let plots = plots.canonicalize().expect("web-ui-static/plots.js");
    // The module asks the browser for a ResizeObserver when it loads: a stand-in that observes
    // nothing (decimation never uses it).
    let module = format!(
        "globalThis.ResizeObserver = class {{ observe() {{}} unobserve() {{}} }};\n\
         const {{ Plots }} = await import({:?});\n{script}",
        format!("file://{}", plots.display())
    );
    let out = match Command::new("node")
        .args(["--input-type=module", "-e", &module])
        .output()
    {
        Ok(out) => out,
        Err(e) => {
            swarmstep_tests::skipped("web_plots", &format!("no node: {e}"));
            return None;
        }
    };
    assert!(
        out.status.success(),
        "node: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).expect("JSON from node"))
}

#[test]
fn the_figures_decimate_their_lines_to_the_pixels_they_have() {
    let Some(v) = node(
        "const pw = 300, n = 200000;\n\
         const m = { pw, X: (x) => (x / n) * pw };\n\
         const pts = Array.from({ length: n }, (_, i) => [i, Math.sin(i / 37) * (1 + (i % 11))]);\n\
         const out = Plots.decimate(m, pts);\n\
         const cols = new Map();\n\
         for (const [x, y] of pts) { const c = Math.floor(m.X(x)); const s = cols.get(c) || { lo: y, hi: y }; \
           s.lo = Math.min(s.lo, y); s.hi = Math.max(s.hi, y); cols.set(c, s); }\n\
         const kept = new Map();\n\
         for (const [x, y] of out) { const c = Math.floor(m.X(x)); const s = kept.get(c) || { lo: y, hi: y }; \
           s.lo = Math.min(s.lo, y); s.hi = Math.max(s.hi, y); kept.set(c, s); }\n\
         const same = [...cols].every(([c, s]) => kept.has(c) && kept.get(c).lo === s.lo && kept.get(c).hi === s.hi);\n\
         const ordered = out.every((p, i) => i === 0 || out[i - 1][0] < p[0]);\n\
         const short = Plots.decimate(m, pts.slice(0, 100)).length;\n\
         console.log(JSON.stringify({ n, pw, kept: out.length, same, ordered, short, \
           first: out[0][0] === pts[0][0], last: out[out.length - 1][0] === pts[n - 1][0] }));",
    ) else {
        return;
    };
    let pw = v["pw"].as_u64().expect("pw");
    let kept = v["kept"].as_u64().expect("kept");
    // The cost: at most four points per pixel column, whatever the data.
    assert!(kept <= 4 * pw, "{v}");
    assert!(kept >= pw, "{v}");
    // The same line to the pixel: each column's lowest and highest point, the line's ends, in
    // order; a line short enough is drawn as it is.
    assert_eq!(v["same"], true, "{v}");
    assert_eq!(v["ordered"], true, "{v}");
    assert_eq!(
        (&v["first"], &v["last"]),
        (&Value::Bool(true), &Value::Bool(true)),
        "{v}"
    );
    assert_eq!(v["short"], 100, "{v}");
}
