//! One real-time controller tick: law (first half) → λ tuner → law (second half) → program
//! integrator. Allocation-free; never panics; every tick returns a [`TickStatus`].
//!
//! Inputs: measured `(q, q̇)`, target state, `dt` since the last tick. Outputs: program
//! acceleration `q̈`, the program `(q_p, q̇_p)` it integrates (the position command for
//! position-controlled drives), λ, φ and the status.
//!
//! Program integrator (exact for `q̈` held over the tick):
//! `q_p ← q_p + q̇_p·dt + ½·q̈·dt²`, `q̇_p ← q̇_p + q̈·dt`.

use nalgebra::Vector6;

use super::lambda::{
    AdaptiveParams, LambdaPolicy, LambdaState, LambdaTuner, TunerInput, TunerOutput,
};
use super::law::{
    finish, finish_fixed, prepare, Fixed, LawError, LawInput, LawOutput, LawParams, LawState,
    Prepared, Task,
};
use super::limits::{
    clamp_each, enforce, enforce_within, joint_bounds, Bounds, JointLimits, LimitKind, Saturation,
};
use crate::kinematics::Data;
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

/// What φ (for λ tuning) is measured on in a pose task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhiOn {
    /// Linear velocities only (the paper; the only choice for position tasks).
    Linear,
    /// The 6-D twist with the angular rows scaled by `angular_weight` `[m/rad]` (a
    /// characteristic length: 1 rad/s counts as `angular_weight` m/s).
    Twist {
        /// Weight of the angular part `[m/rad]`.
        angular_weight: f64,
    },
}

/// Smallest scale of the acceleration limits during the approach ramp.
const RAMP_FLOOR: f64 = 0.01;

/// Parameters of the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerParams {
    /// The law.
    pub law: LawParams,
    /// The λ policy.
    pub lambda: LambdaPolicy,
    /// φ definition for pose tasks.
    pub phi_on: PhiOn,
    /// Joint limits enforced on the program (`None`: not enforced, as in the paper).
    pub limits: Option<JointLimits>,
    /// Measurement-delay compensation `[s]`: the measured state is predicted this far ahead
    /// with the last program acceleration, `q + q̇·L + ½q̈·L²`, `q̇ + q̈·L`, before the law sees
    /// it (set it to the known delay between measurement and command; 0 = off).
    pub lookahead: f64,
    /// Approach ramp `[s]`: over the first `ramp` seconds after [`PursuitController::init`]
    /// the task part of the demand and the enforced acceleration limits are scaled by the
    /// smoothstep `r = 3τ² − 2τ³` of `τ = t/ramp` (the limits by `max(r, 0.01)`), so that a
    /// start far from the target does not step the acceleration: from rest, the onset's jerk
    /// is at most `1.5·a_max/ramp` (`1.5·|q̈_task|/ramp` without limits). 0 = off.
    pub ramp: f64,
}

impl ControllerParams {
    /// Defaults for a model: a pose task for robots with ≥ 6 joints (position task otherwise),
    /// ξ = 0.8, adaptive λ with the paper's bounds ([`AdaptiveParams::paper`]), φ on the twist
    /// with 0.2 m/rad, and the model's joint limits enforced.
    pub fn default_for(model: &Model) -> ControllerParams {
        let task = if model.nq() >= 6 {
            Task::Pose
        } else {
            Task::Position
        };
        ControllerParams {
            law: LawParams {
                task,
                ..LawParams::default()
            },
            lambda: LambdaPolicy::Adaptive(AdaptiveParams::paper()),
            phi_on: PhiOn::Twist {
                angular_weight: 0.2,
            },
            limits: Some(JointLimits::from_model(model)),
            lookahead: 0.0,
            ramp: 0.0,
        }
    }
}

/// Program joint state (the integrated output of the law).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProgramState {
    /// Program positions `[rad]`.
    pub q: [f64; MAX_DOF],
    /// Program velocities `[rad/s]`.
    pub qd: [f64; MAX_DOF],
}

impl ProgramState {
    /// A program at `q` with velocity `qd` (first n used).
    pub fn new(q: &[f64], qd: &[f64]) -> ProgramState {
        let mut s = ProgramState::default();
        for i in 0..q.len().min(MAX_DOF) {
            s.q[i] = q[i];
            s.qd[i] = qd.get(i).copied().unwrap_or(0.0);
        }
        s
    }

