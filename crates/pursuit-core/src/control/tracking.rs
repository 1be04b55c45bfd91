//! Pursuit of a *measured* target: estimator → (blended) estimate → law → program, with the
//! target-loss supervisor. What the simulator's measured mode and `pursuit live` run per tick.
//!
//! Per tick ([`Tracker::step`]), after the measurements that arrived since the last tick were
//! given to [`Tracker::measurement`]:
//!
//! 1. **Estimate** the target at the tick (`Estimator::estimate`, latency-compensated).
//! 2. **Phase** (`Phase`): `Waiting` until the estimator has a track; `Tracking` while its status
//!    is `Tracking` or `Extrapolating`; status `Lost` (or [`Tracker::request_stop`], e.g.
//!    Ctrl-C) → `Stopping`, then `Stopped` once the program is at rest. A stop is final: the
//!    robot does not resume by itself after a loss.
//! 3. **Law**: the pursuit law (5) on the estimate (with its `ṙ_d, r̈_d` feed-forward), or the
//!    [`baseline`] servo on the latest used measurement (no feed-forward), or the
//!    [`servo_ff`] feed-forward servo on the same (blended) estimate as the pursuit law, under
//!    the controller's joint limits.
//! 4. **Stop** (`Waiting`, `Stopping`, `Stopped`): the program velocity of every joint is brought
//!    to zero at a constant rate, time-synchronised (all joints stop together, so the joint-space
//!    path stays straight): with `T = maxᵢ |q̇ᵢ|/aᵢ`, joint i decelerates at `|q̇ᵢ|/T ≤ aᵢ`;
//!    the position and velocity programs stay continuous, the speed only decreases (so the
//!    velocity limits hold if they held before).
//!
//! **Re-acquisition blend.** When a measurement is fused after a gap longer than the
//! estimator's `timeout` (the status was `Extrapolating`), or the filter re-initialises after
//! consecutive outliers, the new estimate differs from the extrapolation the controller was
//! following. Instead of stepping, the target the law sees moves from the old extrapolation
//! (`from`, a copy of the estimator before the update, still predicting forward) to the new
//! estimate over `reacquire_blend` seconds with the quintic `s(u) = 10u³ − 15u⁴ + 6u⁵`,
//! `u = (t − t₀)/T_b`:
//!
//! ```text
//! r  = r_o + s·d,                       d = r_n − r_o
//! ṙ  = ṙ_o + s·(ṙ_n − ṙ_o) + ṡ·d
//! r̈  = r̈_o + s·(r̈_n − r̈_o) + 2ṡ·(ṙ_n − ṙ_o) + s̈·d
//! ```
//!
//! (orientation: `R = exp(s·δ)·R_o`, `δ = log(R_n R_oᵀ)`, rates blended the same way, to first
//! order). At `u = 0` the target is exactly the old extrapolation, so position, velocity *and*
//! acceleration are continuous at the switch; the law's program acceleration changes only as
//! fast as the blend (`s̈ ≤ 5.8/T_b²`).
//!
//! Allocation-free, never panics (faults are reported in the [`TickOutput`] status).

use nalgebra::Vector3;

use super::baseline::{self, BaselineParams};
use super::controller::{ControllerState, PursuitController, TickInput, TickOutput, TickStatus};
use super::servo_ff::{self, ServoFfInput, ServoFfParams};
use super::stop::StopRamp;
use crate::estimator::{
    BeltTracker, Estimate, Estimator, EstimatorError, EstimatorParams, Measurement, TrackStatus,
    UpdateOutcome,
};
use crate::math::{so3_exp, so3_log};
use crate::model::{Model, MAX_DOF};
use crate::target::TargetState;

/// Default deceleration for stopping joints that have no `max_acceleration` `[rad/s²]` (or
/// m/s² for prismatic joints).
pub const DEFAULT_STOP_DECEL: f64 = 2.0;

