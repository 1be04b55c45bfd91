//! Joint limits on the program: position, velocity and acceleration, enforced every tick.
//!
//! Inputs: the program state `(q_p, q̇_p)`, the tick `dt`, the law's acceleration split into a
//! drift part `d` (`J⁺(−J̇q̇) + null-space`) and a task part `t` (`J⁺·r̈_cmd`). Output: the
//! acceleration to integrate and, if a limit was active, which.
//!
//! Per joint the admissible acceleration for the next tick is `[a_lo, a_hi]` with
//! `a_hi = min( a_max,  (v_max − q̇)/dt,  2·(q_hi − q − q̇·dt)/dt²,  (u_brake − q̇)/dt )`
//! (acceleration, velocity after the tick, position after the tick, and braking: `u_brake` is
//! the largest velocity after the tick from which the joint can still stop before its limit
//! decelerating at 90 % of `a_max`, exactly for the discrete tick), and symmetrically `a_lo`.
//! The Cartesian demand is scaled, not clipped per joint: `q̈ = d + s·t` with the largest
//! `s ∈ [0, 1]` that keeps every joint admissible, so the direction of the commanded Cartesian
//! acceleration is kept. Only if no `s` works (the drift alone is inadmissible) is each joint
//! clamped into its bounds.

use super::drive::{DriveParams, DriveState};
use crate::model::{Model, MAX_DOF};

/// Which limit bound the acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKind {
    /// A position limit (including the braking distance to it).
    Position,
    /// A velocity limit.
    Velocity,
    /// An acceleration limit.
    Acceleration,
}

/// A limit that was active in a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    /// The joint whose bound decided (chain order).
    pub joint: usize,
    /// Which bound.
    pub kind: LimitKind,
    /// The scale applied to the Cartesian demand (1 = none; 0 = only drift, or clamped).
    pub scale: f64,
    /// True if per-joint clamping was needed (direction of motion not kept).
    pub clamped: bool,
}

/// Limits per joint (`±∞` where none): `[rad]`, `[rad/s]`, `[rad/s²]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Lower position limits.
    pub lower: [f64; MAX_DOF],
    /// Upper position limits.
    pub upper: [f64; MAX_DOF],
    /// Speed limits (> 0).
    pub velocity: [f64; MAX_DOF],
    /// Acceleration limits (> 0).
    pub acceleration: [f64; MAX_DOF],
}

impl JointLimits {
    /// No limits.
    pub fn unlimited() -> JointLimits {
        JointLimits {
            lower: [f64::NEG_INFINITY; MAX_DOF],
            upper: [f64::INFINITY; MAX_DOF],
            velocity: [f64::INFINITY; MAX_DOF],
            acceleration: [f64::INFINITY; MAX_DOF],
        }
    }

    /// The model's limits (URDF / preset / DH table).
    pub fn from_model(model: &Model) -> JointLimits {
        let mut l = JointLimits::unlimited();
        for (i, j) in model.joints().iter().enumerate().take(MAX_DOF) {
            if let Some([lo, hi]) = j.position_limits {
                l.lower[i] = lo;
                l.upper[i] = hi;
            }
            if let Some(v) = j.max_velocity {
                l.velocity[i] = v;
            }
            if let Some(a) = j.max_acceleration {
                l.acceleration[i] = a;
            }
        }
        l
    }

    /// True if the program state `(q, q̇)` and acceleration `q̈` of joint `i` are within the
    /// limits (relative tolerance 1e-9).
    pub fn admits(&self, i: usize, q: f64, qd: f64, qdd: f64) -> bool {
        let tol = |x: f64| 1e-9 * x.abs().max(1.0);
        q >= self.lower[i] - tol(self.lower[i])
            && q <= self.upper[i] + tol(self.upper[i])
            && qd.abs() <= self.velocity[i] + tol(self.velocity[i])
            && qdd.abs() <= self.acceleration[i] + tol(self.acceleration[i])
    }
}

