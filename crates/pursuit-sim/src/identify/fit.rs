//! The fit: the drive model simulated on the data's grid, Levenberg–Marquardt on T and ζ for
//! each candidate delay.

#[allow(unused_imports)]
use super::*;

/// The continuous-time model: x = (y, ẏ), ÿ = (u − y − 2ζTẏ)/T².
#[derive(Clone, Copy)]
pub(super) struct Drive {
    pub(super) t: f64,
    pub(super) zeta: f64,
}

/// The three simulated columns at the sample times: the forced response (zero initial state)
/// and the free responses from y(0) = 1 and from ẏ(0) = 1.
pub(super) struct Sim {
    pub(super) forced: Vec<f64>,
    pub(super) free_y: Vec<f64>,
    pub(super) free_v: Vec<f64>,
}

/// One step of [`walk`].
pub(super) enum Event {
    /// A segment [s0, s1] on which the delayed command is one piece of its hold, from u(s0) to
    /// u(s1) (deviations from the first command).
    Segment { s0: f64, s1: f64, ua: f64, ub: f64 },
    /// The end of a sample interval: record the state.
    Sample,
}

/// Walk the record: for each sample interval, the segments on which the delayed command is one
/// piece of its hold (constant for `Zoh`, linear for `Linear`), then the sample.
/// Before the record the command is its first value. The breakpoints are the command's sample
/// times shifted by `delay`; one within 1e-9 s of a sample time counts as at it.
pub(super) fn walk(t: &[f64], u: &[f64], delay: f64, hold: Hold, mut visit: impl FnMut(Event)) {
    let n = t.len();
    let u0 = u[0];
    // j: the piece in force — None before t[0] + delay (the first value), else the index of
    // the last command sample at or before s − delay.
    let mut j: Option<usize> = if delay > 1e-9 { None } else { Some(0) };
    let value = |j: Option<usize>, s: f64| -> f64 {
        match j {
            None => 0.0,
            Some(j) => match hold {
                Hold::Zoh => u[j] - u0,
                Hold::Linear if j + 1 < n => {
                    let w = ((s - delay - t[j]) / (t[j + 1] - t[j])).clamp(0.0, 1.0);
                    u[j] + w * (u[j + 1] - u[j]) - u0
                }
                Hold::Linear => u[j] - u0,
            },
        }
    };
    let next = |j: Option<usize>| -> f64 {
        match j {
            None => t[0] + delay,
            Some(j) if j + 1 < n => t[j + 1] + delay,
            Some(_) => f64::INFINITY,
        }
    };
    let advance = |j: Option<usize>| Some(j.map_or(0, |j| j + 1));
    for i in 1..n {
        let (mut s, end) = (t[i - 1], t[i]);
        loop {
            let b = next(j);
            if b < end - 1e-9 {
                if b > s {
                    let (ua, ub) = (value(j, s), value(j, b));
                    visit(Event::Segment {
                        s0: s,
                        s1: b,
                        ua,
                        ub,
                    });
                    s = b;
                }
                j = advance(j);
            } else {
                let (ua, ub) = (value(j, s), value(j, end));
                visit(Event::Segment {
                    s0: s,
                    s1: end,
                    ua,
                    ub,
                });
                if b <= end + 1e-9 {
                    j = advance(j);
                }
                break;
            }
        }
        visit(Event::Sample);
    }
}

/// e^{Ah} of the drive A = [[0, 1], [−ω², −2ζω]] (ω = 1/T), closed form: e^{−ζωh}·(c·I +
/// s·(A + ζωI)) with c, s the cosine/sine (cosh/sinh) of the damped frequency; by series near
/// ζ = 1; the overdamped branch as differences of decaying exponentials (no overflow).
pub(super) fn expm(d: Drive, h: f64) -> [[f64; 2]; 2] {
    let w = 1.0 / d.t;
    let zw = d.zeta * w;
    let m2 = w * w * (d.zeta * d.zeta - 1.0); // μ²: > 0 overdamped, < 0 underdamped
    let x = m2 * h * h;
    let (ec, es) = if x.abs() < 1e-3 {
        // c = Σ x^k/(2k)!, s = h Σ x^k/(2k+1)!
        let c = 1.0 + x / 2.0 * (1.0 + x / 12.0 * (1.0 + x / 30.0));
        let sn = h * (1.0 + x / 6.0 * (1.0 + x / 20.0 * (1.0 + x / 42.0)));
        let e = (-zw * h).exp();
        (e * c, e * sn)
    } else if m2 < 0.0 {
        let wd = (-m2).sqrt();
        let e = (-zw * h).exp();
        (e * (wd * h).cos(), e * (wd * h).sin() / wd)
    } else {
        let mu = m2.sqrt();
        let (p, q) = (((mu - zw) * h).exp(), ((-mu - zw) * h).exp());
        (0.5 * (p + q), 0.5 * (p - q) / mu)
    };
    [[ec + es * zw, es], [-es * w * w, ec - es * zw]]
}

