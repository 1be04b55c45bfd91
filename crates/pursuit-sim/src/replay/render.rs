//! Drawing the frames and writing the animated GIF (and stills).

use super::encode::{Palette, TRANSPARENT};
#[allow(unused_imports)]
use super::*;

/// What [`Replay::write`] wrote.
#[derive(Debug, Clone)]
pub struct Written {
    /// Frames of the GIF.
    pub frames: usize,
    /// The files (and the frames' directory).
    pub files: Vec<std::path::PathBuf>,
    /// Wall-clock time of the drawing `[s]` (informative only).
    pub seconds: f64,
}

/// A replay ready to draw: the samples, the stick figure of each, and the fixed layout.
pub struct Replay {
    pub(super) samples: Vec<ReplaySample>,
    pub(super) figures: Vec<Figure>,
    pub(super) panels: Vec<Panel>,
    pub(super) opts: ReplayOptions,
    pub(super) axis_len: f64,
    pub(super) speedup: f64,
}

impl Replay {
    /// Prepare a replay of `samples` (times nondecreasing) of `model`. Samples whose joint
    /// positions are not finite are left out.
    pub fn new(
        model: &Model,
        samples: &[ReplaySample],
        opts: &ReplayOptions,
    ) -> Result<Replay, ReplayError> {
        opts.check()?;
        let n = model.nq();
        let mut data = Data::new(model);
        let mut kept = Vec::with_capacity(samples.len());
        let mut figures = Vec::with_capacity(samples.len());
        for s in samples {
            if !s.t.is_finite() {
                continue;
            }
            if let Some((points, tool_rot)) = stick_figure(model, &mut data, &s.q[..n]) {
                kept.push(*s);
                let joint_axes = (0..n).map(|i| *data.joint_axis_world(i)).collect();
                figures.push(Figure {
                    points,
                    joint_axes,
                    tool_rot,
                });
            }
        }
        if kept.is_empty() {
            return Err(ReplayError::Empty(if opts.title.is_empty() {
                "replay".into()
            } else {
                opts.title.clone()
            }));
        }
        // Fixed axes: the box around everything drawn over the whole replay.
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        let mut grow = |p: &Vector3<f64>| {
            lo = lo.inf(p);
            hi = hi.sup(p);
        };
        for (s, f) in kept.iter().zip(&figures) {
            f.points.iter().for_each(&mut grow);
            if let Some(t) = &s.target {
                grow(t);
            }
        }
        let extent = (hi - lo).max().max(0.2);
        let axis_len = 0.07 * extent;
        let pad = Vector3::repeat(0.06 * extent + axis_len);
        let (lo, hi) = (lo - pad, hi + pad);
        let duration = kept[kept.len() - 1].t - kept[0].t;
        let speedup = (duration / opts.max_seconds).max(1.0);
        let panels = layout(opts, &lo, &hi);
        Ok(Replay {
            samples: kept,
            figures,
            panels,
            opts: opts.clone(),
            axis_len,
            speedup,
        })
    }

    /// The panels (their projections give every drawn point's pixel).
    pub fn panels(&self) -> &[Panel] {
        &self.panels
    }

    /// Time span of the samples `[s]`.
    pub fn time_range(&self) -> (f64, f64) {
        (self.samples[0].t, self.samples[self.samples.len() - 1].t)
    }

    /// The samples drawn.
    pub fn samples(&self) -> &[ReplaySample] {
        &self.samples
    }

    /// Times of the GIF's frames: every 1/fps s of the run, or sped up so that the replay
    /// plays at most `max_seconds`.
    pub fn frame_times(&self) -> Vec<f64> {
        let t0 = self.samples[0].t;
        let duration = self.samples[self.samples.len() - 1].t - t0;
        let dt = self.speedup / self.opts.fps;
        let n = (duration / dt + 1e-9).floor() as usize + 1;
        (0..n).map(|k| t0 + k as f64 * dt).collect()
    }

    /// How much faster than real time the GIF plays (1 for runs up to `max_seconds`).
    pub fn speedup(&self) -> f64 {
        self.speedup
    }

