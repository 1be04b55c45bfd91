//! The comparison baseline: a velocity-level pose servo as MoveIt Servo's pose tracking or the
//! Robotics Toolbox `p_servo` do it.
//!
//! Inputs: measured joint state `(q, q̇)`, the latest measured target pose (no velocity, no
//! acceleration: no feed-forward), gain `K`. Output: the joint velocity command
//!
//! ```text
//! q̇_cmd = J⁺_μ · K · e,   e = r_meas − r_f   (pose task: e_θ = log(R_meas·R_fᵀ))
//! ```
//!
//! scaled down uniformly if a joint would exceed its velocity limit (as MoveIt Servo does), and
//! integrated to a position program: the program velocity is brought to `q̇_cmd` over the tick
//! by a constant acceleration `q̈ = (q̇_cmd − q̇_p)/dt` (so the acceleration- and position-hold
//! modes of the simulator see the same program). With joint limits given (the controller's, as
//! for the other laws) that acceleration goes through [`enforce`] first, as in
//! [`super::servo_ff`]: the whole change of velocity scaled by one factor so every joint stays
//! admissible (MoveIt Servo also bounds the joint accelerations). `J⁺_μ = Jᵀ(JJᵀ + μ²I)⁻¹` with the same damping
//! rule as the pursuit law (`μ² = μ_max²·(1 − (σ_min/σ₀)²)` below `σ₀`), `σ_min` from a
//! inverse iteration on the Cholesky factor of `JJᵀ` (3×3 or 6×6, on the stack).
//!
//! The error dynamics on an ideal drive are `ė = ṙ_d − K e`: a first-order loop of bandwidth
//! `K`, whose steady lag behind a target moving at speed `v` is `v/K` plus `v` times the age of
//! the measurement. Allocation-free; never panics.

use nalgebra::{Vector3, Vector6};

use super::controller::ProgramState;
use super::law::{LawError, LawParams, Task};
use super::limits::{enforce, JointLimits, Saturation};
use crate::kinematics::{kinematics, Data};
use crate::math::so3_log;
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

/// Parameters of the baseline servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineParams {
    /// Proportional gain `K` `[1/s]` (same for all task rows).
    pub gain: f64,
    /// Task, damping threshold and maximum damping (the pursuit law's; `xi` is unused).
    pub law: LawParams,
    /// Scale the command so that no joint exceeds its `max_velocity` (if the model has one).
    pub limit_velocity: bool,
}

/// Output of one baseline tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineOutput {
    /// Program acceleration over the tick `[rad/s²]`.
    pub qdd: [f64; MAX_DOF],
    /// The velocity command `[rad/s]` (the program velocity after the tick).
    pub qd_command: [f64; MAX_DOF],
    /// Pose error `e` (first `task.rows()` entries).
    pub error: Vector6<f64>,
    /// Smallest singular value of the task Jacobian.
    pub sigma_min: f64,
    /// Damping applied.
    pub damping: f64,
    /// Velocity scaling applied (1 = none).
    pub velocity_scale: f64,
    /// The joint limit that scaled the change of velocity, if any.
    pub saturation: Option<Saturation>,
}

