//! Scenario files (TOML): robot, target law, initial condition, controller, drive, simulation.
//! Every key is documented with an example in `docs/scenario.md`.
//!
//! One module per section of the file: each holds the section as written (serde) and the
//! function that checks and resolves it; [`Scenario::from_str`] parses the file and resolves
//! the sections in a fixed order (the first error found is the one reported).

use std::ops::Range;
use std::path::{Path, PathBuf};

use pursuit_core::control::controller::ControllerParams;
use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::tracking::PursuitFeedback;
use pursuit_core::tomlx::{describe_path, num, TomlIndex};
use pursuit_core::{Model, MAX_DOF};
use serde::Deserialize;
use toml::Spanned;

use crate::target_law::TargetLaw;

mod controller;
mod drive;
mod initial;
mod lambda;
mod limits;
mod measured;
mod robot;
mod sim;
mod target;

pub use controller::{Hold, Velocity, MAX_RAMP};
pub use lambda::LambdaBounds;

/// A scenario error: file, line (0 if unknown) and what is wrong, naming the key.
#[derive(Debug, thiserror::Error)]
#[error("{}", self.render())]
#[non_exhaustive]
pub struct ScenarioError {
    /// Scenario file.
    pub path: String,
    /// 1-based line, 0 if unknown.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl ScenarioError {
    fn render(&self) -> String {
        if self.line > 0 {
            format!("{}:{}: {}", self.path, self.line, self.message)
        } else {
            format!("{}: {}", self.path, self.message)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Physical ranges of the keys (docs/scenario.md, "Ranges").

/// Most integration steps (`duration / step`) or controller ticks (`duration / period`) of one
/// run: 10⁸ (≈ 5.6 h at the default step of 0.2 ms; a run of 10⁸ RK4 steps takes minutes).
pub const MAX_STEPS: f64 = 1e8;
/// Longest simulated duration `[s]` (a day).
pub const MAX_DURATION: f64 = 86_400.0;
/// Largest ξ of the error dynamics: beyond 10 the reference dynamics is a first-order lag.
pub const MAX_XI: f64 = 10.0;
/// Largest λ `[1/s]` (fixed value, adaptive bounds, initial, preferred). λ is the natural
/// frequency of the error dynamics `ë + 2ξλė + λ²e = 0`; at 1000 1/s the error settles in
/// milliseconds, far faster than any arm's drives follow (their bandwidths are tens of rad/s;
/// `docs/stability.md`), and λ² multiplies the error in the commanded acceleration.
pub const MAX_LAMBDA: f64 = 1000.0;
/// Largest λ rate `[1/s²]` of the adaptive tuner (λ may cross its whole range in 1 ms).
pub const MAX_LAMBDA_RATE: f64 = 1e6;
/// The drive's time constant must span at least this many integration steps.
pub const DRIVE_T_STEPS: f64 = 10.0;
/// Largest drive time constant `[s]`.
pub const MAX_DRIVE_T: f64 = 10.0;
/// Largest drive damping ratio.
pub const MAX_DRIVE_ZETA: f64 = 10.0;
/// Largest tool offset component `[m]`.
pub const MAX_TOOL_OFFSET: f64 = 10.0;
/// Farthest start of the target from the robot's base `[m]`.
pub const MAX_TARGET_DISTANCE: f64 = 1e4;
/// Largest initial offset component `[m]`.
pub const MAX_OFFSET: f64 = 100.0;

// ---------------------------------------------------------------------------------------------
// The file as written.

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct File {
    robot: robot::RobotSection,
    target: target::TargetSection,
    measurement: Option<Spanned<crate::measurement::MeasurementParams>>,
    estimator: Option<Spanned<measured::EstimatorSection>>,
    conveyor: Option<Spanned<crate::measurement::ConveyorParams>>,
    #[serde(default)]
    initial: initial::InitialSection,
    #[serde(default)]
    controller: controller::ControllerSection,
    #[serde(default)]
    drive: drive::DriveSection,
    #[serde(default)]
    sim: sim::SimSection,
    #[serde(default)]
    limits: limits::LimitsSection,
}

// ---------------------------------------------------------------------------------------------
// The resolved scenario.

/// Where the target's motion comes from.
pub enum TargetSource {
    /// A law known to the simulator (expressions or samples).
    Law(TargetLaw),
}

/// Simulation mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// The paper's model: the law inside the right-hand side of a fixed-step RK4, every stage.
    Continuous,
    /// A controller every `period` seconds, zero-order hold, `delay` ticks between measurement
    /// and command; the plant by RK4 at a step ≤ period.
    Discrete {
        /// Controller period `[s]`.
        period: f64,
        /// Delay `[ticks]`.
        delay: usize,
        /// What is held between ticks.
        hold: Hold,
        /// Where the controller's `q̇` comes from.
        velocity: Velocity,
    },
}

/// A fully resolved, validated scenario.
pub struct Scenario {
    /// Name (file stem or given).
    pub name: String,
    /// The robot.
    pub model: Model,
    /// The target.
    pub target: TargetSource,
    /// Measured-target mode (`[measurement]`, `[estimator]`, `law = "servo-baseline"`): the
    /// controller sees only the estimate. `None`: the controller is given the true target.
    pub measured: Option<crate::measured::MeasuredSetup>,
    /// Initial joint positions `[rad]`.
    pub q0: Vec<f64>,
    /// Initial joint velocities `[rad/s]`.
    pub qd0: Vec<f64>,
    /// Controller parameters.
    pub controller: ControllerParams,
    /// Drive model.
    pub drive: DriveParams,
    /// `[drive] compensate`: the drive model whose inverse shapes the command to the drives
    /// ([`ProgramSegment::compensated`](pursuit_core::plant::ProgramSegment::compensated));
    /// `None`: the program is commanded as it is.
    pub drive_compensation: Option<DriveParams>,
    /// Mode.
    pub mode: Mode,
    /// Duration `[s]`.
    pub duration: f64,
    /// Integration step `[s]`.
    pub step: f64,
    /// Trace sample interval `[s]`.
    pub trace_every: f64,
    /// Settling threshold on |e| `[m]`.
    pub settle_threshold: f64,
    /// Start of the RMS window `[s]` (`None`: from the settling time).
    pub rms_from: Option<f64>,
    /// λ bounds resolved from `"auto"` (`None` if no λ key is `"auto"`).
    pub lambda_bounds: Option<LambdaBounds>,
}

/// Everything a scenario needs besides the file: a robot override (CLI) and the directory
/// relative paths resolve against.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Directory for relative paths (the scenario file's directory).
    pub base_dir: PathBuf,
}

impl Scenario {
    /// `feedback` with the lead of `[controller] feedback = "program"` resolved from the
    /// drives, as every runner of the scenario takes it (the simulation, `pursuit live`, the
    /// RSI server): the estimate ahead by the drives' velocity lag (the largest `2ζT` of the
    /// joints; 0 on ideal drives), or by nothing with `[drive] compensate` (no lag left). A
    /// lead already given, and measured feedback, are returned as they are.
    pub fn resolve_feedback(&self, feedback: PursuitFeedback) -> PursuitFeedback {
        if feedback != (PursuitFeedback::Program { lead: None }) {
            return feedback;
        }
        let lead = match self.drive_compensation {
            Some(_) => 0.0,
            None => self.drive.velocity_lag(self.model.nq()),
        };
        PursuitFeedback::Program { lead: Some(lead) }
    }

