//! Root-locus scatter plots (SVG and PNG): closed-loop poles as λ sweeps, colored by λ, with the
//! stability boundary (the imaginary axis in the s-plane, the unit circle in the z-plane).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::plot::{write_svg_png, Figure, PlotError};

/// One pole of the locus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocusPoint {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
    /// The λ it belongs to `[1/s]` (sets the color).
    pub lambda: f64,
}

/// Which plane, hence which stability boundary is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Boundary {
    /// s-plane: stable left of the imaginary axis.
    ImaginaryAxis,
    /// z-plane: stable inside the unit circle.
    UnitCircle,
}

/// Shape of a highlighted pole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerShape {
    /// ×
    Cross,
    /// △
    Triangle,
    /// ○
    Circle,
    /// □
    Square,
}

/// Highlighted poles (e.g. at λmax), drawn as black markers with a legend entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Marker {
    /// Legend label.
    pub label: String,
    /// Marker shape.
    pub shape: MarkerShape,
    /// Poles (re, im).
    pub points: Vec<(f64, f64)>,
}

/// A root-locus chart.
#[derive(Debug, Clone, PartialEq)]
pub struct RootLocusChart<'a> {
    /// Chart title.
    pub title: String,
    /// The poles.
    pub points: &'a [LocusPoint],
    /// Plane and boundary.
    pub boundary: Boundary,
    /// Highlighted poles.
    pub markers: Vec<Marker>,
    /// z-plane only: fit the view to the poles with |z| ≥ 0.2 and the point z = 1 (the region
    /// where stability is decided) instead of the whole unit circle.
    pub focus: bool,
}

const VIRIDIS: [(f64, (u8, u8, u8)); 5] = [
    (0.0, (68, 1, 84)),
    (0.25, (59, 82, 139)),
    (0.5, (33, 145, 140)),
    (0.75, (94, 201, 98)),
    (1.0, (253, 231, 37)),
];

/// Viridis-like color of `x ∈ [0, 1]`.
fn colormap(x: f64) -> RGBColor {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    };
    for w in VIRIDIS.windows(2) {
        let ((x0, c0), (x1, c1)) = (w[0], w[1]);
        if x <= x1 {
            let f = (x - x0) / (x1 - x0);
            let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
            return RGBColor(mix(c0.0, c1.0), mix(c0.1, c1.1), mix(c0.2, c1.2));
        }
    }
    let c = VIRIDIS[4].1;
    RGBColor(c.0, c.1, c.2)
}

const SIZE: (u32, u32) = (900, 700);
const BAR: u32 = 110;

/// Axis ranges with equal scale on both axes for a plotting area of `w × h` pixels.
fn ranges(chart: &RootLocusChart, w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
    let focus = chart.focus && chart.boundary == Boundary::UnitCircle;
    let (mut x0, mut x1, mut y0, mut y1): (f64, f64, f64, f64) = match chart.boundary {
        Boundary::UnitCircle if focus => (1.0, 1.0, 0.0, 0.0),
        Boundary::UnitCircle => (-1.1, 1.1, -1.1, 1.1),
        Boundary::ImaginaryAxis => (0.0, 0.0, 0.0, 0.0),
    };
    let all = chart
        .points
        .iter()
        .map(|p| (p.re, p.im))
        .chain(chart.markers.iter().flat_map(|m| m.points.iter().copied()))
        .filter(|&(x, y)| !focus || x.hypot(y) >= 0.2);
    for (x, y) in all {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x1 - x0 <= 0.0 {
        (x0, x1) = (x0 - 1.0, x1 + 1.0);
    }
    if y1 - y0 <= 0.0 {
        (y0, y1) = (y0 - 1.0, y1 + 1.0);
    }
    let (px, py) = (0.06 * (x1 - x0), 0.06 * (y1 - y0));
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - px, x1 + px, y0 - py, y1 + py);
    // Equal units per pixel.
    let (sx, sy) = ((x1 - x0) / w, (y1 - y0) / h);
    if sx > sy {
        let c = 0.5 * (y0 + y1);
        let half = 0.5 * sx * h;
        (y0, y1) = (c - half, c + half);
    } else {
        let c = 0.5 * (x0 + x1);
        let half = 0.5 * sy * w;
        (x0, x1) = (c - half, c + half);
    }
    ((x0, x1), (y0, y1))
}

