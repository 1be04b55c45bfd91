//! Replays: a run drawn as a 3-D stick figure, as an animated GIF (and PNG stills).
//!
//! The robot is drawn through its joint frames (from [`pursuit_core::kinematics`]): link
//! segments from the base through every movable joint's frame origin to the tool point, a
//! marker on each joint, the tool frame's axes; the target as a ring with its frame's axes (pose
//! tasks); the target's and the tool's paths as trails; the time and |e| in the corner. Four
//! panels (a perspective view and the front, side and top orthographic views) or one chosen
//! view, with axes fixed over the whole replay so that frames are comparable.
//!
//! A replay is drawn after the run from a decimated series ([`ReplayTrack`], bounded memory),
//! never during it. Drawing uses plotters on an RGB buffer; the GIF is encoded with a fixed
//! palette (the drawing's colours, their blends with white, a grey ramp and a colour cube) and
//! each frame after the first holds only the pixels that changed (the others transparent), so a
//! replay is small, fast to write and bit-identical for the same input.
//!
//! Besides the simulator's series, a replay can be read from a recorded run
//! ([`ReplayTrack::from_log_file`]): the `trace.csv` of `pursuit run` or a `pursuit rsi --log`
//! CSV (axis positions `a1..a6` in degrees).

use std::borrow::Cow;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use nalgebra::{Rotation3, Vector3};
use plotters::backend::RGBPixel;
use plotters::coord::Shift;
use plotters::prelude::*;
use pursuit_core::kinematics::forward_kinematics;
use pursuit_core::{Data, Model, MAX_DOF};

use crate::plot::ensure_font;

