//! The law's singularity-robust solve: `(JJᵀ + μ²I)⁻¹` per singular direction (Cholesky on the
//! regular path, a Jacobi eigen-decomposition on the weak one), the singularity slowdown and the
//! reach limit (see the module docs of [`super`]).

use nalgebra::{SMatrix, SVector, Vector6};

use super::chol::{gram, Chol};
use super::{LawError, LawParams};
use crate::kinematics::{bias_acceleration, Data};
use crate::math::smoothstep;
use crate::model::{Model, MAX_DOF};

/// Solve `(JJᵀ + μ²I) [y₀ y₁] = [b₀ b₁]` on the first `m` rows, the damping `μ` chosen per
/// singular direction from its singular value (regular directions undamped). Returns
/// `([y₀ y₁], σ_min, μ at σ_min)`.
pub(crate) fn solve_damped(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    b0: &Vector6<f64>,
    b1: &Vector6<f64>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<(SMatrix<f64, 6, 2>, f64, f64), LawError> {
    let rhs = TaskRhs {
        drift: *b0,
        commanded: *b1,
        pull: *b1,
        damp: Vector6::zeros(),
        error: Vector6::zeros(),
        stiffness: 0.0,
        reach_cap: 1.0,
        attenuate: false,
        cols: MAX_DOF,
        geometry: None,
    };
    let s = if m == 3 {
        solve_rows::<3>(j, &rhs, params, warm)
    } else {
        solve_rows::<6>(j, &rhs, params, warm)
    }?;
    Ok((
        s.y.fixed_columns::<2>(0).into_owned(),
        s.sigma_min,
        s.damping,
    ))
}

/// The right-hand sides of the law's solve: the drift `b₀ = −J̇q̇ − J·z` and the Cartesian
/// demand `b₁ = commanded = pull + damp`, split into the target's pull
/// (`r̈_d + k1·ṙ_d + k2·e`) and the tool-velocity damping (`−k1·ṙ_f`) for the per-direction
/// treatment of weak directions.
#[derive(Debug, Clone, Copy)]
pub(super) struct TaskRhs<'a> {
    pub drift: Vector6<f64>,
    pub commanded: Vector6<f64>,
    pub pull: Vector6<f64>,
    pub damp: Vector6<f64>,
    pub error: Vector6<f64>,
    /// `k2 = λ²`: the stiffness of the out-of-reach (gradient) pull.
    pub stiffness: f64,
    /// An upper bound on `ρ` from outside the solve (the reach of the joints the limits leave
    /// free, [`reach_without`]); 1: none. Below 1 the spectral path is taken.
    pub reach_cap: f64,
    /// Apply the singularity slowdown and the reach limit (the law); false: damped solve only
    /// (the baseline servo).
    pub attenuate: bool,
    /// The columns of `J` in use (the joints; the buffer's others are zero).
    pub cols: usize,
    /// The model and the kinematic pass `J` came from, for the second-order reach of a weak
    /// direction ([`curvatures`]); `None`: first order only.
    pub geometry: Option<(&'a Model, &'a Data)>,
}

/// What [`solve_rows`] returns.
#[derive(Debug, Clone, Copy)]
pub(super) struct Solved {
    /// `(JJᵀ + μ²)⁻¹` applied per direction to the drift, the demand and its damping share
    /// (columns 0..3), and column 3: the out-of-reach pull `(JJᵀ + μ_g²)⁻¹·k2·ẽ`,
    /// `μ_g = σ_r/2` (zero while every direction is within reach), `ẽ` the error with its
    /// position part shortened to `E₀` and its orientation part `θ·n` taken as
    /// `min(sin θ, E₀)·n` (a fixed potential: its gradient brings the arm to rest at the
    /// nearest boundary point).
    pub y: SMatrix<f64, 6, 4>,
    /// Smallest singular value (estimate on the regular path).
    pub sigma_min: f64,
    /// μ at σ_min.
    pub damping: f64,
    /// `ρ ∈ [0, 1]`: how far the error is within reach (1: every direction; see `solve_rows`).
    pub reach: f64,
}

/// Solve with the law's rhs on `m` rows (see [`solve_rows`]).
pub(super) fn solve_task(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    rhs: &TaskRhs<'_>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<Solved, LawError> {
    if m == 3 {
        solve_rows::<3>(j, rhs, params, warm)
    } else {
        solve_rows::<6>(j, rhs, params, warm)
    }
}

/// The σ_min estimate may lie a little above the true value (a Rayleigh quotient): the regular
/// (Cholesky) path is taken only this far above σ₀.
const FAST_PATH_MARGIN: f64 = 1.05;

