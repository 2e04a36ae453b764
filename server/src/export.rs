//! The export files of a run: the data behind the paper's figures as CSV, a JSON manifest, and
//! SVG plots of the bias curves (Fig. 5/7) and cumulative targets reached (Fig. 8). Each file is
//! rendered to bytes by [`render`], which both `swarmstep run --out DIR` and the HTTP export
//! (`/v1/sessions/{id}/export`) call, so the two can never disagree; neither CLI nor API owns it.

use crate::session::Experiment;
use anyhow::Context;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use swarmstep_proto::RunSummary;

/// Files written by [`write_all`], with what each holds (also listed in `manifest.json`).
pub const FILES: &[(&str, &str)] = &[
    (
        "bias.csv",
        "bias of every (robot, colour) after every reward (Fig. 5/7)",
    ),
    (
        "targets.csv",
        "cumulative targets reached per robot and colour, one row per reach; tick = the robot step during which it was reached, numbered from 0 as in the events (Fig. 8)",
    ),
    (
        "trajectories.csv",
        "pose of every robot at the end of every tick (tick numbered as in targets.csv: the row of a reach's tick is where the robot was right after it), with the cycle the tick belongs to as cycles.csv counts it; the start poses are config.json's (Fig. 9)",
    ),
    (
        "cycles.csv",
        "length of every completed cycle in robot steps",
    ),
    ("signals.csv", "the injected signal log"),
    (
        "signals.json",
        "the injected signal log as the JSON list `swarmstep run --signals FILE` reads",
    ),
    ("bias.svg", "plot of bias.csv with the I_ina line"),
    ("targets.svg", "plot of targets.csv"),
    (
        "trajectories.svg",
        "the arena with every robot's path during the first and the last cycle (Fig. 9)",
    ),
    ("summary.json", "the run summary, as `run --json` prints it"),
    (
        "config.json",
        "the scenario that was run, every override applied, with the seed it ran under",
    ),
    (
        "replay.json",
        "config, seed, signal log, tick and state hash: `swarmstep replay replay.json` runs it again and checks the state hash",
    ),
];

/// The manifest of an export: what each file holds, plus the run's identity.
pub const MANIFEST: &str = "manifest.json";

/// Why an export file could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("unknown export file {0:?}; files are {files}", files = file_names().collect::<Vec<_>>().join(", "))]
    UnknownFile(String),
    #[error("rendering {file}: {message}")]
    Render { file: String, message: String },
}

/// Every file of an export, in the order [`write_all`] writes them.
pub fn file_names() -> impl Iterator<Item = &'static str> {
    FILES
        .iter()
        .map(|(f, _)| *f)
        .chain(std::iter::once(MANIFEST))
}

/// Media type of an export file, by extension.
pub fn content_type(file: &str) -> &'static str {
    match file.rsplit_once('.').map(|(_, ext)| ext) {
        Some("csv") => "text/csv; charset=utf-8",
        Some("json") => "application/json",
        Some("svg") => "image/svg+xml",
        _ => "application/octet-stream",
    }
}

/// Write every export file into `dir` (`--out DIR`).
pub fn write_all(exp: &Experiment, summary: &RunSummary, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    for name in file_names() {
        let bytes = render(exp, summary, name)?;
        std::fs::write(dir.join(name), bytes).with_context(|| format!("writing {name}"))?;
    }
    Ok(())
}