    /// Advance by `dt` with `qdd` held.
    pub fn integrate(&mut self, qdd: &[f64; MAX_DOF], n: usize, dt: f64) {
        for i in 0..n.min(MAX_DOF) {
            self.q[i] += self.qd[i] * dt + 0.5 * qdd[i] * dt * dt;
            self.qd[i] += qdd[i] * dt;
        }
    }
}

/// Everything the controller keeps between ticks (its workspace included).
#[derive(Debug, Clone)]
pub struct ControllerState {
    /// Kinematics workspace.
    pub data: Data,
    /// Law scratch state.
    pub law: LawState,
    /// λ tuner state.
    pub lambda: LambdaState,
    /// Program integrator state.
    pub program: ProgramState,
    /// The program acceleration of the last tick (for the delay compensation).
    pub last_qdd: [f64; MAX_DOF],
    /// Time since [`PursuitController::init`] `[s]` (for the approach ramp).
    pub elapsed: f64,
}

/// Status of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TickStatus {
    /// Normal operation.
    Ok,
    /// A joint limit scaled (or clamped) the demand this tick.
    Saturated {
        /// Joint whose bound decided.
        joint: usize,
        /// Which limit.
        kind: LimitKind,
    },
    /// The solve was damped near a singular configuration.
    NearSingular {
        /// Smallest singular value of the task Jacobian.
        sigma_min: f64,
    },
    /// The law could not be evaluated; the program holds its velocity (`q̈ = 0`).
    Fault(LawError),
}

/// Output of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// Program acceleration `[rad/s²]`.
    pub qdd: [f64; MAX_DOF],
    /// Program position after the tick `[rad]` (the position command).
    pub q_program: [f64; MAX_DOF],
    /// Program velocity after the tick `[rad/s]`.
    pub qd_program: [f64; MAX_DOF],
    /// λ used `[1/s]`.
    pub lambda: f64,
    /// The tuner's decision.
    pub tuner: TunerOutput,
    /// The law's intermediate values (errors, velocities, σ_min), if evaluated.
    pub law: Option<LawOutput>,
    /// The active joint limit, if any.
    pub saturation: Option<Saturation>,
    /// Status.
    pub status: TickStatus,
}

/// The pursuit controller: an immutable block over a model.
#[derive(Debug, Clone, Copy)]
pub struct PursuitController<'m> {
    /// The robot.
    pub model: &'m Model,
    /// Parameters.
    pub params: ControllerParams,
}

/// Input of one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// Measured joint positions `[rad]`.
    pub q: &'a [f64],
    /// Measured joint velocities `[rad/s]`.
    pub qd: &'a [f64],
    /// The target now.
    pub target: &'a TargetState,
}

/// The program state and the tick the limits are enforced for (see [`accelerate`]).
#[derive(Debug, Clone, Copy)]
pub struct ProgramLimits<'a> {
    /// The limits.
    pub limits: &'a JointLimits,
    /// Program positions `[rad]`.
    pub q: &'a [f64; MAX_DOF],
    /// Program velocities `[rad/s]`.
    pub qd: &'a [f64; MAX_DOF],
    /// The step the acceleration is held over `[s]`.
    pub dt: f64,
}

/// What shapes the law's acceleration in [`accelerate`]: the limits of the program and the
/// approach ramp.
#[derive(Debug, Clone, Copy)]
pub struct Shaping<'a> {
    /// The joint limits and the program state they are enforced for (`None`: unlimited).
    pub limits: Option<ProgramLimits<'a>>,
    /// The approach ramp's scale of the task demand now (1: none).
    pub ramp: f64,
}

/// What [`accelerate`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accelerated {
    /// The program acceleration to integrate `[rad/s²]`.
    pub qdd: [f64; MAX_DOF],
    /// The law's output.
    pub law: LawOutput,
    /// The limit that bound the demand, if any.
    pub saturation: Option<Saturation>,
}

/// How many times a tick's demand is solved again with the joints a position limit holds
/// fixed ([`accelerate`]): each pass can find further held joints.
const SNS_PASSES: usize = 3;

/// The law's `(q̈, task, damping)` parts with the approach ramp (`ramp` < 1) on the task part
/// (the drift part is the arm's own motion); at the end of the ramp, the law's demand unchanged.
#[inline]
fn ramped(
    out: &LawOutput,
    n: usize,
    ramp: f64,
) -> ([f64; MAX_DOF], [f64; MAX_DOF], [f64; MAX_DOF]) {
    let (mut qdd, mut task, mut damp) = (out.qdd, out.qdd_task, out.qdd_damp);
    if ramp < 1.0 {
        for i in 0..n {
            task[i] *= ramp;
            damp[i] *= ramp;
            qdd[i] = out.qdd_drift[i] + task[i];
        }
    }
    (qdd, task, damp)
}