/// `JJᵀ = U·diag(σᵢ²)·Uᵀ`; the solve is the spectral function
/// `y = U·diag(wᵢ)·Uᵀ·b` with, per singular direction `uᵢ`:
/// - damping `μᵢ² = μ²_max·(1 − (σᵢ/σ₀)²)` below `σ₀` (0 above): `wᵢ = 1/(σᵢ² + μᵢ²)`;
/// - the Cartesian demand along `uᵢ` faded by `(σᵢ/σ₀)²` below `σ₀` (singularity slowdown in
///   that direction only; the regular directions keep the full demand);
/// - the reach limit: the target's pull along `uᵢ` (error, target velocity and acceleration)
///   is scaled by `βᵢ = min(1, Rᵢ/|uᵢᵀe|)`, `Rᵢ = σᵢ·δ·min(1, σᵢ/σ_r)²` with `δ = reach_angle`,
///   `σ_r = reach_sigma`: an error that would take more joint motion along that direction than
///   the linearised law can plan counts as out of reach there, so the demand stays bounded
///   however far the target is (the arm comes to rest at the boundary); and once any direction
///   is out of reach the whole pull is shortened towards `reach_error` (direction kept);
/// - how far the error is within reach, `ρ = minᵢ (1 − pᵢ·(1 − βᵢ))`, `pᵢ` the direction's
///   positional weight ([`positional_weight`]; an orientation axis lost at a wrist singularity
///   does not count): returned with the out-of-reach pull `(JJᵀ + μ_g²)⁻¹·k2·ẽ` (see
///   [`Solved`]), towards which the law blends by `1 − ρ`.
///
/// Away from singularities and with reachable errors all `wᵢ = 1/σᵢ²`, `βᵢ = 1`: exactly
/// `(JJᵀ)⁻¹`, solved by Cholesky (the eigen-decomposition only runs on the weak path).
fn solve_rows<const M: usize>(
    j: &SMatrix<f64, 6, MAX_DOF>,
    rhs: &TaskRhs<'_>,
    params: &LawParams,
    warm: &mut Option<Vector6<f64>>,
) -> Result<Solved, LawError> {
    // (the common column counts as constants: the loops unroll)
    let a = match rhs.cols {
        3 => gram::<M>(j, 3),
        6 => gram::<M>(j, 6),
        _ => gram::<M>(j, MAX_DOF),
    };
    if !gram_is_finite(&a) {
        return Err(LawError::Singular);
    }
    let widen2 = |y: SMatrix<f64, M, 4>| {
        let mut o = SMatrix::<f64, 6, 4>::zeros();
        o.fixed_rows_mut::<M>(0).copy_from(&y);
        o
    };
    let s0 = params.sigma_threshold;
    // σ_min² = smallest eigenvalue of JJᵀ by inverse iteration, warm-started from the last call
    // (one step when warm, four from scratch). An exactly singular JJᵀ (no Cholesky factor)
    // takes the spectral path.
    if let Some(chol) = Chol::new(&a) {
        let (mut x, iterations) = match warm {
            Some(w) if w.iter().all(|v| v.is_finite()) && w.fixed_rows::<M>(0).norm() > 1e-6 => {
                (SVector::<f64, M>::from_fn(|r, _| w[r]), 1)
            }
            _ => (SVector::<f64, M>::from_element(1.0), 4),
        };
        x.normalize_mut();
        let eig = smallest_eigenvalue(&chol, &mut x, iterations);
        let mut w = Vector6::zeros();
        w.fixed_rows_mut::<M>(0).copy_from(&x);
        *warm = Some(w);
        let sigma_est = eig.max(0.0).sqrt();
        let regular = !(s0 > 0.0 && sigma_est < s0 * FAST_PATH_MARGIN) && rhs.reach_cap >= 1.0;
        // Every direction within reach (βᵢ = 1 ⟺ |uᵢᵀe|/σᵢ ≤ δ·min(1, σᵢ/σ_r)²) if the whole
        // joint motion the error asks for, eᵀ(JJᵀ)⁻¹e = Σ (uᵢᵀe/σᵢ)², is within the bound of
        // the weakest direction (σ_est, an upper estimate of σ_min, taken with the margin).
        if regular {
            // The reach test's `(JJᵀ)⁻¹e`, then the three right-hand sides, each one solve on
            // the factor (the same arithmetic as nalgebra's 4-column solve, column by column).
            let rows = |v: &Vector6<f64>| SVector::<f64, M>::from_fn(|r, _| v[r]);
            let error = rows(&rhs.error);
            let reachable = !rhs.attenuate || {
                let dq2 = error.dot(&chol.solve(&error));
                within_reach_bound(dq2, sigma_est, params)
            };
            if reachable {
                let mut o = SMatrix::<f64, 6, 4>::zeros();
                for (c, v) in [&rhs.drift, &rhs.commanded, &rhs.damp]
                    .into_iter()
                    .enumerate()
                {
                    let y = chol.solve(&rows(v));
                    o.fixed_view_mut::<M, 1>(0, c).copy_from(&y);
                }
                return Ok(Solved {
                    y: o,
                    sigma_min: sigma_est,
                    damping: 0.0,
                    reach: 1.0,
                });
            }
        }
    }
    // Spectral path.
    let (values, vectors) = symmetric_eigen::<M>(&a);
    let sigma_of = |i: usize| values[i].max(0.0).sqrt();
    let curv = match rhs.geometry {
        Some((model, data)) if rhs.attenuate => curvatures::<M>(
            j, rhs.cols, &values, &vectors, &rhs.error, params, model, data,
        ),
        _ => SVector::zeros(),
    };
    // Out of reach: ρ = minᵢ (1 − pᵢ·(1 − βᵢ)) < 1 (each direction by its positional weight pᵢ).
    // The position rows of the pull are then scaled by g so that
    // the position error they regulate has length max(ρ·|e_p|, E₀) (at most |e_p|): the
    // direction towards the target is kept (the regular directions still bring the tool to the
    // boundary point nearest the target) while the stiffness that a far target's error adds
    // through the curvature of the workspace stays that of an error of E₀. (The orientation
    // rows are bounded by π and keep their pull, so the trade between position and
    // orientation at the boundary does not drift as the target goes further.)
    let ep_norm = rhs.error.fixed_rows::<3>(0).norm();
    let mut reach = 1.0;
    let g = if rhs.attenuate && ep_norm > 0.0 {
        // directions count by their positional weight: an orientation axis lost (a wrist
        // singularity) must not weaken the pull of a reachable position
        let rho = reach_of::<M>(&values, &vectors, &curv, &rhs.error, params);
        reach = rho.min(rhs.reach_cap);
        (rho.max(params.reach_error / ep_norm)).min(1.0)
    } else {
        1.0
    };
    let (mut pull, mut error) = (rhs.pull, rhs.error);
    for r in 0..3 {
        pull[r] *= g;
        error[r] *= g;
    }
    let mut y = SMatrix::<f64, M, 4>::zeros();
    // the out-of-reach pull: k2·ẽ, ẽ = the error with its position part shortened to E₀
    let mut shortened = rhs.error;
    if ep_norm > params.reach_error {
        for r in 0..3 {
            shortened[r] *= params.reach_error / ep_norm;
        }
    }
    if M == 6 {
        // the orientation potential 1 − cos θ (gradient sin θ along the axis: smooth through
        // θ = π, where the rotation vector's direction flips), its gradient capped at E₀ as the
        // position's is: a far-off orientation (a wrist joint held at its limit, an axis lost)
        // must not pull the arm joints around at up to 1/E₀ times the position's pull
        let theta = rhs.error.fixed_rows::<3>(3).norm();
        if theta > 1e-9 {
            let grad = theta.sin().min(params.reach_error);
            for r in 3..6 {
                shortened[r] *= grad / theta;
            }
        }
    }
    let mu_g = 0.5 * params.reach_sigma;
    let mu_g2 = mu_g * mu_g;
    // near the target (|e_p| ≤ E₀, none from 2E₀): the descent's damping matched per direction
    let near = if params.reach_error > 0.0 {
        smoothstep(2.0 - ep_norm / params.reach_error)
    } else {
        0.0
    };
    let mut sigma_min = f64::INFINITY;
    let mut mu_at_min = 0.0;
    let mut min_col = 0;
    let error_norm = error.fixed_rows::<M>(0).norm().max(1e-300);
    for i in 0..M {
        let u = vectors.column(i);
        let lam = values[i].max(0.0);
        let sigma = sigma_of(i);
        let weak = s0 > 0.0 && sigma < s0;
        let mu2 = if weak {
            let r = sigma / s0;
            params.max_damping * params.max_damping * (1.0 - r * r)
        } else {
            0.0
        };
        let den = lam + mu2;
        // exactly singular and undamped (σ₀ = 0): the direction is dropped (pseudo-inverse)
        let w = if den > 1e-300 { 1.0 / den } else { 0.0 };
        let mut cd = u.dot(&rhs.drift.fixed_rows::<M>(0));
        let mut damp_part = 0.0;
        let mut curved = None;
        let task = if rhs.attenuate {
            let slow = if params.singularity_slowdown && weak {
                (sigma / s0).powi(2)
            } else {
                1.0
            };
            // the error along uᵢ, its share of the whole, and the second-order reach there
            let c = u.dot(&error.fixed_rows::<M>(0));
            let share = c.abs() / error_norm;
            let (reach2, local) = curvature_reach(c, share, curv[i]);
            let beta = beta_of(c, first_order_reach(sigma, params).max(reach2));
            // A direction out of reach is given up: its curvature compensation (−J̇q̇, which
            // near the boundary asks 1/σ of joint acceleration to keep the tool on a line it
            // cannot hold) goes with its pull; the tool-velocity damping stays.
            cd *= beta;
            let cp = u.dot(&pull.fixed_rows::<M>(0));
            let cv = u.dot(&rhs.damp.fixed_rows::<M>(0));
            damp_part = cv;
            if weak {
                curved = curved_pull(sigma, c, local, curv[i], s0, rhs.stiffness, cv);
            }
            slow * beta * cp + cv
        } else {
            u.dot(&rhs.commanded.fixed_rows::<M>(0))
        };
        let grad = if reach < 1.0 {
            let pull = rhs.stiffness * u.dot(&shortened.fixed_rows::<M>(0)) / (lam + mu_g2);
            if near > 0.0 {
                pull - near
                    * descent_damping_relief(sigma, curv[i], mu_g2, params)
                    * u.dot(&rhs.damp.fixed_rows::<M>(0))
                    / lam.max(f64::MIN_POSITIVE)
            } else {
                pull
            }
        } else {
            0.0
        };
        // along vᵢ the output is σᵢ times these coefficients (`Jᵀuᵢ = σᵢ·vᵢ`)
        let (mut k_drift, mut k_task, mut k_damp) = (w * cd, w * task, w * damp_part);
        if let Some(cp) = curved {
            let keep = 1.0 - cp.mix;
            k_drift *= keep;
            k_task = keep * k_task + cp.mix * cp.task / sigma;
            k_damp = keep * k_damp + cp.mix * cp.damp / sigma;
        }
        for r in 0..M {
            y[(r, 0)] += u[r] * k_drift;
            y[(r, 1)] += u[r] * k_task;
            y[(r, 2)] += u[r] * k_damp;
            y[(r, 3)] += u[r] * grad;
        }
        if sigma < sigma_min {
            sigma_min = sigma;
            mu_at_min = mu2.sqrt();
            min_col = i;
        }
    }
    let mut wv = Vector6::zeros();
    wv.fixed_rows_mut::<M>(0)
        .copy_from(&vectors.column(min_col));
    *warm = Some(wv);
    if !y.iter().all(|v| v.is_finite()) {
        return Err(LawError::Singular);
    }
    Ok(Solved {
        y: widen2(y),
        sigma_min,
        damping: mu_at_min,
        reach,
    })
}

