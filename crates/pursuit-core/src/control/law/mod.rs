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
//! unreachable target) is shortened there (see [`LawParams::reach_angle`]), and as the target
//! goes out of reach (`ρ` from 1 to 0, see `solve.rs`) the output blends by `1 − ρ` into the
//! gradient of a fixed potential,
//!
//! ```text
//! q̈_out = Jᵀ(JJᵀ + μ_g²)⁻¹ · k2·ẽ − k1·q̇,   ẽ = [e_p·min(1, E₀/|e_p|); min(sin θ, E₀)·n],  μ_g = σ_r/2
//! ```
//!
//! (the position error Huber-shortened to [`LawParams::reach_error`]; the orientation error
//! `e_θ = θ·n` as the gradient of `1 − cos θ`, smooth through θ = π where the rotation vector
//! flips, and capped at the same `E₀` — an orientation the arm cannot hold at the boundary
//! pulls no harder than the position does, instead of swinging the whole arm at up to 20
//! times the position's pull; damped in joint space), which
//! comes to rest at the nearest boundary point whatever the joint limits take away: a clipped
//! descent still descends, where the per-direction solve with configuration-dependent scaling
//! can feed a limit cycle. Near the target (`|e_p| ≤ E₀`, fading out by `2E₀`: a goal within
//! reach but beyond the linear reach of a weak direction) the descent's damping along each
//! singular direction is cut to critical, `min(k1, max(k1/4, 2√Kᵢ))`, `Kᵢ` its stiffness: the
//! whole `k1` there overdamps a weak direction into a creep.

use nalgebra::{SVector, Vector3, Vector6};

use crate::kinematics::{kinematics, Data, KinematicsError};
use crate::math::so3_log;
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

mod chol;
mod solve;
#[cfg(test)]
mod tests;
mod wrist;

pub(crate) use solve::solve_damped;
use solve::{reach_without, solve_task, TaskRhs};
use wrist::wrist_first;
pub use wrist::WRIST_FIRST_THRESHOLD;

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
    /// that a far target does not stiffen the loop; the out-of-reach descent's pull is that of a
    /// position error of this length, and of an orientation error of at most this many
    /// radians (see the module docs). Default 0.05.
    pub reach_error: f64,
    /// `σ_r` `[m]`: below this singular value the joint motion the law may plan along a direction
    /// shrinks as `δ·(σ/σ_r)²`: near a singularity only a higher-order piece of an error along
    /// the weak direction is reachable (for a stretched elbow ≈ σ²/2κ, κ the curvature), and a
    /// larger pull there throws the arm through the singular configuration. Out of reach, the
    /// gradient pull is solved with the damping `σ_r/2` (see the module docs). Default 0.3.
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
    /// `ρ ∈ [0, 1]`: how far the error is within reach (1: in every direction); the output is
    /// blended by `1 − ρ` into the out-of-reach gradient (see the module docs).
    pub reach: f64,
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

/// How fast the held indicator of [`LawState::record_held`] follows, per tick (≈ 10 ticks).
pub const HOLD_RATE: f64 = 0.1;

/// State of the law kept between evaluations: the warm start of the σ_min estimate and the
/// posture [`Posture::Hold`] holds (latched from the measured `q` of the first evaluation
/// unless set).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawState {
    sigma_vector: Option<Vector6<f64>>,
    posture: Option<[f64; MAX_DOF]>,
    held: [f64; MAX_DOF],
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

    /// Record, after the joint limits, which joints a position limit held against the law's
    /// demand this tick: each joint's indicator `h ∈ [0, 1]` moves by `HOLD_RATE` towards
    /// 1 (held) or 0. The next evaluations count the reach of the error for the joints left
    /// free (`J`'s columns weighted by `1 − h`).
    pub fn record_held(&mut self, held: &[bool]) {
        for (h, now) in self.held.iter_mut().zip(held) {
            *h += HOLD_RATE * (f64::from(u8::from(*now)) - *h);
        }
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

/// Joints whose acceleration is fixed for one evaluation ([`finish_fixed`]): the joints a
/// position limit holds, each at the acceleration its bound allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed {
    /// Which joints are fixed (first n used).
    pub joints: [bool; MAX_DOF],
    /// Their accelerations `[rad/s²]` (the others unused).
    pub qdd: [f64; MAX_DOF],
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
    finish_inner(params, model, data, state, p, lambda, None)
}