    /// Write the animated GIF. Returns the number of frames.
    pub fn write_gif(&self, path: &Path) -> Result<usize, ReplayError> {
        let (w, h) = (self.opts.width as usize, self.opts.height as usize);
        let file = File::create(path).map_err(io_err(path))?;
        let gif_err = |e: gif::EncodingError| ReplayError::Draw {
            path: path.display().to_string(),
            message: e.to_string(),
        };
        let palette = Palette::new();
        let mut enc = gif::Encoder::new(
            BufWriter::with_capacity(1 << 16, file),
            w as u16,
            h as u16,
            &palette.flat(),
        )
        .map_err(gif_err)?;
        enc.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        let times = self.frame_times();
        let delay = (100.0 / self.opts.fps).round().max(1.0) as u16;
        let mut quant = palette.quantizer();
        let mut idx = vec![0u8; w * h];
        let mut sub = Vec::with_capacity(w * h);
        let mut spans = Vec::with_capacity(h);
        let mut coded = Vec::with_capacity(w * h / 4);
        let mut lzw = lzw::Lzw::new();
        let last = times.len() - 1;
        self.render(path, &times, &mut |k, rgb, prev| {
            // the last frame stays a second before the loop starts over
            let delay = if k == last { delay + 100 } else { delay };
            coded.clear();
            let frame = if k == 0 {
                quant.map(rgb, &mut idx);
                lzw.encode(&idx, 0, &mut coded);
                gif::Frame {
                    width: w as u16,
                    height: h as u16,
                    delay,
                    buffer: Cow::Borrowed(&coded[..]),
                    ..gif::Frame::default()
                }
            } else {
                // only what changed: the rest transparent (the previous frame shows through)
                let (x0, y0, x1, y1) = changed_spans(rgb, prev, w, h, 3, &mut spans);
                sub.clear();
                if x1 < x0 {
                    sub.push(TRANSPARENT);
                } else {
                    let bw = x1 - x0 + 1;
                    sub.resize((y1 - y0 + 1) * bw, TRANSPARENT);
                    for (y, out) in (y0..=y1).zip(sub.chunks_exact_mut(bw)) {
                        // only the row's changed span needs a look (the rest stays transparent)
                        let Some((first, last)) = spans[y] else {
                            continue;
                        };
                        let (f, l) = (first - x0, last - x0);
                        let row = 3 * (y * w + first)..3 * (y * w + last + 1);
                        let (a, b) = (&rgb[row.clone()], &prev[row]);
                        let out = &mut out[f..=l];
                        for ((pa, pb), o) in a.chunks_exact(3).zip(b.chunks_exact(3)).zip(out) {
                            let (ca, cb) = ([pa[0], pa[1], pa[2]], [pb[0], pb[1], pb[2]]);
                            if ca != cb {
                                *o = quant.index(ca);
                            }
                        }
                    }
                }
                let (fx, fy, fw, fh) = if x1 < x0 {
                    (0, 0, 1, 1)
                } else {
                    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
                };
                lzw.encode(&sub, TRANSPARENT, &mut coded);
                gif::Frame {
                    left: fx as u16,
                    top: fy as u16,
                    width: fw as u16,
                    height: fh as u16,
                    delay,
                    transparent: Some(TRANSPARENT),
                    buffer: Cow::Borrowed(&coded[..]),
                    ..gif::Frame::default()
                }
            };
            enc.write_lzw_pre_encoded_frame(&frame).map_err(gif_err)?;
            Ok(())
        })?;
        let mut out = enc.into_inner().map_err(gif_err)?;
        std::io::Write::flush(&mut out).map_err(io_err(path))?;
        Ok(times.len())
    }

