//! The motion classes: seeded, deterministic generators of the true motion.

use std::fmt::Write as _;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::target_law::TargetLaw;

/// The motion classes, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionClass {
    /// Sines plus a constant drift, ≈ 0.3 m/s (the paper's kind of target).
    Smooth,
    /// 0.3 m/s along −y, C² stops over 0.4 s, 1.2 s rest, C² restarts.
    Conveyor,
    /// r = 0.2 m at 1 rad/s, reversing its direction smoothly (0.6 s) every 3 s.
    Circle,
    /// A sum of sines of 0.3–1.6 rad/s on each axis.
    Manoeuvring,
    /// Slow drift with pauses and a 2 mm tremor at 2 Hz.
    HandHeld,
    /// Thrown up (10 m/s² for 0.25 s), ballistic, caught (10 m/s² for 0.25 s), every 3 s.
    Throw,
    /// Seeded random jerk (bounded), pulled back towards a centre: a jerk-limited path.
    RandomJerk,
}

/// All classes.
pub const CLASSES: [MotionClass; 7] = [
    MotionClass::Smooth,
    MotionClass::Conveyor,
    MotionClass::Circle,
    MotionClass::Manoeuvring,
    MotionClass::HandHeld,
    MotionClass::Throw,
    MotionClass::RandomJerk,
];

impl MotionClass {
    /// Short name (table, JSON).
    pub fn name(self) -> &'static str {
        match self {
            MotionClass::Smooth => "smooth",
            MotionClass::Conveyor => "conveyor",
            MotionClass::Circle => "circle",
            MotionClass::Manoeuvring => "manoeuvring",
            MotionClass::HandHeld => "hand-held",
            MotionClass::Throw => "throw",
            MotionClass::RandomJerk => "random-jerk",
        }
    }
}

/// `∫₀ᵘ smooth` of the quintic smoothstep `smooth(u) = 10u³ − 15u⁴ + 6u⁵` (zero first and
/// second derivatives at 0 and 1) for u in [0, 1]; `u − ½` beyond 1, 0 below 0.
fn smooth_int(u: f64) -> f64 {
    if u <= 0.0 {
        0.0
    } else if u >= 1.0 {
        u - 0.5
    } else {
        u.powi(4) * (2.5 + u * (-3.0 + u))
    }
}

/// Distance travelled by `t` of a speed profile that cruises at `v` for `cruise`, stops
/// (1 − smooth) over `ramp`, rests for `rest`, restarts (smooth) over `ramp`, and repeats;
/// the speed is C².
pub(super) fn stop_and_go(t: f64, v: f64, cruise: f64, ramp: f64, rest: f64) -> f64 {
    let period = cruise + 2.0 * ramp + rest;
    let per_cycle = v * (cruise + ramp);
    let k = (t / period).floor();
    let tau = t - k * period;
    let within = if tau < cruise {
        v * tau
    } else if tau < cruise + ramp {
        let u = (tau - cruise) / ramp;
        v * (cruise + ramp * (u - smooth_int(u)))
    } else if tau < cruise + ramp + rest {
        v * (cruise + 0.5 * ramp)
    } else {
        let u = (tau - cruise - ramp - rest) / ramp;
        v * (cruise + 0.5 * ramp + ramp * smooth_int(u))
    };
    k * per_cycle + within
}