/// The largest velocity `u` after the tick (towards a limit `room` away, moving at `v` now) from
/// which the joint can still stop in time decelerating at `a_b`: with `q' = q + (v + u)·dt/2`
/// the condition `u² ≤ 2·a_b·(room − (v + u)·dt/2)` gives
/// `u ≤ (−a_b·dt + √(a_b²dt² − 4·a_b·(v·dt − 2·room)))/2`. The condition is invariant under
/// braking at `a_b`, so it never asks for more than `a_b < a_max`.
fn braking_speed(a_b: f64, room: f64, v: f64, dt: f64) -> f64 {
    let disc = a_b * a_b * dt * dt - 4.0 * a_b * (v * dt - 2.0 * room);
    if disc < 0.0 {
        return f64::NEG_INFINITY;
    }
    0.5 * (-a_b * dt + disc.sqrt())
}

/// Whether a joint with `room` to its position limit, moving towards it at `v` `[rad/s]`, is so
/// far from it that none of the position bounds of [`bounds`] can be tighter than `h`, the
/// bound already set on that side (acceleration, velocity): then they need not be computed. A
/// sufficient test with a wide margin (each bound is `≥ h` exactly when the room exceeds a
/// quantity the test bounds from above by 0.1 % and 1 nrad), so the bounds are the same with or
/// without it.
#[inline]
fn far_from_limit(room: f64, v: f64, h: f64, a_max: f64, dt: f64) -> bool {
    if !(h.is_finite() && a_max > 0.0) {
        return false;
    }
    let (v, h) = (v.abs(), h.abs());
    // 2(room − v·dt)/dt² ≥ h and (room − 1.5·v·dt)/dt² ≥ h
    let near = 1.5 * v * dt + h * dt * dt;
    if !a_max.is_finite() {
        // no braking curve
        return room > 1.001 * near + 1e-9;
    }
    // the braking curve: its speed after the tick ≥ w = v + h·dt where
    // w² + a_b·dt·w + a_b·(v·dt − 2·room) ≤ 0 (see `braking_speed`)
    let a_b = 0.9 * a_max;
    let w = v + h * dt;
    let braking = (w * w + a_b * dt * w + a_b * v * dt) / (2.0 * a_b);
    room > 1.001 * near.max(braking) + 1e-9
}

/// Admissible acceleration interval of joint `i` for the next tick, with the kind of limit that
/// set each side.
#[inline]
fn bounds(
    l: &JointLimits,
    i: usize,
    q: f64,
    qd: f64,
    dt: f64,
) -> ((f64, LimitKind), (f64, LimitKind)) {
    bounds_impl::<true>(l, i, q, qd, dt)
}

/// [`bounds`]; `FAST = false`: without the shortcuts of joints far from their limits (the
/// reference the tests compare the shortcuts with, bit for bit).
fn bounds_impl<const FAST: bool>(
    l: &JointLimits,
    i: usize,
    q: f64,
    qd: f64,
    dt: f64,
) -> ((f64, LimitKind), (f64, LimitKind)) {
    let a_max = l.acceleration[i];
    let mut hi = (a_max, LimitKind::Acceleration);
    let mut lo = (-a_max, LimitKind::Acceleration);
    // Below the speed limit by more than a tick of full acceleration and far from both
    // position limits: the interval is the acceleration limit's. (Sufficient tests with
    // margins: what the full computation below gives then, to the bit.)
    if FAST
        && a_max.is_finite()
        && a_max > 0.0
        && qd.abs() + a_max * dt * (1.0 + 1e-9) + 1e-12 <= l.velocity[i]
        && far_from_limit(l.upper[i] - q, qd, a_max, a_max, dt)
        && far_from_limit(q - l.lower[i], -qd, a_max, a_max, dt)
    {
        return (lo, hi);
    }
    let v_hi = (l.velocity[i] - qd) / dt;
    if v_hi < hi.0 {
        hi = (v_hi, LimitKind::Velocity);
    }
    let far = FAST && far_from_limit(l.upper[i] - q, qd, hi.0, a_max, dt);
    let mut tighten_hi = |v: f64, k: LimitKind| {
        if v < hi.0 {
            hi = (v, k);
        }
    };
    if l.upper[i].is_finite() && !far {
        let room = l.upper[i] - q;
        tighten_hi(2.0 * (room - qd * dt) / (dt * dt), LimitKind::Position);
        // and the room after the tick at least half a tick at the speed then
        // (`x' ≥ |u|·dt/2`): near the bound the joint stops *on* it in one more tick instead
        // of reaching it with speed left (which only a turn-round can absorb: a bounce)
        tighten_hi((room - 1.5 * qd * dt) / (dt * dt), LimitKind::Position);
        if a_max.is_finite() {
            tighten_hi(
                (braking_speed(0.9 * a_max, room, qd, dt) - qd) / dt,
                LimitKind::Position,
            );
        }
    }
    let v_lo = (-l.velocity[i] - qd) / dt;
    if v_lo > lo.0 {
        lo = (v_lo, LimitKind::Velocity);
    }
    let far = FAST && far_from_limit(q - l.lower[i], -qd, -lo.0, a_max, dt);
    let mut tighten_lo = |v: f64, k: LimitKind| {
        if v > lo.0 {
            lo = (v, k);
        }
    };
    if l.lower[i].is_finite() && !far {
        let room = q - l.lower[i];
        tighten_lo(-2.0 * (room + qd * dt) / (dt * dt), LimitKind::Position);
        tighten_lo(-(room + 1.5 * qd * dt) / (dt * dt), LimitKind::Position);
        if a_max.is_finite() {
            tighten_lo(
                (-braking_speed(0.9 * a_max, room, -qd, dt) - qd) / dt,
                LimitKind::Position,
            );
        }
    }
    // Past the braking curve (or a non-finite room): brake at full deceleration, never an
    // infinite or NaN demand.
    if a_max.is_finite() {
        if hi.0.is_nan() || hi.0 < -a_max {
            hi.0 = -a_max;
        }
        if lo.0.is_nan() || lo.0 > a_max {
            lo.0 = a_max;
        }
    }
    if hi.0.is_nan() {
        hi.0 = 0.0;
    }
    if lo.0.is_nan() {
        lo.0 = 0.0;
    }
    (lo, hi)
}

