//! The report: Markdown tables, the sweep's CSV, the SVG/PNG plots.

use std::fmt::Write as _;
use std::path::Path;

use super::{pareto_verdict, ClassResult, EvalOptions, EvalReport, ParetoClass, RunFigures};

/// The verdicts as a Markdown table.
pub fn pareto_table(p: &[ParetoClass]) -> String {
    let mut s = String::from(
        "| class | best pursuit point (λ) | its tool RMS @ RMS accel | servo-ff front at that accel | ratio |\n| --- | --- | --- | --- | --- |\n",
    );
    for c in p {
        match pareto_verdict(c) {
            Some(v) => {
                let _ = writeln!(
                    s,
                    "| {} | {} ({}) | {:.2} mm @ {:.2} rad/s² | {:.2} mm | {:.2}x |",
                    c.class,
                    v.law,
                    v.gain
                        .map(|g| format!("{g}"))
                        .unwrap_or_else(|| "adaptive".into()),
                    v.tool_mm,
                    v.actual_accel_rms,
                    v.servo_ff_mm,
                    v.ratio
                );
            }
            None => {
                let _ = writeln!(s, "| {} | – | – | – | – |", c.class);
            }
        }
    }
    s
}

/// The sweep as CSV: `class,law,gain,tool_mm,program_accel_rms,actual_accel_rms,
/// actual_accel_peak,program_jerk_rms,actual_jerk_rms,time_at_limit_s` (gain empty for the
/// adaptive λ).
pub fn pareto_csv(p: &[ParetoClass]) -> String {
    let mut s = String::from(
        "class,law,gain,tool_mm,program_accel_rms,actual_accel_rms,actual_accel_peak,program_jerk_rms,actual_jerk_rms,time_at_limit_s\n",
    );
    for c in p {
        for pt in &c.points {
            let f = &pt.figures;
            let _ = writeln!(
                s,
                "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.2},{:.2},{:.3}",
                c.class,
                pt.law,
                pt.gain.map(|g| format!("{g}")).unwrap_or_default(),
                f.tool_mm,
                f.program_accel_rms,
                f.actual_accel_rms,
                f.actual_accel_peak,
                f.program_jerk_rms,
                f.actual_jerk_rms,
                f.time_at_limit_s
            );
        }
    }
    s
}

/// The report as a Markdown table: per law the tool RMS `[mm]` and, after `@`, the RMS
/// actual joint acceleration of the worst joint `[rad/s²]`.
pub fn table(r: &EvalReport) -> String {
    let mut s = String::from(
        "| class | pursuit | pursuit, program feedback | pursuit, program + drive compensation | servo-ff default K | servo-ff best (K) | servo-ff + drive compensation, best (K) | baseline | estimator | reference (q) | best pursuit / best servo-ff | rejected / used |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let cell = |f: &RunFigures| format!("{:.2} @ {:.2}", f.tool_mm, f.actual_accel_rms);
    for c in &r.classes {
        let best = c
            .pursuit
            .tool_mm
            .min(c.pursuit_program.tool_mm)
            .min(c.pursuit_compensated.tool_mm);
        let servo = c.servo_ff_best.tool_mm.min(c.servo_ff_dc_best.tool_mm);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {:.2} | {:.2} ({:.0e}) | {:.2}x | {} / {} |",
            c.class,
            cell(&c.pursuit),
            cell(&c.pursuit_program),
            cell(&c.pursuit_compensated),
            cell(&c.servo_ff),
            cell(&c.servo_ff_best),
            c.servo_ff_best_k,
            cell(&c.servo_ff_dc_best),
            c.servo_ff_dc_best_k,
            cell(&c.baseline),
            c.estimator_mm,
            c.reference_mm,
            c.reference_q,
            best / servo,
            c.pursuit.rejected,
            c.pursuit.used
        );
    }
    s
}

/// The outlier case as a Markdown table: per class, the measurements the camera made outliers,
/// the gate's rejections on the clean and on that stream, and the default estimator's and the
/// default pursuit law's RMS on both `[mm]`.
pub fn outlier_table(r: &EvalReport) -> String {
    let mut s = format!(
        "Outliers: {:.0} % of the samples moved by {:.0} mm in a random direction.\n\n| class | outliers injected | rejected, clean | rejected, outliers | estimator RMS clean → outliers | pursuit RMS clean → outliers | ratio |\n| --- | --- | --- | --- | --- | --- | --- |\n",
        r.outliers.probability * 100.0,
        r.outliers.size_m * 1e3
    );
    for c in &r.classes {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} → {:.2} | {:.2} → {:.2} | {:.3} |",
            c.class,
            c.outliers_injected,
            c.pursuit.rejected,
            c.pursuit_outliers.rejected,
            c.estimator_mm,
            c.estimator_outliers_mm,
            c.pursuit.tool_mm,
            c.pursuit_outliers.tool_mm,
            c.pursuit_outliers.tool_mm / c.pursuit.tool_mm
        );
    }
    s
}