    /// Read and resolve a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let display = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            path: display.clone(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let name = path
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        Scenario::from_str(&text, &display, &name, &LoadOptions { base_dir })
    }

    /// Resolve a scenario from TOML text; `source` names it in errors.
    pub fn from_str(
        text: &str,
        source: &str,
        name: &str,
        opts: &LoadOptions,
    ) -> Result<Scenario, ScenarioError> {
        let file: File = toml::from_str(text).map_err(|e| {
            let (line, message) = pursuit_core::toml_error_context(text, &e);
            ScenarioError {
                path: source.to_string(),
                line,
                message,
            }
        })?;
        // No key takes inf or NaN (TOML's `nan`, `inf`, `-inf`): refused wherever they occur.
        let index = TomlIndex::parse(text).unwrap_or_default();
        if let Some((line, path, raw)) = index.first_non_finite(text) {
            return Err(ScenarioError {
                path: source.to_string(),
                line,
                message: format!("{}: {raw} is not a finite number", describe_path(&path)),
            });
        }
        let cx = Ctx {
            text,
            index: &index,
            source,
            opts,
        };
        resolve(file, &cx, name)
    }
}

// ---------------------------------------------------------------------------------------------
// Resolution.

/// What the section resolvers share: the text and the parser's spans of its keys (for the
/// lines of errors), the source's name and the load options.
struct Ctx<'a> {
    text: &'a str,
    index: &'a TomlIndex,
    source: &'a str,
    opts: &'a LoadOptions,
}

