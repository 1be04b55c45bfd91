//! Scenario files (TOML): robot, target law, initial condition, controller, drive, simulation.
//! Every key is documented with an example in `docs/scenario.md`.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use pursuit_core::control::controller::{ControllerParams, PhiOn};
use pursuit_core::control::drive::{DriveParams, Servo2};
use pursuit_core::control::lambda::{AdaptiveParams, Coefficients, LambdaPolicy, Selection};
use pursuit_core::control::law::{LawParams, OrientationError, Posture, Task};
use pursuit_core::control::limits::JointLimits;
use pursuit_core::ik::{solve_ik, IkOptions, IkTarget};
use pursuit_core::math::iso_from_xyz_rpy;
use pursuit_core::stability::{
    recommend, LoopParams, Recommendation, Requirements, Sampling, Timing,
};
use pursuit_core::tomlx::{describe_path, num, Exact, TomlIndex};
use pursuit_core::{ChainSpec, LockedJoint, Model, ModelError, MAX_DOF};
use serde::Deserialize;
use toml::Spanned;

use crate::target_law::TargetLaw;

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

/// Physical ranges of the measured-target keys, `(table, key, lower, upper, lower open)`;
/// their own validation (`measurement.rs`, `measured.rs`) checks signs and consistency.
const MEASURED_RANGES: &[(&str, &str, f64, f64, bool)] = &[
    ("measurement", "rate", 0.0, 1e4, true),
    ("measurement", "latency", 0.0, 10.0, false),
    ("measurement", "jitter", 0.0, 10.0, false),
    ("measurement", "noise_pos", 0.0, 1.0, false),
    ("measurement", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("measurement", "start", 0.0, MAX_DURATION, false),
    ("measurement.dropouts", "start", 0.0, MAX_DURATION, false),
    ("measurement.dropouts", "duration", 0.0, MAX_DURATION, true),
    ("estimator", "q", 0.0, 1e6, true),
    ("estimator", "q_rot", 0.0, 1e6, true),
    ("estimator", "noise_pos", 0.0, 1.0, false),
    ("estimator", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("estimator", "gate_chi2", 0.0, 1e6, true),
    ("estimator", "bandwidth", 0.0, 1e4, true),
    ("estimator", "period", 0.0, 10.0, true),
    ("estimator", "gate_sigmas", 0.0, 1e3, true),
    ("estimator", "timeout", 0.0, 3600.0, true),
    ("estimator", "hold", 0.0, 3600.0, false),
    ("estimator", "reacquire_blend", 0.0, 60.0, false),
    ("conveyor", "speed", -100.0, 100.0, false),
    ("conveyor", "encoder_resolution", 0.0, 1.0, true),
    ("conveyor", "encoder_rate", 0.0, 1e6, true),
    ("conveyor", "encoder_latency", 0.0, 10.0, false),
    ("conveyor", "trigger_time", 0.0, MAX_DURATION, false),
    ("conveyor", "camera_latency", 0.0, 10.0, false),
    ("conveyor", "noise_pos", 0.0, 1.0, false),
    ("conveyor", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("conveyor.speed", "mean", -100.0, 100.0, false),
    ("conveyor.speed", "amplitude", -100.0, 100.0, false),
    ("conveyor.speed", "frequency", 0.0, 1e3, false),
    (
        "controller",
        "stop_decel",
        0.0,
        pursuit_core::model::MAX_JOINT_ACCEL,
        true,
    ),
    ("controller", "baseline_gain", 0.0, MAX_LAMBDA, true),
    ("controller", "servo_gain", 0.0, MAX_LAMBDA, true),
];

/// The keys of [`MEASURED_RANGES`] within their ranges, and `[conveyor] direction` of exactly
/// three values.
fn check_measured_ranges(
    text: &str,
    at: &dyn Fn(&str, String) -> ScenarioError,
    upper_only: bool,
) -> Result<(), ScenarioError> {
    let Ok(doc) = toml::from_str::<toml::Table>(text) else {
        return Ok(());
    };
    let number = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    for &(table, key, lo, hi, open_lo) in MEASURED_RANGES {
        // The table (or each table of an array of them, e.g. `dropouts`).
        let mut parts = table.split('.');
        let mut cur: Option<&toml::Value> = parts.next().and_then(|t| doc.get(t));
        for p in parts {
            cur = cur.and_then(|c| c.get(p));
        }
        let tables: Vec<(String, &toml::Value)> = match cur {
            Some(toml::Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, t)| (format!("{table}[{i}]"), t))
                .collect(),
            Some(t) => vec![(table.to_string(), t)],
            None => vec![],
        };
        for (path, t) in tables {
            let Some(v) = t.get(key).and_then(number) else {
                continue;
            };
            let above = if open_lo { v > lo } else { v >= lo };
            let ok = v.is_finite() && (upper_only || above) && v <= hi;
            if !ok {
                let full = format!("{path}.{key}");
                return Err(at(
                    &full,
                    format!(
                        "{}: {} is outside {}{}, {}]",
                        describe_path(&full),
                        num(v),
                        if open_lo { "(" } else { "[" },
                        num(lo),
                        num(hi)
                    ),
                ));
            }
        }
    }
    if let Some(d) = doc
        .get("conveyor")
        .and_then(|c| c.get("direction"))
        .and_then(|d| d.as_array())
    {
        if d.len() != 3 {
            return Err(at(
                "conveyor.direction",
                format!(
                    "[conveyor] direction: invalid length {}, expected exactly 3 values",
                    d.len()
                ),
            ));
        }
    }
    Ok(())
}

/// λ values within (0, [`MAX_LAMBDA`]], the rate within (0, [`MAX_LAMBDA_RATE`]].
fn check_lambda_range(p: &LambdaPolicy) -> Result<(), String> {
    let named: Vec<(&str, f64)> = match p {
        LambdaPolicy::Fixed(v) => vec![("value", *v)],
        LambdaPolicy::Adaptive(a) => vec![
            ("min", a.min),
            ("max", a.max),
            ("initial", a.initial),
            ("preferred", a.preferred),
        ],
    };
    for (k, v) in named {
        if !(v > 0.0 && v <= MAX_LAMBDA) {
            return Err(format!(
                "[controller] lambda.{k}: {} 1/s is outside (0, {MAX_LAMBDA}] 1/s",
                num(v)
            ));
        }
    }
    if let LambdaPolicy::Adaptive(a) = p {
        if !(a.rate > 0.0 && a.rate <= MAX_LAMBDA_RATE) {
            return Err(format!(
                "[controller] lambda.rate: {} 1/s² is outside (0, {MAX_LAMBDA_RATE:e}] 1/s²",
                num(a.rate)
            ));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The file as written.

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct File {
    robot: RobotSection,
    target: TargetSection,
    measurement: Option<Spanned<crate::measurement::MeasurementParams>>,
    estimator: Option<Spanned<crate::measured::EstimatorSection>>,
    conveyor: Option<Spanned<crate::measurement::ConveyorParams>>,
    #[serde(default)]
    initial: InitialSection,
    #[serde(default)]
    controller: ControllerSection,
    #[serde(default)]
    drive: DriveSection,
    #[serde(default)]
    sim: SimSection,
    #[serde(default)]
    limits: LimitsSection,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct LimitsSection {
    #[serde(default = "yes")]
    enforce: bool,
    speed: Option<Spanned<Vec<f64>>>,
    accel: Option<Spanned<Vec<f64>>>,
    position: Option<Spanned<Vec<Exact<f64, 2>>>>,
}

fn yes() -> bool {
    true
}

impl Default for LimitsSection {
    fn default() -> Self {
        LimitsSection {
            enforce: true,
            speed: None,
            accel: None,
            position: None,
        }
    }
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct RobotSection {
    preset: Option<String>,
    urdf: Option<Spanned<String>>,
    dh: Option<Spanned<String>>,
    base: Option<String>,
    tip: Option<String>,
    tool: Option<ToolSection>,
    #[serde(default)]
    lock: toml::Table,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct ToolSection {
    #[serde(default)]
    xyz: Exact<f64, 3>,
    #[serde(default)]
    rpy: Exact<f64, 3>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct TargetSection {
    position: Option<Spanned<Exact<String, 3>>>,
    rpy: Option<Spanned<Exact<String, 3>>>,
    csv: Option<Spanned<String>>,
}

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
struct InitialSection {
    offset: Option<Exact<f64, 3>>,
    rpy_offset: Option<Exact<f64, 3>>,
    q: Option<Spanned<Vec<f64>>>,
    qd: Option<Spanned<Vec<f64>>>,
    guess: Option<Spanned<Vec<f64>>>,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct ControllerSection {
    #[serde(default = "default_xi")]
    xi: f64,
    law: Option<Spanned<crate::measured::LawKey>>,
    baseline_gain: Option<Spanned<f64>>,
    servo_gain: Option<Spanned<f64>>,
    stop_decel: Option<Spanned<f64>>,
    feedback: Option<Spanned<crate::measured::FeedbackKey>>,
    #[serde(default)]
    period: f64,
    #[serde(default)]
    delay: usize,
    #[serde(default)]
    hold: Hold,
    #[serde(default)]
    velocity: Velocity,
    #[serde(default = "default_lambda")]
    lambda: Spanned<LambdaSection>,
    #[serde(default)]
    orientation_error: OrientationErrorKey,
    phi_angular_weight: Option<f64>,
    sigma_threshold: Option<f64>,
    max_damping: Option<f64>,
    max_error: Option<f64>,
    #[serde(default)]
    compensate_delay: bool,
    null_space: Option<Spanned<NullSpaceKey>>,
    null_space_gain: Option<Spanned<f64>>,
    null_space_weights: Option<Spanned<Vec<f64>>>,
    ramp: Option<Spanned<f64>>,
}

/// Longest approach ramp `[controller] ramp` `[s]`.
pub const MAX_RAMP: f64 = 10.0;

fn default_xi() -> f64 {
    0.8
}

fn default_lambda() -> Spanned<LambdaSection> {
    Spanned::new(
        0..0,
        LambdaSection::Fixed {
            value: Bound::Value(12.0),
            min_damping: None,
            settle_time: None,
            settle_band: None,
        },
    )
}

impl Default for ControllerSection {
    fn default() -> Self {
        ControllerSection {
            xi: default_xi(),
            law: None,
            baseline_gain: None,
            servo_gain: None,
            stop_decel: None,
            feedback: None,
            period: 0.0,
            delay: 0,
            hold: Hold::default(),
            velocity: Velocity::default(),
            lambda: default_lambda(),
            orientation_error: OrientationErrorKey::default(),
            phi_angular_weight: None,
            sigma_threshold: None,
            max_damping: None,
            max_error: None,
            compensate_delay: false,
            null_space: None,
            null_space_gain: None,
            null_space_weights: None,
            ramp: None,
        }
    }
}

/// What a discrete controller holds between ticks (`hold = "acceleration" | "position"`): one
/// type shared with the stability analysis, which models exactly the simulator's discrete mode.
pub use pursuit_core::stability::Hold;

/// Where a discrete controller's joint velocity `q̇` comes from.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Velocity {
    /// The actual (drive) velocity, measured with the positions (what a simulation can know).
    #[default]
    Measured,
    /// The backward difference of the last two measured positions over the period,
    /// `(q_k − q_{k−1})/h` (zero at the first tick): what a position-only interface such as
    /// KUKA RSI allows.
    Difference,
    /// The controller's own program velocity `q̇_p` (no velocity feedback).
    Program,
}

/// `[controller] null_space`: the posture objective of the spare joints of a redundant task.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum NullSpaceKey {
    Auto,
    Hold,
    Centre,
    Off,
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "kebab-case")]
enum OrientationErrorKey {
    #[default]
    Log,
    VectorDifference,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(tag = "mode", rename_all = "lowercase", deny_unknown_fields)]
enum LambdaSection {
    Fixed {
        value: Bound,
        min_damping: Option<f64>,
        settle_time: Option<f64>,
        settle_band: Option<f64>,
    },
    Adaptive {
        min: Bound,
        max: Bound,
        min_damping: Option<f64>,
        settle_time: Option<f64>,
        settle_band: Option<f64>,
        rate: f64,
        initial: Option<f64>,
        preferred: Option<f64>,
        #[serde(default)]
        coefficients: CoefficientsKey,
        #[serde(default)]
        selection: SelectionKey,
    },
}

/// A λ given as a number or as `"auto"` (resolved by the stability analysis).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Bound {
    Value(f64),
    Auto,
}

impl Bound {
    fn is_auto(self) -> bool {
        self == Bound::Auto
    }
    /// The value, or `auto` if it is `"auto"`.
    fn or(self, auto: f64) -> f64 {
        match self {
            Bound::Value(v) => v,
            Bound::Auto => auto,
        }
    }
}

impl<'de> Deserialize<'de> for Bound {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Bound, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Bound;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number (1/s) or \"auto\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Bound, E> {
                Ok(Bound::Value(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Bound, E> {
                Ok(Bound::Value(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Bound, E> {
                Ok(Bound::Value(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Bound, E> {
                if v == "auto" {
                    Ok(Bound::Auto)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl LambdaSection {
    /// The keys given as `"auto"`, in the order value, max, min.
    fn auto_keys(&self) -> Vec<&'static str> {
        match self {
            LambdaSection::Fixed { value, .. } => {
                if value.is_auto() {
                    vec!["value"]
                } else {
                    vec![]
                }
            }
            LambdaSection::Adaptive { min, max, .. } => [("max", max), ("min", min)]
                .into_iter()
                .filter(|(_, b)| b.is_auto())
                .map(|(k, _)| k)
                .collect(),
        }
    }

    /// `(min_damping, settle_time, settle_band)` as given.
    fn requirement_keys(&self) -> (Option<f64>, Option<f64>, Option<f64>) {
        match *self {
            LambdaSection::Fixed {
                min_damping,
                settle_time,
                settle_band,
                ..
            }
            | LambdaSection::Adaptive {
                min_damping,
                settle_time,
                settle_band,
                ..
            } => (min_damping, settle_time, settle_band),
        }
    }

    /// The policy, with `"auto"` bounds taken from `rec` (NaN without it).
    fn policy(&self, xi: f64, rec: Option<&Recommendation>) -> LambdaPolicy {
        let auto_max = rec.map_or(f64::NAN, |r| r.lambda_max);
        let auto_min = rec.and_then(|r| r.lambda_min).unwrap_or(f64::NAN);
        match *self {
            LambdaSection::Fixed { value, .. } => LambdaPolicy::Fixed(value.or(auto_max)),
            LambdaSection::Adaptive {
                min,
                max,
                rate,
                initial,
                preferred,
                coefficients,
                selection,
                ..
            } => {
                let (min, max) = (min.or(auto_min), max.or(auto_max));
                let initial = initial.unwrap_or(0.5 * (min + max));
                LambdaPolicy::Adaptive(AdaptiveParams {
                    min,
                    max,
                    rate,
                    initial,
                    preferred: preferred.unwrap_or(initial),
                    xi,
                    coefficients: match coefficients {
                        CoefficientsKey::Exact => Coefficients::Exact,
                        CoefficientsKey::Paper => Coefficients::Paper,
                    },
                    selection: match selection {
                        SelectionKey::Nearest => Selection::Nearest,
                        SelectionKey::Paper => Selection::Paper,
                    },
                    eps: 1e-6,
                })
            }
        }
    }
}

/// λ bounds resolved from `"auto"` by the stability analysis (`docs/stability.md`), as written
/// into summary.json.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct LambdaBounds {
    /// The keys that were `"auto"` (`value`, `max`, `min`).
    pub auto: Vec<String>,
    /// Fixed mode: the λ used `[1/s]`.
    pub value: Option<f64>,
    /// Adaptive mode: λmin used `[1/s]`.
    pub min: Option<f64>,
    /// Adaptive mode: λmax used `[1/s]`.
    pub max: Option<f64>,
    /// Critical λ of the loop (scenario's drives, ξ and controller timing) `[1/s]`.
    pub lambda_crit: f64,
    /// Recommended λmax: least damping ≥ `min_damping` on (0, λmax] `[1/s]`.
    pub lambda_max_recommended: f64,
    /// Recommended λmin for `settle_time` (if required and reachable) `[1/s]`.
    pub lambda_min_recommended: Option<f64>,
    /// Least damping ratio at the recommended λmax.
    pub damping_at_max: f64,
    /// Gain margin at the recommended λmax.
    pub gain_margin_at_max: Option<f64>,
    /// The joint whose drive governs (1-based): the slowest link.
    pub governing_joint: usize,
    /// Its drive's time constant `[s]`.
    #[serde(rename = "governing_drive_T")]
    pub governing_drive_t: f64,
    /// Its drive's damping ratio.
    pub governing_drive_zeta: f64,
    /// The loop analysed: `continuous` or `discrete h = .. ms, d = .., .. hold`.
    pub timing: String,
    /// Requirement: minimum damping ratio.
    pub min_damping: f64,
    /// Requirement: settling time of the initial error `[s]`, if any.
    pub settle_time: Option<f64>,
    /// Requirement: settling band (fraction of the initial error).
    pub settle_band: f64,
    /// Notes of the analysis.
    pub warnings: Vec<String>,
}

/// Resolve the `"auto"` λ keys with the stability analysis of this scenario's loop.
fn resolve_auto_lambda(
    section: &LambdaSection,
    xi: f64,
    drive: &DriveParams,
    n: usize,
    mode: Mode,
) -> Result<(LambdaPolicy, LambdaBounds), String> {
    let keys = section.auto_keys();
    let first = format!("[controller] lambda.{} = \"auto\"", keys[0]);
    let drives = match drive {
        DriveParams::Ideal => {
            return Err(format!(
                "{first}: needs servo drives ([drive] model = \"servo2\"); an ideal drive puts \
                 no stability limit on lambda"
            ))
        }
        DriveParams::Servo2(s) => s[..n].to_vec(),
    };
    let timing = match mode {
        Mode::Continuous => Timing::Continuous,
        Mode::Discrete {
            period,
            delay,
            hold,
            ..
        } => Timing::Discrete(Sampling {
            period,
            delay,
            hold,
        }),
    };
    let (min_damping, settle_time, settle_band) = section.requirement_keys();
    let req = Requirements {
        min_damping: min_damping.unwrap_or(Requirements::default().min_damping),
        settle_time,
        settle_band: settle_band.unwrap_or(Requirements::default().settle_band),
    };
    if keys.contains(&"min") && settle_time.is_none() {
        return Err(
            "[controller] lambda.min = \"auto\": needs settle_time (the required settling time \
             of the initial error, s)"
                .into(),
        );
    }
    let params = LoopParams { drives, xi, timing };
    let rec = recommend(&params, &req).map_err(|e| format!("{first}: {e}"))?;
    if keys.contains(&"min") && rec.lambda_min.is_none() {
        return Err(format!(
            "[controller] lambda.min = \"auto\": no lambda up to the recommended max {:.3} \
             settles the initial error within settle_time = {} s (band {})",
            rec.lambda_max,
            settle_time.unwrap_or(f64::NAN),
            req.settle_band
        ));
    }
    let policy = section.policy(xi, Some(&rec));
    let (value, min, max) = match policy {
        LambdaPolicy::Fixed(v) => (Some(v), None, None),
        LambdaPolicy::Adaptive(a) => (None, Some(a.min), Some(a.max)),
    };
    Ok((
        policy,
        LambdaBounds {
            auto: keys.iter().map(|k| k.to_string()).collect(),
            value,
            min,
            max,
            lambda_crit: rec.lambda_crit,
            lambda_max_recommended: rec.lambda_max,
            lambda_min_recommended: rec.lambda_min,
            damping_at_max: rec.damping_at_max,
            gain_margin_at_max: rec.gain_margin_at_max,
            governing_joint: rec.governing_joint + 1,
            governing_drive_t: rec.governing_drive.t,
            governing_drive_zeta: rec.governing_drive.zeta,
            timing: rec.timing.describe(),
            min_damping: req.min_damping,
            settle_time: req.settle_time,
            settle_band: req.settle_band,
            warnings: rec.warnings.clone(),
        },
    ))
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "lowercase")]
enum SelectionKey {
    #[default]
    Nearest,
    Paper,
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "lowercase")]
enum CoefficientsKey {
    #[default]
    Exact,
    Paper,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct DriveSection {
    #[serde(default)]
    model: DriveModelKey,
    #[serde(rename = "T")]
    t: Option<OneOrMany>,
    zeta: Option<OneOrMany>,
}

impl Default for DriveSection {
    fn default() -> Self {
        DriveSection {
            model: DriveModelKey::Ideal,
            t: None,
            zeta: None,
        }
    }
}

#[derive(Deserialize, Debug, Clone, Copy, Default, PartialEq)]
#[serde(rename_all = "lowercase")]
enum DriveModelKey {
    #[default]
    Ideal,
    Servo2,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct SimSection {
    #[serde(default = "default_duration")]
    duration: f64,
    #[serde(default = "default_step")]
    step: f64,
    trace_every: Option<f64>,
    #[serde(default = "default_settle")]
    settle_threshold: f64,
    rms_from: Option<f64>,
}

fn default_duration() -> f64 {
    6.0
}
fn default_step() -> f64 {
    0.0002
}
fn default_settle() -> f64 {
    0.01
}

impl Default for SimSection {
    fn default() -> Self {
        SimSection {
            duration: default_duration(),
            step: default_step(),
            trace_every: None,
            settle_threshold: default_settle(),
            rms_from: None,
        }
    }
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
        resolve(file, text, &index, source, name, opts)
    }
}

fn resolve(
    f: File,
    text: &str,
    index: &TomlIndex,
    source: &str,
    name: &str,
    opts: &LoadOptions,
) -> Result<Scenario, ScenarioError> {
    let err_at = |span: Option<std::ops::Range<usize>>, message: String| ScenarioError {
        path: source.to_string(),
        line: span.map_or(0, |s| pursuit_core::line_of(text, s.start)),
        message,
    };
    let err = |message: String| err_at(None, message);
    // An error at the key `path` (dotted, e.g. "drive.T"); the line is 0 if it is not written.
    let at = |path: &str, message: String| ScenarioError {
        path: source.to_string(),
        line: index.line(text, path),
        message,
    };
    // A value in [lo, hi] (both inclusive unless `open_lo`), naming the key and the range.
    let in_range = |v: f64, lo: f64, hi: f64, open_lo: bool, path: &str, unit: &str| {
        let ok = v.is_finite() && (if open_lo { v > lo } else { v >= lo }) && v <= hi;
        if ok {
            Ok(v)
        } else {
            Err(at(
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
    };
    let resolve_path = |p: &str| -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            opts.base_dir.join(p)
        }
    };

    // [robot]
    let r = &f.robot;
    let mut spec = ChainSpec {
        base: r.base.clone(),
        tip: r.tip.clone(),
        ..ChainSpec::default()
    };
    if let Some(t) = &r.tool {
        for (i, v) in t.xyz.0.iter().enumerate() {
            in_range(
                *v,
                -MAX_TOOL_OFFSET,
                MAX_TOOL_OFFSET,
                false,
                &format!("robot.tool.xyz[{i}]"),
                "m",
            )?;
        }
        let turn = pursuit_core::model::MAX_ROTATIONAL_LIMIT;
        for (i, v) in t.rpy.0.iter().enumerate() {
            in_range(
                *v,
                -turn,
                turn,
                false,
                &format!("robot.tool.rpy[{i}]"),
                "rad",
            )?;
        }
        spec.tip_from_tool = Some(iso_from_xyz_rpy(t.xyz.0, t.rpy.0));
    }
    for (k, v) in &r.lock {
        let value = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| {
                at(
                    &format!("robot.lock.{k}"),
                    format!("[robot] lock.{k}: expected a number (rad or m)"),
                )
            })?;
        spec.locked.push(LockedJoint {
            name: k.clone(),
            value,
        });
    }
    // A model error about a locked joint points at its `lock` key, others at the robot key.
    let model_err = |key: &str, e: ModelError| {
        let joint = match &e {
            ModelError::InvalidJoint { joint, .. } | ModelError::UnknownJoint { joint, .. } => {
                Some(joint.clone())
            }
            _ => None,
        };
        let lock = joint.filter(|j| r.lock.contains_key(j));
        let path = match &lock {
            Some(j) => format!("robot.lock.{j}"),
            None => format!("robot.{key}"),
        };
        let what = match &lock {
            Some(j) => format!("[robot] lock.{j}: {e}"),
            None => format!("[robot] {key}: {e}"),
        };
        at(&path, what)
    };
    let model = match (&r.preset, &r.urdf, &r.dh) {
        (Some(p), None, None) => {
            Model::preset_with(p, &spec).map_err(|e| model_err("preset", e))?
        }
        (None, Some(u), None) => Model::from_urdf_file(resolve_path(u.get_ref()), &spec)
            .map_err(|e| model_err("urdf", e))?,
        (None, None, Some(d)) => Model::from_dh_toml_file(resolve_path(d.get_ref()), &spec)
            .map_err(|e| model_err("dh", e))?,
        _ => return Err(err("[robot]: give exactly one of preset, urdf, dh".into())),
    };
    let n = model.nq();

    // [limits]: overrides of the model's, applied to the model itself
    let lim = &f.limits;
    let per_joint =
        |v: &Option<Spanned<Vec<f64>>>, key: &str| -> Result<Option<Vec<f64>>, ScenarioError> {
            let Some(v) = v else { return Ok(None) };
            if v.get_ref().len() != n {
                return Err(err_at(
                    Some(v.span()),
                    format!(
                        "[limits] {key}: expected {n} values for {}, got {}",
                        model.name,
                        v.get_ref().len()
                    ),
                ));
            }
            let max = if key == "speed" {
                pursuit_core::model::MAX_JOINT_SPEED
            } else {
                pursuit_core::model::MAX_JOINT_ACCEL
            };
            for (i, x) in v.get_ref().iter().enumerate() {
                in_range(*x, 0.0, max, true, &format!("limits.{key}[{i}]"), "")?;
            }
            Ok(Some(v.get_ref().clone()))
        };
    let speed = per_joint(&lim.speed, "speed")?;
    let accel = per_joint(&lim.accel, "accel")?;
    let position = match &lim.position {
        None => None,
        Some(p) => {
            if p.get_ref().len() != n {
                return Err(err_at(
                    Some(p.span()),
                    format!(
                        "[limits] position: expected {n} [lower, upper] pairs, got {}",
                        p.get_ref().len()
                    ),
                ));
            }
            for (i, (Exact([lo, hi]), j)) in p.get_ref().iter().zip(model.joints()).enumerate() {
                pursuit_core::model::check_position_limits(j.kind, *lo, *hi).map_err(|m| {
                    at(
                        &format!("limits.position[{i}]"),
                        format!("[limits] position[{i}] (joint {}): {m}", j.name),
                    )
                })?;
            }
            Some(p.get_ref().iter().map(|e| e.0).collect::<Vec<_>>())
        }
    };
    let model = model.with_joint_limits(|i, j| {
        if let Some(v) = &speed {
            j.max_velocity = Some(v[i]);
        }
        if let Some(a) = &accel {
            j.max_acceleration = Some(a[i]);
        }
        if let Some(p) = &position {
            j.position_limits = Some(p[i]);
        }
    });

    // [target]
    let t = &f.target;
    let target_law = match (&t.position, &t.csv) {
        (Some(p), None) => {
            let rpy = t.rpy.as_ref().map(|r| &r.get_ref().0);
            TargetLaw::from_expressions(&p.get_ref().0, rpy).map_err(|e| {
                let span = if e.to_string().starts_with("rpy") {
                    t.rpy.as_ref().map(|r| r.span())
                } else {
                    Some(p.span())
                };
                err_at(span, format!("[target] {e}"))
            })?
        }
        (None, Some(c)) => crate::target_law::TargetLaw::from_csv_file(resolve_path(c.get_ref()))
            .map_err(|e| err_at(Some(c.span()), format!("[target] csv: {e}")))?,
        _ => {
            return Err(err(
                "[target]: give exactly one of position (expressions) or csv".into(),
            ))
        }
    };
    let task = if target_law.has_orientation() {
        Task::Pose
    } else {
        Task::Position
    };
    if task.rows() > n {
        let (path, what) = match (task, &t.csv) {
            (Task::Pose, Some(_)) => (
                "target.csv",
                "[target] csv: roll, pitch, yaw make a 6-D task, which",
            ),
            (Task::Pose, None) => ("target.rpy", "[target] rpy: a 6-D task"),
            (Task::Position, Some(_)) => ("target.csv", "[target] csv: a 3-D position task"),
            (Task::Position, None) => ("target.position", "[target] position: a 3-D position task"),
        };
        return Err(at(
            path,
            format!(
                "{what} needs at least {} joints; {} has {n}",
                task.rows(),
                model.name
            ),
        ));
    }
    // The law must be defined at the start, whether or not the start is given as q.
    let t0 = target_law.sample(0.0);
    if t0.is_finite() && t0.position.norm() > MAX_TARGET_DISTANCE {
        return Err(at(
            if t.csv.is_some() { "target.csv" } else { "target.position" },
            format!(
                "[target] {}: the target starts {} m from the base, more than {MAX_TARGET_DISTANCE} m",
                if t.csv.is_some() { "csv" } else { "position" },
                num(t0.position.norm())
            ),
        ));
    }
    if !t0.is_finite() {
        let translational = t0
            .position
            .iter()
            .chain(&t0.velocity)
            .chain(&t0.acceleration)
            .all(|v| v.is_finite());
        let (path, key) = match (&t.csv, translational) {
            (Some(_), _) => ("target.csv", "csv"),
            (None, false) => ("target.position", "position"),
            (None, true) => ("target.rpy", "rpy"),
        };
        return Err(at(
            path,
            format!(
                "[target] {key}: the law is not finite at t = 0 (position, velocity or \
                 acceleration, or the orientation's)"
            ),
        ));
    }

    // [controller]
    let c = &f.controller;
    in_range(c.xi, 0.0, MAX_XI, true, "controller.xi", "")?;
    if !(c.period >= 0.0 && c.period.is_finite()) {
        return Err(at(
            "controller.period",
            format!(
                "[controller] period: must be >= 0 (0 = continuous), got {}",
                c.period
            ),
        ));
    }
    // The [sim] keys are checked below; the bounds that depend on them apply when they are
    // valid (else [sim] reports its own error).
    let sim_duration = Some(f.sim.duration).filter(|d| *d > 0.0 && *d <= MAX_DURATION);
    let sim_step = Some(f.sim.step).filter(|h| *h > 0.0 && sim_duration.is_some_and(|d| *h <= d));
    if c.period > 0.0 {
        if let Some(duration) = sim_duration {
            in_range(
                c.period,
                0.0,
                duration,
                true,
                "controller.period",
                "s (the duration)",
            )?;
            let ticks = duration / c.period;
            if ticks > MAX_STEPS {
                return Err(at(
                    "controller.period",
                    format!(
                        "[controller] period: {} s over {duration} s is {ticks:.3e} ticks, more \
                         than the {MAX_STEPS:e} a run may take",
                        num(c.period)
                    ),
                ));
            }
        }
    }
    if c.delay > crate::sim::MAX_DELAY_TICKS {
        return Err(at(
            "controller.delay",
            format!(
                "[controller] delay: {} ticks, at most {} (the simulator's and the RSI server's \
                 delay line)",
                c.delay,
                crate::sim::MAX_DELAY_TICKS
            ),
        ));
    }
    if c.period == 0.0 && c.velocity != Velocity::Measured {
        return Err(err(
            "[controller] velocity: needs a discrete controller (period > 0)".into(),
        ));
    }
    if c.period == 0.0 && c.delay > 0 {
        return Err(err(
            "[controller] delay: needs a discrete controller (period > 0)".into(),
        ));
    }
    // λ: `"auto"` keys need the drive and the timing; they are resolved after [drive] below.
    let lambda_section = c.lambda.get_ref();
    let lambda_line = pursuit_core::line_of(text, c.lambda.span().start);
    let lambda_err = |message: String| ScenarioError {
        path: source.to_string(),
        line: if c.lambda.span().is_empty() {
            0
        } else {
            lambda_line
        },
        message,
    };
    let lambda_auto = !lambda_section.auto_keys().is_empty();
    let lambda = lambda_section.policy(c.xi, None);
    if !lambda_auto {
        let (d, st, band) = lambda_section.requirement_keys();
        for (key, v) in [
            ("min_damping", d),
            ("settle_time", st),
            ("settle_band", band),
        ] {
            if v.is_some() {
                return Err(lambda_err(format!(
                    "[controller] lambda.{key}: only used with \"auto\" bounds"
                )));
            }
        }
        lambda
            .validate()
            .map_err(|e| lambda_err(format!("[controller] {e}")))?;
        check_lambda_range(&lambda).map_err(&lambda_err)?;
    }
    let mut law = LawParams {
        xi: c.xi,
        task,
        ..LawParams::default()
    };
    law.orientation_error = match c.orientation_error {
        OrientationErrorKey::Log => OrientationError::Log,
        OrientationErrorKey::VectorDifference => OrientationError::VectorDifference,
    };
    if let Some(s) = c.sigma_threshold {
        law.sigma_threshold = in_range(s, 0.0, 10.0, false, "controller.sigma_threshold", "")?;
    }
    if let Some(e) = c.max_error {
        law.max_error = in_range(e, 0.0, 100.0, true, "controller.max_error", "m")?;
    }
    if let Some(d) = c.max_damping {
        law.max_damping = in_range(d, 0.0, 10.0, true, "controller.max_damping", "")?;
    }
    if let Some(k) = &c.null_space {
        law.nullspace.posture = match k.get_ref() {
            NullSpaceKey::Auto => Posture::Auto,
            NullSpaceKey::Hold => Posture::Hold,
            NullSpaceKey::Centre => Posture::Centre,
            NullSpaceKey::Off => Posture::Off,
        };
    }
    if let Some(g) = &c.null_space_gain {
        let v = *g.get_ref();
        if !(v >= 0.0 && v.is_finite()) {
            return Err(err_at(
                Some(g.span()),
                format!("[controller] null_space_gain: must be >= 0 and finite, got {v}"),
            ));
        }
        law.nullspace.gain = v;
    }
    if let Some(w) = &c.null_space_weights {
        let v = w.get_ref();
        if v.len() != n {
            return Err(err_at(
                Some(w.span()),
                format!(
                    "[controller] null_space_weights: expected {n} values for {}, got {}",
                    model.name,
                    v.len()
                ),
            ));
        }
        if v.iter().any(|x| !(*x >= 0.0 && x.is_finite())) {
            return Err(err_at(
                Some(w.span()),
                "[controller] null_space_weights: values must be >= 0 and finite".into(),
            ));
        }
        law.nullspace.weights[..n].copy_from_slice(v);
    }
    let phi_on = match c.phi_angular_weight {
        None => PhiOn::Twist {
            angular_weight: 0.2,
        },
        Some(0.0) => PhiOn::Linear,
        Some(w) => PhiOn::Twist {
            angular_weight: in_range(
                w,
                0.0,
                100.0,
                true,
                "controller.phi_angular_weight",
                "m/rad",
            )?,
        },
    };
    let limits = f.limits.enforce.then(|| JointLimits::from_model(&model));
    let mut controller = ControllerParams {
        law,
        lambda,
        phi_on,
        limits,
        lookahead: if c.compensate_delay {
            c.delay as f64 * c.period
        } else {
            0.0
        },
        ramp: match &c.ramp {
            None => 0.0,
            Some(r) => {
                let v = *r.get_ref();
                if !(0.0..=MAX_RAMP).contains(&v) {
                    return Err(err_at(
                        Some(r.span()),
                        format!(
                            "[controller] ramp: the approach ramp must be in [0, {MAX_RAMP}] s, \
                             got {}",
                            num(v)
                        ),
                    ));
                }
                v
            }
        },
    };

    // [drive]
    let d = &f.drive;
    let drive = match d.model {
        DriveModelKey::Ideal => DriveParams::Ideal,
        DriveModelKey::Servo2 => {
            let list = |v: &Option<OneOrMany>, key: &str| -> Result<Vec<f64>, ScenarioError> {
                let path = format!("drive.{key}");
                match v {
                    None => Err(at(
                        "drive.model",
                        format!("[drive] {key}: required for model = \"servo2\""),
                    )),
                    Some(OneOrMany::One(x)) => Ok(vec![*x; n]),
                    Some(OneOrMany::Many(xs)) if xs.len() == n => Ok(xs.clone()),
                    Some(OneOrMany::Many(xs)) => Err(at(
                        &path,
                        format!("[drive] {key}: expected 1 or {n} values, got {}", xs.len()),
                    )),
                }
            };
            let ts = list(&d.t, "T")?;
            let zs = list(&d.zeta, "zeta")?;
            // Physical ranges (docs/scenario.md): T from 10 integration steps (RK4 resolves
            // the drive's dynamics, fastest pole 2ζ/T, accurately and stably) to 10 s; ζ in
            // (0, 10] (a real drive is damped; beyond 10 it is a first-order lag of T·2ζ).
            let step = sim_step.unwrap_or(0.0);
            let t_min = DRIVE_T_STEPS * step;
            let many = |v: &Option<OneOrMany>| matches!(v, Some(OneOrMany::Many(_)));
            for i in 0..n {
                let p = |key: &str, many: bool| {
                    if many {
                        format!("drive.{key}[{i}]")
                    } else {
                        format!("drive.{key}")
                    }
                };
                let tp = p("T", many(&d.t));
                let lo = t_min.max(f64::MIN_POSITIVE);
                if !(ts[i].is_finite() && ts[i] >= lo && ts[i] <= MAX_DRIVE_T) {
                    return Err(at(
                        &tp,
                        format!(
                            "[drive] T: {} s is outside [{}, {MAX_DRIVE_T}] s (at least \
                             {DRIVE_T_STEPS} integration steps of {step} s)",
                            num(ts[i]),
                            num(lo)
                        ),
                    ));
                }
                in_range(
                    zs[i],
                    0.0,
                    MAX_DRIVE_ZETA,
                    true,
                    &p("zeta", many(&d.zeta)),
                    "",
                )?;
            }
            let servos: Vec<Servo2> = ts
                .iter()
                .zip(&zs)
                .map(|(&t, &zeta)| Servo2 { t, zeta })
                .collect();
            DriveParams::servo2_per_joint(&servos)
                .map_err(|e| at("drive.model", format!("[drive] {e}")))?
        }
    };

    // [sim]
    let s = &f.sim;
    let duration = in_range(s.duration, 0.0, MAX_DURATION, true, "sim.duration", "s")?;
    let step = in_range(s.step, 0.0, duration, true, "sim.step", "s (the duration)")?;
    if duration / step > MAX_STEPS {
        return Err(at(
            "sim.step",
            format!(
                "[sim] step: {} s over {duration} s is {:.3e} steps, more than the \
                 {MAX_STEPS:e} a run may take",
                num(step),
                duration / step
            ),
        ));
    }
    let trace_every = match s.trace_every {
        Some(v) => in_range(
            v,
            0.0,
            duration,
            true,
            "sim.trace_every",
            "s (the duration)",
        )?,
        None => step.max(0.001),
    };
    let settle_threshold = in_range(
        s.settle_threshold,
        0.0,
        10.0,
        true,
        "sim.settle_threshold",
        "m",
    )?;
    let mode = if c.period > 0.0 {
        Mode::Discrete {
            period: c.period,
            delay: c.delay,
            hold: c.hold,
            velocity: c.velocity,
        }
    } else {
        Mode::Continuous
    };

    // λ "auto": the stability analysis of this loop (drives, ξ, controller timing).
    let lambda_bounds = if lambda_auto {
        let (policy, bounds) =
            resolve_auto_lambda(lambda_section, c.xi, &drive, n, mode).map_err(&lambda_err)?;
        policy
            .validate()
            .map_err(|e| lambda_err(format!("[controller] {e} (after resolving \"auto\")")))?;
        check_lambda_range(&policy).map_err(&lambda_err)?;
        controller.lambda = policy;
        Some(bounds)
    } else {
        None
    };

    // Upper bounds first (a huge rate would otherwise be reported as too many samples in
    // flight at the latency's line); the lower bounds after the mode's own, more specific
    // checks of signs.
    check_measured_ranges(text, &at, true)?;
    let measured = crate::measured::resolve(
        text,
        source,
        &model,
        &controller,
        c.period,
        f.measurement.as_ref(),
        f.estimator.as_ref(),
        f.conveyor.as_ref(),
        crate::measured::ControllerKeys {
            law: c.law.as_ref(),
            baseline_gain: c.baseline_gain.as_ref(),
            servo_gain: c.servo_gain.as_ref(),
            stop_decel: c.stop_decel.as_ref(),
            feedback: c.feedback.as_ref(),
        },
    )?;
    check_measured_ranges(text, &at, false)?;
    let rms_from = match s.rms_from {
        None => None,
        // (After the end it gives an empty window: `null` in summary.json.)
        Some(v) => Some(in_range(v, 0.0, MAX_DURATION, false, "sim.rms_from", "s")?),
    };

    // [initial]
    let i = &f.initial;
    let joint_vec = |v: &Spanned<Vec<f64>>, key: &str| -> Result<Vec<f64>, ScenarioError> {
        if v.get_ref().len() != n {
            return Err(err_at(
                Some(v.span()),
                format!(
                    "[initial] {key}: expected {n} values for {}, got {}",
                    model.name,
                    v.get_ref().len()
                ),
            ));
        }
        for (i, (&x, j)) in v.get_ref().iter().zip(model.joints()).enumerate() {
            let path = format!("initial.{key}[{i}]");
            if !x.is_finite() {
                return Err(at(
                    &path,
                    format!("[initial] {key}[{i}]: {x} is not finite"),
                ));
            }
            // Positions (q, the IK guess) inside the joint's range, speeds within its limit.
            let (range, unit) = if key == "qd" {
                (j.max_velocity.map(|v| [-v, v]), "speed limit")
            } else {
                (j.position_limits, "limits")
            };
            if let Some([lo, hi]) = range {
                if x < lo || x > hi {
                    return Err(at(
                        &path,
                        format!(
                            "[initial] {key}[{i}]: {x} is outside joint {}'s {unit} [{lo}, {hi}]",
                            j.name
                        ),
                    ));
                }
            }
        }
        Ok(v.get_ref().clone())
    };
    // Checked whether or not they are used (with `q`, the IK keys are not).
    let turn = pursuit_core::model::MAX_ROTATIONAL_LIMIT;
    let rpy_offset = i.rpy_offset.map_or([0.0; 3], |r| r.0);
    for (k, v) in rpy_offset.iter().enumerate() {
        in_range(
            *v,
            -turn,
            turn,
            false,
            &format!("initial.rpy_offset[{k}]"),
            "rad",
        )?;
    }
    let guess = match &i.guess {
        Some(g) => joint_vec(g, "guess")?,
        None => model.neutral_configuration(),
    };
    let qd0 = match &i.qd {
        Some(v) => joint_vec(v, "qd")?,
        None => vec![0.0; n],
    };
    let q0 = match (&i.q, &i.offset) {
        (Some(q), None) => joint_vec(q, "q")?,
        (None, offset) => {
            let off = Vector3::from(offset.map_or([0.0; 3], |o| o.0));
            for (i, v) in off.iter().enumerate() {
                in_range(
                    *v,
                    -MAX_OFFSET,
                    MAX_OFFSET,
                    false,
                    &format!("initial.offset[{i}]"),
                    "m",
                )?;
            }
            let goal = match task {
                Task::Position => IkTarget::Position(t0.position + off),
                Task::Pose => {
                    let r_off = iso_from_xyz_rpy([0.0; 3], rpy_offset).rotation;
                    IkTarget::Pose(pursuit_core::Iso::from_parts(
                        (t0.position + off).into(),
                        t0.orientation * r_off,
                    ))
                }
            };
            solve_ik(&model, &goal, &guess, &IkOptions::default()).map_err(|e| {
                at(
                    if offset.is_some() {
                        "initial.offset"
                    } else {
                        "target.position"
                    },
                    format!("[initial] offset: cannot place the tool at the start: {e}"),
                )
            })?
        }
        (Some(_), Some(_)) => {
            return Err(at(
                "initial.offset",
                "[initial]: give q or offset, not both".into(),
            ))
        }
    };
    debug_assert!(n <= MAX_DOF);
    Ok(Scenario {
        name: name.to_string(),
        model,
        target: TargetSource::Law(target_law),
        measured,
        q0,
        qd0,
        controller,
        drive,
        mode,
        duration,
        step,
        trace_every,
        settle_threshold,
        rms_from,
        lambda_bounds,
    })
}
