//! The pursuit law (paper eq. 5) with a singularity-robust solve.
//!
//! Inputs: measured joint state `(q, q̇)`, target `(r_d, ṙ_d, r̈_d)` (and orientation for 6-D
//! tasks), gain `λ`. Output: program joint acceleration
//!
//! ```text
//! q̈ = J⁺_μ · ( r̈_d + 2ξλ·ė + λ²·e − J̇·q̇ ),   e = r_d − r_f,  ė = ṙ_d − J·q̇
//! ```
//!
//! For a position task `J` is the 3 linear rows; for a pose task the orientation error is the
//! rotation vector `log(R_d·R_fᵀ)` and `ė_θ = ω_d − ω_f`. `J⁺_μ = Jᵀ(JJᵀ + μ²I)⁻¹`: with `μ = 0`
//! and a square `J` this is exactly `J⁻¹`; the damping `μ` rises smoothly from 0 as the smallest
//! singular value `σ_min` of `J` falls below `sigma_threshold` (`μ² = μ²_max·(1 − (σ/σ₀)²)`),
//! so `q̈` stays continuous through singular configurations.

use nalgebra::{Cholesky, SMatrix, SVector, Vector3, Vector6};

use crate::kinematics::{kinematics, Data, KinematicsError};
use crate::math::so3_log;
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

/// What the tool must track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// Position of the tool point only (3 rows; the paper's experiment).
    Position,
    /// Position and orientation (6 rows).
    Pose,
}

impl Task {
    /// Rows of the task Jacobian.
    pub fn rows(self) -> usize {
        match self {
            Task::Position => 3,
            Task::Pose => 6,
        }
    }
}

/// How the orientation error is formed in a pose task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OrientationError {
    /// Rotation vector of `R_d·R_fᵀ` (correct for large errors). Default.
    Log,
    /// The paper's `θ_d − θ_f` (difference of rotation vectors); kept for comparison.
    VectorDifference,
}

/// Parameters of the law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawParams {
    /// Damping `ξ` of the reference error dynamics.
    pub xi: f64,
    /// Position or pose task.
    pub task: Task,
    /// Orientation error form for pose tasks.
    pub orientation_error: OrientationError,
    /// `σ₀`: below this smallest singular value of `J` the solve is damped `[m]` (J's units).
    pub sigma_threshold: f64,
    /// `μ_max`: the damping reached at `σ_min = 0`.
    pub max_damping: f64,
    /// Null-space motion of redundant tasks (more joints than task rows).
    pub nullspace: Nullspace,
    /// Position error beyond which the target counts as out of reach `[m]`: the error is
    /// clamped to this length and the feed-forward dropped (∞ = never, the paper's law).
    pub max_error: f64,
    /// Fade the Cartesian demand as `(σ_min/σ₀)²` below `σ₀` (MoveIt Servo's singularity
    /// slowdown, at the acceleration level).
    pub singularity_slowdown: bool,
}

/// The posture objective of the spare joints of a redundant task (more joints than task rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Posture {
    /// Hold the start posture: the joints the task does not need stay where they were at the
    /// first evaluation (or at [`LawState::set_posture`]). Default.
    #[default]
    Hold,
    /// Centre each joint with position limits in its range (continuous joints: damping only).
    Centre,
    /// No posture objective: only the self-motion damping.
    Off,
}

/// The secondary task, projected into the null space of the task Jacobian (and, near a
/// singularity, into the damped directions):
/// `q̈_ns,i = k_p·w_i·(q*_i − q_i) − k_d·q̇_i`, with `q*` the start posture ([`Posture::Hold`])
/// or the middle of the joint's range ([`Posture::Centre`]), plus damping of the self-motion.
/// The posture term acts only with spare joints (a square task keeps only the damping, which
/// matters in the damped directions near a singularity); for a regular square task the whole
/// term has no effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nullspace {
    /// What the spare joints aim at.
    pub posture: Posture,
    /// Posture gain `k_p` `[1/s²]` (0: no posture term).
    pub gain: f64,
    /// Self-motion damping `k_d` `[1/s]`.
    pub damping: f64,
    /// Weight `w_i` of each joint's posture term (≥ 0; 0 leaves a joint free; default 1).
    pub weights: [f64; MAX_DOF],
}

