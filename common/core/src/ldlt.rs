//! L D Lᵀ factorisation of small symmetric positive-definite matrices, and
//! its solves [Golub and Van Loan, *Matrix Computations*, 4th ed., §4.1.2].
//!
//! ```text
//! A = L D Lᵀ,   L unit lower triangular, D = diag(d_j), d_j > 0
//! for j = 0..n−1:   d_j = A_jj;  for k > j:  l_kj = A_kj / d_j,
//!                   A_ik −= A_ij l_kj   (i ≥ k > j)
//! ```
//! The factor is stored packed in the n×n column-major buffer it is made
//! in: l_ij strictly below the diagonal and 1/d_j on it, so every solve
//! multiplies and the factorisation takes n divisions and no square root.
//!
//! **Why not nalgebra's or faer's Cholesky.** At these sizes the
//! factorisation is bound by the latency of its dependent chain: each
//! pivot waits for the one before, through a square root and a division in
//! nalgebra's `Cholesky` (and a division per entry in its `UDU`). Measured
//! on this project's VM (docs/MEASUREMENTS.md, "The tick and CRBA"):
//! nalgebra's Cholesky 95 ns for a 6×6 and 200 ns for a 7×7 `DMatrix`,
//! faer's 180–280 ns, this one a fraction of that. The remote tick factors
//! M and three 6×6 matrices every millisecond. Pinocchio, the reference
//! the rigid-body core is checked against, keeps its own factorisation of M
//! for the same reason.
//!
//! The right-looking order keeps the chain short: column j updates the
//! columns after it as soon as d_j is known, so pivot j+1 waits on one
//! division, one product and one update. Sizes 3 to 8 (every arm here has
//! 6 or 7 joints, and Λ⁻¹ is 6×6) run a copy compiled for their size, with
//! each column in registers and the loops unrolled: for a 7×7 M that is
//! half the time of the same loops over a run-time size (65 against
//! 118 ns), which is no faster than nalgebra's.

use nalgebra::{Matrix6, SMatrix, SVector, Vector6};

/// Calls `$sized::<N>` with N = `$n` for sizes 3–8, `$any` with the size otherwise.
macro_rules! by_size {
    ($n:expr, $sized:ident, $any:ident, ($($arg:expr),*)) => {
        match $n {
            3 => $sized::<3>($($arg),*),
            4 => $sized::<4>($($arg),*),
            5 => $sized::<5>($($arg),*),
            6 => $sized::<6>($($arg),*),
            7 => $sized::<7>($($arg),*),
            8 => $sized::<8>($($arg),*),
            n => $any($($arg,)* n),
        }
    };
}

/// The first N columns of length N of a column-major buffer.
#[inline(always)]
fn square<const N: usize>(a: &[f64]) -> &[[f64; N]; N] {
    a.as_chunks::<N>().0[..N].try_into().expect("an N×N buffer")
}

/// Factors the symmetric n×n column-major matrix in `a` (lower triangle
/// read) in place into the packed L D Lᵀ form above. Returns false, with
/// `a` half-factored, when a pivot is not positive (A not positive
/// definite, or not finite).
pub fn factor(a: &mut [f64], n: usize) -> bool {
    assert!(a.len() >= n * n, "an n×n buffer");
    by_size!(n, factor_sized, factor_any, (a))
}

#[inline(always)]
fn factor_sized<const N: usize>(a: &mut [f64]) -> bool {
    let a: &mut [[f64; N]; N] = (&mut a.as_chunks_mut::<N>().0[..N])
        .try_into()
        .expect("an N×N buffer");
    for j in 0..N {
        let d = a[j][j];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let r = 1.0 / d;
        let col_j = a[j];
        // Trailing columns first, from the unscaled A_ij: A_ik −= A_ij A_kj / d_j.
        for k in j + 1..N {
            let l_kj = col_j[k] * r;
            for i in k..N {
                a[k][i] -= col_j[i] * l_kj;
            }
        }
        for i in j + 1..N {
            a[j][i] *= r;
        }
        a[j][j] = r;
    }
    true
}