/// Whether every entry of `JJᵀ` is finite, from its diagonal where that is conclusive: a
/// non-finite entry of `J` makes a diagonal entry non-finite (`Σ J²`), and with a finite `J` an
/// off-diagonal entry is bounded by the diagonal's (`|Σ J_r J_c| ≤ (a_rr + a_cc)/2` term by term,
/// at most seven terms), so it cannot overflow while every diagonal entry is below 10³⁰⁰. Otherwise
/// every entry is checked.
#[inline(always)]
fn gram_is_finite<const M: usize>(a: &SMatrix<f64, M, M>) -> bool {
    (0..M).all(|i| a[(i, i)] < 1e300) || a.as_slice().iter().all(|v| v.is_finite())
}

/// How much of the out-of-reach descent's joint damping `−k1·q̇` along `vᵢ` is given back near
/// the target, subtracted as `relief·(uᵢᵀ·damp)/σᵢ²` from the descent's coefficient along `uᵢ`
/// (the damping share `damp = −k1·ṙ_f`, and
/// `Jᵀuᵢ·(uᵢᵀ·damp)/σᵢ² = −k1·vᵢ(vᵢᵀq̇)`): `1 − keep`, with `keep` the damping that makes the
/// direction critically damped, `2·√Kᵢ/k1 = √sᵢ/ξ`, `sᵢ = (σᵢ² + |hᵢ|·E₀)/(σᵢ² + μ_g²)` (the
/// descent's stiffness along `vᵢ` over `k2`: its pull `k2·σᵢ·cᵢ/(σᵢ² + μ_g²)` with
/// `dcᵢ/dδ = σᵢ`, plus the curvature `hᵢ` at the error's length E₀; `hᵢ` as [`curvatures`]
/// gives it, 0 for a regular direction within its first-order reach), kept within
/// [[`DESCENT_DAMPING_FLOOR`], 1]. A weak direction of a target within reach but beyond the
/// linear reach there (a goal near a stretched elbow) is then no longer overdamped by the
/// full `k1` into a creep of time constant `k1/Kᵢ`. Faded out over the three decades below
/// [`CURVATURE_MIN_SIGMA`] (at `σᵢ = 0` the direction is undefined; there the whole damping
/// stays).
fn descent_damping_relief(sigma: f64, h: f64, mu_g2: f64, params: &LawParams) -> f64 {
    let lam = sigma * sigma;
    let resolved = fade_in(sigma * CURVATURE_FADE / CURVATURE_MIN_SIGMA);
    if resolved <= 0.0 {
        return 0.0;
    }
    let stiffness = (lam + h.abs() * params.reach_error) / (lam + mu_g2);
    let keep = (stiffness.sqrt() / params.xi).clamp(DESCENT_DAMPING_FLOOR, 1.0);
    (1.0 - keep) * resolved
}