impl Default for Nullspace {
    fn default() -> Self {
        Nullspace {
            posture: Posture::Hold,
            gain: 4.0,
            damping: 4.0,
            weights: [1.0; MAX_DOF],
        }
    }
}

impl Default for LawParams {
    fn default() -> Self {
        LawParams {
            xi: 0.8,
            task: Task::Position,
            orientation_error: OrientationError::Log,
            sigma_threshold: 0.02,
            max_damping: 0.05,
            nullspace: Nullspace::default(),
            singularity_slowdown: true,
            max_error: f64::INFINITY,
        }
    }
}

/// Inputs of one evaluation.
#[derive(Debug, Clone, Copy)]
pub struct LawInput<'a> {
    /// Measured joint positions `[rad]`.
    pub q: &'a [f64],
    /// Measured joint velocities `[rad/s]`.
    pub qd: &'a [f64],
    /// Target at this instant.
    pub target: &'a TargetState,
    /// Gain `λ` `[1/s]`.
    pub lambda: f64,
}

/// Outputs of one evaluation (first `task.rows()` entries of the 6-vectors used).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Program joint accelerations `[rad/s²]` (first n used): `qdd_drift + qdd_task`.
    pub qdd: [f64; MAX_DOF],
    /// The part that does not scale with the Cartesian demand: `J⁺(−J̇q̇ − J·q̈_ns) + q̈_ns`.
    pub qdd_drift: [f64; MAX_DOF],
    /// The part from the Cartesian demand `J⁺(r̈_d + 2ξλė + λ²e)`; joint limits scale it.
    pub qdd_task: [f64; MAX_DOF],
    /// Pose error `e = r_d − r_f` `[m, rad]`.
    pub error: Vector6<f64>,
    /// Error rate `ė = ṙ_d − ṙ_f`.
    pub error_dot: Vector6<f64>,
    /// Actual tool velocity `ṙ_f = J q̇` `[v; ω]`.
    pub tool_velocity: Vector6<f64>,
    /// Commanded Cartesian acceleration `r̈_d + 2ξλė + λ²e`.
    pub commanded_accel: Vector6<f64>,
    /// Smallest singular value of the task Jacobian (estimate, see module docs).
    pub sigma_min: f64,
    /// Damping `μ` applied in the solve (0 away from singularities).
    pub damping: f64,
}

/// Why an evaluation failed (Copy; no allocation).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LawError {
    /// Bad joint vector.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// A non-finite target or gain.
    #[error("non-finite target or gain")]
    NonFinite,
    /// The damped system could not be factorised (non-finite Jacobian).
    #[error("the task Jacobian could not be factorised")]
    Singular,
    /// The task has more rows than the robot has joints.
    #[error("a {rows}-row task needs at least {rows} joints, the robot has {n}")]
    Underactuated {
        /// Task rows.
        rows: usize,
        /// Joints.
        n: usize,
    },
}

/// State of the law kept between evaluations: the warm start of the σ_min estimate and the
/// posture [`Posture::Hold`] holds (latched from the measured `q` of the first evaluation
/// unless set).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawState {
    sigma_vector: Option<Vector6<f64>>,
    posture: Option<[f64; MAX_DOF]>,
}

impl LawState {
    /// Hold this posture (first n joints used) instead of the first evaluation's `q`.
    pub fn set_posture(&mut self, q: &[f64]) {
        let mut p = [0.0; MAX_DOF];
        for (o, v) in p.iter_mut().zip(q) {
            *o = *v;
        }
        self.posture = Some(p);
    }

