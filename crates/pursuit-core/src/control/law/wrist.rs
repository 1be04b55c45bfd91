//! The wrist-first correction of a redundant position task (a task-priority solve in the null
//! space of the position Jacobian; see [`super::Nullspace::wrist_first`]).

use nalgebra::{Cholesky, SMatrix, SVector};

use super::solve::symmetric_eigen;
use crate::model::MAX_DOF;

/// `s₀` of the wrist-first solve: a wrist motion whose share in the null space `s` (an
/// eigenvalue of `S·N·Sᵀ`, between 0 and 1) falls below `s₀` is needed by the position task (the
/// arm joints near a singularity of their own): its cancellation fades smoothly to nothing as
/// `s → 0` instead of buying ever larger arm motion for it.
pub const WRIST_FIRST_THRESHOLD: f64 = 0.2;

/// The wrist-first correction of a redundant position task (task priority, Nakamura's scheme on
/// the acceleration level). With `N = I − Jᵀ(JJᵀ + μ²I)⁻¹J` the (damped) null-space projector of
/// the position Jacobian `J` (3 × n, `μ` the solve's damping) and `S` the selection of the wrist
/// joints, each part `q̈_c` of the program (drift, task, damping; `z` the posture acceleration,
/// counted in the drift) is corrected by
///
/// ```text
/// Δq̈_c = N·Sᵀ·(S·N·Sᵀ)⁺_s₀·(S·z·[c = drift] − S·q̈_c)
/// ```
///
/// so that the wrist accelerations become the posture's (`S·q̈ = S·z` exactly while every
/// eigenvalue `sᵢ` of `S·N·Sᵀ` is at least `s₀`) through null-space motion only (`J·Δq̈ = 0`
/// while `μ = 0`): the tool's acceleration, and so the tracking, is that of the plain solve.
/// `(·)⁺_s₀` inverts each eigenvalue `sᵢ ≥ s₀` and damps the smaller ones,
/// `sᵢ/(sᵢ² + s₀²(1 − (sᵢ/s₀)²))` (continuous at `s₀`, → 0 with `sᵢ`). The correction is linear
/// in each part, so the joint-limit block, which scales the task part, keeps it consistent. Not
/// applied when `JJᵀ + μ²I` cannot be factorised (an exactly singular, undamped `J`: the plain
/// solve stands).
pub(super) fn wrist_first(
    j: &SMatrix<f64, 6, MAX_DOF>,
    n: usize,
    mu: f64,
    wrist: &[Option<usize>; 3],
    z: &[f64; MAX_DOF],
    parts: [&mut [f64; MAX_DOF]; 3],
) {
    let jp = j.fixed_rows::<3>(0);
    let a = jp * jp.transpose() + SMatrix::<f64, 3, 3>::identity() * (mu * mu);
    let Some(chol) = Cholesky::new(a) else {
        return;
    };
    // N·Sᵀ, the wrist columns of N = I − Jᵀ·(JJᵀ + μ²)⁻¹·J (only these are needed; an unused
    // wrist slot has no column): column k is e_ik − Jᵀ·(JJᵀ + μ²)⁻¹·J_ik.
    let mut ns_t = SMatrix::<f64, MAX_DOF, 3>::zeros();
    for (k, ik) in wrist.iter().enumerate() {
        if let Some(ik) = *ik {
            let x = chol.solve(&jp.column(ik).into_owned());
            ns_t.set_column(k, &-(jp.transpose() * x));
            ns_t[(ik, k)] += 1.0;
        }
    }
    // B = S·N·Sᵀ (an unused wrist slot: an identity row).
    let mut b = SMatrix::<f64, 3, 3>::identity();
    for (k, ik) in wrist.iter().enumerate() {
        let Some(ik) = *ik else { continue };
        for (l, il) in wrist.iter().enumerate() {
            if il.is_some() {
                b[(k, l)] = ns_t[(ik, l)];
            }
        }
    }
    if !b.iter().all(|v| v.is_finite()) {
        return;
    }
    let (values, vectors) = symmetric_eigen::<3>(&b);
    let s0 = WRIST_FIRST_THRESHOLD;
    let mut inv = SMatrix::<f64, 3, 3>::zeros();
    for i in 0..3 {
        let sv = values[i].max(0.0);
        let w = if sv >= s0 {
            1.0 / sv
        } else {
            let r = sv / s0;
            sv / (sv * sv + s0 * s0 * (1.0 - r * r))
        };
        let u = vectors.column(i);
        inv += u * u.transpose() * w;
    }
    let gain = ns_t * inv;
    for (p, part) in parts.into_iter().enumerate() {
        let mut r = SVector::<f64, 3>::zeros();
        for (k, ik) in wrist.iter().enumerate() {
            if let Some(ik) = *ik {
                r[k] = if p == 0 { z[ik] } else { 0.0 } - part[ik];
            }
        }
        let dq = gain * r;
        for c in 0..n {
            part[c] += dq[c];
        }
    }
}
