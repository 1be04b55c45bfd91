//! The small dense kernels of the law's solve, specialised to the task size (`M` = 3 or 6) and
//! written out so that the compiler unrolls them: the Gram matrix `JJᵀ`, its Cholesky factor and
//! the triangular solves, and `Jᵀy`.
//!
//! Each does the same floating-point operations in the same order as the nalgebra routine it
//! replaces (`jm * jm.transpose()`, `Cholesky::new`, `Cholesky::solve`, `j.transpose() * y`), so
//! results are bit-identical (the tests below compare them bit for bit); what is saved is the
//! generic code around the arithmetic: views, strides, bounds and dimension checks, copies.

use nalgebra::{SMatrix, SVector};

use crate::model::MAX_DOF;

/// `JJᵀ` of the first `M` rows of `j` (a 6 × [`MAX_DOF`] buffer whose columns from `n` on are
/// zero). Each entry is the sum over the columns in order, as nalgebra's product forms it (the
/// zero columns beyond `n` add `+0`, which only turns a `−0` sum into `+0`; so does the final
/// `+ 0.0` here).
#[inline(always)]
pub(super) fn gram<const M: usize>(j: &SMatrix<f64, 6, MAX_DOF>, n: usize) -> SMatrix<f64, M, M> {
    // column by column, each a sum of J's columns (contiguous, so the row loop vectorises);
    // entry (r, c) and (c, r) are the same sum of the same products
    let mut a = SMatrix::<f64, M, M>::zeros();
    let n = n.min(MAX_DOF);
    let jc = |k: usize| -> &[f64] { &j.as_slice()[6 * k..6 * k + M] };
    for c in 0..M {
        let mut col = [0.0; M];
        let (j0, f0) = (jc(0), j[(c, 0)]);
        for r in 0..M {
            col[r] = j0[r] * f0;
        }
        for k in 1..n {
            let (jk, f) = (jc(k), j[(c, k)]);
            for r in 0..M {
                col[r] += jk[r] * f;
            }
        }
        if n < MAX_DOF {
            for v in &mut col {
                *v += 0.0;
            }
        }
        a.column_mut(c).copy_from_slice(&col);
    }
    a
}

/// The lower Cholesky factor `L` of a symmetric positive definite `M × M` matrix, stored by
/// columns (`l[c][r]` = `L[r][c]`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Chol<const M: usize> {
    l: [[f64; M]; M],
}

impl<const M: usize> Chol<M> {
    /// `A = LLᵀ`, or `None` when a pivot is zero, negative or not a number (nalgebra's
    /// `Cholesky::new`: the same column-by-column updates).
    #[inline(always)]
    pub fn new(a: &SMatrix<f64, M, M>) -> Option<Self> {
        let mut l = [[0.0; M]; M];
        for (c, col) in l.iter_mut().enumerate() {
            for (r, v) in col.iter_mut().enumerate() {
                *v = a[(r, c)];
            }
        }
        for j in 0..M {
            for k in 0..j {
                let factor = -l[k][j];
                for r in j..M {
                    l[j][r] += factor * l[k][r];
                }
            }
            let d = l[j][j];
            // zero, negative or NaN: no factor
            if d == 0.0 || d.is_nan() || d < 0.0 {
                return None;
            }
            let s = d.sqrt();
            l[j][j] = s;
            for r in j + 1..M {
                l[j][r] /= s;
            }
        }
        Some(Chol { l })
    }

    /// Solve `LLᵀ x = b` in place (forward, then backward substitution, as nalgebra's
    /// `Cholesky::solve`).
    #[inline(always)]
    pub fn solve_mut(&self, b: &mut SVector<f64, M>) {
        let l = &self.l;
        for i in 0..M {
            let coeff = b[i] / l[i][i];
            b[i] = coeff;
            for r in i + 1..M {
                b[r] += -coeff * l[i][r];
            }
        }
        for i in (0..M).rev() {
            let mut dot = 0.0;
            for k in i + 1..M {
                dot += l[i][k] * b[k];
            }
            b[i] = (b[i] - dot) / l[i][i];
        }
    }

    /// `(LLᵀ)⁻¹ b` (a copy of `b` solved).
    #[inline(always)]
    pub fn solve(&self, b: &SVector<f64, M>) -> SVector<f64, M> {
        let mut x = *b;
        self.solve_mut(&mut x);
        x
    }
}

