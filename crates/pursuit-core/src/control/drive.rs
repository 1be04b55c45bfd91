//! The drive block: how a joint's actual position follows its position program.
//!
//! Inputs: program position `u` `[rad]` (and, for the ideal drive, program velocity).
//! Outputs: actual position `y` and velocity `ẏ`.
//! Equations, per joint:
//! - ideal: `y = u` (the drive follows the program exactly);
//! - `servo2`: `W(p) = 1 / (T²p² + 2ζTp + 1)`, i.e. `T²ÿ + 2ζTẏ + y = u` — the paper's
//!   three-loop DC position servo tuned to the modulus optimum.

use crate::model::MAX_DOF;

/// Parameters of one joint's second-order servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Servo2 {
    /// Time constant `T` `[s]` (> 0).
    pub t: f64,
    /// Damping ratio `ζ` (> 0).
    pub zeta: f64,
}

/// Drive model of every joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveParams {
    /// The drive follows the program exactly.
    Ideal,
    /// Second-order servo per joint (first `n` entries used).
    Servo2([Servo2; MAX_DOF]),
}

/// Errors of drive parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DriveError {
    /// `T` or `ζ` not positive and finite.
    #[error("drive of joint {joint}: T = {t} s and zeta = {zeta} must be positive and finite")]
    BadParameters {
        /// Joint index.
        joint: usize,
        /// Time constant.
        t: f64,
        /// Damping.
        zeta: f64,
    },
}

/// Actual joint state produced by the drives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveState {
    /// Actual positions `[rad]`.
    pub y: [f64; MAX_DOF],
    /// Actual velocities `[rad/s]`.
    pub yd: [f64; MAX_DOF],
}

impl DriveParams {
    /// The largest velocity lag of the first `n` joints `[s]`: `2ζT` (a servo2 joint following
    /// a ramp trails it by that time); 0 for ideal drives.
    pub fn velocity_lag(&self, n: usize) -> f64 {
        match self {
            DriveParams::Ideal => 0.0,
            DriveParams::Servo2(s) => s
                .iter()
                .take(n.min(MAX_DOF))
                .map(|j| 2.0 * j.zeta * j.t)
                .filter(|l| l.is_finite())
                .fold(0.0, f64::max),
        }
    }

    /// The same servo on every joint ("principle of the slowest link").
    pub fn servo2_uniform(t: f64, zeta: f64) -> Result<DriveParams, DriveError> {
        DriveParams::servo2_per_joint(&[Servo2 { t, zeta }; MAX_DOF])
    }

    /// One servo per joint (`servos.len() ≤ MAX_DOF`; missing joints copy the last).
    pub fn servo2_per_joint(servos: &[Servo2]) -> Result<DriveParams, DriveError> {
        let mut all = [Servo2 { t: 0.0, zeta: 0.0 }; MAX_DOF];
        for (i, slot) in all.iter_mut().enumerate() {
            let s = servos
                .get(i)
                .or(servos.last())
                .copied()
                .unwrap_or(Servo2 { t: 0.0, zeta: 0.0 });
            if !(s.t > 0.0 && s.t.is_finite() && s.zeta > 0.0 && s.zeta.is_finite()) {
                return Err(DriveError::BadParameters {
                    joint: i,
                    t: s.t,
                    zeta: s.zeta,
                });
            }
            *slot = s;
        }
        Ok(DriveParams::Servo2(all))
    }

    /// The slowest servo of the first `n` joints (largest `T`), if any.
    pub fn slowest(&self, n: usize) -> Option<Servo2> {
        match self {
            DriveParams::Ideal => None,
            DriveParams::Servo2(s) => {
                s[..n.min(MAX_DOF)]
                    .iter()
                    .copied()
                    .reduce(|a, b| if b.t > a.t { b } else { a })
            }
        }
    }

    /// Right-hand side of the servo ODE: `ÿ` for program `u` (zeros for the ideal drive).
    #[inline]
    pub fn acceleration(&self, state: &DriveState, u: &[f64; MAX_DOF], n: usize) -> [f64; MAX_DOF] {
        let mut ydd = [0.0; MAX_DOF];
        if let DriveParams::Servo2(s) = self {
            for i in 0..n.min(MAX_DOF) {
                let Servo2 { t, zeta } = s[i];
                ydd[i] = (u[i] - state.y[i] - 2.0 * zeta * t * state.yd[i]) / (t * t);
            }
        }
        ydd
    }