mod lzw;

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// A recorded run could not be read.
    #[error("{path}:{line}: {message}")]
    Log {
        /// File.
        path: String,
        /// Line (1-based).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// Nothing to draw.
    #[error("{0}: no sample with finite joint positions to replay")]
    Empty(String),
    /// Options out of range.
    #[error("{0}")]
    Options(String),
    /// plotters failed.
    #[error("{path}: cannot draw the replay: {message}")]
    Draw {
        /// Output file.
        path: String,
        /// What failed.
        message: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// One instant of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySample {
    /// Time `[s]`.
    pub t: f64,
    /// Joint positions `[rad]` (first n).
    pub q: [f64; MAX_DOF],
    /// Target position `[m]`, if known.
    pub target: Option<Vector3<f64>>,
    /// Target orientation (pose tasks), if known.
    pub target_orientation: Option<Rotation3<f64>>,
    /// Position error |e| `[m]`, if known.
    pub e_norm: Option<f64>,
    /// Smallest singular value of the task Jacobian, if known.
    pub sigma_min: Option<f64>,
}

/// A decimated series of [`ReplaySample`]s with bounded memory: every sample is kept until
/// `2·max_samples`, then every other one and the stride doubles (as the plot series do); the
/// latest sample is always kept.
#[derive(Debug, Clone)]
pub struct ReplayTrack {
    nq: usize,
    samples: Vec<ReplaySample>,
    tail: Option<ReplaySample>,
    every: usize,
    count: usize,
    max_samples: usize,
}

impl ReplayTrack {
    /// An empty track for `nq` joints keeping about `max_samples` samples.
    pub fn new(nq: usize, max_samples: usize) -> ReplayTrack {
        ReplayTrack {
            nq,
            samples: Vec::new(),
            tail: None,
            every: 1,
            count: 0,
            max_samples: max_samples.max(10),
        }
    }

    /// Number of joints.
    pub fn nq(&self) -> usize {
        self.nq
    }

    /// Start over for `nq` joints.
    pub fn reset(&mut self, nq: usize) {
        *self = ReplayTrack::new(nq, self.max_samples);
    }

    /// Add the next sample (times nondecreasing).
    pub fn push(&mut self, s: ReplaySample) {
        if self.count.is_multiple_of(self.every) {
            self.samples.push(s);
            self.tail = None;
            if self.samples.len() >= 2 * self.max_samples {
                self.tail = self.samples.last().copied();
                self.samples = self.samples.iter().step_by(2).copied().collect();
                self.every *= 2;
            }
        } else {
            self.tail = Some(s);
        }
        self.count += 1;
    }

    /// The kept samples, the latest included.
    pub fn samples(&self) -> Vec<ReplaySample> {
        let mut v = self.samples.clone();
        v.extend(self.tail);
        v
    }

    /// Read a recorded run: the `trace.csv` of `pursuit run` (columns `t`, `q1..qn` in rad,
    /// optionally `e_norm` and `target_x..z`) or a `pursuit rsi --log` CSV (`t_s`, `a1..a6` in
    /// degrees, `error_m`), told apart by the header. `nq` is the robot's joint count. Times
    /// that restart (a new RSI run in the same log) continue from the previous run's end.
    pub fn from_log_file(path: &Path, nq: usize) -> Result<ReplayTrack, ReplayError> {
        let text = std::fs::read(path).map_err(io_err(path))?;
        let source = path.display().to_string();
        if text.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{') {
            return ReplayTrack::from_json_lines(&text, &source, nq);
        }
        ReplayTrack::from_log_reader(text.as_slice(), &source, nq)
    }

    /// The joint commands `pursuit live` writes (one JSON object a line, with `t` `[s]` and
    /// `q` `[rad]`; docs/live.md): the commanded motion, without a target.
    pub fn from_json_lines(
        text: &[u8],
        source: &str,
        nq: usize,
    ) -> Result<ReplayTrack, ReplayError> {
        let err = |line: u64, message: String| ReplayError::Log {
            path: source.to_string(),
            line,
            message,
        };
        let mut track = ReplayTrack::new(nq, 4000);
        let mut last_t = f64::NEG_INFINITY;
        for (k, raw) in text.split(|&b| b == b'\n').enumerate() {
            let line = k as u64 + 1;
            if raw.trim_ascii().is_empty() {
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(raw)
                .map_err(|e| err(line, format!("not a JSON line of pursuit live: {e}")))?;
            let t = v["t"]
                .as_f64()
                .filter(|t| t.is_finite())
                .ok_or_else(|| err(line, "no finite number \"t\"".into()))?;
            if t < last_t {
                return Err(err(
                    line,
                    format!("time {t} s is before the previous line's {last_t} s"),
                ));
            }
            last_t = t;
            let qs = v["q"]
                .as_array()
                .ok_or_else(|| err(line, "no array \"q\"".into()))?;
            if qs.len() != nq {
                return Err(err(
                    line,
                    format!(
                        "\"q\" has {} values but the robot has {nq} joints",
                        qs.len()
                    ),
                ));
            }
            let mut q = [0.0; MAX_DOF];
            for (i, x) in qs.iter().enumerate() {
                q[i] = x
                    .as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| err(line, format!("\"q\"[{i}]: not a finite number")))?;
            }
            track.push(ReplaySample {
                t,
                q,
                target: None,
                target_orientation: None,
                e_norm: None,
                sigma_min: None,
            });
        }
        if track.count == 0 {
            return Err(err(1, "no JSON lines".into()));
        }
        Ok(track)
    }

    /// [`ReplayTrack::from_log_file`] on any reader; `source` names it in errors.
    pub fn from_log_reader(
        reader: impl std::io::Read,
        source: &str,
        nq: usize,
    ) -> Result<ReplayTrack, ReplayError> {
        let err = |line: u64, message: String| ReplayError::Log {
            path: source.to_string(),
            line,
            message,
        };
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(true)
            .flexible(false)
            .from_reader(reader);
        let header: Vec<String> = rdr
            .headers()
            .map_err(|e| err(1, format!("cannot read the header: {e}")))?
            .iter()
            .map(|s| s.trim().to_string())
            .collect();
        let col = |name: &str| header.iter().position(|h| h == name);
        let sigma_col = col("sigma_min");
        let (time_col, q_cols, degrees, e_col, target_cols) = if col("ipoc").is_some()
            && col("t_s").is_some()
            && col("a1").is_some()
        {
            // pursuit rsi --log
            let q: Option<Vec<usize>> = (1..=6).map(|i| col(&format!("a{i}"))).collect();
            let q = q.ok_or_else(|| err(1, "an RSI log needs the columns a1..a6".into()))?;
            if nq != 6 {
                return Err(err(
                    1,
                    format!("an RSI log has six axes (a1..a6) but the robot has {nq} joints"),
                ));
            }
            (col("t_s"), q, true, col("error_m"), None)
        } else if col("t").is_some() && col("q1").is_some() {
            // pursuit run: trace.csv
            let mut n = 0;
            while col(&format!("q{}", n + 1)).is_some() {
                n += 1;
            }
            if n != nq {
                return Err(err(
                    1,
                    format!("the trace has joint columns q1..q{n} but the robot has {nq} joints"),
                ));
            }
            let q: Vec<usize> = (1..=n).filter_map(|i| col(&format!("q{i}"))).collect();
            let target = match (col("target_x"), col("target_y"), col("target_z")) {
                (Some(x), Some(y), Some(z)) => Some([x, y, z]),
                _ => None,
            };
            (col("t"), q, false, col("e_norm"), target)
        } else {
            return Err(err(
                1,
                "not a recorded run: expected the header of a pursuit run trace.csv (t, q1..qn, \
                 ...) or of a pursuit rsi --log CSV (ipoc, t_s, ..., a1..a6, ...)"
                    .into(),
            ));
        };
        let time_col = time_col.unwrap_or(0);
        let mut track = ReplayTrack::new(nq, 4000);
        let mut record = csv::StringRecord::new();
        let (mut last_raw, mut offset, mut last_t) = (f64::NEG_INFINITY, 0.0, f64::NEG_INFINITY);
        loop {
            match rdr.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    return Err(err(line, e.to_string()));
                }
            }
            let line = record.position().map_or(0, |p| p.line());
            let field = |i: usize| record.get(i).unwrap_or("").trim();
            let number = |i: usize, required: bool| -> Result<Option<f64>, ReplayError> {
                let s = field(i);
                if s.is_empty() {
                    return if required {
                        Err(err(line, format!("column '{}' is empty", header[i])))
                    } else {
                        Ok(None)
                    };
                }
                match s.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(Some(v)),
                    Ok(_) if !required => Ok(None),
                    _ => Err(err(
                        line,
                        format!("column '{}': '{s}' is not a finite number", header[i]),
                    )),
                }
            };
            let raw = number(time_col, true)?.unwrap_or(0.0);
            if raw < last_raw {
                if degrees {
                    // a new RSI run: its clock restarts
                    offset = last_t;
                } else {
                    return Err(err(
                        line,
                        format!("time {raw} s is before the previous row's {last_raw} s"),
                    ));
                }
            }
            last_raw = raw;
            let t = (raw + offset).max(last_t);
            last_t = t;
            let mut q = [0.0; MAX_DOF];
            for (k, &c) in q_cols.iter().enumerate() {
                let v = number(c, true)?.unwrap_or(0.0);
                q[k] = if degrees { v.to_radians() } else { v };
            }
            let target = match target_cols {
                Some([x, y, z]) => {
                    match (number(x, false)?, number(y, false)?, number(z, false)?) {
                        (Some(x), Some(y), Some(z)) => Some(Vector3::new(x, y, z)),
                        _ => None,
                    }
                }
                None => None,
            };
            let e_norm = match e_col {
                Some(c) => number(c, false)?,
                None => None,
            };
            let sigma_min = match sigma_col {
                Some(c) => number(c, false)?,
                None => None,
            };
            track.push(ReplaySample {
                t,
                q,
                target,
                target_orientation: None,
                e_norm,
                sigma_min,
            });
        }
        if track.count == 0 {
            return Err(err(2, "no rows after the header".into()));
        }
        Ok(track)
    }
}

