//! The feed-forward velocity servo (`law = "servo-ff"`): the first-order servo a skilled
//! integrator builds on the same latency-compensated estimate the pursuit law gets,
//!
//! ```text
//! q̇_cmd = J⁺_μ · (v̂ + K·e),   e = r̂ − r_f   (pose task: e_θ = log(R̂·R_fᵀ), v̂ = (ṙ̂, ω̂))
//! ```
//!
//! `J⁺_μ` is the pursuit law's damped, singularity-robust solve (`law::solve_damped`: the same
//! σ₀ and μ_max). The velocity command becomes the program acceleration the limits block and
//! the program integrator take, as the [`super::baseline`] servo does it: `q̈ = (q̇_cmd − q̇_p)/dt`
//! over the tick; then the joint limits ([`enforce`]: the whole change of velocity scaled by
//! one factor so every joint stays admissible, the direction kept), then the integrator.
//!
//! On an ideal drive (the actual state is the program) and in the limit of fine ticks, the
//! Cartesian error obeys `ė + K·e = δv`, `δv = v_d − v̂` (the feed-forward's velocity error):
//! with exact feed-forward `e(t) = e₀·e^{−Kt}`, and a constant `δv` leaves the lag `δv/K`. The
//! estimate's velocity error reaches the tool with weight `1/K` (the pursuit law's: `2ξ/λ`).
//! Allocation-free; never panics.

use nalgebra::{Vector3, Vector6};

use super::controller::ProgramState;
use super::law::{LawError, LawParams, Task};
use super::limits::{enforce, JointLimits, Saturation};
use crate::kinematics::{kinematics, Data};
use crate::math::so3_log;
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

/// Default gain `K` `[1/s]`. Without acceleration limits an independent study of this project's
/// loop (KR 30-3 transport axes, drives T = 0.018 s / ζ = 0.55, 4 ms ticks, a 25 Hz / 60 ms camera
/// behind a Kalman estimate) found the lowest tool RMS for K = 24–32; under the KR 30-3's
/// acceleration limits (350/315/350 °/s²) the servo rides its limits and oscillates from K ≈ 16
/// (tool RMS 88–442 mm at K = 24 on the evaluation's seven classes, `docs/estimation.md`), and
/// K = 8 is within 0–30 % of the best K (4–12) on every class. A default must hold under the
/// robot's real limits: 8.
pub const DEFAULT_SERVO_GAIN: f64 = 8.0;

/// Parameters of the feed-forward servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoFfParams {
    /// Proportional gain `K` `[1/s]` (same for all task rows).
    pub gain: f64,
    /// Task, damping threshold and maximum damping (the pursuit law's; `xi` is unused).
    pub law: LawParams,
}

/// Output of one servo tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoFfOutput {
    /// Program acceleration over the tick `[rad/s²]` (after the limits).
    pub qdd: [f64; MAX_DOF],
    /// The velocity command `[rad/s]` (before the limits).
    pub qd_command: [f64; MAX_DOF],
    /// Task error `e` (first `task.rows()` entries).
    pub error: Vector6<f64>,
    /// Smallest singular value of the task Jacobian.
    pub sigma_min: f64,
    /// Damping applied.
    pub damping: f64,
    /// The limit that scaled the command, if any.
    pub saturation: Option<Saturation>,
}

/// The state and the tick a servo step works on.
#[derive(Debug, Clone, Copy)]
pub struct ServoFfInput<'a> {
    /// Measured joint positions `[rad]`.
    pub q: &'a [f64],
    /// Measured joint velocities `[rad/s]`.
    pub qd: &'a [f64],
    /// The target (estimate): pose and velocity feed-forward.
    pub target: &'a TargetState,
    /// Joint limits on the program (`None`: not enforced).
    pub limits: Option<&'a JointLimits>,
    /// The tick `[s]` (the program is not integrated unless positive and finite).
    pub dt: f64,
}