/// One export file as bytes: the single code path behind `--out DIR` and the HTTP export.
pub fn render(exp: &Experiment, summary: &RunSummary, file: &str) -> Result<Vec<u8>, OutputError> {
    let fail = |message: String| OutputError::Render {
        file: file.to_string(),
        message,
    };
    let h = exp.history();
    let robots = h.robots();
    let colours = h.colours();
    let text = match file {
        "bias.csv" => {
            let mut s = String::from("reward,tick,robot,colour,bias\n");
            for row in h.rewards() {
                for (r, b) in robots.iter().zip(&row.bias) {
                    for (c, v) in colours.iter().zip(b) {
                        let _ = writeln!(s, "{},{},{r},{c},{v}", row.index, row.tick);
                    }
                }
            }
            s
        }
        "targets.csv" => {
            let mut s = String::from("tick,robot,colour,cumulative\n");
            for reach in h.reaches() {
                let _ = writeln!(
                    s,
                    "{},{},{},{}",
                    reach.tick, robots[reach.robot], colours[reach.colour], reach.count
                );
            }
            s
        }
        "trajectories.csv" => {
            let mut s = String::from("cycle,tick,robot,x,y,heading\n");
            for p in h.poses() {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{}",
                    p.cycle, p.tick, robots[p.robot as usize], p.x, p.y, p.heading
                );
            }
            s
        }
        "cycles.csv" => {
            let mut s = String::from("cycle,steps\n");
            for (i, n) in h.cycle_lengths().iter().enumerate() {
                let _ = writeln!(s, "{},{n}", i + 1);
            }
            s
        }
        "signals.csv" => {
            let mut s = String::from("tick,value,robots\n");
            for sig in exp.signals() {
                let _ = writeln!(s, "{},{},{}", sig.tick, sig.value, sig.robots.join(" "));
            }
            s
        }
        "signals.json" => pretty(&exp.signals(), file)?,
        "summary.json" => pretty(summary, file)?,
        "config.json" => pretty(exp.config(), file)?,
        "replay.json" => pretty(&exp.replay_bundle(summary), file)?,
        "bias.svg" => plot_bias(exp).map_err(|e| fail(e.to_string()))?,
        "targets.svg" => plot_targets(exp).map_err(|e| fail(e.to_string()))?,
        "trajectories.svg" => plot_trajectories(exp).map_err(|e| fail(e.to_string()))?,
        MANIFEST => {
            let manifest = serde_json::json!({
                "preset": summary.preset,
                "seed": summary.seed,
                "ticks": summary.ticks,
                "rewards": summary.rewards,
                "state_hash": summary.state_hash,
                "swarmstep_version": env!("CARGO_PKG_VERSION"),
                "replay": "swarmstep replay replay.json",
                "trajectories_truncated": h.poses_truncated(),
                "kept_every": {
                    "rewards": h.rewards_every(),
                    "reaches": h.reaches_every(),
                    "cycle_lengths": h.cycle_lengths_every(),
                },
                "files": FILES.iter().map(|(f, what)| serde_json::json!({"file": f, "contents": what})).collect::<Vec<_>>(),
            });
            pretty(&manifest, file)?
        }
        other => return Err(OutputError::UnknownFile(other.to_string())),
    };
    Ok(text.into_bytes())
}

fn pretty<T: serde::Serialize>(value: &T, file: &str) -> Result<String, OutputError> {
    serde_json::to_string_pretty(value).map_err(|e| OutputError::Render {
        file: file.to_string(),
        message: e.to_string(),
    })
}

/// Plot colour of a target colour name (falls back to a palette for unknown names).
pub fn colour_of(name: &str, i: usize) -> RGBColor {
    match name {
        "blue" => RGBColor(31, 90, 220),
        "red" => RGBColor(215, 40, 40),
        "yellow" => RGBColor(220, 180, 0),
        "violet" => RGBColor(140, 60, 200),
        "green" => RGBColor(30, 160, 60),
        "orange" => RGBColor(240, 130, 20),
        _ => {
            let (r, g, b) = Palette99::pick(i).to_rgba().rgb();
            RGBColor(r, g, b)
        }
    }
}

fn panels(n: usize) -> (usize, usize) {
    let cols = n.clamp(1, 3);
    (n.div_ceil(cols), cols)
}

type PlotResult = Result<String, Box<dyn std::error::Error + Send + Sync>>;

fn plot_bias(exp: &Experiment) -> PlotResult {
    let h = exp.history();
    let (rows, cols) = panels(h.robots().len());
    let mut svg = String::new();
    let root = SVGBackend::with_string(&mut svg, (480 * cols as u32, 320 * rows as u32))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let max_x = h.rewards().last().map_or(1, |r| r.index).max(1);
    let i_ina = exp.config().brain.i_ina;
    for (r, area) in root
        .split_evenly((rows, cols))
        .iter()
        .enumerate()
        .take(h.robots().len())
    {
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{}: bias current per colour", h.robots()[r]),
                ("sans-serif", 16),
            )
            .margin(10)
            // Room on the right for the legend, which would cover curves inside the plot.
            .margin_right(LEGEND_WIDTH)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(0u32..max_x, 0f64..23f64)?;
        chart
            .configure_mesh()
            .x_desc("reward e_r")
            .y_desc("g_A V_thresh")
            .draw()?;
        chart.draw_series(LineSeries::new(
            [(0, i_ina), (max_x, i_ina)],
            BLACK.stroke_width(1),
        ))?;
        for (k, c) in h.colours().iter().enumerate() {
            let col = colour_of(c, k);
            let start = std::iter::once((0u32, exp.config().brain.bias_init));
            let pts = start.chain(h.rewards().iter().map(|row| (row.index, row.bias[r][k])));
            chart.draw_series(LineSeries::new(pts, col.stroke_width(2)))?;
        }
        // The legend right of the plot, in the panel's margin: inside, it covered curves.
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let entries = std::iter::once(("I_ina".to_string(), BLACK.stroke_width(1))).chain(
            h.colours()
                .iter()
                .enumerate()
                .map(|(k, c)| (c.clone(), colour_of(c, k).stroke_width(2))),
        );
        for (i, (label, style)) in entries.enumerate() {
            let y = ys.start + 8 + 16 * i as i32;
            root.draw(&PathElement::new(
                [(xs.end + 8, y), (xs.end + 23, y)],
                style,
            ))?;
            root.draw(&Text::new(
                label,
                (xs.end + 28, y - 6),
                ("sans-serif", 12).into_font(),
            ))?;
        }
    }
    root.present()?;
    drop(root);
    Ok(svg)
}

