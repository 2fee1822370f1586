//! A Coriolis matrix C(q, q̇) with Ṁ − 2C skew-symmetric
//! [Echeandia and Wensing 2021, "Numerical methods to compute the Coriolis
//! matrix and Christoffel symbols for rigid-body systems", eq. 14–17].
//!
//! With body Jacobians J_l (columns S_k, k ≤ l) in base coordinates and
//! M = Σ_l J_lᵀ I_l J_l,
//! ```text
//! C = Σ_l J_lᵀ (I_l J̇_l + B_l J_l)
//! B_l = ½ [ (V_l ×*) I_l − I_l (V_l ×) + (I_l V_l) ×̄* ]     ((f ×̄*) v = v ×* f)
//! Ṡ_k = V_k × S_k
//! C_jk = S_jᵀ ( Ic_m Ṡ_k + Bc_m S_k ),   m = max(j, k),  Ic_m = Σ_{l≥m} I_l,  Bc_m = Σ_{l≥m} B_l
//! ```
//! B_l + B_lᵀ = İ_l = (V_l ×*) I_l − I_l (V_l ×) because ×̄* is skew, so
//! C + Cᵀ = Ṁ; and B_l V_l = V_l ×* I_l V_l, so C q̇ equals the RNEA's velocity
//! terms.

use nalgebra::{DVector, Vector6};

use crate::bias_acceleration::velocity_pass;
use crate::crba::crba_pass;
use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::spatial::{cross_force_matrix, cross_motion_matrix, force_cross_bar_matrix};
use crate::{Data, Model};

/// C(q, q̇) into `data.coriolis_matrix` (also refreshes `data.mass_matrix`
/// and the composite inertias).
pub fn coriolis_matrix<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
) -> &'a nalgebra::DMatrix<f64> {
    let n = model.nv();
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    velocity_pass(model, data, qd);
    crba_pass(model, data);
    for k in 0..n {
        data.subspace_dot[k] = data.velocity[k].cross_motion(&data.motion_subspace[k]);
    }
    for l in (0..n).rev() {
        let inertia = &data.body_inertia[l];
        let v = &data.velocity[l];
        let im = inertia.to_matrix();
        let b = 0.5
            * (cross_force_matrix(v) * im - im * cross_motion_matrix(v)
                + force_cross_bar_matrix(&inertia.mul_motion(v)));
        data.composite_b[l] = if l + 1 < n {
            b + data.composite_b[l + 1]
        } else {
            b
        };
    }
    for j in 0..n {
        let sj = data.motion_subspace[j].to_vector();
        for k in 0..n {
            let m = j.max(k);
            let ic_sdot = data.composite_inertia[m].mul_motion(&data.subspace_dot[k]);
            let bc_s: Vector6<f64> = data.composite_b[m] * data.motion_subspace[k].to_vector();
            data.coriolis_matrix[(j, k)] = sj.dot(&(ic_sdot.to_vector() + bc_s));
        }
    }
    &data.coriolis_matrix
}