impl Ctx<'_> {
    /// An error at the byte span `span` (line 0 without one).
    fn err_at(&self, span: Option<Range<usize>>, message: String) -> ScenarioError {
        ScenarioError {
            path: self.source.to_string(),
            line: span.map_or(0, |s| pursuit_core::line_of(self.text, s.start)),
            message,
        }
    }

    /// An error without a line.
    fn err(&self, message: String) -> ScenarioError {
        self.err_at(None, message)
    }

    /// An error at the key `path` (dotted, e.g. "drive.T"); the line is 0 if it is not written.
    fn at(&self, path: &str, message: String) -> ScenarioError {
        ScenarioError {
            path: self.source.to_string(),
            line: self.index.line(self.text, path),
            message,
        }
    }

    /// An error at the key `path` of a table, or at the table (its span `table`; line 0 without
    /// one) if the key is not written (e.g. a default that does not fit the other keys).
    fn at_key(&self, table: Option<Range<usize>>, path: &str, message: String) -> ScenarioError {
        match self.index.line(self.text, path) {
            0 => self.err_at(table, message),
            line => ScenarioError {
                path: self.source.to_string(),
                line,
                message,
            },
        }
    }

    /// A value in [lo, hi] (both inclusive unless `open_lo`), naming the key and the range.
    fn in_range(
        &self,
        v: f64,
        lo: f64,
        hi: f64,
        open_lo: bool,
        path: &str,
        unit: &str,
    ) -> Result<f64, ScenarioError> {
        let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
        if ok {
            return Ok(v);
        }
        Err(self.at(
            path,
            format!(
                "{}: {} is outside {}{}, {}]{}",
                describe_path(path),
                num(v),
                if open_lo { "(" } else { "[" },
                num(lo),
                num(hi),
                if unit.is_empty() {
                    String::new()
                } else {
                    format!(" {unit}")
                }
            ),
        ))
    }

    /// A file named in the scenario: relative paths against the scenario's directory.
    fn path(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.opts.base_dir.join(p)
        }
    }
}

/// Resolve the sections in order: robot, limits, target, controller, drive, sim, `"auto"` λ,
/// the measured-target keys, the RMS window, the initial condition.
fn resolve(f: File, cx: &Ctx, name: &str) -> Result<Scenario, ScenarioError> {
    let model = robot::model(cx, &f.robot)?;
    let model = limits::apply(cx, &f.limits, model)?;
    let target = target::resolve(cx, &f.target, &model)?;
    let c = &f.controller;
    let mut controller = controller::resolve(cx, c, &f.limits, &model, target.task, &f.sim)?;
    let n = model.nq();
    let drive = drive::resolve(cx, &f.drive, n, f.sim.valid_step())?;
    let sim = sim::resolve(cx, &f.sim)?;
    let mode = c.mode();
    let drive_compensation = drive::compensation(
        cx,
        &f.drive,
        n,
        f.sim.valid_step(),
        &drive,
        matches!(mode, Mode::Discrete { .. }),
    )?;
    let lambda_bounds = controller::auto_lambda(cx, c, &mut controller, &drive, n, mode)?;
    let measured = measured::resolve(cx, &f, &model, &controller, &target.law)?;
    let rms_from = sim::rms_from(cx, &f.sim)?;
    let (q0, qd0) = initial::resolve(cx, &f.initial, &model, &target)?;
    debug_assert!(n <= MAX_DOF);
    Ok(Scenario {
        name: name.to_string(),
        model,
        target: TargetSource::Law(target.law),
        measured,
        q0,
        qd0,
        controller,
        drive,
        drive_compensation,
        mode,
        duration: sim.duration,
        step: sim.step,
        trace_every: sim.trace_every,
        settle_threshold: sim.settle_threshold,
        rms_from,
        lambda_bounds,
    })
}
