//! Small SE(3)/SO(3) helpers shared by the kinematics and the controller.
//!
//! Conventions: a pose `a_from_b` maps coordinates in frame `b` to frame `a`; roll-pitch-yaw are
//! fixed axes X-Y-Z as in URDF (`R = Rz(yaw)·Ry(pitch)·Rx(roll)`).

use nalgebra::{IsometryMatrix3, Matrix3, Rotation3, Translation3, Vector3};

/// Rigid transform with a rotation matrix (the representation every algorithm here uses).
pub type Iso = IsometryMatrix3<f64>;

/// Pose from a translation `[m]` and URDF roll-pitch-yaw `[rad]`.
pub fn iso_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Iso {
    Iso::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// `(sin x, cos x)` for the kinematic hot loop: Cody–Waite reduction by π/2 and the fdlibm/musl
/// minimax kernels (< 1 ulp on [−π/4, π/4]); about twice as fast as libm's `sincos` here.
/// Falls back to the standard library for |x| > 1e5 and non-finite x. Hand-written because
/// the kinematic pass takes one `(sin, cos)` per joint per call and libm has no inlinable
/// `sincos`; the kernels are fdlibm's, checked against the standard library in the tests.
#[inline]
#[allow(clippy::excessive_precision)] // fdlibm's constants, verbatim
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() > 1e5 {
        return x.sin_cos();
    }
    use std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = 1.57079632673412561417e+00; // first 33 bits of π/2
    const PIO2_1T: f64 = 6.07710050650619224932e-11; // π/2 − PIO2_1
    const PIO2_2: f64 = 6.07710050630396597660e-11; // next 33 bits
    const PIO2_2T: f64 = 2.02226624879595063154e-21;
    // round to nearest without a libm call: adding 1.5·2⁵² forces the rounding
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let n = (x * FRAC_2_PI + SHIFTER) - SHIFTER;
    // three-part reduction: exact products for |n| < 2^20
    let r = (x - n * PIO2_1) - n * PIO2_2 - n * PIO2_2T;
    let _ = PIO2_1T;
    let (s, c) = (kernel_sin(r), kernel_cos(r));
    match (n as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[inline(always)]
#[allow(clippy::excessive_precision)]
fn kernel_sin(x: f64) -> f64 {
    const S1: f64 = -1.66666666666666324348e-01;
    const S2: f64 = 8.33333333332248946124e-03;
    const S3: f64 = -1.98412698298579493134e-04;
    const S4: f64 = 2.75573137070700676789e-06;
    const S5: f64 = -2.50507602534068634195e-08;
    const S6: f64 = 1.58969099521155010221e-10;
    let z = x * x;
    let w = z * z;
    let r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    x + z * x * (S1 + z * r)
}

#[inline(always)]
#[allow(clippy::excessive_precision)]
fn kernel_cos(x: f64) -> f64 {
    const C1: f64 = 4.16666666666666019037e-02;
    const C2: f64 = -1.38888888888741095749e-03;
    const C3: f64 = 2.48015872894767294178e-05;
    const C4: f64 = -2.75573143513906633035e-07;
    const C5: f64 = 2.08757232129817482790e-09;
    const C6: f64 = -1.13596475577881948265e-11;
    let z = x * x;
    let w = z * z;
    let r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    w + (((1.0 - w) - hz) + z * r)
}

/// The cubic smoothstep `3x² − 2x³` of `x` clamped to `[0, 1]` (0 and 1 at the ends, flat
/// there).
#[inline]
pub fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Skew-symmetric matrix `[v]×` such that `[v]× w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// SO(3) exponential: rotation by the rotation vector `w` (axis·angle `[rad]`).
pub fn so3_exp(w: &Vector3<f64>) -> Rotation3<f64> {
    let theta2 = w.norm_squared();
    let (a, b) = if theta2 < 1e-12 {
        // Taylor series of sin(θ)/θ and (1 − cos θ)/θ².
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let theta = theta2.sqrt();
        (theta.sin() / theta, (1.0 - theta.cos()) / theta2)
    };
    let k = skew(w);
    Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
}

/// SO(3) logarithm: the rotation vector `w` with `exp(w) = r`, `|w| ≤ π`.
///
/// Accurate over the whole range: near 0 by a series, near π from the symmetric part of `R`
/// (the antisymmetric part vanishes there), with the sign taken from the antisymmetric part so
/// that the result is continuous up to the unavoidable flip at exactly π.
pub fn so3_log(r: &Rotation3<f64>) -> Vector3<f64> {
    let m = r.matrix();
    let cos_theta = ((m.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let vee = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    if cos_theta > 0.999_999 {
        // θ < ~1.4e-3: θ/sin θ ≈ 1 + θ²/6, θ² ≈ 2(1 − cos θ).
        let theta2 = 2.0 * (1.0 - cos_theta);
        return vee * (0.5 * (1.0 + theta2 / 6.0));
    }
    // atan2 keeps full precision near π, where acos of a value near −1 loses half the digits.
    let theta = (0.5 * vee.norm()).atan2(cos_theta);
    if cos_theta > -0.99 {
        return vee * (0.5 * theta / theta.sin());
    }
    // Near π: R = I + sinθ [n]× + (1 − cosθ)(n nᵀ − I) ⇒ n nᵀ = (R + Rᵀ)/2·1/(1−cosθ) + (1 − 1/(1−cosθ))·I.
    let one_minus_cos = 1.0 - cos_theta;
    let sym = (m + m.transpose()) * 0.5;
    let mut best = 0;
    for i in 1..3 {
        if sym[(i, i)] > sym[(best, best)] {
            best = i;
        }
    }
    let mut n = Vector3::zeros();
    for i in 0..3 {
        let d = if i == best { 1.0 } else { 0.0 };
        n[i] = (sym[(i, best)] - cos_theta * d) / one_minus_cos;
    }
    let norm = n.norm();
    if norm < f64::MIN_POSITIVE {
        return Vector3::zeros();
    }
    n /= norm;
    // Orientation of the axis from the antisymmetric part: vee = 2 sinθ n.
    if n.dot(&vee) < 0.0 {
        n = -n;
    }
    n * theta
}

/// Re-orthonormalise a rotation matrix that has drifted by rounding (repeated products).
///
/// Gram–Schmidt on the columns: `x ← x/|x|`, `y ← (y − (x·y)x)/|…|`, `z = x × y`. A drift of
/// ε changes the rotation by O(ε). A degenerate input (zero, parallel or non-finite columns)
/// gives the identity.
pub fn so3_renormalize(r: &Rotation3<f64>) -> Rotation3<f64> {
    let m = r.matrix();
    let (x, y) = (m.column(0).into_owned(), m.column(1).into_owned());
    let nx = x.norm();
    if !(nx.is_finite() && nx > 1e-12) {
        return Rotation3::identity();
    }
    let x1 = x / nx;
    let y1 = y - x1 * x1.dot(&y);
    let ny = y1.norm();
    if !(ny.is_finite() && ny > 1e-12) {
        return Rotation3::identity();
    }
    let y1 = y1 / ny;
    let z1 = x1.cross(&y1);
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x1, y1, z1]))
}

/// Roll-pitch-yaw (fixed X-Y-Z, URDF) of a rotation, in `[rad]`.
pub fn rpy_from_rotation(r: &Rotation3<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = r.euler_angles();
    [roll, pitch, yaw]
}

/// Translation part of a pose as a vector `[m]`.
pub fn translation(iso: &Iso) -> Vector3<f64> {
    iso.translation.vector
}

/// One classical RK4 step of `ẋ = f(x, τ)` on the first `len` entries of `x`, from `τ` over `h`,
/// with `k1 = f(x, τ)` already evaluated by the caller (it usually needs it for other things).
/// A failing derivative stops the step (the state is left unchanged).
///
/// `x ← x + h/6·(k1 + 2k2 + 2k3 + k4)`, the stages at `x + h/2·k1`, `x + h/2·k2`, `x + h·k3`.
pub fn rk4<const L: usize, E>(
    x: &mut [f64; L],
    len: usize,
    tau: f64,
    h: f64,
    k1: &[f64; L],
    mut f: impl FnMut(&[f64; L], f64, &mut [f64; L]) -> Result<(), E>,
) -> Result<(), E> {
    let len = len.min(L);
    let stage = |k: &[f64; L], a: f64| {
        let mut o = *x;
        for i in 0..len {
            o[i] += a * k[i];
        }
        o
    };
    let (mut k2, mut k3, mut k4) = ([0.0; L], [0.0; L], [0.0; L]);
    f(&stage(k1, 0.5 * h), tau + 0.5 * h, &mut k2)?;
    f(&stage(&k2, 0.5 * h), tau + 0.5 * h, &mut k3)?;
    f(&stage(&k3, h), tau + h, &mut k4)?;
    for i in 0..len {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_log_roundtrip_small_and_large() {
        for w in [
            Vector3::new(1e-9, -2e-9, 3e-9),
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(0.0, 0.0, std::f64::consts::PI - 1e-7),
            Vector3::new(1.0, 1.0, 1.0).normalize() * (std::f64::consts::PI - 1e-4),
        ] {
            let back = so3_log(&so3_exp(&w));
            assert!((back - w).norm() < 1e-9, "{w:?} -> {back:?}");
        }
    }

    #[test]
    fn renormalize_restores_orthonormality() {
        let r = so3_exp(&Vector3::new(0.4, -0.3, 1.1));
        let mut m = *r.matrix();
        m[(0, 1)] += 1e-6;
        m[(2, 0)] -= 2e-6;
        let back = so3_renormalize(&Rotation3::from_matrix_unchecked(m));
        let b = back.matrix();
        assert!((b.transpose() * b - Matrix3::identity()).norm() < 1e-14);
        assert!((b.determinant() - 1.0).abs() < 1e-14);
        assert!((b - r.matrix()).norm() < 1e-5);
        assert_eq!(
            so3_renormalize(&Rotation3::from_matrix_unchecked(Matrix3::zeros())),
            Rotation3::identity()
        );
    }

    #[test]
    fn fast_sin_cos_matches_std() {
        let mut worst: f64 = 0.0;
        let mut x = -1000.0;
        while x < 1000.0 {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
            x += 0.000_731_3;
        }
        for x in [
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::FRAC_PI_4,
            std::f64::consts::PI,
            1e5,
            1e6,
            f64::NAN,
        ] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(
                (s - s0).abs() <= 4e-16 || (s.is_nan() && s0.is_nan()),
                "{x}"
            );
            assert!(
                (c - c0).abs() <= 4e-16 || (c.is_nan() && c0.is_nan()),
                "{x}"
            );
        }
        assert!(worst < 5e-16, "max |Δ| = {worst:e}");
    }

    #[test]
    fn rpy_matches_urdf_convention() {
        let r = iso_from_xyz_rpy([0.0; 3], [0.1, 0.2, 0.3]).rotation;
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), 0.2)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.1);
        assert!((r.matrix() - expected.matrix()).norm() < 1e-15);
    }
}

#[cfg(test)]
mod proptests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn axis(a: f64, b: f64) -> Vector3<f64> {
        // uniform-ish unit vector from two angles
        Vector3::new(a.cos() * b.sin(), a.sin() * b.sin(), b.cos())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        /// log(exp(w)) = w for |w| < π, including angles within 1e-9 of π.
        #[test]
        fn log_inverts_exp(a in 0.0f64..6.3, b in 0.0f64..3.15, angle in 0.0f64..PI, near_pi in 0.0f64..1.0) {
            let theta = if near_pi < 0.3 { PI - near_pi * 1e-6 } else { angle };
            let w = axis(a, b) * theta;
            let back = so3_log(&so3_exp(&w));
            prop_assert!((back - w).norm() < 1e-8 * (1.0 + 1.0 / (PI - theta + 1e-3)), "{w:?} -> {back:?}");
        }

        /// exp(log(R)) = R for any rotation (including exactly π turns), and |log R| ≤ π.
        #[test]
        fn exp_inverts_log(a in 0.0f64..6.3, b in 0.0f64..3.15, angle in -7.0f64..7.0, exact_pi in 0u8..4) {
            let theta = if exact_pi == 0 { PI } else { angle };
            let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis(a, b)), theta);
            let w = so3_log(&r);
            prop_assert!(w.norm() <= PI + 1e-12);
            let back = so3_exp(&w);
            prop_assert!((back.matrix() - r.matrix()).amax() < 1e-9, "{r:?} -> {w:?}");
        }

        /// Near π the log is continuous up to the antipodal flip: a small rotation on top of a
        /// near-π rotation moves the log a little (or flips it to −w when crossing π exactly).
        #[test]
        fn log_is_continuous_near_pi(a in 0.0f64..6.3, b in 0.0f64..3.15, eps in 1e-9f64..1e-4) {
            let n = axis(a, b);
            let w1 = so3_log(&so3_exp(&(n * (PI - 2.0 * eps))));
            let w2 = so3_log(&so3_exp(&(n * (PI - eps))));
            // the two logs differ by exactly the angle step, along the same axis
            prop_assert!(((w1 - w2).norm() - eps).abs() < 1e-9, "{w1:?} {w2:?}");
            prop_assert!((w2 - n * (PI - eps)).norm() < 1e-9);
        }
    }
}