/// The least share of `k1` the descent's damping keeps along any direction near the target
/// ([`descent_damping_relief`]): a quarter, some damping where the stiffness estimate misses a
/// direction's (on the 10 000 campaign runs a tenth gives the same counts).
pub(super) const DESCENT_DAMPING_FLOOR: f64 = 0.25;

/// `ρ = minᵢ (1 − pᵢ·(1 − βᵢ))` over the eigen-decomposition `(values, vectors)` of `JJᵀ`
/// (see [`solve_rows`]).
fn reach_of<const M: usize>(
    values: &SVector<f64, M>,
    vectors: &SMatrix<f64, M, M>,
    curv: &SVector<f64, M>,
    error: &Vector6<f64>,
    params: &LawParams,
) -> f64 {
    let e = error.fixed_rows::<M>(0);
    let sigma = values.map(|v| v.max(0.0).sqrt());
    let proj = SVector::<f64, M>::from_fn(|i, _| vectors.column(i).dot(&e));
    let e_norm = e.norm().max(1e-300);
    (0..M).fold(1.0f64, |r, i| {
        // The error's component along direction i, taken over the directions whose σ is
        // (nearly) the same: within a (nearly) degenerate eigenspace — two joints held out of
        // a 6-D task, a double singularity — the eigenvectors are any basis of it and turn
        // from tick to tick, so their one-by-one positional shares (and ρ with them) would
        // jump; the error's projection onto the space does not. Apart, the direction alone.
        let u = vectors.column(i);
        let mut v = SVector::<f64, M>::zeros();
        let mut alone = true;
        for k in (0..M).filter(|k| *k != i) {
            let tau = CLUSTER_WIDTH * (params.reach_sigma + sigma[i].max(sigma[k]));
            let x = (sigma[i] - sigma[k]) / tau;
            if x.abs() < 1.0 {
                let w = (1.0 - x * x).powi(2);
                v += vectors.column(k) * (w * proj[k]);
                alone = false;
            }
        }
        // (the second-order reach only for a direction alone: a degenerate space's basis is
        // arbitrary, and so would be its vectors' curvatures)
        let (ce, p, h) = if alone {
            (proj[i], u.fixed_rows::<3>(0).norm_squared(), curv[i])
        } else {
            v += u * proj[i];
            let ce = v.norm();
            (ce, v.fixed_rows::<3>(0).norm_squared() / (ce * ce), 0.0)
        };
        let beta = reach_ratio_curved(sigma[i], ce, ce.abs() / e_norm, h, params);
        if beta >= 1.0 {
            return r;
        }
        r.min(1.0 - positional_weight(p) * (1.0 - beta))
    })
}