    /// The posture held, once latched.
    pub fn posture(&self) -> Option<&[f64; MAX_DOF]> {
        self.posture.as_ref()
    }
}

/// The λ-independent part of an evaluation: kinematics, errors, feed-forward and `J̇q̇`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prepared {
    /// Pose error `e = r_d − r_f` (angular rows zero for a position task).
    pub error: Vector6<f64>,
    /// Error rate `ė = ṙ_d − ṙ_f`.
    pub error_dot: Vector6<f64>,
    /// Feed-forward `r̈_d` `[m/s², rad/s²]`.
    pub feed_forward: Vector6<f64>,
    /// Target velocity `ṙ_d` `[v; ω]`.
    pub target_velocity: Vector6<f64>,
    /// Actual tool velocity `ṙ_f = J q̇`.
    pub tool_velocity: Vector6<f64>,
    /// `J̇ q̇`.
    pub jdot_qd: Vector6<f64>,
    /// The measured joint state the evaluation was made at.
    pub q: [f64; MAX_DOF],
    /// Measured joint velocities.
    pub qd: [f64; MAX_DOF],
}

/// Evaluate the law: kinematics at the measured state, then `q̈` for `input.lambda`.
pub fn evaluate(
    params: &LawParams,
    model: &Model,
    data: &mut Data,
    state: &mut LawState,
    input: &LawInput,
) -> Result<LawOutput, LawError> {
    let prepared = prepare(params, model, data, input)?;
    finish(params, model, data, state, &prepared, input.lambda)
}

/// First half of [`evaluate`]: everything that does not depend on λ (so that the λ tuner can
/// run between the halves without computing the kinematics twice). `input.lambda` is ignored.
pub fn prepare(
    params: &LawParams,
    model: &Model,
    data: &mut Data,
    input: &LawInput,
) -> Result<Prepared, LawError> {
    let n = model.nq();
    let m = params.task.rows();
    if n < m {
        return Err(LawError::Underactuated { rows: m, n });
    }
    if !input.target.is_finite() {
        return Err(LawError::NonFinite);
    }
    kinematics(model, data, input.q, input.qd)?;
    let (_, jd) = data.jacobian_buf();
    let tool = data.world_from_tool();
    let t = input.target;
    let twist = *data.tool_twist();

    let mut p = Prepared {
        error: Vector6::zeros(),
        error_dot: Vector6::zeros(),
        feed_forward: Vector6::zeros(),
        target_velocity: Vector6::zeros(),
        tool_velocity: twist,
        jdot_qd: Vector6::zeros(),
        q: [0.0; MAX_DOF],
        qd: [0.0; MAX_DOF],
    };
    p.q[..n].copy_from_slice(input.q);
    p.qd[..n].copy_from_slice(input.qd);
    let ep: Vector3<f64> = t.position - tool.translation.vector;
    p.error.fixed_rows_mut::<3>(0).copy_from(&ep);
    p.error_dot
        .fixed_rows_mut::<3>(0)
        .copy_from(&(t.velocity - twist.fixed_rows::<3>(0)));
    p.feed_forward
        .fixed_rows_mut::<3>(0)
        .copy_from(&t.acceleration);
    p.target_velocity
        .fixed_rows_mut::<3>(0)
        .copy_from(&t.velocity);
    if m == 6 {
        let eo = match params.orientation_error {
            OrientationError::Log => so3_log(&(t.orientation * tool.rotation.inverse())),
            OrientationError::VectorDifference => so3_log(&t.orientation) - so3_log(&tool.rotation),
        };
        p.error.fixed_rows_mut::<3>(3).copy_from(&eo);
        p.error_dot
            .fixed_rows_mut::<3>(3)
            .copy_from(&(t.angular_velocity - twist.fixed_rows::<3>(3)));
        p.feed_forward
            .fixed_rows_mut::<3>(3)
            .copy_from(&t.angular_acceleration);
        p.target_velocity
            .fixed_rows_mut::<3>(3)
            .copy_from(&t.angular_velocity);
    }
    let mut qd_buf = SVector::<f64, MAX_DOF>::zeros();
    qd_buf.as_mut_slice()[..n].copy_from_slice(input.qd);
    p.jdot_qd = jd * qd_buf;
    if m == 3 {
        p.jdot_qd.fixed_rows_mut::<3>(3).fill(0.0);
    }
    Ok(p)
}

