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
//! rotation vector `log(R_d·R_fᵀ)` and `ė_θ = ω_d − ω_f`. `J⁺_μ = Jᵀ(JJᵀ + μ²)⁻¹` acts per
//! singular direction of `J`: away from singularities (every σᵢ ≥ `sigma_threshold`) and with a
//! reachable error it is exactly `J⁻¹` (a Cholesky solve); along a direction whose singular value
//! σᵢ falls below σ₀ the damping rises smoothly from 0 (`μᵢ² = μ²_max·(1 − (σᵢ/σ₀)²)`) and the
//! Cartesian demand there fades as `(σᵢ/σ₀)²`, while the regular directions keep the full demand
//! — so `q̈` stays continuous through singular configurations and an exactly singular start
//! moves at once. An error that no bounded joint motion can remove along a direction (an
//! unreachable target) is shortened there (see [`LawParams::reach_angle`]), so the arm comes to
//! rest at the workspace boundary.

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
    /// Fade the Cartesian demand along each singular direction whose singular value `σᵢ` is
    /// below `σ₀` as `(σᵢ/σ₀)²` (MoveIt Servo's singularity slowdown, at the acceleration level,
    /// in the weak directions only: the regular directions keep the full demand).
    pub singularity_slowdown: bool,
    /// `δ` `[rad]`: along a singular direction `uᵢ` (singular value `σᵢ`) an error component
    /// larger than `σᵢ·δ` — more than `δ` of joint motion by the linearised law — counts as
    /// out of reach in that direction: the target's pull there (error, velocity, acceleration)
    /// is scaled down to that size, so the arm comes to rest at the workspace boundary instead
    /// of being driven ever harder (∞ = never, the paper's law). Default π.
    pub reach_angle: f64,
    /// `E₀` `[m, rad]`: once the target is out of reach in some direction (see `reach_angle`),
    /// the error the law regulates is shortened towards this length (its direction kept), so
    /// that a far target does not stiffen the loop. Default 0.05.
    pub reach_error: f64,
    /// `σ_r` `[m]`: below this singular value the joint motion the law may plan along a direction
    /// shrinks as `δ·(σ/σ_r)²`: near a singularity only a higher-order piece of an error along
    /// the weak direction is reachable (for a stretched elbow ≈ σ²/2κ, κ the curvature), and a
    /// larger pull there throws the arm through the singular configuration. Default 0.3.
    pub reach_sigma: f64,
}

/// The posture objective of the spare joints of a redundant task (more joints than task rows).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Posture {
    /// The default: [`Posture::Hold`] for a position task (the wrist of a six-axis arm stays
    /// where it was), [`Posture::Centre`] for a pose task (the one spare joint of a seven-axis
    /// arm keeps away from its limits, the classic redundancy resolution there).
    #[default]
    Auto,
    /// Hold the start posture: the joints the task does not need stay where they were at the
    /// first evaluation (or at [`LawState::set_posture`]).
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
    /// Hold the wrist first (default true): in a position task on six or more joints with the
    /// posture held ([`Posture::Hold`], or [`Posture::Auto`]), the last three joints (the
    /// wrist; a weight `w_i = 0` leaves one out) are given their posture acceleration before the
    /// rest of the null space is used — a task-priority solve (the correction is in `law.rs`, `fn wrist_first`) — so that
    /// the arm joints, not the wrist, make a long approach. The task itself is unchanged.
    pub wrist_first: bool,
}

