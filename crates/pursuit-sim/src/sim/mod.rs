//! The simulator: the loop of the paper's Fig. 1 — target → controller → program integrator →
//! drives → forward kinematics → feedback of the *actual* (drive output) state.
//!
//! Two modes (see [`Mode`]):
//! - **continuous**: the law is evaluated inside the right-hand side of a fixed-step RK4, at every
//!   stage; λ is tuned once per step (at its start) and held over the step.
//! - **discrete**: the controller ticks every `period` with zero-order hold; its measurement is
//!   the actual state `delay` ticks earlier; the plant is integrated by RK4 at a step ≤ period.
//!
//! A run is deterministic: the same scenario gives bit-identical traces and metrics (all but
//! `wall_time_s`). The trace is streamed to a [`TraceSink`], never held in memory.
//!
//! [`run`] only wires the blocks; the modes are `continuous.rs` and `discrete.rs`, and
//! `metrics.rs` observes the true state (metrics, effort, divergence, trace rows) and builds
//! the [`Summary`].

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use pursuit_core::control::controller::PursuitController;
use pursuit_core::control::law::Task;
use pursuit_core::control::limits::ProgramHold;
use pursuit_core::{Model, MAX_DOF};
use serde::Serialize;

use crate::measured::Truth;
use crate::scenario::{Hold, LambdaBounds, Mode, Scenario, TargetSource};

mod continuous;
mod discrete;
mod metrics;

/// Largest controller delay `[ticks]`: the length of the simulator's delay line (and the
/// bound a scenario's `[controller] delay` is checked against when it loads).
pub use pursuit_core::plant::MAX_DELAY_TICKS;

/// One trace row.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Time `[s]`.
    pub t: f64,
    /// Position error norm `[m]`.
    pub e_norm: f64,
    /// Orientation error (angle of `R_d R_fᵀ`) `[rad]`, for pose tasks.
    pub e_rot: Option<f64>,
    /// Angle between tool and target velocities `[deg]`, if defined.
    pub phi_deg: Option<f64>,
    /// λ in use `[1/s]`.
    pub lambda: f64,
    /// Actual joint positions `[rad]` (first n).
    pub q: [f64; MAX_DOF],
    /// Actual joint velocities `[rad/s]`.
    pub qd: [f64; MAX_DOF],
    /// Program joint acceleration `[rad/s²]`.
    pub qdd: [f64; MAX_DOF],
    /// Target position `[m]`.
    pub target: Vector3<f64>,
    /// Target orientation `world_from_target` (the law's; meaningful for pose tasks).
    pub target_orientation: Rotation3<f64>,
    /// Tool position `[m]`.
    pub tool: Vector3<f64>,
    /// Smallest singular value of the task Jacobian.
    pub sigma_min: f64,
}

