//! What a run measures: the error and limit [`Metrics`], the [`Effort`] accumulators, the
//! [`Observer`] that records them (and the trace) from the true state and target, the
//! divergence checks, and the [`Summary`] built from them at the end.

use nalgebra::Vector3;
use pursuit_core::control::lambda::angle_between;
use pursuit_core::control::limits::JointLimits;
use pursuit_core::{kinematics, Data, Model, TargetState, MAX_DOF};

use super::{Sample, SimError, Summary, TraceSink};
use crate::error_stats::ErrorStats;
use crate::measured::{MeasuredReport, Truth};
use crate::scenario::Scenario;

/// RMS and peak of |x| per joint over a window of samples.
#[derive(Debug, Clone, Copy, Default)]
struct JointStat {
    sum_sq: [f64; MAX_DOF],
    peak: [f64; MAX_DOF],
    count: u64,
}

/// (RMS per joint, worst RMS, peak per joint, worst peak) of a [`JointStat`].
type JointReport = (
    Option<Vec<Option<f64>>>,
    Option<f64>,
    Option<Vec<Option<f64>>>,
    Option<f64>,
);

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
    fn report(&self, n: usize) -> JointReport {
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
pub(super) struct Effort {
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
    pub(super) fn actual(&mut self, t: f64, qd: &[f64], dt: f64) {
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

/// Observation of the true loop state (for metrics), independent of what the controller sees.
pub(super) struct Observation {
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
pub(super) fn observation(data: &Data, target: &TargetState, pose: bool) -> Observation {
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

/// Running metrics.
struct Metrics {
    /// |e| of the tool against the true target.
    errors: ErrorStats,
    rms_from: Option<f64>,
    sum_sq_from: f64,
    n_from: u64,
    final_speed: f64,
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
    fn new(threshold: f64, rms_from: Option<f64>) -> Metrics {
        Metrics {
            errors: ErrorStats::new(threshold),
            rms_from,
            sum_sq_from: 0.0,
            n_from: 0,
            final_speed: f64::NAN,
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
    fn program(&mut self, l: &JointLimits, q: &[f64], qd: &[f64], qdd: &[f64], saturated: bool) {
        if saturated {
            self.saturated += 1;
        }
        if (0..q.len()).any(|i| !l.admits(i, q[i], qd[i], qdd[i])) {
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
        self.errors.record(t, obs.e_norm);
        if self.rms_from.is_some_and(|from| t + 1e-12 >= from) {
            self.sum_sq_from += obs.e_norm * obs.e_norm;
            self.n_from += 1;
        }
        self.final_speed = qd.iter().fold(0.0, |m: f64, v| m.max(v.abs()));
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

/// The actual joint state (positions, velocities; first n of each).
pub(super) type JointState = ([f64; MAX_DOF], [f64; MAX_DOF]);

/// How a mode's run ended.
#[derive(Default)]
pub(super) struct Outcome {
    /// Why and when the run diverged, if it did.
    pub(super) diverged: Option<(String, f64)>,
    /// Controller ticks (continuous mode: integration steps).
    pub(super) ticks: u64,
    /// The measured-target counters (default without `[measurement]`).
    pub(super) measured: MeasuredReport,
}

/// Records the metrics, the effort and the trace of a run from the true state and target.
pub(super) struct Observer<'a> {
    model: &'a Model,
    n: usize,
    pose: bool,
    truth: &'a Truth<'a>,
    /// The workspace of the observation's kinematics.
    data: Data,
    /// Program limit violations are counted against the model's limits whether or not the
    /// controller enforces them.
    limits_check: JointLimits,
    metrics: Metrics,
    /// The effort accumulators (the modes feed the actual velocities in their own order).
    pub(super) effort: Effort,
    sink: &'a mut dyn TraceSink,
    next_trace: f64,
    trace_every: f64,
}

impl<'a> Observer<'a> {
    /// An observer of `scenario`'s run against the true target `truth`, writing to `sink`.
    pub(super) fn new(
        scenario: &'a Scenario,
        truth: &'a Truth<'a>,
        pose: bool,
        sink: &'a mut dyn TraceSink,
    ) -> Observer<'a> {
        let model = &scenario.model;
        Observer {
            model,
            n: model.nq(),
            pose,
            truth,
            data: Data::new(model),
            limits_check: JointLimits::from_model(model),
            metrics: Metrics::new(scenario.settle_threshold, scenario.rms_from),
            effort: Effort::new(scenario.rms_from),
            sink,
            next_trace: 0.0,
            trace_every: scenario.trace_every,
        }
    }

    /// Starts the trace.
    pub(super) fn begin(&mut self) -> Result<(), SimError> {
        self.sink.begin(self.model, self.pose)?;
        Ok(())
    }

    /// Ends the trace.
    pub(super) fn end(&mut self) -> Result<(), SimError> {
        self.sink.end()?;
        Ok(())
    }

    /// The program of one tick `[t, t + dt]` (positions, velocities, the acceleration held;
    /// whether a limit scaled or clamped it): saturation, violations, program effort.
    pub(super) fn program(
        &mut self,
        t: f64,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        saturated: bool,
        dt: f64,
    ) {
        self.metrics
            .program(&self.limits_check, q, qd, qdd, saturated);
        self.effort.program(t, qdd, dt);
    }

    /// Record metrics and (maybe) a trace row for the actual state `(q, qd)` at `t`; returns
    /// the reason if the run diverged. `seen`: the target at `t` and the observation, when the
    /// caller has them already (the kinematics of the actual state evaluated for the law).
    pub(super) fn observe_and_trace(
        &mut self,
        t: f64,
        (q, qd): &JointState,
        qdd: &[f64; MAX_DOF],
        lambda: f64,
        sigma: f64,
        seen: Option<(TargetState, Observation)>,
    ) -> Result<Option<String>, SimError> {
        let (q, qd, n) = (*q, *qd, self.n);
        let (target, obs) = match seen {
            Some(s) => s,
            None => {
                let target = self.truth.at(t);
                let seen = observe(
                    self.model,
                    &mut self.data,
                    &q[..n],
                    &qd[..n],
                    &target,
                    self.pose,
                );
                let Some(obs) = seen else {
                    return Ok(Some("non-finite value".into()));
                };
                (target, obs)
            }
        };
        self.metrics
            .record(t, &obs, &qd[..n], &qdd[..n], lambda, sigma);
        if (0..n).any(|i| !self.limits_check.admits(i, q[i], qd[i], 0.0)) {
            self.metrics.actual_violations += 1;
        }
        if t + 1e-9 >= self.next_trace {
            self.sink.sample(&Sample {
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
            self.next_trace += self.trace_every;
        }
        Ok(divergence(self.model, &q[..n], &qd[..n], obs.e_norm))
    }

    /// The summary of the run that ended with `outcome` (`tick`: the controller period, or
    /// the integration step in continuous mode).
    pub(super) fn summary(
        &self,
        scenario: &Scenario,
        outcome: Outcome,
        tick: f64,
        wall_time_s: f64,
    ) -> Summary {
        let (m, n) = (&self.metrics, self.n);
        let (pa_rms, pa_rms_max, pa_peak, pa_peak_max) = self.effort.program_accel.report(n);
        let (pj_rms, pj_rms_max, pj_peak, pj_peak_max) = self.effort.program_jerk.report(n);
        let (aa_rms, aa_rms_max, aa_peak, aa_peak_max) = self.effort.actual_accel.report(n);
        let (aj_rms, aj_rms_max, aj_peak, aj_peak_max) = self.effort.actual_jerk.report(n);
        let Outcome {
            diverged,
            ticks,
            measured,
        } = outcome;
        // A diverged run did not settle.
        let settle_time_s = m.errors.settle_time().filter(|_| diverged.is_none());
        Summary {
            settle_time_s,
            final_error_m: m.errors.last(),
            max_error_after_settle_m: settle_time_s.map(|_| m.errors.max_after_settle()),
            rms_error_after_settle_m: match (m.rms_from, settle_time_s) {
                (Some(_), _) if m.n_from > 0 => Some((m.sum_sq_from / m.n_from as f64).sqrt()),
                (None, Some(_)) => m.errors.rms_after_settle(),
                _ => None,
            },
            rejected_measurements: measured.counters.rejected,
            measurements_used: measured.counters.accepted,
            target_lost: measured.target_lost_at.is_some(),
            target_lost_at_s: measured.target_lost_at,
            ended_at_rest: m.final_speed < crate::measured::REST_SPEED,
            phi_rise_deg: m.phi_rise,
            max_joint_speed: m.max_speed,
            max_joint_accel: m.max_accel,
            diverged: diverged.is_some(),
            diverged_at_s: diverged.as_ref().map(|d| d.1),
            diverged_reason: diverged.map(|d| d.0),
            ticks,
            min_singular_value: m.min_sigma,
            saturated_ticks: m.saturated,
            limit_violations: m.violations,
            actual_limit_violations: m.actual_violations,
            lambda_used_min: m.lambda_min,
            lambda_used_max: m.lambda_max,
            orientation_final_error_rad: m.e_rot,
            duration_s: scenario.duration,
            wall_time_s,
            lambda_bounds: scenario.lambda_bounds.clone(),
            time_at_limit_s: m.saturated as f64 * tick,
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
        }
    }
}