/// Fix each joint not yet in `fixed` whose demand `drift + task` a position bound of `b` cuts,
/// at that bound's acceleration; whether any was added.
#[inline]
fn hold_at_bounds(
    b: &Bounds,
    n: usize,
    drift: &[f64; MAX_DOF],
    task: &[f64; MAX_DOF],
    fixed: &mut Fixed,
) -> bool {
    let mut more = false;
    for i in 0..n {
        if fixed.joints[i] {
            continue;
        }
        let ((lo, klo), (hi, khi)) = b[i];
        let want = drift[i] + task[i];
        if want > hi && khi == LimitKind::Position {
            (fixed.joints[i], fixed.qdd[i], more) = (true, hi, true);
        } else if want < lo && klo == LimitKind::Position {
            (fixed.joints[i], fixed.qdd[i], more) = (true, lo, true);
        }
    }
    more
}

/// The second half of a tick: the law's `q̈` for `lambda` ([`finish`]; solved again with the
/// joints a position limit holds fixed at their bound, [`finish_fixed`]), then the joint limits
/// on the program ([`enforce`]: the Cartesian demand scaled so that every joint stays
/// admissible, the direction of the commanded acceleration kept). The one place both the
/// controller tick and the simulator's continuous mode take it from. Allocation-free.
#[inline]
pub fn accelerate(
    law: &LawParams,
    model: &Model,
    data: &Data,
    state: &mut LawState,
    p: &Prepared,
    lambda: f64,
    shaping: Shaping,
) -> Result<Accelerated, LawError> {
    let Shaping { limits, ramp } = shaping;
    let mut out = finish(law, model, data, state, p, lambda)?;
    let n = model.nq();
    let Some(pl) = limits else {
        let (qdd, _, _) = ramped(&out, n, ramp);
        return Ok(Accelerated {
            qdd,
            law: out,
            saturation: None,
        });
    };
    // During the ramp the acceleration limits ramp up too: a demand far beyond them (a far
    // start) then reaches them smoothly, not in one tick.
    let ramped_limits;
    let lim = if ramp < 1.0 {
        let mut r = *pl.limits;
        for a in r.acceleration.iter_mut().take(n) {
            *a *= ramp.max(RAMP_FLOOR);
        }
        ramped_limits = r;
        &ramped_limits
    } else {
        pl.limits
    };
    if !(pl.dt > 0.0 && pl.dt.is_finite()) {
        // No step to enforce over: the demand as it is.
        let (_, task, _) = ramped(&out, n, ramp);
        let (qdd, saturation) = enforce(lim, n, pl.q, pl.qd, pl.dt, &out.qdd_drift, &task);
        return Ok(Accelerated {
            qdd,
            law: out,
            saturation,
        });
    }
    // The bounds of this tick, once for every pass.
    let b = joint_bounds(lim, n, pl.q, pl.qd, pl.dt);
    // Which joints a position limit holds against the law's demand: the law counts the reach
    // of the error without them (`LawState::record_held`), and this tick's demand is solved
    // again with each held at its bound (saturation in the null space: the free joints make
    // up for them), until no further joint is held.
    let mut fixed = Fixed {
        joints: [false; MAX_DOF],
        qdd: [0.0; MAX_DOF],
    };
    let (_, mut task, mut damp) = ramped(&out, n, ramp);
    let mut more = hold_at_bounds(&b, n, &out.qdd_drift, &task, &mut fixed);
    state.record_held(&fixed.joints[..n]);
    for _ in 0..SNS_PASSES {
        if !more {
            break;
        }
        out = finish_fixed(law, model, data, state, p, lambda, &fixed)?;
        (_, task, damp) = ramped(&out, n, ramp);
        more = hold_at_bounds(&b, n, &out.qdd_drift, &task, &mut fixed);
    }
    let drift = &out.qdd_drift;
    let (mut qdd, mut saturation) = enforce_within(&b, n, drift, &task);
    if saturation.is_some() {
        // A limit takes part of the demand: scale only the target's pull and keep the
        // tool-velocity damping whole (scaled with the pull, nothing would slow a tool that the
        // limits keep from its target: it would coast on `−J⁺J̇q̇` into the next limit). If the
        // damping itself is inadmissible, scale both as before.
        let (mut d2, mut pull) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        for i in 0..n {
            d2[i] = drift[i] + damp[i];
            pull[i] = task[i] - damp[i];
        }
        let (q2, s2) = enforce_within(&b, n, &d2, &pull);
        if !s2.is_some_and(|s| s.clamped) {
            (qdd, saturation) = (q2, s2);
        }
        // Out of reach (the law blending into its gradient by 1 − ρ) the direction of the
        // demand matters less than that every free joint keeps its share: a joint held at its
        // position limit must not stop the damping of the others (with one common scale it
        // does, and the arm coasts). Blend towards each joint clamped into its own bounds by
        // the same 1 − ρ (both are inside the bounds).
        let alpha = 1.0 - out.reach;
        if alpha > 0.0 {
            let c = clamp_each(&b, n, drift, &task);
            for i in 0..n {
                qdd[i] = (1.0 - alpha) * qdd[i] + alpha * c[i];
            }
        }
    }
    // The law's output as `finish` (or, with held joints, `finish_fixed`) gave it (the ramp and
    // the limits act on `qdd` only).
    Ok(Accelerated {
        qdd,
        law: out,
        saturation,
    })
}

