//! What a sweep shows: the printed table, `cells.csv` and one SVG plot per metric (the cells
//! along x, the value with its 95 % interval as an error bar), plus `sweep.json`, and `emit`,
//! which prints and writes them for a sweep run whole and for one merged from its parts.
//! Rendering only: every figure comes from `sweep::CellStats`.

use super::stats::{Mean, Proportion};
use super::sweep::{CellStats, SweepReport};
use anyhow::Context;
use plotters::prelude::*;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;

/// Print a sweep's report as the table (or `--json`'s one line) and write `--out DIR`: the
/// same for a sweep run whole and for one merged from its parts.
pub fn emit(report: &SweepReport, json: bool, out: Option<&Path>) -> anyhow::Result<()> {
    if let Some(dir) = out {
        write_all(report, dir)
            .with_context(|| format!("writing the sweep to {}", dir.display()))?;
    }
    if json {
        println!("{}", serde_json::to_string(report)?);
    } else {
        print!("{}", table(report));
        if let Some(dir) = out {
            println!("table, plots and sweep.json written to {}", dir.display());
        }
    }
    Ok(())
}

/// A grid value as a person writes it (strings unquoted).
fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A cell's settings, `path=value` joined by spaces (empty for a grid of one cell).
pub fn cell_label(c: &CellStats) -> String {
    c.set
        .iter()
        .map(|(p, v)| format!("{p}={}", value_text(v)))
        .collect::<Vec<_>>()
        .join(" ")
}

fn num(x: Option<f64>) -> String {
    x.map_or_else(String::new, |x| format!("{x}"))
}

fn mean_text(m: &Mean, runs: u64) -> String {
    let Some(mean) = m.mean else {
        return "-".into();
    };
    let ci = match (m.lo, m.hi) {
        (Some(lo), Some(hi)) => format!(" [{lo:.1}, {hi:.1}]"),
        _ => String::new(),
    };
    let of = if m.n < runs {
        format!(" (n={})", m.n)
    } else {
        String::new()
    };
    format!("{mean:.1}{ci}{of}")
}

fn rate_text(p: &Proportion) -> String {
    match (p.lo, p.hi) {
        (Some(lo), Some(hi)) => format!("{}/{} [{lo:.2}, {hi:.2}]", p.count, p.n),
        _ => format!("{}/{}", p.count, p.n),
    }
}

fn phases_text(c: &CellStats) -> String {
    match (c.late_search.mean, c.late_travel.mean, c.late_avoid.mean) {
        (Some(s), Some(t), Some(a)) => format!("{s:.1}/{t:.1}/{a:.1}"),
        _ => "-".into(),
    }
}

/// The printed table: one row per cell.
pub fn table(r: &SweepReport) -> String {
    let id = &r.sweep;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}: {} cell(s) x {} seed(s) ({}..{}), {} rewards (at most {} ticks)",
        id.preset,
        r.cells.len(),
        id.seeds.len(),
        id.seeds.first().copied().unwrap_or(0),
        id.seeds.last().copied().unwrap_or(0),
        id.rewards,
        id.max_ticks
    );
    let _ = writeln!(
        out,
        "mean [95 % interval]: Wilson for the rates, percentile bootstrap for the means; (n=k): over k runs only; even split: divided with no robot holding more than one colour more than another"
    );
    let [a, b] = id.early_cycles;
    let mut header: Vec<String> = id.grid.iter().map(|a| a.path.clone()).collect();
    header.extend([
        "division of labour".to_string(),
        "even split".to_string(),
        "held from reward".to_string(),
        format!("steps/cycle {a}..{b}"),
        format!("steps/cycle last {}", id.late_cycles),
        format!("steps to {} rewards", id.rewards),
        format!("last {}: search/travel/avoid", id.late_cycles),
    ]);
    let rows: Vec<Vec<String>> = r
        .cells
        .iter()
        .map(|c| {
            let runs = c.division_of_labour.n;
            let mut row: Vec<String> = id
                .grid
                .iter()
                .map(|a| c.set.get(&a.path).map(value_text).unwrap_or_default())
                .collect();
            row.extend([
                rate_text(&c.division_of_labour),
                rate_text(&c.even_split),
                mean_text(&c.held_from, runs),
                mean_text(&c.early, runs),
                mean_text(&c.late, runs),
                mean_text(&c.steps_to_rewards, runs),
                phases_text(c),
            ]);
            row
        })
        .collect();
    let widths: Vec<usize> = (0..header.len())
        .map(|i| {
            rows.iter()
                .map(|r| r[i].chars().count())
                .chain(std::iter::once(header[i].chars().count()))
                .max()
                .unwrap_or(0)
        })
        .collect();
    for row in std::iter::once(&header).chain(&rows) {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(x, w)| format!("{x:<w$}"))
            .collect();
        let _ = writeln!(out, "{}", line.join("  ").trim_end());
    }
    out
}

