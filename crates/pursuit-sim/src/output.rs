//! Run outputs: the streamed trace CSV, decimated series for plots and the replay,
//! summary.json, plots and the replay.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use pursuit_core::Model;

use crate::plot::{write_line_chart, LineChart, PlotError, Series};
use crate::replay::{Replay, ReplayError, ReplayOptions, ReplaySample, ReplayTrack, Written};
use crate::sim::{Sample, Summary, TraceSink};

/// Errors writing outputs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutputError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Plotting failed.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Decimated copies of |e|, φ and λ for plotting (bounded memory: at most ~2·`max_points`).
#[derive(Debug, Clone, Default)]
pub struct PlotSeries {
    /// (t, |e|) `[s, m]`.
    pub e: Vec<(f64, f64)>,
    /// (t, φ) `[s, deg]`.
    pub phi: Vec<(f64, f64)>,
    /// (t, λ) `[s, 1/s]`.
    pub lambda: Vec<(f64, f64)>,
    /// (t, orientation error) `[s, rad]`.
    pub e_rot: Vec<(f64, f64)>,
    every: usize,
    count: usize,
    max_points: usize,
}

impl PlotSeries {
    /// Keep about `max_points` points per series.
    pub fn new(max_points: usize) -> PlotSeries {
        PlotSeries {
            every: 1,
            max_points: max_points.max(10),
            ..PlotSeries::default()
        }
    }

    fn push(&mut self, s: &Sample) {
        if self.count.is_multiple_of(self.every) {
            self.e.push((s.t, s.e_norm));
            if let Some(p) = s.phi_deg {
                self.phi.push((s.t, p));
            }
            self.lambda.push((s.t, s.lambda));
            if let Some(r) = s.e_rot {
                self.e_rot.push((s.t, r));
            }
            if self.e.len() >= 2 * self.max_points {
                // halve: keep every other point, double the stride
                for v in [
                    &mut self.e,
                    &mut self.phi,
                    &mut self.lambda,
                    &mut self.e_rot,
                ] {
                    *v = v.iter().step_by(2).copied().collect();
                }
                self.every *= 2;
            }
        }
        self.count += 1;
    }
}

/// Streams trace rows to `trace.csv` and keeps decimated plot series.
pub struct CsvTrace {
    path: PathBuf,
    out: BufWriter<File>,
    n: usize,
    pose: bool,
    /// The row being formatted.
    line: Vec<u8>,
    digits: zmij::Buffer,
    /// Series for the plots.
    pub series: PlotSeries,
    /// Decimated joint positions and target for the replay.
    pub replay: ReplayTrack,
}