impl<'m> PursuitController<'m> {
    /// A controller for `model`.
    pub fn new(model: &'m Model, params: ControllerParams) -> Self {
        PursuitController { model, params }
    }

    /// Initial state: program at the measured `(q, q̇)`.
    pub fn init(&self, q: &[f64], qd: &[f64]) -> ControllerState {
        ControllerState {
            data: Data::new(self.model),
            law: LawState::default(),
            lambda: LambdaTuner {
                policy: self.params.lambda,
            }
            .init(),
            program: ProgramState::new(q, qd),
            last_qdd: [0.0; MAX_DOF],
            elapsed: 0.0,
        }
    }

    /// The approach ramp's scale of the task demand at `elapsed` seconds (1 without a ramp).
    pub fn ramp_scale(&self, elapsed: f64) -> f64 {
        let r = self.params.ramp;
        if r.is_nan() || r <= 0.0 || elapsed >= r {
            return 1.0;
        }
        crate::math::smoothstep((elapsed / r).max(0.0))
    }

    /// The tuner's input from a prepared law evaluation, with φ measured as configured.
    pub fn tuner_input(&self, p: &Prepared) -> TunerInput {
        let w = match (self.params.law.task, self.params.phi_on) {
            (Task::Pose, PhiOn::Twist { angular_weight }) => angular_weight,
            _ => 0.0,
        };
        let weigh = |v: &Vector6<f64>| {
            let mut o = *v;
            for r in 3..6 {
                o[r] *= w;
            }
            o
        };
        TunerInput {
            e: weigh(&p.error),
            e_dot: weigh(&p.error_dot),
            u: weigh(&p.target_velocity),
            v: weigh(&p.tool_velocity),
            target_accel: weigh(&p.feed_forward),
        }
    }

