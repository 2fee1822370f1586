//! Operational-space quantities at the tip (report §2, eq. 2.2–2.15, with the
//! errata of DESIGN.md §5 items 1, 2 and 4) [Khatib 1987].
//!
//! ```text
//! Λ⁻¹ = J M⁻¹ Jᵀ                     (2.2, M_x⁻¹)
//! J̄   = M⁻¹ Jᵀ Λ                      (2.13)  dynamically consistent inverse
//! N   = I − Jᵀ J̄ᵀ                    (2.11, errata 4) torque null-space projector
//! μ   = Λ (J M⁻¹ C q̇ − J̇ q̇) = J̄ᵀ C q̇ − Λ J̇ q̇   (2.2, C_x ẋ, errata 1)
//! p   = J̄ᵀ g
//! ```
//! so that Λ ẍ + μ + p + F_ext = J̄ᵀ τ for the tip (report eq. 2.9 with gravity).
//!
//! **Regularisation near singularities.** Λ⁻¹ = V diag(λ_i) Vᵀ is inverted
//! eigenvalue by eigenvalue as
//! ```text
//! λ_i ≥ λ_t:  1/λ_i          λ_i < λ_t:  λ_i / λ_t²
//! ```
//! which is the exact inverse away from singularities, continuous at λ_t,
//! bounded (‖Λ‖ ≤ 1/λ_t) and goes to zero in a singular direction, so that no
//! task force is commanded along a direction the arm cannot move in. This is
//! damped least squares λ/(λ² + μ²) with μ² = λ_t² − λ² below the threshold.
//! `data.lambda_regularised` tells whether it acted. λ_t is in the units of
//! Λ⁻¹ (1/kg for the linear rows, 1/(kg·m²) for the angular ones); the
//! default 1e−4 allows up to 10 t of apparent mass before it acts.

use nalgebra::{DMatrix, DVector, Matrix6, SymmetricEigen, Vector6};

use crate::bias_acceleration::point_bias_acceleration;
use crate::crba::{crba_pass, gravity_from_composites};
use crate::jacobian::compute_tip_jacobian;
use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::rnea::rnea_pass;
use crate::{Data, Model};

/// Settings of the operational-space computation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpSpaceSettings {
    /// Eigenvalue threshold λ_t of Λ⁻¹ below which Λ is regularised; default 1e−4.
    pub lambda_threshold: f64,
    /// Whether to compute σ_min(J) into `data.jacobian_sigma_min` (a 6×6
    /// symmetric eigen-decomposition, about 1.5 µs here); default true.
    /// A 1 kHz controller can turn it off and compute it at the viewer's rate
    /// with [`sigma_min_from_transpose`]; it is then NaN.
    pub sigma_min: bool,
    /// Whether to form the n×n projector N into `data.nullspace`; default
    /// true. A controller that only applies N to a torque can turn it off
    /// and use [`nullspace_times`] (about 12 n products instead of
    /// 6 n² + n²); `data.nullspace` is then NaN.
    pub nullspace: bool,
    /// Whether to form J̄, μ and p (`data.jbar`, `opspace_coriolis`,
    /// `opspace_gravity`); default true. A law written with Λ, J̇q̇, C q̇ and
    /// g, as the impedance law is, needs none of them; they are then NaN
    /// (J̄ is still formed when N is).
    pub task_dynamics: bool,
}

impl Default for OpSpaceSettings {
    fn default() -> Self {
        Self {
            lambda_threshold: 1e-4,
            sigma_min: true,
            nullspace: true,
            task_dynamics: true,
        }
    }
}

/// Factors `data.mass_matrix` (Cholesky) into the preallocated factor buffer.
/// Returns false if M is not positive definite (a bug or a corrupt model).
pub(crate) fn factor_mass_matrix(data: &mut Data) -> bool {
    let mut buffer = std::mem::replace(&mut data.cholesky, DMatrix::zeros(0, 0));
    buffer.copy_from(&data.mass_matrix);
    match nalgebra::Cholesky::new(buffer) {
        Some(chol) => {
            data.cholesky = chol.unpack_dirty();
            true
        }
        None => {
            data.cholesky = DMatrix::zeros(data.nv(), data.nv());
            false
        }
    }
}