/// What a replay shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// The perspective view and the three orthographic views, 2 × 2.
    Quad,
    /// Perspective, from the front right, above.
    Perspective,
    /// Orthographic along +y: x to the right, z up.
    Front,
    /// Orthographic along −x: y to the right, z up.
    Side,
    /// Orthographic from above: x to the right, y up.
    Top,
}

impl View {
    fn title(self) -> &'static str {
        match self {
            View::Quad | View::Perspective => "perspective",
            View::Front => "front (x right, z up)",
            View::Side => "side (y right, z up)",
            View::Top => "top (x right, y up)",
        }
    }
}

/// How a replay is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// Image width `[px]`.
    pub width: u32,
    /// Image height `[px]`.
    pub height: u32,
    /// The view(s).
    pub view: View,
    /// Frames per second of the GIF.
    pub fps: f64,
    /// Longest playing time `[s]`: a longer run is sped up to fit.
    pub max_seconds: f64,
    /// Shown in the header (the run's name).
    pub title: String,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            width: 640,
            height: 480,
            view: View::Quad,
            fps: 25.0,
            max_seconds: 15.0,
            title: String::new(),
        }
    }
}

impl ReplayOptions {
    fn check(&self) -> Result<(), ReplayError> {
        if !(160..=4096).contains(&self.width) || !(120..=4096).contains(&self.height) {
            return Err(ReplayError::Options(format!(
                "replay size {}x{}: expected 160..4096 x 120..4096 pixels",
                self.width, self.height
            )));
        }
        if !(self.fps.is_finite() && (1.0..=100.0).contains(&self.fps)) {
            return Err(ReplayError::Options(format!(
                "replay fps {}: expected 1 to 100",
                self.fps
            )));
        }
        if !(self.max_seconds.is_finite() && self.max_seconds > 0.0) {
            return Err(ReplayError::Options(format!(
                "replay length {} s: expected > 0",
                self.max_seconds
            )));
        }
        Ok(())
    }
}