impl CsvTrace {
    /// Create `path` (truncating).
    pub fn create(path: &Path) -> Result<CsvTrace, OutputError> {
        let f = File::create(path).map_err(io_err(path))?;
        Ok(CsvTrace {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 16, f),
            n: 0,
            pose: false,
            line: Vec::with_capacity(1024),
            digits: zmij::Buffer::new(),
            series: PlotSeries::new(2000),
            replay: ReplayTrack::new(0, 2000),
        })
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Shortest round-trip formatting of an f64, byte for byte as Rust's Display writes it, appended
/// to `out`; a value that is not finite is written as an empty cell (undefined: φ while
/// undefined, σ_min before a discrete run's first tick, anything after a non-finite
/// divergence), never as `inf`/`NaN`.
///
/// The digits come from `zmij` (Schubfach; several times faster than `core::fmt`): both give the shortest
/// digits that round-trip, the closest to the value; they differ only when the value lies
/// exactly halfway between two such (Display rounds the tie up, zmij to even), and then, or
/// when zmij would use an exponent, Display itself writes the value.
pub(crate) fn push_num(out: &mut Vec<u8>, v: f64, buf: &mut zmij::Buffer) {
    if !v.is_finite() {
        return;
    }
    let s = buf.format_finite(v).as_bytes();
    // zmij writes integers as "1234.0", Display as "1234"
    let s = s.strip_suffix(b".0").unwrap_or(s);
    let frac = s
        .iter()
        .position(|&c| c == b'.')
        .map_or(0, |p| s.len() - p - 1);
    // an exponent ("e-308" at most) ends the text
    let exponent = s[s.len().saturating_sub(5)..].contains(&b'e');
    if exponent || halfway_possible(v, frac) {
        // infallible: writing to a Vec
        let _ = write!(out, "{v}");
    } else {
        out.extend_from_slice(s);
    }
}

/// Whether shortest digits with `frac` fractional digits (0 for an integer) could be a tie:
/// `v = M·2^E` with M odd has an exact decimal expansion ending in a 5 at the digit 10^E, so the
/// value can lie halfway between two candidates only at the digit 10^(E+1), and only if E < 0.
fn halfway_possible(v: f64, frac: usize) -> bool {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i64;
    let m = bits & ((1u64 << 52) - 1);
    let (mant, e) = if biased == 0 {
        (m, -1074)
    } else {
        (m | (1u64 << 52), biased - 1075)
    };
    if mant == 0 {
        return false;
    }
    let e = e + i64::from(mant.trailing_zeros());
    e < 0 && frac as i64 == -(e + 1)
}

/// The columns of trace.csv for `n` joints (`pose`: a 6-D task, with `e_rot`), in order.
pub fn trace_columns(n: usize, pose: bool) -> Vec<String> {
    let mut cols: Vec<String> = ["t", "e_norm", "phi_deg", "lambda"]
        .map(String::from)
        .to_vec();
    if pose {
        cols.push("e_rot".into());
    }
    for p in ["q", "qd", "qdd"] {
        cols.extend((1..=n).map(|i| format!("{p}{i}")));
    }
    cols.extend(
        [
            "target_x",
            "target_y",
            "target_z",
            "tool_x",
            "tool_y",
            "tool_z",
            "sigma_min",
        ]
        .map(String::from),
    );
    cols
}

/// The values of one trace row, in the order of [`trace_columns`]; an undefined value (φ while
/// undefined, no orientation error) is NaN.
pub fn trace_values(s: &Sample, n: usize, pose: bool, mut f: impl FnMut(f64)) {
    f(s.t);
    f(s.e_norm);
    f(s.phi_deg.unwrap_or(f64::NAN));
    f(s.lambda);
    if pose {
        f(s.e_rot.unwrap_or(f64::NAN));
    }
    for &v in s.q[..n].iter().chain(&s.qd[..n]).chain(&s.qdd[..n]) {
        f(v);
    }
    for &v in s.target.iter().chain(s.tool.iter()) {
        f(v);
    }
    f(s.sigma_min);
}

impl TraceSink for CsvTrace {
    fn begin(&mut self, model: &Model, pose_task: bool) -> std::io::Result<()> {
        self.n = model.nq();
        self.pose = pose_task;
        self.replay.reset(self.n);
        let cols = trace_columns(self.n, pose_task);
        writeln!(self.out, "{}", cols.join(","))
    }

    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        self.series.push(s);
        self.replay.push(ReplaySample {
            t: s.t,
            q: s.q,
            target: Some(s.target),
            target_orientation: self.pose.then_some(s.target_orientation),
            e_norm: Some(s.e_norm),
            sigma_min: Some(s.sigma_min),
        });
        let (line, digits) = (&mut self.line, &mut self.digits);
        line.clear();
        let mut first = true;
        trace_values(s, self.n, self.pose, |v| {
            if !std::mem::take(&mut first) {
                line.push(b',');
            }
            push_num(line, v, digits);
        });
        line.push(b'\n');
        self.out.write_all(line)
    }