    /// Write the GIF at `gif`, and on request every frame as PNG in `<stem>_frames/` and the
    /// frame at `still_at` as `<stem>_t<T>.png` (`<stem>`: `gif` without its extension; a time
    /// past the last sample draws the last frame).
    pub fn write(
        &self,
        gif: &Path,
        frames: bool,
        still_at: Option<f64>,
    ) -> Result<Written, ReplayError> {
        let start = std::time::Instant::now();
        let n = self.write_gif(gif)?;
        let mut files = vec![gif.to_path_buf()];
        let stem = gif.with_extension("");
        let name = stem
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned());
        if frames {
            let dir = stem.with_file_name(format!("{name}_frames"));
            self.write_frames_png(&dir)?;
            files.push(dir);
        }
        if let Some(t) = still_at {
            let png = stem.with_file_name(format!("{name}_t{t}.png"));
            // a run that ended early (diverged): its last frame
            let last = self.samples[self.samples.len() - 1].t;
            self.write_png_at(t.min(last), &png)?;
            files.push(png);
        }
        Ok(Written {
            frames: n,
            files,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// Write the frame at time `t` (trails up to `t`) as a PNG.
    pub fn write_png_at(&self, t: f64, path: &Path) -> Result<(), ReplayError> {
        let (t0, t1) = (self.samples[0].t, self.samples[self.samples.len() - 1].t);
        if !(t.is_finite() && t >= t0 - 1e-9 && t <= t1 + 1e-9) {
            return Err(ReplayError::Options(format!(
                "--at {t}: outside the run ({t0} to {t1} s)"
            )));
        }
        let mut out = Ok(());
        self.render(path, &[t], &mut |_, rgb, _| {
            out = write_png(path, rgb, self.opts.width, self.opts.height);
            Ok(())
        })?;
        out
    }

    /// Write every frame of the GIF as `dir/frame_NNNN.png`. Returns the number of frames.
    pub fn write_frames_png(&self, dir: &Path) -> Result<usize, ReplayError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let times = self.frame_times();
        self.render(dir, &times, &mut |k, rgb, _| {
            write_png(
                &dir.join(format!("frame_{k:04}.png")),
                rgb,
                self.opts.width,
                self.opts.height,
            )
        })?;
        Ok(times.len())
    }

    /// Draw the frames at `times` (increasing), handing each RGB image to `emit`.
    pub(super) fn render(
        &self,
        path: &Path,
        times: &[f64],
        emit: &mut FrameSink<'_>,
    ) -> Result<(), ReplayError> {
        ensure_font();
        let (w, h) = (self.opts.width, self.opts.height);
        let draw_err = |message: String| ReplayError::Draw {
            path: path.display().to_string(),
            message,
        };
        // The background with the trails drawn so far; each frame is a copy of it with the
        // robot, the target and the header text on top, drawn in turn in one of two buffers
        // (the other holds the previous frame).
        let mut background = vec![255u8; (w * h * 3) as usize];
        self.draw_static(&mut background, w, h).map_err(draw_err)?;
        let mut frames = [background.clone(), background.clone()];
        let mut header = super::text::GlyphCache::new(12.0).map_err(draw_err)?;
        let mut k = 0usize;
        let mut last_px: Vec<[Option<(i32, i32)>; 2]> = vec![[None, None]; self.panels.len()];
        self.draw_trails(&mut background, w, h, 0, &mut last_px)
            .map_err(draw_err)?;
        for (f, &t) in times.iter().enumerate() {
            while k + 1 < self.samples.len() && self.samples[k + 1].t <= t + 1e-9 {
                k += 1;
                self.draw_trails(&mut background, w, h, k, &mut last_px)
                    .map_err(draw_err)?;
            }
            let [even, odd] = &mut frames;
            let (frame, prev) = if f % 2 == 0 { (even, odd) } else { (odd, even) };
            frame.copy_from_slice(&background);
            self.draw_dynamic(frame, w, h, k, t, &mut header)
                .map_err(draw_err)?;
            emit(f, frame, prev)?;
        }
        Ok(())
    }

    pub(super) fn draw_static(&self, buf: &mut [u8], w: u32, h: u32) -> Result<(), String> {
        let root = canvas(buf, w, h)?;
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&colors::BACKGROUND).map_err(e)?;
        let font = ("sans-serif", 12).into_font().color(&colors::TEXT);
        let small = ("sans-serif", 11).into_font().color(&colors::TEXT);
        let title = if self.speedup > 1.0 + 1e-9 {
            format!("{}   (×{:.1} speed)", self.opts.title, self.speedup)
        } else {
            self.opts.title.clone()
        };
        // right-aligned: the time and |e| take the left
        let tw = root
            .estimate_text_size(&title, &font)
            .map_or(0, |(tw, _)| tw as i32);
        let x = (w as i32 - tw - 6).max(w as i32 / 2);
        root.draw(&Text::new(title, (x, 3), font.clone()))
            .map_err(e)?;
        for p in &self.panels {
            root.draw(&Rectangle::new(
                [(p.x, p.y), (p.x + p.w - 1, p.y + p.h - 1)],
                colors::BORDER.stroke_width(1),
            ))
            .map_err(e)?;
            let label = format!("{}, grid {} m", p.view.title(), p.grid);
            root.draw(&Text::new(label, (p.x + 4, p.y + 2), small.clone()))
                .map_err(e)?;
            // The grid: in the ground plane (z = 0) for the perspective view, in the view's
            // plane for the orthographic ones; the base's axes.
            let g = p.grid;
            let (lo, hi) = (p.lo, p.hi);
            let line = |a: Vector3<f64>, b: Vector3<f64>| {
                PathElement::new(vec![p.project(&a), p.project(&b)], colors::GRID)
            };
            let (u, v) = match p.view {
                View::Front => (0, 2),
                View::Side => (1, 2),
                View::Top | View::Perspective | View::Quad => (0, 1),
            };
            let steps = |lo: f64, hi: f64| {
                let (a, b) = ((lo / g).ceil() as i64, (hi / g).floor() as i64);
                (a..=b).map(move |i| i as f64 * g)
            };
            for x in steps(lo[u], hi[u]) {
                let (mut a, mut b) = (Vector3::zeros(), Vector3::zeros());
                a[u] = x;
                b[u] = x;
                a[v] = lo[v];
                b[v] = hi[v];
                root.draw(&line(a, b)).map_err(e)?;
            }
            for y in steps(lo[v], hi[v]) {
                let (mut a, mut b) = (Vector3::zeros(), Vector3::zeros());
                a[v] = y;
                b[v] = y;
                a[u] = lo[u];
                b[u] = hi[u];
                root.draw(&line(a, b)).map_err(e)?;
            }
            let o = Vector3::zeros();
            for (i, c) in [colors::AXIS_X, colors::AXIS_Y, colors::AXIS_Z]
                .iter()
                .enumerate()
            {
                let mut a = Vector3::zeros();
                a[i] = 1.5 * self.axis_len;
                root.draw(&PathElement::new(vec![p.project(&o), p.project(&a)], *c))
                    .map_err(e)?;
            }
            let (bx, by) = p.project(&o);
            root.draw(&Rectangle::new(
                [(bx - 5, by - 3), (bx + 5, by + 3)],
                colors::BASE.filled(),
            ))
            .map_err(e)?;
        }
        Ok(())
    }

