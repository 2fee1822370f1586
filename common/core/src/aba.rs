//! Forward dynamics q̈ = M⁻¹(τ − h) by the articulated-body algorithm in base
//! coordinates [Featherstone 2008, §7.3 and table 7.1; Featherstone 1983].
//!
//! ```text
//! pass 1, i = 0..n−1:  V_i = V_{i−1} + S_i q̇_i,  c_i = V_i × S_i q̇_i
//!                      IA_i = I_i,  pA_i = V_i ×* I_i V_i
//! pass 2, i = n−1..0:  U_i = IA_i S_i,  D_i = S_iᵀ U_i,  u_i = τ_i − S_iᵀ pA_i
//!                      IA_{i−1} += IA_i − U_i U_iᵀ / D_i
//!                      pA_{i−1} += pA_i + (IA_i − U_i U_iᵀ/D_i) c_i + U_i u_i / D_i
//! pass 3, i = 0..n−1:  a' = a_{i−1} + c_i   (a_{−1} = (0, −g))
//!                      q̈_i = (u_i − U_iᵀ a') / D_i,   a_i = a' + S_i q̈_i
//! ```
//! In base coordinates no body-to-parent transform is needed: every
//! articulated inertia is already in the same frame.
//!
//! Measured against the alternative (CRBA + Cholesky of M + a solve, see
//! [`forward_dynamics_cholesky`]) in the `dynamics` criterion bench; both
//! are tested against RNEA.

use nalgebra::{DVector, Matrix6, Vector6};

use crate::crba::crba_pass;
use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::rnea::rnea_pass;
use crate::spatial::Motion;
use crate::{Data, Model};

/// q̈ into `data.qdd` by the articulated-body algorithm.
pub fn aba<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    tau: &DVector<f64>,
) -> &'a DVector<f64> {
    let n = model.nv();
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    let mut v = Motion::ZERO;
    for i in 0..n {
        let vj = data.motion_subspace[i].scaled(qd[i]);
        v = v.add(&vj);
        data.velocity[i] = v;
        data.aba_c[i] = v.cross_motion(&vj);
        let inertia = &data.body_inertia[i];
        data.aba_inertia[i] = inertia.to_matrix();
        data.aba_bias[i] = v.cross_force(&inertia.mul_motion(&v)).to_vector();
    }
    for i in (0..n).rev() {
        let s = data.motion_subspace[i].to_vector();
        let ia = data.aba_inertia[i];
        let u_vec: Vector6<f64> = ia * s;
        let d = s.dot(&u_vec);
        let u = tau[i] - s.dot(&data.aba_bias[i]);
        data.aba_u[i] = u_vec;
        data.aba_d[i] = d;
        data.aba_torque[i] = u;
        if i > 0 {
            let ia_reduced: Matrix6<f64> = ia - u_vec * (u_vec.transpose() / d);
            let pa = data.aba_bias[i] + ia_reduced * data.aba_c[i].to_vector() + u_vec * (u / d);
            data.aba_inertia[i - 1] += ia_reduced;
            data.aba_bias[i - 1] += pa;
        }
    }
    let mut a = Vector6::new(
        0.0,
        0.0,
        0.0,
        -model.gravity.x,
        -model.gravity.y,
        -model.gravity.z,
    );
    for i in 0..n {
        let a_prime = a + data.aba_c[i].to_vector();
        let qdd = (data.aba_torque[i] - data.aba_u[i].dot(&a_prime)) / data.aba_d[i];
        data.qdd[i] = qdd;
        a = a_prime + data.motion_subspace[i].to_vector() * qdd;
        data.acceleration[i] = Motion::from_vector(&a);
    }
    &data.qdd
}

/// q̈ into `data.qdd` by CRBA, RNEA (h) and a Cholesky factorisation of M
/// on a preallocated buffer. The reference the ABA is measured against.
pub fn forward_dynamics_cholesky<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    tau: &DVector<f64>,
) -> &'a DVector<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    crba_pass(model, data);
    rnea_pass(model, data, Some(qd), None, true);
    data.nonlinear_effects.copy_from(&data.tau);
    data.qdd.copy_from(tau);
    data.qdd -= &data.nonlinear_effects;
    if crate::opspace::factor_mass_matrix(data) {
        crate::opspace::solve_mass_matrix_in_place(data);
    }
    &data.qdd
}

/// Forward dynamics q̈ = M⁻¹(τ − C q̇ − g) into `data.qdd` (the ABA).
pub fn forward_dynamics<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    tau: &DVector<f64>,
) -> &'a DVector<f64> {
    aba(model, data, q, qd, tau)
}