impl Default for Nullspace {
    fn default() -> Self {
        Nullspace {
            posture: Posture::Auto,
            gain: 4.0,
            damping: 4.0,
            weights: [1.0; MAX_DOF],
            wrist_first: true,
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
            reach_angle: std::f64::consts::PI,
            reach_error: 0.05,
            reach_sigma: 0.3,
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
    /// The share of `qdd_task` that damps the tool's velocity, `J⁺(−2ξλ·ṙ_f)` (what remains
    /// of the demand when the joint limits take the target's pull away: the tool comes to rest
    /// instead of coasting).
    pub qdd_damp: [f64; MAX_DOF],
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
#[inline]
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
    let mut damp = -p.tool_velocity * k1;
    if m == 3 {
        damp.fixed_rows_mut::<3>(3).fill(0.0);
    }
    let (commanded, pull, error) = if e_norm > params.max_error {
        let scale = params.max_error / e_norm;
        let tool_v = p.tool_velocity;
        let mut ed = -tool_v;
        if m == 3 {
            ed.fixed_rows_mut::<3>(3).fill(0.0);
        }
        (
            ed * k1 + p.error * (k2 * scale),
            p.error * (k2 * scale),
            p.error * scale,
        )
    } else {
        (
            p.feed_forward + p.error_dot * k1 + p.error * k2,
            p.feed_forward + p.target_velocity * k1 + p.error * k2,
            p.error,
        )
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
                (Posture::Auto, _) if m < 6 => Some(held[i]),
                (Posture::Centre | Posture::Auto, Some([lo, hi])) => Some(0.5 * (lo + hi)),
                (Posture::Centre | Posture::Auto, None) | (Posture::Off, _) => None,
            };
            let posture = aim.map_or(0.0, |a| ns.gain * ns.weights[i] * (a - p.q[i]));
            z[i] = posture - ns.damping * p.qd[i];
        }
    }
    let z_vec = SVector::<f64, MAX_DOF>::from_column_slice(&z);
    let mut rhs = TaskRhs {
        drift: -p.jdot_qd - j * z_vec,
        commanded,
        pull,
        damp,
        error,
        attenuate: true,
    };
    for r in m..6 {
        rhs.drift[r] = 0.0;
        rhs.commanded[r] = 0.0;
        rhs.pull[r] = 0.0;
        rhs.damp[r] = 0.0;
        rhs.error[r] = 0.0;
    }
    // The singularity slowdown and the reach limit act per singular direction inside the solve
    // (see `solve_rows`): the regular directions keep the full demand.
    let (y, sigma_min, damping) = solve_task(j, m, &rhs, params, &mut state.sigma_vector)?;
    let mut qdd = [0.0; MAX_DOF];
    let mut qdd_drift = [0.0; MAX_DOF];
    let mut qdd_task = [0.0; MAX_DOF];
    let mut qdd_damp = [0.0; MAX_DOF];
    // Jᵀ·[y₀ y₁ y₂] (rows beyond m of y are zero)
    let jty: SMatrix<f64, MAX_DOF, 3> = j.transpose() * y;
    for c in 0..n {
        let (d, t) = (z[c] + jty[(c, 0)], jty[(c, 1)]);
        qdd_drift[c] = d;
        qdd_task[c] = t;
        qdd_damp[c] = jty[(c, 2)];
        qdd[c] = d + t;
    }
    let ns = &params.nullspace;
    let held = matches!(ns.posture, Posture::Hold | Posture::Auto);
    if ns.wrist_first && held && m == 3 && n >= 6 {
        let mut wrist = [None; 3];
        for (k, slot) in wrist.iter_mut().enumerate() {
            let i = n - 3 + k;
            *slot = (ns.weights[i] > 0.0).then_some(i);
        }
        wrist_first(
            j,
            n,
            damping,
            &wrist,
            &z,
            [&mut qdd_drift, &mut qdd_task, &mut qdd_damp],
        );
        for c in 0..n {
            qdd[c] = qdd_drift[c] + qdd_task[c];
        }
    }
    if qdd.iter().any(|v| !v.is_finite()) {
        return Err(LawError::Singular);
    }
    Ok(LawOutput {
        qdd,
        qdd_drift,
        qdd_task,
        qdd_damp,
        error: p.error,
        error_dot: p.error_dot,
        tool_velocity: p.tool_velocity,
        commanded_accel: commanded,
        sigma_min,
        damping,
    })
}

/// `s₀` of the wrist-first solve: a wrist motion whose share in the null space `s` (an
/// eigenvalue of `S·N·Sᵀ`, between 0 and 1) falls below `s₀` is needed by the position task (the
/// arm joints near a singularity of their own): its cancellation fades smoothly to nothing as
/// `s → 0` instead of buying ever larger arm motion for it.
pub const WRIST_FIRST_THRESHOLD: f64 = 0.2;

