//! The plot of a sweep's metric: a heat map over two grid axes, else the metric against the
//! first axis (a line for a grid, points for a random design), as SVG and PNG.

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{write_svg_png, Figure, PlotError};

/// What to draw: the axes' names and numeric values per run, the metric per run.
pub struct SweepChart<'a> {
    /// Title.
    pub title: String,
    /// Axis keys.
    pub axes: &'a [String],
    /// Per run: the axes' values (NaN where not numeric).
    pub points: &'a [Vec<f64>],
    /// Per run: the metric (NaN where undefined).
    pub metric: &'a [f64],
    /// The metric's name.
    pub metric_name: &'a str,
    /// A grid design (lines / heat map) rather than random samples (points).
    pub grid: bool,
}

fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + lo.abs()) {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Colour of `u` in [0, 1] (a blue–yellow ramp; grey for undefined).
fn ramp(u: f64) -> RGBColor {
    if !u.is_finite() {
        return RGBColor(200, 200, 200);
    }
    let u = u.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * u).round() as u8;
    RGBColor(lerp(40.0, 250.0), lerp(40.0, 220.0), lerp(140.0, 40.0))
}

/// The cell of the value `x` among the sorted distinct values `v`: from half-way to the one
/// before to half-way to the one after (half a step, or 0.5, at the ends).
fn cell(v: &[f64], x: f64) -> (f64, f64) {
    let i = v.iter().position(|&y| y == x).unwrap_or(0);
    let lo = if i > 0 {
        (v[i - 1] + x) / 2.0
    } else {
        x - (if v.len() > 1 {
            (v[1] - v[0]) / 2.0
        } else {
            0.5
        })
    };
    let hi = if i + 1 < v.len() {
        (v[i + 1] + x) / 2.0
    } else {
        x + (if v.len() > 1 {
            (v[i] - v[i - 1]) / 2.0
        } else {
            0.5
        })
    };
    (lo, hi)
}

/// A two-axis grid as a heat map: one cell per run, coloured and labelled by the metric.
fn draw_heat<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        plotters::coord::cartesian::Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::types::RangedCoordf64,
        >,
    >,
    c: &SweepChart,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let (m0, m1) = bounds(c.metric.iter().copied());
    let mut xs: Vec<f64> = c.points.iter().map(|p| p[0]).collect();
    let mut ys: Vec<f64> = c.points.iter().map(|p| p[1]).collect();
    for v in [&mut xs, &mut ys] {
        v.sort_by(f64::total_cmp);
        v.dedup();
    }
    chart
        .draw_series(c.points.iter().zip(c.metric).map(|(p, &m)| {
            let (xa, xb) = cell(&xs, p[0]);
            let (ya, yb) = cell(&ys, p[1]);
            let col = ramp((m - m0) / (m1 - m0));
            Rectangle::new([(xa, ya), (xb, yb)], col.filled())
        }))
        .map_err(|x| x.to_string())?;
    chart
        .draw_series(c.points.iter().zip(c.metric).map(|(p, &m)| {
            Text::new(
                if m.is_finite() {
                    format!("{m:.3e}")
                } else {
                    "–".into()
                },
                (p[0], p[1]),
                ("sans-serif", 11).into_font().color(&BLACK),
            )
        }))
        .map_err(|x| x.to_string())?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    c: &SweepChart,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| x.to_string();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let heat = c.grid && c.axes.len() == 2;
    let (x0, x1) = bounds(c.points.iter().map(|p| p[0]));
    let (y0, y1) = if heat {
        bounds(c.points.iter().map(|p| p[1]))
    } else {
        bounds(c.metric.iter().copied())
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(&c.title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc(c.axes[0].as_str())
        .y_desc(if heat {
            c.axes[1].as_str()
        } else {
            c.metric_name
        })
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    if heat {
        draw_heat(&mut chart, c)?;
    } else if c.grid && c.axes.len() == 1 {
        let mut pts: Vec<(f64, f64)> = c
            .points
            .iter()
            .zip(c.metric)
            .map(|(p, &m)| (p[0], m))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), BLUE.stroke_width(2)))
            .map_err(|x| e(&x))?;
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, BLUE.filled())))
            .map_err(|x| e(&x))?;
    } else {
        chart
            .draw_series(
                c.points
                    .iter()
                    .zip(c.metric)
                    .filter(|(p, m)| p[0].is_finite() && m.is_finite())
                    .map(|(p, &m)| Circle::new((p[0], m), 3, BLUE.mix(0.6).filled())),
            )
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// Write the chart as `stem.svg` and `stem.png` (900×600).
pub fn write_sweep_chart(stem: &Path, chart: &SweepChart) -> Result<(), PlotError> {
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    write_svg_png(&svg, &png, (900, 600), chart)
}

impl Figure for SweepChart<'_> {
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        draw(root, self)
    }
}