/// How the program reaches the drives (for [`JointLimits::for_drive`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProgramHold {
    /// The drives follow the continuous program.
    Continuous,
    /// Discrete ticks, the program acceleration held over each (the setpoint is a parabola).
    Acceleration {
        /// Tick `[s]`.
        period: f64,
    },
    /// Discrete ticks, the position setpoint at the end of each tick held over it.
    Position {
        /// Tick `[s]`.
        period: f64,
    },
}

impl ProgramHold {
    fn period(self) -> f64 {
        match self {
            ProgramHold::Continuous => 0.0,
            ProgramHold::Acceleration { period } | ProgramHold::Position { period } => period,
        }
    }
}

/// What the drive of one joint does, at most, beyond its program: the largest excursion of
/// the actual position past a limit the program brakes to, and of the actual speed past the
/// program's speed limit, measured by simulating the drive on the program the limits produce.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DriveExcess {
    position: f64,
    speed: f64,
}

/// Simulate one joint's drive on the program of [`enforce`]: from rest, pushed at `a` towards
/// (and into) an upper limit at `room`, then reversed; returns the actual position's largest
/// excess over `limit_true` and the actual speed's largest excess over `v_true`.
#[allow(clippy::too_many_arguments)]
fn simulate_excess(
    drive: &DriveParams,
    joint: usize,
    prog: &JointLimits,
    hold: ProgramHold,
    room: f64,
    limit_true: f64,
    v_true: f64,
    push: f64,
) -> DriveExcess {
    let i = joint;
    let mut l = JointLimits::unlimited();
    l.lower[0] = prog.lower[i];
    l.upper[0] = prog.upper[i];
    l.velocity[0] = prog.velocity[i];
    l.acceleration[0] = prog.acceleration[i];
    let servo = match drive {
        DriveParams::Ideal => {
            return DriveExcess {
                position: 0.0,
                speed: 0.0,
            }
        }
        DriveParams::Servo2(s) => s[i],
    };
    let one = DriveParams::servo2_uniform(servo.t, servo.zeta).unwrap_or(DriveParams::Ideal);
    let period = hold.period();
    // the tick of the program: the controller's, or a fine one (continuous)
    let tick = if period > 0.0 {
        period
    } else {
        (servo.t / 20.0).min(1e-3)
    };
    let sub = ((tick / (servo.t / 20.0)).ceil() as usize).clamp(1, 1000);
    let hs = tick / sub as f64;
    let start = prog.upper[i] - room;
    let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
    q[0] = start;
    let mut ds = DriveState::default();
    ds.y[0] = start;
    let mut excess = DriveExcess {
        position: f64::NEG_INFINITY,
        speed: f64::NEG_INFINITY,
    };
    let horizon = 4.0 * (room / prog.velocity[i].min(1e3)).min(10.0) + 40.0 * servo.t + 1.0;
    let ticks = ((horizon / tick).ceil() as usize).min(2_000_000);
    for k in 0..ticks {
        // push up for the first half, then down (a reversal at full demand)
        let dir = if k < ticks / 2 { 1.0 } else { -1.0 };
        let mut task = [0.0; MAX_DOF];
        task[0] = dir * push;
        let (qdd, _) = enforce(&l, 1, &q, &qd, tick, &[0.0; MAX_DOF], &task);
        let (q0, qd0) = (q[0], qd[0]);
        for s in 0..sub {
            let tau = (s + 1) as f64 * hs;
            let mut u = [0.0; MAX_DOF];
            let mut ud = [0.0; MAX_DOF];
            match hold {
                ProgramHold::Position { .. } => {
                    u[0] = q0 + qd0 * tick + 0.5 * qdd[0] * tick * tick;
                }
                _ => {
                    let mid = tau - 0.5 * hs;
                    u[0] = q0 + qd0 * mid + 0.5 * qdd[0] * mid * mid;
                    ud[0] = qd0 + qdd[0] * mid;
                }
            }
            one.step(&mut ds, &u, &ud, 1, hs);
            excess.position = excess.position.max(ds.y[0] - limit_true);
            excess.speed = excess.speed.max(ds.yd[0].abs() - v_true);
        }
        q[0] += qd[0] * tick + 0.5 * qdd[0] * tick * tick;
        qd[0] += qdd[0] * tick;
    }
    excess
}