fn factor_any(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let d = a[j * n + j];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let r = 1.0 / d;
        a[j * n + j] = r;
        let (head, tail) = a.split_at_mut((j + 1) * n);
        let col_j = &mut head[j * n..];
        for k in j + 1..n {
            let l_kj = col_j[k] * r;
            let col_k = &mut tail[(k - j - 1) * n..(k - j) * n];
            for (x, a_ij) in col_k[k..].iter_mut().zip(&col_j[k..]) {
                *x -= a_ij * l_kj;
            }
        }
        for x in &mut col_j[j + 1..] {
            *x *= r;
        }
    }
    true
}

/// L y = b in place for each of the `m` columns of `b` (column-major,
/// `n` rows): forward substitution with the unit L of [`factor`].
pub fn forward_in_place(f: &[f64], n: usize, b: &mut [f64], m: usize) {
    let b = &mut b[..n * m];
    by_size!(n, forward_sized, forward_any, (f, b))
}

#[inline(always)]
fn forward_sized<const N: usize>(f: &[f64], b: &mut [f64]) {
    let f = square::<N>(f);
    for col in b.as_chunks_mut::<N>().0 {
        let mut x = *col;
        for i in 0..N {
            for r in i + 1..N {
                x[r] -= f[i][r] * x[i];
            }
        }
        *col = x;
    }
}

fn forward_any(f: &[f64], b: &mut [f64], n: usize) {
    for col in b.chunks_exact_mut(n) {
        for i in 0..n {
            let y = col[i];
            for (x, l) in col[i + 1..].iter_mut().zip(&f[i * n + i + 1..(i + 1) * n]) {
                *x -= l * y;
            }
        }
    }
}

/// Lᵀ x = y in place for each of the `m` columns of `b`: back substitution
/// with the unit L of [`factor`].
pub fn backward_in_place(f: &[f64], n: usize, b: &mut [f64], m: usize) {
    let b = &mut b[..n * m];
    by_size!(n, backward_sized, backward_any, (f, b))
}

#[inline(always)]
fn backward_sized<const N: usize>(f: &[f64], b: &mut [f64]) {
    let f = square::<N>(f);
    for col in b.as_chunks_mut::<N>().0 {
        let mut x = *col;
        for i in (0..N).rev() {
            let mut dot = 0.0;
            for r in i + 1..N {
                dot += f[i][r] * x[r];
            }
            x[i] -= dot;
        }
        *col = x;
    }
}

fn backward_any(f: &[f64], b: &mut [f64], n: usize) {
    for col in b.chunks_exact_mut(n) {
        for i in (0..n).rev() {
            let below = &f[i * n + i + 1..(i + 1) * n];
            let dot: f64 = col[i + 1..].iter().zip(below).map(|(x, l)| x * l).sum();
            col[i] -= dot;
        }
    }
}

/// y ← D⁻¹ y for each of the `m` columns of `b`.
#[inline]
pub fn scale_in_place(f: &[f64], n: usize, b: &mut [f64], m: usize) {
    for col in b[..n * m].chunks_exact_mut(n) {
        for (i, x) in col.iter_mut().enumerate() {
            *x *= f[i * n + i];
        }
    }
}

/// A x = b in place for the `m` columns of `b`, from the factor of [`factor`].
#[inline]
pub fn solve_in_place(f: &[f64], n: usize, b: &mut [f64], m: usize) {
    forward_in_place(f, n, b, m);
    scale_in_place(f, n, b, m);
    backward_in_place(f, n, b, m);
}

/// Yᵀ D⁻¹ Y (6×6, symmetric) for the n×6 column-major `y`, with D from the
/// factor of [`factor`]; D⁻¹ Y is left in `dy` (n×6). With Y = L⁻¹ Jᵀ this
/// is J M⁻¹ Jᵀ, the operational-space Λ⁻¹ (eq. 2.2), and `dy` is the start
/// of M⁻¹ Jᵀ = L⁻ᵀ (D⁻¹ Y).
pub fn scaled_gram6(f: &[f64], n: usize, y: &[f64], dy: &mut [f64]) -> Matrix6<f64> {
    let (y, dy) = (&y[..6 * n], &mut dy[..6 * n]);
    by_size!(n, scaled_gram6_sized, scaled_gram6_any, (f, y, dy))
}