/// The drawing's colours.
pub mod colors {
    use plotters::style::RGBColor;
    /// Background.
    pub const BACKGROUND: RGBColor = RGBColor(255, 255, 255);
    /// Panel borders.
    pub const BORDER: RGBColor = RGBColor(190, 190, 190);
    /// Grid lines.
    pub const GRID: RGBColor = RGBColor(228, 228, 228);
    /// Text.
    pub const TEXT: RGBColor = RGBColor(40, 40, 40);
    /// Link segments.
    pub const LINK: RGBColor = RGBColor(70, 70, 70);
    /// Joint markers (one per joint frame origin).
    pub const JOINT: RGBColor = RGBColor(255, 140, 0);
    /// Joint axes (through the markers).
    pub const JOINT_AXIS: RGBColor = RGBColor(150, 80, 0);
    /// The robot's base.
    pub const BASE: RGBColor = RGBColor(120, 120, 120);
    /// The tool's path.
    pub const TOOL_TRAIL: RGBColor = RGBColor(40, 110, 200);
    /// The target's ring.
    pub const TARGET: RGBColor = RGBColor(200, 30, 150);
    /// The target's path.
    pub const TARGET_TRAIL: RGBColor = RGBColor(240, 160, 215);
    /// x axes.
    pub const AXIS_X: RGBColor = RGBColor(220, 40, 30);
    /// y axes.
    pub const AXIS_Y: RGBColor = RGBColor(30, 160, 50);
    /// z axes.
    pub const AXIS_Z: RGBColor = RGBColor(30, 60, 230);
    /// Every colour above.
    pub const ALL: [RGBColor; 14] = [
        BACKGROUND,
        BORDER,
        GRID,
        TEXT,
        LINK,
        JOINT,
        JOINT_AXIS,
        BASE,
        TOOL_TRAIL,
        TARGET,
        TARGET_TRAIL,
        AXIS_X,
        AXIS_Y,
        AXIS_Z,
    ];
}

#[derive(Debug, Clone)]
enum Proj {
    /// Screen coordinates (a, b) = (p·h, p·v).
    Ortho { h: Vector3<f64>, v: Vector3<f64> },
    /// Pinhole camera at `eye`.
    Persp {
        eye: Vector3<f64>,
        right: Vector3<f64>,
        up: Vector3<f64>,
        fwd: Vector3<f64>,
    },
}

impl Proj {
    /// Unscaled screen coordinates, b up.
    fn raw(&self, p: &Vector3<f64>) -> (f64, f64) {
        match self {
            Proj::Ortho { h, v } => (p.dot(h), p.dot(v)),
            Proj::Persp {
                eye,
                right,
                up,
                fwd,
            } => {
                let d = p - eye;
                let z = d.dot(fwd).max(1e-6);
                (d.dot(right) / z, d.dot(up) / z)
            }
        }
    }
}

/// One panel of the image: a view with a projection fixed for the whole replay.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Which view.
    pub view: View,
    /// Left edge `[px]`.
    pub x: i32,
    /// Top edge `[px]`.
    pub y: i32,
    /// Width `[px]`.
    pub w: i32,
    /// Height `[px]`.
    pub h: i32,
    proj: Proj,
    scale: f64,
    cx: f64,
    cy: f64,
    grid: f64,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

impl Panel {
    /// Pixel position (x right, y down, image coordinates) of the point `p` (base frame `[m]`).
    pub fn project_f(&self, p: &Vector3<f64>) -> (f64, f64) {
        let (a, b) = self.proj.raw(p);
        (self.cx + self.scale * a, self.cy - self.scale * b)
    }

