//! Mechanical advantage and velocity ratio (report eq. 2.20–2.21) [Chiu 1988].
//!
//! ```text
//! MMA:  U_m = ½ ‖Jᵀ u_m‖² = ½ α⁻²        Γ₀,i = −k (Jᵀu_m)ᵀ (∂J/∂q_i)ᵀ u_m      (2.20)
//! MVR:  z = (J Jᵀ)⁻¹ u_v,  U_v = ½ u_vᵀ (J Jᵀ)⁻¹ u_v = ½ β⁻²
//!       Γ₀,i = +k (Jᵀz)ᵀ (∂J/∂q_i)ᵀ z   = −k ∂U_v/∂q_i                          (2.21)
//! ```
//! Descending U_m raises the force transmission ratio α along u_m; descending
//! U_v raises the velocity ratio β along u_v. The report's weighting matrices
//! are taken as identity (J_m = J_v = J). ∂J/∂q_i is analytic
//! (teleop_core::jacobian_derivative).

use nalgebra::{DVector, Matrix6, Matrix6xX, Vector3, Vector6};
use teleop_core::jacobian_derivative::point_jacobian_partial;
use teleop_core::spatial::Motion;

fn jt_times(j: &Matrix6xX<f64>, u: &Vector6<f64>, k: usize) -> f64 {
    (0..6).map(|r| j[(r, k)] * u[r]).sum()
}

/// out_i += scale · Σ_k (Jᵀv)_k ((∂J/∂q_i)ᵀ v)_k: the gradient term both objectives share.
fn add_quadratic_gradient(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    v: &Vector6<f64>,
    scale: f64,
    partial: &mut Matrix6xX<f64>,
    out: &mut DVector<f64>,
) {
    let n = jacobian.ncols();
    for i in 0..n {
        point_jacobian_partial(motion_subspace, jacobian, p, i, partial);
        let mut g = 0.0;
        for k in 0..n {
            g += jt_times(jacobian, v, k) * jt_times(partial, v, k);
        }
        out[i] += scale * g;
    }
}

/// Adds the MMA torque to `out`; returns α = (uᵀ J Jᵀ u)^(−1/2).
pub fn add_mechanical_advantage(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    u: &Vector6<f64>,
    gain: f64,
    partial: &mut Matrix6xX<f64>,
    out: &mut DVector<f64>,
) -> f64 {
    let n = jacobian.ncols();
    let mut s = 0.0;
    add_quadratic_gradient(motion_subspace, jacobian, p, u, -gain, partial, out);
    for k in 0..n {
        let v = jt_times(jacobian, u, k);
        s += v * v;
    }
    if s > 0.0 {
        1.0 / s.sqrt()
    } else {
        f64::INFINITY
    }
}

/// Adds the MVR torque to `out`; returns β = (uᵀ (J Jᵀ)⁻¹ u)^(−1/2) (0 if J Jᵀ is singular).
pub fn add_velocity_ratio(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    u: &Vector6<f64>,
    gain: f64,
    partial: &mut Matrix6xX<f64>,
    out: &mut DVector<f64>,
) -> f64 {
    let jjt = teleop_core::manipulability::jjt(jacobian);
    let Some(chol) = Matrix6::cholesky(jjt) else {
        return 0.0;
    };
    let z = chol.solve(u);
    add_quadratic_gradient(motion_subspace, jacobian, p, &z, gain, partial, out);
    let s = u.dot(&z);
    if s > 0.0 {
        1.0 / s.sqrt()
    } else {
        0.0
    }
}