    /// Extend the trails to sample `k`.
    pub(super) fn draw_trails(
        &self,
        buf: &mut [u8],
        w: u32,
        h: u32,
        k: usize,
        last_px: &mut [[Option<(i32, i32)>; 2]],
    ) -> Result<(), String> {
        let root = canvas(buf, w, h)?;
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        let f = &self.figures[k];
        let tool = f.points[f.points.len() - 1];
        for (p, last) in self.panels.iter().zip(last_px.iter_mut()) {
            // the target's path wide and light, the tool's thin on top of it
            for (slot, point, style) in [
                (
                    0,
                    self.samples[k].target,
                    colors::TARGET_TRAIL.stroke_width(3),
                ),
                (1, Some(tool), colors::TOOL_TRAIL.stroke_width(1)),
            ] {
                let Some(point) = point else {
                    last[slot] = None;
                    continue;
                };
                let px = p.project(&point);
                match last[slot] {
                    Some(prev) if prev == px => {}
                    Some(prev) => {
                        root.draw(&PathElement::new(vec![prev, px], style))
                            .map_err(e)?;
                        last[slot] = Some(px);
                    }
                    None => last[slot] = Some(px),
                }
            }
        }
        Ok(())
    }

    pub(super) fn draw_dynamic(
        &self,
        buf: &mut [u8],
        w: u32,
        h: u32,
        k: usize,
        t: f64,
        header: &mut super::text::GlyphCache,
    ) -> Result<(), String> {
        let root = canvas(buf, w, h)?;
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        let s = &self.samples[k];
        let f = &self.figures[k];
        let axes = [colors::AXIS_X, colors::AXIS_Y, colors::AXIS_Z];
        let n = f.points.len() - 2;
        let tool = f.points[n + 1];
        for p in &self.panels {
            if let Some(target) = &s.target {
                let c = p.project(target);
                root.draw(&Circle::new(c, 5, colors::TARGET.stroke_width(2)))
                    .map_err(e)?;
                if let Some(r) = &s.target_orientation {
                    for (i, col) in axes.iter().enumerate() {
                        let end = target + r.matrix().column(i) * self.axis_len;
                        root.draw(&PathElement::new(vec![c, p.project(&end)], *col))
                            .map_err(e)?;
                    }
                }
            }
            let pts: Vec<(i32, i32)> = f.points.iter().map(|q| p.project(q)).collect();
            root.draw(&PathElement::new(pts.clone(), colors::LINK.stroke_width(3)))
                .map_err(e)?;
            let c = p.project(&tool);
            for (i, col) in axes.iter().enumerate() {
                let end = tool + f.tool_rot.matrix().column(i) * self.axis_len;
                root.draw(&PathElement::new(
                    vec![c, p.project(&end)],
                    col.stroke_width(2),
                ))
                .map_err(e)?;
            }
            // each joint's axis through its marker: a wrist winding up shows as A5's axis
            // swinging round while the tool's frame holds still
            for (j, a) in f.points[1..=n].iter().zip(&f.joint_axes) {
                let d = a * (0.8 * self.axis_len);
                root.draw(&PathElement::new(
                    vec![p.project(&(j - d)), p.project(&(j + d))],
                    colors::JOINT_AXIS.stroke_width(2),
                ))
                .map_err(e)?;
            }
            for &q in &pts[1..=n] {
                root.draw(&Circle::new(q, 3, colors::JOINT.filled()))
                    .map_err(e)?;
            }
        }
        let mut text = format!("t = {t:.2} s");
        if let Some(en) = s.e_norm {
            if en < 1.0 {
                text.push_str(&format!("   |e| = {:.1} mm", en * 1e3));
            } else {
                text.push_str(&format!("   |e| = {en:.3} m"));
            }
        }
        if let Some(sv) = s.sigma_min.filter(|v| v.is_finite()) {
            text.push_str(&format!("   σmin = {sv:.3}"));
        }
        drop(root);
        header.draw(buf, (w, h), &text, (4, 3), &colors::TEXT)
    }
}