/// Safety factor on the drive's excess found by [`simulate_excess`] (the task's demand can be
/// harsher than the simulated push-brake-reverse profile, e.g. reversals near resonance).
const SAFETY: f64 = 1.5;

/// Added to the position margin of a servo joint with position limits `[rad or m]`, like the
/// software limit switches a robot controller sets inside its hardware ones: the simulated
/// excess can be a hair short of what a harsher demand produces (10⁻⁵ rad seen).
const MARGIN_FLOOR: f64 = 1e-3;

impl JointLimits {
    /// The limits to enforce on the *program* so that the *actual* joints, which follow it
    /// through `drive` (lag and overshoot of the second-order servo: `T`, `ζ`), stay inside
    /// `self`: the position range shrunk and the speed limit lowered by what the drive, run on
    /// the program these limits produce (full demand into a limit, braking, reversal), does
    /// beyond it, with a safety factor of 1.5. A servo joint without an acceleration limit is
    /// given `v_max/(4T)` (the program's speed changes no faster than the drive can follow).
    /// Ideal drives: unchanged. Set-up time only (a few thousand simulated drive steps a joint).
    pub fn for_drive(&self, n: usize, drive: &DriveParams, hold: ProgramHold) -> JointLimits {
        let servos = match drive {
            DriveParams::Ideal => return *self,
            DriveParams::Servo2(s) => s,
        };
        let mut out = *self;
        for i in 0..n.min(MAX_DOF) {
            let s = servos[i];
            if !(s.t > 0.0 && s.t.is_finite() && s.zeta > 0.0 && s.zeta.is_finite()) {
                continue;
            }
            let v = self.velocity[i];
            if v.is_finite() && !self.acceleration[i].is_finite() {
                out.acceleration[i] = v / (4.0 * s.t);
            }
            // The margins are found with at least the default acceleration v_max/(4T): a lower
            // model limit makes the program gentler, but the law's demand against a limit (a
            // reversal every tick) excites the servo more than the simulated profile does, and
            // the margins of the default held there with room to spare.
            let a = if v.is_finite() {
                out.acceleration[i].max(v / (4.0 * s.t))
            } else {
                out.acceleration[i]
            };
            let push = if a.is_finite() { 10.0 * a } else { 1e3 };
            let (lo, hi) = (self.lower[i], self.upper[i]);
            let range = if lo.is_finite() && hi.is_finite() {
                hi - lo
            } else {
                f64::INFINITY
            };
            // speed first (it sets the braking), then position, then both checked again
            let mut pm = 0.0;
            let mut vm = 0.0;
            for _round in 0..3 {
                let mut prog = out;
                prog.acceleration[i] = a;
                if v.is_finite() {
                    prog.velocity[i] = (v - vm).max(0.1 * v);
                }
                let upper = if hi.is_finite() { hi } else { 0.0 };
                let room_total = if range.is_finite() {
                    (0.5 * range).min(2.0)
                } else {
                    2.0
                };
                prog.upper[i] = upper - pm;
                prog.lower[i] = upper - room_total - 10.0;
                let e = simulate_excess(
                    drive,
                    i,
                    &prog,
                    hold,
                    room_total - pm,
                    upper,
                    if v.is_finite() { v } else { f64::INFINITY },
                    push,
                );
                let (mut done, tol) = (true, 1e-9);
                if hi.is_finite() || lo.is_finite() {
                    let need = pm + SAFETY * e.position.max(0.0);
                    if e.position > tol {
                        pm = need;
                        done = false;
                    }
                }
                if v.is_finite() && e.speed > tol * v.max(1.0) {
                    vm += SAFETY * e.speed;
                    done = false;
                }
                if done {
                    break;
                }
            }
            let pm = pm + MARGIN_FLOOR;
            if lo.is_finite() && hi.is_finite() {
                let pm = pm.min(0.25 * range);
                out.lower[i] = lo + pm;
                out.upper[i] = hi - pm;
            } else {
                if lo.is_finite() {
                    out.lower[i] = lo + pm;
                }
                if hi.is_finite() {
                    out.upper[i] = hi - pm;
                }
            }
            if v.is_finite() {
                out.velocity[i] = (v - vm).max(0.1 * v);
            }
        }
        out
    }
}