/// The wrist-first correction of a redundant position task (task priority, Nakamura's scheme on
/// the acceleration level). With `N = I − Jᵀ(JJᵀ + μ²I)⁻¹J` the (damped) null-space projector of
/// the position Jacobian `J` (3 × n, `μ` the solve's damping) and `S` the selection of the wrist
/// joints, each part `q̈_c` of the program (drift, task, damping; `z` the posture acceleration,
/// counted in the drift) is corrected by
///
/// ```text
/// Δq̈_c = N·Sᵀ·(S·N·Sᵀ)⁺_s₀·(S·z·[c = drift] − S·q̈_c)
/// ```
///
/// so that the wrist accelerations become the posture's (`S·q̈ = S·z` exactly while every
/// eigenvalue `sᵢ` of `S·N·Sᵀ` is at least `s₀`) through null-space motion only (`J·Δq̈ = 0`
/// while `μ = 0`): the tool's acceleration, and so the tracking, is that of the plain solve.
/// `(·)⁺_s₀` inverts each eigenvalue `sᵢ ≥ s₀` and damps the smaller ones,
/// `sᵢ/(sᵢ² + s₀²(1 − (sᵢ/s₀)²))` (continuous at `s₀`, → 0 with `sᵢ`). The correction is linear
/// in each part, so the joint-limit block, which scales the task part, keeps it consistent. Not
/// applied when `JJᵀ + μ²I` cannot be factorised (an exactly singular, undamped `J`: the plain
/// solve stands).
fn wrist_first(
    j: &SMatrix<f64, 6, MAX_DOF>,
    n: usize,
    mu: f64,
    wrist: &[Option<usize>; 3],
    z: &[f64; MAX_DOF],
    parts: [&mut [f64; MAX_DOF]; 3],
) {
    let jp = j.fixed_rows::<3>(0);
    let a = jp * jp.transpose() + SMatrix::<f64, 3, 3>::identity() * (mu * mu);
    let Some(chol) = Cholesky::new(a) else {
        return;
    };
    // N = I − Jᵀ·(JJᵀ + μ²)⁻¹·J, on the first n joints (the buffer's columns beyond n are 0).
    let x: SMatrix<f64, 3, MAX_DOF> = chol.solve(&jp.into_owned());
    let mut proj: SMatrix<f64, MAX_DOF, MAX_DOF> = -(jp.transpose() * x);
    for c in 0..n {
        proj[(c, c)] += 1.0;
    }
    // B = S·N·Sᵀ (an unused wrist slot: an identity row, and no column in N·Sᵀ).
    let mut b = SMatrix::<f64, 3, 3>::identity();
    let mut ns_t = SMatrix::<f64, MAX_DOF, 3>::zeros();
    for (k, ik) in wrist.iter().enumerate() {
        let Some(ik) = *ik else { continue };
        for (l, il) in wrist.iter().enumerate() {
            if let Some(il) = *il {
                b[(k, l)] = proj[(ik, il)];
            }
        }
        ns_t.set_column(k, &proj.column(ik));
    }
    if !b.iter().all(|v| v.is_finite()) {
        return;
    }
    let (values, vectors) = symmetric_eigen::<3>(&b);
    let s0 = WRIST_FIRST_THRESHOLD;
    let mut inv = SMatrix::<f64, 3, 3>::zeros();
    for i in 0..3 {
        let sv = values[i].max(0.0);
        let w = if sv >= s0 {
            1.0 / sv
        } else {
            let r = sv / s0;
            sv / (sv * sv + s0 * s0 * (1.0 - r * r))
        };
        let u = vectors.column(i);
        inv += u * u.transpose() * w;
    }
    let gain = ns_t * inv;
    for (p, part) in parts.into_iter().enumerate() {
        let mut r = SVector::<f64, 3>::zeros();
        for (k, ik) in wrist.iter().enumerate() {
            if let Some(ik) = *ik {
                r[k] = if p == 0 { z[ik] } else { 0.0 } - part[ik];
            }
        }
        let dq = gain * r;
        for c in 0..n {
            part[c] += dq[c];
        }
    }
}