/// Simulate the drive on `t` with the command `u` delayed by `delay` [s], exactly: on each
/// segment the command is a ramp a + b·(s − s0) (b = 0 for `Zoh`), whose particular solution
/// is y = u − 2ζT·b, ẏ = b; the rest decays by e^{Ah}.
pub(super) fn simulate(d: Drive, t: &[f64], u: &[f64], delay: f64, hold: Hold) -> Sim {
    let n = t.len();
    let u0 = u[0];
    let mut sim = Sim {
        forced: Vec::with_capacity(n),
        free_y: Vec::with_capacity(n),
        free_v: Vec::with_capacity(n),
    };
    // forced: (y − u0, ẏ) from rest; free: the columns (y, ẏ) from y(0) = 1 and from ẏ(0) = 1.
    let mut f = [0.0f64; 2];
    let mut g = [[1.0f64, 0.0], [0.0, 1.0]];
    sim.forced.push(u0);
    sim.free_y.push(1.0);
    sim.free_v.push(0.0);
    let two_zt = 2.0 * d.zeta * d.t;
    walk(t, u, delay, hold, |ev| match ev {
        Event::Segment { s0, s1, ua, ub } => {
            let h = s1 - s0;
            let e = expm(d, h);
            let slope = if h > 0.0 { (ub - ua) / h } else { 0.0 };
            let z0 = [f[0] - (ua - two_zt * slope), f[1] - slope];
            f = [
                ub - two_zt * slope + e[0][0] * z0[0] + e[0][1] * z0[1],
                slope + e[1][0] * z0[0] + e[1][1] * z0[1],
            ];
            for c in 0..2 {
                let (y, v) = (g[0][c], g[1][c]);
                g[0][c] = e[0][0] * y + e[0][1] * v;
                g[1][c] = e[1][0] * y + e[1][1] * v;
            }
        }
        Event::Sample => {
            sim.forced.push(u0 + f[0]);
            sim.free_y.push(g[0][0]);
            sim.free_v.push(g[0][1]);
        }
    });
    sim
}

pub(super) fn deriv(d: Drive, x: [f64; 2], u: f64) -> [f64; 2] {
    [x[1], (u - x[0]) / (d.t * d.t) - 2.0 * d.zeta / d.t * x[1]]
}

/// The forced response by RK4 with sub-steps of `frac` / (the fastest pole's rate): an
/// integrator independent of `simulate`'s closed form, for synthetic test data.
pub(super) fn simulate_rk4(
    d: Drive,
    t: &[f64],
    u: &[f64],
    delay: f64,
    hold: Hold,
    frac: f64,
) -> Vec<f64> {
    let u0 = u[0];
    let rate = (1.0 / d.t).max(2.0 * d.zeta / d.t);
    let hmax = frac / rate;
    let mut x = [0.0f64; 2];
    let mut out = Vec::with_capacity(t.len());
    out.push(u0);
    walk(t, u, delay, hold, |ev| match ev {
        Event::Segment { s0, s1, ua, ub } => {
            let len = s1 - s0;
            let m = (len / hmax).ceil().max(1.0) as usize;
            let h = len / m as f64;
            let uf = |s: f64| ua + (ub - ua) * ((s - s0) / len.max(1e-300));
            let at = |x: [f64; 2], k: [f64; 2], c: f64| [x[0] + c * k[0], x[1] + c * k[1]];
            for k in 0..m {
                let a = s0 + k as f64 * h;
                let k1 = deriv(d, x, uf(a));
                let k2 = deriv(d, at(x, k1, 0.5 * h), uf(a + 0.5 * h));
                let k3 = deriv(d, at(x, k2, 0.5 * h), uf(a + 0.5 * h));
                let k4 = deriv(d, at(x, k3, h), uf(a + h));
                for c in 0..2 {
                    x[c] += h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]);
                }
            }
        }
        Event::Sample => out.push(u0 + x[0]),
    });
    out
}

/// The output-error residuals for (T, ζ, delay): the linear parameters (initial position,
/// initial velocity, offset) solved by least squares. Returns (residuals, sum of squares).
pub(super) fn residuals(
    d: Drive,
    t: &[f64],
    u: &[f64],
    q: &[f64],
    delay: f64,
    hold: Hold,
) -> Vec<f64> {
    let sim = simulate(d, t, u, delay, hold);
    // q ≈ forced + a·free_y + b·free_v + c (a: initial deviation, b: initial velocity, c:
    // offset). Normal equations, 3×3.
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for i in 0..t.len() {
        let phi = Vector3::new(sim.free_y[i], sim.free_v[i], 1.0);
        let y = q[i] - sim.forced[i];
        m += phi * phi.transpose();
        r += phi * y;
    }
    // Scale-aware ridge: keeps the solve defined when a column vanishes (a drive so slow its
    // free response never decays looks like the offset).
    let ridge = 1e-12 * m.trace().max(1e-300);
    for c in 0..3 {
        m[(c, c)] += ridge;
    }
    let p = m.lu().solve(&r).unwrap_or_else(Vector3::zeros);
    (0..t.len())
        .map(|i| q[i] - sim.forced[i] - p[0] * sim.free_y[i] - p[1] * sim.free_v[i] - p[2])
        .collect()
}