/// Solves M x = b in place for `data.qdd` (b on entry), with the factor of
/// [`factor_mass_matrix`].
pub(crate) fn solve_mass_matrix_in_place(data: &mut Data) {
    let n = data.nv();
    solve_factored(&data.cholesky, data.qdd.as_mut_slice(), n, 1);
}

/// Solves L Lᵀ X = B in place for the `m` columns of B (column-major, `n`
/// rows), L the lower triangle of `l`. Each row's division is done once and
/// its reciprocal multiplies every column: nalgebra's per-column solves
/// divided 2 n m times in a dependent chain, a fifth of the
/// operational-space bundle in `perf`.
fn solve_factored(l: &DMatrix<f64>, b: &mut [f64], n: usize, m: usize) {
    let l = l.as_slice();
    // L Y = B, row by row down (column i of L below the diagonal is contiguous).
    for i in 0..n {
        let inv = 1.0 / l[i * n + i];
        let below = &l[i * n + i + 1..(i + 1) * n];
        for c in 0..m {
            let col = &mut b[c * n..(c + 1) * n];
            let y = col[i] * inv;
            col[i] = y;
            for (x, li) in col[i + 1..].iter_mut().zip(below) {
                *x -= li * y;
            }
        }
    }
    // Lᵀ X = Y, row by row up: x_i = (y_i − L[i+1.., i] · x[i+1..]) / L_ii.
    for i in (0..n).rev() {
        let inv = 1.0 / l[i * n + i];
        let below = &l[i * n + i + 1..(i + 1) * n];
        for c in 0..m {
            let col = &mut b[c * n..(c + 1) * n];
            let dot: f64 = col[i + 1..].iter().zip(below).map(|(x, li)| x * li).sum();
            col[i] = (col[i] - dot) * inv;
        }
    }
}

/// Λ from Λ⁻¹ with the bounded regularisation described in the module docs.
/// Returns (Λ, whether the regularisation acted).
///
/// Fast path: a Cholesky inverse, accepted when trace(Λ) ≤ 1/λ_t, which
/// proves every eigenvalue of Λ⁻¹ is ≥ λ_t (λ_max(Λ) ≤ trace(Λ)), so the
/// regularised inverse equals the exact one there. Otherwise the
/// eigen-decomposition decides. Both paths give the same Λ where they overlap.
pub fn regularised_inverse(lambda_inv: &Matrix6<f64>, threshold: f64) -> (Matrix6<f64>, bool) {
    if let Some(chol) = lambda_inv.cholesky() {
        let inverse = inverse_from_factor(chol.l_dirty());
        if inverse.trace() * threshold <= 1.0 {
            return (inverse, false);
        }
    }
    regularised_inverse_by_eigen(lambda_inv, threshold)
}

/// A⁻¹ = L⁻ᵀ L⁻¹ from the Cholesky factor L of A (lower triangle of `l`):
/// L⁻¹ by forward substitution with each diagonal's reciprocal taken once,
/// then the symmetric product — about a third of the products of
/// nalgebra's `Cholesky::inverse`, which solves against the identity
/// column by column (with 72 divisions in dependent chains).
fn inverse_from_factor(l: &Matrix6<f64>) -> Matrix6<f64> {
    let d: [f64; 6] = std::array::from_fn(|i| 1.0 / l[(i, i)]);
    // W = L⁻¹, lower triangular: W_jj = 1/L_jj, W_ij = −(Σ_{j≤k<i} L_ik W_kj) / L_ii.
    let mut w = Matrix6::zeros();
    for j in 0..6 {
        w[(j, j)] = d[j];
        for i in j + 1..6 {
            let s: f64 = (j..i).map(|k| l[(i, k)] * w[(k, j)]).sum();
            w[(i, j)] = -s * d[i];
        }
    }
    // A⁻¹ = Wᵀ W: entry (a, b) = Σ_{k ≥ max(a, b)} W_ka W_kb.
    let mut out = Matrix6::zeros();
    for b in 0..6 {
        for a in 0..=b {
            let v: f64 = (b..6).map(|k| w[(k, a)] * w[(k, b)]).sum();
            out[(a, b)] = v;
            out[(b, a)] = v;
        }
    }
    out
}