/// [`finish`] with some joints' accelerations fixed (saturation in the null space, as in
/// Flacco, De Luca & Khatib's SNS at the acceleration level): those joints' columns leave `J`
/// and their fixed acceleration enters the task's drift, `J_F·q̈_F = ẍ − J̇q̇ − J_H·q̈_H`, so the
/// free joints make up for them — exactly while they can (a redundant arm keeps its tool on
/// the task), in the remaining directions otherwise (the directions the held joints took are
/// singular for the solve: attenuated, out of reach). Each fixed joint's output is its fixed
/// acceleration, all in the drift part (the task part 0).
#[inline]
pub fn finish_fixed(
    params: &LawParams,
    model: &Model,
    data: &Data,
    state: &mut LawState,
    p: &Prepared,
    lambda: f64,
    fixed: &Fixed,
) -> Result<LawOutput, LawError> {
    // the σ estimate's warm start stays the whole Jacobian's
    let warm = state.sigma_vector;
    let out = finish_inner(params, model, data, state, p, lambda, Some(fixed));
    state.sigma_vector = warm;
    out
}

#[inline]
fn finish_inner(
    params: &LawParams,
    model: &Model,
    data: &Data,
    state: &mut LawState,
    p: &Prepared,
    lambda: f64,
    fixed: Option<&Fixed>,
) -> Result<LawOutput, LawError> {
    if !lambda.is_finite() {
        return Err(LawError::NonFinite);
    }
    let n = model.nq();
    let m = params.task.rows();
    let (j_full, _) = data.jacobian_buf();
    // With fixed joints, their columns out of the Jacobian the task is solved with.
    let masked;
    let j = match fixed {
        Some(f) => {
            let mut jm = *j_full;
            for c in 0..n {
                if f.joints[c] {
                    jm.column_mut(c).fill(0.0);
                }
            }
            masked = jm;
            &masked
        }
        None => j_full,
    };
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
    if let Some(f) = fixed {
        for c in 0..n {
            if f.joints[c] {
                z[c] = f.qdd[c];
            }
        }
    }
    let z_vec = SVector::<f64, MAX_DOF>::from_column_slice(&z);
    let mut rhs = TaskRhs {
        drift: -p.jdot_qd - j_full * z_vec,
        commanded,
        pull,
        damp,
        error,
        stiffness: k2,
        reach_cap: 1.0,
        attenuate: true,
        cols: n,
        geometry: Some((model, data)),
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
    rhs.reach_cap = reach_without(j, m, &state.held, &rhs.error, params);
    let solved = solve_task(j, m, &rhs, params, &mut state.sigma_vector)?;
    let (y, sigma_min, damping) = (solved.y, solved.sigma_min, solved.damping);
    let mut qdd = [0.0; MAX_DOF];
    let mut qdd_drift = [0.0; MAX_DOF];
    let mut qdd_task = [0.0; MAX_DOF];
    let mut qdd_damp = [0.0; MAX_DOF];
    // Jᵀ·[y₀ y₁ y₂ y₃] (rows beyond m of y are zero)
    // (column 3, the out-of-reach pull, only where it is blended in)
    let jty = if solved.reach < 1.0 {
        chol::jt_mul(j, n, &y, 4)
    } else {
        chol::jt_mul(j, n, &y, 3)
    };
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
            let free = fixed.is_none_or(|f| !f.joints[i]);
            *slot = (ns.weights[i] > 0.0 && free).then_some(i);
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
    // Out of reach (ρ < 1): blend towards the gradient of a fixed potential — the shortened
    // error's pull through `(JJᵀ + (σ_r/2)²)⁻¹` with joint damping `−k1·q̇` — which comes to rest at
    // the nearest boundary point whatever the joint limits take away (a clipped gradient still
    // descends; the per-direction solve does not).
    let alpha = 1.0 - solved.reach;
    if alpha > 0.0 {
        for c in 0..n {
            let damp = -k1 * p.qd[c];
            qdd_drift[c] *= 1.0 - alpha;
            qdd_damp[c] = (1.0 - alpha) * qdd_damp[c] + alpha * damp;
            qdd_task[c] = (1.0 - alpha) * qdd_task[c] + alpha * (jty[(c, 3)] + damp);
            qdd[c] = qdd_drift[c] + qdd_task[c];
        }
    }
    if let Some(f) = fixed {
        for c in 0..n {
            if f.joints[c] {
                (qdd[c], qdd_drift[c], qdd_task[c], qdd_damp[c]) = (f.qdd[c], f.qdd[c], 0.0, 0.0);
            }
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
        reach: solved.reach,
    })
}
