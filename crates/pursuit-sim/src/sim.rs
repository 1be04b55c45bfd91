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

use std::time::Instant;

use nalgebra::{Rotation3, Vector3};
use pursuit_core::control::controller::{
    accelerate, ControllerState, ProgramLimits, PursuitController, Shaping, TickInput, TickStatus,
};
use pursuit_core::control::drive::{DriveParams, DriveState};
use pursuit_core::control::lambda::{angle_between, LambdaTuner};
use pursuit_core::control::law::{prepare, LawInput, LawState, Prepared, Task};
use pursuit_core::control::limits::{JointLimits, ProgramHold};
use pursuit_core::plant::{rk4, DelayLine, DrivePlant, Plant, ProgramSegment};
use pursuit_core::{kinematics, Data, Model, TargetState, MAX_DOF};

/// The measured joint states of the last ticks (positions, velocities).
type MeasurementLine = DelayLine<([f64; MAX_DOF], [f64; MAX_DOF]), { MAX_DELAY_TICKS + 2 }>;
use serde::Serialize;

use crate::scenario::{Hold, LambdaBounds, Mode, Scenario, TargetSource, Velocity};

/// Largest controller delay `[ticks]`: the length of the simulator's delay line (and the
/// bound a scenario's `[controller] delay` is checked against when it loads).
pub const MAX_DELAY_TICKS: usize = 15;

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

/// RMS and peak of |x| per joint over a window of samples.
#[derive(Debug, Clone, Copy, Default)]
struct JointStat {
    sum_sq: [f64; MAX_DOF],
    peak: [f64; MAX_DOF],
    count: u64,
}

impl JointStat {
    fn add(&mut self, x: &[f64]) {
        for (i, &v) in x.iter().enumerate().take(MAX_DOF) {
            self.sum_sq[i] += v * v;
            // NaN propagates into the peak (and is reported as null).
            self.peak[i] = if v.is_nan() {
                f64::NAN
            } else {
                self.peak[i].max(v.abs())
            };
        }
        self.count += 1;
    }

    /// (RMS per joint, worst RMS, peak per joint, worst peak) of the first `n` joints.
    #[allow(clippy::type_complexity)]
    fn report(
        &self,
        n: usize,
    ) -> (
        Option<Vec<Option<f64>>>,
        Option<f64>,
        Option<Vec<Option<f64>>>,
        Option<f64>,
    ) {
        if self.count == 0 {
            return (None, None, None, None);
        }
        let finite = |v: f64| v.is_finite().then_some(v);
        let worst = |v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                finite(v.iter().fold(0.0f64, |m, &x| m.max(x)))
            } else {
                None
            }
        };
        let rms: Vec<f64> = self.sum_sq[..n]
            .iter()
            .map(|s| (s / self.count as f64).sqrt())
            .collect();
        let peak = &self.peak[..n];
        (
            Some(rms.iter().map(|&v| finite(v)).collect()),
            worst(&rms),
            Some(peak.iter().map(|&v| finite(v)).collect()),
            worst(peak),
        )
    }
}

/// Effort of a run: the program's and the actual joints' acceleration and jerk.
///
/// Program: the acceleration each tick holds (continuous mode: the law's at each step's
/// start), its jerk the difference of consecutive ticks over the tick. Actual: the plant's
/// joint velocities at the ticks (continuous: the steps) differenced backward over one tick,
/// and those accelerations differenced again for the jerk. The window is `[sim] rms_from` on
/// (the window of `rms_error_after_settle_m` when given), otherwise the whole run; a sample
/// counts at the time of its tick.
struct Effort {
    from: f64,
    program_accel: JointStat,
    program_jerk: JointStat,
    actual_accel: JointStat,
    actual_jerk: JointStat,
    last_qdd: Option<[f64; MAX_DOF]>,
    last_qd: Option<[f64; MAX_DOF]>,
    last_accel: Option<[f64; MAX_DOF]>,
}

