//! The continuous mode: the law and the drives in one ODE `[q_p, q̇_p, y, ẏ]`, integrated by
//! [`pursuit_core::plant::rk4`] at the scenario's step. The law is evaluated at every RK4 stage
//! (through [`accelerate`], the controller tick's own finish → ramp → limits); λ is tuned once
//! per step (at its start) and held over the step.

use pursuit_core::control::controller::{
    accelerate, ControllerState, ProgramLimits, PursuitController, Shaping,
};
use pursuit_core::control::drive::DriveState;
use pursuit_core::control::lambda::LambdaTuner;
use pursuit_core::control::law::{prepare, LawInput, LawState, Prepared};
use pursuit_core::plant::rk4;
use pursuit_core::{Data, TargetState, MAX_DOF};

use super::metrics::{observation, JointState, Observer, Outcome};
use super::{SimError, Wiring};

/// The ODE state's entries: `[q_p, q̇_p, y, ẏ]`, n each (the right-hand side works on these
/// in place, without copies).
type State = [f64; 4 * MAX_DOF];

/// Fixed-size ODE state: `[q_p, q̇_p, y, ẏ]`, n each.
#[derive(Clone, Copy)]
struct Ode {
    x: State,
}

impl Ode {
    fn zero() -> Ode {
        Ode {
            x: [0.0; 4 * MAX_DOF],
        }
    }
}

/// The continuous mode's workspace of the law's evaluations (RK4 stages).
struct StageWork {
    data: Data,
    law_state: LawState,
    /// The target of the last evaluation and its time.
    last_target: Option<(f64, TargetState)>,
}

/// The law's q̈ at a stage, the law's σ_min and whether a limit scaled or clamped it.
type Stage = ([f64; MAX_DOF], f64, bool);

/// The continuous mode of one run: what the right-hand side needs.
struct Continuous<'a> {
    w: &'a Wiring<'a>,
    ctrl: &'a PursuitController<'a>,
    tuner: LambdaTuner,
    /// The drives are second-order servos (else ideal: y = q_p).
    servo: bool,
    /// Length of the ODE state (2n ideal, 4n servo).
    len: usize,
}

/// Run the continuous mode from the controller state `state`.
pub(super) fn run(
    w: &Wiring,
    ctrl: &PursuitController,
    state: &mut ControllerState,
    obs: &mut Observer,
) -> Result<Outcome, SimError> {
    let n = w.n;
    let servo = !matches!(
        w.scenario.drive,
        pursuit_core::control::drive::DriveParams::Ideal
    );
    let c = Continuous {
        w,
        ctrl,
        tuner: LambdaTuner {
            policy: w.scenario.controller.lambda,
        },
        servo,
        len: if servo { 4 * n } else { 2 * n },
    };
    let mut ode = Ode::zero();
    for i in 0..n {
        ode.x[i] = w.scenario.q0[i];
        ode.x[n + i] = w.scenario.qd0[i];
        ode.x[2 * n + i] = w.scenario.q0[i];
        ode.x[3 * n + i] = w.scenario.qd0[i];
    }
    let mut work = StageWork {
        data: Data::new(&w.scenario.model),
        law_state: LawState::default(),
        last_target: None,
    };
    let steps = (w.scenario.duration / w.h).round() as u64;
    let mut outcome = Outcome::default();
    for k in 0..=steps {
        let t = k as f64 * w.h;
        let (lambda, k1) = match c.start(&mut work, state, &ode, k, obs)? {
            Ok(v) => v,
            Err(reason) => {
                outcome.diverged = Some((reason, t));
                break;
            }
        };
        if k == steps {
            break;
        }
        outcome.ticks += 1;
        if let Err(e) = c.advance(&mut work, &mut ode, t, lambda, &k1) {
            outcome.diverged = Some((format!("controller fault: {e}"), t));
            break;
        }
    }
    Ok(outcome)
}