/// The admissible acceleration interval of each joint for one tick (see [`joint_bounds`]):
/// `((lo, kind), (hi, kind))`, the first n used.
pub type Bounds = [((f64, LimitKind), (f64, LimitKind)); MAX_DOF];

/// The admissible acceleration interval of each of the first n joints at the program state
/// `(q, q̇)` over `dt > 0` (what [`enforce`] enforces): computed once per tick and shared by
/// every [`enforce_within`] of the tick.
pub fn joint_bounds(
    l: &JointLimits,
    n: usize,
    q: &[f64; MAX_DOF],
    qd: &[f64; MAX_DOF],
    dt: f64,
) -> Bounds {
    let mut b = [(
        (0.0, LimitKind::Acceleration),
        (0.0, LimitKind::Acceleration),
    ); MAX_DOF];
    for i in 0..n.min(MAX_DOF) {
        b[i] = bounds(l, i, q[i], qd[i], dt);
    }
    b
}

/// Enforce the limits on `q̈ = drift + s·task` for the program state `(q, q̇)` over `dt`.
/// Returns the acceleration to integrate and the active limit, if any.
pub fn enforce(
    l: &JointLimits,
    n: usize,
    q: &[f64; MAX_DOF],
    qd: &[f64; MAX_DOF],
    dt: f64,
    drift: &[f64; MAX_DOF],
    task: &[f64; MAX_DOF],
) -> ([f64; MAX_DOF], Option<Saturation>) {
    let n = n.min(MAX_DOF);
    if !(dt > 0.0 && dt.is_finite()) {
        let mut out = [0.0; MAX_DOF];
        for i in 0..n {
            out[i] = drift[i] + task[i];
        }
        return (out, None);
    }
    enforce_within(&joint_bounds(l, n, q, qd, dt), n, drift, task)
}

/// [`enforce`] with the tick's bounds already computed ([`joint_bounds`], `dt > 0`).
#[inline]
pub fn enforce_within(
    b: &Bounds,
    n: usize,
    drift: &[f64; MAX_DOF],
    task: &[f64; MAX_DOF],
) -> ([f64; MAX_DOF], Option<Saturation>) {
    enforce_within_impl::<true>(b, n, drift, task)
}