impl Effort {
    fn new(from: Option<f64>) -> Effort {
        Effort {
            from: from.unwrap_or(f64::NEG_INFINITY),
            program_accel: JointStat::default(),
            program_jerk: JointStat::default(),
            actual_accel: JointStat::default(),
            actual_jerk: JointStat::default(),
            last_qdd: None,
            last_qd: None,
            last_accel: None,
        }
    }

    fn in_window(&self, t: f64) -> bool {
        t + 1e-12 >= self.from
    }

    /// The program acceleration held over the tick `[t, t + dt]`.
    fn program(&mut self, t: f64, qdd: &[f64], dt: f64) {
        let mut a = [0.0; MAX_DOF];
        a[..qdd.len()].copy_from_slice(qdd);
        let on = self.in_window(t);
        if on {
            self.program_accel.add(qdd);
        }
        if let Some(prev) = self.last_qdd {
            if on {
                let mut j = [0.0; MAX_DOF];
                for i in 0..qdd.len() {
                    j[i] = (a[i] - prev[i]) / dt;
                }
                self.program_jerk.add(&j[..qdd.len()]);
            }
        }
        self.last_qdd = Some(a);
    }

    /// The actual joint velocities at `t`, one tick `dt` after the previous call.
    fn actual(&mut self, t: f64, qd: &[f64], dt: f64) {
        let n = qd.len();
        let mut v = [0.0; MAX_DOF];
        v[..n].copy_from_slice(qd);
        let on = self.in_window(t);
        if let Some(prev) = self.last_qd {
            let mut a = [0.0; MAX_DOF];
            for i in 0..n {
                a[i] = (v[i] - prev[i]) / dt;
            }
            if on {
                self.actual_accel.add(&a[..n]);
            }
            if let Some(pa) = self.last_accel {
                if on {
                    let mut j = [0.0; MAX_DOF];
                    for i in 0..n {
                        j[i] = (a[i] - pa[i]) / dt;
                    }
                    self.actual_jerk.add(&j[..n]);
                }
            }
            self.last_accel = Some(a);
        }
        self.last_qd = Some(v);
    }
}

/// What went wrong before a run could start, or a trace write failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// Writing the trace failed.
    #[error("writing the trace: {0}")]
    Trace(#[from] std::io::Error),
}

/// Observation of the true loop state (for metrics), independent of what the controller sees.
struct Observation {
    e_norm: f64,
    e_rot: Option<f64>,
    phi: Option<f64>,
    tool: Vector3<f64>,
}

fn observe(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    target: &TargetState,
    pose: bool,
) -> Option<Observation> {
    kinematics(model, data, q, qd).ok()?;
    Some(observation(data, target, pose))
}

/// The observation from kinematics already evaluated at the actual state (see [`observe`]).
fn observation(data: &Data, target: &TargetState, pose: bool) -> Observation {
    let tool = data.world_from_tool();
    let e = target.position - tool.translation.vector;
    let twist = data.tool_twist();
    let mut u = nalgebra::Vector6::zeros();
    let mut v = nalgebra::Vector6::zeros();
    u.fixed_rows_mut::<3>(0).copy_from(&target.velocity);
    v.fixed_rows_mut::<3>(0)
        .copy_from(&twist.fixed_rows::<3>(0));
    // The angle of R_d·R_fᵀ from its rotation vector: `Rotation3::angle` takes acos of the
    // trace, which is NaN when rounding puts the trace just above 3.
    let e_rot = pose.then(|| {
        pursuit_core::math::so3_log(&(target.orientation * tool.rotation.inverse())).norm()
    });
    Observation {
        e_norm: e.norm(),
        e_rot,
        phi: angle_between(&u, &v, 1e-6),
        tool: tool.translation.vector,
    }
}

/// The continuous mode's workspace of the law's evaluations (RK4 stages).
struct StageWork {
    data: Data,
    law_state: LawState,
    /// The target of the last evaluation and its time.
    last_target: Option<(f64, TargetState)>,
}

