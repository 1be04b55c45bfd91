//! Linear stability analysis of the pursuit loop and automatic λ bounds (`pursuit tune`).
//!
//! # The linearised loop
//! Around a configuration (J locally constant, so J̇ = 0), law (5) in joint coordinates reads
//! `q̈_p = J⁻¹(r̈_d + k1(ṙ_d − J q̇_f) + k2(r_d − r_f))`; with `r_f − r_f0 = J (q_f − q_f0)` the loop
//! decouples per joint: every joint `i` (and, with equal drives, every Cartesian direction) is
//!
//! ```text
//! law:      u = r̈_d + 2ξλ(ṙ_d − ẏ) + λ²(r_d − y)        (y, ẏ: ACTUAL drive output state)
//! program:  p̈ = u                                       (double integrator)
//! drive:    T²ÿ + 2ζTẏ + y = p                          (W(s) = 1/(T²s² + 2ζTs + 1))
//! ```
//!
//! whose characteristic polynomial is `T²s⁴ + 2ζTs³ + s² + 2ξλs + λ²` (the feedforward `r̈_d`
//! and the reference terms do not enter it). The loop of all joints is stable iff each joint's
//! is, so with per-joint drives the joint with the smallest critical λ governs — the slowest one
//! when the ζ are equal (the paper's "principle of the slowest link").
//!
//! # Continuous time
//! Hurwitz: with a4 = T², a3 = 2ζT, a2 = 1, a1 = 2ξλ, a0 = λ² (all > 0), the quartic is stable iff
//! `Δ3 = a3·a2·a1 − a4·a1² − a3²·a0 > 0` (which implies `Δ2 = a3·a2 − a4·a1 > 0`), i.e.
//! `4ζξTλ − 4T²λ²(ξ² + ζ²) > 0`:
//!
//! ```text
//! λcrit = ζξ / (T (ξ² + ζ²))      (≤ ζ/(ξT), the Δ2 bound, which is therefore never active)
//! ```
//!
//! **Gain margin**: the law's feedback terms are scaled by a factor K, `u = r̈_d + K(2ξλ(ṙ_d − ẏ)
//! + λ²(r_d − y))` (the classical gain margin of the open loop broken at the law's output,
//! `L(s) = (2ξλs + λ²)/(s²(T²s² + 2ζTs + 1))`). The margin is the smallest K > 1 at which the
//! loop becomes unstable; in continuous time `K* = ζ(ξ − ζTλ)/(Tξ²λ)` (equal to 1 at λcrit).
//!
//! # Discrete time
//! The law runs at the ticks `t_k = kh`; the command used in period k is computed from the
//! measurement `(y, ẏ)(t_{k−d})` (delay of d periods; d = 0: measured and applied at `t_k`); the
//! drive is continuous. Two hold modes ([`Hold`]):
//! - [`Hold::Acceleration`]: `u_k` is held over `[t_k, t_k + h)`, the program is integrated
//!   continuously (piecewise-quadratic `p(t)`), and the drive's input is `p(t)` at every instant.
//!   Exact discretisation of `x = [p, ṗ, y, ẏ]`: `x⁺ = Φx + Γu`, `[Φ Γ; 0 1] = exp([A B; 0 0]h)`.
//! - [`Hold::Position`]: the program is updated at the tick, `p_{k+1} = p_k + h ṗ_k + h²/2 u_k`,
//!   `ṗ_{k+1} = ṗ_k + h u_k`, and the drive's input over `[t_k, t_k + h)` is the staircase
//!   `p_{k+1}` (a position setpoint per tick, as KUKA RSI receives). The drive is discretised
//!   exactly with a zero-order hold of its input.
//!
//! The delay line holds the last d commands, giving a `(4 + d)`-state transition matrix whose
//! spectral radius decides stability; λcrit is the first λ from 0 upward where it reaches 1 (a
//! scan, then bisection). z-poles map to `s = ln(z)/h` for damping ratios.
//!
//! All functions validate their inputs and return [`StabilityError`]; none panics.

use std::fmt;
use std::str::FromStr;

use nalgebra::{Complex, Const, DMatrix, DimMin, Matrix3, Matrix4, Matrix5, SMatrix, Vector4};

pub use crate::control::drive::Servo2;

/// Largest delay, in periods, that the discrete analysis accepts.
pub const MAX_DELAY: usize = 50;

