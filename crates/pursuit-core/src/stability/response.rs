//! The initial-error response and the settling time.

#[allow(unused_imports)]
use super::*;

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
pub(super) fn response(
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
pub(super) const MAX_SAMPLES: f64 = 2e6;

/// Settling time of one joint: the last time `|e(t)|` of the unit-initial-error response
/// ([`error_response`]) is above `band` (linear interpolation between samples), computed up to
/// `25/σ` (σ: decay rate of the slowest pole). `None` if the loop is unstable, not settled by
/// then (or that horizon exceeds 2·10⁶ controller ticks), or — with `deadline` — still outside the band after `deadline` (early exit).
pub(super) fn joint_settling_time(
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

pub(super) fn check_band(band: f64) -> Result<(), StabilityError> {
    if !(band > 0.0 && band < 1.0) {
        return Err(StabilityError::BadSettleBand { value: band });
    }
    Ok(())
}

/// Largest settling time over the joints, `None` if any does not settle (by `deadline`).
pub(super) fn loop_settling_time(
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
