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

// ---------------------------------------------------------------------------------------------
// Continuous time
// ---------------------------------------------------------------------------------------------

/// Coefficients, highest power first, of the continuous characteristic polynomial with the
/// law's feedback scaled by `gain` (K = 1 nominal):
/// `T²s⁴ + 2ζTs³ + s² + K·2ξλ·s + K·λ²`.
pub fn characteristic_polynomial(drive: Servo2, xi: f64, lambda: f64, gain: f64) -> [f64; 5] {
    let Servo2 { t, zeta } = drive;
    [
        t * t,
        2.0 * zeta * t,
        1.0,
        gain * 2.0 * xi * lambda,
        gain * lambda * lambda,
    ]
}

/// Roots of a real polynomial (coefficients highest power first, leading one non-zero and all
/// finite) as the eigenvalues of its companion matrix.
pub fn polynomial_roots(coeffs: &[f64]) -> Result<Vec<Complex<f64>>, StabilityError> {
    let lead = *coeffs.first().ok_or(StabilityError::Numerical {
        what: "empty polynomial",
    })?;
    if lead == 0.0 || coeffs.iter().any(|c| !c.is_finite()) {
        return Err(StabilityError::Numerical {
            what: "polynomial with a zero leading or a non-finite coefficient",
        });
    }
    let n = coeffs.len() - 1;
    if n == 0 {
        return Ok(Vec::new());
    }
    let mut c = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        c[(0, j)] = -coeffs[j + 1] / lead;
    }
    for i in 1..n {
        c[(i, i - 1)] = 1.0;
    }
    eigenvalues(c)
}

fn eigenvalues(m: DMatrix<f64>) -> Result<Vec<Complex<f64>>, StabilityError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(StabilityError::Numerical {
            what: "non-finite matrix",
        });
    }
    let schur = nalgebra::Schur::try_new(m, 1e-15, 100_000).ok_or(StabilityError::Numerical {
        what: "eigenvalues did not converge",
    })?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// Closed-form continuous critical λ from the Hurwitz conditions: `ζξ / (T(ξ² + ζ²))` `[1/s]`.
/// The loop is stable for `0 < λ < λcrit`.
pub fn continuous_critical_lambda(drive: Servo2, xi: f64) -> Result<f64, StabilityError> {
    check_drive(0, drive)?;
    check_xi(xi)?;
    let Servo2 { t, zeta } = drive;
    Ok(zeta * xi / (t * (xi * xi + zeta * zeta)))
}

/// Closed-form continuous gain margin `K* = ζ(ξ − ζTλ)/(Tξ²λ)`: the factor on both feedback
/// terms of the law at which the loop becomes unstable. `None` if the loop is unstable at `λ`
/// (λ ≥ λcrit, i.e. K* ≤ 1).
pub fn continuous_gain_margin(
    drive: Servo2,
    xi: f64,
    lambda: f64,
) -> Result<Option<f64>, StabilityError> {
    check_drive(0, drive)?;
    check_xi(xi)?;
    check_lambda(lambda)?;
    let Servo2 { t, zeta } = drive;
    let k = zeta * (xi - zeta * t * lambda) / (t * xi * xi * lambda);
    Ok(if k > 1.0 { Some(k) } else { None })
}

// ---------------------------------------------------------------------------------------------
// Discrete time
// ---------------------------------------------------------------------------------------------

/// The exactly sampled open-loop plant of one joint: `x⁺ = Φx + Γu`, `x = [p, ṗ, y, ẏ]`, `u` the
/// command (program acceleration) of the period. See the module documentation for the holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledPlant {
    /// State transition over one period.
    pub phi: Matrix4<f64>,
    /// Input vector.
    pub gamma: Vector4<f64>,
    /// The sampling it was built for.
    pub sampling: Sampling,
}

impl SampledPlant {
    /// Discretise the program integrator + drive for `sampling` (matrix exponential).
    pub fn new(drive: Servo2, sampling: Sampling) -> Result<SampledPlant, StabilityError> {
        check_drive(0, drive)?;
        check_sampling(&sampling)?;
        let Servo2 { t, zeta } = drive;
        let h = sampling.period;
        let (w2, c) = (1.0 / (t * t), 2.0 * zeta / t);
        let (phi, gamma) = match sampling.hold {
            Hold::Acceleration => {
                // [A B; 0 0]·h with x = [p, ṗ, y, ẏ], input u.
                #[rustfmt::skip]
                let m = Matrix5::new(
                    0.0, 1.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 1.0,
                    0.0, 0.0, 0.0, 1.0, 0.0,
                    w2, 0.0, -w2, -c, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0,
                ) * h;
                let e = finite_exp(m)?;
                (
                    e.fixed_view::<4, 4>(0, 0).into_owned(),
                    e.fixed_view::<4, 1>(0, 4).into_owned(),
                )
            }
            Hold::Position => {
                // Drive [y, ẏ] with its input w = p_{k+1} held: [Ad Bd; 0 0]·h.
                #[rustfmt::skip]
                let m = Matrix3::new(
                    0.0, 1.0, 0.0,
                    -w2, -c, w2,
                    0.0, 0.0, 0.0,
                ) * h;
                let e = finite_exp(m)?;
                let (g0, g1) = (e[(0, 2)], e[(1, 2)]);
                // p⁺ = p + hṗ + h²/2 u, ṗ⁺ = ṗ + hu, [y ẏ]⁺ = Φd[y ẏ] + Γd p⁺.
                #[rustfmt::skip]
                let phi = Matrix4::new(
                    1.0, h, 0.0, 0.0,
                    0.0, 1.0, 0.0, 0.0,
                    g0, g0 * h, e[(0, 0)], e[(0, 1)],
                    g1, g1 * h, e[(1, 0)], e[(1, 1)],
                );
                let hh = 0.5 * h * h;
                (phi, Vector4::new(hh, h, g0 * hh, g1 * hh))
            }
        };
        Ok(SampledPlant {
            phi,
            gamma,
            sampling,
        })
    }

    /// Closed-loop transition matrix, dimension `4 + d`, state `[x_k; c_{k−1}; …; c_{k−d}]` where
    /// `c_j = −K(λ² y_j + 2ξλ ẏ_j)` is the command computed at tick j and `u_k = c_{k−d}`.
    pub fn closed_loop(&self, xi: f64, lambda: f64, gain: f64) -> DMatrix<f64> {
        let d = self.sampling.delay;
        let n = 4 + d;
        let f = [0.0, 0.0, gain * lambda * lambda, gain * 2.0 * xi * lambda];
        let mut m = DMatrix::<f64>::zeros(n, n);
        for i in 0..4 {
            for j in 0..4 {
                m[(i, j)] = self.phi[(i, j)];
            }
        }
        if d == 0 {
            for i in 0..4 {
                for j in 0..4 {
                    m[(i, j)] -= self.gamma[i] * f[j];
                }
            }
        } else {
            for i in 0..4 {
                m[(i, 4 + d - 1)] = self.gamma[i];
            }
            for j in 0..4 {
                m[(4, j)] = -f[j];
            }
            for k in 1..d {
                m[(4 + k, 4 + k - 1)] = 1.0;
            }
        }
        m
    }