/// Receives the trace as the run goes (e.g. a CSV writer). Errors stop the run.
pub trait TraceSink {
    /// Called once before the first sample.
    fn begin(&mut self, _model: &Model, _pose_task: bool) -> std::io::Result<()> {
        Ok(())
    }
    /// Called every `trace_every` seconds of simulated time.
    fn sample(&mut self, s: &Sample) -> std::io::Result<()>;
    /// Called once at the end.
    fn end(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A sink that drops everything.
pub struct NoTrace;

impl TraceSink for NoTrace {
    fn sample(&mut self, _s: &Sample) -> std::io::Result<()> {
        Ok(())
    }
}

/// Metrics of a run (the fields of summary.json).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Time after which |e| stays below the settling threshold (0.01 m); `null` if never.
    pub settle_time_s: Option<f64>,
    /// |e| at the end `[m]`.
    pub final_error_m: f64,
    /// Largest |e| after `settle_time_s` `[m]` (`null` if never settled).
    pub max_error_after_settle_m: Option<f64>,
    /// RMS of |e| (tool vs the true target) after `settle_time_s`, or from `[sim] rms_from`
    /// if given `[m]` (`null` if never settled and no `rms_from`).
    pub rms_error_after_settle_m: Option<f64>,
    /// Measurements rejected by the estimator's outlier gate (0 without `[measurement]`).
    pub rejected_measurements: u64,
    /// Measurements the estimator used.
    pub measurements_used: u64,
    /// The estimator lost the target and the robot was brought to rest.
    pub target_lost: bool,
    /// Time the target was declared lost `[s]`.
    pub target_lost_at_s: Option<f64>,
    /// Every actual joint speed below 1e-3 rad/s at the end of the run.
    pub ended_at_rest: bool,
    /// Sum of the positive increments of φ sampled every 0.01 s once defined `[deg]`.
    pub phi_rise_deg: f64,
    /// Largest actual joint speed `[rad/s]`.
    pub max_joint_speed: f64,
    /// Largest program joint acceleration `[rad/s²]`.
    pub max_joint_accel: f64,
    /// The run left the joint workspace, hit a singularity, produced a non-finite value or
    /// |e| grew past 10 m.
    pub diverged: bool,
    /// Why it diverged, if it did.
    pub diverged_reason: Option<String>,
    /// Time of divergence `[s]`.
    pub diverged_at_s: Option<f64>,
    /// Controller ticks (continuous mode: integration steps).
    pub ticks: u64,
    /// Smallest singular value of the task Jacobian seen.
    pub min_singular_value: f64,
    /// Ticks in which a joint limit scaled or clamped the demand.
    pub saturated_ticks: u64,
    /// Ticks in which the program (position, velocity or acceleration) exceeded the model's
    /// limits (0 whenever limits are enforced).
    pub limit_violations: u64,
    /// Observations (every step or tick) in which an *actual* joint position or speed (the
    /// drive output) was outside the model's limits (relative tolerance 1e-9).
    pub actual_limit_violations: u64,
    /// Range of λ used `[1/s]`.
    pub lambda_used_min: f64,
    /// Range of λ used `[1/s]`.
    pub lambda_used_max: f64,
    /// Orientation error at the end `[rad]` (pose tasks).
    pub orientation_final_error_rad: Option<f64>,
    /// Simulated duration `[s]`.
    pub duration_s: f64,
    /// Wall-clock time of the run `[s]` (the only field that varies between identical runs).
    pub wall_time_s: f64,
    /// λ bounds resolved from `"auto"` by the stability analysis, with λcrit, the damping at
    /// the recommended λmax and the governing joint (`null` if no λ key was `"auto"`).
    pub lambda_bounds: Option<LambdaBounds>,
    /// Time a joint limit scaled or clamped the demand: `saturated_ticks` × the tick (the
    /// controller period; continuous mode: the integration step) `[s]`.
    pub time_at_limit_s: f64,
    /// RMS program acceleration per joint `[rad/s²]` (m/s² for prismatic joints), over the
    /// effort window (from `[sim] rms_from` if given, else the whole run); `null` without
    /// samples.
    pub program_accel_rms_rad_s2: Option<Vec<Option<f64>>>,
    /// Largest of `program_accel_rms_rad_s2` `[rad/s²]`.
    pub program_accel_rms_max_rad_s2: Option<f64>,
    /// Peak |program acceleration| per joint `[rad/s²]`.
    pub program_accel_peak_rad_s2: Option<Vec<Option<f64>>>,
    /// Largest of `program_accel_peak_rad_s2` `[rad/s²]`.
    pub program_accel_peak_max_rad_s2: Option<f64>,
    /// RMS program jerk per joint: consecutive ticks' accelerations differenced `[rad/s³]`.
    pub program_jerk_rms_rad_s3: Option<Vec<Option<f64>>>,
    /// Largest of `program_jerk_rms_rad_s3` `[rad/s³]`.
    pub program_jerk_rms_max_rad_s3: Option<f64>,
    /// Peak |program jerk| per joint `[rad/s³]`.
    pub program_jerk_peak_rad_s3: Option<Vec<Option<f64>>>,
    /// Largest of `program_jerk_peak_rad_s3` `[rad/s³]`.
    pub program_jerk_peak_max_rad_s3: Option<f64>,
    /// RMS actual joint acceleration per joint: the plant's velocities at the ticks differenced
    /// (backward, over one tick) `[rad/s²]`.
    pub actual_accel_rms_rad_s2: Option<Vec<Option<f64>>>,
    /// Largest of `actual_accel_rms_rad_s2` `[rad/s²]`.
    pub actual_accel_rms_max_rad_s2: Option<f64>,
    /// Peak |actual acceleration| per joint `[rad/s²]`.
    pub actual_accel_peak_rad_s2: Option<Vec<Option<f64>>>,
    /// Largest of `actual_accel_peak_rad_s2` `[rad/s²]`.
    pub actual_accel_peak_max_rad_s2: Option<f64>,
    /// RMS actual joint jerk per joint: the differenced accelerations differenced again
    /// `[rad/s³]`.
    pub actual_jerk_rms_rad_s3: Option<Vec<Option<f64>>>,
    /// Largest of `actual_jerk_rms_rad_s3` `[rad/s³]`.
    pub actual_jerk_rms_max_rad_s3: Option<f64>,
    /// Peak |actual jerk| per joint `[rad/s³]`.
    pub actual_jerk_peak_rad_s3: Option<Vec<Option<f64>>>,
    /// Largest of `actual_jerk_peak_rad_s3` `[rad/s³]`.
    pub actual_jerk_peak_max_rad_s3: Option<f64>,
}

impl Summary {
    /// The field names, as in summary.json (the sweep checks its `metric` against them; a
    /// test keeps the list equal to the serialised fields).
    pub const FIELDS: &'static [&'static str] = &[
        "settle_time_s",
        "final_error_m",
        "max_error_after_settle_m",
        "rms_error_after_settle_m",
        "rejected_measurements",
        "measurements_used",
        "target_lost",
        "target_lost_at_s",
        "ended_at_rest",
        "phi_rise_deg",
        "max_joint_speed",
        "max_joint_accel",
        "diverged",
        "diverged_reason",
        "diverged_at_s",
        "ticks",
        "min_singular_value",
        "saturated_ticks",
        "limit_violations",
        "actual_limit_violations",
        "lambda_used_min",
        "lambda_used_max",
        "orientation_final_error_rad",
        "duration_s",
        "wall_time_s",
        "lambda_bounds",
        "time_at_limit_s",
        "program_accel_rms_rad_s2",
        "program_accel_rms_max_rad_s2",
        "program_accel_peak_rad_s2",
        "program_accel_peak_max_rad_s2",
        "program_jerk_rms_rad_s3",
        "program_jerk_rms_max_rad_s3",
        "program_jerk_peak_rad_s3",
        "program_jerk_peak_max_rad_s3",
        "actual_accel_rms_rad_s2",
        "actual_accel_rms_max_rad_s2",
        "actual_accel_peak_rad_s2",
        "actual_accel_peak_max_rad_s2",
        "actual_jerk_rms_rad_s3",
        "actual_jerk_rms_max_rad_s3",
        "actual_jerk_peak_rad_s3",
        "actual_jerk_peak_max_rad_s3",
    ];
}