/// Relative width in σ within which [`reach_of`] treats two directions as one eigenspace
/// (weight `(1 − x²)²`, `x = Δσ / (w·(σ_r + σ))`; 0 beyond).
const CLUSTER_WIDTH: f64 = 0.02;

/// `βᵢ = min(1, Rᵢ/|cᵢ|)` of a direction with singular value `σ`, signed error component `cᵢ`
/// (`share` = `|cᵢ|/|e|`) and curvature `hᵢ` ([`curvatures`]): `Rᵢ = σ·δ·min(1, σ/σ_r)²` (see
/// [`solve_rows`]), or the second-order reach [`curvature_reach`] where that is larger.
/// `β` is continuous in `cᵢ` (1 on an interval around 0) and in `hᵢ`.
fn reach_ratio_curved(sigma: f64, c: f64, share: f64, h: f64, params: &LawParams) -> f64 {
    beta_of(
        c,
        first_order_reach(sigma, params).max(curvature_reach(c, share, h).0),
    )
}

/// `Rᵢ = σ·δ·min(1, σ/σ_r)²`, the first-order reach of a direction with singular value `σ`.
fn first_order_reach(sigma: f64, params: &LawParams) -> f64 {
    sigma * params.reach_angle * (sigma / params.reach_sigma).min(1.0).powi(2)
}

