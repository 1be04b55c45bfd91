//! Poles of either loop, their damping, the critical λ, the gain margin and the analysis.

#[allow(unused_imports)]
use super::*;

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

pub(super) fn damping_of(s: Complex<f64>) -> f64 {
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

pub(super) fn pole_from_z(joint: usize, z: Complex<f64>, h: f64) -> Pole {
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
pub(super) fn joint_poles(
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
pub(super) fn stable_at(
    params: &LoopParams,
    lambda: f64,
    gain: f64,
) -> Result<bool, StabilityError> {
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

pub(super) fn least_damped(poles: &[Pole]) -> Result<Pole, StabilityError> {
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