/// What went wrong before a run could start, or a trace write failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// Writing the trace failed.
    #[error("writing the trace: {0}")]
    Trace(#[from] std::io::Error),
    /// The true target could not be set up (a `[conveyor]` part whose pose at the trigger is
    /// not finite; a scenario loaded from TOML is refused at load instead).
    #[error("[conveyor]: {0}")]
    Target(#[from] crate::measurement::MeasurementError),
}

/// What both modes are wired to: the scenario, the true target and the integration step.
struct Wiring<'a> {
    scenario: &'a Scenario,
    /// The true target (the law, or the part on the belt).
    truth: &'a Truth<'a>,
    /// Joints.
    n: usize,
    /// A pose task (else position only).
    pose: bool,
    /// The simulation step `[s]`.
    h: f64,
}

/// Run a scenario, streaming the trace to `sink`.
pub fn run(scenario: &Scenario, sink: &mut dyn TraceSink) -> Result<Summary, SimError> {
    let wall = Instant::now();
    let model = &scenario.model;
    let n = model.nq();
    let TargetSource::Law(law) = &scenario.target;
    // Conveyor mode: the true target is the part on the belt, at the law's pose at the trigger
    // (checked by the same constructor when the scenario loaded).
    let truth = Truth::new(law, scenario.measured.as_ref())?;
    let pose = scenario.controller.law.task == Task::Pose;
    // The program is held inside limits tightened by what the drives do beyond it (lag and
    // overshoot), so that the *actual* joints stay inside the model's limits.
    let mut cparams = scenario.controller;
    if let Some(l) = cparams.limits.as_mut() {
        let hold = match scenario.mode {
            Mode::Continuous => ProgramHold::Continuous,
            Mode::Discrete {
                period,
                hold: Hold::Acceleration,
                ..
            } => ProgramHold::Acceleration { period },
            Mode::Discrete {
                period,
                hold: Hold::Position,
                ..
            } => ProgramHold::Position { period },
        };
        *l = l.for_drive(n, &scenario.drive, hold);
    }
    let ctrl = PursuitController::new(model, cparams);
    let mut state = ctrl.init(&scenario.q0, &scenario.qd0);
    let wiring = Wiring {
        scenario,
        truth: &truth,
        n,
        pose,
        h: scenario.step,
    };
    let mut obs = metrics::Observer::new(scenario, &truth, pose, sink);
    obs.begin()?;
    let (outcome, tick) = match scenario.mode {
        Mode::Continuous => (
            continuous::run(&wiring, &ctrl, &mut state, &mut obs)?,
            scenario.step,
        ),
        Mode::Discrete {
            period,
            delay,
            hold,
            velocity,
        } => {
            let timing = discrete::Timing {
                period,
                delay,
                hold,
                velocity,
            };
            let outcome = discrete::run(&wiring, &ctrl, timing, &mut state, &mut obs)?;
            (outcome, period)
        }
    };
    obs.end()?;
    Ok(obs.summary(scenario, outcome, tick, wall.elapsed().as_secs_f64()))
}
