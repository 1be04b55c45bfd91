//! `pursuit eval-estimation`: the estimate-to-tool chain on motion classes nobody tuned for
//! (issue 14, with issue 22's peers). Seeded, deterministic generators give a true motion per
//! class, sampled at 100 Hz into a C² spline law (the CSV sample law); the setup is issue 14's:
//! KR 30-3 transport axes, servo2 drives T = 0.018 s / ζ = 0.55, a 4 ms controller, a camera at
//! 25 Hz / 60 ms / 1 mm, Kalman defaults, λ = 8 fixed, ξ = 0.8, RMS against the true target from
//! 2 s. Per class: the pursuit law, servo-ff (default K and the best K of a small sweep), the
//! MoveIt-shaped baseline, the default estimator's own error at the controller ticks, and the
//! reference: a constant-acceleration Kalman filter without gate whose `q` is the best of a
//! grid, per class, on the same measurements.
//!
//! Files: `classes.rs` the motion generators, `run.rs` the per-class runs, `pareto.rs` the gain
//! sweep and its verdict, `report.rs` the tables, CSV and plots.

use serde::Serialize;

mod classes;
mod pareto;
mod report;
mod run;
#[cfg(test)]
mod tests;

pub use classes::{class_csv, class_law, MotionClass, CLASSES};
pub use pareto::{pareto, pareto_verdict, ParetoClass, ParetoGains, ParetoPoint, ParetoVerdict};
pub use report::{outlier_table, pareto_csv, pareto_table, table, write_pareto_plot, write_plot};
pub use run::evaluate;

/// Options of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Seed of the measurement noise and the random path.
    pub seed: u64,
    /// Simulated time per run `[s]` (RMS from 2 s; > 2.5).
    pub duration: f64,
    /// servo-ff gains swept for the best K (the default K is always included).
    pub servo_gains: Vec<f64>,
    /// The reference filter's `q` grid `[m²/s⁵]`.
    pub q_grid: Vec<f64>,
    /// Acceleration limits of A1..A3 `[rad/s²]` enforced on every law (`[limits] accel`;
    /// `None`: the transport preset's, which has none beyond the servo default `v_max/(4T)`).
    pub accel_limits: Option<Vec<f64>>,
    /// The pursuit law as the evaluation runs it by default (issue 14's setup: λ = 8, ξ = 0.8,
    /// measured feedback).
    pub pursuit: PursuitConfig,
    /// The pursuit law closed on its program ([`PursuitFeedback::Program`](pursuit_core::control::tracking::PursuitFeedback::Program)): a second row.
    pub pursuit_program: PursuitConfig,
    /// The pursuit law with drive compensation (`[drive] compensate = true`): a third row.
    pub pursuit_compensated: PursuitConfig,
    /// The drive model `(T [s], ζ)` the compensated runs invert (`None`: the plant's own,
    /// T = 0.018 s, ζ = 0.55; another value measures the cost of a mis-identified drive).
    pub compensation_model: Option<(f64, f64)>,
    /// The outliers of the second camera stream (the default pursuit law and the default
    /// estimator are run on it too).
    pub outliers: OutlierOptions,
}

/// Outliers injected into the camera stream (`[measurement] outlier_probability`,
/// `outlier_pos`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OutlierOptions {
    /// Probability per sample.
    pub probability: f64,
    /// Position error of an outlier `[m]`.
    pub size_m: f64,
}

impl OutlierOptions {
    /// Issue 14's case: 2 % of the samples 20σ (20 mm at the evaluation's 1 mm) off.
    pub const DEFAULT: OutlierOptions = OutlierOptions {
        probability: 0.02,
        size_m: 0.02,
    };
}

/// One configuration of the pursuit law in the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PursuitConfig {
    /// λ.
    pub lambda: Lambda,
    /// Damping ξ.
    pub xi: f64,
    /// `[controller] feedback = "program"` (else `"measured"`).
    pub program: bool,
    /// `[drive] compensate = true`: the command through the inverse drive model.
    pub compensate: bool,
}

impl PursuitConfig {
    /// Issue 14's pursuit law: λ = 8 fixed, ξ = 0.8, measured feedback.
    pub const DEFAULT: PursuitConfig = PursuitConfig {
        lambda: Lambda::Fixed(8.0),
        xi: 0.8,
        program: false,
        compensate: false,
    };
    /// Closed on its program, λ = 40, ξ = 2 (the best single setting, by the geometric mean
    /// of the tool RMS over the classes, of λ ∈ 8…56 × ξ ∈ {1, 1.4, 2}; docs/estimation.md).
    pub const PROGRAM: PursuitConfig = PursuitConfig {
        lambda: Lambda::Fixed(40.0),
        xi: 2.0,
        program: true,
        compensate: false,
    };
    /// [`Self::PROGRAM`] with drive compensation (`[drive] compensate = true`): the setting
    /// with the lowest geometric mean of the tool RMS over the classes of the Pareto sweep's
    /// pursuit-program-dc points except λ = 56, whose RMS acceleration is 1.5× (docs/estimation.md).
    pub const COMPENSATED: PursuitConfig = PursuitConfig {
        lambda: Lambda::Fixed(40.0),
        xi: 2.0,
        program: true,
        compensate: true,
    };
}