/// `β = min(1, reach/|c|)`.
fn beta_of(c: f64, reach: f64) -> f64 {
    let ce = c.abs();
    if ce > reach {
        reach / ce
    } else {
        1.0
    }
}

/// The reach a weak direction's curvature gives an error component `c` (`share` = `|c|/|e|`)
/// and its weight: `(local·½|h|·δ₂², local)`, where `½|h|·δ₂²` is the displacement the
/// second-order term alone gives over [`CURVATURE_ANGLE`] of joint motion, on the side the
/// curvature bends the tool towards (`c·h > 0`; 0 on the other), and `local ∈ [0, 1]` counts
/// it only near the target: 1 while `|c|` is within that displacement and the error lies
/// along the direction (`share ≥ 0.9`), 0 from twice that displacement or `share ≤ 0.5`
/// (smoothsteps between). Far from the target the side to bend towards is not this
/// direction's to decide — at a stretched elbow both bends shorten the arm alike, and the
/// other directions' motion chooses the branch — so there the first-order reach stands.
fn curvature_reach(c: f64, share: f64, h: f64) -> (f64, f64) {
    if c * h <= 0.0 {
        return (0.0, 0.0);
    }
    let reach = 0.5 * h.abs() * CURVATURE_ANGLE * CURVATURE_ANGLE;
    let local = smoothstep(2.0 - c.abs() / reach) * smoothstep((share - 0.5) / 0.4);
    (local * reach, local)
}

/// `δ₂` `[rad]`: the joint motion along a weak direction over which its second-order term is
/// trusted for the reach (half a radian: a stretched elbow's radius follows its quadratic to
/// 0.5 % there).
const CURVATURE_ANGLE: f64 = 0.5;

/// The second-order pull of a weak direction towards the side its curvature reaches
/// ([`curved_pull`]): the joint acceleration along `vᵢ` and its damping share `[rad/s²]`, and
/// how much of the direction's output it takes.
#[derive(Debug, Clone, Copy)]
struct CurvedPull {
    task: f64,
    damp: f64,
    mix: f64,
}

/// Where the curvature dominates a weak direction (`2hᵢcᵢ ≫ σᵢ²`: near a stretched elbow, the
/// error on the side the elbow's bending reaches), the first-order law cannot move the arm:
/// its pull along `vᵢ` is `~σᵢ·cᵢ/μ²`, with the singularity slowdown `~σᵢ³`, and the joint
/// stalls a few millimetres from a reachable target. There the direction's output is a
/// joint-space PD towards the quadratic model's solution: `q̈ᵥ = k2·δ* − k1·q̇ᵥ`, with
/// `σᵢ·δ* + ½·hᵢ·δ*² = cᵢ`, `δ* = 2cᵢ/(σᵢ + √(σᵢ² + 2hᵢcᵢ))` (bounded by `√(2cᵢ/hᵢ)` however
/// small `σᵢ`), and `−k1·q̇ᵥ = (uᵢᵀ·damp)/σᵢ`. It takes `mix = ω·κ·f·local` of the direction
/// (`local` from [`curvature_reach`], given: near the target, the error along this direction):
/// `ω = 1 − (σᵢ/σ₀)²` (0 at σ₀: the regular law), `κ` a smoothstep of `2hᵢcᵢ/σᵢ²` from 1 to 4
/// (0 where the first order dominates or `cᵢ·hᵢ ≤ 0`: the law as before), `f` the fade in `σᵢ`
/// ([`CURVATURE_FADE`]). Continuous in `σᵢ`, `cᵢ` and `hᵢ`.
fn curved_pull(
    sigma: f64,
    c: f64,
    local: f64,
    h: f64,
    s0: f64,
    k2: f64,
    cv: f64,
) -> Option<CurvedPull> {
    let hc = h * c;
    if hc <= 0.0 || sigma < CURVATURE_MIN_SIGMA || sigma >= s0 {
        return None;
    }
    let ratio = 2.0 * hc / (sigma * sigma);
    let kappa = smoothstep((ratio - 1.0) / 3.0);
    let fade = fade_in(sigma / CURVATURE_MIN_SIGMA);
    let r = sigma / s0;
    let mix = (1.0 - r * r) * kappa * fade * local;
    if mix <= 0.0 {
        return None;
    }
    let delta = 2.0 * c / (sigma + (sigma * sigma + 2.0 * hc).sqrt());
    let damp = cv / sigma;
    Some(CurvedPull {
        task: k2 * delta + damp,
        damp,
        mix,
    })
}