    /// [`Panel::project_f`] rounded to the pixel the drawing uses.
    pub fn project(&self, p: &Vector3<f64>) -> (i32, i32) {
        let (x, y) = self.project_f(p);
        (x.round() as i32, y.round() as i32)
    }
}

/// Height of the header strip (time, |e|, title) `[px]`.
const HEADER: i32 = 18;
/// Panel title strip `[px]`.
const TITLE: i32 = 15;
const MARGIN: i32 = 6;

/// The points of the stick figure at `q`: the base origin, each movable joint's frame origin
/// (from `data` after forward kinematics) and the tool point; and the tool's orientation.
pub fn stick_figure(
    model: &Model,
    data: &mut Data,
    q: &[f64],
) -> Option<(Vec<Vector3<f64>>, Rotation3<f64>)> {
    forward_kinematics(model, data, q).ok()?;
    let n = model.nq();
    let mut pts = Vec::with_capacity(n + 2);
    pts.push(Vector3::zeros());
    for i in 0..n {
        pts.push(data.world_from_joint(i).translation.vector);
    }
    pts.push(data.tool_position());
    Some((pts, data.world_from_tool().rotation))
}

struct Figure {
    /// Base, joints, tool.
    points: Vec<Vector3<f64>>,
    /// Each joint's axis (unit, base frame).
    joint_axes: Vec<Vector3<f64>>,
    tool_rot: Rotation3<f64>,
}