    /// One tick: compute `q̈` from the measured state and the target, update λ, integrate the
    /// program over `dt`.
    pub fn step(&self, state: &mut ControllerState, input: &TickInput, dt: f64) -> TickOutput {
        let n = self.model.nq();
        let tuner = LambdaTuner {
            policy: self.params.lambda,
        };
        // Delay compensation: predict the measured state forward by `lookahead`.
        let (mut q_pred, mut qd_pred) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        let (q_in, qd_in): (&[f64], &[f64]) =
            if self.params.lookahead > 0.0 && input.q.len() == n && input.qd.len() == n {
                let l = self.params.lookahead;
                for i in 0..n {
                    let a = state.last_qdd[i];
                    q_pred[i] = input.q[i] + input.qd[i] * l + 0.5 * a * l * l;
                    qd_pred[i] = input.qd[i] + a * l;
                }
                (&q_pred[..n], &qd_pred[..n])
            } else {
                (input.q, input.qd)
            };
        let law_in = LawInput {
            q: q_in,
            qd: qd_in,
            target: input.target,
            lambda: state.lambda.lambda,
        };
        // The output is filled in place (the law's output, 440 bytes, is copied once).
        let mut out = TickOutput {
            qdd: [0.0; MAX_DOF],
            q_program: [0.0; MAX_DOF],
            qd_program: [0.0; MAX_DOF],
            lambda: state.lambda.lambda,
            tuner: TunerOutput::undefined(state.lambda.lambda),
            law: None,
            saturation: None,
            status: TickStatus::Ok,
        };
        let accelerated = match prepare(&self.params.law, self.model, &mut state.data, &law_in) {
            Ok(p) => {
                let t = tuner.step(&mut state.lambda, &self.tuner_input(&p), dt);
                out.tuner = t;
                out.lambda = t.lambda;
                accelerate(
                    &self.params.law,
                    self.model,
                    &state.data,
                    &mut state.law,
                    &p,
                    t.lambda,
                    Shaping {
                        limits: self.params.limits.as_ref().map(|l| ProgramLimits {
                            limits: l,
                            q: &state.program.q,
                            qd: &state.program.qd,
                            dt,
                        }),
                        ramp: self.ramp_scale(state.elapsed),
                    },
                )
            }
            Err(e) => Err(e),
        };
        match accelerated {
            Ok(a) => {
                out.qdd = a.qdd;
                out.saturation = a.saturation;
                out.status = match (a.saturation, a.law.damping > 0.0) {
                    (Some(s), _) => TickStatus::Saturated {
                        joint: s.joint,
                        kind: s.kind,
                    },
                    (None, true) => TickStatus::NearSingular {
                        sigma_min: a.law.sigma_min,
                    },
                    (None, false) => TickStatus::Ok,
                };
                out.law = Some(a.law);
            }
            Err(e) => {
                // the tuner's decision is not reported when the tick failed
                out.lambda = state.lambda.lambda;
                out.tuner = TunerOutput::undefined(state.lambda.lambda);
                out.status = TickStatus::Fault(e);
            }
        }
        if dt.is_finite() && dt > 0.0 {
            state.program.integrate(&out.qdd, n, dt);
            state.elapsed += dt;
        }
        state.last_qdd = out.qdd;
        out.q_program = state.program.q;
        out.qd_program = state.program.qd;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::law::{prepare, LawInput};
    use nalgebra::{SVector, Vector3};

    /// A redundant arm (the KR 30-3's six joints on a position task) with one joint at its
    /// position limit and the target's demand pushing it beyond: that joint stays at the bound,
    /// and the free joints make up for it — the tool's acceleration is the law's command
    /// exactly (saturation in the null space), not the command scaled down.
    #[test]
    fn a_joint_held_at_its_limit_leaves_the_task_to_the_others() {
        let model = Model::preset("kr30-3").unwrap();
        let mut data = Data::new(&model);
        let q = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
        crate::forward_kinematics(&model, &mut data, &q).unwrap();
        let tool = data.world_from_tool().translation.vector;
        let target = TargetState::at_rest(tool + Vector3::new(0.05, 0.08, -0.03));
        let params = LawParams {
            task: Task::Position,
            ..LawParams::default()
        };
        let input = LawInput {
            q: &q,
            qd: &[0.0; 6],
            target: &target,
            lambda: 8.0,
        };
        let mut state = LawState::default();
        let p = prepare(&params, &model, &mut data, &input).unwrap();
        let free = finish(&params, &model, &data, &mut state.clone(), &p, 8.0).unwrap();
        // the joint the demand moves most of those the others can stand in for well (σ_min
        // of the position Jacobian without it above the reach limit's σ_r), its limit where
        // it is now
        let (j, _) = data.jacobian_buf();
        let without = |k: usize| {
            let mut jf = j.fixed_rows::<3>(0).columns(0, 6).into_owned();
            jf.column_mut(k).fill(0.0);
            jf.singular_values().min()
        };
        let k = (0..6)
            .filter(|k| free.qdd[*k] != 0.0 && without(*k) > params.reach_sigma)
            .max_by(|a, b| free.qdd[*a].abs().total_cmp(&free.qdd[*b].abs()))
            .unwrap();
        let mut lim = JointLimits::unlimited();
        if free.qdd[k] > 0.0 {
            lim.upper[k] = q[k];
        } else {
            lim.lower[k] = q[k];
        }
        let (mut qp, qdp) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        qp[..6].copy_from_slice(&q);
        let shaping = Shaping {
            limits: Some(ProgramLimits {
                limits: &lim,
                q: &qp,
                qd: &qdp,
                dt: 0.004,
            }),
            ramp: 1.0,
        };
        let out = accelerate(&params, &model, &data, &mut state, &p, 8.0, shaping).unwrap();
        assert_eq!(out.qdd[k], 0.0, "the held joint stays at its bound");
        let tool_accel =
            j.fixed_rows::<3>(0) * SVector::<f64, MAX_DOF>::from_column_slice(&out.qdd);
        let want = free.commanded_accel.fixed_rows::<3>(0).into_owned();
        assert!(
            (tool_accel - want).norm() < 1e-9 * want.norm(),
            "tool {tool_accel:?} against the command {want:?}"
        );
        assert!(out.saturation.is_none());
    }
}
