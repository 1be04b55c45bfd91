//! The root locus and the recommended λ bounds.

#[allow(unused_imports)]
use super::*;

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
pub(super) const SCAN: u32 = 400;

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