#[inline(always)]
fn scaled_gram6_sized<const N: usize>(f: &[f64], y: &[f64], dy: &mut [f64]) -> Matrix6<f64> {
    let f = square::<N>(f);
    let d_inv: [f64; N] = std::array::from_fn(|i| f[i][i]);
    let y = y.as_chunks::<N>().0;
    let dy = dy.as_chunks_mut::<N>().0;
    for (out, column) in dy.iter_mut().zip(y) {
        *out = std::array::from_fn(|i| column[i] * d_inv[i]);
    }
    let mut out = Matrix6::zeros();
    for c in 0..6 {
        for r in 0..=c {
            let v: f64 = (0..N).map(|k| y[r][k] * dy[c][k]).sum();
            out[(r, c)] = v;
            out[(c, r)] = v;
        }
    }
    out
}

fn scaled_gram6_any(f: &[f64], y: &[f64], dy: &mut [f64], n: usize) -> Matrix6<f64> {
    for (out, column) in dy.chunks_exact_mut(n).zip(y.chunks_exact(n)) {
        for (i, (o, x)) in out.iter_mut().zip(column).enumerate() {
            *o = x * f[i * n + i];
        }
    }
    let mut out = Matrix6::zeros();
    for c in 0..6 {
        for r in 0..=c {
            let a = &y[r * n..(r + 1) * n];
            let b = &dy[c * n..(c + 1) * n];
            let v: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            out[(r, c)] = v;
            out[(c, r)] = v;
        }
    }
    out
}

/// A⁻¹ b for an N×N symmetric positive-definite A, with the loops
/// compiled for N, or None when A is not positive definite.
pub fn solve<const N: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SVector<f64, N>,
) -> Option<SVector<f64, N>> {
    let mut f = *a;
    if !factor_sized::<N>(f.as_mut_slice()) {
        return None;
    }
    let mut x = *b;
    forward_sized::<N>(f.as_slice(), x.as_mut_slice());
    scale_in_place(f.as_slice(), N, x.as_mut_slice(), 1);
    backward_sized::<N>(f.as_slice(), x.as_mut_slice());
    Some(x)
}

/// A⁻¹ b for a 6×6 symmetric positive-definite A, or None when A is not
/// positive definite.
pub fn solve6(a: &Matrix6<f64>, b: &Vector6<f64>) -> Option<Vector6<f64>> {
    solve::<6>(a, b)
}

/// A⁻¹ for a 6×6 symmetric positive-definite A, or None when A is not
/// positive definite.
pub fn inverse6(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut f = *a;
    factor_sized::<6>(f.as_mut_slice()).then(|| inverse_from_factor(&f))
}