/// `Jᵀ·y` for the first `n` joints and the first `cols` columns of `y`: entry `(c, k)` is
/// `Σᵣ J[r][c]·y[r][k]` over the six rows in order (as nalgebra's `j.transpose() * y`; rows of
/// `y` beyond the task's are zero). The other entries are zero.
#[inline(always)]
pub(super) fn jt_mul(
    j: &SMatrix<f64, 6, MAX_DOF>,
    n: usize,
    y: &SMatrix<f64, 6, 4>,
    cols: usize,
) -> SMatrix<f64, MAX_DOF, 4> {
    let mut o = SMatrix::<f64, MAX_DOF, 4>::zeros();
    for c in 0..n.min(MAX_DOF) {
        for k in 0..cols.min(4) {
            let mut s = j[(0, c)] * y[(0, k)];
            for r in 1..6 {
                s += j[(r, c)] * y[(r, k)];
            }
            o[(c, k)] = s;
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;
    use nalgebra::Cholesky;

    fn random_j(rng: &mut Rng, n: usize) -> SMatrix<f64, 6, MAX_DOF> {
        let mut j = SMatrix::<f64, 6, MAX_DOF>::zeros();
        for c in 0..n {
            for r in 0..6 {
                // signed zeros and exact zeros among the entries
                j[(r, c)] = match rng.below(0, 10) {
                    0 => 0.0,
                    1 => -0.0,
                    _ => rng.uniform(-2.0, 2.0),
                };
            }
        }
        j
    }

    fn same_bits<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) {
        for (x, y) in a.iter().zip(b.iter()) {
            assert_eq!(x.to_bits(), y.to_bits(), "{a} against {b}");
        }
    }

    fn check<const M: usize>(rng: &mut Rng, n: usize) {
        let j = random_j(rng, n);
        let jm = j.fixed_rows::<M>(0);
        let want: SMatrix<f64, M, M> = jm * jm.transpose();
        let a = gram::<M>(&j, n);
        same_bits(&a, &want);
        let (ours, theirs) = (Chol::new(&a), Cholesky::new(a));
        assert_eq!(ours.is_some(), theirs.is_some());
        if let (Some(ours), Some(theirs)) = (ours, theirs) {
            let b = SMatrix::<f64, M, 4>::from_fn(|_, _| rng.uniform(-1.0, 1.0));
            let want = theirs.solve(&b);
            for k in 0..4 {
                let x = ours.solve(&b.column(k).into_owned());
                same_bits(&x, &want.column(k).into_owned());
            }
        }
        let y =
            SMatrix::<f64, 6, 4>::from_fn(|r, _| if r < M { rng.uniform(-1.0, 1.0) } else { 0.0 });
        let want: SMatrix<f64, MAX_DOF, 4> = j.transpose() * y;
        let got = jt_mul(&j, n, &y, 4);
        for c in 0..n {
            for k in 0..4 {
                assert_eq!(got[(c, k)].to_bits(), want[(c, k)].to_bits());
            }
        }
    }

    /// Bit for bit the nalgebra routines they replace, on random Jacobians of 3–7 joints with
    /// signed zeros, and on singular ones (no factor either way).
    #[test]
    fn kernels_equal_nalgebra_bit_for_bit() {
        let mut rng = Rng(7);
        for _ in 0..3000 {
            let n = rng.below(3, MAX_DOF + 1);
            check::<3>(&mut rng, n);
            if n >= 6 {
                check::<6>(&mut rng, n);
            }
        }
        // singular and degenerate: a zero row, a repeated row, non-finite entries
        let mut j = random_j(&mut rng, 6);
        j.row_mut(2).fill(0.0);
        assert!(Chol::new(&gram::<3>(&j, 6)).is_none());
        let mut j = random_j(&mut rng, 6);
        let r0 = j.row(0).into_owned();
        j.row_mut(1).copy_from(&r0);
        let a = gram::<6>(&j, 6);
        assert_eq!(Chol::new(&a).is_some(), Cholesky::new(a).is_some());
        j[(0, 0)] = f64::NAN;
        assert!(Chol::new(&gram::<6>(&j, 6)).is_none());
    }
}