/// Default re-acquisition blend time `[s]`: slow against the loop (`1/λ`), so the law does not
/// amplify it. The blend's peak acceleration is `5.8·|d|/T_b²` (23·|d| at 0.5 s) against
/// `λ²·|d|` (144·|d| at λ = 12) for a step of the estimate.
pub const DEFAULT_REACQUIRE_BLEND: f64 = 0.5;

/// Which law drives the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackingLaw {
    /// The pursuit law (5) with λ tuning on the estimate.
    Pursuit,
    /// The velocity servo `q̇ = J⁺ K e` on the latest measurement.
    ServoBaseline(BaselineParams),
    /// The feed-forward servo `q̇ = J⁺(v̂ + K e)` on the estimate.
    ServoFf(ServoFfParams),
}

/// Parameters of the measured-target pursuit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingParams {
    /// The law.
    pub law: TrackingLaw,
    /// The estimator.
    pub estimator: EstimatorParams,
    /// Deceleration bound per joint for stopping `[rad/s²]` (first n used; each > 0).
    pub stop_decel: [f64; MAX_DOF],
    /// Re-acquisition blend time `[s]` (0 = off: the estimate steps).
    pub reacquire_blend: f64,
    /// What the pursuit law closes its loop on (the servo laws: always the measured state).
    pub feedback: PursuitFeedback,
    /// How the pursuit law and servo-ff feed the estimated rates forward.
    pub feed_forward: FeedForward,
}

/// How the laws feed the estimate's rates forward (`[controller] feed_forward`).
///
/// The pursuit law's `ṙ_d` and `r̈_d` (servo-ff's `v̂`) are the estimate's velocity and
/// acceleration, the noisiest things the estimator gives (with a 25 Hz / 1 mm camera the
/// acceleration's standard deviation is 0.1–1 m/s², as large as a hand-held part's
/// accelerations; the velocity's a few cm/s, as large as its drift). [`FeedForward::Weighted`]
/// scales each axis of each by its signal-to-noise weight `x̂²/(x̂² + σ²)` (a Wiener
/// shrinkage: 1 where the estimate stands well above its uncertainty, → 0 where it is noise),
/// with `σ²` the estimator's variance predicted to the tick ([`Estimate::velocity_var`],
/// [`Estimate::acceleration_var`]: the mixture's with interacting models); the angular rates
/// alike. The position is not weighted. Estimators without a covariance (α-β-γ, belt) are fed
/// forward at full weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FeedForward {
    /// The estimate's rates as they are.
    Full,
    /// Per axis, velocity and acceleration each weighted by `x̂²/(x̂² + σ²)` (default).
    #[default]
    Weighted,
}

impl FeedForward {
    /// The law's target from the estimate `est` (its rates weighted as configured).
    pub fn target(&self, est: &Estimate, mut target: TargetState) -> TargetState {
        if *self == FeedForward::Weighted {
            let weigh = |a: &mut Vector3<f64>, var: Option<f64>| {
                let Some(v) = var.filter(|v| *v > 0.0) else {
                    return;
                };
                for x in a.iter_mut() {
                    let a2 = *x * *x;
                    let w = a2 / (a2 + v);
                    *x = if w.is_finite() { *x * w } else { 0.0 };
                }
            };
            weigh(&mut target.velocity, est.velocity_var);
            weigh(&mut target.acceleration, est.acceleration_var);
            weigh(&mut target.angular_velocity, est.angular_velocity_var);
            weigh(
                &mut target.angular_acceleration,
                est.angular_acceleration_var,
            );
        }
        target
    }
}

