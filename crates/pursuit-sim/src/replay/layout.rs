//! Canvas, grid and panel layout; fitting the scale to the scene.

#[allow(unused_imports)]
use super::*;

/// A drawing area on an RGB buffer of `w × h`.
pub(super) fn canvas(
    buf: &mut [u8],
    w: u32,
    h: u32,
) -> Result<DrawingArea<BitMapBackend<'_, RGBPixel>, Shift>, String> {
    Ok(
        BitMapBackend::<RGBPixel>::with_buffer_and_format(buf, (w, h))
            .map_err(|e| e.to_string())?
            .into_drawing_area(),
    )
}

/// Grid spacing for a box of size `extent` `[m]`: about 4 to 10 lines.
pub(super) fn grid_step(extent: f64) -> f64 {
    [0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0]
        .into_iter()
        .find(|g| extent / g <= 10.0)
        .unwrap_or(10.0)
}

/// The panels' views and places `(view, x, y, w, h)` `[px]`.
fn panel_places(opts: &ReplayOptions) -> Vec<(View, i32, i32, i32, i32)> {
    let (w, h) = (opts.width as i32, opts.height as i32);
    match opts.view {
        View::Quad => {
            let (pw, ph) = (w / 2, (h - HEADER) / 2);
            vec![
                (View::Perspective, 0, HEADER, pw, ph),
                (View::Front, pw, HEADER, w - pw, ph),
                (View::Side, 0, HEADER + ph, pw, h - HEADER - ph),
                (View::Top, pw, HEADER + ph, w - pw, h - HEADER - ph),
            ]
        }
        v => vec![(v, 0, HEADER, w, h - HEADER)],
    }
}

/// The projection of a view of a scene around `center` of size `radius` `[m]`.
fn projection(view: View, center: Vector3<f64>, radius: f64) -> Proj {
    match view {
        View::Front => Proj::Ortho {
            h: Vector3::x(),
            v: Vector3::z(),
        },
        View::Side => Proj::Ortho {
            h: Vector3::y(),
            v: Vector3::z(),
        },
        View::Top => Proj::Ortho {
            h: Vector3::x(),
            v: Vector3::y(),
        },
        View::Perspective | View::Quad => {
            // from the front right (azimuth −60° from +x), 25° above
            let (az, el) = ((-60f64).to_radians(), 25f64.to_radians());
            let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let eye = center + dir * (3.0 * radius.max(0.1));
            let fwd = -dir;
            let right = fwd.cross(&Vector3::z()).normalize();
            let up = right.cross(&fwd);
            Proj::Persp {
                eye,
                right,
                up,
                fwd,
            }
        }
    }
}

/// The extent `(a_min, a_max, b_min, b_max)` of the corners' raw projection in the panel.
fn projected_bounds(p: &Panel, corners: &[Vector3<f64>]) -> (f64, f64, f64, f64) {
    let (mut a0, mut a1, mut b0, mut b1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for c in corners {
        let (a, b) = p.proj.raw(c);
        a0 = a0.min(a);
        a1 = a1.max(a);
        b0 = b0.min(b);
        b1 = b1.max(b);
    }
    (a0, a1, b0, b1)
}

/// Centre the box's projection (its `corners`) in the panel's drawing area.
fn centre(p: &mut Panel, corners: &[Vector3<f64>]) {
    let (a0, a1, b0, b1) = projected_bounds(p, corners);
    let (ax, ay, aw, ah) = drawing_area(p);
    p.cx = ax + aw / 2.0 - p.scale * (a0 + a1) / 2.0;
    p.cy = ay + ah / 2.0 + p.scale * (b0 + b1) / 2.0;
}

/// Place the panels and fit each projection to the box `lo..hi` (the orthographic views share
/// one scale).
pub(super) fn layout(opts: &ReplayOptions, lo: &Vector3<f64>, hi: &Vector3<f64>) -> Vec<Panel> {
    let center = (lo + hi) / 2.0;
    let radius = (hi - lo).norm() / 2.0;
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|i| {
            Vector3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect();
    let grid = grid_step((hi - lo).max());
    let mut panels: Vec<Panel> = panel_places(opts)
        .into_iter()
        .map(|(view, x, y, pw, ph)| {
            let mut p = Panel {
                view,
                x,
                y,
                w: pw,
                h: ph,
                proj: projection(view, center, radius),
                scale: 1.0,
                cx: 0.0,
                cy: 0.0,
                grid,
                lo: *lo,
                hi: *hi,
            };
            p.scale = fit_scale(&p, &corners);
            p
        })
        .collect();
    let ortho = panels
        .iter()
        .filter(|p| matches!(p.proj, Proj::Ortho { .. }))
        .map(|p| p.scale)
        .fold(f64::INFINITY, f64::min);
    for p in &mut panels {
        if matches!(p.proj, Proj::Ortho { .. }) {
            p.scale = ortho;
        }
        centre(p, &corners);
    }
    panels
}

/// The part of a panel the scene is fitted into: (x, y, w, h) `[px]`.
pub(super) fn drawing_area(p: &Panel) -> (f64, f64, f64, f64) {
    (
        (p.x + MARGIN) as f64,
        (p.y + TITLE + MARGIN) as f64,
        (p.w - 2 * MARGIN).max(1) as f64,
        (p.h - TITLE - 2 * MARGIN).max(1) as f64,
    )
}

/// The largest scale at which the projected corners fit the panel's drawing area.
pub(super) fn fit_scale(p: &Panel, corners: &[Vector3<f64>]) -> f64 {
    let (a0, a1, b0, b1) = projected_bounds(p, corners);
    let (_, _, aw, ah) = drawing_area(p);
    (aw / (a1 - a0).max(1e-9)).min(ah / (b1 - b0).max(1e-9))
}