    /// z-poles of the closed loop (eigenvalues of [`SampledPlant::closed_loop`]).
    pub fn poles(
        &self,
        xi: f64,
        lambda: f64,
        gain: f64,
    ) -> Result<Vec<Complex<f64>>, StabilityError> {
        eigenvalues(self.closed_loop(xi, lambda, gain))
    }

    /// Spectral radius of the closed loop (< 1: stable).
    pub fn spectral_radius(&self, xi: f64, lambda: f64, gain: f64) -> Result<f64, StabilityError> {
        Ok(self
            .poles(xi, lambda, gain)?
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max))
    }
}

/// `exp(m)` of a plant matrix, with a non-finite input or result as an error.
fn finite_exp<const N: usize>(m: SMatrix<f64, N, N>) -> Result<SMatrix<f64, N, N>, StabilityError>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    if m.iter().any(|v| !v.is_finite()) {
        return Err(StabilityError::Numerical {
            what: "non-finite plant matrix",
        });
    }
    let e = m.exp();
    if e.iter().any(|v| !v.is_finite()) {
        return Err(StabilityError::Numerical {
            what: "non-finite matrix exponential",
        });
    }
    Ok(e)
}

/// First λ from 0 upward where the discrete loop of one joint becomes unstable (spectral radius
/// ≥ 1): a scan at steps of `min(λcrit_continuous, 1/((d+1)h))/200` (linear over 400 steps, then
/// geometric ×1.01), then bisection to a relative 1e-10.
pub fn discrete_critical_lambda(
    drive: Servo2,
    xi: f64,
    sampling: Sampling,
) -> Result<f64, StabilityError> {
    let plant = SampledPlant::new(drive, sampling)?;
    let lc = continuous_critical_lambda(drive, xi)?;
    let scale = lc.min(1.0 / ((sampling.delay as f64 + 1.0) * sampling.period));
    let unstable =
        |l: f64| -> Result<bool, StabilityError> { Ok(plant.spectral_radius(xi, l, 1.0)? >= 1.0) };
    first_crossing(
        scale / 200.0,
        100.0 * lc.max(1.0 / sampling.period),
        unstable,
    )?
    .ok_or(StabilityError::Numerical {
        what: "no critical lambda found below 100 × max(continuous lambda_crit, 1/h)",
    })
}

/// The first x from 0 upward (x → 0⁺ assumed "good") where `bad(x)` holds: a linear scan at
/// `step` up to `400·step`, then a geometric one (×1.01) up to `limit`, then bisection.
/// `None` if none below `limit`.
fn first_crossing(
    step: f64,
    limit: f64,
    mut bad: impl FnMut(f64) -> Result<bool, StabilityError>,
) -> Result<Option<f64>, StabilityError> {
    let mut lo = 0.0;
    let mut i = 1u32;
    loop {
        let x = if i <= 400 { step * i as f64 } else { lo * 1.01 };
        if x > limit {
            return Ok(None);
        }
        if bad(x)? {
            return bisect(lo, x, &mut bad).map(Some);
        }
        lo = x;
        i = i.saturating_add(1);
    }
}

/// Bisect between a good `lo` and a bad `hi`; returns the midpoint of the final bracket
/// (relative width 1e-10).
fn bisect(
    lo: f64,
    hi: f64,
    bad: &mut impl FnMut(f64) -> Result<bool, StabilityError>,
) -> Result<f64, StabilityError> {
    let (lo, hi) = bracket(lo, hi, bad)?;
    Ok(0.5 * (lo + hi))
}