/// What the pursuit law closes its loop on (`[controller] feedback`).
///
/// [`PursuitFeedback::Program`] uses what only an acceleration-level law has: its own program
/// `(q_p, q̇_p)`, the exact double integral of the `q̈` it commands. Closed on it, the error
/// dynamics `ë + 2ξλė + λ²e = 0` hold exactly (no drive lag or tick hold inside the loop), so λ
/// is not bounded by the drives' λcrit (docs/stability.md) and a saturated tick does not wind
/// the loop up against a lagging drive. The drives follow the program with their lag (servo2:
/// `2ζT` on a ramp), so the law is given the estimate that far ahead (the estimator's
/// constant-acceleration prediction). What is given up: the actual joints are not fed back — a
/// drive that leaves its program (a collision, an overload) is not corrected by the law; only
/// the target is measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum PursuitFeedback {
    /// The measured joint state and the estimate at the tick (the paper's law; default).
    #[default]
    Measured,
    /// The program state and the estimate `lead` ahead.
    Program {
        /// How far ahead the estimate is taken `[s]`: the drives' velocity lag (`None`: not
        /// resolved — the simulator resolves it from `[drive]`, the largest `2ζT` of its
        /// joints, 0 on ideal drives; elsewhere 0).
        lead: Option<f64>,
    },
}

impl PursuitFeedback {
    /// The lead `[s]` this feedback gives the estimate (0 for [`PursuitFeedback::Measured`]).
    pub fn lead(&self) -> f64 {
        match self {
            PursuitFeedback::Measured => 0.0,
            PursuitFeedback::Program { lead } => lead.unwrap_or(0.0).max(0.0),
        }
    }
}

impl TrackingParams {
    /// Per-joint stop deceleration: the joint's `max_acceleration` where the model has one,
    /// `default` otherwise.
    pub fn stop_decel_for(model: &Model, default: f64) -> [f64; MAX_DOF] {
        let mut a = [default; MAX_DOF];
        for (slot, j) in a.iter_mut().zip(model.joints()) {
            if let Some(m) = j.max_acceleration {
                if m > 0.0 && m.is_finite() {
                    *slot = m;
                }
            }
        }
        a
    }
}

/// Why the robot is being stopped: the one stop vocabulary of the tracker ([`Phase`]) and the
/// RSI server (`pursuit_sim::rsi_server`, its `stop_cause`; serialized kebab-case). The
/// tracker stops only for [`StopReason::TargetLost`] and [`StopReason::Requested`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The target was lost: the estimator had no measurement for `timeout + hold`, or the
    /// law gave a non-finite target.
    TargetLost,
    /// Past the scenario's duration (RSI server).
    TargetEnded,
    /// The controller could not evaluate the law, or produced a non-finite command (RSI
    /// server).
    ControllerFault,
    /// Requested from outside (e.g. Ctrl-C).
    Requested,
}

impl StopReason {
    /// Short text (`target lost`, `end of the scenario`, `controller fault`,
    /// `stop requested`).
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::TargetLost => "target lost",
            StopReason::TargetEnded => "end of the scenario",
            StopReason::ControllerFault => "controller fault",
            StopReason::Requested => "stop requested",
        }
    }
}

/// Supervisor phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No track yet: the program holds (or comes to rest).
    Waiting,
    /// The law runs.
    Tracking,
    /// Decelerating to rest.
    Stopping(StopReason),
    /// At rest after a stop (final).
    Stopped(StopReason),
}

impl Phase {
    /// Short name (`waiting`, `tracking`, `stopping`, `stopped`).
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Waiting => "waiting",
            Phase::Tracking => "tracking",
            Phase::Stopping(_) => "stopping",
            Phase::Stopped(_) => "stopped",
        }
    }
}

#[derive(Debug, Clone)]
struct Blend {
    from: Estimator,
    start: Option<f64>,
}

/// Everything the tracker keeps between ticks.
#[derive(Debug, Clone)]
pub struct TrackingState {
    /// The estimator.
    pub estimator: Estimator,
    /// Conveyor mode: the belt-synchronous tracker replaces `estimator` as the source of the
    /// estimate (see [`Tracker::use_belt`]).
    pub belt: Option<BeltTracker>,
    blend: Option<Blend>,
    latest: Option<Measurement>,
    phase: Phase,
    /// The current stop ramp.
    ramp: StopRamp,
    template: TickOutput,
    /// Time the target was declared lost `[s]`.
    pub target_lost_at: Option<f64>,
    /// Time the program came to rest after a stop `[s]`.
    pub stopped_at: Option<f64>,
    /// Re-acquisition blends started.
    pub blends: u64,
}