/// The second-order pull fades in with `σᵢ` from [`CURVATURE_MIN_SIGMA`] to this many times it
/// (a smoothstep in `ln σᵢ`): its limit at `σ → 0` is not 0 (`λ²·√(2c/h)`), but its direction
/// `vᵢ` is undefined there, so it must fade; over three decades, a tick's motion through a
/// stretched elbow sees it rise over several ticks rather than one.
const CURVATURE_FADE: f64 = 1e3;

/// A smoothstep in `ln x` from 0 at `x = 1` to 1 at `x = CURVATURE_FADE` (three decades): how
/// a term that needs a resolved direction `vᵢ` fades in with `σᵢ`, `x` being `σᵢ` over where it
/// starts.
fn fade_in(x: f64) -> f64 {
    smoothstep(x.ln() / CURVATURE_FADE.ln())
}

/// The smallest singular value whose direction's curvature is computed: below it the right
/// singular vector `Jᵀuᵢ/σᵢ` is not resolved and the first-order reach stands.
const CURVATURE_MIN_SIGMA: f64 = 1e-6;

/// The curvature of each direction below σ₀ or whose error component is beyond its first-order
/// reach:
/// `hᵢ = uᵢᵀ·J̇(q, vᵢ)·vᵢ`, `vᵢ = Jᵀuᵢ/σᵢ` (unit), the second-order term of the tool's motion
/// along the joint-space line `q + δ·vᵢ`, `uᵢᵀΔx = σᵢ·δ + ½·hᵢ·δ² + …` (0 for the others).
/// Near a workspace boundary (a stretched elbow) the boundary's inner side is reachable by the
/// curvature although `σᵢ ≈ 0`; the outer one is not: the sign of `hᵢ` tells them apart.
#[allow(clippy::too_many_arguments)]
fn curvatures<const M: usize>(
    j: &SMatrix<f64, 6, MAX_DOF>,
    cols: usize,
    values: &SVector<f64, M>,
    vectors: &SMatrix<f64, M, M>,
    error: &Vector6<f64>,
    params: &LawParams,
    model: &Model,
    data: &Data,
) -> SVector<f64, M> {
    let n = cols.min(MAX_DOF).min(model.nq());
    let mut h = SVector::<f64, M>::zeros();
    for i in 0..M {
        let sigma = values[i].max(0.0).sqrt();
        let u = vectors.column(i);
        let c = u.dot(&error.fixed_rows::<M>(0));
        let weak = sigma < params.sigma_threshold;
        if sigma < CURVATURE_MIN_SIGMA
            || (!weak && beta_of(c, first_order_reach(sigma, params)) >= 1.0)
        {
            continue;
        }
        let mut v = [0.0; MAX_DOF];
        for (col, vc) in v.iter_mut().enumerate().take(n) {
            *vc = (0..M).map(|r| j[(r, col)] * u[r]).sum::<f64>() / sigma;
        }
        let a = bias_acceleration(model, data, &v[..n]);
        let hi = (0..M).map(|r| u[r] * a[r]).sum::<f64>();
        if hi.is_finite() {
            h[i] = hi;
        }
    }
    h
}

/// Smallest eigenvalue of `A = LLᵀ` by `iterations` steps of inverse iteration from the unit
/// vector `x` (left at the last iterate): the Rayleigh quotient `yᵀAy/yᵀy = yᵀx/yᵀy` of the
/// last step; 0 when a step is not finite.
fn smallest_eigenvalue<const M: usize>(
    chol: &Chol<M>,
    x: &mut SVector<f64, M>,
    iterations: usize,
) -> f64 {
    let mut eig = f64::INFINITY;
    for _ in 0..iterations {
        let y = chol.solve(x);
        let norm = y.norm();
        if !norm.is_finite() || norm <= 0.0 {
            return 0.0;
        }
        eig = x.dot(&y) / y.dot(&y);
        *x = y / norm;
    }
    eig
}