/// One baseline tick: `q̇_cmd` from the measured state and the latest target pose, program
/// integrated over `dt` (not integrated if `dt` is not positive and finite); the program
/// acceleration is held inside `limits` if given.
#[allow(clippy::too_many_arguments)]
pub fn step(
    params: &BaselineParams,
    model: &Model,
    data: &mut Data,
    program: &mut ProgramState,
    q: &[f64],
    qd: &[f64],
    target: &TargetState,
    limits: Option<&JointLimits>,
    dt: f64,
) -> Result<BaselineOutput, LawError> {
    let n = model.nq();
    let m = params.law.task.rows();
    if n < m {
        return Err(LawError::Underactuated { rows: m, n });
    }
    if !target.is_finite() || !params.gain.is_finite() {
        return Err(LawError::NonFinite);
    }
    kinematics(model, data, q, qd)?;
    let tool = data.world_from_tool();
    let mut e = Vector6::zeros();
    let ep: Vector3<f64> = target.position - tool.translation.vector;
    e.fixed_rows_mut::<3>(0).copy_from(&ep);
    if params.law.task == Task::Pose {
        let eo = so3_log(&(target.orientation * tool.rotation.inverse()));
        e.fixed_rows_mut::<3>(3).copy_from(&eo);
    }
    let b = e * params.gain;
    let (j, _) = data.jacobian_buf();
    // The law's damped solve (same σ₀, μ_max), from a cold σ_min estimate each tick.
    let (y2, sigma_min, damping) =
        super::law::solve_damped(j, m, &b, &Vector6::zeros(), &params.law, &mut None)?;
    let y: Vector6<f64> = y2.column(0).into_owned();
    let mut cmd = [0.0; MAX_DOF];
    for (c, out) in cmd.iter_mut().enumerate().take(n) {
        let mut s = 0.0;
        for r in 0..m {
            s += j[(r, c)] * y[r];
        }
        *out = s;
    }
    let mut scale: f64 = 1.0;
    if params.limit_velocity {
        for (jt, &v) in model.joints().iter().zip(&cmd[..n]) {
            if let Some(vmax) = jt.max_velocity {
                if vmax > 0.0 && v.abs() > vmax {
                    scale = scale.min(vmax / v.abs());
                }
            }
        }
        for v in cmd[..n].iter_mut() {
            *v *= scale;
        }
    }
    if cmd.iter().any(|v| !v.is_finite()) {
        return Err(LawError::Singular);
    }
    let mut qdd = [0.0; MAX_DOF];
    let mut saturation = None;
    if dt.is_finite() && dt > 0.0 {
        for i in 0..n {
            qdd[i] = (cmd[i] - program.qd[i]) / dt;
        }
        if let Some(l) = limits {
            let (a, s) = enforce(l, n, &program.q, &program.qd, dt, &[0.0; MAX_DOF], &qdd);
            qdd = a;
            saturation = s;
        }
        program.integrate(&qdd, n, dt);
        if saturation.is_none() {
            // Exactly the command (no rounding drift).
            program.qd[..n].copy_from_slice(&cmd[..n]);
        }
    }
    Ok(BaselineOutput {
        qdd,
        qd_command: cmd,
        error: e,
        sigma_min,
        damping,
        velocity_scale: scale,
        saturation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_error_decay_on_a_static_target() {
        let model = Model::preset("kr30-3-transport").unwrap();
        let mut data = Data::new(&model);
        let q0 = [0.1, -1.2, 1.0];
        crate::forward_kinematics(&model, &mut data, &q0).unwrap();
        let goal = data.tool_position() + Vector3::new(0.01, -0.02, 0.015);
        let target = TargetState::at_rest(goal);
        let params = BaselineParams {
            gain: 10.0,
            law: LawParams::default(),
            limit_velocity: true,
        };
        // Ideal drive: the actual state is the program.
        let mut prog = ProgramState::new(&q0, &[0.0; 3]);
        let dt = 1e-4;
        let e0 = 0.01f64.hypot(0.02).hypot(0.015);
        for _ in 0..1000 {
            let (q, qd) = (prog.q, prog.qd);
            step(
                &params,
                &model,
                &mut data,
                &mut prog,
                &q[..3],
                &qd[..3],
                &target,
                None,
                dt,
            )
            .unwrap();
        }
        crate::forward_kinematics(&model, &mut data, &prog.q[..3]).unwrap();
        let e = (goal - data.tool_position()).norm();
        // ė = −K e over 0.1 s: e0·exp(−1), up to the linearisation of the 2 cm step.
        let expected = e0 * (-1.0f64).exp();
        assert!((e - expected).abs() < 0.02 * e0, "{e} vs {expected}");
    }

    /// Under joint limits the baseline's change of velocity per tick is scaled like servo-ff's:
    /// no program acceleration, speed or position beyond them; without limits the same step
    /// asks for far more.
    #[test]
    fn acceleration_limits_hold_on_the_program() {
        let model = Model::preset("kr30-3-transport").unwrap();
        let n = model.nq();
        let mut data = Data::new(&model);
        let q0 = [0.1, -1.2, 1.0];
        crate::forward_kinematics(&model, &mut data, &q0).unwrap();
        let goal = data.tool_position() + Vector3::new(0.3, -0.2, 0.1);
        let target = TargetState::at_rest(goal);
        let params = BaselineParams {
            gain: 10.0,
            law: LawParams::default(),
            limit_velocity: true,
        };
        let mut limits = crate::control::limits::JointLimits::from_model(&model);
        for i in 0..n {
            limits.acceleration[i] = 3.0;
        }
        let dt = 0.004;
        let (mut limited, mut free) = (
            ProgramState::new(&q0, &[0.0; 3]),
            ProgramState::new(&q0, &[0.0; 3]),
        );
        let (mut saturated, mut free_peak) = (0, 0.0f64);
        for _ in 0..250 {
            let (q, qd) = (limited.q, limited.qd);
            let before = limited.qd;
            let o = step(
                &params,
                &model,
                &mut data,
                &mut limited,
                &q[..n],
                &qd[..n],
                &target,
                Some(&limits),
                dt,
            )
            .unwrap();
            saturated += usize::from(o.saturation.is_some());
            for i in 0..n {
                assert!(o.qdd[i].abs() <= 3.0 + 1e-9, "joint {i}: {}", o.qdd[i]);
                assert!(((limited.qd[i] - before[i]) / dt).abs() <= 3.0 + 1e-6);
                assert!(limits.admits(i, limited.q[i], limited.qd[i], o.qdd[i]));
            }
            let (q, qd) = (free.q, free.qd);
            let o = step(
                &params,
                &model,
                &mut data,
                &mut free,
                &q[..n],
                &qd[..n],
                &target,
                None,
                dt,
            )
            .unwrap();
            assert!(o.saturation.is_none());
            free_peak = free_peak.max(o.qdd[..n].iter().fold(0.0, |m, a| m.max(a.abs())));
        }
        assert!(saturated > 10, "the limits were active ({saturated} ticks)");
        assert!(free_peak > 30.0, "unlimited: {free_peak} rad/s²");
        // Not asserted: convergence. A velocity servo whose change of velocity is capped per
        // tick is a rate-limited first-order loop; on a step this large (0.37 m at K = 10,
        // 3 rad/s²) it overshoots into a limit cycle (docs/estimation.md: servo-ff K ≥ 16 under
        // the KR 30-3's limits).
    }
}