/// Running metrics.
struct Metrics {
    threshold: f64,
    last_above: Option<f64>,
    settled_once: bool,
    max_after: f64,
    sum_sq_after: f64,
    n_after: u64,
    rms_from: Option<f64>,
    sum_sq_from: f64,
    n_from: u64,
    final_speed: f64,
    final_error: f64,
    phi_prev: Option<f64>,
    next_phi_sample: f64,
    phi_rise: f64,
    max_speed: f64,
    max_accel: f64,
    min_sigma: f64,
    lambda_min: f64,
    lambda_max: f64,
    e_rot: Option<f64>,
    saturated: u64,
    violations: u64,
    actual_violations: u64,
}

impl Metrics {
    fn new(threshold: f64) -> Metrics {
        Metrics {
            threshold,
            last_above: None,
            settled_once: false,
            max_after: 0.0,
            sum_sq_after: 0.0,
            n_after: 0,
            rms_from: None,
            sum_sq_from: 0.0,
            n_from: 0,
            final_speed: f64::NAN,
            final_error: f64::NAN,
            phi_prev: None,
            next_phi_sample: 0.0,
            phi_rise: 0.0,
            max_speed: 0.0,
            max_accel: 0.0,
            min_sigma: f64::INFINITY,
            lambda_min: f64::INFINITY,
            lambda_max: f64::NEG_INFINITY,
            e_rot: None,
            saturated: 0,
            violations: 0,
            actual_violations: 0,
        }
    }

    /// Count a saturated tick, and a violation if the program left the limits.
    fn program(
        &mut self,
        l: &JointLimits,
        n: usize,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        saturated: bool,
    ) {
        if saturated {
            self.saturated += 1;
        }
        if (0..n).any(|i| !l.admits(i, q[i], qd[i], qdd[i])) {
            self.violations += 1;
        }
    }

    fn record(
        &mut self,
        t: f64,
        obs: &Observation,
        qd: &[f64],
        qdd: &[f64],
        lambda: f64,
        sigma: f64,
    ) {
        if obs.e_norm >= self.threshold {
            self.last_above = Some(t);
            self.max_after = 0.0;
            self.sum_sq_after = 0.0;
            self.n_after = 0;
        } else {
            self.settled_once = true;
            self.max_after = self.max_after.max(obs.e_norm);
            self.sum_sq_after += obs.e_norm * obs.e_norm;
            self.n_after += 1;
        }
        if self.rms_from.is_some_and(|from| t + 1e-12 >= from) {
            self.sum_sq_from += obs.e_norm * obs.e_norm;
            self.n_from += 1;
        }
        self.final_speed = qd.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        self.final_error = obs.e_norm;
        self.e_rot = obs.e_rot;
        if t + 1e-12 >= self.next_phi_sample {
            if let Some(phi) = obs.phi {
                let deg = phi.to_degrees();
                if let Some(prev) = self.phi_prev {
                    self.phi_rise += (deg - prev).max(0.0);
                }
                self.phi_prev = Some(deg);
            }
            self.next_phi_sample += 0.01;
        }
        for &v in qd {
            self.max_speed = self.max_speed.max(v.abs());
        }
        for &a in qdd {
            self.max_accel = self.max_accel.max(a.abs());
        }
        // σ_min is undefined (infinite) before a discrete run's first tick.
        if sigma.is_finite() {
            self.min_sigma = self.min_sigma.min(sigma);
        }
        self.lambda_min = self.lambda_min.min(lambda);
        self.lambda_max = self.lambda_max.max(lambda);
    }
}

/// Fixed-size ODE state: `[q_p, q̇_p, y, ẏ]`, n each.
#[derive(Clone, Copy)]
struct Ode {
    x: [f64; 4 * MAX_DOF],
}

