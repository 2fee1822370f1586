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
//! (teleop_core::jacobian_derivative), summed in closed form.

use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};
use teleop_core::spatial::Motion;

fn jt_times(j: &Matrix6xX<f64>, u: &Vector6<f64>, k: usize) -> f64 {
    j.fixed_view::<6, 1>(0, k).dot(u)
}

/// out_i += scale · Σ_k (Jᵀv)_k ((∂J/∂q_i)ᵀ v)_k: the gradient term both
/// objectives share, in O(n). Column k of ∂J/∂q_i (jacobian_derivative) is
/// (z_k × dp_i, 0) plus, for k > i, (c + c_ω × p, c_ω) with c = S_i × S_k;
/// both are linear in S_k, so with w = Jᵀv (v = (v_l, v_a)) the sum over k
/// needs only Z = Σ_k w_k z_k and the suffix sums Ω_i = Σ_{k>i} w_k ω_k,
/// V_i = Σ_{k>i} w_k v_k:
/// ```text
/// g_i = dp_i · (v_l × Z) + (ω_i × V_i + v_i × Ω_i + (ω_i × Ω_i) × p) · v_l + (ω_i × Ω_i) · v_a
/// ```
/// (S_i = (ω_i, v_i), dp_i the linear part of column i of J.) Summing the
/// n columns of each ∂J/∂q_i instead was a sixth of the remote tick. One pass
/// from the tip forms w and the suffix sums; Ω_0 plus w_0 ω_0 is Z, and the
/// dp_i · (v_l × Z) terms follow. Returns |Jᵀv|².
fn add_quadratic_gradient(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    v: &Vector6<f64>,
    scale: f64,
    out: &mut DVector<f64>,
) -> f64 {
    let n = jacobian.ncols();
    let out = &mut out.as_mut_slice()[..n];
    let (v_lin, v_ang) = (
        v.fixed_rows::<3>(0).into_owned(),
        v.fixed_rows::<3>(3).into_owned(),
    );
    let (mut omega, mut vel) = (Vector3::zeros(), Vector3::zeros());
    let mut norm2 = 0.0;
    for i in (0..n).rev() {
        let s = &motion_subspace[i];
        let c_ang = s.angular.cross(&omega);
        let c_lin = s.angular.cross(&vel) + s.linear.cross(&omega);
        out[i] += scale * ((c_lin + c_ang.cross(p)).dot(&v_lin) + c_ang.dot(&v_ang));
        let w = jt_times(jacobian, v, i);
        norm2 += w * w;
        omega += s.angular * w;
        vel += s.linear * w;
    }
    let vl_cross_z = v_lin.cross(&omega); // Z = Σ_k w_k ω_k
    for (i, o) in out.iter_mut().enumerate() {
        let dp = jacobian.fixed_view::<3, 1>(0, i);
        *o += scale * dp.dot(&vl_cross_z);
    }
    norm2
}

/// Adds the MMA torque to `out`; returns α = (uᵀ J Jᵀ u)^(−1/2).
pub fn add_mechanical_advantage(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    u: &Vector6<f64>,
    gain: f64,
    out: &mut DVector<f64>,
) -> f64 {
    let s = add_quadratic_gradient(motion_subspace, jacobian, p, u, -gain, out);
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
    out: &mut DVector<f64>,
) -> f64 {
    let Some((z, beta)) = teleop_core::manipulability::velocity_ratio_with_direction(jacobian, u)
    else {
        return 0.0;
    };
    add_quadratic_gradient(motion_subspace, jacobian, p, &z, gain, out);
    beta
}