/// The plotting context of the locus (real and imaginary parts).
type Ctx<'a, DB> = ChartContext<
    'a,
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// The view: ((x0, x1), (y0, y1)).
type ViewBox = ((f64, f64), (f64, f64));

/// plotters does not clip elements to the plotting area: what lies inside the view.
fn inside(((x0, x1), (y0, y1)): ViewBox, (x, y): (f64, f64)) -> bool {
    x >= x0 && x <= x1 && y >= y0 && y <= y1
}

/// The range of λ over the points (a unit range if they give none).
fn lambda_range(chart: &RootLocusChart) -> (f64, f64) {
    let (l0, l1) = chart
        .points
        .iter()
        .map(|p| p.lambda)
        .filter(|l| l.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), l| {
            (a.min(l), b.max(l))
        });
    if l0.is_finite() && l1 > l0 {
        (l0, l1)
    } else if l0.is_finite() {
        (l0, l0 + 1.0)
    } else {
        (0.0, 1.0)
    }
}

/// The stability boundary: the imaginary axis or the unit circle (its part in the view).
fn draw_boundary<DB: DrawingBackend>(
    ctx: &mut Ctx<'_, DB>,
    chart: &RootLocusChart,
    view: ViewBox,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (_, (y0, y1)) = view;
    let edge = RGBColor(200, 30, 30);
    match chart.boundary {
        Boundary::ImaginaryAxis => {
            ctx.draw_series(LineSeries::new(
                [(0.0, y0), (0.0, y1)],
                edge.stroke_width(2),
            ))
            .map_err(e)?
            .label("stability boundary (Re s = 0)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], edge.stroke_width(2))
            });
        }
        Boundary::UnitCircle => {
            // Only the part inside the view; angles from −180° so that the arc through z = 1
            // (always in a focused view) is contiguous.
            let circle: Vec<(f64, f64)> = (-1800..=1800)
                .map(|i| {
                    let a = (i as f64 / 10.0).to_radians();
                    (a.cos(), a.sin())
                })
                .filter(|&p| inside(view, p))
                .collect();
            ctx.draw_series(LineSeries::new(circle, edge.stroke_width(2)))
                .map_err(e)?
                .label("stability boundary (|z| = 1)")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], edge.stroke_width(2))
                });
        }
    }
    Ok(())
}

/// The markers (open-loop poles, λ marks, ...) in the view, with their legend entries.
fn draw_markers<DB: DrawingBackend>(
    ctx: &mut Ctx<'_, DB>,
    chart: &RootLocusChart,
    view: ViewBox,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    for m in &chart.markers {
        let pts: Vec<(f64, f64)> = m
            .points
            .iter()
            .copied()
            .filter(|&p| inside(view, p))
            .collect();
        let style = BLACK.stroke_width(2);
        let legend_style = style;
        match m.shape {
            MarkerShape::Cross => ctx
                .draw_series(pts.iter().map(|&p| Cross::new(p, 7, style)))
                .map_err(e)?
                .label(m.label.clone())
                .legend(move |(x, y)| Cross::new((x + 10, y), 6, legend_style)),
            MarkerShape::Triangle => ctx
                .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 7, style)))
                .map_err(e)?
                .label(m.label.clone())
                .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, legend_style)),
            MarkerShape::Circle => ctx
                .draw_series(pts.iter().map(|&p| Circle::new(p, 7, style)))
                .map_err(e)?
                .label(m.label.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, legend_style)),
            MarkerShape::Square => ctx
                .draw_series(pts.iter().map(|&(x, y)| {
                    EmptyElement::at((x, y)) + Rectangle::new([(-6, -6), (6, 6)], style)
                }))
                .map_err(e)?
                .label(m.label.clone())
                .legend(move |(x, y)| {
                    Rectangle::new([(x + 4, y - 6), (x + 16, y + 6)], legend_style)
                }),
        };
    }
    Ok(())
}