/// Pixels right of a bias panel's plot for its legend.
const LEGEND_WIDTH: u32 = 90;

fn plot_targets(exp: &Experiment) -> PlotResult {
    let h = exp.history();
    let (rows, cols) = panels(h.robots().len());
    let mut svg = String::new();
    let root = SVGBackend::with_string(&mut svg, (480 * cols as u32, 320 * rows as u32))
        .into_drawing_area();
    root.fill(&WHITE)?;
    let max_x = exp.tick().max(1);
    let max_y = (0..h.robots().len())
        .flat_map(|r| (0..h.colours().len()).map(move |k| (r, k)))
        .map(|(r, k)| h.reached(r, k))
        .max()
        .unwrap_or(0)
        .max(1);
    for (r, area) in root
        .split_evenly((rows, cols))
        .iter()
        .enumerate()
        .take(h.robots().len())
    {
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{}: targets reached (cumulative)", h.robots()[r]),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(0u64..max_x, 0u32..max_y)?;
        chart
            .configure_mesh()
            .x_desc("robot step")
            .y_desc("targets")
            .draw()?;
        for (k, c) in h.colours().iter().enumerate() {
            let col = colour_of(c, k);
            let mut n = 0;
            let mut pts = vec![(0u64, 0u32)];
            for reach in h.reaches().iter().filter(|x| x.robot == r && x.colour == k) {
                pts.push((reach.tick, n));
                n = reach.count;
                pts.push((reach.tick, n));
            }
            pts.push((max_x, h.reached(r, k)));
            chart.draw_series(LineSeries::new(pts, col.stroke_width(2)))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    drop(root);
    Ok(svg)
}

/// Robot colours of trajectory plots (robot index modulo the list).
const ROBOT_COLOURS: [RGBColor; 6] = [
    RGBColor(20, 60, 200),
    RGBColor(20, 150, 40),
    RGBColor(200, 30, 30),
    RGBColor(120, 40, 160),
    RGBColor(230, 120, 0),
    RGBColor(60, 60, 60),
];

const OBSTACLE_GREY: RGBColor = RGBColor(120, 120, 120);

/// The four corners of an obstacle, rotated by its angle (counter-clockwise), in metres.
fn obstacle_corners(o: &swarmstep_proto::config::Obstacle) -> [(f64, f64); 4] {
    let (s, c) = f64::from(o.angle).sin_cos();
    let (hw, hh) = (f64::from(o.width) / 2.0, f64::from(o.height) / 2.0);
    let (x, y) = (f64::from(o.x), f64::from(o.y));
    [(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)]
        .map(|(dx, dy)| (x + dx * c - dy * s, y + dx * s + dy * c))
}

fn plot_trajectories(exp: &Experiment) -> PlotResult {
    let h = exp.history();
    let cfg = exp.config();
    let (w, ht) = (cfg.arena.width as f64, cfg.arena.height as f64);
    // The first cycle and the last completed one.
    let completed = h.cycle_lengths().len() as u32;
    let shown: Vec<u32> = if completed <= 1 {
        vec![0]
    } else {
        vec![0, completed - 1]
    };
    let px = 180.0;
    let size = ((w * px) as u32 + 60, (ht * px) as u32 + 50);
    let mut svg = String::new();
    let root = SVGBackend::with_string(&mut svg, (size.0 * shown.len() as u32, size.1))
        .into_drawing_area();
    root.fill(&WHITE)?;
    for (area, &cycle) in root.split_evenly((1, shown.len())).iter().zip(&shown) {
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("cycle {} (reward {})", cycle + 1, cycle + 1),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(20)
            .y_label_area_size(30)
            .build_cartesian_2d(0f64..w, 0f64..ht)?;
        chart.configure_mesh().disable_mesh().draw()?;
        for o in &cfg.obstacles {
            chart.draw_series(std::iter::once(Polygon::new(
                obstacle_corners(o).to_vec(),
                OBSTACLE_GREY.filled(),
            )))?;
        }
        for (i, t) in cfg.targets.iter().enumerate() {
            let k = cfg.chain.iter().position(|c| c == &t.colour).unwrap_or(i);
            let col = colour_of(&t.colour, i);
            let r = (t.radius as f64 * px) as i32;
            chart.draw_series(std::iter::once(Circle::new(
                (t.x as f64, t.y as f64),
                r,
                col.mix(0.5).filled(),
            )))?;
            chart.draw_series(std::iter::once(Text::new(
                format!("{}", k + 1),
                (t.x as f64, t.y as f64),
                ("sans-serif", 14),
            )))?;
        }
        for (r, id) in h.robots().iter().enumerate() {
            let col = ROBOT_COLOURS[r % ROBOT_COLOURS.len()];
            // A cycle's path starts where the robot stood when it began: the start pose for
            // cycle 0, else the pose at the end of the previous cycle's last tick.
            let mine = |p: &&crate::session::history::PosePoint| p.robot as usize == r;
            let start = if cycle == 0 {
                cfg.robots.get(r).map(|s| (s.x as f64, s.y as f64))
            } else {
                h.poses()
                    .iter()
                    .filter(mine)
                    .take_while(|p| p.cycle < cycle)
                    .last()
                    .map(|p| (p.x as f64, p.y as f64))
            };
            let pts: Vec<(f64, f64)> = start
                .into_iter()
                .chain(
                    h.poses()
                        .iter()
                        .filter(mine)
                        .filter(|p| p.cycle == cycle)
                        .map(|p| (p.x as f64, p.y as f64)),
                )
                .collect();
            if let Some(&start) = pts.first() {
                chart
                    .draw_series(LineSeries::new(pts, col.stroke_width(2)))?
                    .label(id.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 15, y)], col.stroke_width(2))
                    });
                chart.draw_series(std::iter::once(Circle::new(start, 4, col.filled())))?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    drop(root);
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmstep_proto::config::Obstacle;

    /// The points of every `<polygon>` of `svg` filled with `fill`.
    fn polygons(svg: &str, fill: &str) -> Vec<Vec<(f64, f64)>> {
        svg.split("<polygon")
            .skip(1)
            .filter_map(|el| {
                let el = &el[..el.find("/>")?];
                if !el.contains(&format!("fill=\"{fill}\"")) {
                    return None;
                }
                let pts = el.split("points=\"").nth(1)?.split('"').next()?;
                Some(
                    pts.split_whitespace()
                        .filter_map(|p| {
                            let (x, y) = p.split_once(',')?;
                            Some((x.parse().ok()?, y.parse().ok()?))
                        })
                        .collect(),
                )
            })
            .collect()
    }

    #[test]
    fn trajectories_draw_obstacles_rotated() {
        let mut cfg = crate::presets::get("paper-sim1").expect("preset");
        let bar = Obstacle {
            x: 1.9,
            y: 1.0,
            width: 0.6,
            height: 0.1,
            angle: 0.7,
        };
        cfg.obstacles.push(bar.clone());
        let exp = Experiment::new(cfg, 1).expect("experiment");
        let svg = String::from_utf8(render(&exp, &exp.summary(), "trajectories.svg").expect("svg"))
            .expect("utf8");
        let grey = "#787878";
        let boxes = polygons(&svg, grey);
        assert_eq!(boxes.len(), 1, "one obstacle polygon in {svg}");
        let pts = &boxes[0];
        assert_eq!(pts.len(), 4);
        // Rotated by 0.7 rad: no two corners share an x or a y (an unrotated box has two
        // pairs of each), and the long side keeps its slope of tan(0.7) (y grows downwards
        // in SVG).
        for i in 0..4 {
            for j in i + 1..4 {
                assert!((pts[i].0 - pts[j].0).abs() > 1.0, "{pts:?}");
                assert!((pts[i].1 - pts[j].1).abs() > 1.0, "{pts:?}");
            }
        }
        let (a, b) = (pts[0], pts[1]);
        let slope = -(b.1 - a.1) / (b.0 - a.0);
        assert!((slope - 0.7f64.tan()).abs() < 0.05, "slope {slope}");
        let corners = obstacle_corners(&bar);
        assert!((corners[1].1 - corners[0].1 - 0.6 * 0.7f64.sin()).abs() < 1e-6);
    }
}