/// Solve `(JJᵀ + μ²I) [y₀ y₁] = [b₀ b₁]` on the first `m` rows, the damping `μ` chosen per
/// singular direction from its singular value (regular directions undamped). Returns
/// `([y₀ y₁], σ_min, μ at σ_min)`.
pub(crate) fn solve_damped(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    b0: &Vector6<f64>,
    b1: &Vector6<f64>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 2>, f64, f64), LawError> {
    let rhs = TaskRhs {
        drift: *b0,
        commanded: *b1,
        pull: *b1,
        damp: Vector6::zeros(),
        error: Vector6::zeros(),
        attenuate: false,
    };
    let (y, sigma, mu) = if m == 3 {
        solve_rows::<3>(j, &rhs, params, warm)
    } else {
        solve_rows::<6>(j, &rhs, params, warm)
    }?;
    Ok((y.fixed_columns::<2>(0).into_owned(), sigma, mu))
}

/// The right-hand sides of the law's solve: the drift `b₀ = −J̇q̇ − J·z` and the Cartesian
/// demand `b₁ = commanded = pull + damp`, split into the target's pull
/// (`r̈_d + k1·ṙ_d + k2·e`) and the tool-velocity damping (`−k1·ṙ_f`) for the per-direction
/// treatment of weak directions.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TaskRhs {
    pub drift: Vector6<f64>,
    pub commanded: Vector6<f64>,
    pub pull: Vector6<f64>,
    pub damp: Vector6<f64>,
    pub error: Vector6<f64>,
    /// Apply the singularity slowdown and the reach limit (the law); false: damped solve only
    /// (the baseline servo).
    pub attenuate: bool,
}

/// Solve with the law's rhs on `m` rows (see [`solve_rows`]).
fn solve_task(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    rhs: &TaskRhs,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 3>, f64, f64), LawError> {
    if m == 3 {
        solve_rows::<3>(j, rhs, params, warm)
    } else {
        solve_rows::<6>(j, rhs, params, warm)
    }
}

/// The σ_min estimate may lie a little above the true value (a Rayleigh quotient): the regular
/// (Cholesky) path is taken only this far above σ₀.
const FAST_PATH_MARGIN: f64 = 1.05;