/// The colour bar: λ from `l0` (bottom) to `l1` (top), its margins `(top, bottom)` `[px]`
/// aligned with the plot's.
fn draw_colour_bar<DB: DrawingBackend>(
    bar: &DrawingArea<DB, plotters::coord::Shift>,
    (l0, l1): (f64, f64),
    (top, bottom): (u32, u32),
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mut cb = ChartBuilder::on(bar)
        .margin_top(top)
        .margin_bottom(bottom)
        .margin_right(50)
        .y_label_area_size(0)
        .right_y_label_area_size(45)
        .build_cartesian_2d(0.0..1.0, l0..l1)
        .map_err(e)?;
    cb.configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_desc("λ [1/s]")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    let n = 100;
    cb.draw_series((0..n).map(|i| {
        let a = l0 + (l1 - l0) * i as f64 / n as f64;
        let b = l0 + (l1 - l0) * (i + 1) as f64 / n as f64;
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            colormap((i as f64 + 0.5) / n as f64).filled(),
        )
    }))
    .map_err(e)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    chart: &RootLocusChart,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (main, bar) = root.split_horizontally(SIZE.0 - BAR);
    let (l0, l1) = lambda_range(chart);
    let (xl, yl, margin, caption) = (50u32, 60u32, 12u32, 40u32);
    let w = (SIZE.0 - BAR - yl - 2 * margin) as f64;
    let h = (SIZE.1 - xl - 2 * margin - caption) as f64;
    let view = ranges(chart, w, h);
    let ((x0, x1), (y0, y1)) = view;
    let (xd, yd) = match chart.boundary {
        Boundary::ImaginaryAxis => ("Re s [1/s]", "Im s [1/s]"),
        Boundary::UnitCircle => ("Re z", "Im z"),
    };
    let mut ctx = ChartBuilder::on(&main)
        .caption(&chart.title, ("sans-serif", 18))
        .margin(margin)
        .x_label_area_size(xl)
        .y_label_area_size(yl)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    ctx.configure_mesh()
        .x_desc(xd)
        .y_desc(yd)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    draw_boundary(&mut ctx, chart, view)?;
    ctx.draw_series(
        chart
            .points
            .iter()
            .filter(|p| inside(view, (p.re, p.im)))
            .map(|p| {
                Circle::new(
                    (p.re, p.im),
                    2,
                    colormap((p.lambda - l0) / (l1 - l0)).filled(),
                )
            }),
    )
    .map_err(e)?;
    draw_markers(&mut ctx, chart, view)?;
    ctx.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(e)?;
    draw_colour_bar(&bar, (l0, l1), (margin + caption, margin + xl))?;
    root.present().map_err(e)?;
    Ok(())
}

/// Write `chart` as `STEM.svg` and `STEM.png` (900×700; the extensions are appended to `stem`).
pub fn write_root_locus(stem: &Path, chart: &RootLocusChart) -> Result<(), PlotError> {
    let with = |ext: &str| {
        let mut s = stem.as_os_str().to_owned();
        s.push(ext);
        PathBuf::from(s)
    };
    write_svg_png(&with(".svg"), &with(".png"), SIZE, chart)
}

impl Figure for RootLocusChart<'_> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_both_planes() {
        let dir = std::env::temp_dir().join(format!("pursuit-locus-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<LocusPoint> = (0..50)
            .flat_map(|i| {
                let l = i as f64 * 0.5;
                [
                    LocusPoint {
                        re: -1.0 + 0.04 * l,
                        im: l,
                        lambda: l,
                    },
                    LocusPoint {
                        re: -1.0 + 0.04 * l,
                        im: -l,
                        lambda: l,
                    },
                ]
            })
            .collect();
        for (name, boundary) in [("s", Boundary::ImaginaryAxis), ("z", Boundary::UnitCircle)] {
            let chart = RootLocusChart {
                title: "root locus".into(),
                points: &pts,
                boundary,
                focus: true,
                markers: vec![
                    Marker {
                        label: "λmax".into(),
                        shape: MarkerShape::Cross,
                        points: vec![(-0.5, 3.0)],
                    },
                    Marker {
                        label: "λcrit".into(),
                        shape: MarkerShape::Square,
                        points: vec![(0.0, 5.0)],
                    },
                ],
            };
            write_root_locus(&dir.join(name), &chart).unwrap();
            assert!(
                std::fs::metadata(dir.join(format!("{name}.svg")))
                    .unwrap()
                    .len()
                    > 1000
            );
            assert!(
                std::fs::metadata(dir.join(format!("{name}.png")))
                    .unwrap()
                    .len()
                    > 1000
            );
        }
        assert_eq!(colormap(0.0), RGBColor(68, 1, 84));
        assert_eq!(colormap(1.0), RGBColor(253, 231, 37));
        assert_eq!(colormap(f64::NAN), RGBColor(68, 1, 84));
    }
}