/// The true position of `class` at `t`; `jerk_path` is the precomputed random path (1 ms grid)
/// for [`MotionClass::RandomJerk`].
pub(super) fn position(class: MotionClass, t: f64, jerk_path: &[Vector3<f64>]) -> Vector3<f64> {
    use std::f64::consts::TAU;
    match class {
        MotionClass::Smooth => Vector3::new(
            1.25 + 0.25 * (0.5 * t).sin(),
            1.5 - 0.3 * t,
            0.3 + 0.05 * (0.8 * t).sin(),
        ),
        MotionClass::Conveyor => Vector3::new(1.25, 1.5 - stop_and_go(t, 0.3, 1.5, 0.4, 1.2), 0.3),
        MotionClass::Circle => {
            // θ̇ = ±1 rad/s, reversed by 1 − 2·smooth over 0.6 s at the end of every 3 s.
            let (period, turn) = (3.0, 0.6);
            let k = (t / period).floor();
            let tau = t - k * period;
            let sign = if (k as i64) % 2 == 0 { 1.0 } else { -1.0 };
            let cruise = period - turn;
            // Each full period nets `cruise` (the reversal's integral is 0): alternating.
            let base = if (k as i64) % 2 == 0 { 0.0 } else { cruise };
            let within = if tau < cruise {
                tau
            } else {
                let u = (tau - cruise) / turn;
                cruise + turn * (u - 2.0 * smooth_int(u))
            };
            let theta = base + sign * within;
            Vector3::new(1.25 + 0.2 * theta.cos(), 0.6 + 0.2 * theta.sin(), 0.3)
        }
        MotionClass::Manoeuvring => Vector3::new(
            1.25 + 0.15 * (0.3 * t).sin()
                + 0.08 * (0.9 * t + 1.0).sin()
                + 0.04 * (1.6 * t + 2.0).sin(),
            0.6 + 0.18 * (0.4 * t + 0.5).sin()
                + 0.07 * (1.1 * t).sin()
                + 0.04 * (1.5 * t + 1.0).sin(),
            0.3 + 0.08 * (0.35 * t + 2.0).sin() + 0.05 * (1.3 * t + 0.3).sin(),
        ),
        MotionClass::HandHeld => {
            // 0.08 m/s for 1 s, stop over 0.3 s, 1 s pause, restart over 0.3 s; the drift
            // direction turns by 90° about z each cycle (a smooth sweep of the heading would
            // add acceleration at rest; here the direction changes only during the pause).
            let (cruise, ramp, rest) = (1.0, 0.3, 1.0);
            let period = cruise + 2.0 * ramp + rest;
            let cycles = (t / period).floor() as i64;
            let mut p = Vector3::new(1.25, 0.6, 0.3);
            let step = 0.08 * (cruise + ramp);
            let dir = |k: i64| match k.rem_euclid(4) {
                0 => Vector3::new(1.0, 0.0, 0.0),
                1 => Vector3::new(0.0, 1.0, 0.0),
                2 => Vector3::new(-1.0, 0.0, 0.0),
                _ => Vector3::new(0.0, -1.0, 0.0),
            };
            for k in 0..cycles {
                p += dir(k) * step;
            }
            // The cycle restarts at the start of its motion (the pause sits at its end).
            let tau = t - cycles as f64 * period;
            let s = stop_and_go(tau, 0.08, cruise, ramp, rest).min(step);
            p += dir(cycles) * s;
            let w = TAU * 2.0;
            p + 0.002 * Vector3::new((w * t).sin(), (w * t + 2.1).sin(), (w * t + 4.2).sin())
        }
        MotionClass::Throw => {
            let (g, a, ta) = (9.81, 10.0, 0.25);
            let v = a * ta;
            let flight = 2.0 * v / g;
            let period = 3.0;
            let first = 2.5;
            let z = if t < first {
                0.0
            } else {
                let k = ((t - first) / period).floor();
                let tau = t - first - k * period;
                let rise = 0.5 * a * ta * ta;
                if tau < ta {
                    0.5 * a * tau * tau
                } else if tau < ta + flight {
                    let s = tau - ta;
                    rise + v * s - 0.5 * g * s * s
                } else if tau < 2.0 * ta + flight {
                    let s = tau - ta - flight;
                    rise - v * s + 0.5 * a * s * s
                } else {
                    0.0
                }
            };
            Vector3::new(1.25, 1.5 - 0.3 * t, 0.1 + z)
        }
        MotionClass::RandomJerk => {
            let i = (t / JERK_DT).floor().max(0.0) as usize;
            jerk_path[i.min(jerk_path.len() - 1)]
        }
    }
}

const JERK_DT: f64 = 0.001;

/// A random jerk-limited path on a 1 ms grid: per axis, a jerk redrawn uniformly in ±4 m/s³
/// every 0.3 s plus a pull towards the centre (triple pole at 2 rad/s), clamped to ±6 m/s³,
/// integrated exactly (the acceleration is continuous: C²).
pub(super) fn jerk_path(seed: u64, duration: f64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6a65_726b);
    let centre = Vector3::new(1.25, 0.6, 0.3);
    let n = (duration / JERK_DT).ceil() as usize + 2;
    let mut out = Vec::with_capacity(n);
    let (mut p, mut v, mut a) = (centre, Vector3::<f64>::zeros(), Vector3::<f64>::zeros());
    let redraw = (0.3 / JERK_DT).round() as usize;
    let mut u = Vector3::<f64>::zeros();
    for i in 0..n {
        out.push(p);
        if i % redraw == 0 {
            u = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
        }
        let h = JERK_DT;
        for c in 0..3 {
            let j =
                (4.0 * u[c] - 8.0 * (p[c] - centre[c]) - 12.0 * v[c] - 6.0 * a[c]).clamp(-6.0, 6.0);
            p[c] += v[c] * h + a[c] * h * h / 2.0 + j * h * h * h / 6.0;
            v[c] += a[c] * h + j * h * h / 2.0;
            a[c] += j * h;
        }
    }
    out
}

/// The class's true motion as a CSV of samples (100 Hz, `t,x,y,z`) over `[0, duration + 0.5]`.
pub fn class_csv(class: MotionClass, seed: u64, duration: f64) -> String {
    let path = match class {
        MotionClass::RandomJerk => jerk_path(seed, duration + 1.0),
        _ => Vec::new(),
    };
    let n = ((duration + 0.5) * 100.0).round() as usize;
    let mut s = String::from("t,x,y,z\n");
    for i in 0..=n {
        let t = i as f64 * 0.01;
        let p = position(class, t, &path);
        let _ = writeln!(s, "{t},{},{},{}", p.x, p.y, p.z);
    }
    s
}

/// The class's true motion as a law (the C² spline through [`class_csv`]).
pub fn class_law(class: MotionClass, seed: u64, duration: f64) -> Result<TargetLaw, String> {
    TargetLaw::from_csv_str(&class_csv(class, seed, duration), class.name())
        .map_err(|e| e.to_string())
}