impl TrackingState {
    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The latest measurement the estimator used.
    pub fn latest_measurement(&self) -> Option<&Measurement> {
        self.latest.as_ref()
    }
}

/// Output of one tracker tick.
#[derive(Debug, Clone, Copy)]
pub struct TrackingTick {
    /// The controller output (program acceleration, position and velocity, status).
    pub out: TickOutput,
    /// The raw estimate at the tick.
    pub estimate: Estimate,
    /// The target the law was given (the estimate, blended after a re-acquisition; the latest
    /// measurement for the baseline).
    pub target: TargetState,
    /// The phase after the tick.
    pub phase: Phase,
}

/// Pursuit of a measured target: an immutable block over a pursuit controller.
#[derive(Debug, Clone, Copy)]
pub struct Tracker<'m> {
    /// The pursuit controller (its model, law and λ policy).
    pub controller: PursuitController<'m>,
    /// Tracking parameters.
    pub params: TrackingParams,
}

/// Quintic smoothstep and its first two derivatives in `u`.
#[inline]
fn smoothstep(u: f64) -> (f64, f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let (u2, u3) = (u * u, u * u * u);
    (
        u3 * (10.0 - 15.0 * u + 6.0 * u2),
        30.0 * u2 * (1.0 - 2.0 * u + u2),
        60.0 * u * (1.0 - 3.0 * u + 2.0 * u2),
    )
}

/// `from` blended towards `to` with `(s, ṡ, s̈)` (time derivatives).
fn blend_targets(from: &TargetState, to: &TargetState, s: f64, sd: f64, sdd: f64) -> TargetState {
    let d = to.position - from.position;
    let dv = to.velocity - from.velocity;
    let da = to.acceleration - from.acceleration;
    let delta = so3_log(&(to.orientation * from.orientation.inverse()));
    let dw = to.angular_velocity - from.angular_velocity;
    let dwd = to.angular_acceleration - from.angular_acceleration;
    TargetState {
        position: from.position + d * s,
        velocity: from.velocity + dv * s + d * sd,
        acceleration: from.acceleration + da * s + dv * (2.0 * sd) + d * sdd,
        orientation: so3_exp(&(delta * s)) * from.orientation,
        angular_velocity: from.angular_velocity + dw * s + delta * sd,
        angular_acceleration: from.angular_acceleration + dwd * s + dw * (2.0 * sd) + delta * sdd,
    }
}