/// Narrow a bracket with `lo` good and `hi` bad to a relative width of 1e-10 (at most 200
/// halvings); returns the final `(good, bad)` ends.
fn bracket(
    mut lo: f64,
    mut hi: f64,
    bad: &mut impl FnMut(f64) -> Result<bool, StabilityError>,
) -> Result<(f64, f64), StabilityError> {
    for _ in 0..200 {
        if hi - lo <= 1e-10 * hi {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if bad(mid)? {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok((lo, hi))
}

// ---------------------------------------------------------------------------------------------
// Both
// ---------------------------------------------------------------------------------------------

/// One closed-loop pole.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pole {
    /// Joint (first joint with this drive) the pole belongs to.
    pub joint: usize,
    /// s-plane pole `[1/s]`; for a discrete loop `s = ln(z)/h` (principal branch; `-∞` for z = 0).
    pub s: Complex<f64>,
    /// z-plane pole of a discrete loop; `None` in continuous time.
    pub z: Option<Complex<f64>>,
    /// Damping ratio `−Re(s)/|s|` (1 for z = 0, negative when unstable).
    pub damping: f64,
}

fn damping_of(s: Complex<f64>) -> f64 {
    if s.re == f64::NEG_INFINITY {
        return 1.0;
    }
    let n = s.norm();
    if n == 0.0 {
        0.0
    } else {
        -s.re / n
    }
}

fn pole_from_z(joint: usize, z: Complex<f64>, h: f64) -> Pole {
    let s = if z.norm() == 0.0 {
        Complex::new(f64::NEG_INFINITY, 0.0)
    } else {
        Complex::new(z.norm().ln() / h, z.im.atan2(z.re) / h)
    };
    Pole {
        joint,
        s,
        z: Some(z),
        damping: damping_of(s),
    }
}

/// Poles of one joint's loop at `lambda` with the feedback scaled by `gain`.
fn joint_poles(
    joint: usize,
    drive: Servo2,
    xi: f64,
    timing: Timing,
    lambda: f64,
    gain: f64,
) -> Result<Vec<Pole>, StabilityError> {
    match timing {
        Timing::Continuous => Ok(polynomial_roots(&characteristic_polynomial(
            drive, xi, lambda, gain,
        ))?
        .into_iter()
        .map(|s| Pole {
            joint,
            s,
            z: None,
            damping: damping_of(s),
        })
        .collect()),
        Timing::Discrete(smp) => Ok(SampledPlant::new(drive, smp)?
            .poles(xi, lambda, gain)?
            .into_iter()
            .map(|z| pole_from_z(joint, z, smp.period))
            .collect()),
    }
}

/// Closed-loop poles at `lambda` of every distinct drive (sorted by joint, then by `Im s`).
pub fn poles(params: &LoopParams, lambda: f64) -> Result<Vec<Pole>, StabilityError> {
    poles_with_gain(params, lambda, 1.0)
}

/// Closed-loop poles at `lambda` with both feedback terms of the law scaled by `gain` (K).
pub fn poles_with_gain(
    params: &LoopParams,
    lambda: f64,
    gain: f64,
) -> Result<Vec<Pole>, StabilityError> {
    params.validate()?;
    check_lambda(lambda)?;
    check_gain(gain)?;
    let mut out = Vec::new();
    for (j, d) in params.distinct() {
        let mut p = joint_poles(j, d, params.xi, params.timing, lambda, gain)?;
        p.sort_by(|a, b| a.s.im.total_cmp(&b.s.im));
        out.extend(p);
    }
    Ok(out)
}

/// The critical λ of a loop, and which joint sets it.
#[derive(Debug, Clone, PartialEq)]
pub struct Critical {
    /// Smallest critical λ over the joints `[1/s]`: stable for `0 < λ < lambda`.
    pub lambda: f64,
    /// The joint that sets it (the governing joint).
    pub joint: usize,
    /// Critical λ of every joint.
    pub per_joint: Vec<f64>,
    /// The slowest joint (largest T) — equal to `joint` when the ζ are equal.
    pub slowest_joint: usize,
}

/// Critical λ: the closed form per joint in continuous time, the discrete scan-and-bisect per
/// joint otherwise; the smallest governs.
pub fn critical_lambda(params: &LoopParams) -> Result<Critical, StabilityError> {
    params.validate()?;
    let distinct = params.distinct();
    let mut values = Vec::with_capacity(distinct.len());
    for &(_, d) in &distinct {
        values.push(match params.timing {
            Timing::Continuous => continuous_critical_lambda(d, params.xi)?,
            Timing::Discrete(s) => discrete_critical_lambda(d, params.xi, s)?,
        });
    }
    let per_joint: Vec<f64> = params
        .drives
        .iter()
        .map(|d| {
            distinct
                .iter()
                .zip(&values)
                .find(|((_, o), _)| o == d)
                .map_or(f64::NAN, |(_, v)| *v)
        })
        .collect();
    let (joint, lambda) = per_joint
        .iter()
        .copied()
        .enumerate()
        .reduce(|a, b| if b.1 < a.1 { b } else { a })
        .ok_or(StabilityError::NoDrives)?;
    let slowest_joint = params.slowest().map_or(0, |s| s.0);
    Ok(Critical {
        lambda,
        joint,
        per_joint,
        slowest_joint,
    })
}

/// Is the loop stable at `lambda` with feedback factor `gain`?
fn stable_at(params: &LoopParams, lambda: f64, gain: f64) -> Result<bool, StabilityError> {
    for (j, d) in params.distinct() {
        match params.timing {
            Timing::Continuous => {
                if joint_poles(j, d, params.xi, params.timing, lambda, gain)?
                    .iter()
                    .any(|p| p.s.re >= 0.0)
                {
                    return Ok(false);
                }
            }
            Timing::Discrete(s) => {
                if SampledPlant::new(d, s)?.spectral_radius(params.xi, lambda, gain)? >= 1.0 {
                    return Ok(false);
                }
            }
        }
    }
    Ok(true)
}

/// Gain margin at `lambda`: the smallest factor K > 1 on both feedback terms of the law
/// (`u = r̈_d + K(2ξλ(ṙ_d − ẏ) + λ²(r_d − y))`) at which the loop becomes unstable, over all
/// joints. Continuous: closed form; discrete: scan K = 1.01ⁱ up to 10⁴, then bisect
/// (`f64::INFINITY` if still stable at 10⁴). `None` if the loop is unstable at K = 1.
pub fn gain_margin(params: &LoopParams, lambda: f64) -> Result<Option<f64>, StabilityError> {
    params.validate()?;
    check_lambda(lambda)?;
    if let Timing::Continuous = params.timing {
        let mut best = f64::INFINITY;
        for (_, d) in params.distinct() {
            match continuous_gain_margin(d, params.xi, lambda)? {
                Some(k) => best = best.min(k),
                None => return Ok(None),
            }
        }
        return Ok(Some(best));
    }
    if !stable_at(params, lambda, 1.0)? {
        return Ok(None);
    }
    let mut lo = 1.0;
    let mut k = 1.0;
    while k < 1e4 {
        k *= 1.01;
        if !stable_at(params, lambda, k)? {
            let mut bad = |g: f64| Ok(!stable_at(params, lambda, g)?);
            return bisect(lo, k, &mut bad).map(Some);
        }
        lo = k;
    }
    Ok(Some(f64::INFINITY))
}

/// Result of [`analyse`].
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// λ analysed `[1/s]`.
    pub lambda: f64,
    /// Poles of every distinct drive.
    pub poles: Vec<Pole>,
    /// All poles in the open left half plane (continuous) / inside the unit circle (discrete).
    pub stable: bool,
    /// Largest `Re s` `[1/s]` (continuous: spectral abscissa; discrete: `ln ρ / h`).
    pub max_real: f64,
    /// Spectral radius of the transition matrix (discrete only).
    pub spectral_radius: Option<f64>,
    /// The least damped pole (smallest damping ratio; the upper one of its pair).
    pub least_damped: Pole,
    /// Gain margin, see [`gain_margin`].
    pub gain_margin: Option<f64>,
}

/// Poles, stability, least damped pole and gain margin of the loop at `lambda`.
pub fn analyse(params: &LoopParams, lambda: f64) -> Result<Analysis, StabilityError> {
    let poles = poles(params, lambda)?;
    let least_damped = least_damped(&poles)?;
    let max_real = poles
        .iter()
        .map(|p| p.s.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let spectral_radius = match params.timing {
        Timing::Continuous => None,
        Timing::Discrete(_) => Some(
            poles
                .iter()
                .filter_map(|p| p.z.map(|z| z.norm()))
                .fold(0.0, f64::max),
        ),
    };
    let stable = match spectral_radius {
        Some(r) => r < 1.0,
        None => max_real < 0.0,
    };
    Ok(Analysis {
        lambda,
        gain_margin: gain_margin(params, lambda)?,
        poles,
        stable,
        max_real,
        spectral_radius,
        least_damped,
    })
}

fn least_damped(poles: &[Pole]) -> Result<Pole, StabilityError> {
    poles
        .iter()
        .copied()
        .reduce(|a, b| {
            if b.damping < a.damping || (b.damping == a.damping && b.s.im > a.s.im) {
                b
            } else {
                a
            }
        })
        .ok_or(StabilityError::Numerical { what: "no poles" })
}

/// Damping ratio of the least damped closed-loop pole at `lambda` (over all joints).
pub fn least_damping(params: &LoopParams, lambda: f64) -> Result<Pole, StabilityError> {
    least_damped(&poles(params, lambda)?)
}

// ---------------------------------------------------------------------------------------------
// Initial-error response and settling time
// ---------------------------------------------------------------------------------------------

/// Response `|e(t)|` of one joint's linearised loop to a unit initial error: program and drive at
/// rest at `p = y = 1` (target fixed at 0, `ė(0) = 0`), sampled every `dt` (continuous; for a
/// discrete loop every `h/m`, m the smallest integer with `h/m ≤ dt`) up to `duration`. In a
/// discrete loop the delay line starts filled with commands from the initial measurement (the
/// robot stood still at the initial state before t = 0). Returns `(t, |e|)` pairs.
pub fn error_response(
    drive: Servo2,
    xi: f64,
    timing: Timing,
    lambda: f64,
    duration: f64,
    dt: f64,
) -> Result<Vec<(f64, f64)>, StabilityError> {
    check_drive(0, drive)?;
    check_xi(xi)?;
    check_lambda(lambda)?;
    if !(duration.is_finite() && duration > 0.0 && dt.is_finite() && dt > 0.0) {
        return Err(StabilityError::Numerical {
            what: "response duration and step must be positive and finite",
        });
    }
    let n = (duration / dt).ceil();
    if n > 5e6 {
        return Err(StabilityError::Numerical {
            what: "response needs more than 5e6 samples",
        });
    }
    let mut out = Vec::with_capacity(n as usize + 2);
    response(drive, xi, timing, lambda, duration, dt, |t, e| {
        out.push((t, e));
        true
    })?;
    Ok(out)
}

/// Drive the unit-initial-error response, calling `visit(t, |e|)` per sample until it returns
/// false or `duration` is reached.
fn response(
    drive: Servo2,
    xi: f64,
    timing: Timing,
    lambda: f64,
    duration: f64,
    dt: f64,
    mut visit: impl FnMut(f64, f64) -> bool,
) -> Result<(), StabilityError> {
    let Servo2 { t, zeta } = drive;
    let (k1, k2) = (2.0 * xi * lambda, lambda * lambda);
    let x0 = Vector4::new(1.0, 0.0, 1.0, 0.0);
    if !visit(0.0, 1.0) {
        return Ok(());
    }
    match timing {
        Timing::Continuous => {
            let (w2, c) = (1.0 / (t * t), 2.0 * zeta / t);
            #[rustfmt::skip]
            let a = Matrix4::new(
                0.0, 1.0, 0.0, 0.0,
                0.0, 0.0, -k2, -k1,
                0.0, 0.0, 0.0, 1.0,
                w2, 0.0, -w2, -c,
            ) * dt;
            if a.iter().any(|v| !v.is_finite()) {
                return Err(StabilityError::Numerical {
                    what: "non-finite loop matrix",
                });
            }
            let e = a.exp();
            let mut x = x0;
            let mut i = 0u64;
            while (i as f64) * dt < duration {
                i += 1;
                x = e * x;
                if !x.iter().all(|v| v.is_finite()) || !visit(i as f64 * dt, x[2].abs()) {
                    break;
                }
            }
        }
        Timing::Discrete(s) => {
            let h = s.period;
            let m = (h / dt).ceil().max(1.0);
            if m > 1e6 {
                return Err(StabilityError::Numerical {
                    what: "response step far below the period",
                });
            }
            let sub = SampledPlant::new(drive, Sampling { period: h / m, ..s })?;
            let m = m as u64;
            let law = |x: &Vector4<f64>| -(k2 * x[2] + k1 * x[3]);
            let mut buf = std::collections::VecDeque::from(vec![law(&x0); s.delay]);
            let mut x = x0;
            let mut k = 0u64;
            'ticks: while (k as f64) * h < duration {
                buf.push_back(law(&x));
                let u = buf.pop_front().unwrap_or(0.0);
                match s.hold {
                    Hold::Acceleration => {
                        for j in 1..=m {
                            x = sub.phi * x + sub.gamma * u;
                            let tt = k as f64 * h + j as f64 * h / m as f64;
                            if !x.iter().all(|v| v.is_finite()) || !visit(tt, x[2].abs()) {
                                break 'ticks;
                            }
                        }
                    }
                    Hold::Position => {
                        // Program update at the tick, then the drive follows p_{k+1} held.
                        let p1 = x[0] + h * x[1] + 0.5 * h * h * u;
                        let v1 = x[1] + h * u;
                        // `sub` rows 2..4 with the program at (p1, 0) and u = 0 give the drive
                        // step with input p1 held over h/m.
                        for j in 1..=m {
                            let xs = Vector4::new(p1, 0.0, x[2], x[3]);
                            let y = sub.phi * xs;
                            x = Vector4::new(p1, v1, y[2], y[3]);
                            let tt = k as f64 * h + j as f64 * h / m as f64;
                            if !x.iter().all(|v| v.is_finite()) || !visit(tt, x[2].abs()) {
                                break 'ticks;
                            }
                        }
                    }
                }
                k += 1;
            }
        }
    }
    Ok(())
}

/// Most samples (continuous) or ticks (discrete) of a settling-time computation.
const MAX_SAMPLES: f64 = 2e6;

/// Settling time of one joint: the last time `|e(t)|` of the unit-initial-error response
/// ([`error_response`]) is above `band` (linear interpolation between samples), computed up to
/// `25/σ` (σ: decay rate of the slowest pole). `None` if the loop is unstable, not settled by
/// then (or that horizon exceeds 2·10⁶ controller ticks), or — with `deadline` — still outside the band after `deadline` (early exit).
fn joint_settling_time(
    joint: usize,
    drive: Servo2,
    xi: f64,
    timing: Timing,
    lambda: f64,
    band: f64,
    deadline: Option<f64>,
) -> Result<Option<f64>, StabilityError> {
    let poles = joint_poles(joint, drive, xi, timing, lambda, 1.0)?;
    let sigma = poles.iter().map(|p| -p.s.re).fold(f64::INFINITY, f64::min);
    if sigma.is_nan() || sigma <= 0.0 {
        return Ok(None);
    }
    let horizon = 25.0 / sigma;
    let mut dt = (drive.t / 8.0).min(0.05 / lambda);
    if let Timing::Discrete(s) = timing {
        if horizon / s.period > MAX_SAMPLES {
            return Ok(None);
        }
        dt = dt.min(s.period);
    }
    // Continuous: the sampled solution is exact at any step; only its resolution coarsens.
    dt = dt.max(horizon / MAX_SAMPLES);
    let mut last_above: Option<(f64, f64)> = None;
    let mut after_last: Option<(f64, f64)> = None;
    let mut end = 0.0;
    let mut late = false;
    response(drive, xi, timing, lambda, horizon, dt, |t, e| {
        end = t;
        if e > band {
            if deadline.is_some_and(|d| t > d) {
                late = true;
                return false;
            }
            last_above = Some((t, e));
            after_last = None;
        } else if after_last.is_none() && last_above.is_some() {
            after_last = Some((t, e));
        }
        true
    })?;
    if late {
        return Ok(None);
    }
    Ok(match (last_above, after_last) {
        (Some((t0, e0)), Some((t1, e1))) if t0 < end => {
            Some(t0 + (e0 - band) / (e0 - e1).max(f64::MIN_POSITIVE) * (t1 - t0))
        }
        (None, _) => Some(0.0),
        _ => None,
    })
}

fn check_band(band: f64) -> Result<(), StabilityError> {
    if !(band > 0.0 && band < 1.0) {
        return Err(StabilityError::BadSettleBand { value: band });
    }
    Ok(())
}

/// Largest settling time over the joints, `None` if any does not settle (by `deadline`).
fn loop_settling_time(
    params: &LoopParams,
    lambda: f64,
    band: f64,
    deadline: Option<f64>,
) -> Result<Option<f64>, StabilityError> {
    let mut worst: f64 = 0.0;
    for (j, d) in params.distinct() {
        match joint_settling_time(j, d, params.xi, params.timing, lambda, band, deadline)? {
            Some(t) => worst = worst.max(t),
            None => return Ok(None),
        }
    }
    Ok(Some(worst))
}

/// Settling time of the loop at `lambda`: the largest over the joints of the time after which
/// the unit-initial-error response stays within `band` (e.g. 0.02 for 2 %). `None` if unstable or
/// not settled.
pub fn settling_time(
    params: &LoopParams,
    lambda: f64,
    band: f64,
) -> Result<Option<f64>, StabilityError> {
    params.validate()?;
    check_lambda(lambda)?;
    check_band(band)?;
    loop_settling_time(params, lambda, band, None)
}

// ---------------------------------------------------------------------------------------------
// Root locus and recommended bounds
// ---------------------------------------------------------------------------------------------

/// Poles at each λ of `lambdas` (λ ≤ 0 or non-finite are rejected).
pub fn root_locus(
    params: &LoopParams,
    lambdas: &[f64],
) -> Result<Vec<(f64, Vec<Pole>)>, StabilityError> {
    lambdas
        .iter()
        .map(|&l| Ok((l, poles(params, l)?)))
        .collect()
}

/// What the recommended λ interval must satisfy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Requirements {
    /// Minimum damping ratio of the least damped closed-loop pole on `(0, λmax]` (default 0.5).
    pub min_damping: f64,
    /// Required settling time of the initial error `[s]`; `None`: no λmin is derived.
    pub settle_time: Option<f64>,
    /// Settling band as a fraction of the initial error (default 0.02, i.e. 2 %).
    pub settle_band: f64,
}

