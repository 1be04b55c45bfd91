//! Line plots (SVG and PNG) with plotters, using an embedded font so that nothing outside the
//! repository is needed.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

static FONT: Once = Once::new();

/// The embedded font: DejaVu Sans.
pub(crate) static FONT_BYTES: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Register the embedded DejaVu Sans as plotters' "sans-serif" (once per process).
pub fn ensure_font() {
    FONT.call_once(|| {
        // Registration fails only for an invalid font file, which is a build-time constant.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES);
    });
}

/// One curve of a line chart.
pub struct Series<'a> {
    /// Legend label.
    pub label: String,
    /// Points (x, y).
    pub points: &'a [(f64, f64)],
}

/// A line chart: title, axis labels and curves.
pub struct LineChart<'a> {
    /// Chart title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The curves.
    pub series: Vec<Series<'a>>,
    /// Y range; `None` = from the data.
    pub y_range: Option<(f64, f64)>,
}

/// Errors writing a plot.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// plotters failed (I/O or drawing).
    #[error("{path}: cannot draw plot: {message}")]
    Draw {
        /// Output file.
        path: String,
        /// What failed.
        message: String,
    },
}

/// A figure that draws itself on any plotters backend: [`write_svg_png`] writes it once as SVG
/// and once as PNG (the one place the project's plots are written).
pub(crate) trait Figure {
    /// Draw on `root` (the whole canvas).
    fn draw_on<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String>
    where
        DB::ErrorType: 'static;
}

/// Write `figure` as the SVG `svg` and the PNG `png`, both `size` pixels.
pub(crate) fn write_svg_png(
    svg: &Path,
    png: &Path,
    size: (u32, u32),
    figure: &impl Figure,
) -> Result<(), PlotError> {
    ensure_font();
    let err = |p: &Path, message: String| PlotError::Draw {
        path: p.display().to_string(),
        message,
    };
    figure
        .draw_on(SVGBackend::new(svg, size).into_drawing_area())
        .map_err(|m| err(svg, m))?;
    figure
        .draw_on(BitMapBackend::new(png, size).into_drawing_area())
        .map_err(|m| err(png, m))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    chart: &LineChart,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &chart.series {
        for &(x, y) in s.points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((a, b)) = chart.y_range {
        (y0, y1) = (a, b);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let mut ctx = ChartBuilder::on(&root)
        .caption(&chart.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| e.to_string())?;
    ctx.configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, s) in chart.series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        ctx.draw_series(LineSeries::new(
            s.points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite()),
            color.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label(s.label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    if chart.series.len() > 1 || chart.series.iter().any(|s| !s.label.is_empty()) {
        ctx.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

fn draw_two<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    top: &LineChart,
    bottom: &LineChart,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(title, ("sans-serif", 24))
        .map_err(|e| e.to_string())?;
    let (a, b) = root.split_vertically(root.dim_in_pixel().1 / 2);
    draw(a, top)?;
    draw(b, bottom)?;
    Ok(())
}

/// Write two charts one above the other (the paper's figure layout: (a) |e|, (b) φ) as
/// `stem.svg` and `stem.png` (900×900).
pub fn write_two_panel(
    stem: &Path,
    title: &str,
    top: &LineChart,
    bottom: &LineChart,
) -> Result<(), PlotError> {
    struct TwoPanel<'a>(&'a str, &'a LineChart<'a>, &'a LineChart<'a>);
    impl Figure for TwoPanel<'_> {
        fn draw_on<DB: DrawingBackend>(
            &self,
            root: DrawingArea<DB, plotters::coord::Shift>,
        ) -> Result<(), String>
        where
            DB::ErrorType: 'static,
        {
            draw_two(root, self.0, self.1, self.2)
        }
    }
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    write_svg_png(&svg, &png, (900, 900), &TwoPanel(title, top, bottom))
}

/// Write `chart` as `stem.svg` and `stem.png` (900×500).
pub fn write_line_chart(stem: &Path, chart: &LineChart) -> Result<(), PlotError> {
    let (svg, png) = (stem.with_extension("svg"), stem.with_extension("png"));
    write_svg_png(&svg, &png, (900, 500), chart)
}

impl Figure for LineChart<'_> {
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
    fn writes_svg_and_png() {
        let dir = std::env::temp_dir().join(format!("pursuit-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin()))
            .collect();
        let chart = LineChart {
            title: "sin φ(t)".into(),
            x_label: "t [s]".into(),
            y_label: "|e| [m]".into(),
            series: vec![Series {
                label: "λ = 12".into(),
                points: &pts,
            }],
            y_range: None,
        };
        write_line_chart(&dir.join("test"), &chart).unwrap();
        assert!(std::fs::metadata(dir.join("test.svg")).unwrap().len() > 1000);
        assert!(std::fs::metadata(dir.join("test.png")).unwrap().len() > 1000);
    }
}