impl<'m> Tracker<'m> {
    /// A tracker (validates the estimator parameters and the stop decelerations).
    pub fn new(
        controller: PursuitController<'m>,
        params: TrackingParams,
    ) -> Result<Tracker<'m>, EstimatorError> {
        params.estimator.validate()?;
        for &a in &params.stop_decel[..controller.model.nq()] {
            if !(a > 0.0 && a.is_finite()) {
                return Err(EstimatorError::NotPositive {
                    name: "stop_decel",
                    value: a,
                });
            }
        }
        if !(params.reacquire_blend >= 0.0 && params.reacquire_blend.is_finite()) {
            return Err(EstimatorError::Negative {
                name: "reacquire_blend",
                value: params.reacquire_blend,
            });
        }
        Ok(Tracker { controller, params })
    }

    /// Initial state, for a controller state made by `PursuitController::init` (program at the
    /// measured state). Phase `Waiting`; a moving program comes to rest until a track exists.
    pub fn init(&self, cs: &ControllerState) -> Result<TrackingState, EstimatorError> {
        // The template of outputs that do not come from the pursuit law: the controller's own
        // "not evaluated" output (its fault path on a non-finite target, dt = 0), status Ok.
        let mut probe = cs.clone();
        let n = self.controller.model.nq();
        let nan = TargetState::at_rest(Vector3::new(f64::NAN, 0.0, 0.0));
        let mut template = self.controller.step(
            &mut probe,
            &TickInput {
                q: &cs.program.q[..n],
                qd: &cs.program.qd[..n],
                target: &nan,
            },
            0.0,
        );
        template.status = TickStatus::Ok;
        template.law = None;
        template.qdd = [0.0; MAX_DOF];
        let mut st = TrackingState {
            estimator: Estimator::new(self.params.estimator)?,
            belt: None,
            blend: None,
            latest: None,
            phase: Phase::Waiting,
            ramp: StopRamp {
                decel: [0.0; MAX_DOF],
            },
            template,
            target_lost_at: None,
            stopped_at: None,
            blends: 0,
        };
        self.plan_ramp(&mut st, cs);
        Ok(st)
    }

    /// Give one measurement (in arrival order, before the tick that first uses it).
    pub fn measurement(&self, st: &mut TrackingState, m: &Measurement) -> UpdateOutcome {
        let gap = st.estimator.last_time().map(|t| m.t_measured - t);
        let before = st.estimator.clone();
        let outcome = st.estimator.update(m);
        if outcome.is_used() {
            st.latest = Some(*m);
            let gapped = gap.is_some_and(|g| g > self.params.estimator.timeout)
                && outcome == UpdateOutcome::Accepted;
            let jumped = outcome == UpdateOutcome::Reinitialised;
            if self.params.reacquire_blend > 0.0 && (gapped || jumped) {
                st.blend = Some(Blend {
                    from: before,
                    start: None,
                });
                st.blends += 1;
            }
        }
        outcome
    }

    /// Conveyor mode: take the estimate from the belt tracker `belt` (trigger pose + encoder
    /// travel) instead of the pose estimator. Phases, loss handling and the stop ramp are the
    /// same; there is no re-acquisition blend (one trigger per part).
    pub fn use_belt(&self, st: &mut TrackingState, belt: BeltTracker) {
        st.belt = Some(belt);
    }

    /// Conveyor mode: one encoder reading (in arrival order).
    pub fn belt_encoder(
        &self,
        st: &mut TrackingState,
        t_measured: f64,
        count: i64,
    ) -> UpdateOutcome {
        match st.belt.as_mut() {
            Some(b) => b.encoder(t_measured, count),
            None => UpdateOutcome::Invalid,
        }
    }

    /// Conveyor mode: the camera pose of the part at the trigger, with the latched count.
    pub fn belt_trigger(
        &self,
        st: &mut TrackingState,
        m: &Measurement,
        count: Option<i64>,
    ) -> UpdateOutcome {
        match st.belt.as_mut() {
            Some(b) => b.trigger(m, count),
            None => UpdateOutcome::Invalid,
        }
    }

    /// Bring the robot to rest (e.g. on Ctrl-C). `cs`: the controller state (its program).
    pub fn request_stop(&self, st: &mut TrackingState, cs: &ControllerState) {
        if !matches!(st.phase, Phase::Stopping(_) | Phase::Stopped(_)) {
            st.phase = Phase::Stopping(StopReason::Requested);
            self.plan_ramp(st, cs);
        }
    }

    /// Time-synchronised deceleration rates from the current program velocity.
    fn plan_ramp(&self, st: &mut TrackingState, cs: &ControllerState) {
        let n = self.controller.model.nq();
        st.ramp = StopRamp::plan(&cs.program.qd, &self.params.stop_decel, n);
    }

    /// The target the law is given at `t` (estimate, its rates weighted by their uncertainty
    /// ([`FeedForward`]), blended after a re-acquisition): `est` is the estimate at `t_eval`
    /// (`t` plus the feedback's lead), and so is the blend's origin.
    fn law_target(
        &self,
        st: &mut TrackingState,
        est: &Estimate,
        t: f64,
        t_eval: f64,
    ) -> TargetState {
        let ff = self.params.feed_forward;
        let to = ff.target(est, est.target);
        let Some(b) = st.blend.as_mut() else {
            return to;
        };
        let t0 = *b.start.get_or_insert(t);
        let tb = self.params.reacquire_blend;
        let u = (t - t0) / tb;
        if u >= 1.0 || u.is_nan() {
            st.blend = None;
            return to;
        }
        let (s, sd, sdd) = smoothstep(u);
        // Each side weighted by its own uncertainty, then blended: the old estimate's rates,
        // uncertain after its extrapolation, hand over smoothly to the new one's.
        let from_est = b.from.estimate(t_eval);
        let from = ff.target(&from_est, from_est.target);
        blend_targets(&from, &to, s, sd / tb, sdd / (tb * tb))
    }

    /// One tick at time `t` with the measured joint state `(q, q̇)`; integrates the program in
    /// `cs` over `dt`.
    pub fn step(
        &self,
        cs: &mut ControllerState,
        st: &mut TrackingState,
        t: f64,
        q: &[f64],
        qd: &[f64],
        dt: f64,
    ) -> TrackingTick {
        let est = match &st.belt {
            Some(b) => b.estimate(t),
            None => st.estimator.estimate(t),
        };
        match (st.phase, est.status) {
            (Phase::Waiting, TrackStatus::Tracking | TrackStatus::Extrapolating) => {
                st.phase = Phase::Tracking;
            }
            (Phase::Tracking, TrackStatus::Lost) => {
                st.phase = Phase::Stopping(StopReason::TargetLost);
                st.target_lost_at = Some(t);
                self.plan_ramp(st, cs);
            }
            _ => {}
        }
        let program = matches!(self.params.law, TrackingLaw::Pursuit)
            && matches!(self.params.feedback, PursuitFeedback::Program { .. });
        let lead = if program {
            self.params.feedback.lead()
        } else {
            0.0
        };
        let target = if lead > 0.0 {
            let ahead = match &st.belt {
                Some(b) => b.estimate(t + lead),
                None => st.estimator.estimate(t + lead),
            };
            self.law_target(st, &ahead, t, t + lead)
        } else {
            self.law_target(st, &est, t, t)
        };
        let out = match st.phase {
            Phase::Tracking => match self.params.law {
                TrackingLaw::Pursuit if program => {
                    let n = self.controller.model.nq().min(MAX_DOF);
                    let (pq, pqd) = (cs.program.q, cs.program.qd);
                    self.controller.step(
                        cs,
                        &TickInput {
                            q: &pq[..n],
                            qd: &pqd[..n],
                            target: &target,
                        },
                        dt,
                    )
                }
                TrackingLaw::Pursuit => self.controller.step(
                    cs,
                    &TickInput {
                        q,
                        qd,
                        target: &target,
                    },
                    dt,
                ),
                TrackingLaw::ServoBaseline(bp) => {
                    let goal = match st.latest {
                        Some(m) => {
                            let mut g = TargetState::at_rest(m.position);
                            g.orientation = m.orientation.unwrap_or(target.orientation);
                            g
                        }
                        None => TargetState::at_rest(target.position),
                    };
                    self.baseline_tick(cs, st, q, qd, &goal, &bp, dt)
                }
                TrackingLaw::ServoFf(sp) => self.servo_ff_tick(
                    cs,
                    st,
                    &sp,
                    &ServoFfInput {
                        q,
                        qd,
                        target: &target,
                        limits: self.controller.params.limits.as_ref(),
                        dt,
                    },
                ),
            },
            Phase::Waiting | Phase::Stopping(_) | Phase::Stopped(_) => {
                self.ramp_tick(cs, st, t, dt)
            }
        };
        TrackingTick {
            out,
            estimate: est,
            target,
            phase: st.phase,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn baseline_tick(
        &self,
        cs: &mut ControllerState,
        st: &TrackingState,
        q: &[f64],
        qd: &[f64],
        goal: &TargetState,
        bp: &BaselineParams,
        dt: f64,
    ) -> TickOutput {
        let model = self.controller.model;
        let mut out = st.template;
        out.lambda = bp.gain;
        out.tuner.lambda = bp.gain;
        let limits = self.controller.params.limits.as_ref();
        match baseline::step(
            bp,
            model,
            &mut cs.data,
            &mut cs.program,
            q,
            qd,
            goal,
            limits,
            dt,
        ) {
            Ok(b) => {
                out.qdd = b.qdd;
                out.saturation = b.saturation;
                out.status = match (b.saturation, b.damping > 0.0) {
                    (Some(s), _) => TickStatus::Saturated {
                        joint: s.joint,
                        kind: s.kind,
                    },
                    (None, true) => TickStatus::NearSingular {
                        sigma_min: b.sigma_min,
                    },
                    (None, false) => TickStatus::Ok,
                };
            }
            Err(e) => {
                out.qdd = [0.0; MAX_DOF];
                if dt.is_finite() && dt > 0.0 {
                    cs.program.integrate(&out.qdd, model.nq(), dt);
                }
                out.status = TickStatus::Fault(e);
            }
        }
        out.q_program = cs.program.q;
        out.qd_program = cs.program.qd;
        out
    }

    fn servo_ff_tick(
        &self,
        cs: &mut ControllerState,
        st: &TrackingState,
        sp: &ServoFfParams,
        input: &ServoFfInput,
    ) -> TickOutput {
        let model = self.controller.model;
        let mut out = st.template;
        out.lambda = sp.gain;
        out.tuner.lambda = sp.gain;
        match servo_ff::step(sp, model, &mut cs.data, &mut cs.program, input) {
            Ok(o) => {
                out.qdd = o.qdd;
                out.saturation = o.saturation;
                out.status = match (o.saturation, o.damping > 0.0) {
                    (Some(s), _) => TickStatus::Saturated {
                        joint: s.joint,
                        kind: s.kind,
                    },
                    (None, true) => TickStatus::NearSingular {
                        sigma_min: o.sigma_min,
                    },
                    (None, false) => TickStatus::Ok,
                };
            }
            Err(e) => {
                out.qdd = [0.0; MAX_DOF];
                if input.dt.is_finite() && input.dt > 0.0 {
                    cs.program.integrate(&out.qdd, model.nq(), input.dt);
                }
                out.status = TickStatus::Fault(e);
            }
        }
        cs.last_qdd = out.qdd;
        out.q_program = cs.program.q;
        out.qd_program = cs.program.qd;
        out
    }

    fn ramp_tick(
        &self,
        cs: &mut ControllerState,
        st: &mut TrackingState,
        t: f64,
        dt: f64,
    ) -> TickOutput {
        let n = self.controller.model.nq();
        let mut out = st.template;
        out.lambda = cs.lambda.lambda;
        out.tuner.lambda = cs.lambda.lambda;
        let qdd = st.ramp.step(&mut cs.program, n, dt);
        let at_rest = StopRamp::done(&cs.program, n);
        if let Phase::Stopping(r) = st.phase {
            if at_rest {
                st.phase = Phase::Stopped(r);
                st.stopped_at = Some(t + dt);
            }
        }
        out.qdd = qdd;
        out.q_program = cs.program.q;
        out.qd_program = cs.program.qd;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothstep_ends() {
        let (s0, d0, dd0) = smoothstep(0.0);
        let (s1, d1, dd1) = smoothstep(1.0);
        assert_eq!((s0, d0, dd0), (0.0, 0.0, 0.0));
        assert!((s1 - 1.0).abs() < 1e-15 && d1.abs() < 1e-12 && dd1.abs() < 1e-12);
        // Derivatives against finite differences.
        let h = 1e-6;
        for &u in &[0.1, 0.37, 0.5, 0.8] {
            let (a, b, _) = smoothstep(u - h);
            let (c, d, _) = smoothstep(u + h);
            let (_, sd, sdd) = smoothstep(u);
            assert!(((c - a) / (2.0 * h) - sd).abs() < 1e-6);
            assert!(((d - b) / (2.0 * h) - sdd).abs() < 1e-5);
        }
    }

    /// The weight `x̂²/(x̂² + σ²)` per axis, velocity and acceleration, linear and angular: ≈ 1
    /// well above the noise, ½ at one σ, → 0 below; no covariance or `Full`: unchanged; never
    /// non-finite.
    #[test]
    fn weighted_feed_forward_shrinks_the_rates_by_their_snr() {
        let mut t = TargetState::at_rest(Vector3::zeros());
        t.acceleration = Vector3::new(10.0, 1.0, 0.01);
        t.angular_acceleration = Vector3::new(0.0, 2.0, -2.0);
        t.velocity = Vector3::new(0.3, -0.01, 0.0);
        t.angular_velocity = Vector3::new(0.1, 0.0, 0.0);
        let mut est = Estimate {
            target: t,
            status: TrackStatus::Tracking,
            age: 0.0,
            has_orientation: true,
            velocity_var: Some(1e-4),
            acceleration_var: Some(1.0),
            angular_velocity_var: Some(0.01),
            angular_acceleration_var: Some(4.0),
        };
        let w = FeedForward::Weighted.target(&est, t);
        assert!((w.acceleration[0] - 10.0 * 100.0 / 101.0).abs() < 1e-12);
        assert!((w.acceleration[1] - 0.5).abs() < 1e-12);
        assert!(w.acceleration[2].abs() < 1e-6);
        assert_eq!(w.angular_acceleration[0], 0.0);
        assert!((w.angular_acceleration[1] - 1.0).abs() < 1e-12);
        assert!((w.angular_acceleration[2] + 1.0).abs() < 1e-12);
        assert!((w.velocity[0] - 0.3 * 0.09 / (0.09 + 1e-4)).abs() < 1e-15);
        assert!((w.velocity[1] + 0.01 * 0.5).abs() < 1e-15);
        assert_eq!(w.velocity[2], 0.0);
        assert!((w.angular_velocity[0] - 0.05).abs() < 1e-15);
        assert_eq!((w.position, w.orientation), (t.position, t.orientation));
        assert_eq!(FeedForward::Full.target(&est, t), t);
        est.velocity_var = None;
        est.acceleration_var = None;
        est.angular_velocity_var = Some(0.0);
        est.angular_acceleration_var = Some(0.0);
        assert_eq!(FeedForward::Weighted.target(&est, t), t);
        est.acceleration_var = Some(f64::INFINITY);
        t.acceleration = Vector3::new(f64::MAX, 0.0, 0.0);
        let w = FeedForward::Weighted.target(&est, t);
        assert!(
            w.acceleration.iter().all(|a| a.is_finite()),
            "{:?}",
            w.acceleration
        );
    }

    #[test]
    fn blended_target_is_the_old_one_at_the_start() {
        let mut a = TargetState::at_rest(Vector3::new(1.0, 2.0, 3.0));
        a.velocity = Vector3::new(0.1, 0.0, 0.0);
        let mut b = TargetState::at_rest(Vector3::new(1.01, 2.0, 3.0));
        b.acceleration = Vector3::new(0.0, 0.5, 0.0);
        let m = blend_targets(&a, &b, 0.0, 0.0, 0.0);
        assert_eq!(m.position, a.position);
        assert_eq!(m.velocity, a.velocity);
        assert_eq!(m.acceleration, a.acceleration);
        let m = blend_targets(&a, &b, 1.0, 0.0, 0.0);
        assert!((m.position - b.position).norm() < 1e-15);
        assert!((m.acceleration - b.acceleration).norm() < 1e-15);
    }
}