impl Continuous<'_> {
    /// The actual joint state of `o` (the drive outputs; the program for ideal drives).
    fn actual(&self, o: &State) -> JointState {
        let n = self.w.n;
        let (off_q, off_qd) = if self.servo { (2 * n, 3 * n) } else { (0, n) };
        let mut q = [0.0; MAX_DOF];
        let mut qd = [0.0; MAX_DOF];
        q[..n].copy_from_slice(&o[off_q..off_q + n]);
        qd[..n].copy_from_slice(&o[off_qd..off_qd + n]);
        (q, qd)
    }

    /// Drive part of the derivative: ÿ = (u − y − 2ζTẏ)/T² with u = program position.
    fn drive_rhs(&self, o: &State, u: &[f64; MAX_DOF], d: &mut State) {
        let n = self.w.n;
        if self.servo {
            let mut s = DriveState::default();
            s.y[..n].copy_from_slice(&o[2 * n..3 * n]);
            s.yd[..n].copy_from_slice(&o[3 * n..4 * n]);
            let a = self.w.scenario.drive.acceleration(&s, u, n);
            d[2 * n..3 * n].copy_from_slice(&o[3 * n..4 * n]);
            d[3 * n..4 * n].copy_from_slice(&a[..n]);
        }
    }

    /// The target at `t`; the last evaluation's when its time is `t` to the bit (two RK4
    /// stages share their time, and the last stage of a step is at the next step's start when
    /// `(k−1)·h + h` rounds to `k·h`).
    fn target(&self, work: &mut StageWork, t: f64) -> TargetState {
        let target = match work.last_target {
            Some((tl, tg)) if tl.to_bits() == t.to_bits() => tg,
            _ => self.w.truth.at(t),
        };
        work.last_target = Some((t, target));
        target
    }

    /// The law's second half at ODE state `o`, time `t`, gain λ, from `p` prepared on
    /// `work.data` at the actual state of `o`: writes the derivative, returns q̈ (and the law's
    /// σ_min, the saturation).
    fn finish_rhs(
        &self,
        work: &mut StageWork,
        p: &Prepared,
        o: &State,
        t: f64,
        lambda: f64,
        d: &mut State,
    ) -> Result<Stage, String> {
        let (n, sc) = (self.w.n, self.w.scenario);
        let (mut pq, mut pqd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        pq[..n].copy_from_slice(&o[..n]);
        pqd[..n].copy_from_slice(&o[n..2 * n]);
        let acc = accelerate(
            &sc.controller.law,
            &sc.model,
            &work.data,
            &mut work.law_state,
            p,
            lambda,
            Shaping {
                limits: self.ctrl.params.limits.as_ref().map(|l| ProgramLimits {
                    limits: l,
                    q: &pq,
                    qd: &pqd,
                    dt: self.w.h,
                }),
                ramp: self.ctrl.ramp_scale(t),
            },
        )
        .map_err(|e| e.to_string())?;
        let (qdd, saturated, out) = (acc.qdd, acc.saturation.is_some(), acc.law);
        d[..n].copy_from_slice(&o[n..2 * n]);
        d[n..2 * n].copy_from_slice(&qdd[..n]);
        let mut u = [0.0; MAX_DOF];
        u[..n].copy_from_slice(&o[..n]);
        self.drive_rhs(o, &u, d);
        Ok((qdd, out.sigma_min, saturated))
    }

    /// The law at ODE state `o`, time `t`, gain λ (an RK4 stage).
    fn rhs(
        &self,
        work: &mut StageWork,
        o: &State,
        t: f64,
        lambda: f64,
        d: &mut State,
    ) -> Result<Stage, String> {
        let n = self.w.n;
        let (q, qd) = self.actual(o);
        let target = self.target(work, t);
        let input = LawInput {
            q: &q[..n],
            qd: &qd[..n],
            target: &target,
            lambda,
        };
        let sc = self.w.scenario;
        let p = prepare(&sc.controller.law, &sc.model, &mut work.data, &input)
            .map_err(|e| e.to_string())?;
        self.finish_rhs(work, &p, o, t, lambda, d)
    }

    /// The start of step `k`: λ for the step from the state at its start, the first RK4 stage,
    /// and the observation (one evaluation of the kinematics and of the target serves both).
    /// Returns (λ, the first stage's derivative), or why the run diverged.
    fn start(
        &self,
        work: &mut StageWork,
        state: &mut ControllerState,
        ode: &Ode,
        k: u64,
        obs: &mut Observer,
    ) -> Result<Result<(f64, Ode), String>, SimError> {
        let (n, h, sc) = (self.w.n, self.w.h, self.w.scenario);
        let t = k as f64 * h;
        let (q, qd) = self.actual(&ode.x);
        let target = self.target(work, t);
        let input = LawInput {
            q: &q[..n],
            qd: &qd[..n],
            target: &target,
            lambda: state.lambda.lambda,
        };
        let mut k1 = Ode::zero();
        let p = match prepare(&sc.controller.law, &sc.model, &mut work.data, &input) {
            Ok(p) => p,
            Err(e) => return Ok(Err(format!("controller fault: {e}"))),
        };
        let dt = if k == 0 { 0.0 } else { h };
        let lambda = self
            .tuner
            .step(&mut state.lambda, &self.ctrl.tuner_input(&p), dt)
            .lambda;
        let (qdd, sigma, saturated) = match self.finish_rhs(work, &p, &ode.x, t, lambda, &mut k1.x)
        {
            Ok(v) => v,
            Err(e) => return Ok(Err(format!("controller fault: {e}"))),
        };
        let (pq, pqd) = (&ode.x[..n], &ode.x[n..2 * n]);
        obs.program(t, pq, pqd, &qdd[..n], saturated, h);
        obs.effort.actual(t, &self.actual(&ode.x).1[..n], h);
        let seen = (target, observation(&work.data, &target, self.w.pose));
        let actual = self.actual(&ode.x);
        match obs.observe_and_trace(t, &actual, &qdd, lambda, sigma, Some(seen))? {
            Some(reason) => Ok(Err(reason)),
            None => Ok(Ok((lambda, k1))),
        }
    }

    /// One RK4 step `[t, t + h]` at gain λ from the first stage `k1`, then the program
    /// projected back into its position range and speed limit.
    fn advance(
        &self,
        work: &mut StageWork,
        ode: &mut Ode,
        t: f64,
        lambda: f64,
        k1: &Ode,
    ) -> Result<(), String> {
        rk4(&mut ode.x, self.len, t, self.w.h, &k1.x, |x, tau, d| {
            self.rhs(work, x, tau, lambda, d).map(|_| ())
        })?;
        // The limits bound each RK4 stage's acceleration, not the combination: project the
        // program back into its position range and speed limit (an outward velocity at a
        // position limit is dropped).
        let n = self.w.n;
        if let Some(l) = &self.ctrl.params.limits {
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
        Ok(())
    }
}