/// The eigen-decomposition path of [`regularised_inverse`].
pub fn regularised_inverse_by_eigen(
    lambda_inv: &Matrix6<f64>,
    threshold: f64,
) -> (Matrix6<f64>, bool) {
    let eig = SymmetricEigen::new(*lambda_inv);
    let mut regularised = false;
    let mut d = Vector6::zeros();
    for i in 0..6 {
        let l = eig.eigenvalues[i];
        d[i] = if l >= threshold {
            1.0 / l
        } else {
            regularised = true;
            l.max(0.0) / (threshold * threshold)
        };
    }
    let v = eig.eigenvectors;
    (v * Matrix6::from_diagonal(&d) * v.transpose(), regularised)
}

/// Everything a task-space controller needs at the tip, in one pass:
/// M, g, C q̇, h, J, J̇ q̇, Λ⁻¹, Λ, M⁻¹Jᵀ, J̄, N, μ, p and σ_min(J).
pub fn operational_space(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    settings: &OpSpaceSettings,
) {
    let n = model.nv();
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    crba_pass(model, data);
    compute_tip_jacobian(model, data);
    // Gravity from CRBA's composites, then C q̇ with q̈ = 0 and no gravity:
    // that pass also leaves the accelerations from which J̇q̇ follows.
    gravity_from_composites(model, data);
    rnea_pass(model, data, Some(qd), None, false);
    data.coriolis_torque.copy_from(&data.tau);
    data.nonlinear_effects.copy_from(&data.coriolis_torque);
    data.nonlinear_effects += &data.gravity_torque;
    let p_tip = data.base_from_tip.translation.vector;
    data.bias_acceleration = point_bias_acceleration(data, n - 1, &p_tip);

    if !factor_mass_matrix(data) {
        // Not reachable for a validated model; keep the outputs finite and inert.
        data.lambda.fill(0.0);
        data.jbar.fill(0.0);
        data.nullspace.fill_with_identity();
        data.opspace_coriolis.fill(0.0);
        data.opspace_gravity.fill(0.0);
        return;
    }
    // M⁻¹ Jᵀ by two triangular solves on the transposed Jacobian.
    data.jacobian.transpose_to(&mut data.jacobian_t);
    data.minv_jt.copy_from(&data.jacobian_t);
    solve_factored(&data.cholesky, data.minv_jt.as_mut_slice(), n, 6);
    // The products below run over contiguous columns (Jᵀ, M⁻¹Jᵀ, J̄ and N
    // are column-major n-row matrices), not through bounds-checked (row,
    // column) indexing; nalgebra's mul_to allocates for mixed fixed/dynamic
    // shapes.
    let jt = data.jacobian_t.as_slice();
    let minv_jt = data.minv_jt.as_slice();
    // Λ⁻¹ = J (M⁻¹Jᵀ): entry (r, c) is column r of Jᵀ · column c of M⁻¹Jᵀ.
    // The upper triangle, mirrored, in place of symmetrising against round-off
    // before the eigen-decomposition.
    for c in 0..6 {
        let b = &minv_jt[c * n..(c + 1) * n];
        for r in 0..=c {
            let a = &jt[r * n..(r + 1) * n];
            let v: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            data.lambda_inv[(r, c)] = v;
            data.lambda_inv[(c, r)] = v;
        }
    }
    let (lambda, regularised) = regularised_inverse(&data.lambda_inv, settings.lambda_threshold);
    data.lambda = lambda;
    data.lambda_regularised = regularised;
    // J̄ = (M⁻¹Jᵀ) Λ: column c is Σ_k Λ_kc · column k of M⁻¹Jᵀ.
    let jbar = data.jbar.as_mut_slice();
    if settings.task_dynamics || settings.nullspace {
        for c in 0..6 {
            let out = &mut jbar[c * n..(c + 1) * n];
            out.fill(0.0);
            for k in 0..6 {
                let l = data.lambda[(k, c)];
                for (o, x) in out.iter_mut().zip(&minv_jt[k * n..(k + 1) * n]) {
                    *o += x * l;
                }
            }
        }
    } else {
        jbar.fill(f64::NAN);
    }
    // N = I − Jᵀ J̄ᵀ: column j is e_j − Σ_k J̄_jk · column k of Jᵀ.
    let nullspace = data.nullspace.as_mut_slice();
    if settings.nullspace {
        for j in 0..n {
            let out = &mut nullspace[j * n..(j + 1) * n];
            out.fill(0.0);
            out[j] = 1.0;
            for k in 0..6 {
                let b = jbar[k * n + j];
                for (o, a) in out.iter_mut().zip(&jt[k * n..(k + 1) * n]) {
                    *o -= a * b;
                }
            }
        }
    } else {
        nullspace.fill(f64::NAN);
    }
    if settings.task_dynamics {
        // μ = J̄ᵀ C q̇ − Λ J̇ q̇,  p = J̄ᵀ g
        data.opspace_coriolis =
            data.jbar.tr_mul(&data.coriolis_torque) - data.lambda * data.bias_acceleration;
        data.opspace_gravity = data.jbar.tr_mul(&data.gravity_torque);
    } else {
        data.opspace_coriolis.fill(f64::NAN);
        data.opspace_gravity.fill(f64::NAN);
    }
    data.jacobian_sigma_min = if settings.sigma_min {
        sigma_min_from_transpose(&data.jacobian_t)
    } else {
        f64::NAN
    };
}