impl Default for Requirements {
    fn default() -> Self {
        Requirements {
            min_damping: 0.5,
            settle_time: None,
            settle_band: 0.02,
        }
    }
}

/// Result of [`recommend`].
#[derive(Debug, Clone, PartialEq)]
pub struct Recommendation {
    /// The loop analysed.
    pub timing: Timing,
    /// Critical λ `[1/s]` (stable below).
    pub lambda_crit: f64,
    /// Recommended λmax `[1/s]`: the least damped pole keeps damping ≥ `min_damping` on
    /// `(0, λmax]`; ≤ `lambda_crit`.
    pub lambda_max: f64,
    /// Recommended λmin `[1/s]`: the smallest λ whose initial-error settling time meets the
    /// requirement; `None` if no settling time was required or none in `(0, λmax]` meets it.
    pub lambda_min: Option<f64>,
    /// Least damping at `lambda_max`.
    pub damping_at_max: f64,
    /// Gain margin at `lambda_max` (see [`gain_margin`]).
    pub gain_margin_at_max: Option<f64>,
    /// Settling time at `lambda_max` `[s]` (band `settle_band`).
    pub settle_time_at_max: Option<f64>,
    /// Settling time at `lambda_min` `[s]`.
    pub settle_time_at_min: Option<f64>,
    /// The joint whose drive sets `lambda_crit`.
    pub governing_joint: usize,
    /// Its drive.
    pub governing_drive: Servo2,
    /// The slowest joint (largest T).
    pub slowest_joint: usize,
    /// Critical λ of every joint.
    pub per_joint_crit: Vec<f64>,
    /// Poles at `lambda_max`.
    pub poles_at_max: Vec<Pole>,
    /// Poles at `lambda_min`.
    pub poles_at_min: Option<Vec<Pole>>,
    /// The requirements used.
    pub requirements: Requirements,
    /// Human-readable notes (e.g. an unreachable settling time).
    pub warnings: Vec<String>,
}