/// `cells.csv`: the table with every figure in its own column.
pub fn csv(r: &SweepReport) -> String {
    let mut out = String::from("cell");
    for a in &r.sweep.grid {
        let _ = write!(out, ",{}", a.path);
    }
    out.push_str(",runs,division_count,division_rate,division_lo,division_hi");
    out.push_str(",even_count,even_rate,even_lo,even_hi");
    for m in [
        "held_from",
        "early",
        "late",
        "steps_to_rewards",
        "late_search",
        "late_travel",
        "late_avoid",
    ] {
        let _ = write!(out, ",{m}_n,{m}_mean,{m}_lo,{m}_hi");
    }
    out.push('\n');
    for c in &r.cells {
        let _ = write!(out, "{}", c.cell);
        for a in &r.sweep.grid {
            let v = c.set.get(&a.path).map(value_text).unwrap_or_default();
            // Quote values holding a comma (JSON lists and objects), doubling inner quotes.
            if v.contains(',') || v.contains('"') {
                let _ = write!(out, ",\"{}\"", v.replace('"', "\"\""));
            } else {
                let _ = write!(out, ",{v}");
            }
        }
        let p = &c.division_of_labour;
        let _ = write!(
            out,
            ",{},{},{},{},{}",
            p.n,
            p.count,
            num(p.rate),
            num(p.lo),
            num(p.hi)
        );
        let e = &c.even_split;
        let _ = write!(
            out,
            ",{},{},{},{}",
            e.count,
            num(e.rate),
            num(e.lo),
            num(e.hi)
        );
        for m in [
            &c.held_from,
            &c.early,
            &c.late,
            &c.steps_to_rewards,
            &c.late_search,
            &c.late_travel,
            &c.late_avoid,
        ] {
            let _ = write!(out, ",{},{},{},{}", m.n, num(m.mean), num(m.lo), num(m.hi));
        }
        out.push('\n');
    }
    out
}

/// One plotted metric: file name, title, y label, and per cell (value, lo, hi).
struct Metric {
    file: &'static str,
    title: String,
    y: &'static str,
    points: Vec<(Option<f64>, Option<f64>, Option<f64>)>,
}

fn metrics(r: &SweepReport) -> Vec<Metric> {
    let m = |f: fn(&CellStats) -> &Mean| {
        r.cells
            .iter()
            .map(|c| {
                let x = f(c);
                (x.mean, x.lo, x.hi)
            })
            .collect()
    };
    let [a, b] = r.sweep.early_cycles;
    vec![
        Metric {
            file: "division.svg",
            title: "runs ending in a full division of labour (Wilson 95 %)".into(),
            y: "share of runs",
            points: r
                .cells
                .iter()
                .map(|c| {
                    let p = &c.division_of_labour;
                    (p.rate, p.lo, p.hi)
                })
                .collect(),
        },
        Metric {
            file: "held_from.svg",
            title: "reward from which the division held (t 95 %)".into(),
            y: "reward",
            points: m(|c| &c.held_from),
        },
        Metric {
            file: "early.svg",
            title: format!("robot steps per cycle, cycles {a}..{b} (t 95 %)"),
            y: "robot steps",
            points: m(|c| &c.early),
        },
        Metric {
            file: "late.svg",
            title: format!(
                "robot steps per cycle, last {} cycles (t 95 %)",
                r.sweep.late_cycles
            ),
            y: "robot steps",
            points: m(|c| &c.late),
        },
        Metric {
            file: "steps_to_rewards.svg",
            title: format!("robot steps to {} rewards (t 95 %)", r.sweep.rewards),
            y: "robot steps",
            points: m(|c| &c.steps_to_rewards),
        },
    ]
}

type PlotResult = Result<String, Box<dyn std::error::Error + Send + Sync>>;

fn plot(metric: &Metric, labels: &[String]) -> PlotResult {
    let n = labels.len().max(1);
    let width = (120 + 90 * n as u32).clamp(480, 2400);
    let mut svg = String::new();
    let root = SVGBackend::with_string(&mut svg, (width, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let ys: Vec<f64> = metric
        .points
        .iter()
        .flat_map(|&(v, lo, hi)| [v, lo, hi])
        .flatten()
        .collect();
    let top = ys.iter().copied().fold(0.0f64, f64::max);
    let top = if metric.file == "division.svg" {
        1.0
    } else {
        (top * 1.1).max(1.0)
    };
    let label_of = |x: &f64| -> String {
        let i = x.round();
        if (x - i).abs() < 1e-9 && i >= 0.0 && (i as usize) < labels.len() {
            labels[i as usize].clone()
        } else {
            String::new()
        }
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(&metric.title, ("sans-serif", 16))
        .margin(14)
        .x_label_area_size(60)
        .y_label_area_size(50)
        .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), 0f64..top)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&label_of)
        .y_desc(metric.y)
        .draw()?;
    let col = RGBColor(31, 90, 220);
    for (i, &(v, lo, hi)) in metric.points.iter().enumerate() {
        let x = i as f64;
        if let (Some(lo), Some(hi)) = (lo, hi) {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x, lo), (x, hi)],
                col.stroke_width(2),
            )))?;
            for y in [lo, hi] {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x - 0.12, y), (x + 0.12, y)],
                    col.stroke_width(2),
                )))?;
            }
        }
        if let Some(v) = v {
            chart.draw_series(std::iter::once(Circle::new((x, v), 5, col.filled())))?;
        }
    }
    root.present()?;
    drop(chart);
    drop(root);
    Ok(svg)
}

/// Write `sweep.json`, `cells.csv` and every plot into `dir`.
pub fn write_all(r: &SweepReport, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let write = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("sweep.json", serde_json::to_string_pretty(r)?)?;
    write("cells.csv", csv(r))?;
    let labels: Vec<String> = r
        .cells
        .iter()
        .map(|c| {
            let l = cell_label(c);
            if l.is_empty() {
                r.sweep.preset.clone()
            } else {
                l
            }
        })
        .collect();
    for m in metrics(r) {
        let svg = plot(&m, &labels).map_err(|e| anyhow::anyhow!("plotting {}: {e}", m.file))?;
        write(m.file, svg)?;
    }
    Ok(())
}
