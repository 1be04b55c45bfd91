//! The sampled loop: exact discretisation of the drive (matrix exponential), the delay line,
//! both hold modes, and the critical λ by bracketing and bisection.

#[allow(unused_imports)]
use super::*;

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
pub(super) fn finite_exp<const N: usize>(
    m: SMatrix<f64, N, N>,
) -> Result<SMatrix<f64, N, N>, StabilityError>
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
pub(super) fn first_crossing(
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
pub(super) fn bisect(
    lo: f64,
    hi: f64,
    bad: &mut impl FnMut(f64) -> Result<bool, StabilityError>,
) -> Result<f64, StabilityError> {
    let (lo, hi) = bracket(lo, hi, bad)?;
    Ok(0.5 * (lo + hi))
}

/// Narrow a bracket with `lo` good and `hi` bad to a relative width of 1e-10 (at most 200
/// halvings); returns the final `(good, bad)` ends.
pub(super) fn bracket(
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