/// One bar series: name, colour, value of a class.
type Series = (
    &'static str,
    plotters::style::RGBColor,
    fn(&ClassResult) -> f64,
);

/// Grouped bars (log scale, mm) per class: the laws' tool RMS, the estimator's and the
/// reference's own error, as SVG.
pub fn write_plot(r: &EvalReport, path: &Path) -> Result<(), String> {
    use plotters::prelude::*;
    crate::plot::ensure_font();
    let series: [Series; 9] = [
        ("pursuit", RGBColor(31, 119, 180), |c| c.pursuit.tool_mm),
        ("pursuit, program", RGBColor(23, 190, 207), |c| {
            c.pursuit_program.tool_mm
        }),
        ("pursuit, program + dc", RGBColor(20, 40, 120), |c| {
            c.pursuit_compensated.tool_mm
        }),
        ("servo-ff default K", RGBColor(255, 127, 14), |c| {
            c.servo_ff.tool_mm
        }),
        ("servo-ff best K", RGBColor(44, 160, 44), |c| {
            c.servo_ff_best.tool_mm
        }),
        ("servo-ff + dc best K", RGBColor(140, 86, 75), |c| {
            c.servo_ff_dc_best.tool_mm
        }),
        ("baseline", RGBColor(214, 39, 40), |c| c.baseline.tool_mm),
        ("estimator", RGBColor(148, 103, 189), |c| c.estimator_mm),
        ("reference", RGBColor(127, 127, 127), |c| c.reference_mm),
    ];
    let e = |x: &dyn std::fmt::Display| format!("{}: cannot draw plot: {x}", path.display());
    let root = SVGBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let n = r.classes.len() as f64;
    let hi = r
        .classes
        .iter()
        .flat_map(|c| series.iter().map(move |s| (s.2)(c)))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("tool and estimate RMS per motion class, seed {}", r.seed),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        // Room at the right for the legend (it would cover the last groups' bars).
        .build_cartesian_2d(0.0..n + 1.6, (0.1f64..hi).log_scale())
        .map_err(|x| e(&x))?;
    let names: Vec<String> = r.classes.iter().map(|c| c.class.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(((n + 1.6) * 2.0).ceil() as usize + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 1e-6 && i < names.len() {
                names[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc("RMS [mm]")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    let w = 0.8 / series.len() as f64;
    for (k, (name, col, f)) in series.iter().enumerate() {
        let col = *col;
        chart
            .draw_series(r.classes.iter().enumerate().map(|(i, c)| {
                let x0 = i as f64 + 0.1 + k as f64 * w;
                let v = f(c);
                let v = if v.is_finite() { v.max(0.1) } else { hi };
                Rectangle::new([(x0, 0.1), (x0 + w * 0.9, v)], col.filled())
            }))
            .map_err(|x| e(&x))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], col.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// One class's Pareto plot, SVG (PNG if `path` ends in `.png`): tool RMS `[mm]` against the
/// RMS actual joint acceleration of the worst joint `[rad/s²]` (both log), the pursuit law
/// over λ with either feedback (the adaptive λ a separate marker) and servo-ff over K, each
/// point labelled with its gain.
pub fn write_pareto_plot(c: &ParetoClass, o: &EvalOptions, path: &Path) -> Result<(), String> {
    use plotters::prelude::*;
    crate::plot::ensure_font();
    let e = |x: String| format!("{}: cannot draw plot: {x}", path.display());
    let size = (720, 480);
    if path.extension().is_some_and(|x| x == "png") {
        draw_pareto(BitMapBackend::new(path, size).into_drawing_area(), c, o).map_err(e)
    } else {
        draw_pareto(SVGBackend::new(path, size).into_drawing_area(), c, o).map_err(e)
    }
}

/// The power of ten at or below `x > 0`.
fn decade_below(x: f64) -> f64 {
    10f64.powf(x.log10().floor())
}

/// The Pareto plot's axes: the lowest tool RMS `y0`, the span of the points shown (`x0..x1`,
/// up to `y1`) and the cap on the tool RMS axis: 4× the lowest; points beyond (runs that
/// oscillate against the limits, tens to hundreds of mm) are left out and counted in the
/// legend.
struct ParetoAxes {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    y_cap: f64,
}

/// Both coordinates finite and positive (a point of a log–log plot).
fn finite(x: f64, y: f64) -> bool {
    x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0
}

impl ParetoAxes {
    fn of(c: &ParetoClass) -> ParetoAxes {
        let all: Vec<(f64, f64)> = c
            .points
            .iter()
            .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm))
            .filter(|&(x, y)| finite(x, y))
            .collect();
        let y0 = all.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let y_cap = 4.0 * y0;
        let shown = |x: f64, y: f64| finite(x, y) && y <= y_cap;
        let (mut x0, mut x1, mut y1) = (f64::INFINITY, 0.0f64, 0.0f64);
        for &(x, y) in all.iter().filter(|p| shown(p.0, p.1)) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let (y0, x0, x1, y1) = if all.is_empty() {
            (0.1, 0.1, 10.0, 10.0)
        } else {
            (y0, x0, x1, y1)
        };
        ParetoAxes {
            x0,
            x1,
            y0,
            y1,
            y_cap,
        }
    }

    /// The point is on the plot.
    fn shown(&self, x: f64, y: f64) -> bool {
        finite(x, y) && y <= self.y_cap
    }
}

/// The Pareto plot's chart: log–log, as [`draw_pareto`] draws on it.
type ParetoChart<'a, DB> = plotters::chart::ChartContext<
    'a,
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::combinators::LogCoord<f64>,
        plotters::coord::combinators::LogCoord<f64>,
    >,
>;

/// The fixed-gain lines (pursuit and pursuit-program over λ, servo-ff over K), each point
/// labelled with its gain, off-scale points counted in the legend.
fn draw_gain_lines<DB: plotters::prelude::DrawingBackend>(
    chart: &mut ParetoChart<'_, DB>,
    c: &ParetoClass,
    axes: &ParetoAxes,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let blue = RGBColor(31, 119, 180);
    let green = RGBColor(44, 160, 44);
    let cyan = RGBColor(23, 190, 207);
    let purple = RGBColor(148, 103, 189);
    let navy = RGBColor(20, 40, 120);
    let brown = RGBColor(140, 86, 75);
    for (law, col, prefix) in [
        ("pursuit", blue, "λ"),
        ("pursuit-program", cyan, "λ"),
        ("servo-ff", green, "K"),
        ("pursuit-dc", navy, "λ"),
        ("pursuit-program-dc", purple, "λ"),
        ("servo-ff-dc", brown, "K"),
    ] {
        let line: Vec<(f64, f64, Option<f64>)> = c
            .points
            .iter()
            .filter(|p| p.law == law && p.gain.is_some())
            .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm, p.gain))
            .collect();
        let off = line.iter().filter(|p| !axes.shown(p.0, p.1)).count();
        let line: Vec<_> = line.into_iter().filter(|p| axes.shown(p.0, p.1)).collect();
        if line.is_empty() && off == 0 {
            continue;
        }
        let label = if off > 0 {
            format!("{law} over {prefix} ({off} off scale)")
        } else {
            format!("{law} over {prefix}")
        };
        chart
            .draw_series(LineSeries::new(
                line.iter().map(|p| (p.0, p.1)),
                col.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
        chart
            .draw_series(line.iter().map(|p| {
                EmptyElement::at((p.0, p.1))
                    + Circle::new((0, 0), 3, col.filled())
                    + Text::new(
                        format!("{}", p.2.unwrap_or(f64::NAN)),
                        (4, -14),
                        ("sans-serif", 11).into_font().color(&col),
                    )
            }))
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

fn draw_pareto<DB: plotters::prelude::DrawingBackend>(
    root: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    c: &ParetoClass,
    o: &EvalOptions,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let axes = ParetoAxes::of(c);
    let ParetoAxes { x0, x1, y0, y1, .. } = axes;
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let limits = match &o.accel_limits {
        Some(_) => "KR 30-3 accel limits",
        None => "no accel limits",
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{}: tool RMS vs joint acceleration, seed {}, {limits}",
                c.class, o.seed
            ),
            ("sans-serif", 17),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        // Each axis from a power of ten (plotters labels a log axis only if it holds one).
        .build_cartesian_2d(
            (decade_below(x0 / 1.3)..x1 * 1.3).log_scale(),
            (decade_below(y0 / 1.3)..y1 * 1.3).log_scale(),
        )
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("RMS actual joint acceleration, worst joint [rad/s²]")
        .y_desc("tool RMS [mm]")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|x| e(&x))?;
    draw_gain_lines(&mut chart, c, &axes)?;
    for (law, col, label) in [
        (
            "pursuit",
            RGBColor(214, 39, 40),
            "pursuit, adaptive λ (paper)",
        ),
        (
            "pursuit-dc",
            RGBColor(120, 20, 20),
            "pursuit-dc, adaptive λ (paper)",
        ),
    ] {
        let adaptive: Vec<(f64, f64)> = c
            .points
            .iter()
            .filter(|p| p.law == law && p.gain.is_none())
            .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm))
            .filter(|&(x, y)| axes.shown(x, y))
            .collect();
        if adaptive.is_empty() {
            continue;
        }
        chart
            .draw_series(
                adaptive
                    .iter()
                    .map(|&p| TriangleMarker::new(p, 7, col.filled())),
            )
            .map_err(|x| e(&x))?
            .label(label)
            .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, col.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        // lower left: low acceleration and low error together is where no law reaches
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