/// A⁻¹ = L⁻ᵀ D⁻¹ L⁻¹ from the packed L D Lᵀ factor of A ([`factor`]):
/// W = L⁻¹ by forward substitution (unit diagonal, so no division), then
/// the symmetric product — about a third of the products of nalgebra's
/// `Cholesky::inverse`, which solves against the identity column by column
/// (with 72 divisions in dependent chains).
fn inverse_from_factor(f: &Matrix6<f64>) -> Matrix6<f64> {
    // W = L⁻¹, unit lower triangular: W_ij = −Σ_{j≤k<i} L_ik W_kj (W_jj = 1).
    let mut w = Matrix6::identity();
    for j in 0..6 {
        for i in j + 1..6 {
            let s: f64 = (j..i).map(|k| f[(i, k)] * w[(k, j)]).sum();
            w[(i, j)] = -s;
        }
    }
    // A⁻¹ = Wᵀ D⁻¹ W: entry (a, b) = Σ_{k ≥ max(a, b)} W_ka W_kb / d_k (1/d_k on f's diagonal).
    let mut out = Matrix6::zeros();
    for b in 0..6 {
        for a in 0..=b {
            let v: f64 = (b..6).map(|k| w[(k, a)] * w[(k, b)] * f[(k, k)]).sum();
            out[(a, b)] = v;
            out[(b, a)] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use proptest::prelude::*;

    fn spd(n: usize, entries: &[f64], eps: f64) -> DMatrix<f64> {
        let b = DMatrix::from_column_slice(n, n, &entries[..n * n]);
        &b * b.transpose() + DMatrix::identity(n, n) * eps
    }

    /// L and D unpacked from the packed factor.
    fn unpack(f: &DMatrix<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let n = f.nrows();
        let l = DMatrix::from_fn(n, n, |i, j| match i.cmp(&j) {
            std::cmp::Ordering::Equal => 1.0,
            std::cmp::Ordering::Greater => f[(i, j)],
            std::cmp::Ordering::Less => 0.0,
        });
        (l, DVector::from_fn(n, |i, _| 1.0 / f[(i, i)]))
    }

    proptest! {
        /// L D Lᵀ rebuilds A, and the solve agrees with nalgebra's Cholesky
        /// solve and leaves a small residual, for SPD matrices B Bᵀ + εI of
        /// sizes 1–9 with condition numbers up to ~1e8.
        #[test]
        fn factor_rebuilds_and_solves(
            n in 1usize..10,
            entries in proptest::collection::vec(-1.0f64..1.0, 81),
            rhs in proptest::collection::vec(-10.0f64..10.0, 18),
            eps in 1e-8f64..1.0,
        ) {
            let a = spd(n, &entries, eps);
            let mut f = a.clone();
            prop_assert!(factor(f.as_mut_slice(), n));
            let (l, d) = unpack(&f);
            prop_assert!(d.iter().all(|&x| x > 0.0));
            let rebuilt = &l * DMatrix::from_diagonal(&d) * l.transpose();
            let scale = a.amax();
            prop_assert!((&rebuilt - &a).amax() <= 1e-14 * scale * n as f64 * 4.0,
                "L D Lᵀ − A: {}", (&rebuilt - &a).amax());
            let b = DMatrix::from_column_slice(n, 2, &rhs[..2 * n]);
            let mut x = b.clone();
            solve_in_place(f.as_slice(), n, x.as_mut_slice(), 2);
            let reference = a.clone().cholesky().unwrap().solve(&b);
            let size = reference.amax().max(1.0);
            prop_assert!((&x - &reference).amax() <= 1e-6 * size,
                "against nalgebra: {}", (&x - &reference).amax());
            let residual = (&a * &x - &b).amax();
            prop_assert!(residual <= 1e-12 * scale * x.amax().max(1.0) * n as f64 * 4.0,
                "A x − b: {residual}");
        }
    }

    /// The halves of the solve are what they say: L y = b, D z = y, Lᵀ x = z.
    #[test]
    fn the_solve_is_its_three_steps() {
        let entries: Vec<f64> = (0..49)
            .map(|k| ((k * 13 % 17) as f64 - 8.0) / 8.0)
            .collect();
        let a = spd(7, &entries, 0.3);
        let mut f = a.clone();
        assert!(factor(f.as_mut_slice(), 7));
        let (l, d) = unpack(&f);
        let b = DVector::from_fn(7, |i, _| i as f64 - 3.0);
        let mut y = b.clone();
        forward_in_place(f.as_slice(), 7, y.as_mut_slice(), 1);
        assert!((&l * &y - &b).amax() < 1e-12);
        let mut z = y.clone();
        scale_in_place(f.as_slice(), 7, z.as_mut_slice(), 1);
        assert!((z.component_mul(&d) - &y).amax() < 1e-12);
        let mut x = z.clone();
        backward_in_place(f.as_slice(), 7, x.as_mut_slice(), 1);
        assert!((l.transpose() * &x - &z).amax() < 1e-12);
    }

    /// Yᵀ D⁻¹ Y and D⁻¹ Y against their definitions, sizes 1–9 (3–8 take the
    /// compiled copies), and the compiled copies against the run-time loops.
    #[test]
    fn scaled_gram_is_yt_d_inverse_y() {
        for n in 1..=9 {
            let entries: Vec<f64> = (0..n * n)
                .map(|k| ((k * 5 % 13) as f64 - 6.0) / 6.0)
                .collect();
            let mut f = spd(n, &entries, 0.4);
            assert!(factor(f.as_mut_slice(), n));
            let (_, d) = unpack(&f);
            let y = DMatrix::from_fn(n, 6, |i, c| {
                ((i * 3 + c * 7) % 5) as f64 - 2.0 + 0.1 * c as f64
            });
            let mut dy = DMatrix::zeros(n, 6);
            let gram = scaled_gram6(f.as_slice(), n, y.as_slice(), dy.as_mut_slice());
            let d_inv = DMatrix::from_diagonal(&d.map(|x| 1.0 / x));
            assert!((&dy - &d_inv * &y).amax() < 1e-12, "D⁻¹ Y, n = {n}");
            let reference = y.transpose() * &d_inv * &y;
            let g = DMatrix::from_column_slice(6, 6, gram.as_slice());
            assert!(
                (&g - &reference).amax() < 1e-12 * reference.amax(),
                "Yᵀ D⁻¹ Y, n = {n}"
            );
            let mut dy_any = DMatrix::zeros(n, 6);
            let gram_any = scaled_gram6_any(f.as_slice(), y.as_slice(), dy_any.as_mut_slice(), n);
            assert!(
                (gram - gram_any).amax() < 1e-13 && (&dy - &dy_any).amax() == 0.0,
                "n = {n}"
            );
        }
    }

    /// The copies compiled for a size and the run-time loops give the same
    /// factor and solves (the proptest checks each against nalgebra).
    #[test]
    fn sized_and_run_time_paths_agree() {
        for n in 3..=8 {
            let entries: Vec<f64> = (0..n * n)
                .map(|k| ((k * 7 % 11) as f64 - 5.0) / 5.0)
                .collect();
            let a = spd(n, &entries, 0.2);
            let (mut f, mut g) = (a.clone(), a.clone());
            assert!(factor(f.as_mut_slice(), n));
            assert!(factor_any(g.as_mut_slice(), n));
            assert!((&f - &g).amax() < 1e-13, "factor, n = {n}");
            let b = DMatrix::from_fn(n, 2, |i, c| i as f64 - c as f64 * 2.0);
            let (mut x, mut y) = (b.clone(), b.clone());
            forward_in_place(f.as_slice(), n, x.as_mut_slice(), 2);
            forward_any(f.as_slice(), y.as_mut_slice(), n);
            assert!((&x - &y).amax() < 1e-13, "forward, n = {n}");
            backward_in_place(f.as_slice(), n, x.as_mut_slice(), 2);
            backward_any(f.as_slice(), y.as_mut_slice(), n);
            assert!((&x - &y).amax() < 1e-13, "backward, n = {n}");
        }
    }

    /// Matrices that are not positive definite are refused, as are NaNs.
    #[test]
    fn indefinite_and_nan_matrices_are_refused() {
        let mut a = DMatrix::from_row_slice(3, 3, &[2.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]);
        assert!(!factor(a.as_mut_slice(), 3));
        // Positive diagonal, indefinite: eigenvalues 3 and −1.
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!factor(a.as_mut_slice(), 2));
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, f64::NAN]);
        assert!(!factor(a.as_mut_slice(), 2));
        let mut a = Matrix6::<f64>::identity();
        a[(5, 5)] = 0.0;
        assert!(solve6(&a, &Vector6::repeat(1.0)).is_none());
    }

    proptest! {
        /// The factor-based 6×6 inverse against nalgebra's Cholesky inverse and
        /// A A⁻¹ = I, for SPD matrices B Bᵀ + εI with condition numbers up to ~1e8.
        #[test]
        fn inverse_from_factor_inverts(
            entries in proptest::collection::vec(-1.0f64..1.0, 36),
            eps in 1e-8f64..1.0,
        ) {
            let b = Matrix6::from_column_slice(&entries);
            let a = b * b.transpose() + Matrix6::identity() * eps;
            let chol = a.cholesky().unwrap();
            let inverse = inverse6(&a).unwrap();
            let reference = chol.inverse();
            let scale = reference.amax();
            prop_assert!((inverse - reference).amax() <= 1e-7 * scale,
                "{} vs {} (scale {scale})", inverse, reference);
            let residual = (a * inverse - Matrix6::identity()).amax();
            prop_assert!(residual <= 1e-14 * scale * a.amax() * 36.0, "A A⁻¹ − I: {residual}");
        }
    }
}
