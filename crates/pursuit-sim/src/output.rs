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
            series: PlotSeries::new(2000),
            replay: ReplayTrack::new(0, 2000),
        })
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Shortest round-trip formatting of an f64 (`ryu`-style via Rust's Display); a value that is
/// not finite is written as an empty cell (undefined: φ while undefined, σ_min before a
/// discrete run's first tick, anything after a non-finite divergence), never as `inf`/`NaN`.
fn num(out: &mut impl Write, v: f64) -> std::io::Result<()> {
    if v.is_finite() {
        write!(out, "{v}")
    } else {
        Ok(())
    }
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
        let o = &mut self.out;
        let mut result = Ok(());
        let mut first = true;
        trace_values(s, self.n, self.pose, |v| {
            if result.is_ok() && !std::mem::take(&mut first) {
                result = o.write_all(b",");
            }
            if result.is_ok() {
                result = num(o, v);
            }
        });
        result?;
        o.write_all(b"\n")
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