/// Second half of [`evaluate`]: `q̈` for gain `lambda`, from a [`Prepared`] made on the same
/// `data`.
pub fn finish(
    params: &LawParams,
    model: &Model,
    data: &Data,
    state: &mut LawState,
    p: &Prepared,
    lambda: f64,
) -> Result<LawOutput, LawError> {
    if !lambda.is_finite() {
        return Err(LawError::NonFinite);
    }
    let n = model.nq();
    let m = params.task.rows();
    let (j, _) = data.jacobian_buf();
    let (k1, k2) = (2.0 * params.xi * lambda, lambda * lambda);
    // Beyond `max_error` (an unreachable or lost target) the error is clamped to that length and
    // the feed-forward dropped: the tool is regulated towards the target, with the tool velocity
    // damped, instead of being driven at an ever larger demand.
    let e_norm = p.error.fixed_rows::<3>(0).norm();
    let commanded = if e_norm > params.max_error {
        let scale = params.max_error / e_norm;
        let tool_v = p.tool_velocity;
        let mut ed = -tool_v;
        if m == 3 {
            ed.fixed_rows_mut::<3>(3).fill(0.0);
        }
        ed * k1 + p.error * (k2 * scale)
    } else {
        p.feed_forward + p.error_dot * k1 + p.error * k2
    };
    // Secondary acceleration z, projected: q̈ = z + J⁺(b − J z) = J⁺b + (I − J⁺J) z. For a
    // redundant task (I − J⁺J) is the null space; for a square task it vanishes while J is
    // regular (μ = 0) and near a singularity it is the damped direction, where z's velocity
    // damping keeps the unreachable motion from oscillating.
    let mut z = [0.0; MAX_DOF];
    {
        let ns = &params.nullspace;
        // The posture held: latched at the first evaluation's measured q unless set.
        let held = *state.posture.get_or_insert(p.q);
        for (i, jt) in model.joints().iter().enumerate() {
            // The posture term is the redundancy resolution: only with spare joints.
            let aim = match (ns.posture, jt.position_limits) {
                _ if n <= m => None,
                (Posture::Hold, _) => Some(held[i]),
                (Posture::Centre, Some([lo, hi])) => Some(0.5 * (lo + hi)),
                (Posture::Centre, None) | (Posture::Off, _) => None,
            };
            let posture = aim.map_or(0.0, |a| ns.gain * ns.weights[i] * (a - p.q[i]));
            z[i] = posture - ns.damping * p.qd[i];
        }
    }
    let z_vec = SVector::<f64, MAX_DOF>::from_column_slice(&z);
    let mut b_drift = -p.jdot_qd - j * z_vec;
    let mut b_task = commanded;
    for r in m..6 {
        b_drift[r] = 0.0;
        b_task[r] = 0.0;
    }
    let (y, sigma_min, damping) =
        solve_damped(j, m, &b_drift, &b_task, params, &mut state.sigma_vector)?;
    // Singularity slowdown: below σ₀ the Cartesian demand fades as (σ_min/σ₀)², so the arm
    // comes to rest at an unreachable boundary instead of being driven through it.
    let s0 = params.sigma_threshold;
    let slowdown = if params.singularity_slowdown && s0 > 0.0 && sigma_min < s0 {
        (sigma_min / s0).powi(2)
    } else {
        1.0
    };
    let mut qdd = [0.0; MAX_DOF];
    let mut qdd_drift = [0.0; MAX_DOF];
    let mut qdd_task = [0.0; MAX_DOF];
    // Jᵀ·[y₀ y₁] (rows beyond m of y are zero)
    let jty: SMatrix<f64, MAX_DOF, 2> = j.transpose() * y;
    for c in 0..n {
        let (d, t) = (z[c] + jty[(c, 0)], jty[(c, 1)]);
        qdd_drift[c] = d;
        qdd_task[c] = t * slowdown;
        qdd[c] = d + t * slowdown;
    }
    if qdd.iter().any(|v| !v.is_finite()) {
        return Err(LawError::Singular);
    }
    Ok(LawOutput {
        qdd,
        qdd_drift,
        qdd_task,
        error: p.error,
        error_dot: p.error_dot,
        tool_velocity: p.tool_velocity,
        commanded_accel: commanded,
        sigma_min,
        damping,
    })
}