/// The KR 30-3 six-axis preset's acceleration limits of A1..A3, 350, 315, 350 °/s² (assumed:
/// data-sheet speed in 0.4 s, docs/robots.md), in rad/s²: the evaluation's default limits.
pub fn kr30_3_transport_accel() -> Vec<f64> {
    [350.0f64, 315.0, 350.0]
        .iter()
        .map(|d| d.to_radians())
        .collect()
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            seed: 1,
            duration: 8.0,
            servo_gains: vec![4.0, 6.0, 8.0, 12.0, 16.0, 32.0],
            q_grid: (0..=16)
                .map(|k| 10f64.powf(-5.0 + 0.5 * k as f64))
                .collect(),
            accel_limits: Some(kr30_3_transport_accel()),
            pursuit: PursuitConfig::DEFAULT,
            pursuit_program: PursuitConfig::PROGRAM,
            pursuit_compensated: PursuitConfig::COMPENSATED,
            compensation_model: None,
            outliers: OutlierOptions::DEFAULT,
        }
    }
}

/// The pursuit law's λ in one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Lambda {
    /// Constant λ `[1/s]`.
    Fixed(f64),
    /// The paper's online tuning: λ ∈ [3, 21] 1/s, |λ̇| ≤ 80 1/s², λ0 = 12.
    Adaptive,
}

/// A law of the comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LawSpec {
    Pursuit(PursuitConfig),
    /// K, and `[drive] compensate`.
    ServoFf(f64, bool),
    Baseline,
}

/// What one run measured; the effort over the RMS window (from 2 s), worst joint.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct RunFigures {
    /// Tool RMS against the true target `[mm]` (∞, `null` in JSON, if the run diverged).
    pub tool_mm: f64,
    /// RMS program joint acceleration of the worst joint `[rad/s²]`.
    pub program_accel_rms: f64,
    /// RMS actual (drive output) joint acceleration of the worst joint `[rad/s²]`.
    pub actual_accel_rms: f64,
    /// Peak |actual joint acceleration| of the worst joint `[rad/s²]`.
    pub actual_accel_peak: f64,
    /// RMS program joint jerk of the worst joint `[rad/s³]`.
    pub program_jerk_rms: f64,
    /// RMS actual joint jerk of the worst joint `[rad/s³]`.
    pub actual_jerk_rms: f64,
    /// Time a joint limit scaled the demand `[s]` (whole run).
    pub time_at_limit_s: f64,
    /// Measurements rejected by the estimator's gate.
    pub rejected: u64,
    /// Measurements used.
    pub used: u64,
}

/// One class's figures (lengths in mm).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClassResult {
    /// Class name.
    pub class: String,
    /// The pursuit law on the default estimator ([`EvalOptions::pursuit`]).
    pub pursuit: RunFigures,
    /// The pursuit law closed on its program ([`EvalOptions::pursuit_program`]).
    pub pursuit_program: RunFigures,
    /// The pursuit law with drive compensation ([`EvalOptions::pursuit_compensated`]).
    pub pursuit_compensated: RunFigures,
    /// servo-ff at its default K.
    pub servo_ff: RunFigures,
    /// servo-ff at its best K of the sweep.
    pub servo_ff_best: RunFigures,
    /// That K `[1/s]`.
    pub servo_ff_best_k: f64,
    /// servo-ff with drive compensation at its best K of the same sweep.
    pub servo_ff_dc_best: RunFigures,
    /// That K `[1/s]`.
    pub servo_ff_dc_best_k: f64,
    /// The MoveIt-shaped baseline.
    pub baseline: RunFigures,
    /// The default estimator's own RMS error at the controller ticks (from 2 s).
    pub estimator_mm: f64,
    /// The reference filter's own RMS error (best `q` of the grid, no gate).
    pub reference_mm: f64,
    /// The reference's `q` `[m²/s⁵]`.
    pub reference_q: f64,
    /// Pursuit tool RMS over the reference's own error.
    pub pursuit_over_reference: f64,
    /// The default pursuit law on the camera with outliers ([`EvalOptions::outliers`]).
    pub pursuit_outliers: RunFigures,
    /// The default estimator's own RMS error on the camera with outliers `[mm]`.
    pub estimator_outliers_mm: f64,
    /// Outliers the camera injected in that stream (over the whole run).
    pub outliers_injected: u64,
}

/// The evaluation's report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EvalReport {
    /// Seed.
    pub seed: u64,
    /// Duration per run `[s]`.
    pub duration_s: f64,
    /// The acceleration limits every law ran under `[rad/s²]` (`null`: none given).
    pub accel_limits_rad_s2: Option<Vec<f64>>,
    /// The pursuit law's default configuration.
    pub pursuit: PursuitConfig,
    /// The pursuit law closed on its program.
    pub pursuit_program: PursuitConfig,
    /// The pursuit law with drive compensation.
    pub pursuit_compensated: PursuitConfig,
    /// The drive model `[T, ζ]` the compensated runs inverted (`null`: the plant's own).
    pub compensation_model: Option<(f64, f64)>,
    /// The outliers of the second camera stream.
    pub outliers: OutlierOptions,
    /// Per class.
    pub classes: Vec<ClassResult>,
}

const PERIOD: f64 = 0.004;
const RMS_FROM: f64 = 2.0;