    fn end(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Write `value` as pretty JSON to `path`.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> Result<(), OutputError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| OutputError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(path, text + "\n").map_err(io_err(path))
}

/// Plots of one run: |e|(t), φ(t), λ(t) (and the orientation error for pose tasks).
pub fn write_run_plots(dir: &Path, title: &str, s: &PlotSeries) -> Result<(), OutputError> {
    let chart = |name: &str, y: &str, pts: &[(f64, f64)]| -> Result<(), OutputError> {
        write_line_chart(
            &dir.join(name),
            &LineChart {
                title: format!("{title}: {y}"),
                x_label: "t [s]".into(),
                y_label: y.into(),
                series: vec![Series {
                    label: String::new(),
                    points: pts,
                }],
                y_range: None,
            },
        )?;
        Ok(())
    };
    chart("error", "|e| [m]", &s.e)?;
    chart("phi", "φ [deg]", &s.phi)?;
    chart("lambda", "λ [1/s]", &s.lambda)?;
    if !s.e_rot.is_empty() {
        chart("orientation_error", "orientation error [rad]", &s.e_rot)?;
    }
    Ok(())
}

/// What a run writes besides trace.csv, summary.json and the plots.
#[derive(Debug, Clone)]
pub struct RunOutputs {
    /// The replay (`replay.gif`), drawn after the run; `None`: no replay.
    pub replay: Option<ReplayOptions>,
    /// Also every frame of the replay as `replay_frames/frame_NNNN.png`.
    pub frames: bool,
    /// Also the frame at this time as `replay_t<T>.png` `[s]`.
    pub still_at: Option<f64>,
}

impl Default for RunOutputs {
    fn default() -> Self {
        RunOutputs {
            replay: Some(ReplayOptions::default()),
            frames: false,
            still_at: None,
        }
    }
}

/// Run a scenario into `dir`: trace.csv, summary.json, plots and `replay.gif`. Returns the
/// summary.
pub fn run_to_dir(scenario: &crate::scenario::Scenario, dir: &Path) -> Result<Summary, RunError> {
    Ok(run_to_dir_with(scenario, dir, &RunOutputs::default())?.0)
}

/// [`run_to_dir`] with the replay's options; also says what the replay wrote (`replay.gif`,
/// `replay_frames/`, `replay_t<T>.png`).
pub fn run_to_dir_with(
    scenario: &crate::scenario::Scenario,
    dir: &Path,
    outputs: &RunOutputs,
) -> Result<(Summary, Option<Written>), RunError> {
    if let Some(t) = outputs.still_at {
        if !(t.is_finite() && (0.0..=scenario.duration).contains(&t)) {
            return Err(RunError::Replay(ReplayError::Options(format!(
                "--at {t}: outside the run (0 to {} s)",
                scenario.duration
            ))));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| OutputError::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let mut trace = CsvTrace::create(&dir.join("trace.csv"))?;
    let summary = crate::sim::run(scenario, &mut trace)?;
    write_json(&dir.join("summary.json"), &summary)?;
    write_run_plots(dir, &scenario.name, &trace.series)?;
    if let Some(opts) = &outputs.replay {
        let opts = ReplayOptions {
            title: if opts.title.is_empty() {
                scenario.name.clone()
            } else {
                opts.title.clone()
            },
            ..opts.clone()
        };
        let replay = Replay::new(&scenario.model, &trace.replay.samples(), &opts)?;
        let written = replay.write(&dir.join("replay.gif"), outputs.frames, outputs.still_at)?;
        return Ok((summary, Some(written)));
    }
    Ok((summary, None))
}

/// Errors of a run with outputs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// Writing outputs.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The simulation.
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    /// Drawing the replay.
    #[error(transparent)]
    Replay(#[from] ReplayError),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn both(v: f64, buf: &mut zmij::Buffer) -> (String, String) {
        let mut out = Vec::new();
        push_num(&mut out, v, buf);
        (String::from_utf8(out).unwrap(), format!("{v}"))
    }

    /// `push_num` writes what Display writes: integers, signed zeros, exponents' ranges, the
    /// halfway ties (where zmij alone would round to even) and a million pseudo-random values.
    #[test]
    fn push_num_is_display() {
        let mut buf = zmij::Buffer::new();
        let fixed = [
            0.0,
            -0.0,
            1.0,
            -2.5,
            1e15,
            1e16,
            1e17,
            1e-5,
            1e-7,
            123456789012345680.0,
            5e-324,
            f64::MAX,
            f64::MIN_POSITIVE,
            201409170638417.13,
            881490291707823.3,
        ];
        for v in fixed {
            let (a, b) = both(v, &mut buf);
            assert_eq!(a, b, "{v:e}");
        }
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..1_000_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = match i % 4 {
                0 => f64::from_bits(x),
                1 => (x >> 11) as f64 / 2f64.powi((x % 64) as i32),
                2 => ((x % 2_000_000) as f64 - 1e6) * 1e-6,
                _ => ((x >> 12) as f64 / (1u64 << 52) as f64 - 0.5) * 7.0,
            };
            if v.is_finite() {
                let (a, b) = both(v, &mut buf);
                assert_eq!(a, b, "{v:e}");
            }
        }
        let mut out = Vec::new();
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            push_num(&mut out, v, &mut buf);
        }
        assert!(out.is_empty());
    }
}