/// Whether the whole joint motion an error asks for, `dq2 = eᵀ(JJᵀ)⁻¹e`, is within the reach
/// bound of the weakest direction (`σ_est` an upper estimate of σ_min, taken with the margin):
/// then every direction is within reach (`βᵢ = 1`).
fn within_reach_bound(dq2: f64, sigma_est: f64, params: &LawParams) -> bool {
    let bound = params.reach_angle
        * (sigma_est / (params.reach_sigma * FAST_PATH_MARGIN))
            .min(1.0)
            .powi(2);
    dq2.is_finite() && dq2 <= bound * bound
}

/// `ρ` of the error for the joints the limits leave free: each column `i` of `J` weighted by
/// `1 − held[i]` (`held` ∈ [0, 1], how far the joint is held at a position limit against the
/// law's demand). 1 when no joint is held.
pub(super) fn reach_without(
    j: &SMatrix<f64, 6, MAX_DOF>,
    m: usize,
    held: &[f64; MAX_DOF],
    error: &Vector6<f64>,
    params: &LawParams,
) -> f64 {
    if held.iter().all(|h| *h <= 1e-3) {
        return 1.0;
    }
    let mut jh = *j;
    for (c, h) in held.iter().enumerate() {
        let w = 1.0 - h.clamp(0.0, 1.0);
        for r in 0..6 {
            jh[(r, c)] *= w;
        }
    }
    if m == 3 {
        reach_of_rows::<3>(&jh, error, params)
    } else {
        reach_of_rows::<6>(&jh, error, params)
    }
}

/// `ρ` for the first `M` rows of `j`: 1 at once when the whole joint motion the error asks for,
/// `eᵀ(JJᵀ)⁻¹e`, is within the bound of the weakest direction (σ_min estimated by inverse
/// iteration on the Cholesky factor, as on the law's regular path); otherwise from the
/// eigen-decomposition.
fn reach_of_rows<const M: usize>(
    j: &SMatrix<f64, 6, MAX_DOF>,
    error: &Vector6<f64>,
    params: &LawParams,
) -> f64 {
    let a = gram::<M>(j, MAX_DOF);
    if let Some(chol) = Chol::new(&a) {
        let mut x = SVector::<f64, M>::from_element(1.0).normalize();
        let sigma = smallest_eigenvalue(&chol, &mut x, 4).max(0.0).sqrt();
        let e = SVector::<f64, M>::from_fn(|r, _| error[r]);
        if within_reach_bound(e.dot(&chol.solve(&e)), sigma, params) {
            return 1.0;
        }
    }
    let (values, vectors) = symmetric_eigen::<M>(&a);
    reach_of::<M>(&values, &vectors, &SVector::zeros(), error, params)
}

/// How much a singular direction whose position rows carry `p = |u_pos|²` of its length counts
/// as positional for the reach limit: 0 up to `p = 0.3`, 1 from `p = 0.7`, a smoothstep between
/// (a hard threshold toggles the whole pull when a mixed direction's share crosses it).
fn positional_weight(p: f64) -> f64 {
    smoothstep((p - 0.3) / 0.4)
}

/// Eigen-decomposition of a symmetric `M × M` matrix by cyclic Jacobi rotations (stack only,
/// deterministic): eigenvalues and the orthonormal eigenvectors as columns.
pub(super) fn symmetric_eigen<const M: usize>(
    a: &SMatrix<f64, M, M>,
) -> (SVector<f64, M>, SMatrix<f64, M, M>) {
    let mut a = *a;
    let mut v = SMatrix::<f64, M, M>::identity();
    let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if scale > 0.0 {
        for _sweep in 0..50 {
            let mut off = 0.0;
            for p in 0..M {
                for q in (p + 1)..M {
                    off += a[(p, q)] * a[(p, q)];
                }
            }
            if off.sqrt() <= 1e-18 * scale {
                break;
            }
            for p in 0..M {
                for q in p + 1..M {
                    let apq = a[(p, q)];
                    if apq.abs() <= 1e-300 {
                        continue;
                    }
                    let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                    let c = 1.0 / (t * t + 1.0).sqrt();
                    let s = t * c;
                    for k in 0..M {
                        let (akp, akq) = (a[(k, p)], a[(k, q)]);
                        a[(k, p)] = c * akp - s * akq;
                        a[(k, q)] = s * akp + c * akq;
                    }
                    for k in 0..M {
                        let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                        a[(p, k)] = c * apk - s * aqk;
                        a[(q, k)] = s * apk + c * aqk;
                    }
                    for k in 0..M {
                        let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                        v[(k, p)] = c * vkp - s * vkq;
                        v[(k, q)] = s * vkp + c * vkq;
                    }
                }
            }
        }
    }
    (SVector::<f64, M>::from_fn(|i, _| a[(i, i)]), v)
}