/// `JJᵀ = U·diag(σᵢ²)·Uᵀ`; the solve is the spectral function
/// `y = U·diag(wᵢ)·Uᵀ·b` with, per singular direction `uᵢ`:
/// - damping `μᵢ² = μ²_max·(1 − (σᵢ/σ₀)²)` below `σ₀` (0 above): `wᵢ = 1/(σᵢ² + μᵢ²)`;
/// - the Cartesian demand along `uᵢ` faded by `(σᵢ/σ₀)²` below `σ₀` (singularity slowdown in
///   that direction only; the regular directions keep the full demand);
/// - the reach limit: the target's pull along `uᵢ` (error, target velocity and acceleration)
///   is scaled by `βᵢ = min(1, Rᵢ/|uᵢᵀe|)`, `Rᵢ = σᵢ·δ·min(1, σᵢ/σ_r)²` with `δ = reach_angle`,
///   `σ_r = reach_sigma`: an error that would take more joint motion along that direction than
///   the linearised law can plan counts as out of reach there, so the demand stays bounded
///   however far the target is (the arm comes to rest at the boundary); and once any direction
///   is out of reach the whole pull is shortened towards `reach_error` (direction kept).
///
/// Away from singularities and with reachable errors all `wᵢ = 1/σᵢ²`, `βᵢ = 1`: exactly
/// `(JJᵀ)⁻¹`, solved by Cholesky (the eigen-decomposition only runs on the weak path).
fn solve_rows<const M: usize>(
    j: &SMatrix<f64, 6, MAX_DOF>,
    rhs: &TaskRhs,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 3>, f64, f64), LawError> {
    // JJᵀ as one static product: the buffer's columns beyond n are zero.
    let jm = j.fixed_rows::<M>(0);
    let a: SMatrix<f64, M, M> = jm * jm.transpose();
    if !a.iter().all(|v| v.is_finite()) {
        return Err(LawError::Singular);
    }
    let widen2 = |y: SMatrix<f64, M, 3>| {
        let mut o = SMatrix::<f64, 6, 3>::zeros();
        o.fixed_rows_mut::<M>(0).copy_from(&y);
        o
    };
    let s0 = params.sigma_threshold;
    let delta = params.reach_angle;
    // σ_min² = smallest eigenvalue of JJᵀ by inverse iteration, warm-started from the last call
    // (one step when warm, four from scratch). An exactly singular JJᵀ (no Cholesky factor)
    // takes the spectral path.
    if let Some(chol) = Cholesky::new(a) {
        let (mut x, iterations) = match warm {
            Some(w) if w.iter().all(|v| v.is_finite()) && w.fixed_rows::<M>(0).norm() > 1e-6 => {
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
        let mut w = Vector6::zeros();
        w.fixed_rows_mut::<M>(0).copy_from(&x);
        *warm = Some(w);
        let sigma_est = eig.max(0.0).sqrt();
        let regular = !(s0 > 0.0 && sigma_est < s0 * FAST_PATH_MARGIN);
        // Every direction within reach (βᵢ = 1 ⟺ |uᵢᵀe|/σᵢ ≤ δ·min(1, σᵢ/σ_r)²) if the whole
        // joint motion the error asks for, eᵀ(JJᵀ)⁻¹e = Σ (uᵢᵀe/σᵢ)², is within the bound of
        // the weakest direction (σ_est, an upper estimate of σ_min, taken with the margin).
        if regular {
            // One 4-column solve for the reach test's `(JJᵀ)⁻¹e` and the three right-hand
            // sides (column by column the same arithmetic as four separate solves).
            let b = SMatrix::<f64, M, 4>::from_fn(|r, c| match c {
                0 => rhs.error[r],
                1 => rhs.drift[r],
                2 => rhs.commanded[r],
                _ => rhs.damp[r],
            });
            let y = chol.solve(&b);
            let reachable = !rhs.attenuate || {
                let dq2 = SVector::<f64, M>::from_fn(|r, _| rhs.error[r]).dot(&y.column(0));
                let bound = delta
                    * (sigma_est / (params.reach_sigma * FAST_PATH_MARGIN))
                        .min(1.0)
                        .powi(2);
                dq2.is_finite() && dq2 <= bound * bound
            };
            if reachable {
                let mut o = SMatrix::<f64, 6, 3>::zeros();
                o.fixed_rows_mut::<M>(0).copy_from(&y.fixed_columns::<3>(1));
                return Ok((o, sigma_est, 0.0));
            }
        }
    }
    // Spectral path.
    let (values, vectors) = symmetric_eigen::<M>(&a);
    let sigma_of = |i: usize| values[i].max(0.0).sqrt();
    let reach_ratio = |i: usize, error: &Vector6<f64>| {
        let ce = vectors.column(i).dot(&error.fixed_rows::<M>(0)).abs();
        let sigma = sigma_of(i);
        let reach = sigma * delta * (sigma / params.reach_sigma).min(1.0).powi(2);
        if ce > reach {
            reach / ce
        } else {
            1.0
        }
    };
    // Out of reach: ρ = min βᵢ < 1 (over the mostly positional directions). The position rows of the pull are then scaled by g so that
    // the position error they regulate has length max(ρ·|e_p|, E₀) (at most |e_p|): the
    // direction towards the target is kept (the regular directions still bring the tool to the
    // boundary point nearest the target) while the stiffness that a far target's error adds
    // through the curvature of the workspace stays that of an error of E₀. (The orientation
    // rows are bounded by π and keep their pull, so the trade between position and
    // orientation at the boundary does not drift as the target goes further.)
    let ep_norm = rhs.error.fixed_rows::<3>(0).norm();
    let g = if rhs.attenuate && ep_norm > 0.0 {
        // only directions that are mostly positional decide: an orientation axis lost (a wrist
        // singularity) must not weaken the pull of a reachable position
        let rho = (0..M)
            .filter(|&i| vectors.column(i).fixed_rows::<3>(0).norm_squared() >= 0.5)
            .fold(1.0f64, |r, i| r.min(reach_ratio(i, &rhs.error)));
        (rho.max(params.reach_error / ep_norm)).min(1.0)
    } else {
        1.0
    };
    let (mut pull, mut error) = (rhs.pull, rhs.error);
    for r in 0..3 {
        pull[r] *= g;
        error[r] *= g;
    }
    let mut y = SMatrix::<f64, M, 3>::zeros();
    let mut sigma_min = f64::INFINITY;
    let mut mu_at_min = 0.0;
    let mut min_col = 0;
    for i in 0..M {
        let u = vectors.column(i);
        let lam = values[i].max(0.0);
        let sigma = sigma_of(i);
        let weak = s0 > 0.0 && sigma < s0;
        let mu2 = if weak {
            let r = sigma / s0;
            params.max_damping * params.max_damping * (1.0 - r * r)
        } else {
            0.0
        };
        let den = lam + mu2;
        // exactly singular and undamped (σ₀ = 0): the direction is dropped (pseudo-inverse)
        let w = if den > 1e-300 { 1.0 / den } else { 0.0 };
        let mut cd = u.dot(&rhs.drift.fixed_rows::<M>(0));
        let mut damp_part = 0.0;
        let task = if rhs.attenuate {
            let slow = if params.singularity_slowdown && weak {
                (sigma / s0).powi(2)
            } else {
                1.0
            };
            let beta = reach_ratio(i, &error);
            // A direction out of reach is given up: its curvature compensation (−J̇q̇, which
            // near the boundary asks 1/σ of joint acceleration to keep the tool on a line it
            // cannot hold) goes with its pull; the tool-velocity damping stays.
            cd *= beta;
            let cp = u.dot(&pull.fixed_rows::<M>(0));
            let cv = u.dot(&rhs.damp.fixed_rows::<M>(0));
            damp_part = cv;
            slow * beta * cp + cv
        } else {
            u.dot(&rhs.commanded.fixed_rows::<M>(0))
        };
        for r in 0..M {
            y[(r, 0)] += u[r] * w * cd;
            y[(r, 1)] += u[r] * w * task;
            y[(r, 2)] += u[r] * w * damp_part;
        }
        if sigma < sigma_min {
            sigma_min = sigma;
            mu_at_min = mu2.sqrt();
            min_col = i;
        }
    }
    let mut wv = Vector6::zeros();
    wv.fixed_rows_mut::<M>(0)
        .copy_from(&vectors.column(min_col));
    *warm = Some(wv);
    if !y.iter().all(|v| v.is_finite()) {
        return Err(LawError::Singular);
    }
    Ok((widen2(y), sigma_min, mu_at_min))
}

/// Eigen-decomposition of a symmetric `M × M` matrix by cyclic Jacobi rotations (stack only,
/// deterministic): eigenvalues and the orthonormal eigenvectors as columns.
fn symmetric_eigen<const M: usize>(
    a: &SMatrix<f64, M, M>,
) -> (SVector<f64, M>, SMatrix<f64, M, M>) {
    let mut a = *a;
    let mut v = SMatrix::<f64, M, M>::identity();
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if scale > 0.0 {
        for _sweep in 0..50 {
            let mut off = 0.0;
            for p in 0..M {
                for q in (p + 1)..M {
                    off += a[(p, q)] * a[(p, q)];
                }
            }
            if off.sqrt() <= 1e-18 * scale {
                break;
            }
            for p in 0..M {
                for q in p + 1..M {
                    let apq = a[(p, q)];
                    if apq.abs() <= 1e-300 {
                        continue;
                    }
                    let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                    let c = 1.0 / (t * t + 1.0).sqrt();
                    let s = t * c;
                    for k in 0..M {
                        let (akp, akq) = (a[(k, p)], a[(k, q)]);
                        a[(k, p)] = c * akp - s * akq;
                        a[(k, q)] = s * akp + c * akq;
                    }
                    for k in 0..M {
                        let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                        a[(p, k)] = c * apk - s * aqk;
                        a[(q, k)] = s * apk + c * aqk;
                    }
                    for k in 0..M {
                        let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                        v[(k, p)] = c * vkp - s * vkq;
                        v[(k, q)] = s * vkp + c * vkq;
                    }
                }
            }
        }
    }
    (SVector::<f64, M>::from_fn(|i, _| a[(i, i)]), v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_eigen_decomposes_a_symmetric_matrix() {
        let b = SMatrix::<f64, 6, 6>::from_fn(|r, c| {
            ((r * 7 + c * 3) % 5) as f64 - 1.7 + 0.1 * r as f64
        });
        let a = b * b.transpose();
        let (values, v) = symmetric_eigen::<6>(&a);
        let back = v * SMatrix::<f64, 6, 6>::from_diagonal(&values) * v.transpose();
        assert!(
            (back - a).amax() < 1e-10 * a.amax(),
            "{}",
            (back - a).amax()
        );
        assert!((v.transpose() * v - SMatrix::<f64, 6, 6>::identity()).amax() < 1e-12);
    }

    /// An exactly singular J (one zero singular value): the regular directions get the full
    /// demand, the singular one none.
    #[test]
    fn only_the_singular_direction_is_attenuated() {
        let mut j = SMatrix::<f64, 6, MAX_DOF>::zeros();
        for k in 0..5 {
            j[(k, k)] = 1.0;
        }
        let b = Vector6::new(0.1, -0.2, 0.3, 0.05, -0.1, 0.2);
        let rhs = TaskRhs {
            drift: Vector6::zeros(),
            commanded: b,
            pull: b,
            damp: Vector6::zeros(),
            error: b * 0.01,
            attenuate: true,
        };
        let (y, sigma_min, damping) =
            solve_task(&j, 6, &rhs, &LawParams::default(), &mut None).unwrap();
        assert_eq!(sigma_min, 0.0);
        assert!((damping - 0.05).abs() < 1e-12);
        for r in 0..5 {
            assert!((y[(r, 1)] - b[r]).abs() < 1e-12, "row {r}: {}", y[(r, 1)]);
        }
        assert!(y[(5, 1)].abs() < 1e-12);
    }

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

    /// Wrist first, against its closed form: on a moving target, at a regular configuration
    /// with the joints moving, the tool's acceleration `J·q̈` is that of the plain solve and the
    /// wrist's is exactly the posture's, `k_p·(q*_w − q_w) − k_d·q̇_w`.
    #[test]
    fn wrist_first_gives_the_wrist_its_posture_and_leaves_the_task() {
        let model = Model::preset("kr30-3").unwrap();
        let mut data = Data::new(&model);
        let q = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
        let qd = [0.2, -0.1, 0.3, 0.5, -0.4, 0.6];
        let held = [0.0, 0.0, 0.0, 0.5, 0.7, -0.2];
        let target = TargetState {
            position: Vector3::new(1.1, 0.3, 1.2),
            velocity: Vector3::new(0.0, -0.3, 0.1),
            acceleration: Vector3::new(0.2, 0.0, -0.1),
            ..TargetState::at_rest(Vector3::zeros())
        };
        let input = LawInput {
            q: &q,
            qd: &qd,
            target: &target,
            lambda: 12.0,
        };
        let mut run = |wrist_first: bool| {
            let params = LawParams {
                nullspace: Nullspace {
                    wrist_first,
                    ..Nullspace::default()
                },
                ..LawParams::default()
            };
            let mut st = LawState::default();
            st.set_posture(&held);
            let out = evaluate(&params, &model, &mut data, &mut st, &input).unwrap();
            let (j, _) = data.jacobian_buf();
            let qdd = SVector::<f64, MAX_DOF>::from_column_slice(&out.qdd);
            (out, (j * qdd).fixed_rows::<3>(0).into_owned())
        };
        let (on, tool_on) = run(true);
        let (off, tool_off) = run(false);
        assert_eq!(on.damping, 0.0);
        assert!(
            (tool_on - tool_off).norm() < 1e-9 * tool_off.norm(),
            "{tool_on} {tool_off}"
        );
        let ns = Nullspace::default();
        for i in 3..6 {
            let posture = ns.gain * (held[i] - q[i]) - ns.damping * qd[i];
            assert!(
                (on.qdd[i] - posture).abs() < 1e-9,
                "joint {i}: {} {posture}",
                on.qdd[i]
            );
        }
        // A4 and A5 move the tool point (the flange is off the wrist centre): the plain solve
        // uses them; A6 turns about the tool axis, in the null space either way.
        for i in 3..5 {
            assert!(
                (off.qdd[i] - on.qdd[i]).abs() > 1e-3,
                "joint {i}: the plain solve differs"
            );
        }
        // The parts stay consistent: drift + task = q̈.
        for i in 0..6 {
            assert!((on.qdd_drift[i] + on.qdd_task[i] - on.qdd[i]).abs() < 1e-12);
        }
    }
}