/// N v = v − Jᵀ (J̄ᵀ v) = v − Jᵀ Λ ((M⁻¹Jᵀ)ᵀ v) (eq. 2.11, errata 4) into
/// `out`, from the Jᵀ, M⁻¹Jᵀ and Λ of [`operational_space`], whatever it
/// was asked to form.
pub fn nullspace_times(data: &Data, v: &DVector<f64>, out: &mut DVector<f64>) {
    let n = data.nv();
    let (jt, minv_jt) = (data.jacobian_t.as_slice(), data.minv_jt.as_slice());
    let v = &v.as_slice()[..n];
    let u = nalgebra::Vector6::from_fn(|k, _| {
        let column = &minv_jt[k * n..(k + 1) * n];
        column.iter().zip(v).map(|(a, b)| a * b).sum()
    });
    let w = data.lambda * u; // J̄ᵀ v
    let out = &mut out.as_mut_slice()[..n];
    out.copy_from_slice(v);
    for (k, wk) in w.iter().enumerate() {
        for (o, a) in out.iter_mut().zip(&jt[k * n..(k + 1) * n]) {
            *o -= a * wk;
        }
    }
}

/// Smallest singular value of J given Jᵀ (n×6): √ of the smallest eigenvalue
/// of J Jᵀ by a symmetric eigen-decomposition (zero when n < 6).
pub fn sigma_min_from_transpose(jacobian_t: &nalgebra::MatrixXx6<f64>) -> f64 {
    let jjt: Matrix6<f64> = jacobian_t.tr_mul(jacobian_t);
    jjt.symmetric_eigenvalues().min().max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The factor-based inverse against nalgebra's Cholesky inverse and
        /// A A⁻¹ = I, for SPD matrices B Bᵀ + εI with condition numbers up to ~1e8.
        #[test]
        fn inverse_from_factor_inverts(
            entries in proptest::collection::vec(-1.0f64..1.0, 36),
            eps in 1e-8f64..1.0,
        ) {
            let b = Matrix6::from_column_slice(&entries);
            let a = b * b.transpose() + Matrix6::identity() * eps;
            let chol = a.cholesky().unwrap();
            let inverse = inverse_from_factor(chol.l_dirty());
            let reference = chol.inverse();
            let scale = reference.amax();
            prop_assert!((inverse - reference).amax() <= 1e-7 * scale,
                "{} vs {} (scale {scale})", inverse, reference);
            let residual = (a * inverse - Matrix6::identity()).amax();
            prop_assert!(residual <= 1e-14 * scale * a.amax() * 36.0, "A A⁻¹ − I: {residual}");
        }
    }
}
