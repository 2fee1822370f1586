//! Operational-space quantities at the tip (report §2, eq. 2.2–2.15, with the
//! errata 1, 2 and 4 of docs/REPORT.md) [Khatib 1987].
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

use nalgebra::{DVector, Matrix6, SymmetricEigen, Vector6};

use crate::bias_acceleration::point_bias_acceleration;
use crate::crba::{crba_pass, gravity_from_composites};
use crate::jacobian::compute_tip_jacobian;
use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::ldlt;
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
    /// (J̄ is still formed when N is). M⁻¹Jᵀ (`data.minv_jt`) is formed
    /// when either J̄ or N is.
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

/// Factors `data.mass_matrix` as L D Lᵀ ([`ldlt`]) into the preallocated
/// factor buffer. Returns false if M is not positive definite (a bug or a
/// corrupt model).
pub(crate) fn factor_mass_matrix(data: &mut Data) -> bool {
    let n = data.nv();
    data.mass_factor.copy_from(&data.mass_matrix);
    ldlt::factor(data.mass_factor.as_mut_slice(), n)
}

/// Solves M x = b in place for `data.qdd` (b on entry), with the factor of
/// [`factor_mass_matrix`].
pub(crate) fn solve_mass_matrix_in_place(data: &mut Data) {
    let n = data.nv();
    ldlt::solve_in_place(data.mass_factor.as_slice(), n, data.qdd.as_mut_slice(), 1);
}

/// Λ from Λ⁻¹ with the bounded regularisation described in the module docs.
/// Returns (Λ, whether the regularisation acted).
///
/// Fast path: a Cholesky inverse, accepted when trace(Λ) ≤ 1/λ_t, which
/// proves every eigenvalue of Λ⁻¹ is ≥ λ_t (λ_max(Λ) ≤ trace(Λ)), so the
/// regularised inverse equals the exact one there. Otherwise the
/// eigen-decomposition decides. Both paths give the same Λ where they overlap.
pub fn regularised_inverse(lambda_inv: &Matrix6<f64>, threshold: f64) -> (Matrix6<f64>, bool) {
    if let Some(inverse) = ldlt::inverse6(lambda_inv) {
        if inverse.trace() * threshold <= 1.0 {
            return (inverse, false);
        }
    }
    regularised_inverse_by_eigen(lambda_inv, threshold)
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
    // With M = L D Lᵀ and Y = L⁻¹Jᵀ (one triangular solve on the transposed
    // Jacobian), Λ⁻¹ = J M⁻¹ Jᵀ = Yᵀ D⁻¹ Y; M⁻¹Jᵀ = L⁻ᵀ (D⁻¹ Y) takes the
    // second solve only where J̄ or N is asked for. The products below run
    // over contiguous columns (Jᵀ, Y, M⁻¹Jᵀ, J̄ and N are column-major
    // n-row matrices), not through bounds-checked (row, column) indexing;
    // nalgebra's mul_to allocates for mixed fixed/dynamic shapes.
    data.jacobian.transpose_to(&mut data.jacobian_t);
    let factor = data.mass_factor.as_slice();
    data.l_inv_jt.copy_from(&data.jacobian_t);
    ldlt::forward_in_place(factor, n, data.l_inv_jt.as_mut_slice(), 6);
    // Λ⁻¹ = Yᵀ D⁻¹ Y, with D⁻¹Y left in M⁻¹Jᵀ's buffer, where the second
    // solve (if asked) finishes it. Summed entry by entry, the upper triangle
    // mirrored, in place of symmetrising against round-off before the
    // eigen-decomposition.
    data.lambda_inv = ldlt::scaled_gram6(
        factor,
        n,
        data.l_inv_jt.as_slice(),
        data.minv_jt.as_mut_slice(),
    ); // Λ⁻¹ = J M⁻¹ Jᵀ (2.2)
    let with_minv_jt = settings.task_dynamics || settings.nullspace;
    if with_minv_jt {
        ldlt::backward_in_place(factor, n, data.minv_jt.as_mut_slice(), 6);
    } else {
        data.minv_jt.as_mut_slice().fill(f64::NAN);
    }
    let jt = data.jacobian_t.as_slice();
    let minv_jt = data.minv_jt.as_slice();
    let (lambda, regularised) = regularised_inverse(&data.lambda_inv, settings.lambda_threshold);
    data.lambda = lambda;
    data.lambda_regularised = regularised;
    // J̄ = (M⁻¹Jᵀ) Λ: column c is Σ_k Λ_kc · column k of M⁻¹Jᵀ.
    let jbar = data.jbar.as_mut_slice();
    if with_minv_jt {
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

/// J̄ᵀ v = Λ J M⁻¹ v from the Λ and factor of M of [`operational_space`],
/// whatever it was asked to form (see [`j_minv_times`]; `scratch`, n).
pub fn jbar_transpose_times(
    data: &Data,
    v: &DVector<f64>,
    scratch: &mut DVector<f64>,
) -> Vector6<f64> {
    data.lambda * j_minv_times(data, v, scratch)
}

/// J M⁻¹ v from the factor of M of [`operational_space`]: with M = L D Lᵀ
/// and Y = L⁻¹Jᵀ, J M⁻¹ v = Yᵀ (D⁻¹ L⁻¹ v), one triangular solve of v (in
/// `scratch`, n).
pub fn j_minv_times(data: &Data, v: &DVector<f64>, scratch: &mut DVector<f64>) -> Vector6<f64> {
    let n = data.nv();
    let y = data.l_inv_jt.as_slice();
    let factor = data.mass_factor.as_slice();
    let x = &mut scratch.as_mut_slice()[..n];
    x.copy_from_slice(&v.as_slice()[..n]);
    ldlt::forward_in_place(factor, n, x, 1);
    ldlt::scale_in_place(factor, n, x, 1);
    Vector6::from_fn(|k, _| {
        let column = &y[k * n..(k + 1) * n];
        column.iter().zip(x.iter()).map(|(a, b)| a * b).sum()
    })
}

/// N v = v − Jᵀ (J̄ᵀ v) (eq. 2.11, errata 4) into `out`, without forming N
/// (see [`jbar_transpose_times`]).
pub fn nullspace_times(data: &Data, v: &DVector<f64>, out: &mut DVector<f64>) {
    let n = data.nv();
    let w = jbar_transpose_times(data, v, out);
    let jt = data.jacobian_t.as_slice();
    let out = &mut out.as_mut_slice()[..n];
    out.copy_from_slice(&v.as_slice()[..n]);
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