/// Receives each drawn frame: its number and its RGB pixels.
type FrameSink<'a> = dyn FnMut(usize, &[u8]) -> Result<(), ReplayError> + 'a;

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
    samples: Vec<ReplaySample>,
    figures: Vec<Figure>,
    panels: Vec<Panel>,
    opts: ReplayOptions,
    axis_len: f64,
    speedup: f64,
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
        let mut prev = vec![0u8; w * h * 3];
        let mut sub = Vec::with_capacity(w * h);
        let mut coded = Vec::with_capacity(w * h / 4);
        let mut lzw = lzw::Lzw::new();
        let last = times.len() - 1;
        self.render(path, &times, &mut |k, rgb| {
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
                let (x0, y0, x1, y1) = changed_box(rgb, &prev, w, h, 3);
                sub.clear();
                if x1 < x0 {
                    sub.push(TRANSPARENT);
                } else {
                    for y in y0..=y1 {
                        let row = 3 * (y * w + x0)..3 * (y * w + x1 + 1);
                        let (a, b) = (&rgb[row.clone()], &prev[row]);
                        for (pa, pb) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
                            sub.push(if pa == pb {
                                TRANSPARENT
                            } else {
                                quant.index([pa[0], pa[1], pa[2]])
                            });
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
            prev.copy_from_slice(rgb);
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
        self.render(path, &[t], &mut |_, rgb| {
            out = write_png(path, rgb, self.opts.width, self.opts.height);
            Ok(())
        })?;
        out
    }

    /// Write every frame of the GIF as `dir/frame_NNNN.png`. Returns the number of frames.
    pub fn write_frames_png(&self, dir: &Path) -> Result<usize, ReplayError> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let times = self.frame_times();
        self.render(dir, &times, &mut |k, rgb| {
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
    fn render(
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
        // robot, the target and the header text on top.
        let mut background = vec![255u8; (w * h * 3) as usize];
        self.draw_static(&mut background, w, h).map_err(draw_err)?;
        let mut frame = background.clone();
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
            frame.copy_from_slice(&background);
            self.draw_dynamic(&mut frame, w, h, k, t)
                .map_err(draw_err)?;
            emit(f, &frame)?;
        }
        Ok(())
    }

    fn draw_static(&self, buf: &mut [u8], w: u32, h: u32) -> Result<(), String> {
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
    fn draw_trails(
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

    fn draw_dynamic(&self, buf: &mut [u8], w: u32, h: u32, k: usize, t: f64) -> Result<(), String> {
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
        let font = ("sans-serif", 12).into_font().color(&colors::TEXT);
        root.draw(&Text::new(text, (4, 3), font)).map_err(e)?;
        Ok(())
    }
}

/// A drawing area on an RGB buffer of `w × h`.
fn canvas(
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
fn grid_step(extent: f64) -> f64 {
    [0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0]
        .into_iter()
        .find(|g| extent / g <= 10.0)
        .unwrap_or(10.0)
}

/// Place the panels and fit each projection to the box `lo..hi` (the orthographic views share
/// one scale).
fn layout(opts: &ReplayOptions, lo: &Vector3<f64>, hi: &Vector3<f64>) -> Vec<Panel> {
    let (w, h) = (opts.width as i32, opts.height as i32);
    let views: Vec<(View, i32, i32, i32, i32)> = match opts.view {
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
    };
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
    let mut panels: Vec<Panel> = views
        .into_iter()
        .map(|(view, x, y, pw, ph)| {
            let proj = match view {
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
            };
            let mut p = Panel {
                view,
                x,
                y,
                w: pw,
                h: ph,
                proj,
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
        // centre the box's projection in the panel's drawing area
        let (mut a0, mut a1, mut b0, mut b1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for c in &corners {
            let (a, b) = p.proj.raw(c);
            a0 = a0.min(a);
            a1 = a1.max(a);
            b0 = b0.min(b);
            b1 = b1.max(b);
        }
        let (ax, ay, aw, ah) = drawing_area(p);
        p.cx = ax + aw / 2.0 - p.scale * (a0 + a1) / 2.0;
        p.cy = ay + ah / 2.0 + p.scale * (b0 + b1) / 2.0;
    }
    panels
}

/// The part of a panel the scene is fitted into: (x, y, w, h) `[px]`.
fn drawing_area(p: &Panel) -> (f64, f64, f64, f64) {
    (
        (p.x + MARGIN) as f64,
        (p.y + TITLE + MARGIN) as f64,
        (p.w - 2 * MARGIN).max(1) as f64,
        (p.h - TITLE - 2 * MARGIN).max(1) as f64,
    )
}

/// The largest scale at which the projected corners fit the panel's drawing area.
fn fit_scale(p: &Panel, corners: &[Vector3<f64>]) -> f64 {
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
    let (_, _, aw, ah) = drawing_area(p);
    (aw / (a1 - a0).max(1e-9)).min(ah / (b1 - b0).max(1e-9))
}

/// The GIF's index for "unchanged since the last frame".
const TRANSPARENT: u8 = 255;

/// The fixed palette: the drawing's colours, their blends with white (anti-aliased edges), a
/// grey ramp (text) and a 5 × 5 × 5 colour cube for everything else.
struct Palette {
    colors: Vec<[u8; 3]>,
    exact: usize,
}

impl Palette {
    fn new() -> Palette {
        let mut colors: Vec<[u8; 3]> = colors::ALL.iter().map(|c| [c.0, c.1, c.2]).collect();
        let exact = colors.len();
        for c in colors::ALL.iter().skip(1) {
            for a in [0.25, 0.5, 0.75] {
                let mix = |v: u8| (v as f64 * a + 255.0 * (1.0 - a)).round() as u8;
                colors.push([mix(c.0), mix(c.1), mix(c.2)]);
            }
        }
        for i in 0..=16u32 {
            let v = (i * 255 / 16) as u8;
            colors.push([v, v, v]);
        }
        for r in 0..5u32 {
            for g in 0..5u32 {
                for b in 0..5u32 {
                    let l = |v: u32| (v * 255 / 4) as u8;
                    colors.push([l(r), l(g), l(b)]);
                }
            }
        }
        debug_assert!(colors.len() < 255);
        Palette { colors, exact }
    }

    /// 256 × RGB, index 255 the transparent one.
    fn flat(&self) -> Vec<u8> {
        let mut v = vec![0u8; 256 * 3];
        for (i, c) in self.colors.iter().enumerate() {
            v[3 * i..3 * i + 3].copy_from_slice(c);
        }
        v
    }

    fn nearest(&self, c: [u8; 3]) -> u8 {
        if let Some(i) = self.colors[..self.exact].iter().position(|&e| e == c) {
            return i as u8;
        }
        let d = |e: &[u8; 3]| {
            (0..3)
                .map(|k| (e[k] as i32 - c[k] as i32).pow(2))
                .sum::<i32>()
        };
        let mut best = 0;
        for (i, e) in self.colors.iter().enumerate() {
            if d(e) < d(&self.colors[best]) {
                best = i;
            }
        }
        best as u8
    }

    fn quantizer(self) -> Quantizer {
        Quantizer {
            palette: self,
            table: vec![TRANSPARENT; 1 << 15],
        }
    }
}

/// RGB → palette index through a table of 5 bits per channel, filled as colours are seen; the
/// drawing's own colours map to themselves exactly.
struct Quantizer {
    palette: Palette,
    table: Vec<u8>,
}

impl Quantizer {
    fn index(&mut self, c: [u8; 3]) -> u8 {
        let bin = ((c[0] as usize >> 3) << 10) | ((c[1] as usize >> 3) << 5) | (c[2] as usize >> 3);
        let i = self.table[bin];
        if i != TRANSPARENT {
            return i;
        }
        // a drawing colour if one falls in the bin (they fall in distinct bins, see the test),
        // else the palette colour nearest to the bin's centre
        let exact = colors::ALL
            .iter()
            .position(|e| (e.0 >> 3, e.1 >> 3, e.2 >> 3) == (c[0] >> 3, c[1] >> 3, c[2] >> 3));
        let i = match exact {
            Some(i) => i as u8,
            None => self
                .palette
                .nearest([(c[0] & !7) | 4, (c[1] & !7) | 4, (c[2] & !7) | 4]),
        };
        self.table[bin] = i;
        i
    }

    fn map(&mut self, rgb: &[u8], out: &mut [u8]) {
        for (px, o) in rgb.chunks_exact(3).zip(out.iter_mut()) {
            *o = self.index([px[0], px[1], px[2]]);
        }
    }
}

/// Bounding box (x0, y0, x1, y1), inclusive, of the pixels (`bpp` bytes each) that differ
/// between two `w × h` images; x1 < x0 if none.
fn changed_box(a: &[u8], b: &[u8], w: usize, h: usize, bpp: usize) -> (usize, usize, usize, usize) {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    let stride = w * bpp;
    for y in 0..h {
        let (ra, rb) = (
            &a[y * stride..(y + 1) * stride],
            &b[y * stride..(y + 1) * stride],
        );
        if ra == rb {
            continue;
        }
        let first = ra.iter().zip(rb).position(|(p, q)| p != q).unwrap_or(0);
        let last = stride
            - 1
            - ra.iter()
                .rev()
                .zip(rb.iter().rev())
                .position(|(p, q)| p != q)
                .unwrap_or(0);
        x0 = x0.min(first / bpp);
        x1 = x1.max(last / bpp);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if y0 == h {
        (1, 0, 0, 0)
    } else {
        (x0, y0, x1, y1)
    }
}

fn write_png(path: &Path, rgb: &[u8], w: u32, h: u32) -> Result<(), ReplayError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let png_err = |e: png::EncodingError| ReplayError::Draw {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_drawing_colour_is_exact_in_the_palette() {
        let p = Palette::new();
        let flat = p.flat();
        let mut q = Palette::new().quantizer();
        for c in colors::ALL {
            let i = q.index([c.0, c.1, c.2]) as usize;
            assert_eq!(&flat[3 * i..3 * i + 3], &[c.0, c.1, c.2]);
            assert_ne!(i, TRANSPARENT as usize);
        }
    }

    #[test]
    fn the_track_keeps_the_latest_sample_and_bounded_memory() {
        let mut t = ReplayTrack::new(1, 10);
        for i in 0..1001 {
            t.push(ReplaySample {
                t: i as f64,
                q: [0.0; MAX_DOF],
                target: None,
                target_orientation: None,
                e_norm: None,
                sigma_min: None,
            });
        }
        let s = t.samples();
        assert!(s.len() <= 21, "{}", s.len());
        assert_eq!(s[0].t, 0.0);
        assert_eq!(s[s.len() - 1].t, 1000.0);
        assert!(s.windows(2).all(|w| w[0].t < w[1].t));
    }

    #[test]
    fn changed_box_finds_the_differing_pixels() {
        let a = vec![0u8; 12];
        let mut b = a.clone();
        let none = changed_box(&a, &b, 4, 3, 1);
        assert!(none.2 < none.0);
        b[5] = 1; // (1, 1)
        b[10] = 1; // (2, 2)
        assert_eq!(changed_box(&a, &b, 4, 3, 1), (1, 1, 2, 2));
        assert_eq!(changed_box(&a, &b, 2, 2, 3), (1, 0, 1, 1));
    }
}