    /// Advance the drives by `dt` with the program held at `u` (RK4; for the ideal drive the
    /// state jumps to `u` with velocity `u_dot`).
    pub fn step(
        &self,
        state: &mut DriveState,
        u: &[f64; MAX_DOF],
        u_dot: &[f64; MAX_DOF],
        n: usize,
        dt: f64,
    ) {
        match self {
            DriveParams::Ideal => {
                state.y = *u;
                state.yd = *u_dot;
            }
            DriveParams::Servo2(_) => self.step_with(state, |_| *u, n, dt),
        }
    }

    /// Advance the servo drives by `dt` with the setpoint `u(τ)`, `τ ∈ [0, dt]` from the start
    /// of the step, by one RK4 step ([`crate::math::rk4`]; the setpoint is evaluated at the
    /// stages' times). The ideal drive has no state of its own: unchanged (see [`Self::step`]).
    pub fn step_with(
        &self,
        state: &mut DriveState,
        u: impl Fn(f64) -> [f64; MAX_DOF],
        n: usize,
        dt: f64,
    ) {
        let DriveParams::Servo2(_) = self else {
            return;
        };
        let n = n.min(MAX_DOF);
        // x = [y; ẏ] packed in the first 2n entries
        let mut x = [0.0; 2 * MAX_DOF];
        x[..n].copy_from_slice(&state.y[..n]);
        x[n..2 * n].copy_from_slice(&state.yd[..n]);
        let f = |x: &[f64; 2 * MAX_DOF], tau: f64, d: &mut [f64; 2 * MAX_DOF]| {
            let mut s = DriveState::default();
            s.y[..n].copy_from_slice(&x[..n]);
            s.yd[..n].copy_from_slice(&x[n..2 * n]);
            let a = self.acceleration(&s, &u(tau), n);
            d[..n].copy_from_slice(&x[n..2 * n]);
            d[n..2 * n].copy_from_slice(&a[..n]);
            Ok::<(), std::convert::Infallible>(())
        };
        let mut k1 = [0.0; 2 * MAX_DOF];
        let Ok(()) = f(&x, 0.0, &mut k1);
        let Ok(()) = crate::math::rk4(&mut x, 2 * n, 0.0, dt, &k1, f);
        state.y[..n].copy_from_slice(&x[..n]);
        state.yd[..n].copy_from_slice(&x[n..2 * n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn servo_step_response_overshoot_matches_second_order_theory() {
        let (t, zeta) = (0.018, 0.55);
        let d = DriveParams::servo2_uniform(t, zeta).unwrap();
        let mut s = DriveState::default();
        let u = [1.0; MAX_DOF];
        let mut peak: f64 = 0.0;
        for _ in 0..100_000 {
            d.step(&mut s, &u, &[0.0; MAX_DOF], 1, 1e-5);
            peak = peak.max(s.y[0]);
        }
        let expected = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        assert!(
            (peak - 1.0 - expected).abs() < 1e-6,
            "overshoot {} vs {expected}",
            peak - 1.0
        );
        assert!((s.y[0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(DriveParams::servo2_uniform(0.0, 0.5).is_err());
        assert!(DriveParams::servo2_uniform(0.01, f64::NAN).is_err());
    }

    #[test]
    fn velocity_lag_is_the_largest_two_zeta_t() {
        assert_eq!(DriveParams::Ideal.velocity_lag(3), 0.0);
        let mut j = [Servo2 {
            t: 0.018,
            zeta: 0.55,
        }; MAX_DOF];
        j[1] = Servo2 { t: 0.03, zeta: 0.7 };
        j[3] = Servo2 { t: 1.0, zeta: 1.0 };
        let d = DriveParams::servo2_per_joint(&j).unwrap();
        assert!((d.velocity_lag(3) - 0.042).abs() < 1e-15);
        assert!((d.velocity_lag(1) - 0.0198).abs() < 1e-15);
        assert!((d.velocity_lag(4) - 2.0).abs() < 1e-15);
    }
}