pub(super) fn ssq(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// The search box (ln T, ln ζ).
pub(super) struct Bounds {
    pub(super) ln_t: (f64, f64),
    pub(super) ln_z: (f64, f64),
}

impl Bounds {
    pub(super) fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0].clamp(self.ln_t.0, self.ln_t.1),
            p[1].clamp(self.ln_z.0, self.ln_z.1),
        ]
    }
}

pub(super) const ZETA_MIN: f64 = 0.05;
pub(super) const ZETA_MAX: f64 = 5.0;

pub(super) fn drive_of(p: [f64; 2]) -> Drive {
    Drive {
        t: p[0].exp(),
        zeta: p[1].exp(),
    }
}

/// Levenberg–Marquardt on (ln T, ln ζ) from `p0`; returns (p, sum of squares).
pub(super) fn lm(
    p0: [f64; 2],
    bounds: &Bounds,
    data: (&[f64], &[f64], &[f64]),
    delay: f64,
    hold: Hold,
    iterations: usize,
) -> ([f64; 2], f64) {
    let (t, u, q) = data;
    let f = |p: [f64; 2]| residuals(drive_of(p), t, u, q, delay, hold);
    let mut p = bounds.clamp(p0);
    let mut r = f(p);
    let mut cost = ssq(&r);
    let mut mu = 1e-3;
    for _ in 0..iterations {
        // Jacobian by forward differences.
        let eps = 1e-5;
        let mut jac = [Vec::new(), Vec::new()];
        for c in 0..2 {
            let mut pe = p;
            pe[c] += eps;
            let re = f(pe);
            jac[c] = re.iter().zip(&r).map(|(a, b)| (a - b) / eps).collect();
        }
        let mut a = [[0.0; 2]; 2];
        let mut g = [0.0; 2];
        for i in 0..r.len() {
            for c in 0..2 {
                g[c] += jac[c][i] * r[i];
                for e in 0..2 {
                    a[c][e] += jac[c][i] * jac[e][i];
                }
            }
        }
        let mut improved = false;
        for _ in 0..12 {
            let a00 = a[0][0] * (1.0 + mu) + 1e-300;
            let a11 = a[1][1] * (1.0 + mu) + 1e-300;
            let det = a00 * a11 - a[0][1] * a[1][0];
            if det.abs() < 1e-300 {
                mu *= 10.0;
                continue;
            }
            let dx = -(a11 * g[0] - a[0][1] * g[1]) / det;
            let dy = -(a00 * g[1] - a[1][0] * g[0]) / det;
            let pn = bounds.clamp([p[0] + dx, p[1] + dy]);
            let rn = f(pn);
            let cn = ssq(&rn);
            if cn < cost {
                let small = (pn[0] - p[0]).abs() < 1e-7 && (pn[1] - p[1]).abs() < 1e-7;
                p = pn;
                r = rn;
                let rel = (cost - cn) / cost.max(1e-300);
                cost = cn;
                mu = (mu * 0.3).max(1e-9);
                improved = true;
                if small || rel < 1e-10 {
                    return (p, cost);
                }
                break;
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, cost)
}

/// The best (ln T, ln ζ) of a coarse grid at zero delay.
pub(super) fn coarse_grid(
    bounds: &Bounds,
    (t, u, q): (&[f64], &[f64], &[f64]),
    hold: Hold,
) -> [f64; 2] {
    let mut best = ([0.0, 0.0], f64::INFINITY);
    let nt = 14;
    for i in 0..nt {
        let lt = bounds.ln_t.0 + (bounds.ln_t.1 - bounds.ln_t.0) * (i as f64 + 0.5) / nt as f64;
        for z in [0.2f64, 0.45, 0.7, 1.0, 1.6] {
            let p = [lt, z.ln()];
            let c = ssq(&residuals(drive_of(p), t, u, q, 0.0, hold));
            if c < best.1 {
                best = (p, c);
            }
        }
    }
    best.0
}

/// The best delay `k·dt` for `k` up to `kmax`, with its fit from `start`: a coarse delay grid
/// (at most ~30 candidates) with continuation, then single steps around the best.
pub(super) fn best_delay(
    start: [f64; 2],
    bounds: &Bounds,
    data: (&[f64], &[f64], &[f64]),
    dt: f64,
    kmax: usize,
    hold: Hold,
) -> (usize, [f64; 2], f64) {
    let stride = kmax.div_ceil(30).max(1);
    let mut p = lm(start, bounds, data, 0.0, hold, 30).0;
    let mut by_k: Vec<(usize, [f64; 2], f64)> = Vec::new();
    let mut k = 0;
    while k <= kmax {
        let (pk, ck) = lm(p, bounds, data, k as f64 * dt, hold, 15);
        by_k.push((k, pk, ck));
        p = pk;
        k += stride;
    }
    let mut top = *by_k
        .iter()
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .expect("at least one delay");
    if stride > 1 {
        let lo = top.0.saturating_sub(stride - 1);
        let hi = (top.0 + stride - 1).min(kmax);
        for k in lo..=hi {
            if k % stride == 0 {
                continue;
            }
            let (pk, ck) = lm(top.1, bounds, data, k as f64 * dt, hold, 15);
            if ck < top.2 {
                top = (k, pk, ck);
            }
        }
    }
    top
}

/// Fit one joint's drive to its command `u` and response `q` on times `t`. Errors are plain
/// messages (the caller names the file and the joint).
pub fn fit_joint(
    name: &str,
    t: &[f64],
    u: &[f64],
    q: &[f64],
    opts: &IdentifyOptions,
) -> Result<JointFit, String> {
    let n = t.len();
    if n < MIN_SAMPLES || u.len() != n || q.len() != n {
        return Err(format!("too few samples: {n} (at least {MIN_SAMPLES})"));
    }
    let duration = t[n - 1] - t[0];
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let dt = steps[steps.len() / 2];
    let range = |v: &[f64]| {
        v.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x))
            - v.iter().fold(f64::INFINITY, |m, &x| m.min(x))
    };
    let scale = 1.0 + u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if range(u) <= 1e-9 * scale {
        return Err("no excitation: the command does not move".into());
    }
    if range(q) <= 1e-9 * scale {
        return Err("no response: the measured position does not move".into());
    }
    let mean = q.iter().sum::<f64>() / n as f64;
    let motion_rms = (q.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64).sqrt();
    let bounds = Bounds {
        ln_t: ((dt / 4.0).ln(), (duration / 3.0).ln()),
        ln_z: (ZETA_MIN.ln(), ZETA_MAX.ln()),
    };
    let data = (t, u, q);
    let best = coarse_grid(&bounds, data, opts.hold);
    let max_delay = opts.max_delay.min(duration / 5.0).max(0.0);
    let kmax = (max_delay / dt).floor() as usize;
    let top = best_delay(best, &bounds, data, dt, kmax, opts.hold);
    // Final polish at the best delay.
    let (pf, cf) = lm(top.1, &bounds, data, top.0 as f64 * dt, opts.hold, 40);
    let (pf, cf) = if cf <= top.2 {
        (pf, cf)
    } else {
        (top.1, top.2)
    };
    let at_edge = |x: f64, (lo, hi): (f64, f64)| (x - lo).abs() < 1e-6 || (hi - x).abs() < 1e-6;
    let d = drive_of(pf);
    if at_edge(pf[0], bounds.ln_t) {
        return Err(format!(
            "uninformative data: T = {:.4} s is at the edge of the search range [{:.4}, {:.4}] s \
             (the response is faster than the sampling or slower than the record)",
            d.t,
            bounds.ln_t.0.exp(),
            bounds.ln_t.1.exp()
        ));
    }
    if at_edge(pf[1], bounds.ln_z) {
        return Err(format!(
            "uninformative data: zeta = {:.3} is at the edge of the search range [{ZETA_MIN}, {ZETA_MAX}]",
            d.zeta
        ));
    }
    Ok(JointFit {
        name: name.to_string(),
        t: d.t,
        zeta: d.zeta,
        delay_s: top.0 as f64 * dt,
        delay_samples: top.0,
        fit_rms: (cf / n as f64).sqrt(),
        motion_rms,
    })
}

/// Identify every joint of a response (in parallel); `file` names it in errors.
pub fn identify(
    resp: &Response,
    file: &str,
    opts: &IdentifyOptions,
) -> Result<Vec<JointFit>, IdentifyError> {
    use rayon::prelude::*;
    (0..resp.names.len())
        .into_par_iter()
        .map(|j| {
            fit_joint(&resp.names[j], &resp.t, &resp.cmd[j], &resp.q[j], opts).map_err(|m| {
                let ((ci, cn), (qi, qn)) = &resp.columns[j];
                err(
                    file,
                    None,
                    Some(format!("joint {} (columns {ci} {cn}, {qi} {qn})", j + 1)),
                    m,
                )
            })
        })
        .collect()
}