/// [`enforce_within`]; `FAST = false`: without the shortcut of a demand inside every interval
/// (the reference of the tests).
fn enforce_within_impl<const FAST: bool>(
    b: &Bounds,
    n: usize,
    drift: &[f64; MAX_DOF],
    task: &[f64; MAX_DOF],
) -> ([f64; MAX_DOF], Option<Saturation>) {
    let n = n.min(MAX_DOF);
    let mut out = [0.0; MAX_DOF];
    // Every joint's whole demand inside its interval with a margin: the scale is 1 (what the
    // computation below gives then, to the bit), nothing binds.
    let inside = FAST
        && (0..n).all(|i| {
            let ((lo, _), (hi, _)) = b[i];
            let (d, t) = (drift[i], task[i]);
            let margin = 1e-12 * (d.abs() + t.abs() + lo.abs() + hi.abs());
            t.abs() >= 1e-300 && d + t >= lo + margin && d + t <= hi - margin
        });
    if inside {
        for i in 0..n {
            out[i] = drift[i] + task[i];
        }
        return (out, None);
    }
    // s ∈ [s_lo, s_hi]; the joint that sets s_hi is reported.
    let (mut s_lo, mut s_hi) = (0.0f64, 1.0f64);
    let mut binding: Option<(usize, LimitKind)> = None;
    let mut feasible = true;
    for i in 0..n {
        let ((lo, klo), (hi, khi)) = b[i];
        if lo > hi {
            feasible = false;
            continue;
        }
        let (d, t) = (drift[i], task[i]);
        if t.abs() < 1e-300 {
            if d < lo || d > hi {
                feasible = false;
            }
            continue;
        }
        // lo ≤ d + s t ≤ hi
        let (a, c) = ((lo - d) / t, (hi - d) / t);
        let (s_min_i, s_max_i, k_max) = if t > 0.0 { (a, c, khi) } else { (c, a, klo) };
        s_lo = s_lo.max(s_min_i);
        if s_max_i < s_hi {
            s_hi = s_max_i;
            binding = Some((i, k_max));
        }
    }
    if feasible && s_lo <= s_hi && s_hi >= 0.0 {
        let s = s_hi.min(1.0);
        for i in 0..n {
            out[i] = drift[i] + s * task[i];
        }
        let sat = binding.filter(|_| s < 1.0).map(|(joint, kind)| Saturation {
            joint,
            kind,
            scale: s,
            clamped: false,
        });
        return (out, sat);
    }
    // No common scale: clamp each joint (position bounds win over acceleration if they clash).
    let mut sat: Option<Saturation> = None;
    for i in 0..n {
        let ((lo, klo), (hi, khi)) = b[i];
        let want = drift[i] + task[i];
        let (v, k) = if lo > hi {
            // inconsistent (started too fast near a limit): brake as the position side demands
            if klo == LimitKind::Position {
                (lo, klo)
            } else {
                (hi, khi)
            }
        } else if want > hi {
            (hi, khi)
        } else if want < lo {
            (lo, klo)
        } else {
            (want, LimitKind::Acceleration)
        };
        if v != want && sat.is_none() {
            sat = Some(Saturation {
                joint: i,
                kind: k,
                scale: 0.0,
                clamped: true,
            });
        }
        out[i] = v;
    }
    (out, sat)
}

