//! Null-motion stabilisation (report eq. 2.22): Γ₀ = −k_null M q̇, required
//! for every redundant arm (self-motion is otherwise undamped).

use nalgebra::{DMatrix, DVector};

/// Adds −k M q̇ to `out`, using `scratch` (n) for M q̇.
pub fn add_torque(
    mass: &DMatrix<f64>,
    qd: &DVector<f64>,
    k: f64,
    scratch: &mut DVector<f64>,
    out: &mut DVector<f64>,
) {
    // M q̇ = Σ_j q̇_j M_·j over M's contiguous columns (nalgebra's gemv for
    // a dynamic matrix was 2 % of the remote tick).
    let n = qd.len();
    debug_assert_eq!((mass.nrows(), mass.ncols(), out.len()), (n, n, n));
    let mqd = &mut scratch.as_mut_slice()[..n];
    mqd.fill(0.0);
    for (column, v) in mass.as_slice().chunks_exact(n).zip(qd.as_slice()) {
        for (m, c) in mqd.iter_mut().zip(column) {
            *m += c * v;
        }
    }
    for (o, m) in out.as_mut_slice().iter_mut().zip(mqd.iter()) {
        *o -= k * m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against nalgebra's product, on a matrix that is not symmetric (so a
    /// transposed walk would show).
    #[test]
    fn adds_minus_k_m_qd() {
        let m = DMatrix::from_fn(5, 5, |i, j| 1.0 + i as f64 * 0.7 - j as f64 * 0.3);
        let qd = DVector::from_fn(5, |i, _| (i as f64 - 1.5) * 0.4);
        let mut out = DVector::from_element(5, 2.0);
        add_torque(&m, &qd, 0.8, &mut DVector::zeros(5), &mut out);
        let expected = DVector::from_element(5, 2.0) - &m * &qd * 0.8;
        assert!((out - expected).amax() < 1e-14);
    }
}