/// Errors of the stability analysis (bad parameters or a numerical failure).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StabilityError {
    /// No drive was given.
    #[error("no drive given: at least one (T, zeta) is needed")]
    NoDrives,
    /// A drive time constant is not positive and finite.
    #[error("drive of joint {}: T = {t} s must be positive and finite", .joint + 1)]
    BadTimeConstant {
        /// Joint index (0-based; messages show it 1-based).
        joint: usize,
        /// The value given.
        t: f64,
    },
    /// A drive damping ratio is not positive and finite.
    #[error("drive of joint {}: zeta = {zeta} must be positive and finite", .joint + 1)]
    BadDriveDamping {
        /// Joint index (0-based; messages show it 1-based).
        joint: usize,
        /// The value given.
        zeta: f64,
    },
    /// The reference link's damping ξ is not positive and finite.
    #[error("xi = {xi} must be positive and finite")]
    BadXi {
        /// The value given.
        xi: f64,
    },
    /// The controller period is negative, zero where a discrete loop is required, or not finite.
    #[error("period = {period} s must be positive and finite (0 = continuous)")]
    BadPeriod {
        /// The value given.
        period: f64,
    },
    /// The delay is negative or too large.
    #[error("delay = {delay} periods must be an integer in [0, {max}]")]
    BadDelay {
        /// The value given.
        delay: i64,
        /// The largest accepted delay.
        max: usize,
    },
    /// A delay was given for a continuous loop.
    #[error("delay = {delay} periods needs a controller period (a discrete loop)")]
    DelayWithoutPeriod {
        /// The value given.
        delay: i64,
    },
    /// Unknown hold mode name.
    #[error("hold = '{name}': expected 'acceleration' or 'position'")]
    UnknownHold {
        /// The name given.
        name: String,
    },
    /// λ is not positive and finite.
    #[error("lambda = {lambda} 1/s must be positive and finite")]
    BadLambda {
        /// The value given.
        lambda: f64,
    },
    /// The gain factor is not positive and finite.
    #[error("gain factor = {gain} must be positive and finite")]
    BadGain {
        /// The value given.
        gain: f64,
    },
    /// The requested minimum damping ratio is outside [0, 1).
    #[error("min damping = {value} must be in [0, 1)")]
    BadMinDamping {
        /// The value given.
        value: f64,
    },
    /// The requested settling time is not positive and finite.
    #[error("settle time = {value} s must be positive and finite")]
    BadSettleTime {
        /// The value given.
        value: f64,
    },
    /// The settling band is outside (0, 1).
    #[error("settle band = {value} must be in (0, 1)")]
    BadSettleBand {
        /// The value given.
        value: f64,
    },
    /// No λ > 0 gives the requested damping: the least damped pole is below it even for small λ.
    #[error(
        "min damping = {requested} is unreachable: even at small lambda the least damped pole \
         has damping {available:.3} (joint {}); lower the requirement",
        .joint + 1
    )]
    DampingUnreachable {
        /// Requested minimum damping ratio.
        requested: f64,
        /// Damping of the least damped pole at the smallest λ tried.
        available: f64,
        /// Joint whose pole it is (0-based; messages show it 1-based).
        joint: usize,
    },
    /// A numerical step failed (eigenvalues did not converge, non-finite matrix, ...).
    #[error("numerical failure in the stability analysis: {what}")]
    Numerical {
        /// What failed.
        what: &'static str,
    },
}

/// What the discrete controller holds between ticks (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Hold {
    /// `u_k` held over the period, the program integrated continuously; drive input `p(t)`.
    #[default]
    Acceleration,
    /// Program updated at the tick; the drive's input is the staircase `p_{k+1}` over the period.
    Position,
}

impl Hold {
    /// The lowercase name (`"acceleration"`, `"position"`).
    pub fn name(self) -> &'static str {
        match self {
            Hold::Acceleration => "acceleration",
            Hold::Position => "position",
        }
    }
}

impl fmt::Display for Hold {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Hold {
    type Err = StabilityError;
    fn from_str(s: &str) -> Result<Hold, StabilityError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "acceleration" | "accel" => Ok(Hold::Acceleration),
            "position" | "pos" => Ok(Hold::Position),
            _ => Err(StabilityError::UnknownHold { name: s.into() }),
        }
    }
}

/// The sampling of a discrete controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Controller period `h` `[s]` (> 0).
    pub period: f64,
    /// Delay `d` between measurement and command, in periods (≤ [`MAX_DELAY`]).
    pub delay: usize,
    /// What is held between ticks.
    pub hold: Hold,
}

/// Continuous (the paper's model) or discrete controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// The law is evaluated continuously.
    Continuous,
    /// The law runs every `period` seconds.
    Discrete(Sampling),
}

impl Timing {
    /// Timing from scenario/CLI-style options: `period` = 0 means continuous (then `delay` must
    /// be absent or 0), > 0 a discrete controller with `delay` periods (default 0) and `hold`
    /// (default [`Hold::Acceleration`]).
    pub fn from_options(
        period: f64,
        delay: Option<i64>,
        hold: Option<Hold>,
    ) -> Result<Timing, StabilityError> {
        if !(period.is_finite() && period >= 0.0) {
            return Err(StabilityError::BadPeriod { period });
        }
        if period == 0.0 {
            return match delay {
                Some(d) if d != 0 => Err(StabilityError::DelayWithoutPeriod { delay: d }),
                _ => Ok(Timing::Continuous),
            };
        }
        let d = delay.unwrap_or(0);
        if d < 0 || d as u64 > MAX_DELAY as u64 {
            return Err(StabilityError::BadDelay {
                delay: d,
                max: MAX_DELAY,
            });
        }
        Ok(Timing::Discrete(Sampling {
            period,
            delay: d as usize,
            hold: hold.unwrap_or_default(),
        }))
    }