/// Number of grid points of the scans in [`recommend`].
const SCAN: u32 = 400;

/// Resolve "auto" λ bounds:
/// - `lambda_crit` from [`critical_lambda`];
/// - `lambda_max`: scan `(0, λcrit]` in 400 steps for the first λ where the least damped pole's
///   damping drops below `min_damping`, then bisect (λcrit itself when `min_damping` = 0);
/// - `lambda_min` (if `settle_time` is set): the smallest λ in `(0, λmax]` (scan in 400 steps,
///   then bisect) whose settling time ([`settling_time`], band `settle_band`) is ≤ `settle_time`.
///
/// Errors: invalid parameters or requirements; [`StabilityError::DampingUnreachable`] when the
/// damping is below `min_damping` already at the first scan point (e.g. ζ < min_damping).
pub fn recommend(
    params: &LoopParams,
    req: &Requirements,
) -> Result<Recommendation, StabilityError> {
    params.validate()?;
    if !(req.min_damping >= 0.0 && req.min_damping < 1.0) {
        return Err(StabilityError::BadMinDamping {
            value: req.min_damping,
        });
    }
    if let Some(ts) = req.settle_time {
        if !(ts.is_finite() && ts > 0.0) {
            return Err(StabilityError::BadSettleTime { value: ts });
        }
    }
    check_band(req.settle_band)?;
    let crit = critical_lambda(params)?;
    let lc = crit.lambda;
    let step = lc / SCAN as f64;
    let first = least_damping(params, step)?;
    if first.damping < req.min_damping {
        return Err(StabilityError::DampingUnreachable {
            requested: req.min_damping,
            available: first.damping,
            joint: first.joint,
        });
    }
    let mut under = |l: f64| Ok(least_damping(params, l)?.damping < req.min_damping);
    let lambda_max = if req.min_damping == 0.0 {
        lc
    } else {
        first_crossing(step, lc * (1.0 - 1e-9), &mut under)?
            .unwrap_or(lc)
            .min(lc)
    };
    // Bisection returns the midpoint of a tiny bracket; step back inside the admissible side.
    let mut lambda_max = lambda_max;
    for _ in 0..8 {
        if lambda_max <= step || !under(lambda_max)? {
            break;
        }
        lambda_max *= 1.0 - 1e-9;
    }
    let poles_at_max = poles(params, lambda_max)?;
    let damping_at_max = least_damped(&poles_at_max)?.damping;
    let band = req.settle_band;
    let settle_time_at_max = settling_time(params, lambda_max, band)?;
    let mut warnings = Vec::new();
    let mut lambda_min = None;
    if let Some(ts) = req.settle_time {
        let slow = |l: f64| -> Result<bool, StabilityError> {
            Ok(loop_settling_time(params, l, band, Some(ts))?.is_none_or(|t| t > ts))
        };
        let step_min = lambda_max / SCAN as f64;
        let mut found = None;
        let mut prev = 0.0;
        for i in 1..=SCAN {
            let l = if i == SCAN {
                lambda_max
            } else {
                step_min * i as f64
            };
            if !slow(l)? {
                found = Some((prev, l));
                break;
            }
            prev = l;
        }
        match found {
            Some((lo, hi)) => {
                // The smallest λ that is fast enough: lo slow, hi fast; keep the fast end.
                let (_, fast) = bracket(lo, hi, &mut |l| slow(l).map(|s| !s))?;
                lambda_min = Some(fast);
            }
            None => warnings.push(format!(
                "settle time {ts} s is not reachable with lambda <= lambda_max = {lambda_max:.3} \
                 1/s (settling time there: {})",
                settle_time_at_max.map_or("never".into(), |t| format!("{t:.3} s"))
            )),
        }
    }
    let (poles_at_min, settle_time_at_min) = match lambda_min {
        Some(l) => (Some(poles(params, l)?), settling_time(params, l, band)?),
        None => (None, None),
    };
    let gain_margin_at_max = gain_margin(params, lambda_max)?;
    Ok(Recommendation {
        timing: params.timing,
        lambda_crit: lc,
        lambda_max,
        lambda_min,
        damping_at_max,
        gain_margin_at_max,
        settle_time_at_max,
        settle_time_at_min,
        governing_joint: crit.joint,
        governing_drive: params.drives[crit.joint],
        slowest_joint: crit.slowest_joint,
        per_joint_crit: crit.per_joint,
        poles_at_max,
        poles_at_min,
        requirements: *req,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ZETA: f64 = 0.55;
    const XI: f64 = 0.8;

    fn drive(t: f64) -> Servo2 {
        Servo2 { t, zeta: ZETA }
    }

    fn max_re(drive: Servo2, xi: f64, lambda: f64, gain: f64) -> f64 {
        polynomial_roots(&characteristic_polynomial(drive, xi, lambda, gain))
            .unwrap()
            .iter()
            .map(|s| s.re)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn closed_form_is_where_the_roots_cross_the_imaginary_axis() {
        for (t, zeta, xi) in [
            (0.018, 0.55, 0.8),
            (0.036, 0.55, 0.8),
            (0.01, 0.3, 1.0),
            (0.1, 0.9, 0.5),
            (0.005, 1.2, 0.7),
            (0.05, 0.65, 2.0),
        ] {
            let d = Servo2 { t, zeta };
            let lc = continuous_critical_lambda(d, xi).unwrap();
            assert!(lc <= zeta / (xi * t) + 1e-12);
            // At λcrit a pair sits on the imaginary axis.
            let roots = polynomial_roots(&characteristic_polynomial(d, xi, lc, 1.0)).unwrap();
            let scale = roots.iter().map(|r| r.norm()).fold(0.0, f64::max);
            let top = roots.iter().map(|r| r.re).fold(f64::NEG_INFINITY, f64::max);
            assert!(
                top.abs() < 1e-7 * scale,
                "T={t}: max Re = {top} at λcrit {lc}"
            );
            assert!(max_re(d, xi, lc * 0.999, 1.0) < 0.0);
            assert!(max_re(d, xi, lc * 1.001, 1.0) > 0.0);
            // The crossing is at ω² = a1/a3 = ξλ/(ζT).
            let w = (xi * lc / (zeta * t)).sqrt();
            assert!(roots.iter().any(|r| (r.im.abs() - w).abs() < 1e-6 * w));
            // Stable everywhere below: check a grid.
            for i in 1..100 {
                assert!(max_re(d, xi, lc * i as f64 / 100.0, 1.0) < 0.0);
            }
        }
    }

    #[test]
    fn paper_values() {
        let l18 = continuous_critical_lambda(drive(0.018), XI).unwrap();
        let l36 = continuous_critical_lambda(drive(0.036), XI).unwrap();
        println!("continuous λcrit: T=0.018 → {l18:.4}, T=0.036 → {l36:.4}");
        assert!((l18 - 25.9).abs() < 0.05, "{l18}");
        assert!((l36 - 13.0).abs() < 0.05, "{l36}");
        // The paper: λmax = 21 stable at T = 0.018, unstable at 0.036; 11 stable at 0.036.
        assert!(21.0 < l18 && 21.0 > l36 && 11.0 < l36);
        let p = LoopParams::continuous(0.036, ZETA, XI);
        assert!(analyse(&p, 11.0).unwrap().stable);
        assert!(!analyse(&p, 21.0).unwrap().stable);
        let p = LoopParams::continuous(0.018, ZETA, XI);
        let a = analyse(&p, 21.0).unwrap();
        assert!(
            a.stable && a.least_damped.damping < 0.15,
            "{:?}",
            a.least_damped
        );
    }

    #[test]
    fn gain_margin_closed_form_matches_the_roots_and_the_discrete_search() {
        let d = drive(0.036);
        for lambda in [2.0, 6.0, 11.0, 12.9] {
            let k = continuous_gain_margin(d, XI, lambda).unwrap().unwrap();
            assert!(k > 1.0);
            assert!(max_re(d, XI, lambda, k * (1.0 - 1e-6)) < 0.0);
            assert!(max_re(d, XI, lambda, k * (1.0 + 1e-6)) > 0.0);
            // A very fast discrete loop has nearly the same margin.
            let p = LoopParams::discrete(0.036, ZETA, XI, 1e-5, 0, Hold::Acceleration);
            let kd = gain_margin(&p, lambda).unwrap().unwrap();
            assert!((kd - k).abs() < 2e-3 * k, "λ={lambda}: {kd} vs {k}");
        }
        assert_eq!(continuous_gain_margin(d, XI, 13.0).unwrap(), None);
        let p = LoopParams::continuous(0.036, ZETA, XI);
        assert_eq!(gain_margin(&p, 21.0).unwrap(), None);
    }

    #[test]
    fn discrete_tends_to_continuous_as_h_goes_to_zero() {
        for t in [0.018, 0.036] {
            let lc = continuous_critical_lambda(drive(t), XI).unwrap();
            for hold in [Hold::Acceleration, Hold::Position] {
                let mut prev_err = f64::INFINITY;
                for h in [1e-3, 1e-4, 1e-5] {
                    let s = Sampling {
                        period: h,
                        delay: 0,
                        hold,
                    };
                    let ld = discrete_critical_lambda(drive(t), XI, s).unwrap();
                    let err = (ld - lc).abs() / lc;
                    assert!(err < prev_err, "T={t} {hold} h={h}: {ld} vs {lc}");
                    prev_err = err;
                }
                assert!(prev_err < 1e-3, "T={t} {hold}: {prev_err}");
            }
        }
    }

    #[test]
    fn critical_lambda_decreases_with_the_delay_and_the_period() {
        for t in [0.018, 0.036] {
            for hold in [Hold::Acceleration, Hold::Position] {
                for h in [0.004, 0.012] {
                    let mut prev = continuous_critical_lambda(drive(t), XI).unwrap() * 1.001;
                    for d in 0..=4 {
                        let s = Sampling {
                            period: h,
                            delay: d,
                            hold,
                        };
                        let l = discrete_critical_lambda(drive(t), XI, s).unwrap();
                        assert!(l < prev, "T={t} h={h} d={d} {hold}: {l} !< {prev}");
                        prev = l;
                    }
                }
            }
        }
    }

    /// The λcrit table of docs/stability.md.
    #[test]
    fn table_of_critical_lambdas() {
        println!("| T [s] | continuous | h [ms] | hold | d = 0 | d = 1 | d = 2 |");
        for t in [0.018, 0.036] {
            let lc = continuous_critical_lambda(drive(t), XI).unwrap();
            for h in [0.004, 0.012] {
                for hold in [Hold::Acceleration, Hold::Position] {
                    let v: Vec<f64> = (0..3)
                        .map(|d| {
                            discrete_critical_lambda(
                                drive(t),
                                XI,
                                Sampling {
                                    period: h,
                                    delay: d,
                                    hold,
                                },
                            )
                            .unwrap()
                        })
                        .collect();
                    println!(
                        "| {t} | {lc:.2} | {} | {hold} | {:.2} | {:.2} | {:.2} |",
                        h * 1e3,
                        v[0],
                        v[1],
                        v[2]
                    );
                    assert!(v.iter().all(|&x| x > 0.3 * lc && x < 1.01 * lc));
                }
            }
        }
        // h = 4 ms and 12 ms with d = 1 (the issue's validation points).
        for t in [0.018, 0.036] {
            for h in [0.004, 0.012] {
                let p = LoopParams::discrete(t, ZETA, XI, h, 1, Hold::Acceleration);
                let c = critical_lambda(&p).unwrap();
                println!("T={t} h={h} d=1 acceleration: λcrit = {:.3}", c.lambda);
            }
        }
    }

    /// Independent check of the sampled model: integrate the plant with RK4 (a fine step) and
    /// run the law at the ticks with its delay line, in both hold modes; just below λcrit the
    /// error decays, just above it grows.
    fn rk4_growth(t: f64, h: f64, d: usize, hold: Hold, lambda: f64, duration: f64) -> f64 {
        let (k1, k2) = (2.0 * XI * lambda, lambda * lambda);
        let sub = 40;
        let dt = h / sub as f64;
        let f = |x: [f64; 4], u: f64, w: Option<f64>| {
            // x = [p, ṗ, y, ẏ]; drive input: w (position hold) or p (acceleration hold).
            let inp = w.unwrap_or(x[0]);
            [
                if w.is_some() { 0.0 } else { x[1] },
                if w.is_some() { 0.0 } else { u },
                x[3],
                (inp - x[2] - 2.0 * ZETA * t * x[3]) / (t * t),
            ]
        };
        let mut x = [1.0, 0.0, 1.0, 0.0];
        let mut meas = std::collections::VecDeque::from(vec![(x[2], x[3]); d]);
        let ticks = (duration / h) as usize;
        let (mut early, mut late) = (0.0f64, 0.0f64);
        for k in 0..ticks {
            meas.push_back((x[2], x[3]));
            let (y, yd) = meas.pop_front().unwrap();
            let u = -(k2 * y + k1 * yd);
            let w = match hold {
                Hold::Acceleration => None,
                Hold::Position => {
                    x[0] += h * x[1] + 0.5 * h * h * u;
                    x[1] += h * u;
                    Some(x[0])
                }
            };
            for _ in 0..sub {
                let add = |a: [f64; 4], b: [f64; 4], s: f64| {
                    [
                        a[0] + s * b[0],
                        a[1] + s * b[1],
                        a[2] + s * b[2],
                        a[3] + s * b[3],
                    ]
                };
                let a1 = f(x, u, w);
                let a2 = f(add(x, a1, dt / 2.0), u, w);
                let a3 = f(add(x, a2, dt / 2.0), u, w);
                let a4 = f(add(x, a3, dt), u, w);
                for i in 0..4 {
                    x[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
                }
            }
            let tk = (k + 1) as f64 * h;
            if tk > 0.3 * duration && tk <= 0.5 * duration {
                early = early.max(x[2].abs());
            }
            if tk > 0.8 * duration {
                late = late.max(x[2].abs());
            }
        }
        late / early
    }

    #[test]
    fn sampled_model_agrees_with_an_independent_rk4_simulation() {
        for (t, h, d, hold) in [
            (0.018, 0.004, 1, Hold::Acceleration),
            (0.018, 0.004, 1, Hold::Position),
            (0.036, 0.012, 1, Hold::Acceleration),
            (0.036, 0.012, 1, Hold::Position),
            (0.018, 0.012, 0, Hold::Position),
            (0.036, 0.004, 2, Hold::Acceleration),
        ] {
            let s = Sampling {
                period: h,
                delay: d,
                hold,
            };
            let lc = discrete_critical_lambda(drive(t), XI, s).unwrap();
            let below = rk4_growth(t, h, d, hold, 0.97 * lc, 8.0);
            let above = rk4_growth(t, h, d, hold, 1.03 * lc, 8.0);
            assert!(
                below < 1.0 && above > 1.0,
                "T={t} h={h} d={d} {hold} λcrit={lc}: growth {below} / {above}"
            );
        }
    }

    #[test]
    fn sampled_plant_matches_rk4_over_one_period() {
        let (t, h) = (0.036, 0.012);
        for hold in [Hold::Acceleration, Hold::Position] {
            let plant = SampledPlant::new(
                drive(t),
                Sampling {
                    period: h,
                    delay: 0,
                    hold,
                },
            )
            .unwrap();
            let x0 = Vector4::new(0.3, -0.7, 0.1, 2.0);
            let u = 5.0;
            let next = plant.phi * x0 + plant.gamma * u;
            // RK4 reference, independent of the matrix exponential.
            let n = 20_000;
            let dt = h / n as f64;
            let mut x = [x0[0], x0[1], x0[2], x0[3]];
            let w = match hold {
                Hold::Acceleration => None,
                Hold::Position => {
                    x[0] += h * x[1] + 0.5 * h * h * u;
                    x[1] += h * u;
                    Some(x[0])
                }
            };
            let f = |x: [f64; 4]| {
                let inp = w.unwrap_or(x[0]);
                [
                    if w.is_some() { 0.0 } else { x[1] },
                    if w.is_some() { 0.0 } else { u },
                    x[3],
                    (inp - x[2] - 2.0 * ZETA * t * x[3]) / (t * t),
                ]
            };
            for _ in 0..n {
                let add = |a: [f64; 4], b: [f64; 4], s: f64| {
                    [
                        a[0] + s * b[0],
                        a[1] + s * b[1],
                        a[2] + s * b[2],
                        a[3] + s * b[3],
                    ]
                };
                let a1 = f(x);
                let a2 = f(add(x, a1, dt / 2.0));
                let a3 = f(add(x, a2, dt / 2.0));
                let a4 = f(add(x, a3, dt));
                for i in 0..4 {
                    x[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
                }
            }
            for i in 0..4 {
                assert!(
                    (next[i] - x[i]).abs() < 1e-9,
                    "{hold} [{i}]: {} vs {}",
                    next[i],
                    x[i]
                );
            }
        }
    }

    #[test]
    fn recommended_lambda_max_keeps_the_requested_damping() {
        let cases = [
            LoopParams::continuous(0.018, ZETA, XI),
            LoopParams::continuous(0.036, ZETA, XI),
            LoopParams::discrete(0.018, ZETA, XI, 0.004, 1, Hold::Acceleration),
            LoopParams::discrete(0.036, ZETA, XI, 0.012, 1, Hold::Position),
            LoopParams::discrete(0.036, ZETA, XI, 0.012, 2, Hold::Acceleration),
        ];
        for p in &cases {
            for md in [0.0, 0.2, 0.35, 0.5] {
                let req = Requirements {
                    min_damping: md,
                    ..Requirements::default()
                };
                let r = recommend(p, &req).unwrap();
                assert!(r.lambda_max <= r.lambda_crit && r.lambda_max > 0.0);
                assert!(r.damping_at_max >= md - 1e-9, "{:?} {md}: {r:?}", p.timing);
                for i in 1..=50 {
                    let l = r.lambda_max * i as f64 / 50.0;
                    assert!(least_damping(p, l).unwrap().damping >= md - 1e-9);
                }
                if md > 0.0 {
                    // Tight: a little above λmax the damping is below the requirement.
                    let above = least_damping(p, r.lambda_max * 1.001).unwrap().damping;
                    assert!(above < md, "{:?} {md}: {above}", p.timing);
                }
            }
        }
        let r = recommend(&cases[0], &Requirements::default()).unwrap();
        println!(
            "T=0.018 continuous, min damping 0.5: λmax = {:.3} (λcrit {:.3})",
            r.lambda_max, r.lambda_crit
        );
    }

    #[test]
    fn lambda_min_meets_the_settling_time() {
        for p in [
            LoopParams::continuous(0.018, ZETA, XI),
            LoopParams::discrete(0.036, ZETA, XI, 0.012, 1, Hold::Position),
        ] {
            let req = Requirements {
                min_damping: 0.3,
                settle_time: Some(1.5),
                settle_band: 0.02,
            };
            let r = recommend(&p, &req).unwrap();
            let lmin = r.lambda_min.expect("reachable");
            assert!(lmin < r.lambda_max);
            let ts = r.settle_time_at_min.unwrap();
            assert!(ts <= 1.5 + 1e-6, "{ts}");
            let slower = settling_time(&p, lmin * 0.99, 0.02).unwrap().unwrap();
            assert!(slower > 1.5, "{slower}");
            println!(
                "{}: λmin = {lmin:.3} (settle {ts:.3} s)",
                p.timing.describe()
            );
            // Unreachable: a warning, no λmin.
            let req = Requirements {
                settle_time: Some(0.01),
                ..req
            };
            let r = recommend(&p, &req).unwrap();
            assert!(r.lambda_min.is_none() && r.warnings.len() == 1, "{r:?}");
        }
    }

    #[test]
    fn settling_time_of_the_error_dynamics() {
        // A fast drive: the loop is nearly ë + 2ξλė + λ²e = 0; for ξ = 0.8 its 2 % settling
        // time is the last time the envelope-free response leaves the band, ~ 4/(ξλ).
        let p = LoopParams::continuous(1e-4, 0.7, 0.8);
        let ts = settling_time(&p, 5.0, 0.02).unwrap().unwrap();
        assert!(ts > 0.5 && ts < 1.2, "{ts}");
        // Same number from the discrete loop at a small period.
        let pd = LoopParams::discrete(1e-4, 0.7, 0.8, 1e-4, 0, Hold::Acceleration);
        let tsd = settling_time(&pd, 5.0, 0.02).unwrap().unwrap();
        assert!((tsd - ts).abs() < 2e-3, "{tsd} vs {ts}");
        // Monotone over a range for the paper's loop.
        let p = LoopParams::continuous(0.036, ZETA, XI);
        let a = settling_time(&p, 2.0, 0.02).unwrap().unwrap();
        let b = settling_time(&p, 4.0, 0.02).unwrap().unwrap();
        assert!(b < a);
        assert_eq!(settling_time(&p, 14.0, 0.02).unwrap(), None);
    }

    #[test]
    fn the_slowest_drive_governs() {
        let p = LoopParams {
            drives: vec![drive(0.018), drive(0.036), drive(0.02)],
            xi: XI,
            timing: Timing::Continuous,
        };
        let c = critical_lambda(&p).unwrap();
        assert_eq!((c.joint, c.slowest_joint), (1, 1));
        assert!((c.lambda - continuous_critical_lambda(drive(0.036), XI).unwrap()).abs() < 1e-12);
        let r = recommend(&p, &Requirements::default()).unwrap();
        assert_eq!(r.governing_joint, 1);
        let p1 = LoopParams::continuous(0.036, ZETA, XI);
        let r1 = recommend(&p1, &Requirements::default()).unwrap();
        assert!((r.lambda_max - r1.lambda_max).abs() < 1e-6);
        // With unequal ζ a faster but lightly damped drive can govern instead.
        let p = LoopParams {
            drives: vec![
                Servo2 {
                    t: 0.03,
                    zeta: 0.15,
                },
                drive(0.036),
            ],
            xi: XI,
            timing: Timing::Discrete(Sampling {
                period: 0.004,
                delay: 1,
                hold: Hold::Acceleration,
            }),
        };
        let c = critical_lambda(&p).unwrap();
        assert_eq!((c.joint, c.slowest_joint), (0, 1));
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        use StabilityError as E;
        let ok = LoopParams::continuous(0.036, ZETA, XI);
        let mut p = ok.clone();
        p.drives[0].t = 0.0;
        assert!(matches!(
            critical_lambda(&p),
            Err(E::BadTimeConstant { .. })
        ));
        p.drives[0].t = f64::NAN;
        assert!(matches!(
            recommend(&p, &Requirements::default()),
            Err(E::BadTimeConstant { .. })
        ));
        let mut p = ok.clone();
        p.drives[0].zeta = -1.0;
        assert!(matches!(poles(&p, 1.0), Err(E::BadDriveDamping { .. })));
        let mut p = ok.clone();
        p.xi = 0.0;
        assert!(matches!(critical_lambda(&p), Err(E::BadXi { .. })));
        let mut p = ok.clone();
        p.drives.clear();
        assert!(matches!(critical_lambda(&p), Err(E::NoDrives)));
        assert!(matches!(poles(&ok, -1.0), Err(E::BadLambda { .. })));
        assert!(matches!(
            poles(&ok, f64::INFINITY),
            Err(E::BadLambda { .. })
        ));
        assert!(matches!(
            poles_with_gain(&ok, 1.0, 0.0),
            Err(E::BadGain { .. })
        ));
        assert!(matches!(
            Timing::from_options(-0.004, None, None),
            Err(E::BadPeriod { .. })
        ));
        assert!(matches!(
            Timing::from_options(f64::NAN, None, None),
            Err(E::BadPeriod { .. })
        ));
        assert!(matches!(
            Timing::from_options(0.0, Some(1), None),
            Err(E::DelayWithoutPeriod { delay: 1 })
        ));
        assert!(matches!(
            Timing::from_options(0.004, Some(-1), None),
            Err(E::BadDelay { .. })
        ));
        assert!(matches!(
            Timing::from_options(0.004, Some(51), None),
            Err(E::BadDelay { .. })
        ));
        assert_eq!(
            Timing::from_options(0.0, Some(0), None),
            Ok(Timing::Continuous)
        );
        assert!(matches!("zoh".parse::<Hold>(), Err(E::UnknownHold { .. })));
        assert_eq!("Position".parse::<Hold>(), Ok(Hold::Position));
        let mut p = LoopParams::discrete(0.036, ZETA, XI, 0.0, 0, Hold::Position);
        assert!(matches!(critical_lambda(&p), Err(E::BadPeriod { .. })));
        p.timing = Timing::Discrete(Sampling {
            period: 0.004,
            delay: 99,
            hold: Hold::Position,
        });
        assert!(matches!(critical_lambda(&p), Err(E::BadDelay { .. })));
        let bad = |r: Requirements| recommend(&ok, &r).unwrap_err();
        let d = Requirements::default();
        assert!(matches!(
            bad(Requirements {
                min_damping: 1.0,
                ..d
            }),
            E::BadMinDamping { .. }
        ));
        assert!(matches!(
            bad(Requirements {
                min_damping: f64::NAN,
                ..d
            }),
            E::BadMinDamping { .. }
        ));
        assert!(matches!(
            bad(Requirements {
                settle_time: Some(-1.0),
                ..d
            }),
            E::BadSettleTime { .. }
        ));
        assert!(matches!(
            bad(Requirements {
                settle_band: 0.0,
                ..d
            }),
            E::BadSettleBand { .. }
        ));
        // A drive less damped than the requirement.
        let p = LoopParams::continuous(0.036, 0.3, XI);
        assert!(matches!(
            recommend(&p, &d),
            Err(E::DampingUnreachable { joint: 0, .. })
        ));
        // Extreme but valid numbers do not panic.
        for (t, h, dl) in [(1e-9, 10.0, 0), (1e3, 1e-6, 3), (1e-6, 1e-9, 50)] {
            let p = LoopParams::discrete(t, 0.5, 0.8, h, dl, Hold::Acceleration);
            let _ = critical_lambda(&p);
            let _ = recommend(&p, &d);
        }
        for s in [
            E::BadTimeConstant { joint: 0, t: -1.0 }.to_string(),
            E::DelayWithoutPeriod { delay: 1 }.to_string(),
        ] {
            assert_eq!(s.lines().count(), 1);
        }
    }
}