/// Each joint's `drift + task` clamped into its own bounds (position side first where they
/// clash): what the joints can still do when no common scale keeps the demand's direction.
pub fn clamp_each(
    b: &Bounds,
    n: usize,
    drift: &[f64; MAX_DOF],
    task: &[f64; MAX_DOF],
) -> [f64; MAX_DOF] {
    let mut out = [0.0; MAX_DOF];
    for i in 0..n.min(MAX_DOF) {
        let ((lo, klo), (hi, _)) = b[i];
        let want = drift[i] + task[i];
        out[i] = if lo > hi {
            if klo == LimitKind::Position {
                lo
            } else {
                hi
            }
        } else {
            want.clamp(lo, hi)
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::test_rng::{pick, Rng};

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits()
    }

    /// The shortcuts of joints far from their limits (the acceleration box at once, the
    /// position bounds skipped) give the bounds of the full computation bit for bit, and the
    /// shortcut of a demand inside every interval the full scale search's output: on random
    /// limits (some infinite), states at, near, beyond and far from the limits, speeds up to
    /// twice the limit, and demands near the bounds' edges.
    #[test]
    fn the_shortcuts_give_the_full_computation_bit_for_bit() {
        let mut rng = Rng(18);
        let mut shortcut_taken = (0, 0);
        for _ in 0..200_000 {
            let mut l = JointLimits::unlimited();
            let i = 0;
            l.acceleration[i] = pick(
                rng.next(),
                &[f64::INFINITY, 0.5, 6.0, rng.uniform(0.1, 50.0)],
            );
            l.velocity[i] = pick(rng.next(), &[f64::INFINITY, 1.0, rng.uniform(0.05, 5.0)]);
            let (lo, hi) = (rng.uniform(-3.0, 0.0), rng.uniform(0.0, 3.0));
            l.lower[i] = pick(rng.next(), &[f64::NEG_INFINITY, lo]);
            l.upper[i] = pick(rng.next(), &[f64::INFINITY, hi]);
            let edge = pick(rng.next(), &[lo, hi]);
            let q = pick(
                rng.next(),
                &[
                    rng.uniform(-3.5, 3.5),
                    edge + rng.uniform(-1e-3, 1e-3),
                    edge + rng.uniform(-0.2, 0.2),
                    edge,
                ],
            );
            let vmax = if l.velocity[i].is_finite() {
                l.velocity[i]
            } else {
                3.0
            };
            let qd = pick(
                rng.next(),
                &[rng.uniform(-2.0 * vmax, 2.0 * vmax), 0.0, vmax, -vmax],
            );
            let dt = pick(rng.next(), &[0.0002, 0.001, 0.004, 0.012]);
            let fast = bounds_impl::<true>(&l, i, q, qd, dt);
            let full = bounds_impl::<false>(&l, i, q, qd, dt);
            assert!(
                same(fast.0 .0, full.0 .0)
                    && same(fast.1 .0, full.1 .0)
                    && fast.0 .1 == full.0 .1
                    && fast.1 .1 == full.1 .1,
                "{l:?} q {q} qd {qd} dt {dt}: {fast:?} against {full:?}"
            );
            // a demand for a few joints around this interval
            let n = 3;
            let mut b: Bounds = [(
                (0.0, LimitKind::Acceleration),
                (0.0, LimitKind::Acceleration),
            ); MAX_DOF];
            let (mut drift, mut task) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
            for k in 0..n {
                b[k] = if k == 0 {
                    full
                } else {
                    let a = rng.uniform(0.5, 8.0);
                    ((-a, LimitKind::Acceleration), (a, LimitKind::Velocity))
                };
                let ((blo, _), (bhi, _)) = b[k];
                let (blo, bhi) = (blo.max(-100.0), bhi.min(100.0));
                let want = pick(
                    rng.next(),
                    &[
                        rng.uniform(blo, bhi),
                        bhi * (1.0 - 1e-14),
                        bhi + rng.uniform(-1e-9, 1e-9),
                        blo,
                        rng.uniform(blo - 1.0, bhi + 1.0),
                    ],
                );
                drift[k] = rng.uniform(-1.0, 1.0) * pick(rng.next(), &[0.0, 1.0]);
                task[k] = pick(rng.next(), &[want - drift[k], 0.0, 1e-310]);
            }
            let (o_fast, s_fast) = enforce_within_impl::<true>(&b, n, &drift, &task);
            let (o_full, s_full) = enforce_within_impl::<false>(&b, n, &drift, &task);
            assert!(
                (0..MAX_DOF).all(|k| same(o_fast[k], o_full[k])) && s_fast == s_full,
                "{b:?} {drift:?} {task:?}"
            );
            let box_taken = fast.0 .1 == LimitKind::Acceleration
                && fast.1 .1 == LimitKind::Acceleration
                && l.acceleration[i].is_finite();
            shortcut_taken.0 += usize::from(box_taken);
            shortcut_taken.1 += usize::from(s_full.is_none());
        }
        // both shortcuts are exercised, and so are their refusals
        assert!(
            shortcut_taken.0 > 10_000 && shortcut_taken.0 < 190_000,
            "{shortcut_taken:?}"
        );
        assert!(
            shortcut_taken.1 > 10_000 && shortcut_taken.1 < 190_000,
            "{shortcut_taken:?}"
        );
    }

    fn lim() -> JointLimits {
        let mut l = JointLimits::unlimited();
        l.lower[0] = -1.0;
        l.upper[0] = 1.0;
        l.velocity[0] = 2.0;
        l.acceleration[0] = 10.0;
        l.lower[1] = -1.0;
        l.upper[1] = 1.0;
        l.velocity[1] = 2.0;
        l.acceleration[1] = 10.0;
        l
    }

    #[test]
    fn scaling_keeps_the_direction() {
        let l = lim();
        let z = [0.0; MAX_DOF];
        let mut task = [0.0; MAX_DOF];
        task[0] = 40.0;
        task[1] = 20.0;
        let (qdd, sat) = enforce(&l, 2, &z, &z, 0.004, &z, &task);
        assert!(
            (qdd[0] - 10.0).abs() < 1e-12 && (qdd[1] - 5.0).abs() < 1e-12,
            "{qdd:?}"
        );
        let s = sat.unwrap();
        assert_eq!((s.joint, s.kind), (0, LimitKind::Acceleration));
        assert!((s.scale - 0.25).abs() < 1e-12);
    }

    #[test]
    fn program_never_leaves_the_limits_when_driven_into_them() {
        let l = lim();
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        let mut task = [0.0; MAX_DOF];
        task[0] = 50.0; // push joint 0 up relentlessly
        task[1] = -50.0;
        let dt = 0.004;
        for _ in 0..2000 {
            let (qdd, _) = enforce(&l, 2, &q, &qd, dt, &[0.0; MAX_DOF], &task);
            for i in 0..2 {
                assert!(
                    l.admits(i, q[i], qd[i], qdd[i]),
                    "joint {i}: q {} qd {} qdd {}",
                    q[i],
                    qd[i],
                    qdd[i]
                );
                q[i] += qd[i] * dt + 0.5 * qdd[i] * dt * dt;
                qd[i] += qdd[i] * dt;
            }
        }
        assert!(
            (q[0] - 1.0).abs() < 1e-3 && qd[0].abs() < 1e-2,
            "ends at the limit, at rest: {} {}",
            q[0],
            qd[0]
        );
        assert!((q[1] + 1.0).abs() < 1e-3 && qd[1].abs() < 1e-2);
    }

    /// Pushed into its limit without end, a joint comes to rest *at* it: no bounce (reaching
    /// the bound exactly with speed left, a tick's constant acceleration can only turn it round,
    /// and the demand sends it back: a period-2 cycle of ±4·room/dt² that never decays).
    #[test]
    fn a_joint_pushed_into_its_limit_comes_to_rest_there() {
        let l = lim();
        let dt = 0.004;
        // from just short of the limit, moving towards it
        let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        q[0] = 1.0 - 3e-5;
        qd[0] = 0.01;
        let mut task = [0.0; MAX_DOF];
        task[0] = 50.0;
        let mut last = [0.0; 3];
        for k in 0..200 {
            let (qdd, _) = enforce(&l, 1, &q, &qd, dt, &[0.0; MAX_DOF], &task);
            assert!(l.admits(0, q[0], qd[0], qdd[0]));
            q[0] += qd[0] * dt + 0.5 * qdd[0] * dt * dt;
            qd[0] += qdd[0] * dt;
            if k >= 197 {
                last[k - 197] = qdd[0];
            }
        }
        assert!(
            (q[0] - 1.0).abs() < 1e-9 && qd[0].abs() < 1e-9,
            "{} {}",
            q[0],
            qd[0]
        );
        assert!(
            last.iter().all(|a| a.abs() < 1e-6),
            "still bouncing: {last:?}"
        );
    }

    #[test]
    fn velocity_limit_binds() {
        let l = lim();
        let mut qd = [0.0; MAX_DOF];
        qd[0] = 1.99;
        let mut task = [0.0; MAX_DOF];
        task[0] = 10.0;
        let (qdd, sat) = enforce(&l, 1, &[0.0; MAX_DOF], &qd, 0.004, &[0.0; MAX_DOF], &task);
        assert!((qd[0] + qdd[0] * 0.004 - 2.0).abs() < 1e-12);
        assert_eq!(sat.unwrap().kind, LimitKind::Velocity);
    }
}