    /// Short description: `continuous` or `discrete h = 4 ms, d = 1, acceleration hold`.
    pub fn describe(&self) -> String {
        match self {
            Timing::Continuous => "continuous".into(),
            Timing::Discrete(s) => format!(
                "discrete h = {} ms, d = {}, {} hold",
                s.period * 1e3,
                s.delay,
                s.hold
            ),
        }
    }
}

/// Parameters of the linearised loop.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopParams {
    /// Drive `(T, ζ)` of every joint (at least one).
    pub drives: Vec<Servo2>,
    /// Damping `ξ` of the reference link (1).
    pub xi: f64,
    /// Continuous or discrete controller.
    pub timing: Timing,
}

impl LoopParams {
    /// One drive (or all joints alike), continuous controller.
    pub fn continuous(t: f64, zeta: f64, xi: f64) -> LoopParams {
        LoopParams {
            drives: vec![Servo2 { t, zeta }],
            xi,
            timing: Timing::Continuous,
        }
    }

    /// One drive, discrete controller with period `h`, delay `d` periods and `hold`.
    pub fn discrete(t: f64, zeta: f64, xi: f64, h: f64, d: usize, hold: Hold) -> LoopParams {
        LoopParams {
            drives: vec![Servo2 { t, zeta }],
            xi,
            timing: Timing::Discrete(Sampling {
                period: h,
                delay: d,
                hold,
            }),
        }
    }

    /// Check every parameter (positive finite T, ζ, ξ, h; d ≤ [`MAX_DELAY`]).
    pub fn validate(&self) -> Result<(), StabilityError> {
        if self.drives.is_empty() {
            return Err(StabilityError::NoDrives);
        }
        for (joint, d) in self.drives.iter().enumerate() {
            check_drive(joint, *d)?;
        }
        check_xi(self.xi)?;
        if let Timing::Discrete(s) = self.timing {
            check_sampling(&s)?;
        }
        Ok(())
    }

    /// The slowest drive (largest T; first on ties): `(joint, drive)`.
    pub fn slowest(&self) -> Option<(usize, Servo2)> {
        self.drives
            .iter()
            .copied()
            .enumerate()
            .reduce(|a, b| if b.1.t > a.1.t { b } else { a })
    }

    /// Distinct drives with the first joint that has each.
    fn distinct(&self) -> Vec<(usize, Servo2)> {
        let mut out: Vec<(usize, Servo2)> = Vec::new();
        for (i, d) in self.drives.iter().copied().enumerate() {
            if !out.iter().any(|(_, o)| *o == d) {
                out.push((i, d));
            }
        }
        out
    }
}

fn check_drive(joint: usize, d: Servo2) -> Result<(), StabilityError> {
    // 1e-150 keeps 1/T² finite.
    if !(d.t.is_finite() && d.t > 1e-150) {
        return Err(StabilityError::BadTimeConstant { joint, t: d.t });
    }
    if !(d.zeta.is_finite() && d.zeta > 0.0) {
        return Err(StabilityError::BadDriveDamping {
            joint,
            zeta: d.zeta,
        });
    }
    Ok(())
}

fn check_xi(xi: f64) -> Result<(), StabilityError> {
    if !(xi.is_finite() && xi > 0.0) {
        return Err(StabilityError::BadXi { xi });
    }
    Ok(())
}

fn check_sampling(s: &Sampling) -> Result<(), StabilityError> {
    if !(s.period.is_finite() && s.period > 0.0) {
        return Err(StabilityError::BadPeriod { period: s.period });
    }
    if s.delay > MAX_DELAY {
        return Err(StabilityError::BadDelay {
            delay: s.delay as i64,
            max: MAX_DELAY,
        });
    }
    Ok(())
}

fn check_lambda(lambda: f64) -> Result<(), StabilityError> {
    if !(lambda.is_finite() && lambda > 0.0) {
        return Err(StabilityError::BadLambda { lambda });
    }
    Ok(())
}

fn check_gain(gain: f64) -> Result<(), StabilityError> {
    if !(gain.is_finite() && gain > 0.0) {
        return Err(StabilityError::BadGain { gain });
    }
    Ok(())
}

mod continuous;
mod discrete;
mod poles;
mod recommend;
mod response;
#[cfg(test)]
mod tests;

pub use continuous::*;
pub use discrete::*;
pub use poles::*;
pub use recommend::*;
pub use response::*;