/// One servo tick: `q̇_cmd` from the measured state and the target, turned into the tick's
/// program acceleration, limited, integrated into `program`.
pub fn step(
    params: &ServoFfParams,
    model: &Model,
    data: &mut Data,
    program: &mut ProgramState,
    input: &ServoFfInput,
) -> Result<ServoFfOutput, LawError> {
    let n = model.nq();
    let m = params.law.task.rows();
    let target = input.target;
    let dt = input.dt;
    if n < m {
        return Err(LawError::Underactuated { rows: m, n });
    }
    if !target.is_finite() || !params.gain.is_finite() {
        return Err(LawError::NonFinite);
    }
    kinematics(model, data, input.q, input.qd)?;
    let tool = data.world_from_tool();
    let mut e = Vector6::zeros();
    let mut v = Vector6::zeros();
    let ep: Vector3<f64> = target.position - tool.translation.vector;
    e.fixed_rows_mut::<3>(0).copy_from(&ep);
    v.fixed_rows_mut::<3>(0).copy_from(&target.velocity);
    if params.law.task == Task::Pose {
        let eo = so3_log(&(target.orientation * tool.rotation.inverse()));
        e.fixed_rows_mut::<3>(3).copy_from(&eo);
        v.fixed_rows_mut::<3>(3).copy_from(&target.angular_velocity);
    }
    let b = v + e * params.gain;
    let (j, _) = data.jacobian_buf();
    let (y2, sigma_min, damping) =
        super::law::solve_damped(j, m, &b, &Vector6::zeros(), &params.law, &mut None)?;
    let mut cmd = [0.0; MAX_DOF];
    for (c, out) in cmd.iter_mut().enumerate().take(n) {
        let mut s = 0.0;
        for r in 0..m {
            s += j[(r, c)] * y2[(r, 0)];
        }
        *out = s;
    }
    if cmd.iter().any(|v| !v.is_finite()) {
        return Err(LawError::Singular);
    }
    let mut qdd = [0.0; MAX_DOF];
    let mut saturation = None;
    if dt.is_finite() && dt > 0.0 {
        let mut want = [0.0; MAX_DOF];
        for i in 0..n {
            want[i] = (cmd[i] - program.qd[i]) / dt;
        }
        match input.limits {
            Some(l) => {
                let (a, s) = enforce(l, n, &program.q, &program.qd, dt, &[0.0; MAX_DOF], &want);
                qdd = a;
                saturation = s;
            }
            None => qdd = want,
        }
        program.integrate(&qdd, n, dt);
        if saturation.is_none() {
            // Exactly the command (no rounding drift).
            program.qd[..n].copy_from_slice(&cmd[..n]);
        }
    }
    Ok(ServoFfOutput {
        qdd,
        qd_command: cmd,
        error: e,
        sigma_min,
        damping,
        saturation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::limits::JointLimits;

    /// Ideal drive (the actual state is the program), fine ticks: `ė + K·e = δv`.
    fn run(
        model: &Model,
        q0: &[f64],
        params: &ServoFfParams,
        target_at: &dyn Fn(f64) -> TargetState,
        limits: Option<&JointLimits>,
        (dt, steps): (f64, usize),
        mut each: impl FnMut(f64, &ProgramState, &ServoFfOutput),
    ) -> ProgramState {
        let n = model.nq();
        let mut data = Data::new(model);
        let mut prog = ProgramState::new(q0, &[0.0; MAX_DOF][..n]);
        for k in 0..steps {
            let t = k as f64 * dt;
            let (q, qd) = (prog.q, prog.qd);
            let target = target_at(t);
            let out = step(
                params,
                model,
                &mut data,
                &mut prog,
                &ServoFfInput {
                    q: &q[..n],
                    qd: &qd[..n],
                    target: &target,
                    limits,
                    dt,
                },
            )
            .unwrap();
            each(t + dt, &prog, &out);
        }
        prog
    }

    fn tool(model: &Model, q: &[f64]) -> Vector3<f64> {
        let mut data = Data::new(model);
        crate::forward_kinematics(model, &mut data, &q[..model.nq()]).unwrap();
        data.tool_position()
    }

    #[test]
    fn error_obeys_the_first_order_closed_form() {
        let model = Model::preset("kr30-3-transport").unwrap();
        let q0 = [0.1, -1.2, 1.0];
        let p0 = tool(&model, &q0);
        let e0 = Vector3::new(0.01, -0.02, 0.015);
        let vd = Vector3::new(0.2, 0.1, -0.05);
        let k = 24.0;
        let params = ServoFfParams {
            gain: k,
            law: LawParams::default(),
        };
        // Exact feed-forward, then a feed-forward short by δv = vd/2.
        for (ff, dv) in [(1.0, Vector3::zeros()), (0.5, vd * 0.5)] {
            let target_at = |t: f64| {
                let mut s = TargetState::at_rest(p0 + e0 + vd * t);
                s.velocity = vd * ff;
                s
            };
            let dt = 1e-5;
            let mut worst: f64 = 0.0;
            run(
                &model,
                &q0,
                &params,
                &target_at,
                None,
                (dt, 20_000),
                |t, p, _| {
                    let e = target_at(t).position - tool(&model, &p.q);
                    let decay = (-k * t).exp();
                    let closed = e0 * decay + dv / k * (1.0 - decay);
                    worst = worst.max((e - closed).norm());
                },
            );
            // 0.2 s (4.8 time constants); the tick's ramp of the velocity is a lag of O(dt):
            // 1e-5 s ticks leave ~1e-4 of e₀.
            assert!(
                worst < 2e-4 * e0.norm(),
                "ff {ff}: worst {worst} m vs e0 {}",
                e0.norm()
            );
        }
    }

    #[test]
    fn limits_hold_on_the_program() {
        let model = Model::preset("kr30-3-transport").unwrap();
        let n = model.nq();
        let q0 = [0.1, -1.2, 1.0];
        let p0 = tool(&model, &q0);
        let mut limits = JointLimits::from_model(&model);
        for i in 0..n {
            limits.velocity[i] = 0.5;
            limits.acceleration[i] = 3.0;
        }
        let params = ServoFfParams {
            gain: DEFAULT_SERVO_GAIN,
            law: LawParams::default(),
        };
        // A far step and a fast target: the raw command exceeds every limit.
        let target_at = |t: f64| {
            let mut s = TargetState::at_rest(p0 + Vector3::new(0.3, -0.2, 0.1 + 0.5 * t));
            s.velocity = Vector3::new(0.0, 0.0, 0.5);
            s
        };
        let dt = 0.004;
        let mut saturated = 0;
        let mut prev_qd = [0.0; MAX_DOF];
        run(
            &model,
            &q0,
            &params,
            &target_at,
            Some(&limits),
            (dt, 500),
            |_, p, o| {
                saturated += usize::from(o.saturation.is_some());
                for i in 0..n {
                    assert!(p.qd[i].abs() <= 0.5 + 1e-9, "joint {i} speed {}", p.qd[i]);
                    assert!(o.qdd[i].abs() <= 3.0 + 1e-9, "joint {i} accel {}", o.qdd[i]);
                    assert!(((p.qd[i] - prev_qd[i]) / dt).abs() <= 3.0 + 1e-6);
                    assert!(p.q[i] >= limits.lower[i] - 1e-9 && p.q[i] <= limits.upper[i] + 1e-9);
                }
                prev_qd = p.qd;
            },
        );
        assert!(saturated > 10, "the limits were active ({saturated} ticks)");
    }

    #[test]
    fn pose_task_converges() {
        let model = Model::preset("kr30-3").unwrap();
        let q0 = [0.1, -1.4, 1.2, 0.2, 0.5, -0.3];
        let mut data = Data::new(&model);
        crate::forward_kinematics(&model, &mut data, &q0).unwrap();
        let start = data.world_from_tool();
        let w = Vector3::new(0.0, 0.0, 0.3);
        let v = Vector3::new(0.05, 0.0, 0.0);
        let target_at = |t: f64| {
            let mut s = TargetState::at_rest(
                start.translation.vector + Vector3::new(0.03, 0.02, -0.02) + v * t,
            );
            s.velocity = v;
            // Spatial angular velocity exactly w.
            s.orientation = crate::math::so3_exp(&(w * t))
                * crate::math::so3_exp(&Vector3::new(0.1, -0.05, 0.08))
                * start.rotation;
            s.angular_velocity = w;
            s
        };
        let params = ServoFfParams {
            // K = 24 1/s: 1 s is 24 time constants of ė + K·e = 0.
            gain: 24.0,
            law: LawParams {
                task: Task::Pose,
                ..LawParams::default()
            },
        };
        let mut last = Vector6::zeros();
        run(
            &model,
            &q0,
            &params,
            &target_at,
            None,
            (0.001, 1000),
            |_, _, o| {
                last = o.error;
            },
        );
        // 1 s = 24 time constants: position to µm, orientation to µrad (the rotation-vector
        // error's rate differs from ω_d − ω_f only at second order).
        assert!(last.fixed_rows::<3>(0).norm() < 1e-5, "{last}");
        assert!(last.fixed_rows::<3>(3).norm() < 1e-4, "{last}");
    }
}
