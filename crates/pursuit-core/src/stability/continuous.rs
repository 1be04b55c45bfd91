//! The continuous-time loop: characteristic polynomial, roots, closed-form λcrit, gain margin.

#[allow(unused_imports)]
use super::*;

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

pub(super) fn eigenvalues(m: DMatrix<f64>) -> Result<Vec<Complex<f64>>, StabilityError> {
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