/// Solve `(JJᵀ + μ²I) [y₀ y₁] = [b₀ b₁]` on the first `m` rows, choosing `μ` from `σ_min(J)`.
/// Returns `([y₀ y₁], σ_min, μ)`.
pub(crate) fn solve_damped(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    b0: &Vector6<f64>,
    b1: &Vector6<f64>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 2>, f64, f64), LawError> {
    if m == 3 {
        solve_rows::<3>(j, b0, b1, params, warm)
    } else {
        solve_rows::<6>(j, b0, b1, params, warm)
    }
}

fn solve_rows<const M: usize>(
    j: &SMatrix<f64, 6, MAX_DOF>,
    b0: &Vector6<f64>,
    b1: &Vector6<f64>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 2>, f64, f64), LawError> {
    // JJᵀ as one static product: the buffer's columns beyond n are zero.
    let jm = j.fixed_rows::<M>(0);
    let mut a: SMatrix<f64, M, M> = jm * jm.transpose();
    let rhs = SMatrix::<f64, M, 2>::from_fn(|r, c| if c == 0 { b0[r] } else { b1[r] });
    let widen = |y: SVector<f64, M>| {
        let mut o = Vector6::zeros();
        o.fixed_rows_mut::<M>(0).copy_from(&y);
        o
    };
    let widen2 = |y: SMatrix<f64, M, 2>| {
        let mut o = SMatrix::<f64, 6, 2>::zeros();
        o.fixed_rows_mut::<M>(0).copy_from(&y);
        o
    };
    // σ_min² = smallest eigenvalue of JJᵀ by inverse iteration, warm-started from the last call
    // (one step when warm, four from scratch). An exactly singular JJᵀ (no Cholesky factor)
    // counts as σ_min = 0.
    let (chol, sigma_min) = match Cholesky::new(a) {
        Some(chol) => {
            let (mut x, iterations) = match warm {
                Some(w)
                    if w.iter().all(|v| v.is_finite()) && w.fixed_rows::<M>(0).norm() > 1e-6 =>
                {
                    (SVector::<f64, M>::from_fn(|r, _| w[r]), 1)
                }
                _ => (SVector::<f64, M>::from_element(1.0), 4),
            };
            x.normalize_mut();
            let mut eig = f64::INFINITY;
            for _ in 0..iterations {
                let y = chol.solve(&x);
                let norm = y.norm();
                if !norm.is_finite() || norm <= 0.0 {
                    eig = 0.0;
                    break;
                }
                // Rayleigh quotient of JJᵀ at y: yᵀ(JJᵀ)y / yᵀy = yᵀx / yᵀy.
                eig = x.dot(&y) / y.dot(&y);
                x = y / norm;
            }
            *warm = Some(widen(x));
            (Some(chol), eig.max(0.0).sqrt())
        }
        None => (None, 0.0),
    };
    let s0 = params.sigma_threshold;
    match chol {
        Some(chol) if !(s0 > 0.0 && sigma_min < s0) => {
            Ok((widen2(chol.solve(&rhs)), sigma_min, 0.0))
        }
        _ => {
            let ratio = if s0 > 0.0 { sigma_min / s0 } else { 0.0 };
            let mu2 = params.max_damping * params.max_damping * (1.0 - ratio * ratio);
            for r in 0..M {
                a[(r, r)] += mu2;
            }
            let chol = Cholesky::new(a).ok_or(LawError::Singular)?;
            Ok((widen2(chol.solve(&rhs)), sigma_min, mu2.sqrt()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The KR 30-3 (six joints) on a position task (three spare joints), at rest at `q` with
    /// the target at the tool of a fixed `q0`: `q̈` for a posture objective and |J·q̈| on the
    /// task rows.
    fn eval(posture: Posture, state: &mut LawState, q: &[f64; 6]) -> ([f64; MAX_DOF], f64) {
        let model = Model::preset("kr30-3").unwrap();
        let mut data = Data::new(&model);
        let q0 = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
        crate::forward_kinematics(&model, &mut data, &q0).unwrap();
        let target = TargetState::at_rest(data.world_from_tool().translation.vector);
        let params = LawParams {
            nullspace: Nullspace {
                posture,
                ..Nullspace::default()
            },
            ..LawParams::default()
        };
        let input = LawInput {
            q,
            qd: &[0.0; 6],
            target: &target,
            lambda: 12.0,
        };
        let out = evaluate(&params, &model, &mut data, state, &input).unwrap();
        // J·q̈ on the task rows: the posture term must not disturb the task.
        let (j, _) = data.jacobian_buf();
        let qdd = SVector::<f64, MAX_DOF>::from_column_slice(&out.qdd);
        let task = (j * qdd).fixed_rows::<3>(0).norm();
        (out.qdd, task)
    }

    #[test]
    fn hold_latches_the_first_posture_and_centre_aims_at_the_middle() {
        let q0 = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
        let norm = |v: &[f64; MAX_DOF]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        // Hold: at the start posture with the task met, nothing moves; the posture is latched.
        let mut st = LawState::default();
        let (qdd, _) = eval(Posture::Hold, &mut st, &q0);
        assert!(norm(&qdd) < 1e-12, "{qdd:?}");
        assert_eq!(&st.posture().unwrap()[..6], &q0);
        // Off: nothing either.
        let (qdd, _) = eval(Posture::Off, &mut LawState::default(), &q0);
        assert!(norm(&qdd) < 1e-12, "{qdd:?}");
        // Centre: the joints away from the middle of their ranges move, in the null space only.
        let (qdd, task) = eval(Posture::Centre, &mut LawState::default(), &q0);
        assert!(norm(&qdd) > 0.1 && task < 1e-9, "{qdd:?} {task}");
        // A posture set elsewhere (wrist A4 0.2 rad further) pulls A4 back, in the null space.
        let mut st = LawState::default();
        let mut p = q0;
        p[3] += 0.2;
        st.set_posture(&p);
        let (qdd, task) = eval(Posture::Hold, &mut st, &q0);
        assert!(qdd[3] > 0.0 && task < 1e-9, "{qdd:?} {task}");
        // Weights: a zero weight frees a joint from the posture.
        let model = Model::preset("kr30-3").unwrap();
        let mut data = Data::new(&model);
        crate::forward_kinematics(&model, &mut data, &q0).unwrap();
        let target = TargetState::at_rest(data.world_from_tool().translation.vector);
        let mut weights = [1.0; MAX_DOF];
        weights[3] = 0.0;
        let params = LawParams {
            nullspace: Nullspace {
                posture: Posture::Hold,
                weights,
                ..Nullspace::default()
            },
            ..LawParams::default()
        };
        let mut st = LawState::default();
        st.set_posture(&p);
        let input = LawInput {
            q: &q0,
            qd: &[0.0; 6],
            target: &target,
            lambda: 12.0,
        };
        let out = evaluate(&params, &model, &mut data, &mut st, &input).unwrap();
        assert!(norm(&out.qdd) < 1e-12, "{:?}", out.qdd);
    }
}
