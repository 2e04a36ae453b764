//! The plot of how a tick's cost grows with the number of robots (`swarmstep bench --plot`): wall
//! time per tick against robots, on log-log axes next to the line of linear growth, and the cost
//! per robot-tick, which stays flat where the growth is linear, next to the brains' own floor at
//! each size.

use super::SwarmFigure;
use plotters::prelude::*;

type PlotResult = Result<String, Box<dyn std::error::Error + Send + Sync>>;

/// The two panels as an SVG document; `None` with fewer than two swarm sizes.
pub fn swarm_cost_svg(figures: &[SwarmFigure]) -> Option<PlotResult> {
    (figures.len() >= 2).then(|| draw(figures))
}

fn draw(figures: &[SwarmFigure]) -> PlotResult {
    let pts: Vec<(f64, f64, f64)> = figures
        .iter()
        .filter(|f| f.ticks_per_s > 0.0 && f.robots > 0)
        .map(|f| {
            let tick_ms = 1e3 / f.ticks_per_s;
            (f.robots as f64, tick_ms, tick_ms * 1e3 / f.robots as f64)
        })
        .collect();
    let floor: Vec<(f64, f64)> = figures
        .iter()
        .filter(|f| f.robots > 0 && f.brain_floor_us.is_finite() && f.brain_floor_us > 0.0)
        .map(|f| (f.robots as f64, f.brain_floor_us))
        .collect();
    let (x0, x1) = (
        pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min) / 1.5,
        pts.iter().map(|p| p.0).fold(0.0, f64::max) * 1.5,
    );
    let (t0, t1) = (
        pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) / 2.0,
        pts.iter().map(|p| p.1).fold(0.0, f64::max) * 2.0,
    );
    let per_max = pts
        .iter()
        .map(|p| p.2)
        .chain(floor.iter().map(|f| f.1))
        .fold(0.0, f64::max)
        * 1.25;

    let mut svg = String::new();
    panels(&mut svg, &pts, &floor, (x0, x1), (t0, t1), per_max)?;
    Ok(svg)
}

type Range = (f64, f64);

fn panels(
    svg: &mut String,
    pts: &[(f64, f64, f64)],
    floor: &[(f64, f64)],
    (x0, x1): Range,
    (t0, t1): Range,
    per_max: f64,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let root = SVGBackend::with_string(svg, (960, 360)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(480);

    let mut chart = ChartBuilder::on(&left)
        .caption("wall time per tick", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d((x0..x1).log_scale(), (t0..t1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("robots")
        .y_desc("ms per tick")
        .draw()?;
    // Linear growth through the largest swarm: what a flat cost per robot would give.
    if let Some(&(n, t, _)) = pts.last() {
        chart
            .draw_series(LineSeries::new(
                [(x0, t * x0 / n), (x1, t * x1 / n)],
                BLACK.mix(0.4).stroke_width(1),
            ))?
            .label("linear in robots")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], BLACK.mix(0.4)));
    }
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.1)),
            BLUE.stroke_width(2),
        ))?
        .label("measured")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], BLUE.stroke_width(2)));
    chart.draw_series(
        pts.iter()
            .map(|p| Circle::new((p.0, p.1), 4, BLUE.filled())),
    )?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;

    let mut chart = ChartBuilder::on(&right)
        .caption("cost per robot-tick", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d((x0..x1).log_scale(), 0f64..per_max)?;
    chart
        .configure_mesh()
        .x_desc("robots")
        .y_desc("µs per robot per tick")
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.2)),
            BLUE.stroke_width(2),
        ))?
        .label("whole tick")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], BLUE.stroke_width(2)));
    chart.draw_series(
        pts.iter()
            .map(|p| Circle::new((p.0, p.2), 4, BLUE.filled())),
    )?;
    if !floor.is_empty() {
        chart
            .draw_series(LineSeries::new(
                floor.iter().copied(),
                RED.mix(0.7).stroke_width(1),
            ))?
            .label("brains alone (floor)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 15, y)], RED.mix(0.7)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plot_has_a_point_per_swarm_size() {
        let figures: Vec<SwarmFigure> = [(2, 2000.0), (32, 160.0), (256, 20.0)]
            .map(|(robots, ticks_per_s)| SwarmFigure {
                robots,
                ticks_per_s,
                real_time_factor: ticks_per_s,
                us_per_robot_tick: 1e6 / ticks_per_s / robots as f64,
                brain_floor_us: 10.0,
                floor_ratio: 1e5 / ticks_per_s / robots as f64,
            })
            .into();
        let svg = swarm_cost_svg(&figures)
            .expect("three sizes")
            .expect("drawn");
        assert!(svg.starts_with("<svg"), "{svg:.80}");
        // One dot per size on each panel.
        assert_eq!(svg.matches("<circle").count(), 2 * figures.len(), "{svg}");
        assert!(swarm_cost_svg(&figures[..1]).is_none());
    }
}