/// The divergence checks on the actual state.
fn divergence(model: &Model, q: &[f64], qd: &[f64], e_norm: f64) -> Option<String> {
    if q.iter().chain(qd).any(|v| !v.is_finite()) || !e_norm.is_finite() {
        return Some("non-finite value".into());
    }
    if e_norm > 10.0 {
        return Some(format!("|e| = {e_norm:.2} m > 10 m"));
    }
    for (j, &v) in model.joints().iter().zip(q) {
        if let Some([lo, hi]) = j.position_limits {
            if v < lo || v > hi {
                return Some(format!(
                    "left the workspace: joint {} at {:.4} deg outside [{:.4}, {:.4}]",
                    j.name,
                    v.to_degrees(),
                    lo.to_degrees(),
                    hi.to_degrees()
                ));
            }
        }
    }
    None
}

/// Run a scenario, streaming the trace to `sink`.
pub fn run(scenario: &Scenario, sink: &mut dyn TraceSink) -> Result<Summary, SimError> {
    let wall = Instant::now();
    let model = &scenario.model;
    let n = model.nq();
    let TargetSource::Law(law) = &scenario.target;
    // Conveyor mode: the true target is the part on the belt, at the law's pose at the trigger.
    // The parameters were validated (by the same constructor) when the scenario loaded.
    let truth = crate::measured::Truth::new(law, scenario.measured.as_ref())
        .expect("[conveyor] validated at load");
    let target_at = |t: f64| truth.at(t);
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
    let servo = !matches!(scenario.drive, DriveParams::Ideal);
    let len = if servo { 4 * n } else { 2 * n };

    let mut ode = Ode {
        x: [0.0; 4 * MAX_DOF],
    };
    for i in 0..n {
        ode.x[i] = scenario.q0[i];
        ode.x[n + i] = scenario.qd0[i];
        ode.x[2 * n + i] = scenario.q0[i];
        ode.x[3 * n + i] = scenario.qd0[i];
    }
    let actual = |o: &Ode| -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
        let (off_q, off_qd) = if servo { (2 * n, 3 * n) } else { (0, n) };
        let mut q = [0.0; MAX_DOF];
        let mut qd = [0.0; MAX_DOF];
        q[..n].copy_from_slice(&o.x[off_q..off_q + n]);
        qd[..n].copy_from_slice(&o.x[off_qd..off_qd + n]);
        (q, qd)
    };
    // Drive part of the derivative: ÿ = (u − y − 2ζTẏ)/T² with u = program position.
    let drive_rhs = |o: &Ode, u: &[f64; MAX_DOF], d: &mut Ode| {
        if servo {
            let mut s = DriveState::default();
            s.y[..n].copy_from_slice(&o.x[2 * n..3 * n]);
            s.yd[..n].copy_from_slice(&o.x[3 * n..4 * n]);
            let a = scenario.drive.acceleration(&s, u, n);
            d.x[2 * n..3 * n].copy_from_slice(&o.x[3 * n..4 * n]);
            d.x[3 * n..4 * n].copy_from_slice(&a[..n]);
        }
    };

    let mut state: ControllerState = ctrl.init(&scenario.q0, &scenario.qd0);
    // Program limit violations are counted against the model's limits whether or not the
    // controller enforces them.
    let limits_check = JointLimits::from_model(model);
    let mut obs_data = Data::new(model);
    let mut metrics = Metrics::new(scenario.settle_threshold);
    metrics.rms_from = scenario.rms_from;
    let mut effort = Effort::new(scenario.rms_from);
    let mut measured_report = crate::measured::MeasuredReport::default();
    let h = scenario.step;
    sink.begin(model, pose)?;
    let mut diverged: Option<(String, f64)> = None;
    let mut ticks: u64 = 0;
    let mut next_trace = 0.0;
    let mut last_qdd = [0.0; MAX_DOF];

    // Record metrics and (maybe) a trace row for the current actual state.
    // `seen`: the target at `t` and the observation, when the caller has them already (the
    // kinematics of the actual state evaluated for the law).
    let mut observe_and_trace = |t: f64,
                                 (q, qd): &([f64; MAX_DOF], [f64; MAX_DOF]),
                                 qdd: &[f64; MAX_DOF],
                                 lambda: f64,
                                 sigma: f64,
                                 metrics: &mut Metrics,
                                 sink: &mut dyn TraceSink,
                                 next_trace: &mut f64,
                                 seen: Option<(TargetState, Observation)>|
     -> Result<Option<String>, SimError> {
        let (q, qd) = (*q, *qd);
        let (target, obs) = match seen {
            Some(s) => s,
            None => {
                let target = target_at(t);
                let Some(obs) = observe(model, &mut obs_data, &q[..n], &qd[..n], &target, pose)
                else {
                    return Ok(Some("non-finite value".into()));
                };
                (target, obs)
            }
        };
        metrics.record(t, &obs, &qd[..n], &qdd[..n], lambda, sigma);
        if (0..n).any(|i| !limits_check.admits(i, q[i], qd[i], 0.0)) {
            metrics.actual_violations += 1;
        }
        if t + 1e-9 >= *next_trace {
            sink.sample(&Sample {
                t,
                e_norm: obs.e_norm,
                e_rot: obs.e_rot,
                phi_deg: obs.phi.map(f64::to_degrees),
                lambda,
                q,
                qd,
                qdd: *qdd,
                target: target.position,
                target_orientation: target.orientation,
                tool: obs.tool,
                sigma_min: sigma,
            })?;
            *next_trace += scenario.trace_every;
        }
        Ok(divergence(model, &q[..n], &qd[..n], obs.e_norm))
    };

    match scenario.mode {
        Mode::Continuous => {
            let steps = (scenario.duration / h).round() as u64;
            let tuner = LambdaTuner {
                policy: scenario.controller.lambda,
            };
            let mut w = StageWork {
                data: Data::new(model),
                law_state: LawState::default(),
                last_target: None,
            };
            // The law's second half at ODE state `o`, time `t`, gain λ, from `p` prepared on
            // `data` at the actual state of `o`: returns q̈ (and the law's σ_min).
            let finish_rhs = |data: &Data,
                              law_state: &mut LawState,
                              p: &Prepared,
                              o: &Ode,
                              t: f64,
                              lambda: f64,
                              d: &mut Ode|
             -> Result<([f64; MAX_DOF], f64, bool), String> {
                let (mut pq, mut pqd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
                pq[..n].copy_from_slice(&o.x[..n]);
                pqd[..n].copy_from_slice(&o.x[n..2 * n]);
                let acc = accelerate(
                    &scenario.controller.law,
                    model,
                    data,
                    law_state,
                    p,
                    lambda,
                    Shaping {
                        limits: ctrl.params.limits.as_ref().map(|l| ProgramLimits {
                            limits: l,
                            q: &pq,
                            qd: &pqd,
                            dt: h,
                        }),
                        ramp: ctrl.ramp_scale(t),
                    },
                )
                .map_err(|e| e.to_string())?;
                let (qdd, saturated, out) = (acc.qdd, acc.saturation.is_some(), acc.law);
                for i in 0..n {
                    d.x[i] = o.x[n + i];
                    d.x[n + i] = qdd[i];
                }
                let mut u = [0.0; MAX_DOF];
                u[..n].copy_from_slice(&o.x[..n]);
                drive_rhs(o, &u, d);
                Ok((qdd, out.sigma_min, saturated))
            };
            // The law at ODE state `o`, time `t`, gain λ (an RK4 stage); the last stage's
            // target is kept (two stages share their time).
            let rhs = |w: &mut StageWork,
                       o: &Ode,
                       t: f64,
                       lambda: f64,
                       d: &mut Ode|
             -> Result<([f64; MAX_DOF], f64, bool), String> {
                let (q, qd) = actual(o);
                let target = match w.last_target {
                    Some((tl, tg)) if tl.to_bits() == t.to_bits() => tg,
                    _ => target_at(t),
                };
                w.last_target = Some((t, target));
                let input = LawInput {
                    q: &q[..n],
                    qd: &qd[..n],
                    target: &target,
                    lambda,
                };
                let p = prepare(&scenario.controller.law, model, &mut w.data, &input)
                    .map_err(|e| e.to_string())?;
                finish_rhs(&w.data, &mut w.law_state, &p, o, t, lambda, d)
            };
            for k in 0..=steps {
                let t = k as f64 * h;
                // λ for this step from the state at its start; the same evaluation of the
                // kinematics and of the target serves the first RK4 stage and the observation.
                let (q, qd) = actual(&ode);
                // (the last stage of the step before was at `t` too when `(k−1)·h + h` rounds
                // to `k·h`)
                let target = match w.last_target {
                    Some((tl, tg)) if tl.to_bits() == t.to_bits() => tg,
                    _ => target_at(t),
                };
                w.last_target = Some((t, target));
                let input = LawInput {
                    q: &q[..n],
                    qd: &qd[..n],
                    target: &target,
                    lambda: state.lambda.lambda,
                };
                let mut k1 = Ode {
                    x: [0.0; 4 * MAX_DOF],
                };
                let (lambda, first) =
                    match prepare(&scenario.controller.law, model, &mut w.data, &input) {
                        Ok(p) => {
                            let lambda = tuner
                                .step(
                                    &mut state.lambda,
                                    &ctrl.tuner_input(&p),
                                    if k == 0 { 0.0 } else { h },
                                )
                                .lambda;
                            let first =
                                finish_rhs(&w.data, &mut w.law_state, &p, &ode, t, lambda, &mut k1);
                            (lambda, first)
                        }
                        Err(e) => {
                            diverged = Some((format!("controller fault: {e}"), t));
                            break;
                        }
                    };
                let (qdd, sigma, saturated) = match first {
                    Ok(v) => v,
                    Err(e) => {
                        diverged = Some((format!("controller fault: {e}"), t));
                        break;
                    }
                };
                metrics.program(
                    &limits_check,
                    n,
                    &ode.x[..n],
                    &ode.x[n..2 * n],
                    &qdd[..n],
                    saturated,
                );
                effort.program(t, &qdd[..n], h);
                effort.actual(t, &actual(&ode).1[..n], h);
                let seen = (target, observation(&w.data, &target, pose));
                if let Some(reason) = observe_and_trace(
                    t,
                    &actual(&ode),
                    &qdd,
                    lambda,
                    sigma,
                    &mut metrics,
                    sink,
                    &mut next_trace,
                    Some(seen),
                )? {
                    diverged = Some((reason, t));
                    break;
                }
                if k == steps {
                    break;
                }
                ticks += 1;
                let stages = rk4(&mut ode.x, len, t, h, &k1.x, |x, tau, d| {
                    let mut o = Ode { x: *d };
                    rhs(&mut w, &Ode { x: *x }, tau, lambda, &mut o)?;
                    *d = o.x;
                    Ok::<(), String>(())
                });
                if let Err(e) = stages {
                    diverged = Some((format!("controller fault: {e}"), t));
                    break;
                }
                // The limits bound each RK4 stage's acceleration, not the combination: project
                // the program back into its position range and speed limit (an outward velocity
                // at a position limit is dropped).
                if let Some(l) = &ctrl.params.limits {
                    for i in 0..n {
                        let (q, qd) = (&mut ode.x[i], n + i);
                        if *q > l.upper[i] {
                            *q = l.upper[i];
                            ode.x[qd] = ode.x[qd].min(0.0);
                        } else if *q < l.lower[i] {
                            *q = l.lower[i];
                            ode.x[qd] = ode.x[qd].max(0.0);
                        }
                        ode.x[qd] = ode.x[qd].clamp(-l.velocity[i], l.velocity[i]);
                    }
                }
            }
        }
        Mode::Discrete {
            period,
            delay,
            hold,
            velocity,
        } => {
            let ticks_total = (scenario.duration / period).round() as u64;
            // The plant: the drives, sub-stepped at the simulation step.
            let mut plant = DrivePlant::new(scenario.drive, n, &scenario.q0, &scenario.qd0, h);
            // The measurements `delay` ticks old (and the one before, for a differenced
            // velocity); before the first tick the plant was at rest at q0.
            let initial = plant.measure();
            let mut line = match MeasurementLine::new(delay, initial) {
                Some(l) => l,
                None => {
                    // Refused when the scenario loads; kept for scenarios built in code.
                    diverged = Some((
                        format!("delay of {delay} ticks exceeds the supported {MAX_DELAY_TICKS}"),
                        0.0,
                    ));
                    MeasurementLine::new(0, initial).expect("a line of one tick fits")
                }
            };
            let mut lambda = state.lambda.lambda;
            let mut last_status_sigma = f64::INFINITY;
            // Measured-target mode: the controller sees only the estimate.
            let mut measured = match &scenario.measured {
                Some(setup) => match crate::measured::MeasuredRun::new(setup, ctrl, &state) {
                    Ok(mut m) => {
                        if let Some(c) = truth.conveyor() {
                            m.set_conveyor(c.clone());
                        }
                        Some(m)
                    }
                    Err(e) => {
                        diverged = Some((format!("measured mode: {e}"), 0.0));
                        None
                    }
                },
                None => None,
            };
            for k in 0..=ticks_total {
                if diverged.is_some() {
                    break;
                }
                let t = k as f64 * period;
                // Measure now; use the measurement from `delay` ticks ago.
                let now = plant.measure();
                line.push(now);
                let (mq, mut mqd) = line.get(delay);
                match velocity {
                    Velocity::Measured => {}
                    Velocity::Difference => {
                        let prev = line.get(delay + 1).0;
                        for i in 0..n {
                            mqd[i] = (mq[i] - prev[i]) / period;
                        }
                    }
                    Velocity::Program => mqd = state.program.qd,
                }
                if let Some(reason) = observe_and_trace(
                    t,
                    &now,
                    &last_qdd,
                    lambda,
                    last_status_sigma,
                    &mut metrics,
                    sink,
                    &mut next_trace,
                    None,
                )? {
                    diverged = Some((reason, t));
                    break;
                }
                effort.actual(t, &now.1[..n], period);
                if k == ticks_total {
                    break;
                }
                let before = state.program;
                let out = match measured.as_mut() {
                    Some(m) => m.tick(&mut state, t, &mq[..n], &mqd[..n], period, &target_at),
                    None => ctrl.step(
                        &mut state,
                        &TickInput {
                            q: &mq[..n],
                            qd: &mqd[..n],
                            target: &target_at(t),
                        },
                        period,
                    ),
                };
                ticks += 1;
                if let TickStatus::Fault(e) = out.status {
                    diverged = Some((format!("controller fault: {e}"), t));
                    break;
                }
                lambda = out.lambda;
                last_qdd = out.qdd;
                metrics.program(
                    &limits_check,
                    n,
                    &out.q_program[..n],
                    &out.qd_program[..n],
                    &out.qdd[..n],
                    out.saturation.is_some(),
                );
                effort.program(t, &out.qdd[..n], period);
                last_status_sigma = out.law.map_or(f64::INFINITY, |l| l.sigma_min);
                // Plant over [t, t + period].
                let segment = match hold {
                    Hold::Acceleration => ProgramSegment::Acceleration {
                        q: before.q,
                        qd: before.qd,
                        qdd: out.qdd,
                    },
                    Hold::Position => ProgramSegment::Position {
                        q: out.q_program,
                        qd: out.qd_program,
                    },
                };
                if let Err(e) = plant.advance(&segment, period) {
                    diverged = Some((format!("plant: {e}"), t));
                    break;
                }
            }
            if let Some(m) = &measured {
                measured_report = m.report();
            }
        }
    }
    sink.end()?;
    let tick = match scenario.mode {
        Mode::Continuous => h,
        Mode::Discrete { period, .. } => period,
    };
    let (pa_rms, pa_rms_max, pa_peak, pa_peak_max) = effort.program_accel.report(n);
    let (pj_rms, pj_rms_max, pj_peak, pj_peak_max) = effort.program_jerk.report(n);
    let (aa_rms, aa_rms_max, aa_peak, aa_peak_max) = effort.actual_accel.report(n);
    let (aj_rms, aj_rms_max, aj_peak, aj_peak_max) = effort.actual_jerk.report(n);
    let settle_time_s =
        if metrics.settled_once && metrics.final_error < metrics.threshold && diverged.is_none() {
            Some(metrics.last_above.unwrap_or(0.0))
        } else {
            None
        };
    Ok(Summary {
        settle_time_s,
        final_error_m: metrics.final_error,
        max_error_after_settle_m: settle_time_s.map(|_| metrics.max_after),
        rms_error_after_settle_m: match (metrics.rms_from, settle_time_s) {
            (Some(_), _) if metrics.n_from > 0 => {
                Some((metrics.sum_sq_from / metrics.n_from as f64).sqrt())
            }
            (None, Some(_)) if metrics.n_after > 0 => {
                Some((metrics.sum_sq_after / metrics.n_after as f64).sqrt())
            }
            _ => None,
        },
        rejected_measurements: measured_report.counters.rejected,
        measurements_used: measured_report.counters.accepted,
        target_lost: measured_report.target_lost_at.is_some(),
        target_lost_at_s: measured_report.target_lost_at,
        ended_at_rest: metrics.final_speed < crate::measured::REST_SPEED,
        phi_rise_deg: metrics.phi_rise,
        max_joint_speed: metrics.max_speed,
        max_joint_accel: metrics.max_accel,
        diverged: diverged.is_some(),
        diverged_at_s: diverged.as_ref().map(|d| d.1),
        diverged_reason: diverged.map(|d| d.0),
        ticks,
        min_singular_value: metrics.min_sigma,
        saturated_ticks: metrics.saturated,
        limit_violations: metrics.violations,
        actual_limit_violations: metrics.actual_violations,
        lambda_used_min: metrics.lambda_min,
        lambda_used_max: metrics.lambda_max,
        orientation_final_error_rad: metrics.e_rot,
        duration_s: scenario.duration,
        wall_time_s: wall.elapsed().as_secs_f64(),
        lambda_bounds: scenario.lambda_bounds.clone(),
        time_at_limit_s: metrics.saturated as f64 * tick,
        program_accel_rms_rad_s2: pa_rms,
        program_accel_rms_max_rad_s2: pa_rms_max,
        program_accel_peak_rad_s2: pa_peak,
        program_accel_peak_max_rad_s2: pa_peak_max,
        program_jerk_rms_rad_s3: pj_rms,
        program_jerk_rms_max_rad_s3: pj_rms_max,
        program_jerk_peak_rad_s3: pj_peak,
        program_jerk_peak_max_rad_s3: pj_peak_max,
        actual_accel_rms_rad_s2: aa_rms,
        actual_accel_rms_max_rad_s2: aa_rms_max,
        actual_accel_peak_rad_s2: aa_peak,
        actual_accel_peak_max_rad_s2: aa_peak_max,
        actual_jerk_rms_rad_s3: aj_rms,
        actual_jerk_rms_max_rad_s3: aj_rms_max,
        actual_jerk_peak_rad_s3: aj_peak,
        actual_jerk_peak_max_rad_s3: aj_peak_max,
    })
}
